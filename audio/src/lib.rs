//! Tap clips as the acoustic pipeline handles them: the paper's clip format (22 050 Hz, 22 528
//! samples = 45 MFCC frames; front microphone near the tapper, rear near the noise) and WAV
//! files read and written with an error that says what is wrong with them.

pub mod synth;
pub mod wav;

pub use synth::{synthesise, Recording, SynthParams, TapScene};
pub use tapmap_schemas::Material;
pub use wav::{read_wav, write_wav, Clip, WavError};

/// The classifier's sample rate.
pub const CLIP_SAMPLE_RATE_HZ: u32 = 22_050;
/// Samples per clip: 45 frames of 512 with librosa's centred STFT (1 + 22 528 / 512 = 45).
pub const CLIP_SAMPLES: usize = 22_528;
