//! The CNN run from its ONNX file on one of three engines:
//!
//! * [`Backend::Native`] (the default): tapmap's own engine ([`crate::native`]), written for
//!   small feed-forward CNNs such as the paper's; a fraction of a millisecond per tap.
//! * [`Backend::Tract`]: `ort-tract`, a pure-Rust general ONNX engine behind ort's API, for
//!   graphs with operators the native engine does not have (the `tract` feature).
//! * [`Backend::OnnxRuntime`]: Microsoft's ONNX Runtime, loaded at run time from a shared
//!   library, e.g. the `libonnxruntime.so.*` that the PyPI `onnxruntime` wheel ships under
//!   `site-packages/onnxruntime/capi/`.
//!
//! Nothing is downloaded or installed for the first two. Tract and ONNX Runtime go through the
//! same `ort::Session` code: the backend only decides which `OrtApi` table ort calls into
//! (one per process).

use std::{
    path::{Path, PathBuf},
    sync::{Mutex, OnceLock},
};

use ort::{session::Session, value::TensorRef};

use crate::{
    metadata::{model_id, read_metadata, ModelError, ModelInfo},
    native::Network,
    Features,
};

/// Which engine runs the ONNX graph.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Backend {
    Native,
    Tract,
    OnnxRuntime { library: PathBuf },
}

impl Backend {
    /// `TAPMAP_ONNXRUNTIME=/path/to/libonnxruntime.so.X` selects ONNX Runtime,
    /// `TAPMAP_ENGINE=tract` tract; otherwise the native engine.
    pub fn from_env() -> Self {
        match std::env::var_os("TAPMAP_ONNXRUNTIME") {
            Some(path) if !path.is_empty() => Self::OnnxRuntime {
                library: PathBuf::from(path),
            },
            _ if std::env::var("TAPMAP_ENGINE").is_ok_and(|e| e == "tract") => Self::Tract,
            _ => Self::Native,
        }
    }

    pub fn name(&self) -> &'static str {
        match self {
            Self::Native => "native",
            Self::Tract => "tract",
            Self::OnnxRuntime { .. } => "onnxruntime",
        }
    }
}

struct Engine {
    backend: Backend,
    environment: ort::environment::Environment,
}

static ENGINE: OnceLock<Result<Engine, String>> = OnceLock::new();
/// Serialises the first initialisation (ort's API table and environment are process-wide).
static INIT: Mutex<()> = Mutex::new(());

fn engine(backend: &Backend) -> Result<&'static Engine, ModelError> {
    let _guard = INIT.lock().unwrap_or_else(|poisoned| poisoned.into_inner());
    let engine = ENGINE.get_or_init(|| start_engine(backend));
    let engine = engine
        .as_ref()
        .map_err(|e| ModelError::Backend(e.clone()))?;
    if engine.backend != *backend {
        return Err(ModelError::Backend(format!(
            "this process already runs models on {}; one backend per process",
            engine.backend.name()
        )));
    }
    Ok(engine)
}

fn start_engine(backend: &Backend) -> Result<Engine, String> {
    let api = match backend {
        Backend::Native => return Err("the native engine does not run through ort".into()),
        #[cfg(feature = "tract")]
        Backend::Tract => ort_tract::api(),
        #[cfg(not(feature = "tract"))]
        Backend::Tract => {
            return Err(
                "this build has no tract engine: it needs the `tract` feature \
                 (cargo run --release --features tract -- …); the native engine and ONNX \
                 Runtime (--onnxruntime) need none"
                    .into(),
            )
        }
        Backend::OnnxRuntime { library } => onnxruntime_api(library)?,
    };
    if !ort::set_api(api) {
        return Err("ort's API table was set elsewhere in this process".into());
    }
    let environment = ort::init()
        .with_name("tapmap")
        .build()
        .map_err(|e| format!("cannot start {}: {e}", backend.name()))?;
    Ok(Engine {
        backend: backend.clone(),
        environment,
    })
}

