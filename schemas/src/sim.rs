use serde::{Deserialize, Serialize};

use crate::{
    codec::{finite, Message, MessageKind},
    InvalidMessage, Material, Pose2D, TapId,
};

/// One 2D LiDAR sweep in the `base_link` frame (sensor_msgs/LaserScan): beam `i` points at
/// `angle_min_rad + i * angle_increment_rad`, counter-clockwise from the robot's x axis. A range
/// outside `range_min_m..=range_max_m` (or not finite) is "no return".
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct LaserScan {
    pub stamp_ns: u64,
    pub angle_min_rad: f32,
    pub angle_increment_rad: f32,
    pub range_min_m: f32,
    pub range_max_m: f32,
    pub ranges_m: Vec<f32>,
}

impl LaserScan {
    /// The median of the valid returns within `half_width_rad` of straight ahead.
    pub fn range_ahead(&self, half_width_rad: f32) -> Option<f32> {
        let mut returns: Vec<f32> = self
            .ranges_m
            .iter()
            .enumerate()
            .filter(|(i, _)| {
                let angle = self.angle_min_rad + *i as f32 * self.angle_increment_rad;
                crate::wrap_angle_rad(f64::from(angle)).abs() <= f64::from(half_width_rad)
            })
            .map(|(_, r)| *r)
            .filter(|r| r.is_finite() && *r >= self.range_min_m && *r <= self.range_max_m)
            .collect();
        if returns.is_empty() {
            return None;
        }
        returns.sort_by(f32::total_cmp);
        Some(returns[returns.len() / 2])
    }

    /// The valid return whose end lies nearest to `target_m` (x forward, y left, in the scan's
    /// frame), if one lies within `within_m` of it: its bearing (counter-clockwise from
    /// straight ahead, radians) and range (metres).
    pub fn return_nearest(&self, target_m: (f32, f32), within_m: f32) -> Option<(f32, f32)> {
        let mut nearest: Option<(f32, (f32, f32))> = None;
        for (i, range) in self.ranges_m.iter().enumerate() {
            if !(range.is_finite() && *range >= self.range_min_m && *range <= self.range_max_m) {
                continue;
            }
            let angle = self.angle_min_rad + i as f32 * self.angle_increment_rad;
            let (x, y) = (range * angle.cos(), range * angle.sin());
            let off_m = (x - target_m.0).hypot(y - target_m.1);
            if off_m <= within_m && nearest.is_none_or(|(best, _)| off_m < best) {
                let bearing = crate::wrap_angle_rad(f64::from(angle)) as f32;
                nearest = Some((off_m, (bearing, *range)));
            }
        }
        nearest.map(|(_, found)| found)
    }
}

impl Message for LaserScan {
    const KIND: MessageKind = MessageKind::LaserScan;

    fn validate(&self) -> Result<(), InvalidMessage> {
        finite("angle_min_rad", self.angle_min_rad as f64)?;
        finite("angle_increment_rad", self.angle_increment_rad as f64)?;
        if !(self.range_min_m >= 0.0 && self.range_max_m > self.range_min_m) {
            return Err(InvalidMessage::new(
                "a scan needs 0 <= range_min_m < range_max_m",
            ));
        }
        Ok(())
    }
}

/// What the solenoid's tip met: the simulator's answer to a simulated tap head (the real tap
/// head hears it instead).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ContactHit {
    pub material: Material,
    /// The world object that was hit ("" for plain walls).
    pub object: String,
    /// Relative size of the object (1 = the data set's typical object); changes its sound.
    pub size: f32,
    /// Where on the object the tip struck, 0..1 from one edge to the other.
    pub position: f32,
    /// Distance from the tip at rest to the surface along the stroke, metres.
    pub depth_m: f32,
}

/// The simulator's answer to `sim/contact`: what a tap fired now would hit.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TapContact {
    /// Simulated time of the tap.
    pub stamp_ns: u64,
    pub tap_id: TapId,
    /// `None`: the tip hit nothing within its stroke (an empty tap).
    pub hit: Option<ContactHit>,
    /// Where the robot really was (the sim knows; SLAM's estimate is on `pose`).
    pub true_map_from_base_link: Pose2D,
}

impl Message for TapContact {
    const KIND: MessageKind = MessageKind::TapContact;

    fn validate(&self) -> Result<(), InvalidMessage> {
        self.tap_id.validate()?;
        self.true_map_from_base_link
            .validate("true_map_from_base_link")?;
        if let Some(hit) = &self.hit {
            if !(hit.size.is_finite() && hit.size > 0.0 && (0.0..=1.0).contains(&hit.position)) {
                return Err(InvalidMessage::new(
                    "a contact needs size > 0 and position in 0..=1",
                ));
            }
        }
        Ok(())
    }
}

/// The simulator's own account: its clock and odometry (published on `sim/state` and answered
/// on query).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SimState {
    /// Simulated time since the mission started.
    pub sim_time_ns: u64,
    pub distance_m: f64,
    pub rotation_rad: f64,
    pub goals: u64,
    pub taps: u64,
    pub true_map_from_base_link: Pose2D,
}

impl Message for SimState {
    const KIND: MessageKind = MessageKind::SimState;

    fn validate(&self) -> Result<(), InvalidMessage> {
        self.true_map_from_base_link
            .validate("true_map_from_base_link")
    }
}
