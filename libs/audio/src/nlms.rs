//! NLMS noise cancelling as the paper describes it: an FIR model of the noise path from the
//! rear microphone (the reference `u`, mostly noise) to the front one (`d`, tap + noise); its
//! output `y = w · u` is the noise estimate, the anti-noise `−y` is added to the front signal,
//! and the sum `e = d − y` is both the cleaned output and the error that drives the normalised
//! LMS update `w ← w + μ e u / (ε + u · u)`.
//!
//! Double talk: while the tap rings, `e` holds the tap itself, and adapting on it would push
//! the filter away from the noise path (a loud tap can wreck the weights). Adaptation pauses
//! while the front microphone's short-term power exceeds the rear's by more than
//! `double_talk_ratio` — a tap is loud at the front, the noise about equal at both. The filter
//! still runs, so the noise is cancelled under the tap too.

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct NlmsParams {
    /// FIR length (taps).
    pub filter_len: usize,
    /// Step size μ (0 < μ < 2 for stability; small for a steady noise path).
    pub step_size: f32,
    /// Regularisation ε added to the reference power.
    pub regularisation: f32,
    /// Adaptation pauses while front power > ratio × rear power (short-term); 0 disables.
    pub double_talk_ratio: f32,
    /// Short-term power window, samples.
    pub power_window: usize,
}

impl Default for NlmsParams {
    fn default() -> Self {
        Self {
            filter_len: 64,
            step_size: 0.02,
            regularisation: 1e-3,
            double_talk_ratio: 4.0,
            power_window: 256,
        }
    }
}

#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum NlmsError {
    #[error("NLMS parameters: {0}")]
    Params(String),
    #[error("front and rear channels differ in length ({front} and {rear} samples)")]
    Lengths { front: usize, rear: usize },
    #[error("a sample is not finite")]
    NotFinite,
}

/// The cleaned front channel and what the filter achieved.
#[derive(Debug, Clone, PartialEq)]
pub struct Denoised {
    pub samples: Vec<f32>,
    /// Power of the front input over the power of the output, dB, over the samples where no
    /// tap was detected (where the output should be only residual noise).
    pub noise_reduction_db: f32,
    /// Samples where adaptation was paused for double talk.
    pub double_talk_samples: usize,
}

/// The adaptive filter. Its weights carry over from clip to clip (the noise path changes
/// slowly), so each clip starts from what the last one learnt.
#[derive(Debug, Clone)]
pub struct Nlms {
    params: NlmsParams,
    weights: Vec<f32>,
}

impl Nlms {
    pub fn new(params: NlmsParams) -> Result<Self, NlmsError> {
        let NlmsParams {
            step_size,
            regularisation,
            double_talk_ratio,
            ..
        } = params;
        if params.filter_len == 0 || params.power_window == 0 {
            return Err(NlmsError::Params(
                "filter length and power window must be at least 1".into(),
            ));
        }
        if !(step_size > 0.0 && step_size < 2.0) {
            return Err(NlmsError::Params(format!(
                "step size {step_size} outside (0, 2)"
            )));
        }
        if !(regularisation > 0.0 && regularisation.is_finite()) {
            return Err(NlmsError::Params(format!(
                "regularisation {regularisation} must be positive"
            )));
        }
        if !(double_talk_ratio >= 0.0 && double_talk_ratio.is_finite()) {
            return Err(NlmsError::Params(format!(
                "double-talk ratio {double_talk_ratio} must be non-negative"
            )));
        }
        Ok(Self {
            params,
            weights: vec![0.0; params.filter_len],
        })
    }

    pub fn params(&self) -> NlmsParams {
        self.params
    }

    pub fn weights(&self) -> &[f32] {
        &self.weights
    }

    pub fn reset(&mut self) {
        self.weights.fill(0.0);
    }

