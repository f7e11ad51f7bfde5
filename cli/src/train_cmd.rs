//! `tapmap train --data DIR --out model.onnx`: trains the paper's CNN on a folder of labelled
//! recordings and writes an ONNX model that carries its class names, feature settings and a
//! summary of its training data.

use std::path::PathBuf;

use anyhow::Context;
use indicatif::{ProgressBar, ProgressStyle};
use tapmap_model::inference::{Backend, CnnModel};
use tapmap_model::{input::FeatureExtractor, FeatureSettings};
use tapmap_train::{
    augment::{self, AudioAugment, NoiseBank, SpecAugment},
    dataset, DataSet, Evaluation, FeatureSet, InitModel, TrainParams, TrainingSets,
};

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
    /// Adam's initial learning rate (default 3e-4 when fine-tuning, 1e-3 from `--init none`).
    #[arg(long)]
    pub learning_rate: Option<f64>,
    /// Seed of the split, the initial weights and the batch order.
    #[arg(long, default_value_t = TrainParams::default().seed)]
    pub seed: u64,
    /// Use the front channel as it is (mono recordings, or no NLMS denoiser before the MFCC).
    #[arg(long)]
    pub no_denoise: bool,
    #[command(flatten)]
    pub channels: crate::channels::ChannelArgs,
    /// The weights to start from: `default` (the built-in model: fine-tuning, which small
    /// sets of real recordings need), another .onnx file, or `none` (random weights, as the
    /// shipped model was trained). Classes the model knows keep their outputs; new ones start
    /// fresh.
    #[arg(long, default_value = "default")]
    pub init: String,
    /// Augmented copies of each training clip (gain, shift, speed, noise): a number, or
    /// `auto` (about 2 000 examples an epoch, at most 8 copies; 0: none).
    #[arg(long, default_value = "auto", value_parser = parse_copies)]
    pub augment: Copies,
    /// Noise recordings mixed into the copies (files or folders of them); without any,
    /// tapmap's synthesised robot noise.
    #[arg(long)]
    pub noise: Vec<PathBuf>,
    /// SpecAugment's time and frequency masks on the MFCC as well (off by default: on the
    /// small sets measured they cost a clip or two).
    #[arg(long)]
    pub spec_augment: bool,
    /// Do not balance the classes (each epoch draws every class as often as the largest).
    #[arg(long)]
    pub no_balance: bool,
    /// Share of each class's training clips set aside to pick the best epoch (0: keep the
    /// last epoch).
    #[arg(long, default_value_t = 0.2)]
    pub validation_share: f64,
}

/// How many augmented copies of each clip.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Copies {
    Auto,
    Exactly(usize),
}

