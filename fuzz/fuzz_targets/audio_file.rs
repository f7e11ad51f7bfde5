//! A WAV, FLAC or Ogg file read as every reader of recordings reads it: `read_wav`, `read_audio` (any
//! recording, resampled) and `read_tap_recording` (fitted to the classifier's clip).
#![no_main]

#[path = "files.rs"]
mod files;

use libfuzzer_sys::fuzz_target;
use tapmap_audio::recording::{read_audio, read_tap_recording, ChannelPick};

fuzz_target!(|bytes: &[u8]| {
    let path = files::write("clip.wav", bytes);
    let _ = tapmap_audio::wav::read_wav(&path);
    let _ = read_audio(&path);
    let _ = read_tap_recording(&path, ChannelPick::default());
});
