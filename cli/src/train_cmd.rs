//! `tapmap train --data DIR --out model.onnx`: trains the paper's CNN on a folder of labelled
//! recordings and writes an ONNX model that carries its class names, feature settings and a
//! summary of its training data.

use std::path::PathBuf;

use anyhow::Context;
use indicatif::{ProgressBar, ProgressStyle};
use tapmap_model::inference::{Backend, CnnModel};
use tapmap_model::{input::FeatureExtractor, FeatureSettings};
use tapmap_train::{dataset, DataSet, Evaluation, FeatureSet, TrainParams};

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
    let notes_text = notes.lines(settings.denoise);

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
    let card = write_card(args, &data, &trained, &train, &test, &notes_text)?;
    println!("model card: {}", card.display());
    Ok(())
}

/// The held-out scores of the CNN (as the written ONNX runs) and of the SVM baseline trained on
/// the same training split.
fn held_out(
    onnx: &[u8],
    out: &std::path::Path,
    classes: &[String],
    train: &FeatureSet,
    test: &FeatureSet,
) -> anyhow::Result<(Evaluation, Evaluation)> {
    let name = out
        .file_stem()
        .map_or_else(|| "model".to_string(), |s| s.to_string_lossy().into_owned());
    let mut model =
        CnnModel::from_bytes(onnx, &name, &out.display().to_string(), &Backend::Native)?;
    Ok((
        crate::eval_cmd::cnn_scores(&mut model, classes, test)?,
        crate::eval_cmd::svm_scores(classes, train, test)?,
    ))
}

/// Writes `<out>.card.md` and `<out>.confusion.png` beside the model: the data, the training
/// settings, the held-out scores per class, and the SVM's on the same split.
fn write_card(
    args: &TrainArgs,
    data: &DataSet,
    trained: &tapmap_train::Trained,
    train: &FeatureSet,
    test: &FeatureSet,
    notes: &[String],
) -> anyhow::Result<PathBuf> {
    let card = args.out.with_extension("card.md");
    let confusion = args.out.with_extension("confusion.png");
    let info = &trained.info;
    let t = &info.training;
    let mut text = format!(
        "# Model card: {}\n\n- Data: `{}` ({} classes)\n",
        args.out.display(),
        t.data,
        info.classes.len()
    );
    text += "\n| class | training clips | held-out clips |\n|---|---|---|\n";
    for (k, class) in info.classes.iter().enumerate() {
        text += &format!(
            "| {class} | {} | {} |\n",
            t.train_clips.get(k).copied().unwrap_or(0),
            t.test_clips.get(k).copied().unwrap_or(0)
        );
    }
    if !notes.is_empty() {
        text += "\nReading the recordings:\n";
        for line in notes {
            text += &format!("- {line}\n");
        }
    }
    text += &format!(
        "\n## Training\n\n- {} epochs, batch {}, learning rate {}, seed {}\n- denoiser: {}\n- features: {} MFCC × {} frames of {} samples at {} Hz\n- trainer: {}\n",
        t.epochs,
        t.batch_size,
        t.learning_rate,
        t.seed,
        if info.features.denoise { "NLMS with the rear microphone (mono clips without)" } else { "off" },
        info.features.mfcc.n_mfcc,
        info.features.frames,
        info.features.clip_samples,
        info.features.mfcc.sample_rate_hz,
        t.trainer
    );
    if test.features.is_empty() {
        text += "\n## Held-out scores\n\nNo held-out clips: nothing was scored.\n";
    } else {
        let (cnn, svm) = held_out(&trained.onnx, &args.out, &data.classes, train, test)?;
        cnn.write_png(&confusion)?;
        text += &format!(
            "\n## Held-out scores\n\n{}\n\n### The CNN\n\n```\n{}```\n\n![confusion]({})\n\n### The SVM baseline (same training split)\n\n```\n{}```\n",
            crate::eval_cmd::verdict(&cnn, &svm).1,
            cnn.to_text(),
            confusion
                .file_name()
                .map_or_else(String::new, |n| n.to_string_lossy().into_owned()),
            svm.to_text()
        );
    }
    std::fs::write(&card, text).with_context(|| format!("writing {}", card.display()))?;
    Ok(card)
}
