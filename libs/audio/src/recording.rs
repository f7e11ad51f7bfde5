//! A researcher's recordings, whatever they are, into the classifier's clip: the one path every
//! command that reads audio files takes (`features`, `train`, `eval`, `classify`, the replay tap
//! head), so they all agree.
//!
//! 1. **Decode**: WAV (8/16/24/32-bit integer, 32-bit float; any rate and channel count),
//!    FLAC and Ogg/Vorbis, all in pure Rust (hound for WAV, symphonia for the others).
//! 2. **Pick the microphones**: front and rear by channel index (`--front 0 --rear 1`); a mono
//!    file has no rear, so it is classified without the denoiser.
//! 3. **Resample** to 22 050 Hz with the tap head's resampler ([`crate::resample`]).
//! 4. **Fit to one tap**: a clip shorter than 22 528 samples is zero-padded at the end; a longer
//!    one is cut at the tap: the window starts [`PRE_ONSET_S`] before the onset found on the
//!    front channel.

use std::path::Path;

use crate::{read_wav, resample::resample, Clip, WavError, CLIP_SAMPLES, CLIP_SAMPLE_RATE_HZ};

/// The window starts this long before the tap's onset (5 ms: the attack is kept whole).
pub const PRE_ONSET_S: f64 = 0.005;

/// Which channels of a file are the front and the rear microphone.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ChannelPick {
    pub front: usize,
    /// `None`: the file has no rear microphone (no denoising).
    pub rear: Option<usize>,
}

impl Default for ChannelPick {
    /// Front on channel 0 and rear on channel 1, as tapmap records them.
    fn default() -> Self {
        Self {
            front: 0,
            rear: Some(1),
        }
    }
}

/// What fitting a recording to one tap did to it, for a warning.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Fitting {
    /// The file's own rate (the clip is at 22 050 Hz).
    pub source_rate_hz: u32,
    /// Zeros added at the end.
    pub padded: usize,
    /// Where the window starts in the resampled recording (0 when nothing was cut).
    pub cut_at: usize,
    /// The file had more samples than a clip and the window was placed at its onset.
    pub cut: bool,
    /// The file had only one usable channel: no rear microphone.
    pub mono: bool,
}

impl Fitting {
    /// More than half of the clip is padding: a short recording, likely not a whole tap.
    pub fn mostly_padding(&self) -> bool {
        self.padded * 2 > CLIP_SAMPLES
    }
}

/// A recording fitted to the classifier's clip: 22 050 Hz, [`CLIP_SAMPLES`] samples, channel 0
/// the front microphone and channel 1 (when there is one) the rear.
#[derive(Debug, Clone, PartialEq)]
pub struct TapRecording {
    pub clip: Clip,
    pub fitting: Fitting,
}

/// Decodes any supported file into f32 channels at its own rate.
pub fn read_audio(path: &Path) -> Result<Clip, WavError> {
    let mut magic = [0u8; 4];
    {
        use std::io::Read;
        let mut file = std::fs::File::open(path).map_err(|source| WavError::Open {
            path: path.to_owned(),
            source,
        })?;
        let read = file.read(&mut magic).map_err(|source| WavError::Open {
            path: path.to_owned(),
            source,
        })?;
        if read == 0 {
            return Err(WavError::Empty {
                path: path.to_owned(),
            });
        }
    }
    match &magic {
        b"RIFF" | b"RIFX" | b"RF64" => read_wav(path),
        b"fLaC" | b"OggS" => decode_with_symphonia(path),
        _ => match extension(path).as_deref() {
            Some("wav" | "wave") => read_wav(path),
            _ => Err(WavError::Corrupt {
                path: path.to_owned(),
                reason: "not a WAV, FLAC or Ogg/Vorbis file (its first bytes say otherwise)".into(),
            }),
        },
    }
}

fn extension(path: &Path) -> Option<String> {
    path.extension()
        .and_then(|e| e.to_str())
        .map(str::to_ascii_lowercase)
}

/// The file extensions [`read_audio`] takes (for scanning data set folders).
pub const AUDIO_EXTENSIONS: [&str; 5] = ["wav", "wave", "flac", "ogg", "oga"];

/// Whether `path` names a file [`read_audio`] would try.
pub fn is_audio_file(path: &Path) -> bool {
    path.is_file() && extension(path).is_some_and(|e| AUDIO_EXTENSIONS.contains(&e.as_str()))
}

