use serde::{Deserialize, Serialize};

use crate::{codec::finite, InvalidMessage};

/// `angle_rad` wrapped into [−π, π): the one angle wrap every crate uses (headings, turns,
/// bearings).
pub fn wrap_angle_rad(angle_rad: f64) -> f64 {
    use std::f64::consts::{PI, TAU};
    (angle_rad + PI).rem_euclid(TAU) - PI
}

/// A point in the `map` frame, metres.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct Point2 {
    pub x_m: f64,
    pub y_m: f64,
}

impl Point2 {
    pub const fn new(x_m: f64, y_m: f64) -> Self {
        Self { x_m, y_m }
    }

    pub fn distance_to(&self, other: &Point2) -> f64 {
        (self.x_m - other.x_m).hypot(self.y_m - other.y_m)
    }

    pub(crate) fn validate(&self, name: &str) -> Result<(), InvalidMessage> {
        finite(&format!("{name}.x_m"), self.x_m)?;
        finite(&format!("{name}.y_m"), self.y_m)
    }
}

/// A planar pose: position in metres and yaw in radians, counter-clockwise from +x (REP-103).
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct Pose2D {
    pub x_m: f64,
    pub y_m: f64,
    pub yaw_rad: f64,
}

impl Pose2D {
    pub const fn new(x_m: f64, y_m: f64, yaw_rad: f64) -> Self {
        Self { x_m, y_m, yaw_rad }
    }

    pub fn position(&self) -> Point2 {
        Point2::new(self.x_m, self.y_m)
    }

    pub(crate) fn validate(&self, name: &str) -> Result<(), InvalidMessage> {
        finite(&format!("{name}.x_m"), self.x_m)?;
        finite(&format!("{name}.y_m"), self.y_m)?;
        finite(&format!("{name}.yaw_rad"), self.yaw_rad)
    }
}
