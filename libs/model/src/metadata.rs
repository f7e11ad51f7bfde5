//! What a tapmap model file carries beside its graph: the class names (in output order), the
//! feature settings it was trained with and a summary of its training data. They are ONNX
//! `metadata_props` entries (`tapmap.*`, JSON values), so any ONNX tool shows them, and a
//! model is never run on features it was not trained for.
//!
//! The entries are read and written with `prost` on a two-field view of ONNX's `ModelProto`
//! (field 14, `metadata_props`): decoding skips every other field, and appending encoded
//! entries to a serialised model is a protobuf merge, which keeps the graph bytes untouched.

use prost::Message;
use serde::{Deserialize, Serialize};
use sha2::{Digest, Sha256};

use crate::MfccSettings;

/// Version of the metadata layout below.
pub const METADATA_FORMAT: u32 = 1;

const KEY_FORMAT: &str = "tapmap.format";
const KEY_CLASSES: &str = "tapmap.classes";
const KEY_FEATURES: &str = "tapmap.features";
const KEY_TRAINING: &str = "tapmap.training";

#[derive(Debug, thiserror::Error)]
pub enum ModelError {
    #[error("{path}: cannot read: {source}")]
    Read {
        path: String,
        source: std::io::Error,
    },
    #[error("{path}: not an ONNX model: {reason}")]
    NotOnnx { path: String, reason: String },
    #[error(
        "{path}: not a tapmap model: metadata {key:?} is missing (train it with `tapmap train`)"
    )]
    MissingMetadata { path: String, key: &'static str },
    #[error("{path}: metadata {key:?} is unreadable: {reason}")]
    BadMetadata {
        path: String,
        key: &'static str,
        reason: String,
    },
    #[error("{path}: {reason}")]
    Unsupported { path: String, reason: String },
    #[error("inference backend: {0}")]
    Backend(String),
    #[error("model {model_id}: {reason}")]
    Inference { model_id: String, reason: String },
}

/// How the classifier's input is made from a recording.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct FeatureSettings {
    /// The MFCC's settings (written beside the others in the model's JSON).
    #[serde(flatten)]
    pub mfcc: MfccSettings,
    /// Samples cut from the start of each recording.
    pub clip_samples: usize,
    /// MFCC frames of one clip (1 + clip_samples / hop).
    pub frames: usize,
    /// Whether stereo recordings (front, rear) go through the NLMS denoiser first.
    pub denoise: bool,
}

impl FeatureSettings {
    /// The paper's input: 40 MFCC × 45 frames of 22 528 samples at 22 050 Hz, denoised.
    pub fn paper() -> Self {
        let mfcc = MfccSettings::default();
        let clip_samples = tapmap_audio::CLIP_SAMPLES;
        Self {
            mfcc,
            clip_samples,
            frames: 1 + clip_samples / mfcc.hop,
            denoise: true,
        }
    }

    /// Values in one input (`n_mfcc × frames`).
    pub fn input_len(&self) -> usize {
        self.mfcc.n_mfcc * self.frames
    }
}

/// What the model was trained on, for the model card and `tapmap eval`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TrainingSummary {
    /// The data folder's name (not its full path).
    pub data: String,
    /// Clips per class in the training split, in class order.
    pub train_clips: Vec<usize>,
    /// Clips per class in the held-out split, in class order.
    pub test_clips: Vec<usize>,
    pub epochs: usize,
    pub batch_size: usize,
    pub learning_rate: f64,
    pub seed: u64,
    /// Accuracy on the held-out split of the model as written (the best epoch's).
    pub test_accuracy: f64,
    /// The tapmap version that trained it.
    pub trainer: String,
    /// Augmented copies trained on besides the clips (0 for models from before augmentation).
    #[serde(default)]
    pub augmented_clips: usize,
    /// Clips per class set aside from training to pick the best epoch (empty: none).
    #[serde(default)]
    pub validation_clips: Vec<usize>,
    /// The epoch written (the best on the validation clips; the last without them).
    #[serde(default)]
    pub best_epoch: Option<usize>,
    #[serde(default)]
    pub validation_accuracy: Option<f64>,
    /// The model it was fine-tuned from (its id), if any.
    #[serde(default)]
    pub init: Option<String>,
}

/// Everything a tapmap model file says about itself.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ModelInfo {
    /// Class names in the order of the model's outputs.
    pub classes: Vec<String>,
    pub features: FeatureSettings,
    pub training: TrainingSummary,
}

/// `metadata_props` only; prost skips the graph and every other field when decoding.
#[derive(Clone, PartialEq, prost::Message)]
struct ModelProtoMetadata {
    #[prost(message, repeated, tag = "14")]
    metadata_props: Vec<StringStringEntry>,
}

#[derive(Clone, PartialEq, prost::Message)]
struct StringStringEntry {
    #[prost(string, tag = "1")]
    key: String,
    #[prost(string, tag = "2")]
    value: String,
}

