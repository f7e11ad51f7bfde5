//! MFCC equal to `librosa.feature.mfcc(y, sr=22050, n_mfcc=40)` with librosa's defaults:
//! a centred STFT (n_fft 2048, hop 512, periodic Hann, zero padding), the power spectrum,
//! 128 Slaney mel bands with Slaney area normalisation up to sr / 2, `power_to_db` (ref 1,
//! amin 1e-10, top_db 80 against the clip's maximum), then DCT-II with `norm='ortho'` and the
//! first 40 coefficients. Checked against vectors from librosa in `tests/parity.rs`.
//!
//! The FFT plan, the window, the mel filterbank (stored sparsely: each band is a short run of
//! bins) and the DCT matrix are built once in [`Mfcc::new`] (in f64, then kept in f32).
//!
//! The arithmetic is f32, as librosa's is for float32 audio (its STFT is complex64). Samples
//! smaller than [`FLUSH_BELOW`] are taken as zero: the decaying tail of a tap reaches
//! subnormal floats, which cost a hundred times a normal one in every FFT butterfly, while what
//! they could add to any band is some 40 orders of magnitude under `power_to_db`'s floor, so
//! the result does not change.

use std::sync::Arc;

use realfft::{num_complex::Complex, RealFftPlanner, RealToComplex};

#[cfg(target_arch = "x86_64")]
use crate::kernels::Avx2;
use crate::kernels::{Kernels, Portable};

/// Samples of smaller magnitude are taken as zero (see the module's note on subnormals).
pub const FLUSH_BELOW: f32 = 1e-20;

#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct MfccSettings {
    pub sample_rate_hz: u32,
    pub n_fft: usize,
    pub hop: usize,
    pub n_mels: usize,
    pub n_mfcc: usize,
    pub top_db: f64,
}

impl Default for MfccSettings {
    /// The paper's features: librosa's defaults with 40 coefficients at 22 050 Hz.
    fn default() -> Self {
        Self {
            sample_rate_hz: 22_050,
            n_fft: 2048,
            hop: 512,
            n_mels: 128,
            n_mfcc: 40,
            top_db: 80.0,
        }
    }
}

#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum MfccError {
    #[error("MFCC settings: {0}")]
    Settings(String),
    #[error("no samples")]
    Empty,
    #[error("a sample is not finite")]
    NotFinite,
    #[error("{found} samples, the model needs {needed}")]
    TooShort { found: usize, needed: usize },
}

/// `n_mfcc` × `frames` coefficients, row-major by coefficient (librosa's layout).
#[derive(Debug, Clone, PartialEq)]
pub struct Features {
    pub n_mfcc: usize,
    pub frames: usize,
    pub values: Vec<f32>,
}

impl Features {
    pub fn get(&self, coefficient: usize, frame: usize) -> f32 {
        self.values[coefficient * self.frames + frame]
    }
}

/// One mel band: weights for the FFT bins `first..first + weights.len()`.
#[derive(Debug, Clone)]
struct Band {
    first: usize,
    weights: Vec<f32>,
}

pub struct Mfcc {
    settings: MfccSettings,
    fft: Arc<dyn RealToComplex<f32>>,
    window: Vec<f32>,
    bands: Vec<Band>,
    /// n_mfcc × n_mels, orthonormal DCT-II rows.
    dct: Vec<f32>,
}

impl std::fmt::Debug for Mfcc {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Mfcc")
            .field("settings", &self.settings)
            .finish_non_exhaustive()
    }
}

/// Slaney's mel scale (librosa's `htk=False`): linear below 1 kHz (200 / 3 Hz per mel), then
/// logarithmic with 27 mels per factor 6.4.
const MEL_LINEAR_HZ: f64 = 200.0 / 3.0;
const MEL_LOG_FROM_HZ: f64 = 1000.0;
const MEL_LOG_FROM: f64 = MEL_LOG_FROM_HZ / MEL_LINEAR_HZ;

fn mel_log_step() -> f64 {
    6.4f64.ln() / 27.0
}

fn hz_to_mel(hz: f64) -> f64 {
    if hz >= MEL_LOG_FROM_HZ {
        MEL_LOG_FROM + (hz / MEL_LOG_FROM_HZ).ln() / mel_log_step()
    } else {
        hz / MEL_LINEAR_HZ
    }
}

fn mel_to_hz(mel: f64) -> f64 {
    if mel >= MEL_LOG_FROM {
        MEL_LOG_FROM_HZ * (mel_log_step() * (mel - MEL_LOG_FROM)).exp()
    } else {
        MEL_LINEAR_HZ * mel
    }
}

