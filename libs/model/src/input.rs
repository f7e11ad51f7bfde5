//! From a recording to the classifier's input, the same way at training and at inference:
//! the NLMS denoiser on a stereo (front, rear) recording when the model was trained so, the
//! first `clip_samples` samples of the front channel, then the MFCC.

use std::path::Path;

use tapmap_audio::{wav::check_clip, Clip, WavError};
use tapmap_audio::{Nlms, NlmsParams};

use crate::{metadata::FeatureSettings, Features, Mfcc, MfccError};

#[derive(Debug, thiserror::Error)]
pub enum InputError {
    #[error(transparent)]
    Wav(#[from] WavError),
    #[error("{path}: {reason}")]
    Unusable { path: String, reason: String },
    #[error("feature settings: {0}")]
    Settings(String),
}

/// Turns recordings into feature matrices for one model's settings.
#[derive(Debug)]
pub struct FeatureExtractor {
    settings: FeatureSettings,
    mfcc: Mfcc,
    nlms: NlmsParams,
}

impl FeatureExtractor {
    pub fn new(settings: FeatureSettings) -> Result<Self, InputError> {
        let mfcc = Mfcc::new(settings.mfcc).map_err(|e| InputError::Settings(e.to_string()))?;
        let frames = 1 + settings.clip_samples / settings.mfcc.hop.max(1);
        if frames != settings.frames {
            return Err(InputError::Settings(format!(
                "{} samples at hop {} give {frames} frames, not {}",
                settings.clip_samples, settings.mfcc.hop, settings.frames
            )));
        }
        Ok(Self {
            settings,
            mfcc,
            nlms: NlmsParams::default(),
        })
    }

    pub fn settings(&self) -> &FeatureSettings {
        &self.settings
    }

    /// The features of a recording read from `path` (named in errors). Stereo recordings are
    /// (front, rear); with `denoise` set, mono ones are refused, since the denoiser needs the
    /// rear microphone.
    pub fn from_clip(&self, path: &Path, clip: &Clip) -> Result<Features, InputError> {
        let channels = clip.channels.len();
        let wanted = if self.settings.denoise { Some(2) } else { None };
        check_clip(
            path,
            clip,
            self.settings.mfcc.sample_rate_hz,
            wanted,
            self.settings.clip_samples,
        )?;
        if channels == 0 || channels > 2 {
            return Err(InputError::Unusable {
                path: path.display().to_string(),
                reason: format!("{channels} channels; expected mono or stereo (front, rear)"),
            });
        }
        let n = self.settings.clip_samples;
        let front = &clip.channels[0][..n];
        let unusable = |reason: String| InputError::Unusable {
            path: path.display().to_string(),
            reason,
        };
        if self.settings.denoise {
            let rear = &clip.channels[1][..n];
            let mut nlms = Nlms::new(self.nlms).map_err(|e| unusable(e.to_string()))?;
            let denoised = nlms
                .process(front, rear)
                .map_err(|e| unusable(e.to_string()))?;
            self.from_samples(&denoised.samples)
                .map_err(|e| unusable(e.to_string()))
        } else {
            self.from_samples(front)
                .map_err(|e| unusable(e.to_string()))
        }
    }

    /// The features of samples that are already clean (the denoiser service's output); the
    /// first `clip_samples` are used.
    pub fn from_samples(&self, samples: &[f32]) -> Result<Features, MfccError> {
        let n = self.settings.clip_samples.min(samples.len());
        if n < self.settings.clip_samples {
            return Err(MfccError::TooShort {
                found: samples.len(),
                needed: self.settings.clip_samples,
            });
        }
        self.mfcc.compute(&samples[..n])
    }
}
