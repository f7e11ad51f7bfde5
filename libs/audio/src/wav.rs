//! WAV files: 16/24/32-bit integer or 32-bit float PCM, any channel count, read into f32
//! channels in [-1, 1]. Every way a file can be unusable gets its own error.

use std::path::{Path, PathBuf};

/// A clip: one sample vector per channel (all the same length).
#[derive(Debug, Clone, PartialEq)]
pub struct Clip {
    pub sample_rate_hz: u32,
    pub channels: Vec<Vec<f32>>,
}

#[derive(Debug, thiserror::Error)]
pub enum WavError {
    #[error("{path}: cannot open: {source}")]
    Open {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("{path}: not a usable WAV file: {reason}")]
    Corrupt { path: PathBuf, reason: String },
    #[error("{path}: unsupported sample format: {bits}-bit {format}")]
    Unsupported {
        path: PathBuf,
        bits: u16,
        format: &'static str,
    },
    #[error("{path}: holds no samples")]
    Empty { path: PathBuf },
    #[error("{path}: {found} Hz, expected {expected} Hz")]
    WrongRate {
        path: PathBuf,
        found: u32,
        expected: u32,
    },
    #[error("{path}: {found} channel(s), expected {expected} (front and rear microphones)")]
    WrongChannels {
        path: PathBuf,
        found: usize,
        expected: usize,
    },
    #[error("{path}: {found} channel(s), so no channel {index} for the {microphone} microphone (--front/--rear pick them)")]
    MissingChannel {
        path: PathBuf,
        found: usize,
        index: usize,
        microphone: &'static str,
    },
    #[error("{path}: {found} samples, need at least {needed}")]
    TooShort {
        path: PathBuf,
        found: usize,
        needed: usize,
    },
    #[error("{path}: cannot write: {reason}")]
    Write { path: PathBuf, reason: String },
}

impl Clip {
    pub fn len(&self) -> usize {
        self.channels.first().map_or(0, Vec::len)
    }

    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    pub fn duration_s(&self) -> f64 {
        self.len() as f64 / self.sample_rate_hz.max(1) as f64
    }
}

/// Anything hound reports once the file is open: its content is unusable.
fn corrupt(path: &Path, error: hound::Error) -> WavError {
    WavError::Corrupt {
        path: path.to_owned(),
        reason: error.to_string(),
    }
}

/// The data chunk's bytes, `width` per sample, as the header counts them; a chunk cut short is
/// an error. What is read is bounded by the file, not by what its header claims.
fn read_data<R: std::io::Read>(
    path: &Path,
    reader: hound::WavReader<R>,
    width: usize,
) -> Result<Vec<u8>, WavError> {
    use std::io::Read;
    let expected = reader.len() as u64 * width as u64;
    // Room for what the header promises, up to a bound: a damaged header may promise gigabytes
    // (the read then stops where the file does, and the check below reports it).
    let mut data = Vec::with_capacity(expected.min(1 << 26) as usize);
    reader
        .into_inner()
        .take(expected)
        .read_to_end(&mut data)
        .map_err(|e| WavError::Corrupt {
            path: path.to_owned(),
            reason: format!("cannot read its samples: {e}"),
        })?;
    if (data.len() as u64) < expected {
        return Err(WavError::Corrupt {
            path: path.to_owned(),
            reason: format!(
                "its data ends after {} of the {expected} bytes its header gives",
                data.len()
            ),
        });
    }
    Ok(data)
}

/// The largest sample magnitude a recording may hold: float files may exceed full scale (±1) a
/// little; one far beyond it is damaged, and its arithmetic would overflow (a 2.6e38 sample made
/// the resampler's FFT panic).
pub const MAX_SAMPLE_MAGNITUDE: f32 = 1000.0;

/// Why `samples` cannot be used (a non-finite one, or one beyond [`MAX_SAMPLE_MAGNITUDE`]).
pub fn unusable_sample(samples: &[f32]) -> Option<String> {
    // Every clip is checked: first with a fold that vectorises (NaN fails the comparison too),
    // looking for the culprit only when there is one.
    let usable = |chunk: &[f32]| {
        chunk
            .iter()
            .fold(true, |ok, s| ok & (s.abs() <= MAX_SAMPLE_MAGNITUDE))
    };
    if samples.chunks(256).all(usable) {
        return None;
    }
    let bad = samples
        .iter()
        .find(|s| !(s.is_finite() && s.abs() <= MAX_SAMPLE_MAGNITUDE))?;
    Some(if bad.is_finite() {
        format!("holds a sample of {bad}, far beyond full scale (±1; at most ±{MAX_SAMPLE_MAGNITUDE} is read)")
    } else {
        format!("holds a non-finite sample ({bad})")
    })
}

