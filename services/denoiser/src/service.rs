//! The denoiser service: raw clips in (delivered by the tap head on `pipeline/denoise/<tap_id>`),
//! the NLMS-cleaned front channel out, published on `audio/clean/<tap_id>` (the mapper stores
//! it) and delivered to the classifier on `pipeline/classify/<tap_id>`. The tap head's delivery
//! is answered with the mapper's acknowledgement, so nothing is lost while a later stage is
//! down: the tap head resends until the observation is stored.
//!
//! Each clip is filtered from zero weights, the way the classifier's training data was made
//! (`--carry-weights` keeps them from clip to clip instead).

use tapmap_runtime::{
    typed, CancellationToken, Inbox, PassedOn, RuntimeError, Session, StatusReporter,
};
use tapmap_schemas::{CleanClip, Keys, RawClip, ServiceState};

use crate::{Nlms, NlmsError, NlmsParams};

/// The service's name: its liveliness token is `alive/denoiser`.
pub const SERVICE: &str = "denoiser";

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

pub async fn run(
    session: Session,
    keys: Keys,
    args: DenoiserArgs,
    shutdown: CancellationToken,
) -> Result<(), DenoiserError> {
    let mut nlms = Nlms::new(args.params())?;
    let mut inbox = Inbox::<RawClip>::declare(&session, &keys.denoise_all()).await?;
    let status = StatusReporter::start(&session, &keys, SERVICE).await?;
    let mut clips = 0u64;
    status.publish().await;
    loop {
        let delivery = tokio::select! {
            _ = shutdown.cancelled() => break,
            delivery = inbox.next() => match delivery {
                Some(delivery) => delivery,
                None => break,
            },
        };
        let raw = &delivery.message;
        if !args.carry_weights {
            nlms.reset();
        }
        let front = raw.front.to_f32();
        let rear = raw.rear.to_f32();
        let denoised = match nlms.process(&front, &rear) {
            Ok(denoised) => denoised,
            Err(err) => {
                tracing::warn!("tap {}: cannot denoise: {err}", raw.context.tap_id);
                // NaN in a clip could have reached the weights' update: start the filter afresh.
                nlms.reset();
                delivery.refuse(&format!("cannot denoise: {err}")).await;
                continue;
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
        if let Err(err) =
            typed::put(&session, &keys.audio_clean(&clean.context.tap_id), &clean).await
        {
            tracing::warn!("clean clip {} not published: {err}", clean.context.tap_id);
        }
        let key = keys.classify(&clean.context.tap_id);
        match delivery
            .pass_on(&mut inbox, &session, &key, &clean, &shutdown)
            .await
        {
            PassedOn::Stored(_) => {
                clips += 1;
                let detail = format!(
                    "last clip: noise reduced by {:.1} dB",
                    denoised.noise_reduction_db
                );
                status.set_state(ServiceState::Ready, detail).await;
            }
            PassedOn::Refused(_) => {}
            PassedOn::Cancelled => break,
        }
        status.set_counter("clips", clips);
        inbox.report(&status);
        status.publish().await;
    }
    status
        .set_state(ServiceState::Stopping, "shutting down")
        .await;
    Ok(())
}
