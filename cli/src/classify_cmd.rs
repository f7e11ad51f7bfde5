//! `tapmap classify FILE.wav… [--json]`: the class probabilities of recordings, as the classifier
//! service computes them (the same denoiser, features and model).

use std::{collections::BTreeMap, path::PathBuf};

use anyhow::bail;
use serde::Serialize;
use tapmap_classifier::ClassifierArgs;
use tapmap_model::{input::FeatureExtractor, FeatureSettings};

#[derive(Debug, clap::Args)]
pub struct ClassifyArgs {
    #[command(flatten)]
    pub model: ClassifierArgs,
    /// Recordings (WAV, FLAC, Ogg/Vorbis; any rate): stereo (front, rear) are denoised first,
    /// mono ones are not.
    #[arg(required = true)]
    pub files: Vec<PathBuf>,
    /// Print JSON: one object per file with `label` and `probs` (or `error`).
    #[arg(long)]
    pub json: bool,
    /// Skip the NLMS denoiser.
    #[arg(long)]
    pub no_denoise: bool,
    #[command(flatten)]
    pub channels: crate::channels::ChannelArgs,
}

#[derive(Serialize)]
struct FileResult {
    file: String,
    #[serde(skip_serializing_if = "Option::is_none")]
    label: Option<String>,
    #[serde(skip_serializing_if = "Option::is_none")]
    probs: Option<BTreeMap<String, f32>>,
    #[serde(skip_serializing_if = "Option::is_none")]
    error: Option<String>,
}

pub fn run(args: &ClassifyArgs) -> anyhow::Result<()> {
    crate::batch::keep_freed_memory_for_the_next_file();
    let mut model = args.model.load_model()?;
    let settings = FeatureSettings {
        denoise: model.info().features.denoise && !args.no_denoise,
        ..model.info().features
    };
    let extractor = FeatureExtractor::new(settings)?.with_channels(args.channels.pick());
    let mut notes = tapmap_model::input::ReadingNotes::default();
    let classes = model.classes().to_vec();
    let mut results = Vec::with_capacity(args.files.len());
    for path in &args.files {
        let outcome = extractor
            .from_file(path)
            .map_err(anyhow::Error::from)
            .and_then(|(features, fitting)| {
                notes.add(path, &fitting);
                Ok(model.predict(&features)?)
            });
        results.push(match outcome {
            Ok(prediction) => FileResult {
                file: path.display().to_string(),
                label: Some(classes[prediction.top].clone()),
                probs: Some(
                    classes
                        .iter()
                        .cloned()
                        .zip(prediction.probabilities.iter().copied())
                        .collect(),
                ),
                error: None,
            },
            Err(err) => FileResult {
                file: path.display().to_string(),
                label: None,
                probs: None,
                error: Some(format!("{err:#}")),
            },
        });
    }
    if args.json {
        println!("{}", serde_json::to_string_pretty(&results)?);
    } else {
        for result in &results {
            match (&result.label, &result.probs, &result.error) {
                (Some(label), Some(probs), _) => {
                    let p = probs.get(label).copied().unwrap_or(0.0);
                    println!("{}: {label} ({:.1} %)", result.file, 100.0 * p);
                }
                (_, _, Some(error)) => eprintln!("error: {error}"),
                _ => {}
            }
        }
    }
    crate::channels::say_notes(&notes, settings.denoise);
    let failed = results.iter().filter(|r| r.error.is_some()).count();
    if failed > 0 {
        bail!(
            "{failed} of {} files could not be classified",
            results.len()
        );
    }
    Ok(())
}
