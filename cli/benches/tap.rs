//! One tap's computing, stage by stage and whole, on a simulated recording:
//! cut (resample check, clipping and silence), NLMS, MFCC, CNN (the shipped model on the engine
//! `TAPMAP_ENGINE` or `TAPMAP_ONNXRUNTIME` selects: the native one by default), and the whole tap from capture to
//! observation. The baseline, in the same run, is a copy of the stereo clip.
//!
//! `cargo bench -p tapmap --bench tap`; `TAPMAP_ENGINE=tract cargo bench …` for tract; with ONNX Runtime:
//! `TAPMAP_ONNXRUNTIME=…/libonnxruntime.so.1.x cargo bench -p tapmap --bench tap`.

use criterion::{criterion_group, criterion_main, Criterion};
use std::hint::black_box;
use tapmap_audio::{synthesise, Material, Nlms, NlmsParams, SynthParams, TapScene};
use tapmap_audio_capture::{clip::to_clip, Capture};
use tapmap_classifier::{material_order, observe, ClassifierArgs, Engine};
use tapmap_model::{input::FeatureExtractor, Backend};
use tapmap_schemas::{CleanClip, Point2, Pose2D, Samples, TapContext, TapId};

fn bench_tap(c: &mut Criterion) {
    let scene = TapScene {
        material: Material::Wood,
        size: 1.0,
        position: 0.4,
    };
    let recording = synthesise(scene, SynthParams::default(), 5);
    let capture = Capture {
        sample_rate_hz: recording.clip.sample_rate_hz,
        front: recording.clip.channels[0].clone(),
        rear: recording.clip.channels[1].clone(),
        ground_truth: Some(Material::Wood),
    };
    let (engine, onnxruntime) = match Backend::from_env() {
        Backend::OnnxRuntime { library } => (Engine::Native, Some(library)),
        Backend::Tract => (Engine::Tract, None),
        Backend::Native => (Engine::Native, None),
    };
    let args = ClassifierArgs {
        model: None,
        engine,
        onnxruntime,
    };
    let backend = args.backend().name();
    let mut model = args.load_model().expect("the shipped model loads");
    let materials = material_order(model.classes()).expect("material classes");
    let extractor = FeatureExtractor::new(model.info().features).expect("settings");
    let context = TapContext {
        tap_id: TapId::new("bench-1").expect("id"),
        tap_point: Point2::new(1.0, 0.0),
        tap_yaw_rad: 0.0,
        map_from_base_link: Pose2D::new(0.5, 0.0, 0.0),
        segment: None,
        ground_truth: None,
    };

    let mut group = c.benchmark_group("tap");
    group.bench_function("baseline: copy the stereo clip", |b| {
        b.iter(|| black_box((capture.front.clone(), capture.rear.clone())))
    });
    group.bench_function("cut and check", |b| b.iter(|| to_clip(black_box(&capture))));
    let mut nlms = Nlms::new(NlmsParams::default()).expect("params");
    group.bench_function("nlms", |b| {
        b.iter(|| nlms.process(black_box(&capture.front), black_box(&capture.rear)))
    });
    let clean = nlms
        .process(&capture.front, &capture.rear)
        .expect("denoised")
        .samples;
    group.bench_function("mfcc", |b| {
        b.iter(|| extractor.from_samples(black_box(&clean)))
    });
    let features = extractor.from_samples(&clean).expect("features");
    group.bench_function(format!("cnn ({backend})"), |b| {
        b.iter(|| model.predict(black_box(&features)).expect("prediction"))
    });
    group.bench_function(format!("whole tap ({backend})"), |b| {
        b.iter(|| {
            let ([front, rear], _) = to_clip(black_box(&capture)).expect("clip");
            let denoised = nlms.process(&front, &rear).expect("denoised");
            let clip = CleanClip {
                stamp_ns: 0,
                context: context.clone(),
                sample_rate_hz: 22_050,
                samples: Samples::from_f32(&denoised.samples),
                noise_reduction_db: denoised.noise_reduction_db,
            };
            observe(&mut model, &extractor, &materials, &clip).expect("observation")
        })
    });
    group.finish();
}

criterion_group!(benches, bench_tap);
criterion_main!(benches);
