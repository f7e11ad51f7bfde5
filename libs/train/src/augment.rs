//! Data augmentation for small sets of real recordings: each training clip is copied with a
//! random gain, a small time shift, a small speed change and robot noise mixed in (recorded
//! noise files, or tapmap's synthesised motor and ambient noise), and during training every
//! feature matrix may lose a few frames and coefficients (SpecAugment's time and frequency
//! masks). Everything is drawn from a seeded generator, so a run is reproducible.

use rand::{seq::SliceRandom, Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use tapmap_audio::{
    recording::find_onset, resample::resample, synth::robot_noise, Clip, CLIP_SAMPLES,
    CLIP_SAMPLE_RATE_HZ,
};

/// How each copy of a clip is varied.
#[derive(Debug, Clone, PartialEq)]
pub struct AudioAugment {
    /// The gain is drawn uniformly from ±this, in dB.
    pub gain_db: f32,
    /// The tap moves by up to this much, later or earlier (never earlier than its onset).
    pub shift_s: f32,
    /// The playback speed changes by up to this share (0.04: 96–104 %), which moves every
    /// frequency by as much.
    pub speed: f32,
    /// Share of the copies that get noise mixed in.
    pub noise_share: f32,
    /// The noise's level, drawn uniformly in dB below the clip's own RMS.
    pub snr_db: (f32, f32),
}

impl Default for AudioAugment {
    fn default() -> Self {
        Self {
            gain_db: 6.0,
            shift_s: 0.02,
            speed: 0.04,
            noise_share: 0.7,
            snr_db: (10.0, 30.0),
        }
    }
}

/// SpecAugment's masks on the MFCC matrix: up to `time_masks` runs of at most `max_frames`
/// frames and up to `freq_masks` runs of at most `max_coefficients` coefficients are set to
/// the coefficient's training mean (zero after the model's own standardisation).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SpecAugment {
    pub time_masks: usize,
    pub max_frames: usize,
    pub freq_masks: usize,
    pub max_coefficients: usize,
}

impl Default for SpecAugment {
    fn default() -> Self {
        Self {
            time_masks: 1,
            max_frames: 3,
            freq_masks: 1,
            max_coefficients: 2,
        }
    }
}

impl SpecAugment {
    pub const OFF: Self = Self {
        time_masks: 0,
        max_frames: 0,
        freq_masks: 0,
        max_coefficients: 0,
    };

    /// Masks `values` (`n_mfcc × frames`, row-major by coefficient) in place.
    pub fn apply(&self, values: &mut [f32], fill: &[f32], frames: usize, rng: &mut impl Rng) {
        let n_mfcc = fill.len();
        if frames == 0 || values.len() != n_mfcc * frames {
            return;
        }
        for _ in 0..rng.gen_range(0..=self.time_masks) {
            let width = rng.gen_range(0..=self.max_frames.min(frames));
            let start = rng.gen_range(0..=frames - width);
            for (c, &mean) in fill.iter().enumerate() {
                values[c * frames + start..c * frames + start + width].fill(mean);
            }
        }
        for _ in 0..rng.gen_range(0..=self.freq_masks) {
            let height = rng.gen_range(0..=self.max_coefficients.min(n_mfcc));
            let start = rng.gen_range(0..=n_mfcc - height);
            for (c, &mean) in fill.iter().enumerate().skip(start).take(height) {
                values[c * frames..(c + 1) * frames].fill(mean);
            }
        }
    }
}

/// Noise to mix into copies: recorded noise (mono, at the clip rate) when there is any, else
/// tapmap's synthesised robot noise.
#[derive(Debug, Clone, Default)]
pub struct NoiseBank {
    recordings: Vec<Vec<f32>>,
}

impl NoiseBank {
    /// Synthesised robot noise only.
    pub fn synthesised() -> Self {
        Self::default()
    }

    /// Recorded noise: each clip's first channel, resampled to 22 050 Hz. Clips shorter than
    /// one tap clip are repeated.
    pub fn recorded(clips: &[Clip]) -> Result<Self, String> {
        let mut recordings = Vec::new();
        for clip in clips {
            let Some(first) = clip.channels.first().filter(|c| !c.is_empty()) else {
                continue;
            };
            let at_rate = resample(
                std::slice::from_ref(first),
                clip.sample_rate_hz,
                CLIP_SAMPLE_RATE_HZ,
            )
            .map_err(|e| e.to_string())?;
            let samples = at_rate.into_iter().next().unwrap_or_default();
            if rms(&samples) > 0.0 {
                recordings.push(samples);
            }
        }
        if recordings.is_empty() {
            return Err("the noise recordings are silent or empty".into());
        }
        Ok(Self { recordings })
    }

