//! Trains the CNN on CPU (burn's pure-Rust `flex` backend with autodiff), reproducibly under a
//! seed, and writes it as an ONNX model carrying tapmap's metadata.

use burn::{
    module::Module,
    nn::loss::CrossEntropyLossConfig,
    optim::{AdamConfig, GradientsParams},
    tensor::{Device, Int, Tensor, TensorData},
};
use burn_onnx::export::OnnxExporter;
use rand::{seq::SliceRandom, SeedableRng};
use rand_chacha::ChaCha8Rng;
use tapmap_model::{
    metadata::{with_metadata, FeatureSettings, ModelInfo, TrainingSummary},
    Features,
};

use crate::{
    cnn::{Standardisation, TapCnn},
    dataset::FeatureSet,
    TrainError,
};

#[derive(Debug, Clone, PartialEq)]
pub struct TrainParams {
    pub epochs: usize,
    pub batch_size: usize,
    /// The initial learning rate of Adam (cosine-annealed towards zero over the epochs).
    pub learning_rate: f64,
    pub seed: u64,
}

impl Default for TrainParams {
    fn default() -> Self {
        Self {
            epochs: 60,
            batch_size: 32,
            learning_rate: 1e-3,
            seed: 1,
        }
    }
}

/// Where training stands after one epoch.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EpochReport {
    pub epoch: usize,
    pub epochs: usize,
    pub train_loss: f64,
    /// Accuracy on the held-out split (None when it is empty).
    pub test_accuracy: Option<f64>,
}

/// A trained model: the burn module and its ONNX bytes with metadata.
pub struct Trained {
    pub model: TapCnn,
    pub onnx: Vec<u8>,
    pub info: ModelInfo,
}

/// Trains on `train`, reports each epoch, measures on `test`, and exports.
/// `on_batch` is called after every batch (for a progress bar).
#[allow(clippy::too_many_arguments)]
pub fn train(
    classes: &[String],
    features: FeatureSettings,
    train: &FeatureSet,
    test: &FeatureSet,
    params: &TrainParams,
    data_name: &str,
    mut on_batch: impl FnMut(),
    mut on_epoch: impl FnMut(&EpochReport),
) -> Result<Trained, TrainError> {
    if train.features.is_empty() {
        return Err(TrainError::Data("no training examples".into()));
    }
    if params.epochs == 0 || params.batch_size == 0 {
        return Err(TrainError::Params(
            "epochs and batch size must be at least 1".into(),
        ));
    }
    if !(params.learning_rate.is_finite() && params.learning_rate > 0.0) {
        return Err(TrainError::Params(format!(
            "learning rate {} must be a positive number",
            params.learning_rate
        )));
    }
    let (n_mfcc, frames) = (features.mfcc.n_mfcc, features.frames);
    check_shapes(&train.features, n_mfcc, frames)?;
    check_shapes(&test.features, n_mfcc, frames)?;

    let device = Device::default().autodiff();
    device.seed(params.seed);
    let values: Vec<&[f32]> = train.features.iter().map(|f| f.values.as_slice()).collect();
    let standardisation = Standardisation::fit(&values, n_mfcc, frames);
    let mut model = TapCnn::new(classes.len(), &standardisation, &device);
    let mut optimiser = AdamConfig::new().init();
    let loss_fn = CrossEntropyLossConfig::new().init(&device);
    let mut rng = ChaCha8Rng::seed_from_u64(params.seed);
    let mut order: Vec<usize> = (0..train.features.len()).collect();
    let mut last_accuracy = None;
    for epoch in 1..=params.epochs {
        // Cosine annealing: the full rate at first, falling smoothly towards zero, so the last
        // epochs settle instead of jumping between minima.
        let progress = (epoch - 1) as f64 / params.epochs as f64;
        let learning_rate =
            params.learning_rate * 0.5 * (1.0 + (std::f64::consts::PI * progress).cos());
        order.shuffle(&mut rng);
        let mut loss_sum = 0.0;
        let mut batches = 0usize;
        for batch in order.chunks(params.batch_size) {
            let input = batch_tensor(
                batch.iter().map(|&i| &train.features[i]),
                n_mfcc,
                frames,
                &device,
            );
            let targets: Vec<i64> = batch.iter().map(|&i| train.labels[i] as i64).collect();
            let targets =
                Tensor::<1, Int>::from_data(TensorData::new(targets, [batch.len()]), &device);
            let logits = model.forward(input);
            let loss = loss_fn.forward(logits, targets);
            loss_sum += loss.clone().into_scalar::<f32>() as f64;
            batches += 1;
            let gradients = GradientsParams::from_grads(loss.backward(), &model);
            model = optimiser.step(learning_rate, model, gradients);
            on_batch();
        }
        let test_accuracy = if test.features.is_empty() {
            None
        } else {
            Some(accuracy(&model.valid(), test, n_mfcc, frames))
        };
        last_accuracy = test_accuracy;
        on_epoch(&EpochReport {
            epoch,
            epochs: params.epochs,
            train_loss: loss_sum / batches.max(1) as f64,
            test_accuracy,
        });
    }

    let model = model.valid();
    let sample = Tensor::<4>::zeros([1, 1, n_mfcc, frames], &Device::default());
    let exported = OnnxExporter::new()
        .export(&model, sample, TapCnn::forward)
        .map_err(|e| TrainError::Export(e.to_string()))?;
    let count = |set: &FeatureSet| {
        let mut counts = vec![0usize; classes.len()];
        for &label in &set.labels {
            counts[label] += 1;
        }
        counts
    };
    let info = ModelInfo {
        classes: classes.to_vec(),
        features,
        training: TrainingSummary {
            data: data_name.to_string(),
            train_clips: count(train),
            test_clips: count(test),
            epochs: params.epochs,
            batch_size: params.batch_size,
            learning_rate: params.learning_rate,
            seed: params.seed,
            test_accuracy: last_accuracy.unwrap_or(f64::NAN),
            trainer: format!("tapmap-train {}", env!("CARGO_PKG_VERSION")),
        },
    };
    let onnx = with_metadata(exported.as_bytes(), &info)?;
    Ok(Trained { model, onnx, info })
}