/// Adds the tapmap metadata to a serialised ONNX model.
pub fn with_metadata(onnx: &[u8], info: &ModelInfo) -> Result<Vec<u8>, ModelError> {
    let entries = vec![
        (KEY_FORMAT, METADATA_FORMAT.to_string()),
        (KEY_CLASSES, to_json(KEY_CLASSES, &info.classes)?),
        (KEY_FEATURES, to_json(KEY_FEATURES, &info.features)?),
        (KEY_TRAINING, to_json(KEY_TRAINING, &info.training)?),
    ];
    let metadata = ModelProtoMetadata {
        metadata_props: entries
            .into_iter()
            .map(|(key, value)| StringStringEntry {
                key: key.to_string(),
                value,
            })
            .collect(),
    };
    let mut bytes = onnx.to_vec();
    metadata
        .encode(&mut bytes)
        .map_err(|e| ModelError::BadMetadata {
            path: "(new model)".into(),
            key: KEY_FORMAT,
            reason: e.to_string(),
        })?;
    Ok(bytes)
}

/// Reads the tapmap metadata of a serialised model (`path` names it in errors).
pub fn read_metadata(onnx: &[u8], path: &str) -> Result<ModelInfo, ModelError> {
    let metadata = ModelProtoMetadata::decode(onnx).map_err(|e| ModelError::NotOnnx {
        path: path.to_string(),
        reason: e.to_string(),
    })?;
    let get = |key: &'static str| -> Result<&str, ModelError> {
        metadata
            .metadata_props
            .iter()
            .rev()
            .find(|entry| entry.key == key)
            .map(|entry| entry.value.as_str())
            .ok_or(ModelError::MissingMetadata {
                path: path.to_string(),
                key,
            })
    };
    let bad = |key: &'static str, reason: String| ModelError::BadMetadata {
        path: path.to_string(),
        key,
        reason,
    };
    let format: u32 = get(KEY_FORMAT)?
        .parse()
        .map_err(|e: std::num::ParseIntError| bad(KEY_FORMAT, e.to_string()))?;
    if format != METADATA_FORMAT {
        return Err(ModelError::Unsupported {
            path: path.to_string(),
            reason: format!("metadata format {format}; this tapmap reads format {METADATA_FORMAT}"),
        });
    }
    let classes: Vec<String> =
        serde_json::from_str(get(KEY_CLASSES)?).map_err(|e| bad(KEY_CLASSES, e.to_string()))?;
    if classes.len() < 2 {
        return Err(bad(
            KEY_CLASSES,
            "a classifier needs at least two classes".into(),
        ));
    }
    let features: FeatureSettings =
        serde_json::from_str(get(KEY_FEATURES)?).map_err(|e| bad(KEY_FEATURES, e.to_string()))?;
    let training: TrainingSummary =
        serde_json::from_str(get(KEY_TRAINING)?).map_err(|e| bad(KEY_TRAINING, e.to_string()))?;
    Ok(ModelInfo {
        classes,
        features,
        training,
    })
}

/// A short id for a model: its file stem and the first 12 hex digits of its SHA-256, so maps
/// made by different models (or retrained ones under the same name) can be told apart.
pub fn model_id(stem: &str, onnx: &[u8]) -> String {
    let digest = Sha256::digest(onnx);
    let hex: String = digest.iter().take(6).map(|b| format!("{b:02x}")).collect();
    format!("{stem}@{hex}")
}

fn to_json<T: Serialize>(key: &'static str, value: &T) -> Result<String, ModelError> {
    serde_json::to_string(value).map_err(|e| ModelError::BadMetadata {
        path: "(new model)".into(),
        key,
        reason: e.to_string(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn info() -> ModelInfo {
        ModelInfo {
            classes: vec!["metal".into(), "wood".into()],
            features: FeatureSettings::paper(),
            training: TrainingSummary {
                data: "set".into(),
                train_clips: vec![7, 7],
                test_clips: vec![3, 3],
                epochs: 2,
                batch_size: 4,
                learning_rate: 1e-3,
                seed: 9,
                test_accuracy: 0.5,
                trainer: "test".into(),
                augmented_clips: 28,
                validation_clips: vec![1, 1],
                best_epoch: Some(2),
                validation_accuracy: Some(1.0),
                init: None,
            },
        }
    }

    #[test]
    fn metadata_round_trips_and_leaves_the_model_bytes_in_front() {
        // A stand-in ModelProto: ir_version (field 1) = 8, then a graph (field 7) of 3 bytes.
        let model = [0x08, 0x08, 0x3a, 0x03, 1, 2, 3];
        let with = with_metadata(&model, &info()).unwrap();
        assert_eq!(&with[..model.len()], &model);
        assert_eq!(read_metadata(&with, "m.onnx").unwrap(), info());
    }

    #[test]
    fn a_plain_onnx_model_is_refused_by_name() {
        let err = read_metadata(&[0x08, 0x08], "plain.onnx").unwrap_err();
        assert!(
            err.to_string().contains("plain.onnx") && err.to_string().contains("tapmap.format"),
            "{err}"
        );
        let err = read_metadata(b"not protobuf at all \xff\xff\xff", "x.onnx").unwrap_err();
        assert!(matches!(err, ModelError::NotOnnx { .. }), "{err}");
    }

    #[test]
    fn model_ids_follow_the_content() {
        assert_ne!(model_id("m", b"a"), model_id("m", b"b"));
        assert!(model_id("tapmap-default", b"a").starts_with("tapmap-default@"));
    }
}
