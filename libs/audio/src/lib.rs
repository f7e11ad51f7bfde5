//! The paper's signal processing, with no network in it: tap clips as the acoustic pipeline
//! handles them (22 050 Hz, 22 528 samples = 45 MFCC frames; front microphone near the tapper,
//! rear near the noise), WAV files read and written with an error that says what is wrong with
//! them ([`wav`]), any recording (WAV, FLAC, Ogg/Vorbis, any rate) fitted to that clip the one way
//! every command reads files ([`recording`], with the shared [`resample`]r), the taps of a long
//! recording ([`onsets`]), tapping sound synthesis ([`synth`]), the active noise reduction of Section
//! III-B ([`nlms`]) and the features of Section IV-2, MFCC exactly as librosa computes them
//! ([`mfcc`]).

pub mod kernels;
pub mod mfcc;
pub mod nlms;
pub mod onsets;
pub mod recording;
pub mod resample;
pub mod synth;
pub mod wav;

pub use mfcc::{Features, Mfcc, MfccError, MfccSettings};
pub use nlms::{Denoised, Nlms, NlmsError, NlmsParams};
pub use recording::{read_audio, read_tap_recording, ChannelPick, Fitting, TapRecording};
pub use synth::{synthesise, Excitation, MicResponse, Recording, SynthParams, TapScene, Variation};
pub use tapmap_schemas::Material;
pub use wav::{read_wav, write_wav, Clip, WavError};

/// The classifier's sample rate.
pub const CLIP_SAMPLE_RATE_HZ: u32 = 22_050;
/// Samples per clip: 45 frames of 512 with librosa's centred STFT (1 + 22 528 / 512 = 45).
pub const CLIP_SAMPLES: usize = 22_528;
