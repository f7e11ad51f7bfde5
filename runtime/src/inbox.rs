//! One stage of the tap pipeline (tap head → denoiser → classifier → mapper) receives its work
//! as queries carrying the message and answers each with the mapper's acknowledgement once the
//! stages after it are done, so a sender holds every tap until it is stored and resends it
//! while a later stage is down or restarting ([`deliver_until_acked`](crate::deliver_until_acked)).
//!
//! An [`Inbox`] is the receiving end: it refuses what does not decode or is sent on another
//! tap's key, and answers resends of a tap it has already seen through from memory, so a stage
//! that was slow (its downstream was down) does not redo the work for each resend.

use std::collections::{HashMap, VecDeque};

use tapmap_schemas::{Keys, Message, ObservationAck, Tapped};

use crate::{
    deliver_until_acked,
    typed::{TypedQuery, TypedQueryable},
    CancellationToken, RetryPolicy, RuntimeError, Session, StatusReporter,
};

/// What became of a delivery passed on to the next stage.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum PassedOn {
    /// Stored downstream; the sender has its acknowledgement.
    Stored(ObservationAck),
    /// Refused downstream for good; the sender was told why.
    Refused(String),
    /// Shutdown came first; the sender resends to the next instance.
    Cancelled,
}

/// How many acknowledged taps an inbox remembers for answering resends.
pub const REMEMBERED_ACKS: usize = 4096;

/// A message to work on, and the query to answer when the work is stored downstream.
pub struct Delivery<M> {
    pub message: M,
    query: TypedQuery,
}

impl<M: Message + Tapped> Delivery<M> {
    /// Answers the sender with the final acknowledgement.
    pub async fn ack(self, inbox: &mut Inbox<M>, ack: ObservationAck) {
        if let Err(err) = self.query.reply(&ack).await {
            tracing::debug!(
                "ack for {} not sent ({err}); the sender will resend",
                ack.tap_id
            );
        }
        inbox.remember(ack);
    }

    /// Delivers `next` (what this stage made of the message) on `key` until the stages after
    /// this one acknowledge it, then answers the sender with that acknowledgement (or passes a
    /// refusal back).
    pub async fn pass_on<N: Message>(
        self,
        inbox: &mut Inbox<M>,
        session: &Session,
        key: &str,
        next: &N,
        shutdown: &CancellationToken,
    ) -> PassedOn {
        let tap_id = self.message.tap_id().clone();
        match deliver_until_acked::<N, ObservationAck>(
            session,
            key,
            next,
            RetryPolicy::default(),
            shutdown,
        )
        .await
        {
            Ok(ack) => {
                self.ack(inbox, ack.clone()).await;
                PassedOn::Stored(ack)
            }
            Err(RuntimeError::Refused { reason, .. }) => {
                tracing::warn!("tap {tap_id}: refused downstream: {reason}");
                self.refuse(&reason).await;
                PassedOn::Refused(reason)
            }
            // deliver_until_acked retries every other failure; only shutdown ends it.
            Err(_) => PassedOn::Cancelled,
        }
    }

    /// Tells the sender the message can never be processed (it will not resend).
    pub async fn refuse(self, reason: &str) {
        self.query.refuse_or_log(reason).await;
    }
}

pub struct Inbox<M> {
    queryable: TypedQueryable,
    acks: HashMap<String, ObservationAck>,
    order: VecDeque<String>,
    refused: u64,
    resends: u64,
    _message: std::marker::PhantomData<fn() -> M>,
}

impl<M: Message + Tapped> Inbox<M> {
    /// Declares the queryable on `key` (a `…/*` key: the last chunk is the tap id).
    pub async fn declare(session: &Session, key: &str) -> Result<Self, RuntimeError> {
        Ok(Self {
            queryable: TypedQueryable::declare(session, key).await?,
            acks: HashMap::new(),
            order: VecDeque::new(),
            refused: 0,
            resends: 0,
            _message: std::marker::PhantomData,
        })
    }

    /// The next new delivery; `None` once the session is closed. Resends of acknowledged taps
    /// are answered here and never returned.
    pub async fn next(&mut self) -> Option<Delivery<M>> {
        loop {
            let query = self.queryable.recv().await?;
            let Some(message) = query.payload_or_refuse::<M>("delivery").await else {
                self.refused += 1;
                continue;
            };
            let key_tap_id = Keys::last_segment(query.key());
            if key_tap_id != message.tap_id().as_str() {
                let reason = format!(
                    "tap {} sent on the key of tap {key_tap_id}",
                    message.tap_id()
                );
                tracing::warn!("refused a delivery: {reason}");
                self.refused += 1;
                query.refuse_or_log(&reason).await;
                continue;
            }
            if let Some(ack) = self.acks.get(message.tap_id().as_str()) {
                self.resends += 1;
                if let Err(err) = query.reply(ack).await {
                    tracing::debug!("ack for {} not sent again: {err}", ack.tap_id);
                }
                continue;
            }
            return Some(Delivery { message, query });
        }
    }

    /// Puts the inbox's counters (`refused`, `resends`) in a status report.
    pub fn report(&self, status: &StatusReporter) {
        status.set_counter("refused", self.refused);
        status.set_counter("resends", self.resends);
    }

    /// Deliveries refused so far (undecodable, or on the wrong key).
    pub fn refused(&self) -> u64 {
        self.refused
    }

    /// Resends answered from memory so far.
    pub fn resends(&self) -> u64 {
        self.resends
    }

    fn remember(&mut self, ack: ObservationAck) {
        let tap_id = ack.tap_id.as_str().to_string();
        if self.acks.insert(tap_id.clone(), ack).is_none() {
            self.order.push_back(tap_id);
        }
        while self.order.len() > REMEMBERED_ACKS {
            if let Some(oldest) = self.order.pop_front() {
                self.acks.remove(&oldest);
            }
        }
    }
}
