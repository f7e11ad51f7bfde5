//! `tapmap train`, `eval` and `classify` as a user runs them: a small synthetic set, a short
//! training run, the JSON that scripts rely on, the PNG, the shipped model, and clear errors for
//! every kind of unusable WAV.

use std::{path::Path, process::Command};

use tapmap_audio::{write_wav, Clip};

pub(crate) fn tapmap(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_tapmap"))
        .args(args)
        .output()
        .expect("cannot run tapmap")
}

pub(crate) fn ok(args: &[&str]) -> String {
    let output = tapmap(args);
    assert!(
        output.status.success(),
        "tapmap {args:?} failed: {}",
        String::from_utf8_lossy(&output.stderr)
    );
    String::from_utf8(output.stdout).unwrap()
}

fn fails(args: &[&str]) -> String {
    let output = tapmap(args);
    assert!(!output.status.success(), "tapmap {args:?} succeeded");
    String::from_utf8_lossy(&output.stderr).into_owned()
}

pub(crate) fn s(path: &Path) -> &str {
    path.to_str().unwrap()
}

/// `tapmap eval --data DATA --json --png PNG EXTRA...`, its JSON report.
fn eval_json(data: &Path, png: &Path, extra: &[&str]) -> serde_json::Value {
    let mut args = vec!["eval", "--data", s(data), "--json", "--png", s(png)];
    args.extend_from_slice(extra);
    serde_json::from_str(&ok(&args)).unwrap()
}

#[test]
fn train_eval_and_classify_work_end_to_end_with_json_for_scripts() {
    let dir = tempfile::tempdir().unwrap();
    let data = dir.path().join("set");
    ok(&[
        "synth",
        "--out",
        s(&data),
        "--per-class",
        "4",
        "--seed",
        "3",
    ]);
    let model = dir.path().join("small.onnx");
    let out = ok(&[
        "train",
        "--data",
        s(&data),
        "--out",
        s(&model),
        "--epochs",
        "3",
        "--batch-size",
        "8",
        "--init",
        "none",
    ]);
    assert!(out.contains("epoch   3/3"), "{out}");
    assert!(model.is_file());
    // The model's card beside it: the data, the settings, the scores and the SVM's.
    let card = std::fs::read_to_string(dir.path().join("small.card.md")).unwrap();
    for needle in [
        "| metal |",
        "3 epochs, batch 8, learning rate 0.001",
        "started from: random weights",
        "### The SVM baseline",
        "precision  recall",
        "![confusion](small.confusion.png)",
    ] {
        assert!(card.contains(needle), "{needle:?} not in the card:\n{card}");
    }
    assert!(dir.path().join("small.confusion.png").is_file());

    let png = dir.path().join("confusion.png");
    let report = eval_json(
        &data,
        &png,
        &["--model", s(&model), "--svm-train", s(&data)],
    );
    assert_eq!(report["classes"].as_array().unwrap().len(), 8);
    let confusion = report["confusion"].as_array().unwrap();
    assert_eq!(confusion.len(), 8);
    let total: u64 = confusion
        .iter()
        .flat_map(|row| row.as_array().unwrap())
        .map(|n| n.as_u64().unwrap())
        .sum();
    assert_eq!(total, 32);
    let accuracy = report["accuracy"].as_f64().unwrap();
    assert!((0.0..=1.0).contains(&accuracy));
    let svm_accuracy = report["svm"]["accuracy"].as_f64().unwrap();
    let better = if (accuracy - svm_accuracy).abs() < 1e-9 {
        "tie"
    } else if accuracy > svm_accuracy {
        "cnn"
    } else {
        "svm"
    };
    assert_eq!(report["better"], better, "{report:#}");
    assert!(report["model_id"].as_str().unwrap().starts_with("small@"));
    let picture = image::open(&png).unwrap();
    assert!(picture.width() > 300 && picture.height() > 300);

    // The shipped model (no --model) on fresh recordings of three materials.
    let files: Vec<String> = ["metal", "glass", "empty"]
        .iter()
        .map(|m| s(&data.join(m).join(format!("{m}_0001.wav"))).to_string())
        .collect();
    let mut args = vec!["classify", "--json"];
    args.extend(files.iter().map(String::as_str));
    let results: serde_json::Value = serde_json::from_str(&ok(&args)).unwrap();
    let results = results.as_array().unwrap();
    assert_eq!(results.len(), 3);
    for (result, material) in results.iter().zip(["metal", "glass", "empty"]) {
        assert_eq!(result["label"], material, "{result}");
        let probs = result["probs"].as_object().unwrap();
        assert_eq!(probs.len(), 8);
        let sum: f64 = probs.values().map(|p| p.as_f64().unwrap()).sum();
        assert!((sum - 1.0).abs() < 1e-4);
    }
}

