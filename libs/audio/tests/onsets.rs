//! `find_taps` on long synthetic tapping sessions with known onsets: every material (empty taps,
//! which only click, included), taps as close as 0.25 s over the ringing of the one before, and
//! the synthesiser's own robot noise (motor harmonics and ambient, through its microphone path)
//! at three levels, six minutes in all. Precision and recall must be ≥ 0.98 within ±10 ms.
//! (The thresholds were set on the first three sessions; the last three were not looked at.)

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use tapmap_audio::{
    onsets::{find_taps, OnsetParams},
    synthesise, Material, SynthParams, TapScene, CLIP_SAMPLE_RATE_HZ,
};

const RATE: usize = CLIP_SAMPLE_RATE_HZ as usize;

/// A session of `seconds` with taps every 0.25–1.5 s; the true onsets.
fn session(seconds: usize, motor_rms: f32, seed: u64) -> (Vec<f32>, Vec<usize>) {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let len = seconds * RATE;
    let mut samples = vec![0.0f32; len];
    // Robot noise: the synthesiser's noise at the front microphone, one clip after another.
    let noisy = SynthParams {
        motor_rms,
        ambient_rms: motor_rms / 2.0,
        ..SynthParams::default()
    };
    let mut at = 0;
    let mut k = 0u64;
    while at < len {
        let recording = synthesise(
            TapScene {
                material: Material::Empty,
                size: 1.0,
                position: 0.5,
            },
            noisy,
            seed * 1000 + k,
        );
        for (i, (noisy, clean)) in recording.clip.channels[0]
            .iter()
            .zip(&recording.clean_front)
            .enumerate()
        {
            if at + i < len {
                samples[at + i] += noisy - clean;
            }
        }
        at += recording.clean_front.len();
        k += 1;
    }
    // The taps, dry (their noise is the session's).
    let dry = SynthParams {
        motor_rms: 0.0,
        ambient_rms: 0.0,
        onset_s: 0.01,
        ..SynthParams::default()
    };
    let mut onsets = Vec::new();
    let mut at = RATE / 2;
    while at + RATE < len {
        let material = Material::ALL[rng.gen_range(0..Material::COUNT)];
        let recording = synthesise(
            TapScene {
                material,
                size: rng.gen_range(0.5..2.0),
                position: rng.gen_range(0.1..0.9),
            },
            dry,
            rng.gen(),
        );
        let clean = &recording.clean_front;
        let first = clean
            .iter()
            .position(|&s| s != 0.0)
            .expect("a tap makes a sound");
        onsets.push(at + first);
        for (i, s) in clean.iter().enumerate() {
            if at + i < len {
                samples[at + i] += s;
            }
        }
        at += (rng.gen_range(0.25..1.5) * RATE as f64) as usize;
    }
    (samples, onsets)
}

#[test]
fn a_minute_of_tapping_gives_every_tap_within_10_ms() {
    let tolerance = RATE / 100;
    let (mut true_positives, mut found_total, mut true_total) = (0usize, 0usize, 0usize);
    for (seed, motor_rms) in [
        (1u64, 0.005f32),
        (2, 0.01),
        (3, 0.02),
        (11, 0.005),
        (12, 0.01),
        (13, 0.02),
    ] {
        let (samples, onsets) = session(60, motor_rms, seed);
        let found = find_taps(&samples, CLIP_SAMPLE_RATE_HZ, OnsetParams::default());
        // Each true onset matches at most one found onset, and the other way round.
        let mut used = vec![false; found.len()];
        let mut hits = 0;
        for &onset in &onsets {
            if let Some(j) =
                (0..found.len()).find(|&j| !used[j] && found[j].abs_diff(onset) <= tolerance)
            {
                used[j] = true;
                hits += 1;
            }
        }
        eprintln!(
            "motor rms {motor_rms}: {} taps, {} found, {hits} within ±10 ms",
            onsets.len(),
            found.len()
        );
        true_positives += hits;
        found_total += found.len();
        true_total += onsets.len();
    }
    let precision = true_positives as f64 / found_total as f64;
    let recall = true_positives as f64 / true_total as f64;
    eprintln!("precision {precision:.4}, recall {recall:.4} over {true_total} taps");
    assert!(
        precision >= 0.98 && recall >= 0.98,
        "precision {precision}, recall {recall}"
    );
}
