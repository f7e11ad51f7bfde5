//! Typed publish / subscribe / query / queryable over tapmap's schemas.
//!
//! Everything goes out reliable (TCP) with blocking congestion control: a grid or a clip that is
//! silently dropped under load is a bug, so a slow link slows the publisher instead. Anything
//! that arrives and does not decode is logged (once per message, with its key) and skipped.

use std::{marker::PhantomData, time::Duration};

use tapmap_schemas::{decode, encode, Message};
use zenoh::{
    bytes::Encoding,
    handlers::{FifoChannelHandler, RingChannel, RingChannelHandler},
    pubsub::{Publisher, Subscriber},
    qos::CongestionControl,
    query::{Query, QueryTarget, Queryable},
    sample::Sample,
    Session,
};

use crate::RuntimeError;

/// The encoding that marks an error reply as a tapmap service's deliberate refusal.
fn refusal_encoding() -> Encoding {
    Encoding::TEXT_PLAIN.with_schema("tapmap-refusal")
}

/// The format a query's reply is sent in.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ReplyFormat {
    /// tapmap's envelope around postcard bytes (what every tapmap service reads).
    Wire,
    /// The message's JSON view ([`Message::to_json`]), encoding `application/json`.
    Json,
}

/// A message and the key it arrived on.
#[derive(Debug, Clone)]
pub struct Received<M> {
    pub key: String,
    pub message: M,
}

/// Publishes one message once (for rare messages; declare a [`TypedPublisher`] for streams).
pub async fn put<M: Message>(
    session: &Session,
    key: &str,
    message: &M,
) -> Result<(), RuntimeError> {
    session
        .put(key, encode(message))
        .congestion_control(CongestionControl::Block)
        .await
        .map_err(RuntimeError::Zenoh)
}

/// A declared publisher of one message type.
pub struct TypedPublisher<M> {
    publisher: Publisher<'static>,
    _message: PhantomData<fn(&M)>,
}

impl<M: Message> TypedPublisher<M> {
    pub async fn declare(session: &Session, key: &str) -> Result<Self, RuntimeError> {
        let publisher = session
            .declare_publisher(key.to_string())
            .congestion_control(CongestionControl::Block)
            .await?;
        Ok(Self {
            publisher,
            _message: PhantomData,
        })
    }

    pub async fn put(&self, message: &M) -> Result<(), RuntimeError> {
        self.publisher
            .put(encode(message))
            .await
            .map_err(RuntimeError::Zenoh)
    }

    pub fn key(&self) -> &str {
        self.publisher.key_expr().as_str()
    }
}

/// A subscriber that hands out decoded messages.
pub struct TypedSubscriber<M> {
    inner: Inner,
    _message: PhantomData<fn() -> M>,
}

enum Inner {
    /// Every message, in order (zenoh's FIFO channel: a slow receiver slows the sender).
    Every(Subscriber<FifoChannelHandler<Sample>>),
    /// Only the newest messages: older ones are dropped when the receiver falls behind.
    Latest(Subscriber<RingChannelHandler<Sample>>),
}

impl<M: Message> TypedSubscriber<M> {
    /// Receives every message.
    pub async fn declare(session: &Session, key: &str) -> Result<Self, RuntimeError> {
        let subscriber = session.declare_subscriber(key.to_string()).await?;
        Ok(Self {
            inner: Inner::Every(subscriber),
            _message: PhantomData,
        })
    }

    /// Receives only the newest message when it falls behind: for state where only the latest
    /// value matters (an occupancy grid), so a slow receiver never queues up hundreds of
    /// 16 MB grids.
    pub async fn declare_latest(session: &Session, key: &str) -> Result<Self, RuntimeError> {
        let subscriber = session
            .declare_subscriber(key.to_string())
            .with(RingChannel::new(1))
            .await?;
        Ok(Self {
            inner: Inner::Latest(subscriber),
            _message: PhantomData,
        })
    }