/// librosa.filters.mel(sr, n_fft, n_mels, fmin=0, fmax=sr/2, htk=False, norm='slaney').
fn mel_bands(sample_rate_hz: f64, n_fft: usize, n_mels: usize) -> Vec<Band> {
    let bins = n_fft / 2 + 1;
    let fft_hz: Vec<f64> = (0..bins)
        .map(|i| i as f64 * sample_rate_hz / n_fft as f64)
        .collect();
    let (mel_min, mel_max) = (hz_to_mel(0.0), hz_to_mel(sample_rate_hz / 2.0));
    let mel_hz: Vec<f64> = (0..n_mels + 2)
        .map(|i| mel_to_hz(mel_min + (mel_max - mel_min) * i as f64 / (n_mels + 1) as f64))
        .collect();
    (0..n_mels)
        .map(|band| {
            let (low, centre, high) = (mel_hz[band], mel_hz[band + 1], mel_hz[band + 2]);
            let norm = 2.0 / (high - low);
            let weights: Vec<(usize, f64)> = fft_hz
                .iter()
                .enumerate()
                .filter_map(|(bin, hz)| {
                    let lower = (hz - low) / (centre - low);
                    let upper = (high - hz) / (high - centre);
                    let weight = lower.min(upper).max(0.0) * norm;
                    (weight > 0.0).then_some((bin, weight))
                })
                .collect();
            match (weights.first(), weights.last()) {
                (Some(&(first, _)), Some(&(last, _))) => {
                    let mut dense = vec![0.0; last - first + 1];
                    for (bin, weight) in &weights {
                        dense[bin - first] = *weight as f32;
                    }
                    Band {
                        first,
                        weights: dense,
                    }
                }
                // A band narrower than one bin gets no weight (librosa warns, keeps zeros).
                _ => Band {
                    first: 0,
                    weights: Vec::new(),
                },
            }
        })
        .collect()
}

impl Mfcc {
    pub fn new(settings: MfccSettings) -> Result<Self, MfccError> {
        let MfccSettings {
            sample_rate_hz,
            n_fft,
            hop,
            n_mels,
            n_mfcc,
            top_db,
        } = settings;
        if sample_rate_hz == 0 || n_fft < 2 || hop == 0 || n_mels == 0 {
            return Err(MfccError::Settings(format!("{settings:?}")));
        }
        if n_mfcc == 0 || n_mfcc > n_mels || !(top_db.is_finite() && top_db >= 0.0) {
            return Err(MfccError::Settings(format!(
                "n_mfcc {n_mfcc} must be 1..={n_mels}, top_db {top_db} non-negative"
            )));
        }
        let fft = RealFftPlanner::<f32>::new().plan_fft_forward(n_fft);
        // Periodic Hann (scipy.signal.get_window('hann', n_fft, fftbins=True)).
        let window = (0..n_fft)
            .map(|n| {
                (0.5 - 0.5 * (2.0 * std::f64::consts::PI * n as f64 / n_fft as f64).cos()) as f32
            })
            .collect();
        let mut dct = vec![0.0; n_mfcc * n_mels];
        for k in 0..n_mfcc {
            let scale = if k == 0 {
                (1.0 / n_mels as f64).sqrt()
            } else {
                (2.0 / n_mels as f64).sqrt()
            };
            for n in 0..n_mels {
                dct[k * n_mels + n] = (scale
                    * (std::f64::consts::PI * k as f64 * (2 * n + 1) as f64 / (2 * n_mels) as f64)
                        .cos()) as f32;
            }
        }
        Ok(Self {
            settings,
            fft,
            window,
            bands: mel_bands(sample_rate_hz as f64, n_fft, n_mels),
            dct,
        })
    }

    pub fn settings(&self) -> MfccSettings {
        self.settings
    }

    /// Frames librosa gives for `samples` samples (centred STFT): 1 + samples / hop.
    pub fn frames_for(&self, samples: usize) -> usize {
        1 + samples / self.settings.hop
    }

    /// The MFCC of a mono clip (at the settings' sample rate).
    pub fn compute(&self, samples: &[f32]) -> Result<Features, MfccError> {
        if samples.is_empty() {
            return Err(MfccError::Empty);
        }
        if !crate::kernels::all_finite(samples) {
            return Err(MfccError::NotFinite);
        }
        #[cfg(target_arch = "x86_64")]
        if Avx2::available() {
            // SAFETY: the CPU has AVX2 and FMA (checked just above).
            return Ok(unsafe { self.compute_avx2(samples) });
        }
        Ok(self.compute_with::<Portable>(samples))
    }

    /// # Safety
    /// The CPU must have AVX2 and FMA.
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2,fma")]
    unsafe fn compute_avx2(&self, samples: &[f32]) -> Features {
        self.compute_with::<Avx2>(samples)
    }

