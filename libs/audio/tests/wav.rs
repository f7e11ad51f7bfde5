//! Every kind of unusable WAV gets its own clear error; good files round trip.

use std::path::Path;

use tapmap_audio::{
    read_wav,
    wav::{check_clip, WavError},
    write_wav, Clip, CLIP_SAMPLES, CLIP_SAMPLE_RATE_HZ,
};

fn stereo(len: usize, rate: u32) -> Clip {
    Clip {
        sample_rate_hz: rate,
        channels: vec![
            (0..len).map(|i| (i as f32 * 0.01).sin() * 0.5).collect(),
            (0..len).map(|i| (i as f32 * 0.02).cos() * 0.25).collect(),
        ],
    }
}

fn check(path: &Path, clip: &Clip) -> Result<(), WavError> {
    check_clip(path, clip, CLIP_SAMPLE_RATE_HZ, Some(2), CLIP_SAMPLES)
}

#[test]
fn a_stereo_float_clip_round_trips() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("tap.wav");
    let clip = stereo(CLIP_SAMPLES, CLIP_SAMPLE_RATE_HZ);
    write_wav(&path, &clip).unwrap();
    let back = read_wav(&path).unwrap();
    assert_eq!(back, clip);
    check(&path, &back).unwrap();
}

#[test]
fn files_of_one_to_four_channels_round_trip_channel_by_channel() {
    let dir = tempfile::tempdir().unwrap();
    for channel_count in 1..=4usize {
        let path = dir.path().join(format!("{channel_count}.wav"));
        let clip = Clip {
            sample_rate_hz: 48_000,
            channels: (0..channel_count)
                .map(|c| {
                    (0..1001)
                        .map(|i| ((i * (c + 1)) as f32 * 0.01).sin())
                        .collect()
                })
                .collect(),
        };
        write_wav(&path, &clip).unwrap();
        assert_eq!(read_wav(&path).unwrap(), clip, "{channel_count} channels");
    }
}

#[test]
fn sixteen_bit_integer_files_are_scaled_to_unit_range() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("int.wav");
    let spec = hound::WavSpec {
        channels: 1,
        sample_rate: 22_050,
        bits_per_sample: 16,
        sample_format: hound::SampleFormat::Int,
    };
    let mut writer = hound::WavWriter::create(&path, spec).unwrap();
    for s in [i16::MIN, 0, 16384] {
        writer.write_sample(s).unwrap();
    }
    writer.finalize().unwrap();
    let clip = read_wav(&path).unwrap();
    assert_eq!(clip.channels, vec![vec![-1.0, 0.0, 0.5]]);
}

#[test]
fn corrupt_empty_short_wrong_rate_and_mono_files_say_what_is_wrong() {
    let dir = tempfile::tempdir().unwrap();
    // Not a WAV at all.
    let garbage = dir.path().join("garbage.wav");
    std::fs::write(&garbage, b"this is not a RIFF file").unwrap();
    let error = read_wav(&garbage).unwrap_err();
    assert!(matches!(error, WavError::Corrupt { .. }), "{error}");
    assert!(error.to_string().contains("garbage.wav"), "{error}");
    // A zero-byte file.
    let zero = dir.path().join("zero.wav");
    std::fs::write(&zero, b"").unwrap();
    let error = read_wav(&zero).unwrap_err();
    assert!(matches!(error, WavError::Corrupt { .. }), "{error:?}");
    // A header with no samples.
    let empty = dir.path().join("empty.wav");
    write_wav(&empty, &stereo(0, CLIP_SAMPLE_RATE_HZ)).unwrap();
    let error = read_wav(&empty).unwrap_err();
    assert!(matches!(error, WavError::Empty { .. }), "{error}");
    // Cut short in the middle of its data.
    let cut = dir.path().join("cut.wav");
    write_wav(&cut, &stereo(1000, CLIP_SAMPLE_RATE_HZ)).unwrap();
    let bytes = std::fs::read(&cut).unwrap();
    std::fs::write(&cut, &bytes[..bytes.len() - 1001]).unwrap();
    let error = read_wav(&cut).unwrap_err();
    assert!(matches!(error, WavError::Corrupt { .. }), "{error}");
    // A header that claims 4 GB of 16-bit data over 8 bytes: an error, read within the file.
    let liar = dir.path().join("liar.wav");
    let mut header = Vec::new();
    header.extend_from_slice(b"RIFF");
    header.extend_from_slice(&(36u32 + 8).to_le_bytes());
    header.extend_from_slice(b"WAVEfmt ");
    header.extend_from_slice(&16u32.to_le_bytes());
    header.extend_from_slice(&1u16.to_le_bytes()); // PCM
    header.extend_from_slice(&2u16.to_le_bytes()); // stereo
    header.extend_from_slice(&22_050u32.to_le_bytes());
    header.extend_from_slice(&(22_050u32 * 4).to_le_bytes());
    header.extend_from_slice(&4u16.to_le_bytes());
    header.extend_from_slice(&16u16.to_le_bytes());
    header.extend_from_slice(b"data");
    header.extend_from_slice(&0xFFFF_FFF0u32.to_le_bytes());
    header.extend_from_slice(&[0u8; 8]);
    std::fs::write(&liar, &header).unwrap();
    let error = read_wav(&liar).unwrap_err();
    assert!(matches!(error, WavError::Corrupt { .. }), "{error}");
    assert!(error.to_string().contains("liar.wav"), "{error}");
    // Missing.
    let error = read_wav(&dir.path().join("missing.wav")).unwrap_err();
    assert!(matches!(error, WavError::Open { .. }), "{error}");
    // Readable, but not what the classifier needs.
    let short = stereo(CLIP_SAMPLES - 1, CLIP_SAMPLE_RATE_HZ);
    assert!(matches!(
        check(&cut, &short),
        Err(WavError::TooShort { found, .. }) if found == CLIP_SAMPLES - 1
    ));
    let wrong_rate = stereo(CLIP_SAMPLES, 44_100);
    let error = check(&cut, &wrong_rate).unwrap_err();
    assert!(
        error.to_string().contains("44100 Hz, expected 22050 Hz"),
        "{error}"
    );
    let mono = Clip {
        sample_rate_hz: CLIP_SAMPLE_RATE_HZ,
        channels: vec![vec![0.0; CLIP_SAMPLES]],
    };
    let error = check(&cut, &mono).unwrap_err();
    assert!(
        matches!(
            error,
            WavError::WrongChannels {
                found: 1,
                expected: 2,
                ..
            }
        ),
        "{error}"
    );
}
