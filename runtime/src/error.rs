use tapmap_schemas::{DecodeError, KeyError};

/// What can go wrong between a service and the Zenoh network.
#[derive(Debug, thiserror::Error)]
pub enum RuntimeError {
    #[error("zenoh: {0}")]
    Zenoh(#[source] zenoh::Error),
    #[error("zenoh configuration: {0}")]
    Config(String),
    #[error("cannot reach the tapmap router at {endpoints}: nothing listens there (is `tapmap up` running?) [{reason}]")]
    NoRouter { endpoints: String, reason: String },
    #[error("the router at {endpoints} is running but refused this session (--zenoh-config: {config}): the login (user and password) or TLS setting is wrong or missing; pass the client config the deployment gave you, e.g. `--zenoh-config deploy/zenoh/operator.json5` with its user and password [{reason}]")]
    RouterRefused {
        endpoints: String,
        config: String,
        reason: String,
    },
    #[error(transparent)]
    Key(#[from] KeyError),
    /// (The decode error is part of the message, not a `source`, so that a refusal sent back
    /// to a peer says what was wrong.)
    #[error("could not decode the message on {key}: {error}")]
    Decode { key: String, error: DecodeError },
    #[error("no reply to the query on {key} within {timeout_ms} ms (is its service running?)")]
    NoReply { key: String, timeout_ms: u64 },
    #[error("the query on {key} failed in transit: {reason}")]
    QueryFailed { key: String, reason: String },
    #[error("the query on {key} was refused: {reason}")]
    Refused { key: String, reason: String },
    #[error("cancelled by shutdown")]
    Cancelled,
}

impl From<zenoh::Error> for RuntimeError {
    fn from(err: zenoh::Error) -> Self {
        Self::Zenoh(err)
    }
}
