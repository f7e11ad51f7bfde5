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
        if !(all_finite(front) && all_finite(rear)) {
            return Err(NlmsError::NotFinite);
        }
        let NlmsParams {
            filter_len,
            step_size,
            regularisation,
            double_talk_ratio,
            power_window,
        } = self.params;
        // The reference with `filter_len − 1` zeros in front (and one behind, for the look-ahead
        // below): the window `padded[n..n + L]` is rear[n − L + 1 ..= n] (zero before the
        // clip), and the weights are held reversed for the clip (`reversed[j] = w[L − 1 − j]`),
        // so the filter and its update are dot products and axpys over contiguous slices,
        // which vectorise.
        let mut padded = vec![0.0f32; filter_len + rear.len()];
        padded[filter_len - 1..filter_len - 1 + rear.len()].copy_from_slice(rear);
        self.weights.reverse();
        let settings = Adaptation {
            step_size,
            regularisation,
            double_talk_ratio,
            power_window,
        };
        let totals = adapt(&mut self.weights, front, &padded, settings);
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

use crate::kernels::{all_finite, Kernels, Portable};
#[cfg(target_arch = "x86_64")]
use crate::kernels::{avx2::Registers, Avx2};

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

/// Where the loop keeps the (reversed) weights while it runs, and the vector work on them.
/// Every window passed is the filter's length.
trait Weights {
    /// The filter's length.
    fn len(&self) -> usize;
    /// `w · y`.
    fn dot(&self, y: &[f32]) -> f32;
    /// `w ← w + a x`.
    fn axpy(&mut self, a: f32, x: &[f32]);
    /// `w ← w + a x`, then `w · y`.
    fn axpy_dot(&mut self, a: f32, x: &[f32], y: &[f32]) -> f32 {
        self.axpy(a, x);
        self.dot(y)
    }
}

/// The weights in memory, worked on with kernels `K`: any filter length.
struct InMemory<'a, K> {
    weights: &'a mut [f32],
    kernels: std::marker::PhantomData<K>,
}

impl<'a, K: Kernels> InMemory<'a, K> {
    fn new(weights: &'a mut [f32]) -> Self {
        Self {
            weights,
            kernels: std::marker::PhantomData,
        }
    }
}

impl<K: Kernels> Weights for InMemory<'_, K> {
    fn len(&self) -> usize {
        self.weights.len()
    }

    #[inline(always)]
    fn dot(&self, y: &[f32]) -> f32 {
        K::dot(self.weights, y)
    }

    #[inline(always)]
    fn axpy(&mut self, a: f32, x: &[f32]) {
        K::axpy(self.weights, a, x)
    }

    #[inline(always)]
    fn axpy_dot(&mut self, a: f32, x: &[f32], y: &[f32]) -> f32 {
        K::axpy_dot(self.weights, a, x, y)
    }
}

/// The weights in vector registers: filter lengths 8, 16, … 64 on AVX2. The same arithmetic,
/// in the same order, as [`InMemory`] with [`Avx2`], so the same output bit for bit.
#[cfg(target_arch = "x86_64")]
impl<const V: usize> Weights for Registers<V> {
    fn len(&self) -> usize {
        8 * V
    }

    #[inline(always)]
    fn dot(&self, y: &[f32]) -> f32 {
        // SAFETY: a `Registers` exists only where the CPU has AVX2 and FMA (its `load`).
        unsafe { Registers::dot(self, y) }
    }

    #[inline(always)]
    fn axpy(&mut self, a: f32, x: &[f32]) {
        // SAFETY: as above.
        unsafe { Registers::axpy(self, a, x) }
    }
}

/// The NLMS loop with the best kernels this CPU has.
fn adapt(reversed: &mut [f32], front: &[f32], padded: &[f32], settings: Adaptation) -> Totals {
    #[cfg(target_arch = "x86_64")]
    if Avx2::available() {
        // SAFETY: the CPU has AVX2 and FMA (checked just above).
        return unsafe { adapt_avx2(reversed, front, padded, settings) };
    }
    adapt_with(
        &mut InMemory::<Portable>::new(reversed),
        front,
        padded,
        settings,
    )
}

