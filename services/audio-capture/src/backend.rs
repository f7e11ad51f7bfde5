//! Where the tap head's sound comes from. Every backend fires its solenoid (if it has one) and
//! returns both microphones from the start of the clip window, at its own rate; the service
//! resamples, cuts and checks the clip ([`crate::clip`]).

use std::path::{Path, PathBuf};

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use tapmap_audio::{
    read_tap_recording, synthesise, ChannelPick, Clip, SynthParams, TapScene, WavError,
};
use tapmap_schemas::{Material, TapContact, TapRequest};

#[derive(Debug, thiserror::Error)]
pub enum CaptureError {
    #[error(transparent)]
    Wav(#[from] WavError),
    #[error("replay folder {folder}: {reason}")]
    Replay { folder: PathBuf, reason: String },
    #[error("audio device: {0}")]
    Device(String),
    #[error("solenoid: {0}")]
    Solenoid(String),
    #[error("{0}")]
    Clip(String),
}

/// Both microphones from the start of the clip window.
#[derive(Debug, Clone, PartialEq)]
pub struct Capture {
    pub sample_rate_hz: u32,
    pub front: Vec<f32>,
    pub rear: Vec<f32>,
    /// The material the tap really hit, where the backend knows it (simulation, labelled replay).
    pub ground_truth: Option<Material>,
}

/// One tap head: fires and records.
pub trait TapHead: Send {
    fn name(&self) -> &'static str;
    fn tap(&mut self, request: &TapRequest) -> Result<Capture, CaptureError>;

    /// True for a head whose sound depends on what the simulator says the tip met: the service
    /// asks the sim (`sim/contact`) before each tap and hands the answer to [`TapHead::met`].
    fn needs_contact(&self) -> bool {
        false
    }

    /// What the simulator says the next tap meets (only called when `needs_contact`).
    fn met(&mut self, _contact: &TapContact) {}
}

/// The simulated tap head: the synthesised sound of what the simulator says the tip met (its
/// material, the object's size, where on it), with the configured robot noise. A request that
/// names its `ground_truth` itself (a test, a script) is played as that material, with the
/// object's size and the tap's place drawn from the tap id and the seed; none and no contact is
/// an empty tap. A resent request sounds the same.
pub struct SimulatedHead {
    params: SynthParams,
    seed: u64,
    contact: Option<TapContact>,
}

impl SimulatedHead {
    pub fn new(params: SynthParams, seed: u64) -> Self {
        Self {
            params,
            seed,
            contact: None,
        }
    }
}

/// FNV-1a of a tap id (stable across runs and platforms).
fn tap_hash(tap_id: &str) -> u64 {
    tap_id.bytes().fold(0xcbf2_9ce4_8422_2325, |hash, byte| {
        (hash ^ byte as u64).wrapping_mul(0x100_0000_01b3)
    })
}

impl TapHead for SimulatedHead {
    fn name(&self) -> &'static str {
        "simulated"
    }

    fn needs_contact(&self) -> bool {
        true
    }

    fn met(&mut self, contact: &TapContact) {
        self.contact = Some(contact.clone());
    }

    fn tap(&mut self, request: &TapRequest) -> Result<Capture, CaptureError> {
        let mut rng =
            ChaCha8Rng::seed_from_u64(self.seed ^ tap_hash(request.context.tap_id.as_str()));
        let (size, position) = (rng.gen_range(0.7..1.4), rng.gen_range(0.05..0.95));
        let contact = self
            .contact
            .take()
            .filter(|c| c.tap_id == request.context.tap_id);
        let scene = match (request.context.ground_truth, contact) {
            (Some(material), _) => TapScene {
                material,
                size,
                position,
            },
            (None, Some(contact)) => match contact.hit {
                Some(hit) => TapScene {
                    material: hit.material,
                    size: hit.size.clamp(0.3, 3.0),
                    position: hit.position.clamp(0.02, 0.98),
                },
                None => TapScene {
                    material: Material::Empty,
                    size,
                    position,
                },
            },
            (None, None) => TapScene {
                material: Material::Empty,
                size,
                position,
            },
        };
        let material = scene.material;
        let recording = synthesise(scene, self.params, rng.gen());
        let mut channels = recording.clip.channels.into_iter();
        let (Some(front), Some(rear)) = (channels.next(), channels.next()) else {
            return Err(CaptureError::Clip(
                "the synthesiser gave no stereo clip".into(),
            ));
        };
        Ok(Capture {
            sample_rate_hz: recording.clip.sample_rate_hz,
            front,
            rear,
            ground_truth: Some(material),
        })
    }
}