#[test]
fn every_command_names_the_unusable_wav_and_says_what_is_wrong() {
    let dir = tempfile::tempdir().unwrap();
    let bad = dir.path().join("bad");
    std::fs::create_dir_all(&bad).unwrap();
    let corrupt = bad.join("corrupt.wav");
    std::fs::write(&corrupt, b"RIFF\x24\x00\x00\x00WAVEfmt \x10\x00").unwrap();
    let empty = bad.join("empty.wav");
    write_wav(
        &empty,
        &Clip {
            sample_rate_hz: 22_050,
            channels: vec![vec![], vec![]],
        },
    )
    .ok();
    let short = bad.join("short.wav");
    write_wav(
        &short,
        &Clip {
            sample_rate_hz: 22_050,
            channels: vec![vec![0.1; 1000], vec![0.1; 1000]],
        },
    )
    .unwrap();
    let rate = bad.join("rate.wav");
    write_wav(
        &rate,
        &Clip {
            sample_rate_hz: 16_000,
            channels: vec![vec![0.1; 30_000], vec![0.1; 30_000]],
        },
    )
    .unwrap();
    let mono = bad.join("mono.wav");
    write_wav(
        &mono,
        &Clip {
            sample_rate_hz: 22_050,
            channels: vec![vec![0.1; 23_000]],
        },
    )
    .unwrap();
    let slow = bad.join("slow.wav");
    write_wav(
        &slow,
        &Clip {
            sample_rate_hz: 1_000,
            channels: vec![vec![0.1; 3_000], vec![0.1; 3_000]],
        },
    )
    .unwrap();
    let mut cases = vec![
        (corrupt.clone(), "not a usable WAV"),
        (slow.clone(), "1000 Hz; tapmap takes"),
    ];
    if empty.is_file() {
        cases.push((empty.clone(), "holds no samples"));
    }
    for (file, expected) in &cases {
        let stderr = fails(&["classify", s(file)]);
        let name = file.file_name().unwrap().to_str().unwrap();
        assert!(
            stderr.contains(name) && stderr.contains(expected),
            "classify {name}: {stderr}"
        );
        // eval and train on a data set holding the file.
        let set = dir.path().join(format!("set-{name}"));
        for class in ["metal", "wood"] {
            std::fs::create_dir_all(set.join(class)).unwrap();
            std::fs::copy(file, set.join(class).join(name)).unwrap();
        }
        let stderr = fails(&[
            "train",
            "--data",
            s(&set),
            "--out",
            s(&dir.path().join("m.onnx")),
        ]);
        assert!(
            stderr.contains(name) && stderr.contains(expected),
            "train {name}: {stderr}"
        );
        let png = dir.path().join("c.png");
        let stderr = fails(&["eval", "--data", s(&set), "--png", s(&png)]);
        assert!(
            stderr.contains(name) && stderr.contains(expected),
            "eval {name}: {stderr}"
        );
    }
    // Short, other-rate and mono recordings are read as a researcher expects: padded,
    // resampled, used without the denoiser.
    for file in [&short, &rate, &mono] {
        let out = ok(&["classify", "--json", s(file)]);
        assert!(out.contains("\"label\""), "{out}");
    }
    let missing_rear = fails(&["classify", "--rear", "3", s(&rate)]);
    assert!(
        missing_rear.contains("no channel 3 for the rear microphone"),
        "{missing_rear}"
    );
}