/// Loads ONNX Runtime's shared library and takes its C API table.
fn onnxruntime_api(library: &Path) -> Result<ort::sys::OrtApi, String> {
    // SAFETY: loading a shared library runs its initialisers; the user named this one as ONNX
    // Runtime. It stays loaded for the life of the process (ort keeps calling into it).
    let library_handle = unsafe { libloading::Library::new(library) }.map_err(|e| {
        format!(
            "cannot load ONNX Runtime from {}: {e} (pip install onnxruntime; the library is \
             site-packages/onnxruntime/capi/libonnxruntime.so.*)",
            library.display()
        )
    })?;
    let library_handle: &'static libloading::Library = Box::leak(Box::new(library_handle));
    type GetApiBase = unsafe extern "C" fn() -> *const ort::sys::OrtApiBase;
    // SAFETY: `OrtGetApiBase` has this signature in every ONNX Runtime release.
    let get_api_base: libloading::Symbol<GetApiBase> =
        unsafe { library_handle.get(b"OrtGetApiBase") }
            .map_err(|e| format!("{} is not ONNX Runtime: {e}", library.display()))?;
    // SAFETY: the base and the API table are static data of the loaded library.
    unsafe {
        let base = get_api_base();
        if base.is_null() {
            return Err(format!(
                "{}: OrtGetApiBase returned null",
                library.display()
            ));
        }
        let api = ((*base).GetApi)(ort::sys::ORT_API_VERSION);
        if api.is_null() {
            return Err(format!(
                "{} does not offer ONNX Runtime API version {} (too old?)",
                library.display(),
                ort::sys::ORT_API_VERSION
            ));
        }
        Ok((*api).clone())
    }
}

/// One class's probability and the top label of one clip.
#[derive(Debug, Clone, PartialEq)]
pub struct Prediction {
    /// One probability per class, in the model's class order.
    pub probabilities: Vec<f32>,
    /// Index of the most probable class.
    pub top: usize,
}

/// A trained tapmap CNN, ready to classify feature matrices.
pub struct CnnModel {
    info: ModelInfo,
    model_id: String,
    runner: Runner,
    shape: [usize; 4],
}

enum Runner {
    Native(Network),
    Ort(Box<Session>),
}

impl std::fmt::Debug for CnnModel {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("CnnModel")
            .field("model_id", &self.model_id)
            .field("classes", &self.info.classes)
            .field(
                "engine",
                &match self.runner {
                    Runner::Native(_) => "native",
                    Runner::Ort(_) => "ort",
                },
            )
            .finish_non_exhaustive()
    }
}

impl CnnModel {
    pub fn load(path: &Path, backend: &Backend) -> Result<Self, ModelError> {
        let bytes = std::fs::read(path).map_err(|source| ModelError::Read {
            path: path.display().to_string(),
            source,
        })?;
        let stem = path
            .file_stem()
            .map(|s| s.to_string_lossy().into_owned())
            .unwrap_or_else(|| "model".into());
        Self::from_bytes(&bytes, &stem, &path.display().to_string(), backend)
    }

    /// `name` is the stem of the model's id; `path` only names the model in errors.
    pub fn from_bytes(
        bytes: &[u8],
        name: &str,
        path: &str,
        backend: &Backend,
    ) -> Result<Self, ModelError> {
        let info = read_metadata(bytes, path)?;
        let unsupported = |reason: String| ModelError::Unsupported {
            path: path.to_string(),
            reason,
        };
        let features = info.features;
        let shape = [1, 1, features.mfcc.n_mfcc, features.frames];
        let runner = match backend {
            Backend::Native => Runner::Native(Network::from_onnx(bytes, &shape).map_err(|e| {
                unsupported(format!(
                    "the native engine cannot run it: {e} (`--engine tract` in a build with \
                     the `tract` feature, or `--onnxruntime`, runs any ONNX graph)"
                ))
            })?),
            Backend::Tract | Backend::OnnxRuntime { .. } => {
                Runner::Ort(Box::new(ort_session(bytes, backend).map_err(unsupported)?))
            }
        };
        if let Runner::Native(network) = &runner {
            if network.output_shape().iter().product::<usize>() != info.classes.len() {
                return Err(unsupported(format!(
                    "it outputs {:?} for {} classes",
                    network.output_shape(),
                    info.classes.len()
                )));
            }
        }
        Ok(Self {
            model_id: model_id(name, bytes),
            shape,
            info,
            runner,
        })
    }

