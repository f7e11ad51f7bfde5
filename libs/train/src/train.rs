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
    augment::SpecAugment,
    cnn::{InitModel, Standardisation, TapCnn},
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
    /// Masks applied to every training example each time it is drawn (off by default).
    pub spec_augment: SpecAugment,
    /// Every epoch draws as many examples of each class as the largest class has (the smaller
    /// ones repeated), so a class with few clips is not drowned.
    pub balance: bool,
}

impl Default for TrainParams {
    fn default() -> Self {
        Self {
            epochs: 60,
            batch_size: 32,
            learning_rate: 1e-3,
            seed: 1,
            spec_augment: SpecAugment::OFF,
            balance: true,
        }
    }
}

/// The learning rate of fine-tuning (`--init`) unless one is given: lower than from scratch,
/// so the trained convolutions are adjusted rather than overwritten.
pub const FINE_TUNE_LEARNING_RATE: f64 = 3e-4;

/// What a model is trained and measured on.
#[derive(Debug, Clone, Copy)]
pub struct TrainingSets<'a> {
    /// The training clips as recorded.
    pub train: &'a FeatureSet,
    /// Augmented copies of the training clips (trained on alongside them).
    pub augmented: &'a FeatureSet,
    /// Clips set aside to pick the best epoch (empty: the last epoch is kept).
    pub validation: &'a FeatureSet,
    /// Held-out clips, scored at the end (and each epoch, for the log).
    pub test: &'a FeatureSet,
}

/// Where training stands after one epoch.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EpochReport {
    pub epoch: usize,
    pub epochs: usize,
    pub train_loss: f64,
    /// Accuracy on the validation clips (None when there are none).
    pub validation_accuracy: Option<f64>,
    /// Whether this epoch is the best so far on the validation clips (and so kept).
    pub best: bool,
    /// Accuracy on the held-out split (None when it is empty).
    pub test_accuracy: Option<f64>,
}

/// A trained model: the burn module and its ONNX bytes with metadata.
pub struct Trained {
    pub model: TapCnn,
    pub onnx: Vec<u8>,
    pub info: ModelInfo,
}

/// Trains on `sets.train` and its augmented copies (from `init`'s weights when given, else
/// from random ones), keeps the epoch that is best on `sets.validation`, reports each epoch,
/// measures on `sets.test`, and exports. `on_batch` is called after every batch (for a
/// progress bar).
#[allow(clippy::too_many_arguments)]
pub fn train(
    classes: &[String],
    features: FeatureSettings,
    sets: TrainingSets<'_>,
    init: Option<&InitModel>,
    params: &TrainParams,
    data_name: &str,
    mut on_batch: impl FnMut(),
    mut on_epoch: impl FnMut(&EpochReport),
) -> Result<Trained, TrainError> {
    let TrainingSets {
        train,
        augmented,
        validation,
        test,
    } = sets;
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
    for set in [train, augmented, validation, test] {
        check_shapes(&set.features, n_mfcc, frames)?;
    }

    let device = Device::default().autodiff();
    device.seed(params.seed);
    let mut model = match init {
        Some(init) => TapCnn::from_init(init, classes, n_mfcc, &device)
            .map_err(|reason| TrainError::Params(format!("--init {}: {reason}", init.id)))?,
        None => {
            let values: Vec<&[f32]> = train.features.iter().map(|f| f.values.as_slice()).collect();
            let standardisation = Standardisation::fit(&values, n_mfcc, frames);
            TapCnn::new(classes.len(), &standardisation, &device)
        }
    };
    let fill = model.input_mean();
    let mut optimiser = AdamConfig::new().init();
    let loss_fn = CrossEntropyLossConfig::new().init(&device);
    let mut rng = ChaCha8Rng::seed_from_u64(params.seed);
    // Every training example: the clips, then their copies.
    let examples: Vec<(&Features, usize)> = train
        .features
        .iter()
        .zip(&train.labels)
        .chain(augmented.features.iter().zip(&augmented.labels))
        .map(|(f, &label)| (f, label))
        .collect();
    let mut best: Option<(f64, f64, usize, TapCnn)> = None;
    for epoch in 1..=params.epochs {
        // Cosine annealing: the full rate at first, falling smoothly towards zero, so the last
        // epochs settle instead of jumping between minima.
        let progress = (epoch - 1) as f64 / params.epochs as f64;
        let learning_rate =
            params.learning_rate * 0.5 * (1.0 + (std::f64::consts::PI * progress).cos());
        let order = epoch_order(&examples, classes.len(), params.balance, &mut rng);
        let mut loss_sum = 0.0;
        let mut batches = 0usize;
        for batch in order.chunks(params.batch_size) {
            let mut values = Vec::with_capacity(batch.len() * n_mfcc * frames);
            for &i in batch {
                let start = values.len();
                values.extend_from_slice(&examples[i].0.values);
                params
                    .spec_augment
                    .apply(&mut values[start..], &fill, frames, &mut rng);
            }
            let input = Tensor::<4>::from_data(
                TensorData::new(values, [batch.len(), 1, n_mfcc, frames]),
                &device,
            );
            let targets: Vec<i64> = batch.iter().map(|&i| examples[i].1 as i64).collect();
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
        // The epoch's model without autodiff, made once for scoring (and kept if it is best).
        let valid = model.valid();
        let score = |set: &FeatureSet| {
            (!set.features.is_empty()).then(|| scores(&valid, set, n_mfcc, frames))
        };
        let validation_scores = score(validation);
        // The best epoch: the highest validation accuracy, then the lowest validation loss.
        let is_best = match (validation_scores, &best) {
            (None, _) => false,
            (Some(_), None) => true,
            (Some((accuracy, loss)), Some((best_accuracy, best_loss, _, _))) => {
                accuracy > *best_accuracy || (accuracy == *best_accuracy && loss < *best_loss)
            }
        };
        let test_accuracy = score(test).map(|(a, _)| a);
        if let (true, Some((accuracy, loss))) = (is_best, validation_scores) {
            best = Some((accuracy, loss, epoch, valid));
        }
        on_epoch(&EpochReport {
            epoch,
            epochs: params.epochs,
            train_loss: loss_sum / batches.max(1) as f64,
            validation_accuracy: validation_scores.map(|(a, _)| a),
            best: is_best,
            test_accuracy,
        });
    }

    let (model, best_epoch, validation_accuracy) = match best {
        Some((accuracy, _, epoch, model)) => (model, epoch, Some(accuracy)),
        None => (model.valid(), params.epochs, None),
    };
    let test_accuracy = if test.features.is_empty() {
        f64::NAN
    } else {
        scores(&model, test, n_mfcc, frames).0
    };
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
            test_accuracy,
            trainer: format!("tapmap-train {}", env!("CARGO_PKG_VERSION")),
            augmented_clips: augmented.features.len(),
            validation_clips: if validation.features.is_empty() {
                Vec::new()
            } else {
                count(validation)
            },
            best_epoch: Some(best_epoch),
            validation_accuracy,
            init: init.map(|i| i.id.clone()),
        },
    };
    let onnx = with_metadata(exported.as_bytes(), &info)?;
    Ok(Trained { model, onnx, info })
}

