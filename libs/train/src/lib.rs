//! Training and evaluation of tap classifiers, the tools a researcher uses on their own
//! recordings: [`dataset`] (a folder of `<class>/*.wav`), the paper's CNN ([`cnn`], trained by
//! [`train`] and exported to ONNX), the SVM baseline ([`svm`]) and the scores ([`eval`]).

pub mod augment;
pub mod cnn;
pub mod dataset;
pub mod eval;
pub mod svm;
pub mod train;

pub use cnn::InitModel;
pub use dataset::{DataSet, Example, FeatureSet};
pub use eval::Evaluation;
pub use train::{train, EpochReport, TrainParams, Trained, TrainingSets, FINE_TUNE_LEARNING_RATE};

#[derive(Debug, thiserror::Error)]
pub enum TrainError {
    #[error("data set: {0}")]
    Data(String),
    #[error(transparent)]
    Wav(#[from] tapmap_audio::WavError),
    #[error(transparent)]
    Input(#[from] tapmap_model::input::InputError),
    #[error(transparent)]
    Model(#[from] tapmap_model::metadata::ModelError),
    #[error("training parameters: {0}")]
    Params(String),
    #[error("ONNX export: {0}")]
    Export(String),
    #[error("SVM: {0}")]
    Svm(String),
    #[error("cannot write {0}")]
    Output(String),
}