/// Replays stereo WAV files (front, rear) from a folder, at any rate. With class folders
/// (`DIR/<material>/*.wav`, as `tapmap synth` writes) a request whose ground truth is known
/// gets a file of that material; otherwise the files are played in name order, round and round.
pub struct ReplayHead {
    folder: PathBuf,
    all: Vec<(PathBuf, Option<Material>)>,
    next: usize,
    next_of: std::collections::HashMap<Material, usize>,
}

impl ReplayHead {
    /// Lists the folder's files now, so a wrong folder is reported at start, not at the first
    /// tap. Each file is read (and checked) when it is played.
    pub fn open(folder: &Path) -> Result<Self, CaptureError> {
        let replay_error = |reason: String| CaptureError::Replay {
            folder: folder.to_owned(),
            reason,
        };
        let mut all = Vec::new();
        let entries = std::fs::read_dir(folder).map_err(|e| replay_error(e.to_string()))?;
        let mut paths: Vec<PathBuf> = entries.filter_map(Result::ok).map(|e| e.path()).collect();
        paths.sort();
        for path in paths {
            if path.is_dir() {
                let material = path
                    .file_name()
                    .and_then(|n| n.to_str())
                    .and_then(Material::paper_class);
                let mut files = wav_files(&path).map_err(|e| replay_error(e.to_string()))?;
                files.sort();
                all.extend(files.into_iter().map(|f| (f, material)));
            } else if is_wav(&path) {
                all.push((path, None));
            }
        }
        if all.is_empty() {
            return Err(replay_error(
                "holds no .wav files (nor class folders of them)".into(),
            ));
        }
        Ok(Self {
            folder: folder.to_owned(),
            all,
            next: 0,
            next_of: std::collections::HashMap::new(),
        })
    }

    fn pick(&mut self, wanted: Option<Material>) -> (PathBuf, Option<Material>) {
        if let Some(material) = wanted {
            let of_material: Vec<&(PathBuf, Option<Material>)> = self
                .all
                .iter()
                .filter(|(_, m)| *m == Some(material))
                .collect();
            if !of_material.is_empty() {
                let next = self.next_of.entry(material).or_insert(0);
                let index = *next % of_material.len();
                *next += 1;
                return of_material[index].clone();
            }
        }
        let picked = self.all[self.next % self.all.len()].clone();
        self.next += 1;
        picked
    }
}

fn is_wav(path: &Path) -> bool {
    tapmap_audio::recording::is_audio_file(path)
}

fn wav_files(dir: &Path) -> std::io::Result<Vec<PathBuf>> {
    Ok(std::fs::read_dir(dir)?
        .filter_map(Result::ok)
        .map(|e| e.path())
        .filter(|p| is_wav(p))
        .collect())
}

impl TapHead for ReplayHead {
    fn name(&self) -> &'static str {
        "wav-replay"
    }

    fn tap(&mut self, request: &TapRequest) -> Result<Capture, CaptureError> {
        let (path, material) = self.pick(request.context.ground_truth);
        // Read and fitted to one tap as every command reads files (any format and rate).
        let clip: Clip = read_tap_recording(&path, ChannelPick::default())?.clip;
        if clip.channels.len() != 2 {
            // The tap head delivers both microphones; a mono file has no rear.
            return Err(WavError::WrongChannels {
                path,
                found: clip.channels.len(),
                expected: 2,
            }
            .into());
        }
        tracing::debug!(
            "tap {}: replaying {} from {}",
            request.context.tap_id,
            path.display(),
            self.folder.display()
        );
        let mut channels = clip.channels.into_iter();
        let (Some(front), Some(rear)) = (channels.next(), channels.next()) else {
            return Err(CaptureError::Clip(format!(
                "{}: not stereo",
                path.display()
            )));
        };
        Ok(Capture {
            sample_rate_hz: clip.sample_rate_hz,
            front,
            rear,
            ground_truth: material,
        })
    }
}
