//! Tapping sounds, synthesised: what the simulated tap head records and what the default model
//! is trained on.
//!
//! An impact excites an object's modes (modal synthesis): each material has its own mode
//! frequency ratios, base frequency range, damping and brightness; a bigger object rings lower
//! and longer, and where it is hit weights the modes (a mode with a node at the tap point is
//! barely excited). The solenoid adds its click (every tap, the empty one too); a Schroeder
//! reverberator adds the room. Two microphones: the front one near the tapper, the rear one near
//! the noise. Robot motor noise (harmonics of the motor's speed) and ambient noise reach both
//! through different FIR paths, so a rear-referenced adaptive filter can cancel them; the tap
//! leaks faintly into the rear microphone. Everything is deterministic under a seed.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use tapmap_schemas::Material;

use crate::{Clip, CLIP_SAMPLES, CLIP_SAMPLE_RATE_HZ};

/// The modal model of each class; `None` for the empty tap (nothing is hit) and for a class
/// that is not one of the paper's eight (the synthesiser has no model of it: the tip hears
/// nothing, and the caller is told, see [`can_synthesise`]).
fn modal_model(material: Material) -> Option<ModalModel> {
    let model = |ratios: &'static [f32], base_hz, decay_s, brightness, roughness, gain| {
        Some(ModalModel {
            ratios,
            base_hz,
            decay_s,
            brightness,
            roughness,
            gain,
        })
    };
    match material {
        // A thin metal cabinet or bin: inharmonic plate modes, long ring.
        Material::Metal => model(
            &[1.0, 2.32, 3.87, 5.41, 7.13, 9.02],
            (380.0, 900.0),
            (0.25, 0.6),
            0.9,
            0.0,
            0.5,
        ),
        // A door or table: low modes, short.
        Material::Wood => model(
            &[1.0, 2.76, 5.40, 8.93],
            (260.0, 480.0),
            (0.03, 0.06),
            0.55,
            0.15,
            0.7,
        ),
        // A pane: high, bright, fairly long.
        Material::Glass => model(
            &[1.0, 2.14, 3.62, 5.25, 7.11],
            (1300.0, 2600.0),
            (0.12, 0.3),
            1.0,
            0.0,
            0.4,
        ),
        // A plastic bin: mid modes, damped.
        Material::Plastic => model(
            &[1.0, 1.58, 2.91, 4.17],
            (600.0, 1100.0),
            (0.01, 0.025),
            0.6,
            0.25,
            0.6,
        ),
        // A box: a dull low thump, heavily damped, with rustle.
        Material::Cardboard => model(
            &[1.0, 1.9, 3.1],
            (110.0, 260.0),
            (0.008, 0.02),
            0.3,
            0.6,
            0.6,
        ),
        // A pillar: a hard click and almost no ring.
        Material::Concrete => model(
            &[1.0, 1.47, 2.31, 3.05],
            (900.0, 1800.0),
            (0.003, 0.008),
            0.8,
            0.5,
            0.5,
        ),
        // Hardboard on studs: a hollow mid resonance.
        Material::Wall => model(
            &[1.0, 1.52, 2.71, 4.43],
            (95.0, 190.0),
            (0.04, 0.08),
            0.5,
            0.35,
            0.7,
        ),
        _ => None,
    }
}

/// True for the classes the synthesiser has a sound for: the paper's eight.
pub fn can_synthesise(material: Material) -> bool {
    material.is_paper_class()
}

#[derive(Debug, Clone, Copy)]
struct ModalModel {
    ratios: &'static [f32],
    base_hz: (f32, f32),
    decay_s: (f32, f32),
    /// How fast higher modes fall off (1: not at all).
    brightness: f32,
    /// Share of a damped noise burst (contact roughness, rustle).
    roughness: f32,
    gain: f32,
}

/// What the tap hits and how it is recorded.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TapScene {
    pub material: Material,
    /// Object size relative to a typical one (1.0): bigger rings lower and longer.
    pub size: f32,
    /// Where along the object the tap lands, 0..1 (weights the modes).
    pub position: f32,
}

