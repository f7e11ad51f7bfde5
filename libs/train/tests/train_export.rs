//! Training end to end on a small synthesised data set: the folder layouts, the features, a few
//! epochs of the CNN, the ONNX export with its metadata, and the exported model giving the same
//! probabilities on tract (and on ONNX Runtime when `TAPMAP_ONNXRUNTIME` names its library) as
//! burn itself. Also the SVM baseline, and data sets that cannot be used.

use std::path::Path;

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use tapmap_audio::{synthesise, write_wav, Clip, Material, SynthParams, TapScene};
use tapmap_model::{
    inference::softmax, input::FeatureExtractor, metadata::read_metadata, Backend, CnnModel,
    FeatureSettings,
};
use tapmap_train::{dataset, svm::SvmClassifier, DataSet, FeatureSet, TrainParams, TrainingSets};

const CLASSES: [Material; 3] = [Material::Metal, Material::Cardboard, Material::Empty];

fn write_set(root: &Path, per_class: usize, seed: u64) {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    for material in CLASSES {
        let folder = root.join(material.name());
        std::fs::create_dir_all(&folder).unwrap();
        for i in 0..per_class {
            let scene = TapScene {
                material,
                size: rng.gen_range(0.8..1.2),
                position: rng.gen_range(0.1..0.9),
            };
            let recording = synthesise(scene, SynthParams::default(), rng.gen());
            write_wav(&folder.join(format!("{i:03}.wav")), &recording.clip).unwrap();
        }
    }
}

#[test]
fn a_small_cnn_trains_exports_and_runs_the_same_on_every_engine() {
    let dir = tempfile::tempdir().unwrap();
    write_set(dir.path(), 10, 3);
    let data = DataSet::open(dir.path(), 5).unwrap();
    assert_eq!(data.classes, vec!["cardboard", "empty", "metal"]);
    assert_eq!(data.counts(&data.train), vec![7, 7, 7]);
    assert_eq!(data.counts(&data.test), vec![3, 3, 3]);
    // The split follows the seed.
    assert_eq!(DataSet::open(dir.path(), 5).unwrap(), data);
    assert_ne!(DataSet::open(dir.path(), 6).unwrap().train, data.train);

    let settings = FeatureSettings::paper();
    let extractor = FeatureExtractor::new(settings).unwrap();
    let train = dataset::features_of(&extractor, &data.train, || {}).unwrap();
    let test = dataset::features_of(&extractor, &data.test, || {}).unwrap();
    let params = TrainParams {
        epochs: 8,
        batch_size: 8,
        learning_rate: 2e-3,
        seed: 11,
        ..TrainParams::default()
    };
    let none = FeatureSet {
        features: Vec::new(),
        labels: Vec::new(),
    };
    let sets = TrainingSets {
        train: &train,
        augmented: &none,
        validation: &none,
        test: &test,
    };
    let mut epochs = Vec::new();
    let trained = tapmap_train::train(
        &data.classes,
        settings,
        sets,
        None,
        &params,
        "small",
        || {},
        |report| epochs.push(*report),
    )
    .unwrap();
    assert_eq!(epochs.len(), 8);
    assert!(
        epochs[7].train_loss < epochs[0].train_loss,
        "loss did not fall: {epochs:?}"
    );
    // Three well-separated classes: a few epochs are enough.
    assert!(
        trained.info.training.test_accuracy >= 0.66,
        "{:?}",
        trained.info
    );

    let info = read_metadata(&trained.onnx, "small.onnx").unwrap();
    assert_eq!(info, trained.info);
    assert_eq!(info.classes, data.classes);
    assert_eq!(info.training.train_clips, vec![7, 7, 7]);

    let path = dir.path().join("small.onnx");
    std::fs::write(&path, &trained.onnx).unwrap();
    let backend = Backend::from_env();
    let mut model = CnnModel::load(&path, &backend).unwrap();
    assert!(model.model_id().starts_with("small@"));
    let mut worst = 0.0f32;
    for features in test.features.iter().chain(&train.features) {
        let reference = softmax(&tapmap_train::train::logits(&trained.model, features));
        let prediction = model.predict(features).unwrap();
        for (a, b) in reference.iter().zip(&prediction.probabilities) {
            worst = worst.max((a - b).abs());
        }
    }
    eprintln!(
        "{}: worst probability difference to burn {worst:e}",
        backend.name()
    );
    assert!(
        worst < 1e-5,
        "{} differs from burn by {worst}",
        backend.name()
    );

    // Retraining with the same seed gives the same weights (the exporter's generated tensor
    // names differ from run to run, so the outputs are compared, bit for bit).
    let again = tapmap_train::train(
        &data.classes,
        settings,
        sets,
        None,
        &params,
        "small",
        || {},
        |_| {},
    )
    .unwrap();
    for features in &test.features {
        assert_eq!(
            tapmap_train::train::logits(&again.model, features),
            tapmap_train::train::logits(&trained.model, features),
            "training is not reproducible"
        );
    }

    let svm = SvmClassifier::fit(&train, data.classes.len(), Default::default()).unwrap();
    let correct = test
        .features
        .iter()
        .zip(&test.labels)
        .filter(|(f, &l)| svm.predict(f) == l)
        .count();
    assert!(correct >= 7, "SVM: {correct} of 9");
}

#[test]
fn train_and_test_folders_are_used_as_given() {
    let dir = tempfile::tempdir().unwrap();
    write_set(&dir.path().join("train"), 2, 1);
    write_set(&dir.path().join("test"), 1, 2);
    let data = DataSet::open(dir.path(), 1).unwrap();
    assert_eq!(data.counts(&data.train), vec![2, 2, 2]);
    assert_eq!(data.counts(&data.test), vec![1, 1, 1]);
    let (classes, examples) = DataSet::open_for_eval(dir.path()).unwrap();
    assert_eq!(classes.len(), 3);
    assert_eq!(examples.len(), 3);
}

#[test]
fn unusable_data_sets_are_clear_errors_naming_the_file() {
    let dir = tempfile::tempdir().unwrap();
    std::fs::create_dir_all(dir.path().join("metal")).unwrap();
    let err = DataSet::open(dir.path(), 1).unwrap_err().to_string();
    assert!(err.contains("at least two classes"), "{err}");

    write_set(dir.path(), 2, 4);
    let bad = dir.path().join("metal/zz_corrupt.wav");
    std::fs::write(&bad, b"RIFF\x10\x00\x00\x00WAVEfmt ").unwrap();
    let mono = dir.path().join("empty/zz_mono.wav");
    write_wav(
        &mono,
        &Clip {
            sample_rate_hz: 22_050,
            channels: vec![vec![0.1; 23_000]],
        },
    )
    .unwrap();
    let extractor = FeatureExtractor::new(FeatureSettings::paper()).unwrap();
    let (_, examples) = DataSet::open_for_eval(dir.path()).unwrap();
    // A mono file is used without the denoiser (no rear microphone), not refused.
    let (_, notes) = dataset::features_and_notes_of(
        &extractor,
        &examples
            .iter()
            .filter(|e| e.path == mono)
            .cloned()
            .collect::<Vec<_>>(),
        || {},
    )
    .unwrap();
    assert_eq!(notes.mono, 1);
    let metal: Vec<_> = examples
        .into_iter()
        .filter(|e| e.path.to_string_lossy().contains("metal"))
        .collect();
    let err = dataset::features_of(&extractor, &metal, || {})
        .unwrap_err()
        .to_string();
    assert!(err.contains("zz_corrupt.wav"), "{err}");
}