/// # Safety
/// The CPU must have AVX2 and FMA.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
unsafe fn adapt_avx2(
    reversed: &mut [f32],
    front: &[f32],
    padded: &[f32],
    settings: Adaptation,
) -> Totals {
    /// The loop with the weights in `V` registers, written back when it is done.
    #[inline(always)]
    fn in_registers<const V: usize>(
        reversed: &mut [f32],
        front: &[f32],
        padded: &[f32],
        settings: Adaptation,
    ) -> Totals {
        // SAFETY: called only from `adapt_avx2`, whose caller checked AVX2 and FMA.
        let mut weights = unsafe { Registers::<V>::load(reversed) };
        let totals = adapt_with(&mut weights, front, padded, settings);
        // SAFETY: as above.
        unsafe { weights.store(reversed) };
        totals
    }
    match reversed.len() {
        8 => in_registers::<1>(reversed, front, padded, settings),
        16 => in_registers::<2>(reversed, front, padded, settings),
        24 => in_registers::<3>(reversed, front, padded, settings),
        32 => in_registers::<4>(reversed, front, padded, settings),
        40 => in_registers::<5>(reversed, front, padded, settings),
        48 => in_registers::<6>(reversed, front, padded, settings),
        56 => in_registers::<7>(reversed, front, padded, settings),
        64 => in_registers::<8>(reversed, front, padded, settings),
        _ => adapt_with(
            &mut InMemory::<Avx2>::new(reversed),
            front,
            padded,
            settings,
        ),
    }
}

/// The NLMS loop over one clip, `weights` in reversed order and `padded` the reference with
/// `weights.len() − 1` leading zeros and one trailing zero.
///
/// The textbook loop is one long dependency chain: the update of sample n needs its error,
/// which needs the filter output, which needs the update of sample n − 1. It is broken with
/// `w[n+1] · u[n+1] = w[n] · u[n+1] + g[n] (u[n] · u[n+1])`, `g[n]` being sample n's gain:
/// both dot products on the right are computed while sample n's gain is, so the vector work
/// (the update and the next dot products) runs alongside the scalar chain (error, gain). The
/// result is the textbook update's up to float rounding (`tests/nlms.rs` checks 1e-4).
///
/// The output is written by index into a buffer made up front: a `push`, whose growth path is
/// a call, made the compiler keep the weights in memory across every sample.
#[inline(always)]
fn adapt_with<W: Weights>(
    weights: &mut W,
    front: &[f32],
    padded: &[f32],
    settings: Adaptation,
) -> Totals {
    let Adaptation {
        step_size,
        regularisation,
        double_talk_ratio,
        power_window,
    } = settings;
    let filter_len = weights.len();
    let rear = &padded[filter_len - 1..];
    let window = |n: usize| &padded[n..n + filter_len];
    let mut output = vec![0.0f32; front.len()];
    // u · u over the filter's reach, and short-term powers, kept as running sums (in f64, so a
    // long clip's adds and subtracts do not drift).
    let mut reference_power = 0.0f64;
    let (mut front_power, mut rear_power) = (0.0f64, 0.0f64);
    let (mut quiet_in, mut quiet_out) = (0.0f64, 0.0f64);
    let mut double_talk_samples = 0;
    // Entering sample n: `weights` holds w[n − 1] without sample n − 1's update, whose gain
    // is `pending_gain` (0 when it did not adapt); `ahead` = w[n − 1] · u[n] and `overlap` =
    // u[n − 1] · u[n].
    let mut pending_gain = 0.0f32;
    let mut ahead = weights.dot(window(0));
    let mut overlap = 0.0f32;
    let mut overlap_sum = 0.0f64;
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
        // y = w[n] · u[n], with u[k] = rear[n − k] (zero before the clip).
        let estimate = ahead + pending_gain * overlap;
        // Sample n − 1's update, then the dot products sample n + 1 needs (neither waits for
        // sample n's gain).
        ahead = if n > 0 {
            weights.axpy_dot(pending_gain, window(n - 1), window(n + 1))
        } else {
            weights.dot(window(n + 1))
        };
        // u[n] · u[n + 1], a running sum of lag-one products (padded[i + L − 1] = rear[i]).
        let lagged = |i: usize| padded[i] as f64 * padded[i + 1] as f64;
        overlap_sum += lagged(n + filter_len - 1);
        if n >= 1 {
            overlap_sum -= lagged(n - 1);
        }
        overlap = overlap_sum as f32;
        let error = front[n] - estimate;
        output[n] = error;
        let double_talk = double_talk_ratio > 0.0
            && front_power > double_talk_ratio as f64 * rear_power.max(f64::MIN_POSITIVE);
        if double_talk {
            double_talk_samples += 1;
            pending_gain = 0.0;
            continue;
        }
        quiet_in += (front[n] as f64).powi(2);
        quiet_out += (error as f64).powi(2);
        let scale = step_size / (regularisation + reference_power.max(0.0) as f32);
        pending_gain = scale * error;
    }
    if let Some(last) = front.len().checked_sub(1) {
        weights.axpy(pending_gain, window(last));
    }
    Totals {
        output,
        quiet_in,
        quiet_out,
        double_talk_samples,
    }
}

