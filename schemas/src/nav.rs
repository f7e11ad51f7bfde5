use serde::{Deserialize, Serialize};

use crate::{
    codec::{Message, MessageKind},
    InvalidMessage, Pose2D,
};

/// Drive the robot base to a pose (move_base's goal, or the sim's navigator).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct NavGoal {
    /// Chosen by the sender, unique within a mission; a re-sent goal keeps its id.
    pub goal_id: u64,
    pub stamp_ns: u64,
    pub target: Pose2D,
    pub position_tolerance_m: f32,
    pub yaw_tolerance_rad: f32,
}

impl Message for NavGoal {
    const KIND: MessageKind = MessageKind::NavGoal;

    fn validate(&self) -> Result<(), InvalidMessage> {
        self.target.validate("target")?;
        if !(self.position_tolerance_m >= 0.0 && self.yaw_tolerance_rad >= 0.0) {
            return Err(InvalidMessage::new("tolerances must be non-negative"));
        }
        Ok(())
    }
}

/// Abandon a goal (actionlib's cancel).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct NavCancel {
    pub goal_id: u64,
}

impl Message for NavCancel {
    const KIND: MessageKind = MessageKind::NavCancel;
}

/// The states of actionlib's GoalStatus that tapmap distinguishes.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub enum NavState {
    Pending,
    Active,
    Succeeded,
    Aborted,
    Preempted,
    Rejected,
}

impl NavState {
    /// True once the goal can no longer change state.
    pub fn is_final(self) -> bool {
        matches!(
            self,
            Self::Succeeded | Self::Aborted | Self::Preempted | Self::Rejected
        )
    }
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct NavStatus {
    pub goal_id: u64,
    pub stamp_ns: u64,
    pub state: NavState,
    /// Why, for a failure; free text for people.
    pub detail: String,
}

impl Message for NavStatus {
    const KIND: MessageKind = MessageKind::NavStatus;
}