    /// The MFCC of finite, non-empty samples, with the mel bands' and the DCT's dot products
    /// on kernels `K`.
    #[inline(always)]
    fn compute_with<K: Kernels>(&self, samples: &[f32]) -> Features {
        let MfccSettings {
            n_fft,
            hop,
            n_mels,
            n_mfcc,
            top_db,
            ..
        } = self.settings;
        let frames = self.frames_for(samples.len());
        let pad = n_fft / 2;
        // Zero padding on both sides (librosa ≥ 0.10's pad_mode='constant'), read in place:
        // frame `f` covers `samples[f * hop - pad..][..n_fft]`, zeros where that is outside.
        let padded_len = samples.len() + 2 * pad;
        let flush = |s: f32| if s.abs() < FLUSH_BELOW { 0.0 } else { s };
        let mut input = self.fft.make_input_vec();
        let mut spectrum: Vec<Complex<f32>> = self.fft.make_output_vec();
        let mut scratch = self.fft.make_scratch_vec();
        let mut power = vec![0.0f32; spectrum.len()];
        // Frame-major, so that each frame's DCT is a dot product over contiguous bands.
        let mut log_mel = vec![0.0f32; frames * n_mels];
        for (frame, frame_log_mel) in log_mel.chunks_exact_mut(n_mels).enumerate() {
            let start = frame * hop;
            if start + n_fft > padded_len {
                input.fill(0.0);
            } else if let Some(source) = start
                .checked_sub(pad)
                .and_then(|first| samples.get(first..first + n_fft))
            {
                for ((x, s), w) in input.iter_mut().zip(source).zip(&self.window) {
                    *x = flush(*s) * w;
                }
            } else {
                // A frame reaching into the padding at either end.
                for (i, (x, w)) in input.iter_mut().zip(&self.window).enumerate() {
                    let s = (start + i)
                        .checked_sub(pad)
                        .and_then(|j| samples.get(j))
                        .map_or(0.0, |s| flush(*s));
                    *x = s * w;
                }
            }
            // The plan's lengths are its own; a failure here would be a bug in this function.
            if self
                .fft
                .process_with_scratch(&mut input, &mut spectrum, &mut scratch)
                .is_err()
            {
                unreachable!("FFT buffers are made by the plan itself");
            }
            for (p, c) in power.iter_mut().zip(&spectrum) {
                *p = c.norm_sqr();
            }
            for (value, mel) in frame_log_mel.iter_mut().zip(&self.bands) {
                let energy = K::dot(&mel.weights, &power[mel.first..]);
                *value = 10.0 * energy.max(1e-10).log10();
            }
        }
        let ceiling = log_mel.iter().copied().fold(f32::NEG_INFINITY, f32::max) - top_db as f32;
        for value in &mut log_mel {
            *value = value.max(ceiling);
        }
        let mut values = vec![0.0f32; n_mfcc * frames];
        for (k, row) in self.dct.chunks_exact(n_mels).enumerate() {
            for (frame, frame_log_mel) in log_mel.chunks_exact(n_mels).enumerate() {
                values[k * frames + frame] = K::dot(row, frame_log_mel);
            }
        }
        Features {
            n_mfcc,
            frames,
            values,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_mel_scale_round_trips_and_is_linear_below_1_khz() {
        for hz in [0.0, 200.0, 999.0, 1000.0, 4000.0, 11025.0] {
            assert!((mel_to_hz(hz_to_mel(hz)) - hz).abs() < 1e-9);
        }
        assert!((hz_to_mel(500.0) - 7.5).abs() < 1e-12);
        assert!((hz_to_mel(1000.0) - 15.0).abs() < 1e-12);
    }

    #[test]
    fn the_dct_rows_are_orthonormal() {
        let mfcc = Mfcc::new(MfccSettings::default()).unwrap();
        let n = mfcc.settings.n_mels;
        for a in 0..5 {
            for b in 0..5 {
                let dot: f64 = (0..n)
                    .map(|i| mfcc.dct[a * n + i] as f64 * mfcc.dct[b * n + i] as f64)
                    .sum();
                assert!((dot - if a == b { 1.0 } else { 0.0 }).abs() < 1e-6);
            }
        }
    }

    #[test]
    fn bad_settings_and_bad_samples_are_errors() {
        assert!(Mfcc::new(MfccSettings {
            n_mfcc: 200,
            ..MfccSettings::default()
        })
        .is_err());
        let mfcc = Mfcc::new(MfccSettings::default()).unwrap();
        assert_eq!(mfcc.compute(&[]), Err(MfccError::Empty));
        assert_eq!(mfcc.compute(&[0.0, f32::NAN]), Err(MfccError::NotFinite));
    }
}
