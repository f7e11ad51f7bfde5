use serde::{Deserialize, Serialize};

use crate::{
    codec::{finite, Message, MessageKind},
    InvalidMessage, Material, Point2, Pose2D,
};

/// Identifies one tap for its whole life (request, clips, observation, storage).
///
/// It is the last segment of several key expressions, so it is limited to ASCII letters, digits,
/// `-`, `_` and `.`, 1 to 64 characters. Stores are idempotent by tap id: a retried observation
/// is stored once.
#[derive(Debug, Clone, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(transparent)]
pub struct TapId(String);

impl TapId {
    pub const MAX_LEN: usize = 64;

    pub fn new(id: impl Into<String>) -> Result<Self, InvalidMessage> {
        let id = TapId(id.into());
        id.validate()?;
        Ok(id)
    }

    pub fn as_str(&self) -> &str {
        &self.0
    }

    pub(crate) fn validate(&self) -> Result<(), InvalidMessage> {
        if crate::keys::is_key_segment(&self.0, Self::MAX_LEN) {
            Ok(())
        } else {
            Err(InvalidMessage::new(format!(
                "tap id {:?} must be 1-{} characters of A-Z a-z 0-9 - _ .",
                self.0,
                Self::MAX_LEN
            )))
        }
    }
}

impl std::fmt::Display for TapId {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.0)
    }
}

/// The boundary segment a tap point was planned on (from the planner's tap plan).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct SegmentRef {
    /// The planner's id for the segment in the plan that produced the tap.
    pub segment_id: u64,
    pub start: Point2,
    pub end: Point2,
}

impl SegmentRef {
    pub fn length_m(&self) -> f64 {
        self.start.distance_to(&self.end)
    }
}

/// What is known about a tap; it travels unchanged from the request to the observation, so each
/// stage can be restarted or replaced without losing where the sound came from.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TapContext {
    pub tap_id: TapId,
    /// The boundary point the tap aims at.
    pub tap_point: Point2,
    /// The heading the robot holds to face the boundary (perpendicular to it).
    pub tap_yaw_rad: f64,
    /// Where the robot believed it was when it tapped.
    pub map_from_base_link: Pose2D,
    pub segment: Option<SegmentRef>,
    /// The material that was really hit; only a simulated robot knows it (None on hardware).
    pub ground_truth: Option<Material>,
}

impl TapContext {
    pub(crate) fn validate(&self) -> Result<(), InvalidMessage> {
        self.tap_id.validate()?;
        self.tap_point.validate("tap_point")?;
        finite("tap_yaw_rad", self.tap_yaw_rad)?;
        self.map_from_base_link.validate("map_from_base_link")?;
        if let Some(segment) = &self.segment {
            segment.start.validate("segment.start")?;
            segment.end.validate("segment.end")?;
        }
        Ok(())
    }
}

/// Ask the tap head to fire the solenoid and record both microphones.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TapRequest {
    pub stamp_ns: u64,
    pub context: TapContext,
}

impl Message for TapRequest {
    const KIND: MessageKind = MessageKind::TapRequest;

    fn validate(&self) -> Result<(), InvalidMessage> {
        self.context.validate()
    }
}

/// A message about one tap, delivered hop by hop through the tap pipeline.
pub trait Tapped {
    fn context(&self) -> &TapContext;

    fn tap_id(&self) -> &TapId {
        &self.context().tap_id
    }
}

impl Tapped for TapRequest {
    fn context(&self) -> &TapContext {
        &self.context
    }
}

impl Tapped for crate::RawClip {
    fn context(&self) -> &TapContext {
        &self.context
    }
}

impl Tapped for crate::CleanClip {
    fn context(&self) -> &TapContext {
        &self.context
    }
}

impl Tapped for crate::MaterialObservation {
    fn context(&self) -> &TapContext {
        &self.context
    }
}
