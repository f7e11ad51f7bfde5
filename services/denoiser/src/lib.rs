//! The denoiser service and its algorithm: the paper's active noise reduction (Section III-B),
//! [`nlms`], run on each tap's clip by [`service`].

pub mod nlms;
pub mod service;

pub use nlms::{Denoised, Nlms, NlmsError, NlmsParams};