/// Noise and room.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SynthParams {
    /// RMS of the motor noise at the front microphone (0: none).
    pub motor_rms: f32,
    /// RMS of the ambient (broadband) noise at the front microphone (0: none).
    pub ambient_rms: f32,
    /// Room reverberation mix (0: dry).
    pub reverb: f32,
    /// Onset of the impact in the clip, seconds.
    pub onset_s: f32,
    /// What strikes the surface.
    pub excitation: Excitation,
    /// The front microphone's frequency response.
    pub mic: MicResponse,
    /// The room: its reverberation time relative to the default room's (1.0), and its size
    /// (the reverberator's delays) relative to it.
    pub room_decay: f32,
    pub room_size: f32,
}

impl Default for SynthParams {
    fn default() -> Self {
        Self {
            motor_rms: 0.01,
            ambient_rms: 0.005,
            reverb: 0.15,
            onset_s: 0.1,
            excitation: Excitation::Solenoid,
            mic: MicResponse::FLAT,
            room_decay: 1.0,
            room_size: 1.0,
        }
    }
}

/// What strikes the surface.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Excitation {
    /// The robot's solenoid: a sharp impact and the plunger's click, and its return 60 ms on.
    #[default]
    Solenoid,
    /// A knuckle: a soft, longer contact (the higher modes barely excited), no click.
    Knuckle,
    /// A hammer: a hard, bright impact with its own sharp click, no plunger return.
    Hammer,
}

impl Excitation {
    pub const ALL: [Excitation; 3] = [Self::Solenoid, Self::Knuckle, Self::Hammer];

    pub fn name(self) -> &'static str {
        match self {
            Self::Solenoid => "solenoid",
            Self::Knuckle => "knuckle",
            Self::Hammer => "hammer",
        }
    }

    /// The contact's corner frequency: modes above it are excited less (a longer contact is a
    /// lower corner). `None`: an ideal impulse.
    fn contact_hz(self) -> Option<f32> {
        match self {
            Self::Solenoid => None,
            Self::Knuckle => Some(700.0),
            Self::Hammer => Some(6000.0),
        }
    }
}

/// A microphone's frequency response: a low shelf at 250 Hz, a high shelf at 4 kHz and one
/// peak, each in dB (all zero: flat).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MicResponse {
    pub low_shelf_db: f32,
    pub high_shelf_db: f32,
    pub peak_hz: f32,
    pub peak_db: f32,
}

impl MicResponse {
    pub const FLAT: Self = Self {
        low_shelf_db: 0.0,
        high_shelf_db: 0.0,
        peak_hz: 1000.0,
        peak_db: 0.0,
    };

    /// `signal` as this microphone hears it.
    pub fn apply(&self, signal: &[f32]) -> Vec<f32> {
        use biquad::{Biquad, Coefficients, DirectForm2Transposed, ToHertz, Type};
        let rate = (CLIP_SAMPLE_RATE_HZ as f32).hz();
        let nyquist_safe = |hz: f32| hz.clamp(20.0, 0.45 * CLIP_SAMPLE_RATE_HZ as f32);
        let sections = [
            (Type::LowShelf(self.low_shelf_db), 250.0, 0.707),
            (Type::HighShelf(self.high_shelf_db), 4000.0, 0.707),
            (Type::PeakingEQ(self.peak_db), self.peak_hz, 1.2),
        ];
        let mut out = signal.to_vec();
        for (kind, hz, q) in sections {
            let gain_db = match kind {
                Type::LowShelf(g) | Type::HighShelf(g) | Type::PeakingEQ(g) => g,
                _ => 0.0,
            };
            if gain_db == 0.0 || !gain_db.is_finite() {
                continue;
            }
            let Ok(coefficients) =
                Coefficients::<f32>::from_params(kind, rate, nyquist_safe(hz).hz(), q)
            else {
                continue;
            };
            let mut filter = DirectForm2Transposed::<f32>::new(coefficients);
            for sample in &mut out {
                *sample = filter.run(*sample);
            }
        }
        out
    }
}

/// Which parts of a recording `SynthParams::vary` draws anew.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Variation {
    pub mic: bool,
    pub room: bool,
    pub excitation: bool,
    /// The noise level (the SNR).
    pub snr: bool,
}