    /// The next message that decodes; `None` once the session is closed. Bad messages are
    /// logged and skipped.
    pub async fn recv(&self) -> Option<Received<M>> {
        loop {
            let sample = match &self.inner {
                Inner::Every(subscriber) => subscriber.recv_async().await.ok()?,
                Inner::Latest(subscriber) => subscriber.recv_async().await.ok()?,
            };
            let key = sample.key_expr().as_str().to_string();
            match decode::<M>(&sample.payload().to_bytes()) {
                Ok(message) => return Some(Received { key, message }),
                Err(source) => tracing::warn!("could not decode the message on {key}: {source}"),
            }
        }
    }
}

/// Sends a query (with an optional message as its payload) and returns the first reply that
/// decodes as `R`. An error reply is [`RuntimeError::Refused`]; no reply is `NoReply`.
pub async fn query<P: Message, R: Message>(
    session: &Session,
    selector: &str,
    payload: Option<&P>,
    timeout: Duration,
) -> Result<R, RuntimeError> {
    query_bytes(session, selector, payload.map(encode), timeout).await
}

/// A query without a payload: the first reply that decodes as `R`.
pub async fn get<R: Message>(
    session: &Session,
    selector: &str,
    timeout: Duration,
) -> Result<R, RuntimeError> {
    query_bytes(session, selector, None, timeout).await
}

async fn query_bytes<R: Message>(
    session: &Session,
    selector: &str,
    payload: Option<Vec<u8>>,
    timeout: Duration,
) -> Result<R, RuntimeError> {
    let mut request = session
        .get(selector.to_string())
        .target(QueryTarget::BestMatching)
        // Replies use the query's congestion control: a large map reply must not be dropped.
        .congestion_control(CongestionControl::Block)
        .timeout(timeout);
    if let Some(payload) = payload {
        request = request.payload(payload);
    }
    let replies = request.await?;
    let (mut refusal, mut failure) = (None, None);
    while let Ok(reply) = replies.recv_async().await {
        match reply.result() {
            Ok(sample) => match decode::<R>(&sample.payload().to_bytes()) {
                Ok(message) => return Ok(message),
                Err(source) => tracing::warn!(
                    "could not decode the reply from {}: {source}",
                    sample.key_expr().as_str()
                ),
            },
            Err(err) => {
                let text = String::from_utf8_lossy(&err.payload().to_bytes()).into_owned();
                // Zenoh itself answers "Timeout" errors (from this session or a router) when a
                // queryable is slow: those are worth retrying, a service's refusal is not.
                if *err.encoding() == refusal_encoding() {
                    refusal = Some(text);
                } else {
                    failure = Some(text);
                }
            }
        }
    }
    let key = selector.to_string();
    Err(match (refusal, failure) {
        (Some(reason), _) => RuntimeError::Refused { key, reason },
        (None, Some(reason)) => RuntimeError::QueryFailed { key, reason },
        (None, None) => RuntimeError::NoReply {
            key,
            timeout_ms: timeout.as_millis() as u64,
        },
    })
}

/// Every reply to a query on `selector` that decodes as `R`, with the key it came from.
pub async fn query_all<R: Message>(
    session: &Session,
    selector: &str,
    timeout: Duration,
) -> Result<Vec<Received<R>>, RuntimeError> {
    let replies = session
        .get(selector.to_string())
        .target(QueryTarget::All)
        .congestion_control(CongestionControl::Block)
        .timeout(timeout)
        .await?;
    let mut received = Vec::new();
    while let Ok(reply) = replies.recv_async().await {
        if let Ok(sample) = reply.result() {
            let key = sample.key_expr().as_str().to_string();
            match decode::<R>(&sample.payload().to_bytes()) {
                Ok(message) => received.push(Received { key, message }),
                Err(source) => tracing::warn!("could not decode the reply from {key}: {source}"),
            }
        }
    }
    Ok(received)
}

/// A queryable whose queries are answered with messages.
pub struct TypedQueryable {
    queryable: Queryable<FifoChannelHandler<Query>>,
}

