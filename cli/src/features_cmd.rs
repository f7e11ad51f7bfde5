//! `tapmap features FILE.wav`: the 40 × 45 MFCC of a clip (mono, or the front channel), as the
//! classifier computes it, so anyone can compare it with librosa.

use std::path::PathBuf;

use anyhow::Context;
use serde_json::json;
use tapmap_audio::{wav::check_clip, CLIP_SAMPLE_RATE_HZ};
use tapmap_audio::{Mfcc, MfccSettings};

#[derive(Debug, clap::Args)]
pub struct FeaturesArgs {
    /// A WAV file at 22 050 Hz: mono, or stereo (front, rear) of which the front is used.
    pub file: PathBuf,
    /// Print JSON: `file`, `sample_rate_hz`, `n_mfcc`, `frames`, `mfcc` (rows = coefficients).
    #[arg(long)]
    pub json: bool,
}

pub fn run(args: &FeaturesArgs) -> anyhow::Result<()> {
    let clip = tapmap_audio::read_wav(&args.file)?;
    // Any length gives features (1 + samples / 512 frames); a classifier needs 45.
    check_clip(&args.file, &clip, CLIP_SAMPLE_RATE_HZ, None, 1)?;
    let mfcc = Mfcc::new(MfccSettings::default()).context("MFCC settings")?;
    let features = mfcc
        .compute(&clip.channels[0])
        .with_context(|| format!("{}: MFCC", args.file.display()))?;
    let rows: Vec<&[f32]> = features.values.chunks(features.frames).collect();
    if args.json {
        let value = json!({
            "file": args.file.display().to_string(),
            "sample_rate_hz": clip.sample_rate_hz,
            "n_mfcc": features.n_mfcc,
            "frames": features.frames,
            "mfcc": rows,
        });
        println!("{}", serde_json::to_string(&value)?);
    } else {
        println!(
            "{}: {} channel(s), {:.3} s, {} MFCC × {} frames",
            args.file.display(),
            clip.channels.len(),
            clip.duration_s(),
            features.n_mfcc,
            features.frames
        );
        for (k, row) in rows.iter().enumerate() {
            let mean = row.iter().sum::<f32>() / row.len() as f32;
            println!("  c{k:<2} mean {mean:9.3}");
        }
    }
    Ok(())
}
