//! A folder of labelled recordings: `DIR/<class>/*.wav`, any class names (the class list is the
//! sorted folder names), split 70:30 per class by seed; or `DIR/train/<class>/` and
//! `DIR/test/<class>/` when both are present.

use std::path::{Path, PathBuf};

use rand::{seq::SliceRandom, SeedableRng};
use rand_chacha::ChaCha8Rng;
use tapmap_audio::Clip;
use tapmap_model::{
    input::{FeatureExtractor, ReadingNotes},
    Features,
};

use crate::TrainError;

/// Share of each class that goes to training when the folder is split by seed.
pub const TRAIN_SHARE: f64 = 0.7;

/// One labelled recording.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Example {
    pub path: PathBuf,
    /// Index into the data set's class list.
    pub class: usize,
}

/// The recordings of a data set, split into training and test examples.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct DataSet {
    pub root: PathBuf,
    pub classes: Vec<String>,
    pub train: Vec<Example>,
    pub test: Vec<Example>,
}

/// Features of a list of examples, in the same order.
#[derive(Debug, Clone)]
pub struct FeatureSet {
    pub features: Vec<Features>,
    pub labels: Vec<usize>,
}

impl DataSet {
    /// Reads `root`'s layout. With `train/` and `test/` folders the split is theirs (and both
    /// must hold the same classes); otherwise each class is shuffled by `seed` and split 70:30.
    pub fn open(root: &Path, seed: u64) -> Result<Self, TrainError> {
        let train_dir = root.join("train");
        let test_dir = root.join("test");
        if train_dir.is_dir() && test_dir.is_dir() {
            let (classes, train) = scan(&train_dir)?;
            let (test_classes, test) = scan(&test_dir)?;
            if classes != test_classes {
                return Err(TrainError::Data(format!(
                    "{}: train/ has classes {classes:?} but test/ has {test_classes:?}",
                    root.display()
                )));
            }
            return Ok(Self {
                root: root.to_owned(),
                classes,
                train,
                test,
            });
        }
        let (classes, examples) = scan(root)?;
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let mut train = Vec::new();
        let mut test = Vec::new();
        for class in 0..classes.len() {
            let mut of_class: Vec<Example> = examples
                .iter()
                .filter(|e| e.class == class)
                .cloned()
                .collect();
            of_class.shuffle(&mut rng);
            let n_train = ((of_class.len() as f64 * TRAIN_SHARE).round() as usize)
                .clamp(1, of_class.len().saturating_sub(1).max(1));
            let rest = of_class.split_off(n_train.min(of_class.len()));
            train.extend(of_class);
            test.extend(rest);
        }
        Ok(Self {
            root: root.to_owned(),
            classes,
            train,
            test,
        })
    }

    /// Reads every recording of `root` as test data (for `tapmap eval`): `root/test/` when the
    /// folder has a train/test layout, else every file.
    pub fn open_for_eval(root: &Path) -> Result<(Vec<String>, Vec<Example>), TrainError> {
        let test_dir = root.join("test");
        if root.join("train").is_dir() && test_dir.is_dir() {
            return scan(&test_dir);
        }
        scan(root)
    }

    /// Clips per class of a split.
    pub fn counts(&self, examples: &[Example]) -> Vec<usize> {
        let mut counts = vec![0; self.classes.len()];
        for example in examples {
            counts[example.class] += 1;
        }
        counts
    }
}

/// The class folders of `dir` (sorted by name) and their `.wav` files (sorted by name).
fn scan(dir: &Path) -> Result<(Vec<String>, Vec<Example>), TrainError> {
    let read_dir = |dir: &Path| {
        std::fs::read_dir(dir).map_err(|e| TrainError::Data(format!("{}: {e}", dir.display())))
    };
    let mut class_dirs: Vec<(String, PathBuf)> = Vec::new();
    for entry in read_dir(dir)? {
        let entry = entry.map_err(|e| TrainError::Data(format!("{}: {e}", dir.display())))?;
        let path = entry.path();
        if path.is_dir() {
            let name = entry.file_name().to_string_lossy().into_owned();
            if !name.starts_with('.') {
                class_dirs.push((name, path));
            }
        }
    }
    class_dirs.sort();
    if class_dirs.len() < 2 {
        return Err(TrainError::Data(format!(
            "{}: found {} class folder(s); a data set is DIR/<class>/*.wav with at least two classes",
            dir.display(),
            class_dirs.len()
        )));
    }
    let mut classes = Vec::new();
    let mut examples = Vec::new();
    for (class, (name, path)) in class_dirs.into_iter().enumerate() {
        let mut files: Vec<PathBuf> = read_dir(&path)?
            .filter_map(Result::ok)
            .map(|entry| entry.path())
            .filter(|p| tapmap_audio::recording::is_audio_file(p))
            .collect();
        files.sort();
        if files.is_empty() {
            return Err(TrainError::Data(format!(
                "{}: class folder holds no recordings (.wav, .flac, .ogg)",
                path.display()
            )));
        }
        examples.extend(files.into_iter().map(|path| Example { path, class }));
        classes.push(name);
    }
    Ok((classes, examples))
}

/// Computes the features of `examples`; `progress` is called after each one. The first file
/// that cannot be used stops the whole run with its path in the error: a data set with a
/// silently skipped file would be a different data set.
pub fn features_of(
    extractor: &FeatureExtractor,
    examples: &[Example],
    progress: impl FnMut(),
) -> Result<FeatureSet, TrainError> {
    features_and_notes_of(extractor, examples, progress).map(|(set, _)| set)
}