    pub fn info(&self) -> &ModelInfo {
        &self.info
    }

    pub fn classes(&self) -> &[String] {
        &self.info.classes
    }

    pub fn model_id(&self) -> &str {
        &self.model_id
    }

    /// The class probabilities of one clip's features (softmax of the model's logits).
    pub fn predict(&mut self, features: &Features) -> Result<Prediction, ModelError> {
        let expected = self.info.features;
        if features.n_mfcc != expected.mfcc.n_mfcc || features.frames != expected.frames {
            return Err(self.inference_error(format!(
                "features are {} × {}, the model takes {} × {}",
                features.n_mfcc, features.frames, expected.mfcc.n_mfcc, expected.frames
            )));
        }
        let logits = match &mut self.runner {
            Runner::Native(network) => {
                network
                    .run(&features.values)
                    .map_err(|reason| ModelError::Inference {
                        model_id: self.model_id.clone(),
                        reason,
                    })?
            }
            Runner::Ort(session) => {
                ort_run(session, &self.shape, &features.values).map_err(|reason| {
                    ModelError::Inference {
                        model_id: self.model_id.clone(),
                        reason,
                    }
                })?
            }
        };
        if logits.len() != self.info.classes.len() {
            let reason = format!(
                "{} outputs for {} classes",
                logits.len(),
                self.info.classes.len()
            );
            return Err(ModelError::Inference {
                model_id: self.model_id.clone(),
                reason,
            });
        }
        let probabilities = softmax(&logits);
        let top = argmax(&probabilities);
        Ok(Prediction { probabilities, top })
    }

    fn inference_error(&self, reason: String) -> ModelError {
        ModelError::Inference {
            model_id: self.model_id.clone(),
            reason,
        }
    }
}

/// A session of ort's, on tract or ONNX Runtime.
pub(crate) fn ort_session(bytes: &[u8], backend: &Backend) -> Result<Session, String> {
    let engine = engine(backend).map_err(|e| e.to_string())?;
    let mut builder = Session::builder(&engine.environment)
        .map_err(|e| e.to_string())?
        .with_intra_threads(1)
        .map_err(|e| e.to_string())?;
    let session = builder
        .commit_from_memory(bytes)
        .map_err(|e| format!("{} cannot load it: {e}", backend.name()))?;
    if session.inputs().len() != 1 || session.outputs().len() != 1 {
        return Err(format!(
            "{} inputs and {} outputs; a tapmap model has one of each",
            session.inputs().len(),
            session.outputs().len()
        ));
    }
    Ok(session)
}

pub(crate) fn ort_run(
    session: &mut Session,
    shape: &[usize],
    values: &[f32],
) -> Result<Vec<f32>, String> {
    let input = TensorRef::from_array_view((shape.to_vec(), values)).map_err(|e| e.to_string())?;
    let outputs = session
        .run(ort::inputs![input])
        .map_err(|e| e.to_string())?;
    let (_, logits) = outputs[0]
        .try_extract_tensor::<f32>()
        .map_err(|e| e.to_string())?;
    Ok(logits.to_vec())
}

/// Numerically stable softmax (the model exports logits; see the training crate).
pub fn softmax(logits: &[f32]) -> Vec<f32> {
    let max = logits.iter().copied().fold(f32::NEG_INFINITY, f32::max);
    let exps: Vec<f32> = logits.iter().map(|l| (l - max).exp()).collect();
    let sum: f32 = exps.iter().sum();
    exps.into_iter().map(|e| e / sum).collect()
}

/// Index of the largest value (the first on ties).
pub fn argmax(values: &[f32]) -> usize {
    values
        .iter()
        .enumerate()
        .fold((0, f32::NEG_INFINITY), |best, (i, &v)| {
            if v > best.1 {
                (i, v)
            } else {
                best
            }
        })
        .0
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn softmax_is_stable_and_sums_to_one() {
        let p = softmax(&[1000.0, 1001.0, 999.0]);
        assert!((p.iter().sum::<f32>() - 1.0).abs() < 1e-6);
        assert_eq!(argmax(&p), 1);
        assert!(p.iter().all(|v| v.is_finite()));
    }
}
