//! The ROS 2 graph as rmw_zenoh keeps it: every node, publisher and subscription is a Zenoh
//! liveliness token under `@ros2_lv/<domain>/…`. `ros2 node list` and `ros2 topic info` read
//! these tokens, and a publisher such as slam_toolbox's `/map` counts its subscribers by them:
//! no token, no map.
//!
//! The layout follows rmw_zenoh's `liveliness_utils.cpp`:
//!
//! ```text
//! @ros2_lv/<domain>/<zid>/<nid>/<nid>/NN/<enclave>/<namespace>/<node>
//! @ros2_lv/<domain>/<zid>/<nid>/<eid>/MP|MS|SS|SC/<enclave>/<namespace>/<node>/<topic>/<type>/<hash>/<qos>
//! ```
//!
//! with every `/` inside a field written `%` (an empty namespace `/` becomes `%`), and the
//! entity's GID the XXH3-128 hash of its token key (low half first), which rmw_zenoh sends in
//! every sample's attachment.

use super::msgs::Ros2Type;

/// The liveliness admin space of rmw_zenoh.
pub const ADMIN_SPACE: &str = "@ros2_lv";

/// What an entity is, as its token's sixth field says.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum EntityKind {
    Node,
    Publisher,
    Subscription,
    Service,
    Client,
}

impl EntityKind {
    pub fn code(self) -> &'static str {
        match self {
            Self::Node => "NN",
            Self::Publisher => "MP",
            Self::Subscription => "MS",
            Self::Service => "SS",
            Self::Client => "SC",
        }
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Reliability {
    Reliable = 1,
    BestEffort = 2,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Durability {
    TransientLocal = 1,
    Volatile = 2,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum History {
    KeepLast(u32),
    KeepAll,
}

/// The QoS a ROS 2 endpoint declares (deadline, lifespan and liveliness are left at their
/// defaults: nothing tapmap talks to sets them).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Qos {
    pub reliability: Reliability,
    pub durability: Durability,
    pub history: History,
}

impl Qos {
    /// rmw_zenoh's default depth, elided from tokens.
    const DEFAULT_DEPTH: u32 = 42;

    /// Reliable, volatile, keep last `depth` (rclcpp's `QoS(depth)`).
    pub const fn reliable(depth: u32) -> Self {
        Self {
            reliability: Reliability::Reliable,
            durability: Durability::Volatile,
            history: History::KeepLast(depth),
        }
    }

    /// Reliable, transient local (a latched topic: `/map`, `/tf_static`, an action's status).
    pub const fn latched(depth: u32) -> Self {
        Self {
            durability: Durability::TransientLocal,
            ..Self::reliable(depth)
        }
    }

    /// rclcpp's `SensorDataQoS`: best effort, volatile, keep last 5.
    pub const fn sensor_data() -> Self {
        Self {
            reliability: Reliability::BestEffort,
            durability: Durability::Volatile,
            history: History::KeepLast(5),
        }
    }

    pub fn is_transient_local(&self) -> bool {
        self.durability == Durability::TransientLocal
    }

    /// How many samples a keep-last endpoint holds (keep-all: rmw_zenoh's default).
    pub fn depth(&self) -> u32 {
        match self.history {
            History::KeepLast(depth) => depth.max(1),
            History::KeepAll => Self::DEFAULT_DEPTH,
        }
    }

    /// The token's QoS field, `rel:dur:hist,depth:dl_s,dl_ns:ls_s,ls_ns:liv,liv_s,liv_ns`, with
    /// rmw_zenoh's defaults (reliable, volatile, keep last 42, infinite durations, automatic
    /// liveliness) left empty.
    pub fn to_key_field(&self) -> String {
        let reliability = match self.reliability {
            Reliability::Reliable => String::new(),
            other => (other as u8).to_string(),
        };
        let durability = match self.durability {
            Durability::Volatile => String::new(),
            other => (other as u8).to_string(),
        };
        let (history, depth) = match self.history {
            History::KeepLast(depth) if depth == 0 || depth == Self::DEFAULT_DEPTH => {
                (String::new(), String::new())
            }
            History::KeepLast(depth) => (String::new(), depth.to_string()),
            History::KeepAll => ((2u8).to_string(), String::new()),
        };
        format!("{reliability}:{durability}:{history},{depth}:,:,:,,")
    }
}

/// `/` inside a token field is `%`; an empty field is `%` too, so that no field is empty.
pub fn mangle(name: &str) -> String {
    if name.is_empty() {
        return "%".to_string();
    }
    name.replace('/', "%")
}

/// rmw_zenoh's GID of an entity: the XXH3-128 hash of its token key, low 64 bits first, both
/// little-endian.
pub fn gid_of(token_key: &str) -> [u8; 16] {
    let hash = xxhash_rust::xxh3::xxh3_128(token_key.as_bytes());
    let mut gid = [0u8; 16];
    gid[..8].copy_from_slice(&(hash as u64).to_le_bytes());
    gid[8..].copy_from_slice(&((hash >> 64) as u64).to_le_bytes());
    gid
}

/// One ROS 2 node as rmw_zenoh names it: the Zenoh session's id, the node's number within that
/// session, and its namespace and name.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct NodeName {
    pub domain: u32,
    /// The Zenoh session id, as Zenoh prints it.
    pub zid: String,
    pub node_id: u64,
    /// `/` for the root namespace.
    pub namespace: String,
    pub name: String,
    /// `/` unless security enclaves are in use.
    pub enclave: String,
}

/// What a topic endpoint is about: the topic and its type, as `ros2 topic info` prints them.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct TopicName {
    /// Fully qualified, e.g. `/map`.
    pub topic: String,
    /// The DDS type name, e.g. `nav_msgs::msg::dds_::OccupancyGrid_`.
    pub dds_type: String,
    /// `RIHS01_…`, or `TypeHashNotSupported` (Humble).
    pub type_hash: String,
    pub qos: Qos,
}

