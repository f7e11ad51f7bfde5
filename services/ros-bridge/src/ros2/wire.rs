//! What rmw_zenoh puts on the wire: key expressions `<domain>/<topic>/<type>/<type hash>`,
//! CDR payloads behind a 4-byte encapsulation header, and the attachment every publication
//! carries (sequence number, source timestamp, source GID).

use byteorder::{BigEndian, LittleEndian};

use super::msgs::Ros2Type;

#[derive(Debug, thiserror::Error, PartialEq)]
pub enum WireError {
    #[error("{0:?} is not a ROS 2 topic name")]
    Topic(String),
    #[error("payload of {0} bytes is too short for CDR")]
    Short(usize),
    #[error("encapsulation {0:02x?} is not plain CDR")]
    Encapsulation([u8; 2]),
    #[error("CDR: {0}")]
    Cdr(String),
    #[error("{0} bytes after the message")]
    Trailing(usize),
    #[error("attachment of {0} bytes is not rmw_zenoh's (33)")]
    Attachment(usize),
}

/// The encapsulation header of little-endian plain CDR, what rmw_zenoh sends on x86 and ARM.
pub const CDR_LE: [u8; 4] = [0x00, 0x01, 0x00, 0x00];
const CDR_BE_ID: [u8; 2] = [0x00, 0x00];

/// A topic name as rmw_zenoh writes it in keys: fully qualified, without the leading slash.
fn key_topic(topic: &str) -> Result<&str, WireError> {
    let name = topic.strip_prefix('/').unwrap_or(topic);
    let valid = !name.is_empty()
        && !name.ends_with('/')
        && !name.contains("//")
        && name
            .chars()
            .all(|c| c.is_ascii_alphanumeric() || c == '_' || c == '/');
    if valid {
        Ok(name)
    } else {
        Err(WireError::Topic(topic.to_string()))
    }
}

/// The key a publisher of `T` on `topic` puts on.
pub fn topic_key<T: Ros2Type>(domain: u32, topic: &str) -> Result<String, WireError> {
    Ok(format!(
        "{domain}/{}/{}/{}",
        key_topic(topic)?,
        T::DDS_NAME,
        T::TYPE_HASH
    ))
}

/// The key to subscribe `T` on `topic` with, whatever the type hash: Humble's rmw_zenoh writes
/// `TypeHashNotSupported` there, later ones the RIHS01 hash.
pub fn subscription_key<T: Ros2Type>(domain: u32, topic: &str) -> Result<String, WireError> {
    subscription_key_named(domain, topic, T::DDS_NAME)
}

/// [`subscription_key`] for a type by its DDS name.
pub fn subscription_key_named(
    domain: u32,
    topic: &str,
    dds_type: &str,
) -> Result<String, WireError> {
    Ok(format!("{domain}/{}/{dds_type}/*", key_topic(topic)?))
}

/// Header and little-endian CDR body.
pub fn encode<T: serde::Serialize>(message: &T) -> Result<Vec<u8>, WireError> {
    let body = cdr_encoding::to_vec::<T, LittleEndian>(message)
        .map_err(|e| WireError::Cdr(e.to_string()))?;
    let mut payload = Vec::with_capacity(CDR_LE.len() + body.len());
    payload.extend_from_slice(&CDR_LE);
    payload.extend_from_slice(&body);
    Ok(payload)
}

/// A CDR payload (either byte order). Up to three zero bytes of final alignment padding are
/// accepted after the message; anything more is an error.
pub fn decode<T: serde::de::DeserializeOwned>(payload: &[u8]) -> Result<T, WireError> {
    if payload.len() < 4 {
        return Err(WireError::Short(payload.len()));
    }
    let (header, body) = payload.split_at(4);
    let id = [header[0], header[1]];
    let decoded = if header[..2] == CDR_LE[..2] {
        cdr_encoding::from_bytes::<T, LittleEndian>(body)
    } else if id == CDR_BE_ID {
        cdr_encoding::from_bytes::<T, BigEndian>(body)
    } else {
        return Err(WireError::Encapsulation(id));
    };
    let (message, used) = decoded.map_err(|e| WireError::Cdr(e.to_string()))?;
    let rest = &body[used.min(body.len())..];
    if rest.len() > 3 || rest.iter().any(|b| *b != 0) {
        return Err(WireError::Trailing(rest.len()));
    }
    Ok(message)
}