    pub fn is_recorded(&self) -> bool {
        !self.recordings.is_empty()
    }

    /// `len` samples of noise at unit RMS.
    fn draw(&self, len: usize, rng: &mut impl Rng) -> Vec<f32> {
        let noise = match self.recordings.choose(rng) {
            Some(recording) => {
                let start = rng.gen_range(0..recording.len());
                recording
                    .iter()
                    .cycle()
                    .skip(start)
                    .take(len)
                    .copied()
                    .collect()
            }
            None => robot_noise(len, 1.0, rng.gen_range(0.2..1.0), rng),
        };
        let level = rms(&noise);
        if level > 0.0 {
            noise.iter().map(|n| n / level).collect()
        } else {
            noise
        }
    }
}

fn rms(samples: &[f32]) -> f32 {
    (samples.iter().map(|s| s * s).sum::<f32>() / samples.len().max(1) as f32).sqrt()
}

/// Speed changes are quantised to steps of 441 Hz in the source rate (2 %), so the resampler's
/// ratio stays small.
const SPEED_STEP_HZ: u32 = 441;

impl AudioAugment {
    /// One varied copy of `clip` (a fitted tap clip at 22 050 Hz: front, and rear if any).
    pub fn copy(&self, clip: &Clip, noise: &NoiseBank, rng: &mut impl Rng) -> Clip {
        let len = CLIP_SAMPLES;
        let mut channels = clip.channels.clone();
        // Speed: the clip played as if it had been recorded at another rate.
        let steps = (self.speed * CLIP_SAMPLE_RATE_HZ as f32 / SPEED_STEP_HZ as f32).floor() as i64;
        if steps > 0 {
            let step = rng.gen_range(-steps..=steps);
            let source_hz = (CLIP_SAMPLE_RATE_HZ as i64 + step * SPEED_STEP_HZ as i64) as u32;
            if step != 0 {
                if let Ok(resampled) = resample(&channels, source_hz, CLIP_SAMPLE_RATE_HZ) {
                    channels = resampled;
                }
            }
        }
        for channel in &mut channels {
            channel.resize(len, 0.0);
        }
        // Shift: later by up to shift_s, earlier by as much but never past the onset.
        let max_shift = (self.shift_s * CLIP_SAMPLE_RATE_HZ as f32) as i64;
        if max_shift > 0 {
            let onset = channels.first().map_or(0, |front| find_onset(front)) as i64;
            let margin = (0.002 * CLIP_SAMPLE_RATE_HZ as f32) as i64;
            let earliest = -(onset - margin).clamp(0, max_shift);
            let shift = rng.gen_range(earliest..=max_shift);
            for channel in &mut channels {
                *channel = shifted(channel, shift);
            }
        }
        // Gain, the same on both microphones.
        let gain = 10f32.powf(rng.gen_range(-self.gain_db..=self.gain_db) / 20.0);
        for channel in &mut channels {
            channel.iter_mut().for_each(|s| *s *= gain);
        }
        // Noise at a drawn SNR below the front's RMS; the rear microphone, nearer the noise,
        // hears it louder.
        if rng.gen::<f32>() < self.noise_share {
            let (low, high) = self.snr_db;
            let snr_db = if high > low {
                rng.gen_range(low..high)
            } else {
                low
            };
            let level =
                channels.first().map_or(0.0, |front| rms(front)) / 10f32.powf(snr_db / 20.0);
            let noise = noise.draw(len, rng);
            for (k, channel) in channels.iter_mut().enumerate() {
                let scale = if k == 0 { level } else { 1.6 * level };
                for (s, n) in channel.iter_mut().zip(&noise) {
                    *s += scale * n;
                }
            }
        }
        Clip {
            sample_rate_hz: CLIP_SAMPLE_RATE_HZ,
            channels,
        }
    }
}

/// `samples` moved by `shift` samples (later when positive), zeros where nothing is left.
fn shifted(samples: &[f32], shift: i64) -> Vec<f32> {
    let len = samples.len() as i64;
    (0..len)
        .map(|n| {
            let from = n - shift;
            if (0..len).contains(&from) {
                samples[from as usize]
            } else {
                0.0
            }
        })
        .collect()
}

