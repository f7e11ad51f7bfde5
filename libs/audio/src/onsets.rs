//! The taps in a long recording (a minute of tapping one surface): onsets found on the energy
//! envelope, against the recording's own noise floor, at least a minimum gap apart.
//!
//! The envelope is the energy of short frames (32 samples, 1.5 ms at 22 050 Hz) of the signal's
//! first difference, which keeps a strike's broadband energy and drops most of the motor's hum
//! and of the low modes still ringing from the tap before. A frame is an
//! onset when its energy is both [`OnsetParams::threshold_db`] above the noise floor (a low
//! percentile of all frames: most of a tapping session is the robot's noise between taps) and
//! [`OnsetParams::rise_db`] above the frames just before it (so the ringing tail of a metal tap
//! is not a new tap, but a tap over that tail is). Within the frame the onset is refined to the
//! first sample that stands out from what came before. After an onset, nothing within
//! [`OnsetParams::min_gap_s`] counts (the solenoid's plunger returns 60 ms after its strike).

/// How taps are told from noise.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct OnsetParams {
    /// A tap's frame is at least this far above the noise floor, dB.
    pub threshold_db: f64,
    /// ... and this far above the frames just before it, dB.
    pub rise_db: f64,
    /// Two taps are at least this far apart, seconds.
    pub min_gap_s: f64,
}

impl Default for OnsetParams {
    fn default() -> Self {
        Self {
            threshold_db: 15.0,
            rise_db: 5.0,
            min_gap_s: 0.15,
        }
    }
}

/// Samples per envelope frame (1.5 ms at 22 050 Hz).
const FRAME: usize = 32;
/// Frames before a candidate that make its background (about 23 ms).
const BACKGROUND_FRAMES: usize = 16;
/// The noise floor is this percentile of the frame energies.
const FLOOR_PERCENTILE: f64 = 0.2;

fn db(ratio_db: f64) -> f64 {
    10f64.powf(ratio_db / 10.0)
}

/// The sample index of every tap in `samples` (`rate_hz` sets the minimum gap), in order.
pub fn find_taps(samples: &[f32], rate_hz: u32, params: OnsetParams) -> Vec<usize> {
    // The first difference: a strike is broadband and keeps its energy, while the motor's hum
    // and a mode still ringing from the tap before (both low and tonal) lose most of theirs.
    let samples: Vec<f32> = std::iter::once(0.0)
        .chain(samples.windows(2).map(|w| w[1] - w[0]))
        .collect();
    let samples = samples.as_slice();
    let energies: Vec<f64> = samples
        .chunks(FRAME)
        .map(|frame| {
            frame
                .iter()
                .map(|&s| f64::from(s) * f64::from(s))
                .sum::<f64>()
                / frame.len() as f64
        })
        .collect();
    if energies.len() < 2 {
        return Vec::new();
    }
    let mut sorted = energies.clone();
    sorted.sort_by(f64::total_cmp);
    let peak = sorted[sorted.len() - 1];
    if peak <= 0.0 {
        return Vec::new();
    }
    let floor = sorted[(sorted.len() as f64 * FLOOR_PERCENTILE) as usize].max(peak * 1e-12);
    let over_floor = floor * db(params.threshold_db);
    let rise = db(params.rise_db);
    let gap_frames = ((params.min_gap_s * f64::from(rate_hz)) / FRAME as f64).ceil() as usize;
    let mut taps = Vec::new();
    let mut next_allowed = 0usize;
    for i in 1..energies.len() {
        if i < next_allowed {
            continue;
        }
        // What came just before (fewer frames at the very start of the recording).
        let before = &energies[i.saturating_sub(BACKGROUND_FRAMES)..i];
        let background = before.iter().sum::<f64>() / before.len() as f64;
        let e = energies[i];
        if e >= over_floor && e >= background.max(floor) * rise {
            let start = i * FRAME;
            let end = (start + FRAME).min(samples.len());
            let level = (background.sqrt() * 3.0).max(over_floor.sqrt() * 0.5);
            let at = samples[start..end]
                .iter()
                .position(|&s| f64::from(s.abs()) >= level)
                .map_or(start, |k| start + k);
            taps.push(at);
            next_allowed = i + gap_frames.max(1);
        }
    }
    taps
}

#[cfg(test)]
mod tests {
    use super::*;

    fn session(rate: u32, onsets: &[usize], len: usize, noise: f32, seed: u32) -> Vec<f32> {
        let mut state = seed;
        let mut low = 0.0f32;
        let mut out: Vec<f32> = (0..len)
            .map(|i| {
                state = state.wrapping_mul(1_664_525).wrapping_add(1_013_904_223);
                let white = (state >> 8) as f32 / (1u32 << 24) as f32 - 0.5;
                low += 0.1 * (white - low);
                let hum = (2.0 * std::f32::consts::PI * 110.0 * i as f32 / rate as f32).sin();
                noise * (4.0 * low + 0.3 * hum)
            })
            .collect();
        for &onset in onsets {
            for (n, out) in out[onset..].iter_mut().enumerate().take(rate as usize) {
                let t = n as f32 / rate as f32;
                *out += 0.4 * (-t * 12.0).exp() * (2.0 * std::f32::consts::PI * 900.0 * t).sin();
                // The plunger's return, 60 ms later.
                if (n as f32 - 0.06 * rate as f32).abs() < 40.0 {
                    *out += 0.05;
                }
            }
        }
        out
    }

    #[test]
    fn taps_in_noise_are_found_once_each_and_ringing_is_not_a_tap() {
        let rate = 22_050;
        let onsets = [3_000, 20_000, 27_000, 60_000, 61_500 + 4_000, 100_000];
        let samples = session(rate, &onsets, 130_000, 0.02, 7);
        let found = find_taps(&samples, rate, OnsetParams::default());
        assert_eq!(found.len(), onsets.len(), "{found:?}");
        for (f, o) in found.iter().zip(onsets) {
            assert!(f.abs_diff(o) <= 64, "found {f}, true {o}");
        }
    }

    #[test]
    fn silence_and_pure_noise_have_no_taps() {
        assert!(find_taps(&[0.0; 50_000], 22_050, OnsetParams::default()).is_empty());
        assert!(find_taps(&[], 22_050, OnsetParams::default()).is_empty());
        let noise = session(22_050, &[], 200_000, 0.05, 3);
        assert!(find_taps(&noise, 22_050, OnsetParams::default()).is_empty());
    }
}