fn decode_with_symphonia(path: &Path) -> Result<Clip, WavError> {
    use symphonia::core::{
        codecs::audio::AudioDecoderOptions,
        errors::Error as SymphoniaError,
        formats::{probe::Hint, FormatOptions, TrackType},
        io::MediaSourceStream,
        meta::MetadataOptions,
    };
    let corrupt = |reason: String| WavError::Corrupt {
        path: path.to_owned(),
        reason,
    };
    let file = std::fs::File::open(path).map_err(|source| WavError::Open {
        path: path.to_owned(),
        source,
    })?;
    let stream = MediaSourceStream::new(Box::new(file), Default::default());
    let mut hint = Hint::new();
    if let Some(extension) = extension(path) {
        hint.with_extension(&extension);
    }
    let mut format = symphonia::default::get_probe()
        .probe(
            &hint,
            stream,
            FormatOptions::default(),
            MetadataOptions::default(),
        )
        .map_err(|e| corrupt(format!("cannot read its container: {e}")))?;
    let track = format
        .default_track(TrackType::Audio)
        .ok_or_else(|| corrupt("holds no audio track".into()))?;
    let track_id = track.id;
    let declared_frames = track.num_frames;
    let params = track
        .codec_params
        .as_ref()
        .and_then(|p| p.audio())
        .ok_or_else(|| corrupt("its audio track has no codec parameters".into()))?;
    let mut decoder = symphonia::default::get_codecs()
        .make_audio_decoder(params, &AudioDecoderOptions::default())
        .map_err(|e| corrupt(format!("no decoder for its codec: {e}")))?;
    let mut interleaved: Vec<f32> = Vec::new();
    let mut block: Vec<f32> = Vec::new();
    let mut layout: Option<(u32, usize)> = None;
    loop {
        let packet = match format.next_packet() {
            Ok(Some(packet)) => packet,
            Ok(None) => break,
            // A stream that ends mid-packet: what was read is all there is.
            Err(SymphoniaError::IoError(e)) if e.kind() == std::io::ErrorKind::UnexpectedEof => {
                break
            }
            Err(e) => return Err(corrupt(format!("cannot read a packet: {e}"))),
        };
        if packet.track_id != track_id {
            continue;
        }
        let buffer = decoder
            .decode(&packet)
            .map_err(|e| corrupt(format!("cannot decode its audio: {e}")))?;
        let spec = buffer.spec();
        let this = (spec.rate(), spec.channels().count());
        match layout {
            None => layout = Some(this),
            Some(first) if first != this => {
                return Err(corrupt(format!(
                    "its stream changes from {} Hz × {} channels to {} Hz × {}",
                    first.0, first.1, this.0, this.1
                )))
            }
            Some(_) => {}
        }
        block.resize(buffer.samples_interleaved(), 0.0);
        buffer.copy_to_slice_interleaved(&mut block);
        interleaved.extend_from_slice(&block);
    }
    let Some((sample_rate_hz, channel_count)) = layout else {
        return Err(WavError::Empty {
            path: path.to_owned(),
        });
    };
    if channel_count == 0 || sample_rate_hz == 0 {
        return Err(corrupt(format!(
            "{channel_count} channels at {sample_rate_hz} Hz"
        )));
    }
    if interleaved.is_empty() {
        return Err(WavError::Empty {
            path: path.to_owned(),
        });
    }
    if let Some(reason) = crate::wav::unusable_sample(&interleaved) {
        return Err(corrupt(reason));
    }
    let frames = interleaved.len() / channel_count;
    // A stream that holds fewer samples than its header gives was cut or had frames dropped
    // (symphonia skips a frame whose checksum fails): a corrupt file, not a shorter recording.
    if let Some(declared) = declared_frames {
        if (frames as u64) < declared {
            return Err(corrupt(format!(
                "its audio ends after {frames} of the {declared} samples its header gives"
            )));
        }
    }
    let mut channels = vec![Vec::with_capacity(frames); channel_count];
    for frame in interleaved.chunks_exact(channel_count) {
        for (channel, sample) in channels.iter_mut().zip(frame) {
            channel.push(*sample);
        }
    }
    Ok(Clip {
        sample_rate_hz,
        channels,
    })
}

/// Errors of fitting a recording to a tap clip (beyond those of reading it).
fn unusable(path: &Path, reason: String) -> WavError {
    WavError::Corrupt {
        path: path.to_owned(),
        reason,
    }
}

/// The lowest and highest file rates taken: below 8 kHz there is nothing of a tap left above
/// 4 kHz; above 384 kHz is not a microphone.
pub const MIN_RATE_HZ: u32 = 8_000;
pub const MAX_RATE_HZ: u32 = 384_000;

/// Reads `path` and fits it to the classifier's clip (see the module's documentation).
pub fn read_tap_recording(path: &Path, pick: ChannelPick) -> Result<TapRecording, WavError> {
    let clip = read_audio(path)?;
    fit_tap_recording(path, clip, pick)
}