fn check_shapes(features: &[Features], n_mfcc: usize, frames: usize) -> Result<(), TrainError> {
    match features
        .iter()
        .find(|f| f.n_mfcc != n_mfcc || f.frames != frames)
    {
        Some(f) => Err(TrainError::Data(format!(
            "features of {} × {}, expected {n_mfcc} × {frames}",
            f.n_mfcc, f.frames
        ))),
        None => Ok(()),
    }
}

fn batch_tensor<'a>(
    features: impl Iterator<Item = &'a Features>,
    n_mfcc: usize,
    frames: usize,
    device: &Device,
) -> Tensor<4> {
    let mut values = Vec::new();
    let mut batch = 0;
    for f in features {
        values.extend_from_slice(&f.values);
        batch += 1;
    }
    Tensor::<4>::from_data(TensorData::new(values, [batch, 1, n_mfcc, frames]), device)
}

/// Logits of one clip from the burn model (the reference the ONNX engines are checked against).
pub fn logits(model: &TapCnn, features: &Features) -> Vec<f32> {
    let device = Device::default();
    let input = batch_tensor(
        std::iter::once(features),
        features.n_mfcc,
        features.frames,
        &device,
    );
    model
        .forward(input)
        .into_data()
        .as_slice::<f32>()
        .map(<[f32]>::to_vec)
        .unwrap_or_default()
}

fn accuracy(model: &TapCnn, set: &FeatureSet, n_mfcc: usize, frames: usize) -> f64 {
    let device = Device::default();
    let mut correct = 0usize;
    let indices: Vec<usize> = (0..set.features.len()).collect();
    for batch in indices.chunks(64) {
        let input = batch_tensor(
            batch.iter().map(|&i| &set.features[i]),
            n_mfcc,
            frames,
            &device,
        );
        let predicted = model.forward(input).argmax(1).into_data();
        let predicted: Vec<i64> = predicted
            .convert::<i64>()
            .as_slice::<i64>()
            .map(<[i64]>::to_vec)
            .unwrap_or_default();
        correct += batch
            .iter()
            .zip(&predicted)
            .filter(|(&i, &p)| p as usize == set.labels[i])
            .count();
    }
    correct as f64 / set.features.len().max(1) as f64
}
