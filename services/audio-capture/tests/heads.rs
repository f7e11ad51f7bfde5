//! The tap head's backends and clip cutting: the simulated head is deterministic per tap id,
//! WAV replay resamples other rates and picks files of the material hit, and unusable files
//! are reported by name.

use tapmap_audio::{synthesise, write_wav, Clip, Material, SynthParams, TapScene, CLIP_SAMPLES};
use tapmap_audio_capture::{service::record, ReplayHead, SimulatedHead, TapHead};
use tapmap_schemas::{Point2, Pose2D, TapContext, TapId, TapRequest};

fn request(id: &str, truth: Option<Material>) -> TapRequest {
    TapRequest {
        stamp_ns: 1,
        context: TapContext {
            tap_id: TapId::new(id).unwrap(),
            tap_point: Point2::new(1.0, 0.0),
            tap_yaw_rad: 0.0,
            map_from_base_link: Pose2D::new(0.5, 0.0, 0.0),
            segment: None,
            ground_truth: truth,
        },
    }
}

#[test]
fn the_simulated_head_sounds_the_same_for_the_same_tap_and_fills_the_truth() {
    let mut head = SimulatedHead::new(SynthParams::default(), 3);
    let (a, problem) = record(&mut head, &request("t-1", Some(Material::Glass))).unwrap();
    let (b, _) = record(&mut head, &request("t-1", Some(Material::Glass))).unwrap();
    let (c, _) = record(&mut head, &request("t-2", Some(Material::Glass))).unwrap();
    assert_eq!(problem, None);
    assert_eq!(a.front, b.front);
    assert_ne!(a.front, c.front);
    assert_eq!(a.front.len(), CLIP_SAMPLES);
    assert_eq!(a.sample_rate_hz, 22_050);
    let (empty, _) = record(&mut head, &request("t-3", None)).unwrap();
    assert_eq!(empty.context.ground_truth, Some(Material::Empty));
}

/// A stereo recording of `material` at `rate` (resampled from the synthesiser's 22 050 Hz by
/// repeating samples: enough to be a valid file at that rate).
fn recording_at(material: Material, rate: u32, seed: u64) -> Clip {
    let scene = TapScene {
        material,
        size: 1.0,
        position: 0.5,
    };
    let clip = synthesise(scene, SynthParams::default(), seed).clip;
    let factor = (rate as f64 / 22_050.0).ceil() as usize;
    Clip {
        sample_rate_hz: rate,
        channels: clip
            .channels
            .iter()
            .map(|c| {
                c.iter()
                    .flat_map(|&s| std::iter::repeat_n(s, factor))
                    .collect()
            })
            .collect(),
    }
}

#[test]
fn replay_resamples_and_plays_the_material_that_was_hit() {
    let dir = tempfile::tempdir().unwrap();
    for (material, rate) in [(Material::Wood, 44_100), (Material::Metal, 48_000)] {
        let folder = dir.path().join(material.name());
        std::fs::create_dir_all(&folder).unwrap();
        write_wav(&folder.join("a.wav"), &recording_at(material, rate, 1)).unwrap();
    }
    let mut head = ReplayHead::open(dir.path()).unwrap();
    let (clip, _) = record(&mut head, &request("r-1", Some(Material::Metal))).unwrap();
    assert_eq!(clip.context.ground_truth, Some(Material::Metal));
    assert_eq!(clip.front.len(), CLIP_SAMPLES);
    assert_eq!(clip.sample_rate_hz, 22_050);
    // Without a truth the files come in name order: metal/ sorts before wood/.
    let (clip, _) = record(&mut head, &request("r-2", None)).unwrap();
    assert_eq!(clip.context.ground_truth, Some(Material::Metal));
    let (clip, _) = record(&mut head, &request("r-3", None)).unwrap();
    assert_eq!(clip.context.ground_truth, Some(Material::Wood));
    assert_eq!(head.name(), "wav-replay");
}

#[test]
fn replay_reports_missing_folders_mono_and_corrupt_files_clearly() {
    let dir = tempfile::tempdir().unwrap();
    let err = ReplayHead::open(&dir.path().join("nowhere")).err().unwrap();
    assert!(err.to_string().contains("nowhere"), "{err}");
    let err = ReplayHead::open(dir.path()).err().unwrap();
    assert!(err.to_string().contains("no .wav files"), "{err}");

    write_wav(
        &dir.path().join("a_mono.wav"),
        &Clip {
            sample_rate_hz: 22_050,
            channels: vec![vec![0.1; CLIP_SAMPLES]],
        },
    )
    .unwrap();
    write_wav(
        &dir.path().join("b_short.wav"),
        &Clip {
            sample_rate_hz: 48_000,
            channels: vec![vec![0.1; 10_000], vec![0.1; 10_000]],
        },
    )
    .unwrap();
    std::fs::write(dir.path().join("c_corrupt.wav"), b"RIFF....WAVEjunk").unwrap();
    let mut head = ReplayHead::open(dir.path()).unwrap();
    let err = record(&mut head, &request("x-1", None))
        .unwrap_err()
        .to_string();
    assert!(
        err.contains("a_mono.wav") && err.contains("1 channel"),
        "{err}"
    );
    // A short file is read as every command reads files: resampled and padded to one clip.
    assert!(
        record(&mut head, &request("x-2", None)).is_ok(),
        "b_short.wav is replayed, padded"
    );
    let err = record(&mut head, &request("x-3", None))
        .unwrap_err()
        .to_string();
    assert!(err.contains("c_corrupt.wav"), "{err}");
}

#[cfg(feature = "gpio")]
#[test]
fn a_missing_gpio_chip_is_a_clear_error() {
    let err = tapmap_audio_capture::solenoid::GpioSolenoid::open(
        std::path::Path::new("/dev/gpiochip-none"),
        17,
        std::time::Duration::from_millis(30),
    )
    .err()
    .unwrap();
    assert!(
        err.to_string().contains("/dev/gpiochip-none line 17"),
        "{err}"
    );
}

#[cfg(feature = "serial")]
#[test]
fn a_missing_serial_port_is_a_clear_error() {
    let err = tapmap_audio_capture::solenoid::SerialSolenoid::open("/dev/ttyNONE", 115_200, b"T\n")
        .err()
        .unwrap();
    assert!(err.to_string().contains("/dev/ttyNONE"), "{err}");
}

#[cfg(feature = "alsa")]
#[test]
fn a_device_that_is_not_there_is_a_clear_error() {
    let err = tapmap_audio_capture::alsa::AlsaHead::open(
        Some("no-such-sound-card"),
        Box::new(tapmap_audio_capture::solenoid::NoSolenoid),
    )
    .err()
    .unwrap();
    assert!(err.to_string().contains("audio device"), "{err}");
}
