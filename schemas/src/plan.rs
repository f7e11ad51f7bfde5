use serde::{Deserialize, Serialize};

use crate::{
    codec::{finite, Message, MessageKind},
    InvalidMessage, Point2, Pose2D, SegmentRef,
};

/// The parameters of tap-point planning (the paper's σ and γ, and Shi-Tomasi's knobs).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct PlanParams {
    /// Spacing of taps along a segment (γ), metres.
    pub gamma_m: f64,
    /// Minimum boundary component length (σ), cells.
    pub sigma_cells: u32,
    /// goodFeaturesToTrack's qualityLevel.
    pub corner_quality_level: f64,
    /// goodFeaturesToTrack's minDistance, metres.
    pub corner_min_distance_m: f64,
    /// goodFeaturesToTrack's blockSize, cells.
    pub corner_block_size: u32,
    /// How far from the boundary the robot's base stands to tap, metres.
    pub standoff_m: f64,
    /// The robot's footprint radius plus the inflation its navigation keeps from obstacles
    /// (on a ROS robot, the costmap's inscribed radius): the planner offers only approach poses
    /// and frontier goals at least this far from obstacles, so the navigation will take them.
    pub robot_radius_m: f64,
    /// Tap each segment's two ends too, `robot_radius_m` plus a cell in from them, with the
    /// taps between spread evenly, at most γ apart (the adaptive strategy: a material change at a
    /// corner, or a flush door at a segment's end, gets a tap beside it instead of one up to γ/2
    /// away). An end that runs on into unknown is not an end yet and gets none. Off, the taps
    /// are the paper's: γ apart, centred on the segment. Since wire version 4.
    pub tap_segment_ends: bool,
}

impl Default for PlanParams {
    fn default() -> Self {
        Self {
            gamma_m: 1.0,
            sigma_cells: 25,
            corner_quality_level: 0.01,
            corner_min_distance_m: 0.2,
            corner_block_size: 3,
            standoff_m: 0.35,
            robot_radius_m: 0.2,
            tap_segment_ends: false,
        }
    }
}

/// Ask the planner for a tap plan and the next frontier.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PlanRequest {
    pub map_from_base_link: Pose2D,
    pub params: PlanParams,
    /// Frontier goals the robot failed to reach: frontiers near them are skipped.
    pub blacklist: Vec<Point2>,
}

impl Message for PlanRequest {
    const KIND: MessageKind = MessageKind::PlanRequest;

    fn validate(&self) -> Result<(), InvalidMessage> {
        self.map_from_base_link.validate("map_from_base_link")?;
        for point in &self.blacklist {
            point.validate("blacklist")?;
        }
        self.params.validate()
    }

    fn decode_legacy(version: u8, body: &[u8]) -> Option<Result<(Self, usize), postcard::Error>> {
        (version <= 3).then(|| {
            crate::codec::take_legacy::<legacy::PlanRequestV3>(body)
                .map(|(old, used)| (old.into(), used))
        })
    }
}

impl PlanParams {
    /// Every number finite and in its range (a NaN γ would plan nothing, forever).
    pub(crate) fn validate(&self) -> Result<(), InvalidMessage> {
        for (name, value) in [
            ("gamma_m", self.gamma_m),
            ("corner_quality_level", self.corner_quality_level),
            ("corner_min_distance_m", self.corner_min_distance_m),
            ("standoff_m", self.standoff_m),
            ("robot_radius_m", self.robot_radius_m),
        ] {
            finite(name, value)?;
        }
        if self.gamma_m <= 0.0 {
            return Err(InvalidMessage::new("gamma_m must be positive"));
        }
        if !(self.corner_quality_level > 0.0 && self.corner_quality_level <= 1.0) {
            return Err(InvalidMessage::new(
                "corner_quality_level must be in (0, 1]",
            ));
        }
        if self.corner_min_distance_m < 0.0 || self.standoff_m < 0.0 {
            return Err(InvalidMessage::new(
                "corner_min_distance_m and standoff_m must not be negative",
            ));
        }
        if !(0.0..=5.0).contains(&self.robot_radius_m) {
            return Err(InvalidMessage::new(
                "robot_radius_m must be between 0 and 5 metres",
            ));
        }
        Ok(())
    }
}

/// One point to tap.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct PlannedTap {
    pub tap_point: Point2,
    /// Heading that faces the boundary, perpendicular to it.
    pub tap_yaw_rad: f64,
    /// Where the base stands to tap: in free space, reachable, `standoff_m` from the boundary.
    pub approach: Pose2D,
    pub segment: SegmentRef,
}

