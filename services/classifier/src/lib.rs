//! The classifier service: clean clips in (delivered by the denoiser on
//! `pipeline/classify/<tap_id>`), a [`MaterialObservation`] out, with every class probability,
//! the top label and the model id, delivered to the mapper until it is stored. The denoiser's
//! delivery is answered with the mapper's acknowledgement.

use std::path::PathBuf;

use tapmap_runtime::{
    run_stage, wall_clock_ns, CancellationToken, Inbox, RuntimeError, Session, Stage,
    StatusReporter, Work,
};
use tapmap_schemas::{CleanClip, Keys, Material, MaterialObservation, ServiceState};

use tapmap_model::{input::FeatureExtractor, Backend, CnnModel, ModelError};

/// The service's name: its liveliness token is `alive/classifier`.
pub const SERVICE: &str = tapmap_schemas::services::CLASSIFIER;

/// The model shipped in `models/`, built into the binary so the service runs from anywhere.
pub const DEFAULT_MODEL: &[u8] = include_bytes!("../../../models/tapmap-default.onnx");
pub const DEFAULT_MODEL_NAME: &str = "tapmap-default";

#[derive(Debug, thiserror::Error)]
pub enum ClassifierError {
    #[error(transparent)]
    Model(#[from] ModelError),
    #[error("{0}")]
    Classes(String),
    #[error(transparent)]
    Input(#[from] tapmap_model::input::InputError),
    #[error(transparent)]
    Runtime(#[from] RuntimeError),
    #[error("model loading task failed: {0}")]
    Join(#[from] tokio::task::JoinError),
}

#[derive(Debug, Clone, Default, clap::Args)]
pub struct ClassifierArgs {
    /// The ONNX model (from `tapmap train`); default: the shipped tapmap-default model.
    #[arg(long)]
    pub model: Option<PathBuf>,
    /// The built-in engine that runs the model: `native` (tapmap's own, for small CNNs such as
    /// the paper's; the fastest) or `tract` (a general ONNX engine, for graphs with operators
    /// the native one lacks; in builds with the `tract` feature).
    #[arg(long, env = "TAPMAP_ENGINE", value_enum, default_value_t = Engine::Native)]
    pub engine: Engine,
    /// Run the model on ONNX Runtime loaded from this shared library instead of a built-in
    /// engine (e.g. site-packages/onnxruntime/capi/libonnxruntime.so.1.*).
    #[arg(long, env = "TAPMAP_ONNXRUNTIME")]
    pub onnxruntime: Option<PathBuf>,
}

/// The built-in inference engines.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, clap::ValueEnum)]
pub enum Engine {
    #[default]
    Native,
    Tract,
}

impl ClassifierArgs {
    pub fn backend(&self) -> Backend {
        match (&self.onnxruntime, self.engine) {
            (Some(library), _) => Backend::OnnxRuntime {
                library: library.clone(),
            },
            (None, Engine::Native) => Backend::Native,
            (None, Engine::Tract) => Backend::Tract,
        }
    }

    /// Loads the chosen model (blocking: call off the async threads).
    pub fn load_model(&self) -> Result<CnnModel, ModelError> {
        let backend = self.backend();
        match &self.model {
            Some(path) => CnnModel::load(path, &backend),
            None => CnnModel::from_bytes(
                DEFAULT_MODEL,
                DEFAULT_MODEL_NAME,
                "models/tapmap-default.onnx (built in)",
                &backend,
            ),
        }
    }
}

/// The model's classes (from its metadata) as the classes of its observations, in its output
/// order: the paper's eight by their names, any other name as it is.
pub fn material_order(classes: &[String]) -> Result<Vec<Material>, String> {
    if classes.is_empty() || classes.len() > MaterialObservation::MAX_CLASSES {
        return Err(format!(
            "the model has {} classes; an observation carries 1 to {}",
            classes.len(),
            MaterialObservation::MAX_CLASSES
        ));
    }
    let mut materials = Vec::with_capacity(classes.len());
    for class in classes {
        let material = Material::named(class)
            .map_err(|err| format!("the model's class {class:?} cannot be used: {err}"))?;
        if materials.contains(&material) {
            return Err(format!("the model names class {class:?} twice"));
        }
        materials.push(material);
    }
    Ok(materials)
}

/// Turns the model's prediction into an observation of `clip`.
pub fn observe(
    model: &mut CnnModel,
    extractor: &FeatureExtractor,
    materials: &[Material],
    clip: &CleanClip,
) -> Result<MaterialObservation, String> {
    let rate = extractor.settings().mfcc.sample_rate_hz;
    if clip.sample_rate_hz != rate {
        return Err(format!(
            "clip at {} Hz, the model takes {rate} Hz",
            clip.sample_rate_hz
        ));
    }
    let features = extractor
        .from_samples(&clip.samples.to_f32())
        .map_err(|e| e.to_string())?;
    let prediction = model.predict(&features).map_err(|e| e.to_string())?;
    if prediction.probabilities.len() != materials.len() {
        return Err(format!(
            "the model gave {} probabilities for {} classes",
            prediction.probabilities.len(),
            materials.len()
        ));
    }
    let label = *materials
        .get(prediction.top)
        .ok_or_else(|| format!("the model's top class {} is out of range", prediction.top))?;
    Ok(MaterialObservation {
        stamp_ns: wall_clock_ns(),
        context: clip.context.clone(),
        classes: materials.to_vec(),
        probabilities: prediction.probabilities.clone(),
        label,
        model_id: model.model_id().to_string(),
    })
}

/// The classifier as a pipeline stage: a clean clip in, its observation out.
struct Classify {
    keys: Keys,
    model: CnnModel,
    extractor: FeatureExtractor,
    materials: Vec<Material>,
}

impl Stage for Classify {
    type In = CleanClip;
    type Out = MaterialObservation;
    const COUNTER: &'static str = "observations";

    async fn process(&mut self, clip: &CleanClip, _: &StatusReporter) -> Work<MaterialObservation> {
        match observe(&mut self.model, &self.extractor, &self.materials, clip) {
            Ok(observation) => {
                tracing::debug!(
                    "tap {}: {} ({:.2})",
                    observation.context.tap_id,
                    observation.label,
                    observation.probability(observation.label)
                );
                Work::PassOn {
                    key: self.keys.observation(&observation.context.tap_id),
                    next: observation,
                }
            }
            Err(reason) => {
                tracing::warn!("tap {}: cannot classify: {reason}", clip.context.tap_id);
                Work::Refuse(format!("cannot classify: {reason}"))
            }
        }
    }
}

pub async fn run(
    session: Session,
    keys: Keys,
    args: ClassifierArgs,
    shutdown: CancellationToken,
) -> Result<(), ClassifierError> {
    let loader = args.clone();
    let model = tokio::task::spawn_blocking(move || loader.load_model()).await??;
    let materials = material_order(model.classes()).map_err(ClassifierError::Classes)?;
    let extractor = FeatureExtractor::new(model.info().features)?;
    tracing::info!(
        "model {} on {} ({} classes)",
        model.model_id(),
        args.backend().name(),
        materials.len()
    );
    let inbox = Inbox::<CleanClip>::declare(&session, &keys.classify_all()).await?;
    let status = StatusReporter::start(&session, &keys, SERVICE).await?;
    status
        .set_state(ServiceState::Ready, format!("model {}", model.model_id()))
        .await;
    let mut stage = Classify {
        keys,
        model,
        extractor,
        materials,
    };
    run_stage(&session, inbox, &status, &mut stage, &shutdown).await?;
    Ok(())
}
