//! The classifier's model, with no network in it: the model file's metadata (classes, the
//! feature settings it was trained with, a training summary: [`metadata`]), the CNN run from
//! ONNX ([`inference`]) and the way a recording becomes the model's input ([`input`]: NLMS and
//! MFCC from `tapmap-audio`).

pub mod inference;
pub mod input;
pub mod metadata;
pub mod native;

pub use inference::{Backend, CnnModel, Prediction};
pub use metadata::{FeatureSettings, ModelError, ModelInfo};
pub use tapmap_audio::{Features, Mfcc, MfccError, MfccSettings};
