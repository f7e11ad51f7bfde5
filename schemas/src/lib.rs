//! Every tapmap message, every key expression, and the one `encode`/`decode` pair.
//!
//! * [`keys`] builds every Zenoh key expression from a robot id; no other crate writes a key.
//! * [`codec`] frames each message in a versioned envelope (wire version + message kind) around
//!   postcard bytes, and rejects truncated input, trailing bytes, unknown versions and the wrong
//!   kind of message with a typed [`DecodeError`].
//! * The message modules follow DESIGN.md's data flow: the occupancy grid and pose from SLAM,
//!   navigation, the tap chain (request → raw clip → clean clip → observation), the material map,
//!   the tap plan and service status.
//!
//! Units are SI and frames REP-103 (x forward, y left, yaw counter-clockwise); every position is
//! in the `map` frame unless its name says otherwise.

mod audio;
pub mod codec;
mod geometry;
mod grid;
pub mod json;
pub mod keys;
mod material;
mod mission;
mod nav;
mod plan;
pub mod services;
mod sim;
mod status;
mod tap;

pub use audio::{CleanClip, RawClip, Samples};
pub use codec::{
    decode, encode, DecodeError, Message, MessageKind, OLDEST_READABLE_WIRE_VERSION, WIRE_VERSION,
};
pub use geometry::{wrap_angle_rad, Point2, Pose2D};
pub use grid::{OccupancyGrid, RobotPose, CELL_UNKNOWN};
pub use keys::{KeyError, Keys};
pub use material::{
    ClassNameError, FusedSegment, Material, MaterialMap, MaterialMapUpdate, MaterialObservation,
    MaterialSpan, ObservationAck, StoredObservation,
};
pub use mission::{MissionCounters, MissionPhase, MissionProgress};
pub use nav::{NavCancel, NavGoal, NavState, NavStatus};
pub use plan::{PlanParams, PlanRequest, PlannedTap, TapPlan};
pub use sim::{ContactHit, LaserScan, SimState, TapContact};
pub use status::{Counter, ServiceState, ServiceStatus};
pub use tap::{SegmentRef, TapContext, TapId, TapRequest, Tapped};

/// Why a decoded message is not acceptable even though its bytes parsed.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("{0}")]
pub struct InvalidMessage(pub String);

impl InvalidMessage {
    pub(crate) fn new(text: impl Into<String>) -> Self {
        Self(text.into())
    }
}