/// Reads a WAV file into f32 channels. Empty files and files whose data is cut short are
/// errors, not silence.
pub fn read_wav(path: &Path) -> Result<Clip, WavError> {
    let file = std::fs::File::open(path).map_err(|source| WavError::Open {
        path: path.to_owned(),
        source,
    })?;
    let reader =
        hound::WavReader::new(std::io::BufReader::new(file)).map_err(|e| corrupt(path, e))?;
    let spec = reader.spec();
    let channel_count = spec.channels as usize;
    if channel_count == 0 || spec.sample_rate == 0 {
        return Err(WavError::Corrupt {
            path: path.to_owned(),
            reason: format!(
                "{} channels at {} Hz in the header",
                spec.channels, spec.sample_rate
            ),
        });
    }
    let channels = match (spec.sample_format, spec.bits_per_sample) {
        // The two formats recordings come in, converted in bulk straight from the file's bytes
        // into channels (hound's sample iterator costs about as much as the whole MFCC of a
        // clip).
        (hound::SampleFormat::Float, 32) => {
            let data = read_data(path, reader, 4)?;
            split_channels(data.as_chunks::<4>().0, channel_count, f32::from_le_bytes)
        }
        (hound::SampleFormat::Int, 16) => {
            let data = read_data(path, reader, 2)?;
            split_channels(data.as_chunks::<2>().0, channel_count, |b: [u8; 2]| {
                f32::from(i16::from_le_bytes(b)) / 32768.0
            })
        }
        (hound::SampleFormat::Int, bits @ (8 | 24 | 32)) => {
            let scale = 1.0 / (1u64 << (bits - 1)) as f32;
            let interleaved: Vec<f32> = reader
                .into_samples::<i32>()
                .map(|s| s.map(|s| s as f32 * scale))
                .collect::<Result<_, _>>()
                .map_err(|e| corrupt(path, e))?;
            split_channels(&interleaved, channel_count, |s| s)
        }
        (format, bits) => {
            return Err(WavError::Unsupported {
                path: path.to_owned(),
                bits,
                format: match format {
                    hound::SampleFormat::Float => "float",
                    hound::SampleFormat::Int => "integer",
                },
            })
        }
    }
    .map_err(|samples| match samples {
        0 => WavError::Empty {
            path: path.to_owned(),
        },
        _ => WavError::Corrupt {
            path: path.to_owned(),
            reason: format!("{samples} samples do not divide into {channel_count} channels"),
        },
    })?;
    if let Some(reason) = channels.iter().find_map(|channel| unusable_sample(channel)) {
        return Err(WavError::Corrupt {
            path: path.to_owned(),
            reason,
        });
    }
    Ok(Clip {
        sample_rate_hz: spec.sample_rate,
        channels,
    })
}

/// Interleaved samples, converted by `sample`, split into `channel_count` channels (a file's
/// bytes as `[u8; B]` samples, or decoded ones); `Err(samples)` when there are none or they do
/// not make whole frames.
fn split_channels<T: Copy>(
    interleaved: &[T],
    channel_count: usize,
    sample: impl Fn(T) -> f32,
) -> Result<Vec<Vec<f32>>, usize> {
    let samples = interleaved.len();
    if samples == 0 || !samples.is_multiple_of(channel_count) {
        return Err(samples);
    }
    let frames = samples / channel_count;
    let mut channels = vec![vec![0.0f32; frames]; channel_count];
    if let [left, right] = channels.as_mut_slice() {
        // Stereo, the tap head's format: one pass the compiler turns into vector shuffles.
        for ((left, right), frame) in left.iter_mut().zip(right).zip(interleaved.chunks_exact(2)) {
            *left = sample(frame[0]);
            *right = sample(frame[1]);
        }
    } else {
        for (frame_index, frame) in interleaved.chunks_exact(channel_count).enumerate() {
            for (channel, value) in channels.iter_mut().zip(frame) {
                channel[frame_index] = sample(*value);
            }
        }
    }
    Ok(channels)
}

/// Checks what a consumer of tap clips needs: the rate, the channel count (`None`: any) and a
/// minimum length.
pub fn check_clip(
    path: &Path,
    clip: &Clip,
    sample_rate_hz: u32,
    channels: Option<usize>,
    min_samples: usize,
) -> Result<(), WavError> {
    if clip.sample_rate_hz != sample_rate_hz {
        return Err(WavError::WrongRate {
            path: path.to_owned(),
            found: clip.sample_rate_hz,
            expected: sample_rate_hz,
        });
    }
    if let Some(expected) = channels {
        if clip.channels.len() != expected {
            return Err(WavError::WrongChannels {
                path: path.to_owned(),
                found: clip.channels.len(),
                expected,
            });
        }
    }
    if clip.len() < min_samples {
        return Err(WavError::TooShort {
            path: path.to_owned(),
            found: clip.len(),
            needed: min_samples,
        });
    }
    Ok(())
}

/// Writes a clip as 32-bit float WAV.
pub fn write_wav(path: &Path, clip: &Clip) -> Result<(), WavError> {
    let write_error = |e: hound::Error| WavError::Write {
        path: path.to_owned(),
        reason: e.to_string(),
    };
    let channel_count = clip.channels.len();
    if channel_count == 0 || clip.channels.iter().any(|c| c.len() != clip.len()) {
        return Err(WavError::Write {
            path: path.to_owned(),
            reason: "channels missing or of different lengths".into(),
        });
    }
    let spec = hound::WavSpec {
        channels: channel_count as u16,
        sample_rate: clip.sample_rate_hz,
        bits_per_sample: 32,
        sample_format: hound::SampleFormat::Float,
    };
    let mut writer = hound::WavWriter::create(path, spec).map_err(write_error)?;
    for i in 0..clip.len() {
        for channel in &clip.channels {
            writer.write_sample(channel[i]).map_err(write_error)?;
        }
    }
    writer.finalize().map_err(write_error)
}