    /// Cleans one clip: `front` (tap + noise) with `rear` (the noise reference).
    pub fn process(&mut self, front: &[f32], rear: &[f32]) -> Result<Denoised, NlmsError> {
        if front.len() != rear.len() {
            return Err(NlmsError::Lengths {
                front: front.len(),
                rear: rear.len(),
            });
        }
        if front.iter().chain(rear).any(|s| !s.is_finite()) {
            return Err(NlmsError::NotFinite);
        }
        let NlmsParams {
            filter_len,
            step_size,
            regularisation,
            double_talk_ratio,
            power_window,
        } = self.params;
        // The reference with `filter_len − 1` zeros in front: the window `padded[n..n + L]` is
        // rear[n − L + 1 ..= n] (zero before the clip), and the weights are held reversed for
        // the clip (`reversed[j] = w[L − 1 − j]`), so the filter and its update are dot
        // products and axpys over contiguous slices, which vectorise.
        let mut padded = vec![0.0f32; filter_len - 1 + rear.len()];
        padded[filter_len - 1..].copy_from_slice(rear);
        self.weights.reverse();
        let totals = adapt(
            &mut self.weights,
            front,
            &padded,
            Adaptation {
                step_size,
                regularisation,
                double_talk_ratio,
                power_window,
            },
        );
        self.weights.reverse();
        let Totals {
            output,
            quiet_in,
            quiet_out,
            double_talk_samples,
        } = totals;
        let noise_reduction_db = if quiet_in > 0.0 && quiet_out > 0.0 {
            (10.0 * (quiet_in / quiet_out).log10()) as f32
        } else {
            0.0
        };
        Ok(Denoised {
            samples: output,
            noise_reduction_db,
            double_talk_samples,
        })
    }
}

#[derive(Debug, Clone, Copy)]
struct Adaptation {
    step_size: f32,
    regularisation: f32,
    double_talk_ratio: f32,
    power_window: usize,
}

struct Totals {
    output: Vec<f32>,
    quiet_in: f64,
    quiet_out: f64,
    double_talk_samples: usize,
}

/// The NLMS loop over one clip, `reversed` the weights in reversed order and `padded` the
/// reference with `reversed.len() − 1` leading zeros. Compiled for the CPU's widest vectors
/// (chosen once at run time) as well as for the baseline target.
#[multiversion::multiversion(targets(
    "x86_64+avx512f+avx512vl+avx2+fma",
    "x86_64+avx2+fma",
    "aarch64+neon"
))]
fn adapt(reversed: &mut [f32], front: &[f32], padded: &[f32], settings: Adaptation) -> Totals {
    let Adaptation {
        step_size,
        regularisation,
        double_talk_ratio,
        power_window,
    } = settings;
    let filter_len = reversed.len();
    let rear = &padded[filter_len - 1..];
    let mut output = Vec::with_capacity(front.len());
    // u · u over the filter's reach, and short-term powers, kept as running sums (in f64, so a
    // long clip's adds and subtracts do not drift).
    let mut reference_power = 0.0f64;
    let (mut front_power, mut rear_power) = (0.0f64, 0.0f64);
    let (mut quiet_in, mut quiet_out) = (0.0f64, 0.0f64);
    let mut double_talk_samples = 0;
    for n in 0..front.len() {
        reference_power += (rear[n] as f64).powi(2);
        if n >= filter_len {
            reference_power -= (rear[n - filter_len] as f64).powi(2);
        }
        front_power += (front[n] as f64).powi(2);
        rear_power += (rear[n] as f64).powi(2);
        if n >= power_window {
            front_power -= (front[n - power_window] as f64).powi(2);
            rear_power -= (rear[n - power_window] as f64).powi(2);
        }
        // y = w · u, with u[k] = rear[n − k] (zero before the clip).
        let window = &padded[n..n + filter_len];
        let error = front[n] - crate::kernels::dot(reversed, window);
        output.push(error);
        let double_talk = double_talk_ratio > 0.0
            && front_power > double_talk_ratio as f64 * rear_power.max(f64::MIN_POSITIVE);
        if double_talk {
            double_talk_samples += 1;
            continue;
        }
        quiet_in += (front[n] as f64).powi(2);
        quiet_out += (error as f64).powi(2);
        let gain = step_size * error / (regularisation + reference_power.max(0.0) as f32);
        crate::kernels::axpy(reversed, gain, window);
    }
    Totals {
        output,
        quiet_in,
        quiet_out,
        double_talk_samples,
    }
}