impl TopicName {
    pub fn of<T: Ros2Type>(topic: &str, qos: Qos) -> Self {
        Self {
            topic: topic.to_string(),
            dds_type: T::DDS_NAME.to_string(),
            type_hash: T::TYPE_HASH.to_string(),
            qos,
        }
    }
}

impl NodeName {
    fn prefix(&self, entity_id: u64, kind: EntityKind) -> String {
        format!(
            "{ADMIN_SPACE}/{}/{}/{}/{entity_id}/{}/{}/{}/{}",
            self.domain,
            self.zid,
            self.node_id,
            kind.code(),
            mangle(&self.enclave),
            mangle(&self.namespace),
            mangle(&self.name)
        )
    }

    /// The node's own token (its entity id is its node id).
    pub fn node_token(&self) -> String {
        self.prefix(self.node_id, EntityKind::Node)
    }

    /// The token of entity `entity_id` of this node: a publisher, subscription, service or
    /// client on `topic`.
    pub fn entity_token(&self, entity_id: u64, kind: EntityKind, topic: &TopicName) -> String {
        format!(
            "{}/{}/{}/{}/{}",
            self.prefix(entity_id, kind),
            mangle(&topic.topic),
            mangle(&topic.dds_type),
            mangle(&topic.type_hash),
            topic.qos.to_key_field()
        )
    }
}

/// A token another node declared, read back as rmw_zenoh's graph cache reads it.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Entity {
    pub domain: u32,
    pub zid: String,
    pub node_id: String,
    pub entity_id: String,
    pub kind: EntityKind,
    pub namespace: String,
    pub node: String,
    /// The topic (demangled), its type and hash, for every kind but a node.
    pub topic: Option<(String, String, String)>,
}