impl Variation {
    pub const ALL: Self = Self {
        mic: true,
        room: true,
        excitation: true,
        snr: true,
    };

    pub fn is_none(&self) -> bool {
        *self == Self::default()
    }
}

impl SynthParams {
    /// These parameters with the parts `variation` names drawn at random: a microphone
    /// (shelves of ±6 and ±9 dB, a peak of ±8 dB at 0.5–5 kHz), a room (reverberation 0.4–2.5×
    /// as long, 0.6–1.6× as big, mixed 0.05–0.5), an excitation (solenoid, knuckle or
    /// hammer) and the noise (scaled 0.25–4×, log-uniformly).
    pub fn vary(mut self, variation: Variation, rng: &mut impl Rng) -> Self {
        if variation.mic {
            self.mic = MicResponse {
                low_shelf_db: rng.gen_range(-6.0..6.0),
                high_shelf_db: rng.gen_range(-9.0..9.0),
                peak_hz: (rng.gen_range(500f32.ln()..5000f32.ln())).exp(),
                peak_db: rng.gen_range(-8.0..8.0),
            };
        }
        if variation.room {
            self.room_decay = rng.gen_range(0.4..2.5);
            self.room_size = rng.gen_range(0.6..1.6);
            self.reverb = rng.gen_range(0.05..0.5);
        }
        if variation.excitation {
            self.excitation = Excitation::ALL[rng.gen_range(0..Excitation::ALL.len())];
        }
        if variation.snr {
            let factor = rng.gen_range(0.25f32.ln()..4f32.ln()).exp();
            self.motor_rms *= factor;
            self.ambient_rms *= factor;
        }
        self
    }
}

/// A synthesised recording: the stereo clip (front, rear) and the clean tap at the front
/// microphone (for measuring what a denoiser achieves).
#[derive(Debug, Clone)]
pub struct Recording {
    pub clip: Clip,
    pub clean_front: Vec<f32>,
}

