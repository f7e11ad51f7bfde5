//! The wire format: `[WIRE_VERSION][kind][postcard bytes]`.
//!
//! The first byte is the wire version, so a peer running another version fails loudly instead of
//! misreading fields; the second names the message kind, so bytes sent on the wrong key (or a
//! query reply of another type) are rejected rather than decoded into garbage that happens to
//! parse. Every decoded message is then validated (`Message::validate`): a grid whose cell count
//! does not match its size is an error, not a panic waiting to happen downstream.

use serde::{de::DeserializeOwned, Serialize};

use crate::InvalidMessage;

/// Bump on any change to the bytes of any message (the golden vectors in the tests will fail).
/// Version 4 added [`PlanParams::tap_segment_ends`](crate::PlanParams::tap_segment_ends).
pub const WIRE_VERSION: u8 = 4;
/// The oldest wire version this build still reads. Version 2 carried classes as the paper's
/// eight only (an enum index, observations without class names); see [`Message::decode_legacy`].
pub const OLDEST_READABLE_WIRE_VERSION: u8 = 2;
/// The first wire version in which a class travels as its name, not the paper's enum index.
const CLASSES_BY_NAME_SINCE: u8 = 3;

thread_local! {
    static READING_LEGACY: std::cell::Cell<bool> = const { std::cell::Cell::new(false) };
}

/// True while [`decode`] reads a body of wire version 2 (before [`CLASSES_BY_NAME_SINCE`]) on
/// this thread: the class type reads its old enum index then.
pub(crate) fn reading_legacy() -> bool {
    READING_LEGACY.with(std::cell::Cell::get)
}

/// Sets [`reading_legacy`] for as long as it lives, even if decoding panics.
struct LegacyGuard;

impl LegacyGuard {
    fn new() -> Self {
        READING_LEGACY.with(|flag| flag.set(true));
        Self
    }
}

impl Drop for LegacyGuard {
    fn drop(&mut self) {
        READING_LEGACY.with(|flag| flag.set(false));
    }
}

const HEADER_LEN: usize = 2;

/// One tag per message type, the second byte of the envelope.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
#[repr(u8)]
pub enum MessageKind {
    OccupancyGrid = 1,
    RobotPose = 2,
    NavGoal = 3,
    NavStatus = 4,
    NavCancel = 5,
    TapRequest = 6,
    RawClip = 7,
    CleanClip = 8,
    MaterialObservation = 9,
    ObservationAck = 10,
    MaterialMap = 11,
    MaterialMapUpdate = 12,
    PlanRequest = 13,
    TapPlan = 14,
    ServiceStatus = 15,
    LaserScan = 16,
    TapContact = 17,
    SimState = 18,
    MissionProgress = 19,
}

impl MessageKind {
    const ALL: [MessageKind; 19] = [
        Self::OccupancyGrid,
        Self::RobotPose,
        Self::NavGoal,
        Self::NavStatus,
        Self::NavCancel,
        Self::TapRequest,
        Self::RawClip,
        Self::CleanClip,
        Self::MaterialObservation,
        Self::ObservationAck,
        Self::MaterialMap,
        Self::MaterialMapUpdate,
        Self::PlanRequest,
        Self::TapPlan,
        Self::ServiceStatus,
        Self::LaserScan,
        Self::TapContact,
        Self::SimState,
        Self::MissionProgress,
    ];

    fn from_byte(byte: u8) -> Option<Self> {
        Self::ALL.into_iter().find(|kind| *kind as u8 == byte)
    }
}

/// A type that travels on the wire.
pub trait Message: Serialize + DeserializeOwned {
    const KIND: MessageKind;

    /// Checks the invariants that serde cannot express (lengths that must agree, finite numbers).
    fn validate(&self) -> Result<(), InvalidMessage> {
        Ok(())
    }

    /// Reads the body of an older wire `version` whose layout differs from this one, with the
    /// number of bytes it took; `None` where the layout is the same (the body is then read as
    /// this version's, with classes as the old enum index before version 3).
    fn decode_legacy(version: u8, body: &[u8]) -> Option<Result<(Self, usize), postcard::Error>> {
        let _ = (version, body);
        None
    }

    /// The message as JSON, for clients in other languages (a query with `?format=json`): its
    /// fields as serde names them, unless the type gives a friendlier view
    /// ([`MaterialMap`](crate::MaterialMap) gives the one `tapmap map get --json` prints).
    fn to_json(&self) -> serde_json::Value {
        // Serialising a tapmap message cannot fail: every map key is a string.
        serde_json::to_value(self).unwrap_or(serde_json::Value::Null)
    }
}

