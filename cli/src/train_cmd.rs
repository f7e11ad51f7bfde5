//! `tapmap train --data DIR --out model.onnx`: trains the paper's CNN on a folder of labelled
//! recordings and writes an ONNX model that carries its class names, feature settings and a
//! summary of its training data.

use std::path::PathBuf;

use anyhow::Context;
use indicatif::{ProgressBar, ProgressStyle};
use tapmap_model::{input::FeatureExtractor, FeatureSettings};
use tapmap_train::{dataset, DataSet, TrainParams};

#[derive(Debug, clap::Args)]
pub struct TrainArgs {
    /// DIR/<class>/*.wav (split 70:30 by --seed), or DIR/train/<class>/ and DIR/test/<class>/.
    #[arg(long)]
    pub data: PathBuf,
    /// Where to write the model.
    #[arg(long)]
    pub out: PathBuf,
    #[arg(long, default_value_t = TrainParams::default().epochs)]
    pub epochs: usize,
    #[arg(long, default_value_t = TrainParams::default().batch_size)]
    pub batch_size: usize,
    #[arg(long, default_value_t = TrainParams::default().learning_rate)]
    pub learning_rate: f64,
    /// Seed of the split, the initial weights and the batch order.
    #[arg(long, default_value_t = TrainParams::default().seed)]
    pub seed: u64,
    /// Use the front channel as it is (mono recordings, or no NLMS denoiser before the MFCC).
    #[arg(long)]
    pub no_denoise: bool,
    #[command(flatten)]
    pub channels: crate::channels::ChannelArgs,
}

fn bar(len: usize, message: &'static str) -> ProgressBar {
    let bar = ProgressBar::new(len as u64);
    if let Ok(style) =
        ProgressStyle::with_template("{msg:>10} [{bar:40}] {pos}/{len} {elapsed_precise}")
    {
        bar.set_style(style.progress_chars("=> "));
    }
    bar.set_message(message);
    bar
}

pub fn run(args: &TrainArgs) -> anyhow::Result<()> {
    let data = DataSet::open(&args.data, args.seed)?;
    let settings = FeatureSettings {
        denoise: !args.no_denoise,
        ..FeatureSettings::paper()
    };
    let extractor = FeatureExtractor::new(settings)?.with_channels(args.channels.pick());
    println!(
        "{}: {} classes ({}), {} clips for training, {} held out",
        args.data.display(),
        data.classes.len(),
        data.classes.join(", "),
        data.train.len(),
        data.test.len()
    );
    let progress = bar(data.train.len() + data.test.len(), "features");
    let (train, mut notes) =
        dataset::features_and_notes_of(&extractor, &data.train, || progress.inc(1))?;
    let (test, test_notes) =
        dataset::features_and_notes_of(&extractor, &data.test, || progress.inc(1))?;
    progress.finish_and_clear();
    notes.merge(test_notes);
    crate::channels::say_notes(&notes, settings.denoise);

    let params = TrainParams {
        epochs: args.epochs,
        batch_size: args.batch_size,
        learning_rate: args.learning_rate,
        seed: args.seed,
    };
    let batches = data.train.len().div_ceil(params.batch_size.max(1)) * params.epochs;
    let progress = bar(batches, "training");
    let name = args
        .data
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_else(|| args.data.display().to_string());
    let trained = tapmap_train::train(
        &data.classes,
        settings,
        &train,
        &test,
        &params,
        &name,
        || progress.inc(1),
        |report| {
            let accuracy = report
                .test_accuracy
                .map_or("-".to_string(), |a| format!("{:.2} %", 100.0 * a));
            let line = format!(
                "epoch {:>3}/{}: loss {:.4}, held-out accuracy {accuracy}",
                report.epoch, report.epochs, report.train_loss
            );
            if progress.is_hidden() {
                println!("{line}");
            } else {
                progress.println(line);
            }
        },
    )?;
    progress.finish_and_clear();
    std::fs::write(&args.out, &trained.onnx)
        .with_context(|| format!("writing {}", args.out.display()))?;
    println!(
        "wrote {} ({} bytes): held-out accuracy {:.2} %",
        args.out.display(),
        trained.onnx.len(),
        100.0 * trained.info.training.test_accuracy
    );
    Ok(())
}
