//! The denoiser service's algorithm: the paper's active noise reduction (Section III-B).

pub mod nlms;

pub use nlms::{Denoised, Nlms, NlmsParams};
