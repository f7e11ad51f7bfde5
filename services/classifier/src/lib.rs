//! The classifier service's algorithms: the paper's features (Section IV-2, MFCC exactly as
//! librosa computes them, [`mfcc`]), the way a recording becomes the model's input ([`input`]),
//! the model file's metadata ([`model`]) and the CNN run from ONNX ([`inference`]).

pub mod inference;
pub mod input;
pub mod mfcc;
pub mod model;
pub mod service;

pub use inference::{Backend, CnnModel, Prediction};
pub use mfcc::{Features, Mfcc, MfccError, MfccSettings};
pub use model::{FeatureSettings, ModelError, ModelInfo};