/// Everything that can be wrong with bytes handed to [`decode`].
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum DecodeError {
    #[error("message truncated: {0}")]
    Truncated(&'static str),
    #[error("unknown wire version {found} (this build speaks version {WIRE_VERSION} and reads {OLDEST_READABLE_WIRE_VERSION} to {WIRE_VERSION})")]
    UnknownVersion { found: u8 },
    #[error("unknown message kind {found}")]
    UnknownKind { found: u8 },
    #[error("expected a {expected:?} message, got a {found:?}")]
    WrongKind {
        expected: MessageKind,
        found: MessageKind,
    },
    #[error("{count} trailing bytes after a complete {kind:?} message")]
    TrailingBytes { kind: MessageKind, count: usize },
    #[error("malformed {kind:?} message: {reason}")]
    Malformed { kind: MessageKind, reason: String },
    #[error("invalid {kind:?} message: {0}", .source)]
    Invalid {
        kind: MessageKind,
        source: InvalidMessage,
    },
}

/// Reads one `T` from the front of an older version's `body`, with the number of bytes it took
/// (for [`Message::decode_legacy`]).
pub(crate) fn take_legacy<'a, T: serde::Deserialize<'a>>(
    body: &'a [u8],
) -> Result<(T, usize), postcard::Error> {
    let (value, rest) = postcard::take_from_bytes::<T>(body)?;
    Ok((value, body.len() - rest.len()))
}

/// Encodes a message into its envelope.
///
/// Serialising plain data into a `Vec` cannot fail for tapmap's message types (no maps with
/// non-string keys, no sequences of unknown length), so this returns bytes, not a `Result`.
pub fn encode<M: Message>(message: &M) -> Vec<u8> {
    let mut bytes = Vec::with_capacity(64);
    bytes.push(WIRE_VERSION);
    bytes.push(M::KIND as u8);
    match postcard::to_extend(message, bytes) {
        Ok(bytes) => bytes,
        // Unreachable for the types in this crate: postcard only fails on unsupported serde
        // features, which none of them uses. Kept loud so a new type that does is caught in tests.
        Err(err) => panic!("postcard cannot serialise {:?}: {err}", M::KIND),
    }
}

/// Decodes one whole message of type `M`; anything else is a [`DecodeError`].
pub fn decode<M: Message>(bytes: &[u8]) -> Result<M, DecodeError> {
    let (header, body) = match bytes {
        [version, kind, body @ ..] => ([*version, *kind], body),
        _ => {
            return Err(DecodeError::Truncated(
                "shorter than the 2-byte envelope header",
            ))
        }
    };
    debug_assert_eq!(header.len(), HEADER_LEN);
    let version = header[0];
    if !(OLDEST_READABLE_WIRE_VERSION..=WIRE_VERSION).contains(&version) {
        return Err(DecodeError::UnknownVersion { found: version });
    }
    let found =
        MessageKind::from_byte(header[1]).ok_or(DecodeError::UnknownKind { found: header[1] })?;
    if found != M::KIND {
        return Err(DecodeError::WrongKind {
            expected: M::KIND,
            found,
        });
    }
    let taken = if version == WIRE_VERSION {
        postcard::take_from_bytes::<M>(body).map(|(message, rest)| (message, rest.len()))
    } else {
        let _legacy = (version < CLASSES_BY_NAME_SINCE).then(LegacyGuard::new);
        match M::decode_legacy(version, body) {
            Some(taken) => taken.map(|(message, used)| (message, body.len() - used)),
            None => {
                postcard::take_from_bytes::<M>(body).map(|(message, rest)| (message, rest.len()))
            }
        }
    };
    let (message, rest) = taken.map_err(|err| match err {
        postcard::Error::DeserializeUnexpectedEnd => {
            DecodeError::Truncated("input ended inside the message")
        }
        other => DecodeError::Malformed {
            kind: M::KIND,
            reason: other.to_string(),
        },
    })?;
    if rest != 0 {
        return Err(DecodeError::TrailingBytes {
            kind: M::KIND,
            count: rest,
        });
    }
    message.validate().map_err(|source| DecodeError::Invalid {
        kind: M::KIND,
        source,
    })?;
    Ok(message)
}

/// Checks that a float is finite, naming the field when it is not.
pub(crate) fn finite(name: &str, value: f64) -> Result<(), InvalidMessage> {
    if value.is_finite() {
        Ok(())
    } else {
        Err(InvalidMessage::new(format!(
            "{name} is not finite ({value})"
        )))
    }
}