/// The order of one epoch's examples: all of them shuffled, or with `balance` every class
/// drawn as often as the largest one (each smaller class's examples in full passes, then a
/// random part of one more).
fn epoch_order(
    examples: &[(&Features, usize)],
    n_classes: usize,
    balance: bool,
    rng: &mut ChaCha8Rng,
) -> Vec<usize> {
    let mut order: Vec<usize> = if balance {
        let mut by_class: Vec<Vec<usize>> = vec![Vec::new(); n_classes];
        for (i, (_, label)) in examples.iter().enumerate() {
            if let Some(class) = by_class.get_mut(*label) {
                class.push(i);
            }
        }
        let largest = by_class.iter().map(Vec::len).max().unwrap_or(0);
        let mut order = Vec::with_capacity(largest * n_classes);
        for mut class in by_class.into_iter().filter(|c| !c.is_empty()) {
            let mut drawn = 0;
            while drawn < largest {
                class.shuffle(rng);
                let take = (largest - drawn).min(class.len());
                order.extend_from_slice(&class[..take]);
                drawn += take;
            }
        }
        order
    } else {
        (0..examples.len()).collect()
    };
    order.shuffle(rng);
    order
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

/// Accuracy and mean cross-entropy of `model` on `set`.
fn scores(model: &TapCnn, set: &FeatureSet, n_mfcc: usize, frames: usize) -> (f64, f64) {
    let device = Device::default();
    let mut correct = 0usize;
    let mut loss_sum = 0.0f64;
    let indices: Vec<usize> = (0..set.features.len()).collect();
    for batch in indices.chunks(64) {
        let input = batch_tensor(
            batch.iter().map(|&i| &set.features[i]),
            n_mfcc,
            frames,
            &device,
        );
        let logits = model.forward(input).into_data();
        let logits: Vec<f32> = logits.try_to_vec::<f32>().unwrap_or_default();
        let n_classes = logits.len() / batch.len().max(1);
        for (row, &i) in logits.chunks(n_classes.max(1)).zip(batch) {
            let probabilities = tapmap_model::inference::softmax(row);
            let label = set.labels[i];
            if tapmap_model::inference::argmax(row) == label {
                correct += 1;
            }
            loss_sum -= f64::from(probabilities.get(label).copied().unwrap_or(0.0).max(1e-12)).ln();
        }
    }
    let n = set.features.len().max(1) as f64;
    (correct as f64 / n, loss_sum / n)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_balanced_epoch_draws_every_class_as_often_as_the_largest() {
        let features = Features {
            n_mfcc: 1,
            frames: 1,
            values: vec![0.0],
        };
        // Class 0: 2 examples, class 1: 7, class 2: 3.
        let labels = [0, 0, 1, 1, 1, 1, 1, 1, 1, 2, 2, 2];
        let examples: Vec<(&Features, usize)> = labels.iter().map(|&l| (&features, l)).collect();
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let order = epoch_order(&examples, 3, true, &mut rng);
        let mut counts = [0usize; 3];
        let mut drawn = vec![0usize; examples.len()];
        for &i in &order {
            counts[examples[i].1] += 1;
            drawn[i] += 1;
        }
        assert_eq!(counts, [7, 7, 7]);
        // Every example is drawn, the small classes' as evenly as can be.
        assert!(drawn[2..9].iter().all(|&d| d == 1), "{drawn:?}");
        assert!(
            drawn[..2].iter().all(|&d| (3..=4).contains(&d)),
            "{drawn:?}"
        );
        assert!(
            drawn[9..].iter().all(|&d| (2..=3).contains(&d)),
            "{drawn:?}"
        );
        let plain = epoch_order(&examples, 3, false, &mut rng);
        let mut sorted = plain.clone();
        sorted.sort_unstable();
        assert_eq!(sorted, (0..examples.len()).collect::<Vec<_>>());
    }
}