fn parse_copies(text: &str) -> Result<Copies, String> {
    if text == "auto" {
        return Ok(Copies::Auto);
    }
    text.parse()
        .map(Copies::Exactly)
        .map_err(|_| format!("{text:?}: a number of copies or `auto`"))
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

/// The model to start from: its weights, classes and feature settings.
fn init_model(name: &str) -> anyhow::Result<(InitModel, FeatureSettings)> {
    let (bytes, stem) = if name == "default" {
        (
            tapmap_classifier::DEFAULT_MODEL.to_vec(),
            "tapmap-default".to_string(),
        )
    } else {
        let path = std::path::Path::new(name);
        let bytes =
            std::fs::read(path).with_context(|| format!("reading the --init model {name}"))?;
        let stem = path
            .file_stem()
            .map_or_else(|| "model".into(), |s| s.to_string_lossy().into_owned());
        (bytes, stem)
    };
    let info = tapmap_model::metadata::read_metadata(&bytes, name)?;
    let weights = tapmap_model::native::weights::sequential_weights(&bytes)
        .map_err(|reason| anyhow::anyhow!("--init {name}: {reason}"))?;
    Ok((
        InitModel {
            id: tapmap_model::metadata::model_id(&stem, &bytes),
            classes: info.classes,
            weights,
        },
        info.features,
    ))
}

/// Every audio file of the `--noise` arguments (folders are read one level deep).
fn noise_bank(paths: &[PathBuf]) -> anyhow::Result<NoiseBank> {
    if paths.is_empty() {
        return Ok(NoiseBank::synthesised());
    }
    let mut files = Vec::new();
    for path in paths {
        if path.is_dir() {
            let mut in_dir: Vec<PathBuf> = std::fs::read_dir(path)
                .with_context(|| format!("reading {}", path.display()))?
                .filter_map(Result::ok)
                .map(|e| e.path())
                .filter(|p| tapmap_audio::recording::is_audio_file(p))
                .collect();
            in_dir.sort();
            files.extend(in_dir);
        } else {
            files.push(path.clone());
        }
    }
    let clips = files
        .iter()
        .map(|file| tapmap_audio::read_audio(file))
        .collect::<Result<Vec<_>, _>>()?;
    NoiseBank::recorded(&clips).map_err(|reason| anyhow::anyhow!("--noise: {reason}"))
}

pub fn run(args: &TrainArgs) -> anyhow::Result<()> {
    crate::batch::keep_freed_memory_for_the_next_file();
    let data = DataSet::open(&args.data, args.seed)?;
    let init = match args.init.as_str() {
        "none" => None,
        name => Some(init_model(name)?),
    };
    let paper = FeatureSettings {
        denoise: !args.no_denoise,
        ..FeatureSettings::paper()
    };
    let settings = match &init {
        Some((_, init_settings)) => {
            if (
                init_settings.mfcc,
                init_settings.clip_samples,
                init_settings.frames,
            ) != (paper.mfcc, paper.clip_samples, paper.frames)
            {
                anyhow::bail!(
                    "--init {}: its features ({} MFCC × {} frames) are not the ones tapmap trains on",
                    args.init,
                    init_settings.mfcc.n_mfcc,
                    init_settings.frames
                );
            }
            FeatureSettings {
                denoise: init_settings.denoise && !args.no_denoise,
                ..*init_settings
            }
        }
        None => paper,
    };
    if !(0.0..1.0).contains(&args.validation_share) {
        anyhow::bail!(
            "--validation-share {} must be at least 0 and below 1",
            args.validation_share
        );
    }
    let noise = noise_bank(&args.noise)?;
    let extractor = FeatureExtractor::new(settings)?.with_channels(args.channels.pick());
    let (fit_examples, validation_examples) =
        dataset::split_validation(&data.train, args.validation_share, args.seed);
    let copies = match args.augment {
        Copies::Auto => augment::auto_copies(fit_examples.len()),
        Copies::Exactly(n) => n,
    };
    println!(
        "{}: {} classes ({}), {} clips for training ({} of them to pick the best epoch), {} held out",
        args.data.display(),
        data.classes.len(),
        data.classes.join(", "),
        data.train.len(),
        validation_examples.len(),
        data.test.len()
    );

    let progress = bar(data.train.len() + data.test.len(), "reading");
    let (clips, mut notes) = dataset::clips_of(&extractor, &fit_examples, || progress.inc(1))?;
    let (validation, validation_notes) =
        dataset::features_and_notes_of(&extractor, &validation_examples, || progress.inc(1))?;
    let (test, test_notes) =
        dataset::features_and_notes_of(&extractor, &data.test, || progress.inc(1))?;
    progress.finish_and_clear();
    notes.merge(validation_notes);
    notes.merge(test_notes);
    crate::channels::say_notes(&notes, settings.denoise);
    let notes_text = notes.lines(settings.denoise);
    let labelled: Vec<(tapmap_audio::Clip, usize)> = clips
        .into_iter()
        .zip(fit_examples.iter().map(|e| e.class))
        .collect();
    let train = dataset::features_of_clips(
        &extractor,
        &labelled,
        |i| fit_examples[i].path.clone(),
        || {},
    )?;
    let augment_settings = AudioAugment::default();
    let augmented = if copies == 0 {
        FeatureSet {
            features: Vec::new(),
            labels: Vec::new(),
        }
    } else {
        let progress = bar(labelled.len() * copies * 2, "augmenting");
        let copied = augment::augmented_clips(
            &labelled,
            copies,
            &augment_settings,
            &noise,
            args.seed,
            || progress.inc(1),
        );
        let set = dataset::features_of_clips(
            &extractor,
            &copied,
            |i| {
                let source = &fit_examples[i / copies].path;
                PathBuf::from(format!("{} (copy {})", source.display(), i % copies + 1))
            },
            || progress.inc(1),
        )?;
        progress.finish_and_clear();
        println!(
            "augmented: {} copies of each training clip ({} examples; noise: {})",
            copies,
            set.features.len(),
            if noise.is_recorded() {
                "recorded"
            } else {
                "synthesised robot noise"
            }
        );
        set
    };

    let default_rate = if init.is_some() {
        tapmap_train::FINE_TUNE_LEARNING_RATE
    } else {
        TrainParams::default().learning_rate
    };
    let params = TrainParams {
        epochs: args.epochs,
        batch_size: args.batch_size,
        learning_rate: args.learning_rate.unwrap_or(default_rate),
        seed: args.seed,
        spec_augment: if args.spec_augment {
            SpecAugment::default()
        } else {
            SpecAugment::OFF
        },
        balance: !args.no_balance,
    };
    let per_epoch = if params.balance {
        let mut counts = vec![0usize; data.classes.len()];
        for &label in train.labels.iter().chain(&augmented.labels) {
            counts[label] += 1;
        }
        counts.iter().max().copied().unwrap_or(0) * counts.iter().filter(|&&c| c > 0).count()
    } else {
        train.features.len() + augmented.features.len()
    };
    let batches = per_epoch.div_ceil(params.batch_size.max(1)) * params.epochs;
    let progress = bar(batches, "training");
    let name = args
        .data
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_else(|| args.data.display().to_string());
    let trained = tapmap_train::train(
        &data.classes,
        settings,
        TrainingSets {
            train: &train,
            augmented: &augmented,
            validation: &validation,
            test: &test,
        },
        init.as_ref().map(|(model, _)| model),
        &params,
        &name,
        || progress.inc(1),
        |report| {
            let percent =
                |a: Option<f64>| a.map_or("-".to_string(), |a| format!("{:.2} %", 100.0 * a));
            let line = format!(
                "epoch {:>3}/{}: loss {:.4}, validation {}{}, held-out {}",
                report.epoch,
                report.epochs,
                report.train_loss,
                percent(report.validation_accuracy),
                if report.best { " (best)" } else { "" },
                percent(report.test_accuracy)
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
    let t = &trained.info.training;
    println!(
        "wrote {} ({} bytes): epoch {} of {}, held-out accuracy {:.2} %",
        args.out.display(),
        trained.onnx.len(),
        t.best_epoch.unwrap_or(t.epochs),
        t.epochs,
        100.0 * t.test_accuracy
    );
    // The SVM baseline learns from every training clip the CNN had (validation ones too).
    let mut svm_train = train.clone();
    svm_train
        .features
        .extend(validation.features.iter().cloned());
    svm_train.labels.extend(validation.labels.iter().copied());
    let card = write_card(
        args,
        &data,
        &trained,
        &svm_train,
        &test,
        &notes_text,
        &augment_settings,
        &params,
    )?;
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
#[allow(clippy::too_many_arguments)]
fn write_card(
    args: &TrainArgs,
    data: &DataSet,
    trained: &tapmap_train::Trained,
    train: &FeatureSet,
    test: &FeatureSet,
    notes: &[String],
    augment_settings: &AudioAugment,
    params: &TrainParams,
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
        "\n## Training\n\n- {} epochs, batch {}, learning rate {} (cosine), seed {}\n- started from: {}\n- kept: epoch {}{}\n- augmentation: {}\n- classes balanced each epoch: {}\n- denoiser: {}\n- features: {} MFCC × {} frames of {} samples at {} Hz\n- trainer: {}\n",
        t.epochs,
        t.batch_size,
        t.learning_rate,
        t.seed,
        t.init.as_deref().unwrap_or("random weights"),
        t.best_epoch.unwrap_or(t.epochs),
        match t.validation_accuracy {
            Some(a) => format!(
                ", the best on {} validation clips ({:.1} %)",
                t.validation_clips.iter().sum::<usize>(),
                100.0 * a
            ),
            None => " (the last; no validation clips)".to_string(),
        },
        if t.augmented_clips == 0 {
            "none".to_string()
        } else {
            format!(
                "{} copies (gain ±{} dB, shift ±{} ms, speed ±{} %, noise in {} % of them at {}–{} dB SNR)",
                t.augmented_clips,
                augment_settings.gain_db,
                augment_settings.shift_s * 1000.0,
                augment_settings.speed * 100.0,
                augment_settings.noise_share * 100.0,
                augment_settings.snr_db.0,
                augment_settings.snr_db.1
            )
        } + &if params.spec_augment == SpecAugment::OFF {
            String::new()
        } else {
            let m = params.spec_augment;
            format!(
                "; SpecAugment: up to {} time masks of ≤ {} frames and {} frequency masks of ≤ {} coefficients",
                m.time_masks, m.max_frames, m.freq_masks, m.max_coefficients
            )
        },
        if params.balance { "yes" } else { "no" },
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
