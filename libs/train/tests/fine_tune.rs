//! Starting from a trained model: the shipped model's weights read out of its ONNX file give
//! the same network in burn, a model with other classes keeps the outputs of the classes both
//! know, and fine-tuning with augmentation, balancing and a validation split trains, keeps the
//! best epoch and says so in the metadata.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use tapmap_audio::{synthesise, Clip, Excitation, Material, MicResponse, SynthParams, TapScene};
use tapmap_model::{
    inference::softmax, input::FeatureExtractor, metadata::read_metadata,
    native::weights::sequential_weights, Backend, CnnModel, FeatureSettings,
};
use tapmap_train::{
    augment::{augmented_clips, AudioAugment, NoiseBank},
    cnn::TapCnn,
    dataset, FeatureSet, InitModel, TrainParams, TrainingSets,
};

const SHIPPED: &[u8] = include_bytes!("../../../models/tapmap-default.onnx");

fn shipped() -> InitModel {
    let info = read_metadata(SHIPPED, "tapmap-default.onnx").unwrap();
    InitModel {
        id: "tapmap-default".into(),
        classes: info.classes,
        weights: sequential_weights(SHIPPED).unwrap(),
    }
}

/// Mono clips (a phone's recordings, no rear microphone) of `materials`, `per_class` each, in
/// a room, a microphone and an excitation the shipped model did not hear.
fn clips(materials: &[Material], per_class: &[usize], seed: u64) -> Vec<(Clip, Material)> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut out = Vec::new();
    for (&material, &count) in materials.iter().zip(per_class) {
        for _ in 0..count {
            let scene = TapScene {
                material,
                size: rng.gen_range(0.7..1.4),
                position: rng.gen_range(0.05..0.95),
            };
            let params = SynthParams {
                motor_rms: 0.004,
                ambient_rms: 0.004,
                reverb: 0.3,
                onset_s: 0.03,
                // Another robot: a phone's microphone, a bigger room, a hammer.
                excitation: Excitation::Hammer,
                mic: MicResponse {
                    low_shelf_db: -6.0,
                    high_shelf_db: 4.0,
                    peak_hz: 2500.0,
                    peak_db: 5.0,
                },
                room_decay: 1.8,
                room_size: 1.3,
            };
            let mut clip = synthesise(scene, params, rng.gen()).clip;
            clip.channels.truncate(1);
            out.push((clip, material));
        }
    }
    out
}

fn features(
    extractor: &FeatureExtractor,
    clips: &[(Clip, Material)],
    classes: &[String],
) -> (Vec<(Clip, usize)>, FeatureSet) {
    let labelled: Vec<(Clip, usize)> = clips
        .iter()
        .map(|(clip, m)| {
            let label = classes.iter().position(|c| c == m.name()).unwrap();
            (clip.clone(), label)
        })
        .collect();
    let set =
        dataset::features_of_clips(extractor, &labelled, |i| format!("clip {i}").into(), || {})
            .unwrap();
    (labelled, set)
}

