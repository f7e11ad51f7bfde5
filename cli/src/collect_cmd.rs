//! `tapmap collect --label wood --count 50 --out DIR`: a labelled data set from the real tap
//! head, one command per surface. Each tap fires the solenoid and records both microphones
//! through the same backends and checks as the audio-capture service (ALSA with a GPIO or
//! serial solenoid on a robot; the simulated head or replay elsewhere), and is written as a
//! stereo clip (front, rear) at 22 050 Hz to `DIR/<label>/`. A clipped or silent tap is taken
//! again (or kept with `--keep-flagged`). Existing clips are kept: numbering goes on after the last one.

use std::path::{Path, PathBuf};

use anyhow::{bail, Context};
use tapmap_audio::{write_wav, Clip, Material, CLIP_SAMPLE_RATE_HZ};
use tapmap_audio_capture::{service::record, CaptureArgs};
use tapmap_schemas::{Point2, Pose2D, TapContext, TapId, TapRequest};

#[derive(Debug, clap::Args)]
pub struct CollectArgs {
    /// The class of the surface being tapped: the clips go to DIR/<label>/.
    #[arg(long)]
    pub label: String,
    /// How many good taps to record.
    #[arg(long, default_value_t = 50)]
    pub count: usize,
    /// The data set folder.
    #[arg(long)]
    pub out: PathBuf,
    /// Seconds between taps (let the surface and the solenoid settle).
    #[arg(long, default_value_t = 1.0)]
    pub interval_s: f64,
    /// Takes of one tap before giving up when each comes back clipped or silent.
    #[arg(long, default_value_t = 3)]
    pub tries: usize,
    /// Keep a clipped or silent tap (with a warning) rather than taking it again.
    #[arg(long)]
    pub keep_flagged: bool,
    /// The material the simulated head plays (default: the label, when it is one of the
    /// paper's eight).
    #[arg(long)]
    pub sim_material: Option<String>,
    /// Print JSON: `folder`, `backend`, `clips` (file names), `retaken`, `kept_flagged`.
    #[arg(long)]
    pub json: bool,
    #[command(flatten)]
    pub capture: CaptureArgs,
}

/// The first free number in `folder` for `<label>_NNNN.wav`.
fn next_number(folder: &Path, label: &str) -> anyhow::Result<usize> {
    let prefix = format!("{label}_");
    let mut next = 0;
    for entry in
        std::fs::read_dir(folder).with_context(|| format!("reading {}", folder.display()))?
    {
        let name = entry?.file_name().to_string_lossy().into_owned();
        if let Some(number) = name
            .strip_prefix(&prefix)
            .and_then(|rest| rest.strip_suffix(".wav"))
            .and_then(|n| n.parse::<usize>().ok())
        {
            next = next.max(number + 1);
        }
    }
    Ok(next)
}

pub fn run(args: &CollectArgs) -> anyhow::Result<()> {
    if !crate::cut_cmd::label_ok(&args.label) {
        bail!(
            "--label {:?}: use letters, digits, - and _ (it names a folder)",
            args.label
        );
    }
    if !(args.interval_s.is_finite() && args.interval_s >= 0.0) {
        bail!("--interval-s must be a non-negative number of seconds");
    }
    let simulated = args.capture.backend == tapmap_audio_capture::service::BackendKind::Simulated;
    let played = args.sim_material.as_deref().unwrap_or(&args.label);
    let ground_truth = match (simulated, Material::paper_class(played)) {
        (true, None) => bail!(
            "the simulated head plays the paper's materials only; {played:?} is not one (pass --sim-material, e.g. --sim-material wood)"
        ),
        (true, Some(material)) => Some(material),
        // A real head records whatever it hits: nothing is claimed about it.
        (false, _) => None,
    };
    let mut head = args.capture.open_head()?;
    let folder = args.out.join(&args.label);
    std::fs::create_dir_all(&folder).with_context(|| format!("creating {}", folder.display()))?;
    let first = next_number(&folder, &args.label)?;
    // Tap ids are at most 64 bytes; the label is ASCII (checked above).
    let label_in_id = &args.label[..args.label.len().min(32)];
    let mut written = Vec::with_capacity(args.count);
    let mut retaken = 0usize;
    let mut flagged = 0usize;
    let mut take = 0usize;
    for k in 0..args.count {
        let number = first + k;
        let mut tries = 0;
        let clip = loop {
            if take > 0 && args.interval_s > 0.0 {
                std::thread::sleep(std::time::Duration::from_secs_f64(args.interval_s));
            }
            take += 1;
            tries += 1;
            let request = TapRequest {
                stamp_ns: 0,
                context: TapContext {
                    tap_id: TapId::new(format!("collect-{label_in_id}-{number}-{tries}"))
                        .map_err(|e| anyhow::anyhow!("tap id: {e}"))?,
                    tap_point: Point2::new(0.0, 0.0),
                    tap_yaw_rad: 0.0,
                    map_from_base_link: Pose2D::new(0.0, 0.0, 0.0),
                    segment: None,
                    ground_truth,
                },
            };
            let (clip, problem) = record(head.as_mut(), &request)
                .with_context(|| format!("tap {} of {}", k + 1, args.count))?;
            match problem {
                None => break clip,
                Some(problem) if args.keep_flagged => {
                    eprintln!("tap {}: {problem}; kept (--keep-flagged)", k + 1);
                    flagged += 1;
                    break clip;
                }
                Some(problem) if tries < args.tries.max(1) => {
                    retaken += 1;
                    eprintln!("tap {}: {problem}; taking it again", k + 1);
                }
                Some(problem) => bail!(
                    "tap {}: {problem}, {tries} times; check the microphones and the solenoid ({} clips written to {})",
                    k + 1,
                    written.len(),
                    folder.display()
                ),
            }
        };
        let path = folder.join(format!("{}_{number:04}.wav", args.label));
        write_wav(
            &path,
            &Clip {
                sample_rate_hz: CLIP_SAMPLE_RATE_HZ,
                channels: vec![clip.front.to_f32(), clip.rear.to_f32()],
            },
        )?;
        if !args.json {
            println!("{}", path.display());
        }
        written.push(path);
    }
    if args.json {
        let report = serde_json::json!({
            "folder": folder.display().to_string(),
            "backend": head.name(),
            "clips": written.iter().map(|p| p.display().to_string()).collect::<Vec<_>>(),
            "retaken": retaken,
            "kept_flagged": flagged,
        });
        println!("{report}");
    } else {
        println!(
            "{}: {} taps recorded with the {} head ({retaken} taken again, {flagged} kept though flagged)",
            folder.display(),
            written.len(),
            head.name()
        );
    }
    Ok(())
}
