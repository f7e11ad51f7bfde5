//! `tapmap cut RECORDING --label wood --out DIR`: a long recording of tapping one surface becomes
//! a data set, one clip per tap in `DIR/<label>/`, with a picture of the waveform and the cuts.

use std::path::{Path, PathBuf};

use anyhow::{bail, Context};
use tapmap_audio::{
    onsets::{find_taps, OnsetParams},
    read_audio,
    recording::PRE_ONSET_S,
    resample::resample,
    write_wav, Clip, CLIP_SAMPLES, CLIP_SAMPLE_RATE_HZ,
};

#[derive(Debug, clap::Args)]
pub struct CutArgs {
    /// The recording (WAV, FLAC, Ogg/Vorbis; any rate).
    pub recording: PathBuf,
    /// The class of every tap in it: the clips go to DIR/<label>/.
    #[arg(long)]
    pub label: String,
    /// The data set folder.
    #[arg(long)]
    pub out: PathBuf,
    #[command(flatten)]
    pub channels: crate::channels::ChannelArgs,
    /// A tap is at least this far above the recording's noise floor, dB.
    #[arg(long, default_value_t = OnsetParams::default().threshold_db)]
    pub threshold_db: f64,
    /// ... and this far above what came just before it, dB.
    #[arg(long, default_value_t = OnsetParams::default().rise_db)]
    pub rise_db: f64,
    /// Two taps are at least this far apart, seconds.
    #[arg(long, default_value_t = OnsetParams::default().min_gap_s)]
    pub min_gap_s: f64,
    /// Print JSON: `recording`, `duration_s`, `picture`, `clips` (each `file`, `onset_s`: where
    /// its tap is in the recording, `start_s`: where the clip starts).
    #[arg(long)]
    pub json: bool,
}

pub(crate) fn label_ok(label: &str) -> bool {
    !label.is_empty()
        && label
            .chars()
            .all(|c| c.is_ascii_alphanumeric() || c == '-' || c == '_')
}

pub fn run(args: &CutArgs) -> anyhow::Result<()> {
    if !label_ok(&args.label) {
        bail!(
            "--label {:?}: use letters, digits, - and _ (it names a folder)",
            args.label
        );
    }
    for (name, value) in [
        ("--threshold-db", args.threshold_db),
        ("--rise-db", args.rise_db),
        ("--min-gap-s", args.min_gap_s),
    ] {
        if !(value.is_finite() && value >= 0.0) {
            bail!("{name} must be a number ≥ 0");
        }
    }
    let clip = read_audio(&args.recording)?;
    let pick = args.channels.pick();
    let count = clip.channels.len();
    if pick.front >= count {
        bail!(
            "{}: {count} channel(s); the front is channel {}",
            args.recording.display(),
            pick.front
        );
    }
    let mut picked = vec![clip.channels[pick.front].clone()];
    match pick.rear {
        Some(rear) if rear < count => picked.push(clip.channels[rear].clone()),
        Some(rear) if count > 1 => bail!(
            "{}: {count} channels; the rear is channel {rear}",
            args.recording.display()
        ),
        _ => {}
    }
    let channels = resample(&picked, clip.sample_rate_hz, CLIP_SAMPLE_RATE_HZ)
        .with_context(|| format!("{}", args.recording.display()))?;
    let params = OnsetParams {
        threshold_db: args.threshold_db,
        rise_db: args.rise_db,
        min_gap_s: args.min_gap_s,
    };
    let onsets = find_taps(&channels[0], CLIP_SAMPLE_RATE_HZ, params);
    let folder = args.out.join(&args.label);
    std::fs::create_dir_all(&folder)
        .with_context(|| format!("cannot create {}", folder.display()))?;
    let stem = args.recording.file_stem().map_or_else(
        || "recording".to_string(),
        |s| s.to_string_lossy().into_owned(),
    );
    let pre = (PRE_ONSET_S * f64::from(CLIP_SAMPLE_RATE_HZ)).round() as usize;
    let len = channels[0].len();
    let mut starts = Vec::with_capacity(onsets.len());
    let mut clips = Vec::with_capacity(onsets.len());
    let seconds = |sample: usize| sample as f64 / f64::from(CLIP_SAMPLE_RATE_HZ);
    for (k, &onset) in onsets.iter().enumerate() {
        let start = onset.saturating_sub(pre);
        let cut: Vec<Vec<f32>> = channels
            .iter()
            .map(|c| {
                let mut window = c[start..(start + CLIP_SAMPLES).min(len)].to_vec();
                window.resize(CLIP_SAMPLES, 0.0);
                window
            })
            .collect();
        let path = folder.join(format!("{stem}_{k:03}.wav"));
        write_wav(
            &path,
            &Clip {
                sample_rate_hz: CLIP_SAMPLE_RATE_HZ,
                channels: cut,
            },
        )?;
        starts.push(start);
        clips.push(serde_json::json!({
            "file": path.display().to_string(),
            "onset_s": seconds(onset),
            "start_s": seconds(start),
        }));
    }
    let picture = folder.join(format!("{stem}_cuts.png"));
    draw_cuts(&picture, &channels[0], &starts)?;
    if args.json {
        let report = serde_json::json!({
            "recording": args.recording.display().to_string(),
            "duration_s": seconds(len),
            "picture": picture.display().to_string(),
            "clips": clips,
        });
        println!("{}", serde_json::to_string_pretty(&report)?);
        return Ok(());
    }
    println!(
        "{}: {} taps in {:.1} s → {} ({} clip(s), cuts drawn in {})",
        args.recording.display(),
        onsets.len(),
        len as f64 / f64::from(CLIP_SAMPLE_RATE_HZ),
        folder.display(),
        onsets.len(),
        picture.display()
    );
    if onsets.is_empty() {
        eprintln!("no taps found: try a lower --threshold-db or --rise-db");
    }
    Ok(())
}