/// Fits a decoded recording to the classifier's clip; `path` names it in errors.
pub fn fit_tap_recording(
    path: &Path,
    mut clip: Clip,
    pick: ChannelPick,
) -> Result<TapRecording, WavError> {
    let count = clip.channels.len();
    if !(MIN_RATE_HZ..=MAX_RATE_HZ).contains(&clip.sample_rate_hz) {
        return Err(unusable(
            path,
            format!(
                "{} Hz; tapmap takes {MIN_RATE_HZ}–{MAX_RATE_HZ} Hz recordings",
                clip.sample_rate_hz
            ),
        ));
    }
    let missing = |microphone: &'static str, index: usize| WavError::MissingChannel {
        path: path.to_path_buf(),
        found: count,
        index,
        microphone,
    };
    if pick.front >= count {
        return Err(missing("front", pick.front));
    }
    // A mono file has no rear microphone; a file with channels has the one asked for.
    let rear = match pick.rear {
        Some(rear) if rear < count => Some(rear),
        Some(_) if count == 1 => None,
        Some(rear) => return Err(missing("rear", rear)),
        None => None,
    };
    // The picked channels are moved out of the decoded file, not copied (the rear one copied
    // only when it is the front one too), and at the clip's rate used as they are.
    let rear_samples = rear.map(|rear| {
        if rear == pick.front {
            clip.channels[rear].clone()
        } else {
            std::mem::take(&mut clip.channels[rear])
        }
    });
    let mut picked = vec![std::mem::take(&mut clip.channels[pick.front])];
    picked.extend(rear_samples);
    let resampled = if clip.sample_rate_hz == CLIP_SAMPLE_RATE_HZ {
        picked
    } else {
        resample(&picked, clip.sample_rate_hz, CLIP_SAMPLE_RATE_HZ)
            .map_err(|e| unusable(path, e.to_string()))?
    };
    let len = resampled[0].len();
    let mut fitting = Fitting {
        source_rate_hz: clip.sample_rate_hz,
        mono: rear.is_none(),
        ..Fitting::default()
    };
    let channels: Vec<Vec<f32>> = if len <= CLIP_SAMPLES {
        fitting.padded = CLIP_SAMPLES - len;
        resampled
            .into_iter()
            .map(|mut c| {
                c.resize(CLIP_SAMPLES, 0.0);
                c
            })
            .collect()
    } else {
        let pre = (PRE_ONSET_S * f64::from(CLIP_SAMPLE_RATE_HZ)).round() as usize;
        let onset = find_onset(&resampled[0]);
        let start = onset.saturating_sub(pre).min(len - CLIP_SAMPLES);
        fitting.cut = true;
        fitting.cut_at = start;
        resampled
            .into_iter()
            .map(|mut c| {
                c.truncate(start + CLIP_SAMPLES);
                c.drain(..start);
                c
            })
            .collect()
    };
    Ok(TapRecording {
        clip: Clip {
            sample_rate_hz: CLIP_SAMPLE_RATE_HZ,
            channels,
        },
        fitting,
    })
}

/// Frames of this many samples for the energy envelope (about 2.9 ms at 22 050 Hz).
const ONSET_FRAME: usize = 64;
/// The onset is where the energy first rises this far above the noise floor (15 dB)...
const ONSET_RISE: f64 = 31.6;
/// ... and at least this share of the loudest frame's energy (so a noise burst far below the
/// tap does not count).
const ONSET_SHARE_OF_PEAK: f64 = 0.05;