/// Synthesises one tap recording of `CLIP_SAMPLES` samples at `CLIP_SAMPLE_RATE_HZ`.
pub fn synthesise(scene: TapScene, params: SynthParams, seed: u64) -> Recording {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let rate = CLIP_SAMPLE_RATE_HZ as f32;
    let len = CLIP_SAMPLES;
    // Onset jitter of ±5 ms, as a real trigger has.
    let onset = ((params.onset_s + rng.gen_range(-0.005..0.005)).max(0.0) * rate) as usize;
    let onset = onset.min(len - 1);
    let size = scene.size.clamp(0.2, 5.0);
    let position = scene.position.clamp(0.02, 0.98);
    let mut dry = vec![0.0f32; len];

    if let Some(model) = modal_model(scene.material) {
        let base_hz = rng.gen_range(model.base_hz.0..model.base_hz.1) / size;
        let decay_s = rng.gen_range(model.decay_s.0..model.decay_s.1) * size.sqrt();
        for (k, ratio) in model.ratios.iter().enumerate() {
            // Each mode detuned a little (objects differ); above Nyquist it is dropped.
            let hz = base_hz * ratio * rng.gen_range(0.97..1.03);
            if hz >= rate * 0.45 {
                continue;
            }
            let shape = (std::f32::consts::PI * (k + 1) as f32 * position)
                .sin()
                .abs();
            let contact = params
                .excitation
                .contact_hz()
                .map_or(1.0, |corner| 1.0 / (1.0 + (hz / corner).powi(2)));
            let amplitude =
                model.gain * model.brightness.powi(k as i32) * (0.2 + 0.8 * shape) * contact;
            let tau = decay_s / (1.0 + 0.5 * k as f32);
            let phase = rng.gen_range(0.0..std::f32::consts::TAU);
            for (n, out) in dry[onset..].iter_mut().enumerate() {
                let t = n as f32 / rate;
                let envelope = (-t / tau).exp();
                if envelope < 1e-5 {
                    break;
                }
                *out += amplitude * envelope * (std::f32::consts::TAU * hz * t + phase).sin();
            }
        }
        // Contact roughness: a short damped noise burst, low-passed.
        let burst_tau = 0.004 + 0.01 * model.roughness;
        let mut low = 0.0f32;
        for (n, out) in dry[onset..].iter_mut().enumerate() {
            let t = n as f32 / rate;
            let envelope = (-t / burst_tau).exp();
            if envelope < 1e-4 {
                break;
            }
            low += 0.3 * (rng.gen_range(-1.0f32..1.0) - low);
            *out += model.roughness * 0.4 * envelope * low;
        }
    }
    // The solenoid: a sharp click at the onset (every tap), and its plunger's return later; a
    // hammer's own click is sharper and louder; a knuckle makes none.
    let clicks: &[(usize, f32, f32)] = match params.excitation {
        Excitation::Solenoid => &[
            (onset, 0.12, 0.0006),
            (onset + (0.06 * rate) as usize, 0.04, 0.0006),
        ],
        Excitation::Hammer => &[(onset, 0.2, 0.0003)],
        Excitation::Knuckle => &[],
    };
    for &(at, gain, tau_s) in clicks {
        for n in 0..(0.003 * rate) as usize {
            if at + n >= len {
                break;
            }
            let envelope = (-(n as f32) / (tau_s * rate)).exp();
            dry[at + n] += gain * envelope * rng.gen_range(-1.0f32..1.0);
        }
    }
    let room = schroeder_reverb(&dry, params.room_decay, params.room_size);
    let clean_front: Vec<f32> = dry
        .iter()
        .zip(&room)
        .map(|(d, r)| d + params.reverb * r)
        .collect();
    let clean_front = if params.mic == MicResponse::FLAT {
        clean_front
    } else {
        params.mic.apply(&clean_front)
    };

    // Noise sources, and their paths to the two microphones.
    let source = robot_noise(len, params.motor_rms, params.ambient_rms, &mut rng);
    let noise_front = fir(&source, &NOISE_TO_FRONT);
    let noise_rear = fir(&source, &NOISE_TO_REAR);
    let leak: Vec<f32> = fir(&clean_front, &[0.0, 0.0, 0.0, 0.05]);
    let front = clean_front
        .iter()
        .zip(&noise_front)
        .map(|(c, n)| c + n)
        .collect();
    let rear = noise_rear.iter().zip(&leak).map(|(n, l)| n + l).collect();
    Recording {
        clip: Clip {
            sample_rate_hz: CLIP_SAMPLE_RATE_HZ,
            channels: vec![front, rear],
        },
        clean_front,
    }
}

/// Robot noise at its source: the motor (six harmonics of a speed drawn from 80–150 Hz) at
/// `motor_rms` plus low-passed broadband noise at `ambient_rms`, `len` samples at 22 050 Hz.
pub fn robot_noise(len: usize, motor_rms: f32, ambient_rms: f32, rng: &mut impl Rng) -> Vec<f32> {
    let rate = CLIP_SAMPLE_RATE_HZ as f32;
    let motor_hz = rng.gen_range(80.0f32..150.0);
    let motor_phase: Vec<f32> = (0..6)
        .map(|_| rng.gen_range(0.0..std::f32::consts::TAU))
        .collect();
    let motor: Vec<f32> = (0..len)
        .map(|n| {
            let t = n as f32 / rate;
            (1..=6)
                .map(|h| {
                    (std::f32::consts::TAU * motor_hz * h as f32 * t + motor_phase[h - 1]).sin()
                        / h as f32
                })
                .sum::<f32>()
        })
        .collect();
    let mut low = 0.0f32;
    let ambient: Vec<f32> = (0..len)
        .map(|_| {
            low += 0.2 * (rng.gen_range(-1.0f32..1.0) - low);
            low + 0.2 * rng.gen_range(-1.0f32..1.0)
        })
        .collect();
    scale_to_rms(&motor, motor_rms)
        .iter()
        .zip(scale_to_rms(&ambient, ambient_rms))
        .map(|(m, a)| m + a)
        .collect()
}

fn scale_to_rms(signal: &[f32], rms: f32) -> Vec<f32> {
    let current = (signal.iter().map(|s| s * s).sum::<f32>() / signal.len().max(1) as f32).sqrt();
    let gain = if current > 0.0 { rms / current } else { 0.0 };
    signal.iter().map(|s| s * gain).collect()
}

