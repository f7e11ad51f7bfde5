//! Every recording a researcher has, read the one way: WAV of any rate and sample format, FLAC
//! and Ogg/Vorbis (fixtures made by `tests/data/make_compressed.py` with libsndfile), mono or
//! more channels, fitted to the classifier's clip; and the bad ones refused naming the file.

use std::path::{Path, PathBuf};

use tapmap_audio::{
    recording::{read_audio, read_tap_recording, ChannelPick},
    write_wav, Clip, CLIP_SAMPLES, CLIP_SAMPLE_RATE_HZ,
};

fn data(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/data")
        .join(name)
}

fn write_int_wav(path: &Path, rate: u32, bits: u16, channels: &[Vec<f32>]) {
    let spec = hound::WavSpec {
        channels: channels.len() as u16,
        sample_rate: rate,
        bits_per_sample: bits,
        sample_format: hound::SampleFormat::Int,
    };
    let mut writer = hound::WavWriter::create(path, spec).unwrap();
    let scale = (1i64 << (bits - 1)) as f32 - 1.0;
    for i in 0..channels[0].len() {
        for channel in channels {
            let value = (channel[i] * scale).round() as i32;
            match bits {
                8 => writer.write_sample(value as i8).unwrap(),
                16 => writer.write_sample(value as i16).unwrap(),
                _ => writer.write_sample(value).unwrap(),
            }
        }
    }
    writer.finalize().unwrap();
}

fn knock(rate: u32, seconds: f64, onset_s: f64) -> Vec<f32> {
    let n = (rate as f64 * seconds) as usize;
    (0..n)
        .map(|i| {
            let t = i as f64 / rate as f64 - onset_s;
            if t < 0.0 {
                0.0
            } else {
                ((2.0 * std::f64::consts::PI * 1800.0 * t).sin() * (-t * 40.0).exp() * 0.5) as f32
            }
        })
        .collect()
}

#[test]
fn flac_decodes_to_the_same_samples_as_its_wav() {
    let flac = read_audio(&data("knock_44k_stereo.flac")).unwrap();
    let wav = read_audio(&data("knock_44k_stereo.wav")).unwrap();
    assert_eq!(flac.sample_rate_hz, 44_100);
    assert_eq!(flac.channels.len(), 2);
    assert_eq!(flac.len(), wav.len());
    for (a, b) in flac.channels.iter().zip(&wav.channels) {
        let worst = a
            .iter()
            .zip(b)
            .map(|(x, y)| (x - y).abs())
            .fold(0.0f32, f32::max);
        // Lossless: the same 16-bit values (scaled by 32768 or 32767: within one step).
        assert!(worst <= 1.0 / 32_767.0, "worst difference {worst}");
    }
}

#[test]
fn ogg_vorbis_decodes_with_its_knock_where_it_was() {
    let ogg = read_audio(&data("knock_48k_mono.ogg")).unwrap();
    assert_eq!(ogg.sample_rate_hz, 48_000);
    assert_eq!(ogg.channels.len(), 1);
    assert!(
        ogg.len().abs_diff(48_000) < 2_000,
        "{} samples for 1 s",
        ogg.len()
    );
    let fitted = read_tap_recording(&data("knock_48k_mono.ogg"), ChannelPick::default()).unwrap();
    // 1.0 s is shorter than a clip: padded, not cut, and mono (no rear).
    assert!(fitted.fitting.mono && !fitted.fitting.cut);
    assert!(fitted.fitting.padded > 0 && !fitted.fitting.mostly_padding());
    // The knock is 200 ms in, after resampling too.
    let onset = tapmap_audio::recording::find_onset(&fitted.clip.channels[0]);
    let expected = (0.2 * CLIP_SAMPLE_RATE_HZ as f64) as usize;
    assert!(
        onset.abs_diff(expected) < 30,
        "onset at {onset} samples, expected about {expected}"
    );
}

