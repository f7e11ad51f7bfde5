//! NLMS against a direct implementation of its update equations, and on synthetic robot noise:
//! motor harmonics and broadband noise reaching both microphones through different FIR paths.

use tapmap_audio::{Nlms, NlmsParams};

/// A small deterministic generator (xorshift), uniform in [-1, 1).
struct Noise(u64);

impl Noise {
    fn next(&mut self) -> f32 {
        self.0 ^= self.0 << 13;
        self.0 ^= self.0 >> 7;
        self.0 ^= self.0 << 17;
        (self.0 >> 40) as f32 / (1u64 << 23) as f32 - 1.0
    }
}

fn convolve(signal: &[f32], path: &[f32]) -> Vec<f32> {
    (0..signal.len())
        .map(|n| {
            path.iter()
                .enumerate()
                .filter(|(k, _)| *k <= n)
                .map(|(k, h)| h * signal[n - k])
                .sum()
        })
        .collect()
}

/// Robot noise at the source: a 120 Hz motor with harmonics plus broadband noise.
fn robot_noise(len: usize, seed: u64) -> Vec<f32> {
    let mut noise = Noise(seed);
    (0..len)
        .map(|n| {
            let t = n as f32 / 22_050.0;
            let motor: f32 = (1..=5)
                .map(|h| (2.0 * std::f32::consts::PI * 120.0 * h as f32 * t).sin() / h as f32)
                .sum();
            0.05 * motor + 0.05 * noise.next()
        })
        .collect()
}

/// A tap: decaying modes from `onset`.
fn tap(len: usize, onset: usize, amplitude: f32) -> Vec<f32> {
    (0..len)
        .map(|n| {
            if n < onset {
                return 0.0;
            }
            let t = (n - onset) as f32 / 22_050.0;
            amplitude
                * ((-t / 0.03).exp() * (2.0 * std::f32::consts::PI * 900.0 * t).sin()
                    + 0.5 * (-t / 0.01).exp() * (2.0 * std::f32::consts::PI * 2700.0 * t).sin())
        })
        .collect()
}

const REAR_PATH: [f32; 4] = [0.9, 0.2, -0.1, 0.05];
const FRONT_PATH: [f32; 8] = [0.0, 0.0, 0.6, 0.3, 0.15, -0.05, 0.02, 0.01];

fn snr_db(clean: &[f32], signal: &[f32]) -> f32 {
    let power: f32 = clean.iter().map(|s| s * s).sum();
    let residual: f32 = clean
        .iter()
        .zip(signal)
        .map(|(c, s)| (s - c) * (s - c))
        .sum();
    10.0 * (power / residual).log10()
}

/// The update equations as written, in f64: y(n) = Σ w_k u(n−k); e(n) = d(n) − y(n);
/// w ← w + μ e(n) u(n) / (ε + u(n)·u(n)), except while the front's power over the last
/// `power_window` samples exceeds `double_talk_ratio` times the rear's. The outputs and the
/// final weights.
fn textbook(params: NlmsParams, front: &[f32], rear: &[f32]) -> (Vec<f64>, Vec<f64>) {
    let l = params.filter_len;
    let mut w = vec![0.0f64; l];
    let mut out = Vec::new();
    for n in 0..front.len() {
        let u: Vec<f64> = (0..l)
            .map(|k| if k <= n { rear[n - k] as f64 } else { 0.0 })
            .collect();
        let y: f64 = w.iter().zip(&u).map(|(w, u)| w * u).sum();
        let e = front[n] as f64 - y;
        out.push(e);
        let recent = n + 1 - (n + 1).min(params.power_window);
        let power = |x: &[f32]| {
            x[recent..=n]
                .iter()
                .map(|s| (*s as f64).powi(2))
                .sum::<f64>()
        };
        let ratio = params.double_talk_ratio as f64;
        if ratio > 0.0 && power(front) > ratio * power(rear).max(f64::MIN_POSITIVE) {
            continue;
        }
        let norm: f64 = u.iter().map(|u| u * u).sum();
        for (w, u) in w.iter_mut().zip(&u) {
            *w += params.step_size as f64 * e * u / (params.regularisation as f64 + norm);
        }
    }
    (out, w)
}

#[test]
fn the_filter_is_the_textbook_update() {
    // Filter lengths on and off the vector width, odd and even clips (the filter runs two
    // samples at a time), a one-sample clip, and double talk on and off.
    for (filter_len, len, double_talk_ratio, tap_at) in [
        (16, 2000, 0.0, None),
        (13, 1999, 0.0, None),
        (64, 777, 0.0, None),
        (5, 1, 0.0, None),
        (24, 1500, 4.0, Some(600)),
        (7, 1201, 4.0, Some(300)),
    ] {
        let params = NlmsParams {
            filter_len,
            step_size: 0.1,
            regularisation: 1e-3,
            double_talk_ratio,
            power_window: 64,
        };
        let source = robot_noise(len, 3 + filter_len as u64);
        let rear = convolve(&source, &REAR_PATH);
        let mut front = convolve(&source, &FRONT_PATH);
        if let Some(onset) = tap_at {
            for (f, t) in front.iter_mut().zip(tap(len, onset, 1.0)) {
                *f += t;
            }
        }
        let mut filter = Nlms::new(params).unwrap();
        let ours = filter.process(&front, &rear).unwrap();
        let (direct, weights) = textbook(params, &front, &rear);
        if tap_at.is_some() {
            assert!(ours.double_talk_samples > 0, "the tap pauses adaptation");
        }
        for (n, (ours, direct)) in ours.samples.iter().zip(&direct).enumerate() {
            assert!(
                (*ours as f64 - direct).abs() < 1e-4,
                "L {filter_len}, {len} samples, sample {n}: ours {ours} direct {direct}"
            );
        }
        for (ours, direct) in filter.weights().iter().zip(&weights) {
            assert!((*ours as f64 - direct).abs() < 1e-3, "{ours} vs {direct}");
        }
    }
}