/// A researcher's folder as phones record it: 44.1 kHz, mono, 16-bit, exactly 1.0 s, with
/// `train/` and `test/` splits. `train` and `eval` take it as it is (resampled, padded, no
/// denoiser for mono), and the model learns it.
#[test]
fn a_folder_of_44k_mono_one_second_wavs_trains_and_evals_as_it_is() {
    let dir = tempfile::tempdir().unwrap();
    let synth = dir.path().join("synth");
    ok(&[
        "synth",
        "--out",
        s(&synth),
        "--per-class",
        "12",
        "--seed",
        "5",
    ]);
    let data = dir.path().join("phone");
    let classes = ["metal", "wood", "glass", "empty"];
    for class in classes {
        for i in 0..12 {
            let clip =
                tapmap_audio::read_wav(&synth.join(class).join(format!("{class}_{i:04}.wav")))
                    .unwrap();
            let front =
                tapmap_audio::resample::resample(&clip.channels[..1], 22_050, 44_100).unwrap();
            let split = if i < 8 { "train" } else { "test" };
            let folder = data.join(split).join(class);
            std::fs::create_dir_all(&folder).unwrap();
            let spec = hound::WavSpec {
                channels: 1,
                sample_rate: 44_100,
                bits_per_sample: 16,
                sample_format: hound::SampleFormat::Int,
            };
            let mut writer =
                hound::WavWriter::create(folder.join(format!("knock{i}.wav")), spec).unwrap();
            for &sample in front[0].iter().take(44_100) {
                writer
                    .write_sample((sample.clamp(-1.0, 1.0) * 32_767.0) as i16)
                    .unwrap();
            }
            writer.finalize().unwrap();
        }
    }
    let model = dir.path().join("phone.onnx");
    let out = tapmap(&[
        "train",
        "--data",
        s(&data),
        "--out",
        s(&model),
        "--epochs",
        "12",
        "--batch-size",
        "8",
    ]);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "train failed: {stderr}");
    assert!(
        stderr.contains("resampled to 22050 Hz from 44100 Hz"),
        "{stderr}"
    );
    assert!(stderr.contains("mono: no rear microphone"), "{stderr}");
    let report = eval_json(
        &data.join("test"),
        &dir.path().join("c.png"),
        &["--model", s(&model)],
    );
    let accuracy = report["accuracy"].as_f64().unwrap();
    assert_eq!(report["classes"].as_array().unwrap().len(), classes.len());
    assert!(
        accuracy >= 0.75,
        "accuracy {accuracy} on 4 × 4 held-out phone clips"
    );
}