/// The waveform (min and max per column) with a red line where each clip starts.
fn draw_cuts(path: &Path, samples: &[f32], starts: &[usize]) -> anyhow::Result<()> {
    const WIDTH: usize = 1600;
    const HEIGHT: usize = 240;
    let mut pixels = vec![255u8; WIDTH * HEIGHT * 3];
    let peak = samples.iter().fold(0.0f32, |m, s| m.max(s.abs())).max(1e-9);
    let per_column = samples.len().div_ceil(WIDTH).max(1);
    let row = |value: f32| {
        let y = (1.0 - (value / peak + 1.0) / 2.0) * (HEIGHT - 1) as f32;
        (y.round() as usize).min(HEIGHT - 1)
    };
    let mut set = |x: usize, y: usize, rgb: [u8; 3]| {
        let i = (y * WIDTH + x) * 3;
        pixels[i..i + 3].copy_from_slice(&rgb);
    };
    for (x, chunk) in samples.chunks(per_column).enumerate().take(WIDTH) {
        let (low, high) = chunk
            .iter()
            .fold((f32::MAX, f32::MIN), |(l, h), &s| (l.min(s), h.max(s)));
        for y in row(high)..=row(low) {
            set(x, y, [40, 60, 120]);
        }
    }
    for &start in starts {
        let x = (start / per_column).min(WIDTH - 1);
        for y in 0..HEIGHT {
            set(x, y, [220, 30, 30]);
        }
    }
    let file =
        std::fs::File::create(path).with_context(|| format!("cannot write {}", path.display()))?;
    let mut encoder = png::Encoder::new(std::io::BufWriter::new(file), WIDTH as u32, HEIGHT as u32);
    encoder.set_color(png::ColorType::Rgb);
    encoder.set_depth(png::BitDepth::Eight);
    let mut writer = encoder
        .write_header()
        .with_context(|| format!("cannot write {}", path.display()))?;
    writer
        .write_image_data(&pixels)
        .with_context(|| format!("cannot write {}", path.display()))?;
    Ok(())
}