#[cfg(all(test, target_arch = "x86_64"))]
mod tests {
    use super::*;

    /// A clip of noise with a loud burst in the middle (so double talk pauses the adaptation),
    /// from a small deterministic generator.
    fn clip(len: usize, seed: u64) -> (Vec<f32>, Vec<f32>) {
        let mut state = seed.wrapping_mul(0x9E37_79B9_7F4A_7C15) | 1;
        let mut next = move || {
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            (state >> 40) as f32 / (1u64 << 24) as f32 - 0.5
        };
        let rear: Vec<f32> = (0..len).map(|_| next()).collect();
        let front = (0..len)
            .map(|n| {
                let echo = 0.6 * rear[n] + if n > 2 { 0.3 * rear[n - 3] } else { 0.0 };
                let burst = if (len / 2..len / 2 + 200).contains(&n) {
                    8.0 * next()
                } else {
                    0.0
                };
                echo + 0.01 * next() + burst
            })
            .collect();
        (front, rear)
    }

    #[test]
    fn the_weights_in_registers_give_the_in_memory_result_bit_for_bit() {
        if !Avx2::available() {
            return;
        }
        let settings = Adaptation {
            step_size: 0.1,
            regularisation: 1e-3,
            double_talk_ratio: 4.0,
            power_window: 64,
        };
        for filter_len in (8..=64).step_by(8) {
            for len in [1, 2, 63, 1999] {
                let (front, rear) = clip(len, filter_len as u64 + len as u64);
                let mut padded = vec![0.0f32; filter_len + len];
                padded[filter_len - 1..filter_len - 1 + len].copy_from_slice(&rear);
                let start: Vec<f32> = (0..filter_len).map(|j| 0.01 * j as f32).collect();
                let mut in_registers = start.clone();
                // SAFETY: the CPU has AVX2 and FMA (checked above).
                let ours = unsafe { adapt_avx2(&mut in_registers, &front, &padded, settings) };
                let mut in_memory = start.clone();
                let theirs = adapt_with(
                    &mut InMemory::<Avx2>::new(&mut in_memory),
                    &front,
                    &padded,
                    settings,
                );
                let bits = |x: &[f32]| x.iter().map(|v| v.to_bits()).collect::<Vec<_>>();
                let case = format!("L {filter_len}, {len} samples");
                assert_eq!(bits(&ours.output), bits(&theirs.output), "{case}");
                assert_eq!(bits(&in_registers), bits(&in_memory), "{case}");
                assert_eq!(
                    ours.quiet_out.to_bits(),
                    theirs.quiet_out.to_bits(),
                    "{case}"
                );
                assert_eq!(
                    ours.double_talk_samples, theirs.double_talk_samples,
                    "{case}"
                );
                if len == 1999 {
                    assert!(
                        ours.double_talk_samples > 0,
                        "{case}: the burst is double talk"
                    );
                    assert_ne!(in_registers, start, "{case}: the filter adapted");
                }
            }
        }
    }
}
