//! The denoiser service: raw clips in (delivered by the tap head on `pipeline/denoise/<tap_id>`),
//! the NLMS-cleaned front channel out, delivered to the mapper on `audio/clean/<tap_id>` (it
//! answers once the clip is stored), published there for recorders, and delivered to the
//! classifier on `pipeline/classify/<tap_id>`. The tap head's delivery
//! is answered with the mapper's acknowledgement, so nothing is lost while a later stage is
//! down: the tap head resends until the observation is stored.
//!
//! Each clip is filtered from zero weights, the way the classifier's training data was made
//! (`--carry-weights` keeps them from clip to clip instead).

use tapmap_runtime::{
    run_stage, typed, CancellationToken, Inbox, RuntimeError, Session, Stage, StatusReporter, Work,
};
use tapmap_schemas::{CleanClip, Keys, ObservationAck, RawClip, ServiceState};

use tapmap_audio::{Nlms, NlmsError, NlmsParams};

/// The service's name: its liveliness token is `alive/denoiser`.
pub const SERVICE: &str = tapmap_schemas::services::DENOISER;

#[derive(Debug, thiserror::Error)]
pub enum DenoiserError {
    #[error(transparent)]
    Nlms(#[from] NlmsError),
    #[error(transparent)]
    Runtime(#[from] RuntimeError),
}

#[derive(Debug, Clone, clap::Args)]
pub struct DenoiserArgs {
    /// FIR length of the noise-path model (taps).
    #[arg(long, default_value_t = NlmsParams::default().filter_len)]
    pub filter_len: usize,
    /// NLMS step size μ (0 < μ < 2; small for a steady noise path).
    #[arg(long, default_value_t = NlmsParams::default().step_size)]
    pub step_size: f32,
    /// Regularisation ε added to the reference power.
    #[arg(long, default_value_t = NlmsParams::default().regularisation)]
    pub regularisation: f32,
    /// Adaptation pauses while the front's short-term power exceeds this many times the rear's
    /// (a tap, not noise); 0 disables the guard.
    #[arg(long, default_value_t = NlmsParams::default().double_talk_ratio)]
    pub double_talk_ratio: f32,
    /// Keep the filter's weights from clip to clip (converged from the first sample on). Off by
    /// default: each clip starts from zero weights, as the classifier's training data did, so
    /// the features match what the model learnt.
    #[arg(long)]
    pub carry_weights: bool,
}

impl Default for DenoiserArgs {
    fn default() -> Self {
        let params = NlmsParams::default();
        Self {
            filter_len: params.filter_len,
            step_size: params.step_size,
            regularisation: params.regularisation,
            double_talk_ratio: params.double_talk_ratio,
            carry_weights: false,
        }
    }
}

impl DenoiserArgs {
    pub fn params(&self) -> NlmsParams {
        NlmsParams {
            filter_len: self.filter_len,
            step_size: self.step_size,
            regularisation: self.regularisation,
            double_talk_ratio: self.double_talk_ratio,
            ..NlmsParams::default()
        }
    }
}

/// The denoiser as a pipeline stage: a raw clip in, its clean front channel out.
/// How long the mapper has to store a clean clip before the tap is left to its sender's resend.
const CLIP_DELIVERY_TIMEOUT: std::time::Duration = std::time::Duration::from_secs(5);

struct Denoise {
    session: Session,
    keys: Keys,
    nlms: Nlms,
    carry_weights: bool,
}

impl Stage for Denoise {
    type In = RawClip;
    type Out = CleanClip;
    const COUNTER: &'static str = "clips";

    async fn process(&mut self, raw: &RawClip, _: &StatusReporter) -> Work<CleanClip> {
        if !self.carry_weights {
            self.nlms.reset();
        }
        let front = raw.front.to_f32();
        let rear = raw.rear.to_f32();
        let denoised = match self.nlms.process(&front, &rear) {
            Ok(denoised) => denoised,
            Err(err) => {
                tracing::warn!("tap {}: cannot denoise: {err}", raw.context.tap_id);
                // NaN in a clip could have reached the weights' update: start the filter afresh.
                self.nlms.reset();
                return Work::Refuse(format!("cannot denoise: {err}"));
            }
        };
        let clean = CleanClip {
            stamp_ns: raw.stamp_ns,
            context: raw.context.clone(),
            sample_rate_hz: raw.sample_rate_hz,
            samples: tapmap_schemas::Samples::from_f32(&denoised.samples),
            noise_reduction_db: denoised.noise_reduction_db,
        };
        tracing::debug!(
            "tap {}: noise reduced by {:.1} dB ({} double-talk samples)",
            clean.context.tap_id,
            denoised.noise_reduction_db,
            denoised.double_talk_samples
        );
        let tap_id = &clean.context.tap_id;
        // The mapper keeps every tap's clean audio: the clip is delivered to it (a query that it
        // answers once the clip is stored) before the tap goes on, so a mapper that is down or
        // restarting cannot miss it. No answer: the tap waits for the sender's resend.
        let key = self.keys.audio_clean(tap_id);
        match typed::query::<CleanClip, ObservationAck>(
            &self.session,
            &key,
            Some(&clean),
            CLIP_DELIVERY_TIMEOUT,
        )
        .await
        {
            Ok(_) => {}
            Err(RuntimeError::Refused { reason, .. }) => {
                // The observation matters more than its audio: it goes on without it.
                tracing::warn!("clean clip {tap_id} refused by the mapper: {reason}");
            }
            Err(err) => {
                tracing::info!("clean clip {tap_id} not stored yet ({err}); waiting for a resend");
                return Work::Unanswered;
            }
        }
        // And published, for recorders and replicas.
        if let Err(err) = typed::put(&self.session, &key, &clean).await {
            tracing::warn!("clean clip {tap_id} not published: {err}");
        }
        Work::PassOn {
            key: self.keys.classify(tap_id),
            next: clean,
        }
    }

    async fn stored(&mut self, clean: &CleanClip, status: &StatusReporter) {
        let detail = format!(
            "last clip: noise reduced by {:.1} dB",
            clean.noise_reduction_db
        );
        status.set_state(ServiceState::Ready, detail).await;
    }
}

pub async fn run(
    session: Session,
    keys: Keys,
    args: DenoiserArgs,
    shutdown: CancellationToken,
) -> Result<(), DenoiserError> {
    let nlms = Nlms::new(args.params())?;
    let inbox = Inbox::<RawClip>::declare(&session, &keys.denoise_all()).await?;
    let status = StatusReporter::start(&session, &keys, SERVICE).await?;
    status.publish().await;
    let mut stage = Denoise {
        session: session.clone(),
        keys,
        nlms,
        carry_weights: args.carry_weights,
    };
    run_stage(&session, inbox, &status, &mut stage, &shutdown).await?;
    Ok(())
}