/// `copies` varied copies of each clip (labels carried along), drawn on every core. Each copy
/// has its own generator seeded by `seed` and its place, so the result does not depend on how
/// many cores made it.
pub fn augmented_clips(
    clips: &[(Clip, usize)],
    copies: usize,
    augment: &AudioAugment,
    noise: &NoiseBank,
    seed: u64,
    progress: impl FnMut(),
) -> Vec<(Clip, usize)> {
    let jobs: Vec<(usize, usize)> = (0..clips.len())
        .flat_map(|clip| (0..copies).map(move |copy| (clip, copy)))
        .collect();
    crate::dataset::parallel_map(
        &jobs,
        |_, &(clip, copy)| {
            let mut rng = ChaCha8Rng::seed_from_u64(
                seed ^ (clip as u64).wrapping_mul(0x9e37_79b9_7f4a_7c15) ^ (copy as u64) << 48,
            );
            let (source, label) = &clips[clip];
            (augment.copy(source, noise, &mut rng), *label)
        },
        progress,
    )
}

/// Copies per clip when none is asked for: enough that an epoch holds about 2 000 examples,
/// at most 8 (a large set needs none).
pub fn auto_copies(clips: usize) -> usize {
    (2000 / clips.max(1)).saturating_sub(1).min(8)
}

#[cfg(test)]
mod tests {
    use tapmap_audio::{synthesise, Material, SynthParams, TapScene};

    use super::*;

    fn knock() -> Clip {
        let scene = TapScene {
            material: Material::Wood,
            size: 1.0,
            position: 0.3,
        };
        synthesise(scene, SynthParams::default(), 3).clip
    }

    #[test]
    fn a_copy_is_a_clip_of_the_same_shape_but_not_the_same_samples() {
        let clip = knock();
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let augment = AudioAugment::default();
        for _ in 0..10 {
            let copy = augment.copy(&clip, &NoiseBank::synthesised(), &mut rng);
            assert_eq!(copy.channels.len(), 2);
            assert!(copy.channels.iter().all(|c| c.len() == CLIP_SAMPLES));
            assert!(copy.channels.iter().flatten().all(|s| s.is_finite()));
            assert_ne!(copy, clip);
            // The tap is still in the clip: its onset moved by at most the shift, plus the
            // onset finder's own frame.
            let before = find_onset(&clip.channels[0]) as f32;
            let after = find_onset(&copy.channels[0]) as f32;
            assert!(
                (after - before).abs() <= 0.02 * 22_050.0 * 1.05 + 64.0,
                "{before} → {after}"
            );
        }
    }

    #[test]
    fn noise_comes_at_the_drawn_snr_and_recorded_noise_is_used_when_given() {
        let clip = knock();
        let augment = AudioAugment {
            gain_db: 0.0,
            shift_s: 0.0,
            speed: 0.0,
            noise_share: 1.0,
            snr_db: (20.0, 20.0),
        };
        let tone: Vec<f32> = (0..5000).map(|n| (n as f32 * 0.05).sin()).collect();
        let bank = NoiseBank::recorded(&[Clip {
            sample_rate_hz: 22_050,
            channels: vec![tone],
        }])
        .unwrap();
        assert!(bank.is_recorded());
        let mut rng = ChaCha8Rng::seed_from_u64(2);
        let copy = augment.copy(&clip, &bank, &mut rng);
        let added: Vec<f32> = copy.channels[0]
            .iter()
            .zip(&clip.channels[0])
            .map(|(a, b)| a - b)
            .collect();
        let snr = 20.0 * (rms(&clip.channels[0]) / rms(&added)).log10();
        assert!((snr - 20.0).abs() < 0.1, "{snr} dB");
        assert!(NoiseBank::recorded(&[Clip {
            sample_rate_hz: 22_050,
            channels: vec![vec![0.0; 100]],
        }])
        .is_err());
    }

    #[test]
    fn spec_augment_masks_whole_runs_with_the_mean_and_off_does_nothing() {
        let (n_mfcc, frames) = (40, 45);
        let original: Vec<f32> = (0..n_mfcc * frames).map(|i| i as f32 + 1000.0).collect();
        let fill: Vec<f32> = (0..n_mfcc).map(|c| -(c as f32)).collect();
        let mut rng = ChaCha8Rng::seed_from_u64(4);
        let mut masked_any = false;
        for _ in 0..20 {
            let mut values = original.clone();
            SpecAugment::default().apply(&mut values, &fill, frames, &mut rng);
            for (i, (&v, &o)) in values.iter().zip(&original).enumerate() {
                assert!(v == o || v == fill[i / frames]);
                masked_any |= v != o;
            }
        }
        assert!(masked_any);
        let mut values = original.clone();
        SpecAugment::OFF.apply(&mut values, &fill, frames, &mut rng);
        assert_eq!(values, original);
    }
}
