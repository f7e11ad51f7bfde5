//! `tapmap features`: librosa's MFCC of a clip as JSON, and clear errors for unusable files.

use std::process::Command;

use crate::common;

fn tapmap(args: &[&std::ffi::OsStr]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_tapmap"))
        .args(args)
        .output()
        .unwrap()
}

#[test]
fn features_print_librosa_values_as_json() {
    let data = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../libs/audio/tests/data");
    let wav = data.join("tap.wav");
    let output = tapmap(&["features".as_ref(), wav.as_os_str(), "--json".as_ref()]);
    let ours = common::json_output(&output);
    assert_eq!(ours["n_mfcc"], 40);
    assert_eq!(ours["frames"], 45);
    let vectors: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(data.join("mfcc_vectors.json")).unwrap())
            .unwrap();
    let expected = &vectors["tap"]["mfcc"];
    for k in 0..40 {
        for t in 0..45 {
            let (a, b) = (
                ours["mfcc"][k][t].as_f64().unwrap(),
                expected[k][t].as_f64().unwrap(),
            );
            assert!((a - b).abs() < 1e-2, "c{k} frame {t}: {a} vs {b}");
        }
    }
}

/// The largest and the mean absolute difference between our MFCC and a committed librosa one.
fn mfcc_difference(ours: &serde_json::Value, expected: &serde_json::Value) -> (f64, f64) {
    let (mut worst, mut sum, mut n) = (0.0f64, 0.0f64, 0usize);
    for k in 0..40 {
        for t in 0..45 {
            let d = (ours["mfcc"][k][t].as_f64().unwrap() - expected[k][t].as_f64().unwrap()).abs();
            worst = worst.max(d);
            sum += d;
            n += 1;
        }
    }
    (worst, sum / n as f64)
}

#[test]
fn a_one_second_clip_is_padded_as_librosa_would_be_given_it_and_44k_is_close_to_librosa_load() {
    let data = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../libs/audio/tests/data");
    let vectors: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(data.join("fitted_vectors.json")).unwrap())
            .unwrap();
    let output = tapmap(&[
        "features".as_ref(),
        data.join("tap_1s.wav").as_os_str(),
        "--json".as_ref(),
    ]);
    let ours = common::json_output(&output);
    assert_eq!(ours["frames"], 45);
    let (worst, _) = mfcc_difference(&ours, &vectors["tap_1s"]["mfcc"]);
    assert!(
        worst < 1e-2,
        "1.0 s at 22 050 Hz, padded: worst difference {worst}"
    );
    // 44.1 kHz: our resampler against librosa.load's (soxr); the same tap, the same frames.
    let output = tapmap(&[
        "features".as_ref(),
        data.join("tap_1s_44k.wav").as_os_str(),
        "--json".as_ref(),
    ]);
    let ours = common::json_output(&output);
    assert_eq!(ours["frames"], 45);
    let (worst, mean) = mfcc_difference(&ours, &vectors["tap_1s_44k"]["mfcc"]);
    eprintln!("44.1 kHz against librosa.load(sr=22050): worst {worst:.3}, mean {mean:.4}");
    // Measured: worst 1.04, mean 0.33 (rubato against soxr; the MFCC's own scale is tens).
    assert!(mean < 0.5 && worst < 2.0, "worst {worst}, mean {mean}");
}

#[test]
fn unusable_wavs_get_a_clear_error_and_a_failure_code() {
    let dir = tempfile::tempdir().unwrap();
    let corrupt = dir.path().join("corrupt.wav");
    std::fs::write(&corrupt, b"RIFF\x10\x00\x00\x00WAVEjunk").unwrap();
    let wrong_rate = dir.path().join("rate.wav");
    let spec = hound::WavSpec {
        channels: 1,
        sample_rate: 1_000,
        bits_per_sample: 16,
        sample_format: hound::SampleFormat::Int,
    };
    let mut writer = hound::WavWriter::create(&wrong_rate, spec).unwrap();
    for _ in 0..1000 {
        writer.write_sample(0i16).unwrap();
    }
    writer.finalize().unwrap();
    let empty = dir.path().join("empty.wav");
    hound::WavWriter::create(
        &empty,
        hound::WavSpec {
            sample_rate: 22_050,
            ..spec
        },
    )
    .unwrap()
    .finalize()
    .unwrap();
    for (file, says) in [
        (&corrupt, "not a usable WAV file"),
        (&wrong_rate, "1000 Hz; tapmap takes 8000–384000 Hz"),
        (&empty, "holds no samples"),
        (&dir.path().join("missing.wav"), "cannot open"),
    ] {
        let output = tapmap(&["features".as_ref(), file.as_os_str()]);
        assert!(!output.status.success(), "{}", file.display());
        let stderr = String::from_utf8_lossy(&output.stderr);
        assert!(stderr.contains(says), "{}: {stderr}", file.display());
    }
}