#[test]
fn every_wav_rate_and_format_fits_the_same_clip() {
    let dir = tempfile::tempdir().unwrap();
    let mut fitted = Vec::new();
    for (rate, bits) in [
        (8_000, 16),
        (16_000, 24),
        (22_050, 16),
        (44_100, 16),
        (48_000, 32),
        (96_000, 24),
        (192_000, 16),
    ] {
        let front = knock(rate, 0.8, 0.1);
        let rear: Vec<f32> = front.iter().map(|s| s * 0.1).collect();
        let path = dir.path().join(format!("k{rate}_{bits}.wav"));
        write_int_wav(&path, rate, bits, &[front, rear]);
        let recording = read_tap_recording(&path, ChannelPick::default()).unwrap();
        assert_eq!(recording.clip.sample_rate_hz, CLIP_SAMPLE_RATE_HZ);
        assert_eq!(recording.clip.channels.len(), 2);
        assert!(recording
            .clip
            .channels
            .iter()
            .all(|c| c.len() == CLIP_SAMPLES));
        assert_eq!(recording.fitting.source_rate_hz, rate);
        fitted.push((rate, recording.clip.channels[0].clone()));
    }
    // 8-bit and float too.
    let path = dir.path().join("k8bit.wav");
    write_int_wav(&path, 22_050, 8, &[knock(22_050, 1.2, 0.3)]);
    let eight = read_tap_recording(&path, ChannelPick::default()).unwrap();
    assert!(eight.fitting.cut);
    let path = dir.path().join("float.wav");
    write_wav(
        &path,
        &Clip {
            sample_rate_hz: 32_000,
            channels: vec![knock(32_000, 0.9, 0.1)],
        },
    )
    .unwrap();
    assert!(read_tap_recording(&path, ChannelPick::default()).is_ok());
    // Every rate gives the same knock at the same place (the resampler keeps timing): compare
    // the loud part with the 22 050 Hz file's.
    let reference = &fitted.iter().find(|(r, _)| *r == 22_050).unwrap().1;
    let energy = |c: &[f32]| c[..4_000].iter().map(|s| s * s).sum::<f32>();
    for (rate, channel) in &fitted {
        let ratio = energy(channel) / energy(reference);
        assert!(
            (0.8..1.25).contains(&ratio),
            "{rate} Hz: energy ratio {ratio}"
        );
    }
}

#[test]
fn bad_files_are_refused_naming_the_file() {
    let dir = tempfile::tempdir().unwrap();
    let check = |path: &Path, pick: ChannelPick, needle: &str| {
        let name = path.file_name().unwrap().to_str().unwrap();
        let error = match read_tap_recording(path, pick) {
            Ok(recording) => panic!("{name} was read: {:?}", recording.fitting),
            Err(error) => error.to_string(),
        };
        assert!(error.contains(name), "{error}");
        assert!(error.contains(needle), "{needle:?} not in {error}");
    };
    // A FLAC cut in the middle of its frames, and one with garbage after its header.
    let good = std::fs::read(data("knock_44k_stereo.flac")).unwrap();
    let cut = dir.path().join("cut.flac");
    std::fs::write(&cut, &good[..good.len() / 3]).unwrap();
    check(&cut, ChannelPick::default(), "samples its header gives");
    let garbled = dir.path().join("garbled.flac");
    let mut bytes = good.clone();
    for b in bytes.iter_mut().skip(200).take(4000) {
        *b ^= 0x5a;
    }
    std::fs::write(&garbled, &bytes).unwrap();
    check(&garbled, ChannelPick::default(), "garbled.flac");
    // Zero length.
    let empty = dir.path().join("empty.flac");
    std::fs::write(&empty, b"").unwrap();
    check(&empty, ChannelPick::default(), "no samples");
    // NaN samples.
    let nan = dir.path().join("nan.wav");
    write_wav(
        &nan,
        &Clip {
            sample_rate_hz: 22_050,
            channels: vec![vec![f32::NAN; 30_000]],
        },
    )
    .unwrap();
    check(&nan, ChannelPick::default(), "non-finite");
    // Found by the audio_file fuzz target: a float WAV holding ±2.6e38, finite but far beyond
    // full scale; resampling it to 22 050 Hz made rubato's FFT panic.
    let huge = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fuzz/huge-float-sample.wav");
    check(&huge, ChannelPick::default(), "far beyond full scale");
    // A channel the file does not have.
    let stereo = data("knock_44k_stereo.flac");
    check(
        &stereo,
        ChannelPick {
            front: 0,
            rear: Some(3),
        },
        "no channel 3 for the rear microphone",
    );
    // 1 kHz: not a microphone's rate.
    let low = dir.path().join("low.wav");
    write_int_wav(&low, 1_000, 16, &[knock(1_000, 1.0, 0.1)]);
    check(&low, ChannelPick::default(), "1000 Hz");
    // Not audio at all.
    let text = dir.path().join("notes.ogg");
    std::fs::write(&text, b"hello, these are my notes").unwrap();
    check(&text, ChannelPick::default(), "notes.ogg");
}
