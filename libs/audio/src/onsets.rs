//! The taps in a long recording (a minute of tapping one surface): onsets found on the energy
//! envelope, against the recording's own noise floor, at least a minimum gap apart.
//!
//! The envelopes are the energy of short frames (32 samples, 1.5 ms at 22 050 Hz) of the signal
//! and of its first difference (which keeps a strike's broadband energy and drops most of the
//! motor's hum and of the low modes still ringing from the tap before). A frame is an
//! onset when, on either envelope, its energy is both [`OnsetParams::threshold_db`] above the noise floor (a low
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
/// What a frame must rise on the signal's own envelope beyond [`OnsetParams::rise_db`], dB.
const RAW_EXTRA_RISE_DB: f64 = 10.0;
/// The noise floor is this percentile of the frame energies.
const FLOOR_PERCENTILE: f64 = 0.2;

fn db(ratio_db: f64) -> f64 {
    10f64.powf(ratio_db / 10.0)
}

/// The mean energy of each `frame`-sample frame of `samples` (the last one may be shorter).
pub fn frame_energies(samples: &[f32], frame: usize) -> Vec<f64> {
    samples
        .chunks(frame.max(1))
        .map(|frame| {
            frame
                .iter()
                .map(|&s| f64::from(s) * f64::from(s))
                .sum::<f64>()
                / frame.len() as f64
        })
        .collect()
}

/// One signal's envelope and the levels a tap must pass on it.
struct Envelope<'a> {
    samples: &'a [f32],
    energies: Vec<f64>,
    floor: f64,
    over_floor: f64,
}

impl<'a> Envelope<'a> {
    fn new(samples: &'a [f32], params: &OnsetParams) -> Option<Self> {
        let energies = frame_energies(samples, FRAME);
        let mut sorted = energies.clone();
        sorted.sort_by(f64::total_cmp);
        let peak = *sorted.last()?;
        if energies.len() < 2 || peak <= 0.0 {
            return None;
        }
        let floor = sorted[(sorted.len() as f64 * FLOOR_PERCENTILE) as usize].max(peak * 1e-12);
        Some(Self {
            samples,
            energies,
            floor,
            over_floor: floor * db(params.threshold_db),
        })
    }

    /// Where in frame `i` the tap starts, if frame `i` is one.
    fn onset_in(&self, i: usize, rise: f64) -> Option<usize> {
        // What came just before (fewer frames at the very start of the recording).
        let before = &self.energies[i.saturating_sub(BACKGROUND_FRAMES)..i];
        let background = before.iter().sum::<f64>() / before.len() as f64;
        let e = self.energies[i];
        if e < self.over_floor || e < background.max(self.floor) * rise {
            return None;
        }
        let start = i * FRAME;
        let end = (start + FRAME).min(self.samples.len());
        let level = (background.sqrt() * 3.0).max(self.over_floor.sqrt() * 0.5);
        Some(
            self.samples[start..end]
                .iter()
                .position(|&s| f64::from(s.abs()) >= level)
                .map_or(start, |k| start + k),
        )
    }
}

/// The sample index of every tap in `samples` (`rate_hz` sets the minimum gap), in order.
///
/// Two envelopes are watched: the signal's own energy (a knock whose sound is mostly low, a
/// knuckle on wood) and its first difference's (a strike's broadband click over the motor's
/// hum and the low modes still ringing from the tap before, which the difference mostly
/// drops). A frame that is an onset on either is a tap.
pub fn find_taps(samples: &[f32], rate_hz: u32, params: OnsetParams) -> Vec<usize> {
    let difference: Vec<f32> = std::iter::once(0.0)
        .chain(samples.windows(2).map(|w| w[1] - w[0]))
        .collect();
    let (Some(raw), Some(difference)) = (
        Envelope::new(samples, &params),
        Envelope::new(&difference, &params),
    ) else {
        return Vec::new();
    };
    let rise = db(params.rise_db);
    // On the signal itself a room's echo of a loud tap rises too: a low knock must rise more.
    let raw_rise = db(params.rise_db + RAW_EXTRA_RISE_DB);
    let gap_frames = ((params.min_gap_s * f64::from(rate_hz)) / FRAME as f64).ceil() as usize;
    let mut taps = Vec::new();
    let mut next_allowed = 0usize;
    for i in 1..raw.energies.len() {
        if i < next_allowed {
            continue;
        }
        let found = match (raw.onset_in(i, raw_rise), difference.onset_in(i, rise)) {
            (Some(a), Some(b)) => Some(a.min(b)),
            (a, b) => a.or(b),
        };
        if let Some(at) = found {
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
    fn a_low_knock_with_no_click_is_found_on_the_signal_itself() {
        let rate = 22_050;
        let mut samples = session(rate, &[], 60_000, 0.01, 9);
        for (n, s) in samples[30_000..].iter_mut().enumerate() {
            let t = n as f32 / rate as f32;
            // 300 Hz, no click: the first difference alone would hardly see it.
            *s += 0.3 * (-t * 8.0).exp() * (2.0 * std::f32::consts::PI * 300.0 * t).sin();
        }
        let found = find_taps(&samples, rate, OnsetParams::default());
        assert_eq!(found.len(), 1, "{found:?}");
        assert!(found[0].abs_diff(30_000) <= 64, "{found:?}");
    }

    #[test]
    fn silence_and_pure_noise_have_no_taps() {
        assert!(find_taps(&[0.0; 50_000], 22_050, OnsetParams::default()).is_empty());
        assert!(find_taps(&[], 22_050, OnsetParams::default()).is_empty());
        let noise = session(22_050, &[], 200_000, 0.05, 3);
        assert!(find_taps(&noise, 22_050, OnsetParams::default()).is_empty());
    }
}