/// rmw_zenoh's attachment, as zenoh-ext serialises it: the sequence number and source
/// timestamp as little-endian i64, then the 16-byte GID behind its length (one varint byte).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Attachment {
    pub sequence_number: i64,
    pub source_timestamp_ns: i64,
    pub source_gid: [u8; 16],
}

impl Attachment {
    pub const LEN: usize = 33;

    pub fn to_bytes(&self) -> [u8; Self::LEN] {
        let mut bytes = [0u8; Self::LEN];
        bytes[..8].copy_from_slice(&self.sequence_number.to_le_bytes());
        bytes[8..16].copy_from_slice(&self.source_timestamp_ns.to_le_bytes());
        bytes[16] = 16;
        bytes[17..].copy_from_slice(&self.source_gid);
        bytes
    }

    pub fn from_bytes(bytes: &[u8]) -> Result<Self, WireError> {
        if bytes.len() != Self::LEN || bytes[16] != 16 {
            return Err(WireError::Attachment(bytes.len()));
        }
        let i64_at = |at: usize| {
            let mut word = [0u8; 8];
            word.copy_from_slice(&bytes[at..at + 8]);
            i64::from_le_bytes(word)
        };
        let mut source_gid = [0u8; 16];
        source_gid.copy_from_slice(&bytes[17..]);
        Ok(Self {
            sequence_number: i64_at(0),
            source_timestamp_ns: i64_at(8),
            source_gid,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::ros2::msgs::{OccupancyGrid, TFMessage};

    #[test]
    fn keys_follow_rmw_zenoh() {
        assert_eq!(
            topic_key::<OccupancyGrid>(0, "/map").unwrap(),
            "0/map/nav_msgs::msg::dds_::OccupancyGrid_/\
             RIHS01_8d348150c12913a31ee0ec170fbf25089e4745d17035792a1ba94d6f0bc0cfc7"
        );
        assert_eq!(
            subscription_key::<TFMessage>(42, "/robot1/tf").unwrap(),
            "42/robot1/tf/tf2_msgs::msg::dds_::TFMessage_/*"
        );
        for bad in ["", "/", "/a//b", "/a/", "/a b", "/a*"] {
            assert!(topic_key::<TFMessage>(0, bad).is_err(), "{bad:?}");
        }
    }

    #[test]
    fn payloads_round_trip_and_bad_ones_are_refused() {
        let mut grid = OccupancyGrid::default();
        grid.header.frame_id = "map".into();
        grid.info.width = 2;
        grid.info.height = 1;
        grid.data = vec![-1, 100];
        let payload = encode(&grid).unwrap();
        assert_eq!(&payload[..4], &CDR_LE);
        assert_eq!(decode::<OccupancyGrid>(&payload).unwrap(), grid);
        assert_eq!(
            decode::<OccupancyGrid>(&payload[..2]),
            Err(WireError::Short(2))
        );
        let mut other = payload.clone();
        other[1] = 0x07;
        assert!(matches!(
            decode::<OccupancyGrid>(&other),
            Err(WireError::Encapsulation(_))
        ));
        assert!(matches!(
            decode::<OccupancyGrid>(&payload[..payload.len() - 1]),
            Err(WireError::Cdr(_))
        ));
        let mut long = payload;
        long.extend_from_slice(&[1, 2, 3, 4, 5]);
        assert_eq!(decode::<OccupancyGrid>(&long), Err(WireError::Trailing(5)));
    }

    #[test]
    fn the_attachment_is_33_bytes() {
        let attachment = Attachment {
            sequence_number: 7,
            source_timestamp_ns: 1_765_000_000_000_000_000,
            source_gid: [9; 16],
        };
        let bytes = attachment.to_bytes();
        assert_eq!(&bytes[..8], &[7, 0, 0, 0, 0, 0, 0, 0]);
        assert_eq!(bytes[16], 16);
        assert_eq!(Attachment::from_bytes(&bytes), Ok(attachment));
        assert!(Attachment::from_bytes(&bytes[..32]).is_err());
    }
}