/// The acoustic paths from the noise (motors, under the robot's rear) to the two microphones:
/// fixed by the robot's build, so an adaptive filter learns them once and keeps them from clip
/// to clip. The rear microphone hears the noise first and most directly.
const NOISE_TO_REAR: [f32; 6] = [0.92, 0.31, -0.12, 0.06, 0.03, -0.01];
const NOISE_TO_FRONT: [f32; 10] = [0.0, 0.0, 0.0, 0.55, 0.34, 0.12, -0.09, 0.05, 0.02, -0.01];

fn fir(signal: &[f32], path: &[f32]) -> Vec<f32> {
    (0..signal.len())
        .map(|n| {
            path.iter()
                .enumerate()
                .take(n + 1)
                .map(|(k, h)| h * signal[n - k])
                .sum()
        })
        .collect()
}

/// Schroeder's reverberator: four parallel feedback combs, then two all-passes (a room of
/// RT60 about 0.3 s at 22 050 Hz), its reverberation `decay` times as long and its delays
/// `size` times as long.
fn schroeder_reverb(input: &[f32], decay: f32, size: f32) -> Vec<f32> {
    let combs = [
        (1116usize, 0.77f32),
        (1188, 0.76),
        (1277, 0.75),
        (1356, 0.74),
    ];
    let default_room = decay == 1.0 && size == 1.0;
    let mut wet = vec![0.0f32; input.len()];
    for (delay, feedback) in combs {
        // A comb's feedback g over a delay of d samples decays 60 dB in -3 d / log10(g)
        // samples: scaling both the delay and the time keeps g^(size / decay).
        let (delay, feedback) = if default_room {
            (delay, feedback)
        } else {
            let decay = decay.clamp(0.05, 20.0);
            let size = size.clamp(0.1, 10.0);
            (
                ((delay as f32 * size).round() as usize).max(1),
                feedback.powf(size / decay).min(0.98),
            )
        };
        let mut line = vec![0.0f32; input.len()];
        for n in 0..input.len() {
            let back = if n >= delay { line[n - delay] } else { 0.0 };
            line[n] = input[n] + feedback * back;
            wet[n] += 0.25 * back;
        }
    }
    for (delay, gain) in [(225usize, 0.5f32), (556, 0.5)] {
        let mut out = vec![0.0f32; wet.len()];
        for n in 0..wet.len() {
            let delayed_in = if n >= delay { wet[n - delay] } else { 0.0 };
            let delayed_out = if n >= delay { out[n - delay] } else { 0.0 };
            out[n] = -gain * wet[n] + delayed_in + gain * delayed_out;
        }
        wet = out;
    }
    wet
}

#[cfg(test)]
mod tests {
    use super::*;

    fn scene(material: Material) -> TapScene {
        TapScene {
            material,
            size: 1.0,
            position: 0.3,
        }
    }

    #[test]
    fn the_same_seed_gives_the_same_clip_and_another_seed_another() {
        let a = synthesise(scene(Material::Metal), SynthParams::default(), 7);
        let b = synthesise(scene(Material::Metal), SynthParams::default(), 7);
        let c = synthesise(scene(Material::Metal), SynthParams::default(), 8);
        assert_eq!(a.clip, b.clip);
        assert_ne!(a.clip, c.clip);
        assert_eq!(a.clip.channels.len(), 2);
        assert_eq!(a.clip.len(), CLIP_SAMPLES);
    }

    #[test]
    fn metal_rings_longer_than_cardboard_and_empty_taps_are_quiet() {
        let energy_after = |material, from_s: f32| {
            let recording = synthesise(
                scene(material),
                SynthParams {
                    motor_rms: 0.0,
                    ambient_rms: 0.0,
                    ..SynthParams::default()
                },
                3,
            );
            let from = (from_s * CLIP_SAMPLE_RATE_HZ as f32) as usize;
            recording.clean_front[from..]
                .iter()
                .map(|s| s * s)
                .sum::<f32>()
        };
        let metal = energy_after(Material::Metal, 0.3);
        let cardboard = energy_after(Material::Cardboard, 0.3);
        assert!(metal > 100.0 * cardboard, "{metal} vs {cardboard}");
        let empty = energy_after(Material::Empty, 0.0);
        let wood = energy_after(Material::Wood, 0.0);
        assert!(wood > 10.0 * empty, "{wood} vs {empty}");
    }

