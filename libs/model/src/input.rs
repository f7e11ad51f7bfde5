//! From a recording to the classifier's input, the same way at training and at inference:
//! the file read and fitted to one tap ([`tapmap_audio::recording`]: any format and rate, the
//! front and rear microphones picked by channel, padded or cut at the tap), the NLMS denoiser
//! when the model was trained so and the file has a rear microphone, then the MFCC.

use std::{
    collections::BTreeSet,
    path::{Path, PathBuf},
};

use tapmap_audio::{
    read_tap_recording, wav::check_clip, ChannelPick, Clip, Fitting, TapRecording, WavError,
};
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
    channels: ChannelPick,
}

/// What reading a set of files did to them, said once for the whole set rather than per file.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct ReadingNotes {
    pub files: usize,
    /// Files with no rear microphone (classified without the denoiser).
    pub mono: usize,
    /// Files of which more than half of the clip is padding.
    pub mostly_padding: Vec<PathBuf>,
    /// Files longer than a clip, cut at their tap.
    pub cut: usize,
    /// Files shorter than a clip, padded at the end.
    pub padded: usize,
    /// The rates resampled from.
    pub resampled_from: BTreeSet<u32>,
}

impl ReadingNotes {
    pub fn add(&mut self, path: &Path, fitting: &Fitting) {
        self.files += 1;
        self.mono += usize::from(fitting.mono);
        self.cut += usize::from(fitting.cut);
        self.padded += usize::from(fitting.padded > 0);
        if fitting.mostly_padding() {
            self.mostly_padding.push(path.to_path_buf());
        }
        if fitting.source_rate_hz != tapmap_audio::CLIP_SAMPLE_RATE_HZ {
            self.resampled_from.insert(fitting.source_rate_hz);
        }
    }

    /// Adds another set's notes to these.
    pub fn merge(&mut self, other: ReadingNotes) {
        self.files += other.files;
        self.mono += other.mono;
        self.cut += other.cut;
        self.padded += other.padded;
        self.mostly_padding.extend(other.mostly_padding);
        self.resampled_from.extend(other.resampled_from);
    }

    /// One line per thing worth saying; nothing when every file was a clip as it is.
    pub fn lines(&self, denoise: bool) -> Vec<String> {
        let mut lines = Vec::new();
        if !self.resampled_from.is_empty() {
            let rates: Vec<String> = self
                .resampled_from
                .iter()
                .map(|r| format!("{r} Hz"))
                .collect();
            lines.push(format!("resampled to 22050 Hz from {}", rates.join(", ")));
        }
        if self.cut > 0 {
            lines.push(format!(
                "{} of {} files cut to one tap at its onset",
                self.cut, self.files
            ));
        }
        if self.padded > 0 {
            lines.push(format!(
                "{} of {} files padded with zeros to {} samples",
                self.padded,
                self.files,
                tapmap_audio::CLIP_SAMPLES
            ));
        }
        if !self.mostly_padding.is_empty() {
            let first = self.mostly_padding[0].display();
            lines.push(format!(
                "warning: {} file(s) are more than half padding (shorter than 0.51 s; e.g. {first}): are they whole taps?",
                self.mostly_padding.len()
            ));
        }
        if denoise && self.mono > 0 {
            lines.push(format!(
                "{} of {} files are mono: no rear microphone, so no denoising for them",
                self.mono, self.files
            ));
        }
        lines
    }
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
            channels: ChannelPick::default(),
        })
    }

    /// Which channels of the files are the front and the rear microphone.
    pub fn with_channels(mut self, channels: ChannelPick) -> Self {
        self.channels = channels;
        self
    }

    /// The features of the recording in `path`, read and fitted the one way every command
    /// reads files, and what fitting it did.
    pub fn from_file(&self, path: &Path) -> Result<(Features, Fitting), InputError> {
        let recording = self.read(path)?;
        let features = self.from_clip(path, &recording.clip)?;
        Ok((features, recording.fitting))
    }

    /// The recording in `path` read and fitted to one tap clip (front, and rear if any), as
    /// [`FeatureExtractor::from_file`] reads it.
    pub fn read(&self, path: &Path) -> Result<TapRecording, InputError> {
        Ok(read_tap_recording(path, self.channels)?)
    }

    pub fn settings(&self) -> &FeatureSettings {
        &self.settings
    }

    /// The features of a clip at the classifier's rate (`path` names it in errors): channel 0
    /// the front microphone, channel 1 (if any) the rear. With `denoise` set, a stereo clip is
    /// denoised; a mono one has no rear microphone and is used as it is.
    pub fn from_clip(&self, path: &Path, clip: &Clip) -> Result<Features, InputError> {
        let channels = clip.channels.len();
        check_clip(
            path,
            clip,
            self.settings.mfcc.sample_rate_hz,
            None,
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
        if self.settings.denoise && channels == 2 {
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