/// Parses a liveliness token key the way rmw_zenoh does (no empty field, a known entity kind,
/// all topic fields for an endpoint); `None` when rmw_zenoh would refuse it too.
pub fn parse_token(key: &str) -> Option<Entity> {
    let parts: Vec<&str> = key.split('/').collect();
    if parts.len() < 9 || parts.iter().any(|p| p.is_empty()) || parts[0] != ADMIN_SPACE {
        return None;
    }
    let kind = match parts[5] {
        "NN" => EntityKind::Node,
        "MP" => EntityKind::Publisher,
        "MS" => EntityKind::Subscription,
        "SS" => EntityKind::Service,
        "SC" => EntityKind::Client,
        _ => return None,
    };
    let demangle = |s: &str| s.replace('%', "/");
    let topic = if kind == EntityKind::Node {
        None
    } else {
        if parts.len() < 13 {
            return None;
        }
        Some((demangle(parts[9]), demangle(parts[10]), demangle(parts[11])))
    };
    Some(Entity {
        domain: parts[1].parse().ok()?,
        zid: parts[2].to_string(),
        node_id: parts[3].to_string(),
        entity_id: parts[4].to_string(),
        kind,
        namespace: demangle(parts[7]),
        node: demangle(parts[8]),
        topic,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::ros2::msgs::{LaserScan, OccupancyGrid};

    fn node() -> NodeName {
        NodeName {
            domain: 0,
            zid: "8b4b7d2b5c1e4a7f9e0d3c2b1a09f8e7".into(),
            node_id: 0,
            namespace: "/".into(),
            name: "tapmap_bridge".into(),
            enclave: "/".into(),
        }
    }

    #[test]
    fn qos_fields_elide_rmw_zenohs_defaults() {
        assert_eq!(Qos::latched(1).to_key_field(), ":1:,1:,:,:,,");
        assert_eq!(Qos::sensor_data().to_key_field(), "2::,5:,:,:,,");
        assert_eq!(Qos::reliable(42).to_key_field(), "::,:,:,:,,");
        assert_eq!(Qos::reliable(100).to_key_field(), "::,100:,:,:,,");
        let keep_all = Qos {
            history: History::KeepAll,
            ..Qos::reliable(1)
        };
        assert_eq!(keep_all.to_key_field(), "::2,:,:,:,,");
    }

    #[test]
    fn tokens_follow_rmw_zenohs_layout() {
        let node = node();
        assert_eq!(
            node.node_token(),
            "@ros2_lv/0/8b4b7d2b5c1e4a7f9e0d3c2b1a09f8e7/0/0/NN/%/%/tapmap_bridge"
        );
        let map = TopicName::of::<OccupancyGrid>("/map", Qos::latched(1));
        assert_eq!(
            node.entity_token(3, EntityKind::Subscription, &map),
            "@ros2_lv/0/8b4b7d2b5c1e4a7f9e0d3c2b1a09f8e7/0/3/MS/%/%/tapmap_bridge/%map/\
             nav_msgs::msg::dds_::OccupancyGrid_/\
             RIHS01_8d348150c12913a31ee0ec170fbf25089e4745d17035792a1ba94d6f0bc0cfc7/:1:,1:,:,:,,"
        );
        let scan = TopicName::of::<LaserScan>("/robot1/scan", Qos::sensor_data());
        let token = NodeName {
            namespace: "/robot1".into(),
            ..node
        }
        .entity_token(4, EntityKind::Subscription, &scan);
        let parsed = parse_token(&token).expect("a token rmw_zenoh reads");
        assert_eq!(parsed.kind, EntityKind::Subscription);
        assert_eq!(parsed.namespace, "/robot1");
        assert_eq!(parsed.node, "tapmap_bridge");
        assert_eq!(parsed.topic.map(|t| t.0), Some("/robot1/scan".to_string()));
    }

    #[test]
    fn tokens_rmw_zenoh_would_refuse_are_refused() {
        for bad in [
            "",
            "@ros2_lv/0/z/0/0/NN/%/%",
            "@ros2_lv/0/z/0/0/XX/%/%/n",
            "@ros2_lv/0/z/0//NN/%/%/n",
            "@other/0/z/0/0/NN/%/%/n",
            "@ros2_lv/0/z/0/1/MS/%/%/n/%map",
            "@ros2_lv/x/z/0/0/NN/%/%/n",
        ] {
            assert_eq!(parse_token(bad), None, "{bad:?}");
        }
    }

    #[test]
    fn the_gid_is_the_tokens_xxh3_128() {
        let token = node().node_token();
        let gid = gid_of(&token);
        let hash = xxhash_rust::xxh3::xxh3_128(token.as_bytes());
        assert_eq!(
            u64::from_le_bytes(gid[..8].try_into().unwrap()),
            hash as u64
        );
        assert_eq!(
            u64::from_le_bytes(gid[8..].try_into().unwrap()),
            (hash >> 64) as u64
        );
        assert_ne!(gid, gid_of(&format!("{token}x")));
    }
}