#[test]
fn collect_records_a_labelled_set_and_fine_tuning_starts_from_the_shipped_model() {
    let dir = tempfile::tempdir().unwrap();
    let set = dir.path().join("set");
    for (split, seed, count) in [("train", "1", "5"), ("test", "2", "3")] {
        for label in ["metal", "wood", "glass"] {
            let out = ok(&[
                "collect",
                "--label",
                label,
                "--count",
                count,
                "--out",
                s(&set.join(split)),
                "--interval-s",
                "0",
                "--seed",
                seed,
                "--json",
                // The simulated metal rings hot enough to clip the 16-bit range.
                "--keep-flagged",
            ]);
            let report: serde_json::Value = serde_json::from_str(&out).unwrap();
            assert_eq!(report["backend"], "simulated");
            assert_eq!(
                report["clips"].as_array().unwrap().len(),
                count.parse::<usize>().unwrap()
            );
        }
    }
    // Every clip is both microphones at the classifier's rate and length.
    let clip = tapmap_audio::read_wav(&set.join("train/wood/wood_0004.wav")).unwrap();
    assert_eq!(clip.sample_rate_hz, 22_050);
    assert_eq!(clip.channels.len(), 2);
    assert_eq!(clip.len(), tapmap_audio::CLIP_SAMPLES);
    // Without --keep-flagged a clipped take is taken again (the simulated wood clips now and
    // then, the same taps every run).
    let retakes = ok(&[
        "collect",
        "--label",
        "wood",
        "--count",
        "3",
        "--out",
        s(&dir.path().join("retakes")),
        "--interval-s",
        "0",
        "--json",
    ]);
    let retakes: serde_json::Value = serde_json::from_str(&retakes).unwrap();
    assert_eq!(retakes["kept_flagged"], 0);
    assert!(retakes["retaken"].as_u64().unwrap() > 0, "{retakes}");
    // A second session on the same surface adds clips after the last one.
    let extra = dir.path().join("extra");
    std::fs::create_dir_all(extra.join("wood")).unwrap();
    std::fs::copy(
        set.join("train/wood/wood_0004.wav"),
        extra.join("wood/wood_0007.wav"),
    )
    .unwrap();
    ok(&[
        "collect",
        "--label",
        "wood",
        "--count",
        "1",
        "--out",
        s(&extra),
        "--interval-s",
        "0",
    ]);
    assert!(extra.join("wood/wood_0008.wav").is_file());
    // A class the simulated head cannot play needs --sim-material; with it, any name goes.
    let error = fails(&[
        "collect",
        "--label",
        "ceramic",
        "--count",
        "1",
        "--out",
        s(&extra),
    ]);
    assert!(error.contains("--sim-material"), "{error}");
    ok(&[
        "collect",
        "--label",
        "ceramic",
        "--sim-material",
        "glass",
        "--count",
        "1",
        "--out",
        s(&extra),
        "--interval-s",
        "0",
    ]);
    assert!(extra.join("ceramic/ceramic_0000.wav").is_file());

    // Fine-tuning from the shipped model on the collected set.
    let model = dir.path().join("tuned.onnx");
    let out = ok(&[
        "train",
        "--data",
        s(&set),
        "--out",
        s(&model),
        // Fine-tuning from the built-in model is the default.
        "--epochs",
        "3",
        "--augment",
        "2",
        // Recorded noise to mix in: any recordings will do.
        "--noise",
        s(&extra.join("wood")),
    ]);
    assert!(out.contains("augmented: 2 copies"), "{out}");
    assert!(out.contains("noise: recorded"), "{out}");
    assert!(out.contains("(best)"), "{out}");
    let card = std::fs::read_to_string(dir.path().join("tuned.card.md")).unwrap();
    for needle in [
        "started from: tapmap-default@",
        "kept: epoch",
        "learning rate 0.0003",
        "augmentation: 24 copies",
        "classes balanced each epoch: yes",
    ] {
        assert!(card.contains(needle), "{needle:?} not in the card:\n{card}");
    }
    let report = eval_json(
        &set.join("test"),
        &dir.path().join("tuned-test.png"),
        &["--model", s(&model)],
    );
    // Three materials the shipped model knows: starting from it, a few epochs keep them apart.
    let accuracy = report["accuracy"].as_f64().unwrap();
    assert!(accuracy >= 0.66, "{report:#}");
    // A model that is no model is refused by name.
    let error = fails(&[
        "train",
        "--data",
        s(&set),
        "--out",
        s(&dir.path().join("x.onnx")),
        "--init",
        s(&extra.join("wood/wood_0007.wav")),
    ]);
    assert!(error.contains("wood_0007.wav"), "{error}");
}

#[test]
fn the_shipped_model_holds_on_another_robots_mono_recordings() {
    // Another microphone, room and excitation (robot 11), mono, so no denoiser: the model
    // before the wider synthesis got 39 % of these, the shipped one 80 %.
    let dir = tempfile::tempdir().unwrap();
    let data = dir.path().join("robot11");
    let out = ok(&[
        "synth",
        "--out",
        s(&data),
        "--per-class",
        "8",
        "--seed",
        "32",
        "--robot",
        "11",
        "--mono-share",
        "1",
        "--noise-spread",
        "2",
    ]);
    assert!(out.contains("robot 11: "), "{out}");
    let clip = tapmap_audio::read_wav(&data.join("wood/wood_0000.wav")).unwrap();
    assert_eq!(clip.channels.len(), 1);
    let report = eval_json(&data, &dir.path().join("c.png"), &[]);
    let accuracy = report["accuracy"].as_f64().unwrap();
    assert!(accuracy >= 0.65, "{report:#}");
}
