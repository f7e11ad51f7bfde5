//! The classifier service's algorithms: the paper's features (Section IV-2, MFCC exactly as
//! librosa computes them). The CNN, the SVM baseline and the service come on top of these.

pub mod mfcc;

pub use mfcc::{Features, Mfcc, MfccSettings};