impl TypedQueryable {
    pub async fn declare(session: &Session, key: &str) -> Result<Self, RuntimeError> {
        let queryable = session.declare_queryable(key.to_string()).await?;
        Ok(Self { queryable })
    }

    /// The next query; `None` once the session is closed.
    pub async fn recv(&self) -> Option<TypedQuery> {
        self.queryable
            .recv_async()
            .await
            .ok()
            .map(|query| TypedQuery { query })
    }
}

/// One query, to be answered with [`TypedQuery::reply`] or [`TypedQuery::refuse`].
pub struct TypedQuery {
    query: Query,
}

impl TypedQuery {
    /// The key expression the query was sent to.
    pub fn key(&self) -> &str {
        self.query.key_expr().as_str()
    }

    /// The message the query carries, if any.
    /// Whether the query carries a payload (a write) or not (a read).
    pub fn has_payload(&self) -> bool {
        self.query.payload().is_some()
    }

    pub fn payload<M: Message>(&self) -> Option<Result<M, RuntimeError>> {
        self.query.payload().map(|bytes| {
            decode::<M>(&bytes.to_bytes()).map_err(|error| RuntimeError::Decode {
                key: self.key().to_string(),
                error,
            })
        })
    }

    /// How the querier asked to be answered: tapmap's wire format unless the selector says
    /// `format=json` (`tapmap/robot1/material/map?format=json`), for clients in other languages.
    pub fn reply_format(&self) -> Result<ReplyFormat, String> {
        match self.query.parameters().get("format") {
            None | Some("postcard") => Ok(ReplyFormat::Wire),
            Some("json") => Ok(ReplyFormat::Json),
            Some(other) => Err(format!(
                "unknown reply format {other:?} (ask for format=json, or no format for tapmap's wire format)"
            )),
        }
    }

    /// Answers with `message`, in the format the querier asked for (see
    /// [`TypedQuery::reply_format`]); a format nobody speaks is refused with the reason.
    pub async fn reply<M: Message>(&self, message: &M) -> Result<(), RuntimeError> {
        match self.reply_format() {
            Ok(ReplyFormat::Wire) => self
                .query
                .reply(self.query.key_expr().clone(), encode(message))
                .await
                .map_err(RuntimeError::Zenoh),
            Ok(ReplyFormat::Json) => {
                let json = message.to_json().to_string();
                self.query
                    .reply(self.query.key_expr().clone(), json)
                    .encoding(Encoding::APPLICATION_JSON)
                    .await
                    .map_err(RuntimeError::Zenoh)
            }
            Err(reason) => self.refuse(&reason).await,
        }
    }

    /// Answers with an error the querier sees as [`RuntimeError::Refused`].
    pub async fn refuse(&self, reason: &str) -> Result<(), RuntimeError> {
        self.query
            .reply_err(reason.to_string())
            .encoding(refusal_encoding())
            .await
            .map_err(RuntimeError::Zenoh)
    }

    /// Refuses; a refusal that cannot be sent (the querier is gone) is only logged.
    pub async fn refuse_or_log(&self, reason: &str) {
        if let Err(err) = self.refuse(reason).await {
            tracing::debug!("refusal not sent: {err}");
        }
    }

    /// The message this query must carry; when it carries none, or one that does not decode,
    /// the query is refused with the reason (logged once, as `<what> refused: …`) and `None`
    /// comes back.
    pub async fn payload_or_refuse<M: Message>(&self, what: &str) -> Option<M> {
        let reason = match self.payload::<M>() {
            Some(Ok(message)) => return Some(message),
            Some(Err(err)) => err.to_string(),
            None => {
                let name = std::any::type_name::<M>()
                    .rsplit("::")
                    .next()
                    .unwrap_or("message");
                format!("a {what} query must carry a {name}")
            }
        };
        tracing::warn!("{what} refused: {reason}");
        self.refuse_or_log(&reason).await;
        None
    }
}
