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
/// query (a late joiner gets the latest). On the wire and in JSON its counters are written out
/// beside the other fields, in the order the wire has always had (`ProgressFields`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(into = "ProgressFields", from = "ProgressFields")]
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
    /// Frontiers left that the robot cannot reach or gave up (centroids): at the end, an
    /// exploration that stopped short says where.
    pub frontiers_left: Vec<Point2>,
    /// Tap points given up (their approach could not be driven to, or the tap was refused).
    pub tap_points_unreachable: Vec<Point2>,
}

impl Message for MissionProgress {
    const KIND: MessageKind = MessageKind::MissionProgress;
}

/// [`MissionProgress`] as it is serialised: flat, `round` first as it always was.
#[derive(Serialize, Deserialize)]
struct ProgressFields {
    stamp_ns: u64,
    phase: MissionPhase,
    round: u32,
    taps_done: u32,
    taps_left: u32,
    taps_skipped: u32,
    taps_retried: u32,
    taps_bisected: u32,
    nav_failures: u32,
    frontiers_visited: u32,
    frontiers_blacklisted: u32,
    exploration_complete: bool,
    detail: String,
    tour_left: Vec<Point2>,
    frontier_goal: Option<Point2>,
    frontiers_left: Vec<Point2>,
    tap_points_unreachable: Vec<Point2>,
}

impl From<MissionProgress> for ProgressFields {
    fn from(progress: MissionProgress) -> Self {
        let counters = progress.counters;
        Self {
            stamp_ns: progress.stamp_ns,
            phase: progress.phase,
            round: counters.rounds,
            taps_done: progress.taps_done,
            taps_left: progress.taps_left,
            taps_skipped: counters.taps_skipped,
            taps_retried: counters.taps_retried,
            taps_bisected: counters.taps_bisected,
            nav_failures: counters.nav_failures,
            frontiers_visited: counters.frontiers_visited,
            frontiers_blacklisted: counters.frontiers_blacklisted,
            exploration_complete: progress.exploration_complete,
            detail: progress.detail,
            tour_left: progress.tour_left,
            frontier_goal: progress.frontier_goal,
            frontiers_left: progress.frontiers_left,
            tap_points_unreachable: progress.tap_points_unreachable,
        }
    }
}

impl From<ProgressFields> for MissionProgress {
    fn from(fields: ProgressFields) -> Self {
        Self {
            stamp_ns: fields.stamp_ns,
            phase: fields.phase,
            counters: MissionCounters {
                rounds: fields.round,
                nav_failures: fields.nav_failures,
                taps_skipped: fields.taps_skipped,
                taps_retried: fields.taps_retried,
                taps_bisected: fields.taps_bisected,
                frontiers_visited: fields.frontiers_visited,
                frontiers_blacklisted: fields.frontiers_blacklisted,
            },
            taps_done: fields.taps_done,
            taps_left: fields.taps_left,
            exploration_complete: fields.exploration_complete,
            detail: fields.detail,
            tour_left: fields.tour_left,
            frontier_goal: fields.frontier_goal,
            frontiers_left: fields.frontiers_left,
            tap_points_unreachable: fields.tap_points_unreachable,
        }
    }
}
