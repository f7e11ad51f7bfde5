//! `tapmap features FILE`: the 40 × 45 MFCC of a recording's front channel, read and fitted to
//! one tap as every command reads files (any format and rate; padded or cut at the tap), as
//! the classifier computes it, so anyone can compare it with librosa.

use std::path::PathBuf;

use anyhow::Context;
use serde_json::json;
use tapmap_audio::{read_tap_recording, ChannelPick, Mfcc, MfccSettings};

#[derive(Debug, clap::Args)]
pub struct FeaturesArgs {
    /// A recording (WAV, FLAC, Ogg/Vorbis; any rate and channel count).
    pub file: PathBuf,
    /// The channel to compute the features of.
    #[arg(long, default_value_t = 0)]
    pub front: usize,
    /// Print JSON: `file`, `sample_rate_hz`, `n_mfcc`, `frames`, `mfcc` (rows = coefficients).
    #[arg(long)]
    pub json: bool,
}

pub fn run(args: &FeaturesArgs) -> anyhow::Result<()> {
    crate::batch::keep_freed_memory_for_the_next_file();
    let pick = ChannelPick {
        front: args.front,
        rear: None,
    };
    let recording = read_tap_recording(&args.file, pick)?;
    let clip = recording.clip;
    let fitting = recording.fitting;
    if fitting.source_rate_hz != clip.sample_rate_hz {
        eprintln!("resampled from {} Hz", fitting.source_rate_hz);
    }
    if fitting.cut {
        eprintln!(
            "cut to one tap: {} samples from sample {}",
            clip.len(),
            fitting.cut_at
        );
    } else if fitting.padded > 0 {
        eprintln!(
            "padded with {} zeros to {} samples",
            fitting.padded,
            clip.len()
        );
    }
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