/// The planner's answer: what to tap, in which order, and where to explore next.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TapPlan {
    /// Stamp of the occupancy grid the plan was computed from.
    pub map_stamp_ns: u64,
    pub params: PlanParams,
    pub taps: Vec<PlannedTap>,
    /// Visiting order: indices into `taps`.
    pub tour: Vec<u32>,
    /// Path length of the tour through free space, metres.
    pub tour_length_m: f64,
    /// The next frontier goal; `None` when no frontier is left to drive to.
    pub frontier_goal: Option<Pose2D>,
    /// No frontier is left at all: none to drive to and none left over.
    pub exploration_complete: bool,
    /// Frontiers no goal was chosen for (no place the robot fits sees them, or given up):
    /// their centroids. Non-empty when the plan has no goal means exploration stopped short.
    pub frontiers_left: Vec<Point2>,
}

impl Message for TapPlan {
    const KIND: MessageKind = MessageKind::TapPlan;

    fn validate(&self) -> Result<(), InvalidMessage> {
        self.params.validate()?;
        for tap in &self.taps {
            tap.tap_point.validate("taps.tap_point")?;
            finite("taps.tap_yaw_rad", tap.tap_yaw_rad)?;
            tap.approach.validate("taps.approach")?;
            tap.segment.start.validate("taps.segment.start")?;
            tap.segment.end.validate("taps.segment.end")?;
        }
        finite("tour_length_m", self.tour_length_m)?;
        if let Some(goal) = &self.frontier_goal {
            goal.validate("frontier_goal")?;
        }
        for point in &self.frontiers_left {
            point.validate("frontiers_left")?;
        }
        if let Some(bad) = self.tour.iter().find(|i| **i as usize >= self.taps.len()) {
            return Err(InvalidMessage::new(format!(
                "tour index {bad} is past the {} taps",
                self.taps.len()
            )));
        }
        Ok(())
    }

    fn decode_legacy(version: u8, body: &[u8]) -> Option<Result<(Self, usize), postcard::Error>> {
        (version <= 3).then(|| {
            crate::codec::take_legacy::<legacy::TapPlanV3>(body)
                .map(|(old, used)| (old.into(), used))
        })
    }
}

/// Wire versions 2 and 3, before [`PlanParams::tap_segment_ends`]: their plans are the paper's
/// (taps γ apart, centred on each segment). Kept so that a planner or executor of the version
/// before still works with this one.
mod legacy {
    use serde::Deserialize;

    use super::{PlanParams, PlanRequest, PlannedTap, TapPlan};
    use crate::{Point2, Pose2D};

    #[derive(Deserialize)]
    pub(super) struct PlanParamsV3 {
        gamma_m: f64,
        sigma_cells: u32,
        corner_quality_level: f64,
        corner_min_distance_m: f64,
        corner_block_size: u32,
        standoff_m: f64,
        robot_radius_m: f64,
    }

    impl From<PlanParamsV3> for PlanParams {
        fn from(old: PlanParamsV3) -> Self {
            Self {
                gamma_m: old.gamma_m,
                sigma_cells: old.sigma_cells,
                corner_quality_level: old.corner_quality_level,
                corner_min_distance_m: old.corner_min_distance_m,
                corner_block_size: old.corner_block_size,
                standoff_m: old.standoff_m,
                robot_radius_m: old.robot_radius_m,
                tap_segment_ends: false,
            }
        }
    }

    #[derive(Deserialize)]
    pub(super) struct PlanRequestV3 {
        map_from_base_link: Pose2D,
        params: PlanParamsV3,
        blacklist: Vec<Point2>,
    }

    impl From<PlanRequestV3> for PlanRequest {
        fn from(old: PlanRequestV3) -> Self {
            Self {
                map_from_base_link: old.map_from_base_link,
                params: old.params.into(),
                blacklist: old.blacklist,
            }
        }
    }

    #[derive(Deserialize)]
    pub(super) struct TapPlanV3 {
        map_stamp_ns: u64,
        params: PlanParamsV3,
        taps: Vec<PlannedTap>,
        tour: Vec<u32>,
        tour_length_m: f64,
        frontier_goal: Option<Pose2D>,
        exploration_complete: bool,
        frontiers_left: Vec<Point2>,
    }

    impl From<TapPlanV3> for TapPlan {
        fn from(old: TapPlanV3) -> Self {
            Self {
                map_stamp_ns: old.map_stamp_ns,
                params: old.params.into(),
                taps: old.taps,
                tour: old.tour,
                tour_length_m: old.tour_length_m,
                frontier_goal: old.frontier_goal,
                exploration_complete: old.exploration_complete,
                frontiers_left: old.frontiers_left,
            }
        }
    }
}