#[test]
fn synth_writes_a_class_per_folder_deterministically() {
    let dir = tempfile::tempdir().unwrap();
    let run = |out: &std::path::Path| {
        let output = tapmap(&[
            "synth".as_ref(),
            "--out".as_ref(),
            out.as_os_str(),
            "--per-class".as_ref(),
            "2".as_ref(),
            "--seed".as_ref(),
            "9".as_ref(),
        ]);
        assert!(
            output.status.success(),
            "{}",
            String::from_utf8_lossy(&output.stderr)
        );
    };
    let (a, b) = (dir.path().join("a"), dir.path().join("b"));
    run(&a);
    run(&b);
    for class in [
        "metal",
        "wood",
        "glass",
        "plastic",
        "cardboard",
        "concrete",
        "wall",
        "empty",
    ] {
        for i in 0..2 {
            let name = format!("{class}/{class}_{i:04}.wav");
            let clip = tapmap_audio::read_wav(&a.join(&name)).unwrap();
            assert_eq!(clip.channels.len(), 2, "{name}");
            assert_eq!(clip.len(), tapmap_audio::CLIP_SAMPLES);
            assert_eq!(
                std::fs::read(a.join(&name)).unwrap(),
                std::fs::read(b.join(&name)).unwrap(),
                "{name}: same seed, same bytes"
            );
        }
    }
    // The features command reads what synth writes (the front channel of a stereo clip).
    let output = tapmap(&[
        "features".as_ref(),
        a.join("metal/metal_0000.wav").as_os_str(),
        "--json".as_ref(),
    ]);
    assert!(output.status.success());
    let features: serde_json::Value = serde_json::from_slice(&output.stdout).unwrap();
    assert_eq!(features["frames"], 45);
}

/// `tapmap cut` on a long 44.1 kHz stereo recording of tapping: one clip per tap, each at
/// 22 050 Hz, 22 528 samples, with its tap 5 ms in, and the picture of the cuts.
#[test]
fn cut_makes_one_clip_per_tap_of_a_long_recording() {
    use tapmap_audio::{synthesise, Material, SynthParams, TapScene};
    let dir = tempfile::tempdir().unwrap();
    let rate = 22_050usize;
    let mut front = vec![0.0f32; rate * 12];
    let mut rear = vec![0.0f32; rate * 12];
    let mut onsets = Vec::new();
    let mut at = rate / 3;
    let mut k = 0u64;
    while at + rate < front.len() {
        let material = Material::ALL[(k as usize) % Material::COUNT];
        let recording = synthesise(
            TapScene {
                material,
                size: 1.0,
                position: 0.4,
            },
            SynthParams::default(),
            40 + k,
        );
        let first = recording
            .clean_front
            .iter()
            .position(|&s| s != 0.0)
            .unwrap();
        onsets.push(at + first);
        for (i, (f, r)) in recording.clip.channels[0]
            .iter()
            .zip(&recording.clip.channels[1])
            .enumerate()
        {
            if at + i < front.len() {
                front[at + i] += f;
                rear[at + i] += r;
            }
        }
        at += rate * 7 / 10 + (k as usize % 3) * rate / 5;
        k += 1;
    }
    let up = tapmap_audio::resample::resample(&[front, rear], 22_050, 44_100).unwrap();
    let long = dir.path().join("door.wav");
    tapmap_audio::write_wav(
        &long,
        &tapmap_audio::Clip {
            sample_rate_hz: 44_100,
            channels: up,
        },
    )
    .unwrap();
    let out = dir.path().join("set");
    let output = tapmap(&[
        "cut".as_ref(),
        long.as_os_str(),
        "--label".as_ref(),
        "wood".as_ref(),
        "--out".as_ref(),
        out.as_os_str(),
        "--json".as_ref(),
    ]);
    let report = common::json_output(&output);
    let cut = report["clips"].as_array().unwrap();
    assert_eq!(cut.len(), onsets.len(), "{report:#}");
    for (clip, &onset) in cut.iter().zip(&onsets) {
        let found_s = clip["onset_s"].as_f64().unwrap();
        let true_s = onset as f64 / rate as f64;
        assert!(
            (found_s - true_s).abs() <= 0.01,
            "tap at {true_s} s found at {found_s} s"
        );
        let start_s = clip["start_s"].as_f64().unwrap();
        assert!((found_s - start_s - 0.005).abs() < 1e-3, "{clip}");
    }
    let mut clips: Vec<_> = std::fs::read_dir(out.join("wood"))
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|e| e == "wav"))
        .collect();
    clips.sort();
    assert_eq!(clips.len(), onsets.len(), "{clips:?}");
    for path in &clips {
        let clip = tapmap_audio::read_wav(path).unwrap();
        assert_eq!(clip.sample_rate_hz, 22_050);
        assert_eq!(clip.channels.len(), 2, "front and rear");
        assert_eq!(clip.len(), tapmap_audio::CLIP_SAMPLES);
    }
    assert!(out.join("wood/door_cuts.png").is_file());
    // A label that cannot name a folder is refused.
    let output = tapmap(&[
        "cut".as_ref(),
        long.as_os_str(),
        "--label".as_ref(),
        "../x".as_ref(),
        "--out".as_ref(),
        out.as_os_str(),
    ]);
    assert!(!output.status.success());
}
