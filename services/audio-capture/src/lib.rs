//! audio-capture, the tap head: on a tap request it fires the solenoid, records both
//! microphones (front near the tapper, rear near the noise), cuts the clip the classifier needs
//! (22 528 samples at 22 050 Hz: 45 MFCC frames), checks it for clipping and silence, and
//! delivers it down the tap pipeline ([`service`]).
//!
//! Backends ([`backend`]): the simulated tap head (the synthesised sound of what the simulator
//! says was hit), WAV replay from a folder, and (feature `alsa`) a two-channel sound card
//! through cpal. The solenoid ([`solenoid`]) is a GPIO line (feature `gpio`) or a serial
//! command (feature `serial`). Recordings at other rates are converted with a real resampler
//! ([`resample`]).

#[cfg(feature = "alsa")]
pub mod alsa;
pub mod backend;
pub mod clip;
/// The resampler every recording goes through (the tap head's captures and files alike).
pub use tapmap_audio::resample;
pub mod service;
pub mod solenoid;

pub use backend::{Capture, CaptureError, ReplayHead, SimulatedHead, TapHead};
pub use service::{run, CaptureArgs, SERVICE};