    #[test]
    fn bigger_objects_ring_lower() {
        // The zero crossings of the dry ring, counted over 50 ms after the click.
        let crossings = |size| {
            let recording = synthesise(
                TapScene {
                    material: Material::Metal,
                    size,
                    position: 0.5,
                },
                SynthParams {
                    motor_rms: 0.0,
                    ambient_rms: 0.0,
                    reverb: 0.0,
                    onset_s: 0.1,
                    ..SynthParams::default()
                },
                5,
            );
            let from = (0.12 * CLIP_SAMPLE_RATE_HZ as f32) as usize;
            let window = &recording.clean_front[from..from + 1100];
            window
                .windows(2)
                .filter(|w| w[0].signum() != w[1].signum())
                .count()
        };
        assert!(crossings(2.0) < crossings(0.5));
    }

    /// Energy of `signal` above `hz` (by a first-difference high-pass, crude but monotone).
    fn high_energy(signal: &[f32]) -> f32 {
        signal.windows(2).map(|w| (w[1] - w[0]).powi(2)).sum()
    }

    fn quiet(params: SynthParams) -> SynthParams {
        SynthParams {
            motor_rms: 0.0,
            ambient_rms: 0.0,
            ..params
        }
    }

    #[test]
    fn a_microphone_a_room_and_an_excitation_each_change_the_sound() {
        let base = quiet(SynthParams::default());
        let front =
            |params: SynthParams| synthesise(scene(Material::Glass), params, 11).clean_front;
        let plain = front(base);
        let total = |s: &[f32]| s.iter().map(|v| v * v).sum::<f32>();
        // A bright microphone boosts the highs.
        let bright = front(SynthParams {
            mic: MicResponse {
                high_shelf_db: 9.0,
                ..MicResponse::FLAT
            },
            ..base
        });
        assert!(high_energy(&bright) > 2.0 * high_energy(&plain));
        // A knuckle excites the high modes far less than a hammer.
        let knuckle = front(SynthParams {
            excitation: Excitation::Knuckle,
            ..base
        });
        let hammer = front(SynthParams {
            excitation: Excitation::Hammer,
            ..base
        });
        assert!(high_energy(&hammer) > 4.0 * high_energy(&knuckle));
        // A longer room rings on after the tap.
        let late = |s: &[f32]| total(&s[(0.6 * 22_050.0) as usize..]);
        let cardboard =
            |params: SynthParams| synthesise(scene(Material::Cardboard), params, 11).clean_front;
        let long_room = cardboard(SynthParams {
            room_decay: 2.5,
            reverb: 0.3,
            ..base
        });
        let short_room = cardboard(SynthParams {
            room_decay: 0.4,
            reverb: 0.3,
            ..base
        });
        assert!(
            late(&long_room) > 3.0 * late(&short_room),
            "{} vs {}",
            late(&long_room),
            late(&short_room)
        );
        assert!(plain.iter().chain(&long_room).all(|s| s.is_finite()));
    }

    #[test]
    fn vary_draws_only_the_parts_it_is_asked_to_under_a_seed() {
        let base = SynthParams::default();
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let mic_only = base.vary(
            Variation {
                mic: true,
                ..Variation::default()
            },
            &mut rng,
        );
        assert_ne!(mic_only.mic, base.mic);
        assert_eq!(
            (
                mic_only.room_decay,
                mic_only.reverb,
                mic_only.excitation,
                mic_only.motor_rms
            ),
            (
                base.room_decay,
                base.reverb,
                base.excitation,
                base.motor_rms
            )
        );
        let all = |seed| base.vary(Variation::ALL, &mut ChaCha8Rng::seed_from_u64(seed));
        assert_eq!(all(3), all(3));
        assert_ne!(all(3), all(4));
        assert_eq!(base.vary(Variation::default(), &mut rng), base);
        let excitations: std::collections::BTreeSet<&str> =
            (0..30).map(|seed| all(seed).excitation.name()).collect();
        assert_eq!(excitations.len(), 3);
    }
}
