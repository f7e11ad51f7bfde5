//! `tapmap synth --out DIR --per-class N --seed S`: a synthetic data set of tap recordings,
//! `DIR/<class>/<class>_<i>.wav` (stereo: front, rear), objects of random size hit at random
//! places, with robot noise. The same seed gives the same files.

use std::path::PathBuf;

use anyhow::{bail, Context};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use tapmap_audio::{synthesise, write_wav, Material, SynthParams, TapScene, Variation};

#[derive(Debug, clap::Args)]
pub struct SynthArgs {
    /// Output folder (one sub-folder per class).
    #[arg(long)]
    pub out: PathBuf,
    /// Clips per class.
    #[arg(long, default_value_t = 130)]
    pub per_class: usize,
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// RMS of the motor noise at the front microphone.
    #[arg(long, default_value_t = 0.01)]
    pub motor_rms: f32,
    /// RMS of the ambient noise at the front microphone.
    #[arg(long, default_value_t = 0.005)]
    pub ambient_rms: f32,
    /// Room reverberation mix (0: dry).
    #[arg(long, default_value_t = 0.15)]
    pub reverb: f32,
    /// Vary the noise from clip to clip: each clip's motor and ambient RMS are scaled by a
    /// factor drawn log-uniformly from [1/F, F] (1: every clip at the given level).
    #[arg(long, default_value_t = 1.0)]
    pub noise_spread: f32,
    /// Draw these anew for every clip: any of mic, room, excitation, snr, or all (a
    /// microphone response, a room, solenoid / knuckle / hammer, the noise level).
    #[arg(long, value_delimiter = ',', value_parser = parse_variation)]
    pub vary: Vec<Variation>,
    /// Another robot: one microphone, room and excitation drawn from this seed for every clip
    /// (what --vary names is still drawn per clip).
    #[arg(long)]
    pub robot: Option<u64>,
    /// Share of the clips written mono (the front microphone only, as a phone records), so
    /// a model learns taps without the denoiser too.
    #[arg(long, default_value_t = 0.0)]
    pub mono_share: f64,
}

fn parse_variation(text: &str) -> Result<Variation, String> {
    let none = Variation::default();
    Ok(match text {
        "mic" => Variation { mic: true, ..none },
        "room" => Variation { room: true, ..none },
        "excitation" => Variation {
            excitation: true,
            ..none
        },
        "snr" => Variation { snr: true, ..none },
        "all" => Variation::ALL,
        other => return Err(format!("{other:?}: one of mic, room, excitation, snr, all")),
    })
}

pub fn run(args: &SynthArgs) -> anyhow::Result<()> {
    for (name, value) in [
        ("--motor-rms", args.motor_rms),
        ("--ambient-rms", args.ambient_rms),
        ("--reverb", args.reverb),
    ] {
        if !(value.is_finite() && value >= 0.0) {
            bail!("{name} must be a non-negative number, not {value}");
        }
    }
    if !(0.0..=1.0).contains(&args.mono_share) {
        bail!("--mono-share must lie in 0..=1, not {}", args.mono_share);
    }
    if !(args.noise_spread.is_finite() && args.noise_spread >= 1.0) {
        bail!(
            "--noise-spread must be a number of at least 1, not {}",
            args.noise_spread
        );
    }
    let spread_ln = args.noise_spread.ln();
    let mut params = SynthParams {
        motor_rms: args.motor_rms,
        ambient_rms: args.ambient_rms,
        reverb: args.reverb,
        ..SynthParams::default()
    };
    if let Some(robot) = args.robot {
        let recorder = Variation {
            snr: false,
            ..Variation::ALL
        };
        params = params.vary(recorder, &mut ChaCha8Rng::seed_from_u64(robot));
        let mic = params.mic;
        println!(
            "robot {robot}: {} excitation; microphone low shelf {:+.1} dB, high shelf {:+.1} dB, peak {:+.1} dB at {:.0} Hz; room {:.2}× as long, {:.2}× as big, mix {:.2}",
            params.excitation.name(),
            mic.low_shelf_db,
            mic.high_shelf_db,
            mic.peak_db,
            mic.peak_hz,
            params.room_decay,
            params.room_size,
            params.reverb
        );
    }
    let vary = args
        .vary
        .iter()
        .fold(Variation::default(), |a, b| Variation {
            mic: a.mic || b.mic,
            room: a.room || b.room,
            excitation: a.excitation || b.excitation,
            snr: a.snr || b.snr,
        });
    for (class, material) in Material::ALL.into_iter().enumerate() {
        let folder = args.out.join(material.name());
        std::fs::create_dir_all(&folder)
            .with_context(|| format!("creating {}", folder.display()))?;
        // One stream per class, so adding classes or clips leaves the others unchanged.
        let mut rng = ChaCha8Rng::seed_from_u64(args.seed.wrapping_mul(1_000_003) ^ class as u64);
        for i in 0..args.per_class {
            let scene = TapScene {
                material,
                size: rng.gen_range(0.7..1.4),
                position: rng.gen_range(0.05..0.95),
            };
            let mut clip_params = params;
            if spread_ln > 0.0 {
                let factor = rng.gen_range(-spread_ln..=spread_ln).exp();
                clip_params.motor_rms *= factor;
                clip_params.ambient_rms *= factor;
            }
            if !vary.is_none() {
                clip_params = clip_params.vary(vary, &mut rng);
            }
            let mut recording = synthesise(scene, clip_params, rng.gen());
            if args.mono_share > 0.0 && rng.gen_bool(args.mono_share) {
                recording.clip.channels.truncate(1);
            }
            let path = folder.join(format!("{}_{i:04}.wav", material.name()));
            write_wav(&path, &recording.clip)?;
        }
    }
    println!(
        "{}: {} classes × {} clips (seed {})",
        args.out.display(),
        Material::ALL.len(),
        args.per_class,
        args.seed
    );
    Ok(())
}
