//! The loop of one tap-pipeline stage (tap head → denoiser → classifier → mapper): take each
//! delivery from the [`Inbox`], let the stage make its message of it, pass that on until the
//! stages after this one have stored it, and answer the sender with their acknowledgement.
//! A stage only says what it makes of one message ([`Stage::process`]); counting, the inbox's
//! counters, status reports and shutdown are the loop's.

use std::future::Future;

use tapmap_schemas::{Message, ServiceState, Tapped};

use crate::{CancellationToken, Inbox, PassedOn, RuntimeError, Session, StatusReporter};

/// What a stage made of one delivery.
#[derive(Debug)]
pub enum Work<N> {
    /// Deliver `next` on `key`; the sender gets the acknowledgement that comes back.
    PassOn { key: String, next: N },
    /// The message can never be processed: the sender is told why and does not resend.
    Refuse(String),
    /// Not now (something this stage needs is down): no answer, so the sender resends.
    Unanswered,
}

/// One stage of the tap pipeline.
pub trait Stage: Send {
    /// What the stage receives.
    type In: Message + Tapped + Send + Sync;
    /// What it passes on.
    type Out: Message + Send + Sync;
    /// The status counter of messages passed on and stored downstream.
    const COUNTER: &'static str;

    /// What this stage makes of `message` (it may set counters and state on `status`).
    fn process(
        &mut self,
        message: &Self::In,
        status: &StatusReporter,
    ) -> impl Future<Output = Work<Self::Out>> + Send;

    /// Called once the stages after this one have stored `next`.
    fn stored(
        &mut self,
        next: &Self::Out,
        status: &StatusReporter,
    ) -> impl Future<Output = ()> + Send {
        let _ = (next, status);
        async {}
    }
}

/// Runs `stage` on every delivery to `inbox` until `shutdown` fires or the session closes.
pub async fn run_stage<S: Stage>(
    session: &Session,
    mut inbox: Inbox<S::In>,
    status: &StatusReporter,
    stage: &mut S,
    shutdown: &CancellationToken,
) -> Result<(), RuntimeError> {
    let mut stored = 0u64;
    loop {
        let delivery = tokio::select! {
            _ = shutdown.cancelled() => break,
            delivery = inbox.next() => match delivery {
                Some(delivery) => delivery,
                None => break,
            },
        };
        match stage.process(&delivery.message, status).await {
            Work::PassOn { key, next } => match delivery
                .pass_on(&mut inbox, session, &key, &next, shutdown)
                .await
            {
                PassedOn::Stored(_) => {
                    stored += 1;
                    stage.stored(&next, status).await;
                }
                PassedOn::Refused(_) => {}
                PassedOn::Cancelled => break,
            },
            Work::Refuse(reason) => {
                delivery.refuse(&reason).await;
                continue;
            }
            Work::Unanswered => continue,
        }
        status.set_counter(S::COUNTER, stored);
        inbox.report(status);
        status.publish().await;
    }
    status
        .set_state(ServiceState::Stopping, "shutting down")
        .await;
    Ok(())
}
