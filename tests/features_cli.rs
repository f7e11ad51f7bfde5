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