/// The sample where the tap starts: the first frame whose energy rises well above the noise
/// floor (the 10th percentile of frame energies) and near the loudest frame, refined to the
/// first sample in that frame above the frame before's level. 0 for silence.
pub fn find_onset(samples: &[f32]) -> usize {
    let energies = crate::onsets::frame_energies(samples, ONSET_FRAME);
    let Some(peak) = energies.iter().copied().reduce(f64::max) else {
        return 0;
    };
    if peak <= 0.0 {
        return 0;
    }
    let mut sorted = energies.clone();
    sorted.sort_by(f64::total_cmp);
    let floor = sorted[sorted.len() / 10].max(peak * 1e-9);
    let threshold = (floor * ONSET_RISE)
        .max(peak * ONSET_SHARE_OF_PEAK)
        .min(peak);
    let Some(frame) = energies.iter().position(|&e| e >= threshold) else {
        return 0;
    };
    // Within the frame, the first sample louder than the level before the frame.
    let before = if frame > 0 {
        energies[frame - 1].sqrt()
    } else {
        0.0
    };
    let start = frame * ONSET_FRAME;
    let end = (start + ONSET_FRAME).min(samples.len());
    let level = (before * 3.0).max(threshold.sqrt() * 0.5);
    samples[start..end]
        .iter()
        .position(|&s| f64::from(s.abs()) >= level)
        .map_or(start, |i| start + i)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn tap_at(len: usize, onset: usize, rate: u32) -> Vec<f32> {
        let mut noise = 12345u32;
        (0..len)
            .map(|i| {
                noise = noise.wrapping_mul(1_103_515_245).wrapping_add(12_345);
                let hiss = ((noise >> 16) as f32 / 65_536.0 - 0.5) * 0.002;
                let tap = if i >= onset {
                    let t = (i - onset) as f32 / rate as f32;
                    (2.0 * std::f32::consts::PI * 1800.0 * t).sin() * (-t * 40.0).exp() * 0.5
                } else {
                    0.0
                };
                hiss + tap
            })
            .collect()
    }

    fn clip(rate: u32, channels: Vec<Vec<f32>>) -> Clip {
        Clip {
            sample_rate_hz: rate,
            channels,
        }
    }

    #[test]
    fn the_onset_is_found_within_a_millisecond_under_noise() {
        for onset in [0usize, 700, 5_000, 31_000] {
            let samples = tap_at(44_100, onset, 22_050);
            let found = find_onset(&samples);
            assert!(found.abs_diff(onset) <= 22, "onset {onset}, found {found}");
        }
        assert_eq!(find_onset(&[0.0; 1000]), 0);
        assert_eq!(find_onset(&[]), 0);
    }

    #[test]
    fn a_one_second_44k_mono_clip_is_resampled_and_padded() {
        let path = Path::new("knock.wav");
        let fitted = fit_tap_recording(
            path,
            clip(44_100, vec![tap_at(44_100, 100, 44_100)]),
            ChannelPick::default(),
        )
        .unwrap();
        assert_eq!(fitted.clip.sample_rate_hz, CLIP_SAMPLE_RATE_HZ);
        assert_eq!(fitted.clip.channels.len(), 1, "mono: no rear");
        assert_eq!(fitted.clip.channels[0].len(), CLIP_SAMPLES);
        assert!(fitted.fitting.mono);
        assert_eq!(fitted.fitting.padded, CLIP_SAMPLES - 22_050);
        assert!(!fitted.fitting.mostly_padding());
        assert!(fitted.clip.channels[0][22_100..].iter().all(|&s| s == 0.0));
    }

    #[test]
    fn a_long_recording_is_cut_a_few_ms_before_its_tap() {
        let onset = 40_000;
        let front = tap_at(88_200, onset, 22_050);
        let rear: Vec<f32> = front.iter().map(|s| s * 0.1).collect();
        let fitted = fit_tap_recording(
            Path::new("long.wav"),
            clip(22_050, vec![front, rear]),
            ChannelPick::default(),
        )
        .unwrap();
        assert!(fitted.fitting.cut);
        let expected = onset - (PRE_ONSET_S * 22_050.0).round() as usize;
        assert!(
            fitted.fitting.cut_at.abs_diff(expected) <= 22,
            "cut at {}, expected {expected}",
            fitted.fitting.cut_at
        );
        assert_eq!(fitted.clip.channels.len(), 2);
        assert_eq!(fitted.clip.channels[1].len(), CLIP_SAMPLES);
    }

    #[test]
    fn channels_are_picked_by_index_and_a_missing_one_is_named() {
        let four = vec![
            vec![0.1f32; 30_000],
            vec![0.2; 30_000],
            vec![0.3; 30_000],
            vec![0.4; 30_000],
        ];
        let fitted = fit_tap_recording(
            Path::new("array.wav"),
            clip(22_050, four.clone()),
            ChannelPick {
                front: 2,
                rear: Some(3),
            },
        )
        .unwrap();
        assert!((fitted.clip.channels[0][100] - 0.3).abs() < 1e-6);
        assert!((fitted.clip.channels[1][100] - 0.4).abs() < 1e-6);
        let error = fit_tap_recording(
            Path::new("array.wav"),
            clip(22_050, four),
            ChannelPick {
                front: 0,
                rear: Some(7),
            },
        )
        .unwrap_err()
        .to_string();
        assert!(
            error.contains("array.wav") && error.contains("no channel 7 for the rear microphone"),
            "{error}"
        );
    }

    #[test]
    fn rates_no_microphone_has_are_refused() {
        for rate in [1_000, 500_000] {
            let error = fit_tap_recording(
                Path::new("odd.wav"),
                clip(rate, vec![vec![0.1; 4000]]),
                ChannelPick::default(),
            )
            .unwrap_err()
            .to_string();
            assert!(error.contains("odd.wav") && error.contains("Hz"), "{error}");
        }
    }
}