#[test]
fn the_shipped_models_weights_make_the_same_network_in_burn() {
    let init = shipped();
    assert_eq!(init.weights.convs.len(), 4);
    assert_eq!(init.weights.dense.len(), 1);
    assert!(init.weights.convs.iter().all(|c| c.bias.is_some()));
    assert!(init.weights.dense[0].bias.is_some());
    let extractor = FeatureExtractor::new(FeatureSettings::paper()).unwrap();
    let device = burn::tensor::Device::default();
    let burn_model = TapCnn::from_init(&init, &init.classes, 40, &device).unwrap();
    let mut onnx_model =
        CnnModel::from_bytes(SHIPPED, "tapmap-default", "shipped", &Backend::Native).unwrap();
    let materials = [Material::Metal, Material::Wood, Material::Empty];
    let (_, set) = features(&extractor, &clips(&materials, &[3, 3, 3], 1), &init.classes);
    for f in &set.features {
        let reference = onnx_model.predict(f).unwrap().probabilities;
        let ours = softmax(&tapmap_train::train::logits(&burn_model, f));
        for (a, b) in reference.iter().zip(&ours) {
            assert!((a - b).abs() < 1e-4, "{reference:?} vs {ours:?}");
        }
    }

    // Other classes: "metal" and "wood" keep their outputs, "ceramic" is new.
    let classes: Vec<String> = ["ceramic", "metal", "wood"].map(String::from).to_vec();
    let other = TapCnn::from_init(&init, &classes, 40, &device).unwrap();
    let metal = init.classes.iter().position(|c| c == "metal").unwrap();
    let wood = init.classes.iter().position(|c| c == "wood").unwrap();
    for f in &set.features {
        let shipped_logits = tapmap_train::train::logits(&burn_model, f);
        let logits = tapmap_train::train::logits(&other, f);
        assert_eq!(logits.len(), 3);
        assert!((logits[1] - shipped_logits[metal]).abs() < 1e-4);
        assert!((logits[2] - shipped_logits[wood]).abs() < 1e-4);
    }
    // A model that is not the paper's CNN is refused with the reason.
    let mut broken = init.clone();
    broken.weights.convs.pop();
    let error = TapCnn::from_init(&broken, &classes, 40, &device).unwrap_err();
    assert!(error.contains("3 convolutions"), "{error}");
    assert!(TapCnn::from_init(&init, &classes, 20, &device).is_err());
}

#[test]
fn fine_tuning_with_augmentation_balancing_and_validation_keeps_the_best_epoch() {
    let init = shipped();
    let settings = FeatureSettings::paper();
    let extractor = FeatureExtractor::new(settings).unwrap();
    let materials = [Material::Glass, Material::Metal, Material::Wood];
    let classes: Vec<String> = materials.iter().map(|m| m.name().to_string()).collect();
    // Unbalanced: two glass clips against five of each other class.
    let (labelled, train) = features(&extractor, &clips(&materials, &[2, 5, 5], 2), &classes);
    let (_, validation) = features(&extractor, &clips(&materials, &[2, 2, 2], 3), &classes);
    let (_, test) = features(&extractor, &clips(&materials, &[4, 4, 4], 4), &classes);
    let copied = augmented_clips(
        &labelled,
        3,
        &AudioAugment::default(),
        &NoiseBank::synthesised(),
        7,
        || {},
    );
    assert_eq!(copied.len(), 36);
    let augmented =
        dataset::features_of_clips(&extractor, &copied, |i| format!("copy {i}").into(), || {})
            .unwrap();
    let params = TrainParams {
        epochs: 6,
        batch_size: 8,
        learning_rate: tapmap_train::FINE_TUNE_LEARNING_RATE,
        seed: 3,
        ..TrainParams::default()
    };
    let mut reports = Vec::new();
    let trained = tapmap_train::train(
        &classes,
        settings,
        TrainingSets {
            train: &train,
            augmented: &augmented,
            validation: &validation,
            test: &test,
        },
        Some(&init),
        &params,
        "new-robot",
        || {},
        |report| reports.push(*report),
    )
    .unwrap();
    assert_eq!(reports.len(), 6);
    assert!(reports[0].best, "the first scored epoch is the best so far");
    assert!(reports.iter().all(|r| r.validation_accuracy.is_some()));
    let t = &trained.info.training;
    let best = t.best_epoch.unwrap();
    assert!(reports[best - 1].best);
    assert!(reports[best..].iter().all(|r| !r.best));
    assert_eq!(t.validation_accuracy, reports[best - 1].validation_accuracy);
    assert_eq!(t.init.as_deref(), Some("tapmap-default"));
    assert_eq!(t.augmented_clips, 36);
    assert_eq!(t.train_clips, vec![2, 5, 5]);
    assert_eq!(t.validation_clips, vec![2, 2, 2]);
    // Three materials the shipped model already tells apart: it stays good at them.
    assert!(t.test_accuracy >= 0.75, "{t:?}");
    let info = read_metadata(&trained.onnx, "fine.onnx").unwrap();
    assert_eq!(info, trained.info);
}
