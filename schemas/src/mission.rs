use serde::{Deserialize, Serialize};

use crate::codec::{Message, MessageKind};
use crate::Point2;

/// Where the executor's mission stands.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub enum MissionPhase {
    /// Waiting for the map, the pose, the planner.
    Starting,
    /// Visiting the tour's tap points.
    Tapping,
    /// Driving to the next frontier.
    Exploring,
    /// No frontier left and every reachable tap point done.
    Complete,
    /// Given up (see `detail`).
    Failed,
}

impl MissionPhase {
    pub fn is_final(self) -> bool {
        matches!(self, Self::Complete | Self::Failed)
    }
}

/// What a mission has done so far, in the executor's state file, its progress reports and the
/// mission's report alike.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct MissionCounters {
    /// Plan → tour → frontier rounds started (Algorithm 1's outer loop).
    pub rounds: u32,
    /// Drives that failed (to a tap point or a frontier).
    pub nav_failures: u32,
    /// Tap points given up (unreachable after retries).
    pub taps_skipped: u32,
    /// Empty taps tapped again after a fresh approach.
    pub taps_retried: u32,
    /// Taps the adaptive strategy added between taps that heard different materials.
    pub taps_bisected: u32,
    pub frontiers_visited: u32,
    pub frontiers_blacklisted: u32,
}

/// The executor's progress, published on `mission/progress` at every change and answered on
/// query (a late joiner gets the latest).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MissionProgress {
    /// Mission clock (the sim's simulated time, or wall time on a robot).
    pub stamp_ns: u64,
    pub phase: MissionPhase,
    pub counters: MissionCounters,
    /// Taps stored by the mapper in this mission, counting those before a restart.
    pub taps_done: u32,
    /// Tap points of the current tour not yet visited.
    pub taps_left: u32,
    pub exploration_complete: bool,
    pub detail: String,
    /// The tap points of the current tour still to visit, in visiting order (`map` frame), for
    /// operators' displays.
    pub tour_left: Vec<Point2>,
    /// Where the robot is driving to explore, while it explores.
    pub frontier_goal: Option<Point2>,
}

impl Message for MissionProgress {
    const KIND: MessageKind = MessageKind::MissionProgress;
}