#[test]
fn it_raises_the_snr_on_synthetic_robot_noise_and_keeps_the_tap() {
    let len = 22_528;
    let source = robot_noise(len, 11);
    let clean = tap(len, 8_000, 0.3);
    let rear = convolve(&source, &REAR_PATH);
    let noise_at_front = convolve(&source, &FRONT_PATH);
    let front: Vec<f32> = clean
        .iter()
        .zip(&noise_at_front)
        .map(|(c, n)| c + n)
        .collect();
    let mut filter = Nlms::new(NlmsParams::default()).unwrap();
    // A first clip of noise alone, as the tap head records between taps, trains the filter.
    let warm_source = robot_noise(len, 12);
    filter
        .process(
            &convolve(&warm_source, &FRONT_PATH),
            &convolve(&warm_source, &REAR_PATH),
        )
        .unwrap();
    let out = filter.process(&front, &rear).unwrap();
    let (before, after) = (snr_db(&clean, &front), snr_db(&clean, &out.samples));
    println!(
        "SNR {before:.1} dB -> {after:.1} dB; reported noise reduction {:.1} dB; {} double-talk samples",
        out.noise_reduction_db, out.double_talk_samples
    );
    assert!(after > before + 10.0, "SNR {before:.1} -> {after:.1} dB");
    assert!(out.noise_reduction_db > 10.0, "{}", out.noise_reduction_db);
    assert!(out.double_talk_samples > 0, "the tap was detected");
}

#[test]
fn a_loud_tap_does_not_wreck_the_filter() {
    let len = 22_528;
    let source = robot_noise(len, 21);
    let rear = convolve(&source, &REAR_PATH);
    let noise_at_front = convolve(&source, &FRONT_PATH);
    // A tap 30 times the noise, and a large step size.
    let clean = tap(len, 4_000, 3.0);
    let front: Vec<f32> = clean
        .iter()
        .zip(&noise_at_front)
        .map(|(c, n)| c + n)
        .collect();
    let params = NlmsParams {
        step_size: 0.5,
        ..NlmsParams::default()
    };
    let mut guarded = Nlms::new(params).unwrap();
    let mut unguarded = Nlms::new(NlmsParams {
        double_talk_ratio: 0.0,
        ..params
    })
    .unwrap();
    let guarded_out = guarded.process(&front, &rear).unwrap();
    let unguarded_out = unguarded.process(&front, &rear).unwrap();
    assert!(guarded
        .weights()
        .iter()
        .all(|w| w.is_finite() && w.abs() < 10.0));
    let (guarded_snr, unguarded_snr) = (
        snr_db(&clean, &guarded_out.samples),
        snr_db(&clean, &unguarded_out.samples),
    );
    println!("loud tap: SNR guarded {guarded_snr:.1} dB, unguarded {unguarded_snr:.1} dB");
    assert!(
        guarded_snr > unguarded_snr + 3.0,
        "double-talk detection keeps the tap: {guarded_snr:.1} vs {unguarded_snr:.1} dB"
    );
}

#[test]
fn mismatched_or_non_finite_channels_are_errors() {
    let mut filter = Nlms::new(NlmsParams::default()).unwrap();
    assert!(filter.process(&[0.0; 10], &[0.0; 9]).is_err());
    assert!(filter.process(&[0.0, f32::INFINITY], &[0.0, 0.0]).is_err());
    assert!(Nlms::new(NlmsParams {
        step_size: 2.5,
        ..NlmsParams::default()
    })
    .is_err());
}

#[test]
fn on_synthesised_tap_recordings_it_raises_the_snr() {
    use tapmap_audio::{synthesise, Material, SynthParams, TapScene};
    let params = SynthParams {
        motor_rms: 0.03,
        ambient_rms: 0.01,
        ..SynthParams::default()
    };
    let mut filter = Nlms::new(NlmsParams::default()).unwrap();
    let mut gains = Vec::new();
    // Clips one after another, as the tap head records them: the weights carry over.
    for (i, material) in Material::ALL.iter().enumerate() {
        let scene = TapScene {
            material: *material,
            size: 1.0,
            position: 0.4,
        };
        let recording = synthesise(scene, params, 100 + i as u64);
        let [front, rear] = [&recording.clip.channels[0], &recording.clip.channels[1]];
        let out = filter.process(front, rear).unwrap();
        if i >= 2 {
            let before = snr_db(&recording.clean_front, front);
            let after = snr_db(&recording.clean_front, &out.samples);
            println!("{}: SNR {before:.1} -> {after:.1} dB", material.name());
            gains.push(after - before);
        }
    }
    let mean = gains.iter().sum::<f32>() / gains.len() as f32;
    assert!(mean > 6.0, "mean SNR gain {mean:.1} dB: {gains:?}");
}
