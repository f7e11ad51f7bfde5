//! `tapmap eval --model M --data DIR [--json]`: accuracy, per-class precision and recall and the
//! confusion matrix of a model on a folder of labelled recordings, as text (or JSON) and a PNG;
//! with `--svm-train DIR`, the paper's SVM baseline trained there and scored beside it.

use std::path::PathBuf;

use anyhow::{bail, Context};
use serde::Serialize;
use tapmap_classifier::ClassifierArgs;
use tapmap_model::{inference::CnnModel, input::FeatureExtractor, FeatureSettings};
use tapmap_train::{dataset, svm::SvmClassifier, DataSet, Evaluation, FeatureSet};

#[derive(Debug, clap::Args)]
pub struct EvalArgs {
    #[command(flatten)]
    pub model: ClassifierArgs,
    /// DIR/<class>/*.wav (every file), or the test/ half of a DIR/train + DIR/test layout.
    #[arg(long)]
    pub data: PathBuf,
    /// Print JSON for scripts (`accuracy`, `classes`, `confusion` with rows = truth, ...).
    #[arg(long)]
    pub json: bool,
    /// Where to draw the confusion matrix.
    #[arg(long, default_value = "confusion.png")]
    pub png: PathBuf,
    /// Train the SVM baseline on this data set (all of it) and score it on --data too.
    #[arg(long)]
    pub svm_train: Option<PathBuf>,
    /// Skip the NLMS denoiser even if the model was trained with it (to measure what it buys).
    #[arg(long)]
    pub no_denoise: bool,
    #[command(flatten)]
    pub channels: crate::channels::ChannelArgs,
}

#[derive(Serialize)]
struct EvalReport<'a> {
    model_id: &'a str,
    data: String,
    denoise: bool,
    #[serde(flatten)]
    cnn: &'a Evaluation,
    #[serde(skip_serializing_if = "Option::is_none")]
    svm: Option<&'a Evaluation>,
    /// `"cnn"`, `"svm"` or `"tie"`, when the SVM was scored too.
    #[serde(skip_serializing_if = "Option::is_none")]
    better: Option<&'static str>,
}

/// Which of the two scored higher on the same clips, and the sentence that says so.
pub(crate) fn verdict(cnn: &Evaluation, svm: &Evaluation) -> (&'static str, String) {
    let (c, s) = (100.0 * cnn.accuracy, 100.0 * svm.accuracy);
    if (cnn.accuracy - svm.accuracy).abs() < 1e-9 {
        (
            "tie",
            format!("The CNN and the SVM baseline are as good on these clips ({c:.1} %)."),
        )
    } else if cnn.accuracy > svm.accuracy {
        (
            "cnn",
            format!("The CNN is better on these clips: {c:.1} % against the SVM's {s:.1} %."),
        )
    } else {
        (
            "svm",
            format!(
                "The SVM baseline is better on these clips: {s:.1} % against the CNN's {c:.1} %."
            ),
        )
    }
}

/// The index of each of `data_classes` among `model_classes`.
fn class_map(data_classes: &[String], model_classes: &[String]) -> anyhow::Result<Vec<usize>> {
    data_classes
        .iter()
        .map(|class| {
            model_classes
                .iter()
                .position(|c| c == class)
                .with_context(|| {
                    format!(
                        "the data has class {class:?}, which the model does not know (its classes: {})",
                        model_classes.join(", ")
                    )
                })
        })
        .collect()
}

fn features_of(
    extractor: &FeatureExtractor,
    root: &std::path::Path,
    model_classes: &[String],
) -> anyhow::Result<FeatureSet> {
    let (classes, examples) = DataSet::open_for_eval(root)?;
    let map = class_map(&classes, model_classes)?;
    let (mut set, notes) = dataset::features_and_notes_of(extractor, &examples, || {})?;
    crate::channels::say_notes(&notes, extractor.settings().denoise);
    for label in &mut set.labels {
        *label = map[*label];
    }
    Ok(set)
}

/// The CNN's scores on `test`.
pub(crate) fn cnn_scores(
    model: &mut CnnModel,
    classes: &[String],
    test: &FeatureSet,
) -> anyhow::Result<Evaluation> {
    let mut pairs = Vec::with_capacity(test.features.len());
    for (features, &truth) in test.features.iter().zip(&test.labels) {
        pairs.push((truth, model.predict(features)?.top));
    }
    Ok(Evaluation::from_pairs(classes, &pairs))
}

/// The SVM baseline, trained on `train`, scored on `test`.
pub(crate) fn svm_scores(
    classes: &[String],
    train: &FeatureSet,
    test: &FeatureSet,
) -> anyhow::Result<Evaluation> {
    let svm = SvmClassifier::fit(train, classes.len(), Default::default())?;
    let pairs: Vec<(usize, usize)> = test
        .features
        .iter()
        .zip(&test.labels)
        .map(|(features, &truth)| (truth, svm.predict(features)))
        .collect();
    Ok(Evaluation::from_pairs(classes, &pairs))
}

pub fn run(args: &EvalArgs) -> anyhow::Result<()> {
    crate::batch::keep_freed_memory_for_the_next_file();
    let mut model = args.model.load_model()?;
    let classes = model.classes().to_vec();
    let settings = FeatureSettings {
        denoise: model.info().features.denoise && !args.no_denoise,
        ..model.info().features
    };
    let extractor = FeatureExtractor::new(settings)?.with_channels(args.channels.pick());
    let test = features_of(&extractor, &args.data, &classes)?;
    if test.features.is_empty() {
        bail!("{}: no recordings to evaluate", args.data.display());
    }
    let cnn = cnn_scores(&mut model, &classes, &test)?;

    let svm = match &args.svm_train {
        Some(train_dir) => {
            let train = features_of(&extractor, train_dir, &classes)?;
            Some(svm_scores(&classes, &train, &test)?)
        }
        None => None,
    };
    cnn.write_png(&args.png)?;

    if args.json {
        let report = EvalReport {
            model_id: model.model_id(),
            data: args.data.display().to_string(),
            denoise: settings.denoise,
            cnn: &cnn,
            svm: svm.as_ref(),
            better: svm.as_ref().map(|svm| verdict(&cnn, svm).0),
        };
        println!("{}", serde_json::to_string_pretty(&report)?);
    } else {
        println!(
            "model {} on {} ({} clips, denoiser {})\n",
            model.model_id(),
            args.data.display(),
            cnn.total,
            if settings.denoise { "on" } else { "off" }
        );
        print!("{}", cnn.to_text());
        if let Some(svm) = &svm {
            println!("\nSVM baseline:");
            print!("{}", svm.to_text());
            println!("\n{}", verdict(&cnn, svm).1);
        }
        println!("\nconfusion matrix drawn in {}", args.png.display());
    }
    Ok(())
}