/// As [`features_of`], with what reading the files did to them (resampled, padded, cut, mono).
pub fn features_and_notes_of(
    extractor: &FeatureExtractor,
    examples: &[Example],
    progress: impl FnMut(),
) -> Result<(FeatureSet, ReadingNotes), TrainError> {
    let results = parallel_map(
        examples,
        |_, example| extractor.from_file(&example.path).map_err(TrainError::from),
        progress,
    );
    let mut features = Vec::with_capacity(examples.len());
    let mut notes = ReadingNotes::default();
    for (result, example) in results.into_iter().zip(examples) {
        let (one, fitting) = result?;
        notes.add(&example.path, &fitting);
        features.push(one);
    }
    let labels = examples.iter().map(|example| example.class).collect();
    Ok((FeatureSet { features, labels }, notes))
}

/// The recordings of `examples`, read and fitted to one tap clip each (what augmentation
/// starts from), with what reading them did.
pub fn clips_of(
    extractor: &FeatureExtractor,
    examples: &[Example],
    progress: impl FnMut(),
) -> Result<(Vec<Clip>, ReadingNotes), TrainError> {
    let results = parallel_map(
        examples,
        |_, example| extractor.read(&example.path).map_err(TrainError::from),
        progress,
    );
    let mut clips = Vec::with_capacity(examples.len());
    let mut notes = ReadingNotes::default();
    for (result, example) in results.into_iter().zip(examples) {
        let recording = result?;
        notes.add(&example.path, &recording.fitting);
        clips.push(recording.clip);
    }
    Ok((clips, notes))
}

/// The features of fitted clips; `names` (one per clip) name them in errors.
pub fn features_of_clips(
    extractor: &FeatureExtractor,
    clips: &[(Clip, usize)],
    names: impl Fn(usize) -> PathBuf + Sync,
    progress: impl FnMut(),
) -> Result<FeatureSet, TrainError> {
    let results = parallel_map(
        clips,
        |i, (clip, _)| {
            extractor
                .from_clip(&names(i), clip)
                .map_err(TrainError::from)
        },
        progress,
    );
    let features = results.into_iter().collect::<Result<Vec<_>, _>>()?;
    let labels = clips.iter().map(|(_, label)| *label).collect();
    Ok(FeatureSet { features, labels })
}

/// Splits `examples` into training and validation examples: `share` of each class (rounded)
/// by `seed`, but never a class's last two, so a class of two clips trains on both.
pub fn split_validation(
    examples: &[Example],
    share: f64,
    seed: u64,
) -> (Vec<Example>, Vec<Example>) {
    let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0x7661_6c69);
    let classes = examples.iter().map(|e| e.class).max().map_or(0, |c| c + 1);
    let mut train = Vec::new();
    let mut validation = Vec::new();
    for class in 0..classes {
        let mut of_class: Vec<Example> = examples
            .iter()
            .filter(|e| e.class == class)
            .cloned()
            .collect();
        let wanted = (of_class.len() as f64 * share.clamp(0.0, 1.0)).round() as usize;
        let n_validation = if of_class.len() >= 3 {
            wanted.min(of_class.len() - 2)
        } else {
            0
        };
        of_class.shuffle(&mut rng);
        validation.extend(of_class.drain(..n_validation));
        train.extend(of_class);
    }
    (train, validation)
}

/// `f` over every item on every core, results in the items' order; `progress` is called as
/// each one finishes.
pub fn parallel_map<T: Sync, R: Send>(
    items: &[T],
    f: impl Fn(usize, &T) -> R + Sync,
    mut progress: impl FnMut(),
) -> Vec<R> {
    let workers = std::thread::available_parallelism()
        .map_or(1, |n| n.get())
        .min(items.len().max(1));
    let mut results: Vec<Option<R>> = (0..items.len()).map(|_| None).collect();
    std::thread::scope(|scope| {
        let (sender, receiver) = std::sync::mpsc::channel();
        for worker in 0..workers {
            let sender = sender.clone();
            let f = &f;
            scope.spawn(move || {
                for (index, item) in items.iter().enumerate().skip(worker).step_by(workers) {
                    if sender.send((index, f(index, item))).is_err() {
                        return;
                    }
                }
            });
        }
        drop(sender);
        for (index, result) in receiver {
            results[index] = Some(result);
            progress();
        }
    });
    results
        .into_iter()
        .map(|r| r.expect("every item is mapped by one worker"))
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn validation_takes_its_share_of_each_class_but_never_a_class_s_last_two() {
        let examples: Vec<Example> = [(0, 10), (1, 3), (2, 2), (3, 1)]
            .iter()
            .flat_map(|&(class, n)| {
                (0..n).map(move |i| Example {
                    path: format!("{class}/{i}.wav").into(),
                    class,
                })
            })
            .collect();
        let (train, validation) = split_validation(&examples, 0.2, 1);
        let count = |set: &[Example], class| set.iter().filter(|e| e.class == class).count();
        assert_eq!(
            [0, 1, 2, 3].map(|c| count(&validation, c)),
            [2, 1, 0, 0],
            "{validation:?}"
        );
        assert_eq!(train.len() + validation.len(), examples.len());
        assert_eq!(split_validation(&examples, 0.2, 1), (train, validation));
        let (all, none) = split_validation(&examples, 0.0, 1);
        assert_eq!((all.len(), none.len()), (examples.len(), 0));
    }
}
