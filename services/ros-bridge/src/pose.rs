//! The robot's pose from tf, as often as tapmap wants it: both ROS 1 and ROS 2 feed their
//! transforms in here and publish what [`PoseFollower::due`] hands out.

use std::time::{Duration, Instant};

use tapmap_runtime::wall_clock_ns;
use tapmap_schemas::RobotPose;

use crate::{
    convert::pose_from_transform,
    tf::{LookupError, TfBuffer, Transform3},
};

pub struct PoseFollower {
    tf: TfBuffer,
    map_frame: String,
    base_frame: String,
    every: Duration,
    last: Option<(RobotPose, Instant)>,
    pending: bool,
}

impl PoseFollower {
    pub fn new(map_frame: &str, base_frame: &str, every: Duration) -> Self {
        Self {
            tf: TfBuffer::default(),
            map_frame: map_frame.to_string(),
            base_frame: base_frame.to_string(),
            every,
            last: None,
            pending: false,
        }
    }

    pub fn tf(&self) -> &TfBuffer {
        &self.tf
    }

    /// base_link ← `frame`, e.g. where a sweep's laser sits; an empty frame (a sensor that
    /// names none) is base_link itself.
    pub fn base_from_frame(&self, frame: &str) -> Result<Transform3, LookupError> {
        if frame.is_empty()
            || crate::tf::frame_name(frame) == crate::tf::frame_name(&self.base_frame)
        {
            return Ok(Transform3::IDENTITY);
        }
        Ok(self.tf.lookup(&self.base_frame, frame)?.target_from_source)
    }

    /// Records one transform (`stamp_ns` of a static one is ignored: it holds forever). False
    /// when it is not a rigid transform.
    pub fn insert(
        &mut self,
        parent: &str,
        child: &str,
        parent_from_child: Transform3,
        stamp_ns: u64,
        is_static: bool,
    ) -> bool {
        // A static transform is stamped as new as can be, so it never makes a chain look old.
        let stamp_ns = if is_static { u64::MAX } else { stamp_ns };
        let kept = self.tf.insert(parent, child, parent_from_child, stamp_ns);
        self.pending |= kept;
        kept
    }

    /// The pose to publish now: `Ok(None)` when nothing changed or the last one went out less
    /// than the period ago; an error while the chain map ← base_link is incomplete.
    pub fn due(&mut self, now: Instant) -> Result<Option<RobotPose>, LookupError> {
        if !self.pending
            || self
                .last
                .as_ref()
                .is_some_and(|(_, at)| now.duration_since(*at) < self.every)
        {
            return Ok(None);
        }
        self.pending = false;
        let found = self.tf.lookup(&self.map_frame, &self.base_frame)?;
        let pose = RobotPose {
            stamp_ns: if found.stamp_ns == u64::MAX {
                wall_clock_ns()
            } else {
                found.stamp_ns
            },
            map_from_base_link: pose_from_transform(&found.target_from_source),
        };
        if self.last.as_ref().is_some_and(|(last, _)| *last == pose) {
            return Ok(None);
        }
        self.last = Some((pose, now));
        Ok(Some(pose))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn poses_come_at_most_once_a_period_and_only_when_changed() {
        let mut follower = PoseFollower::new("map", "base_link", Duration::from_millis(50));
        let t0 = Instant::now();
        follower.insert("map", "odom", Transform3::planar(1.0, 0.0, 0.0), 10, false);
        assert!(follower.due(t0).is_err(), "no odom -> base_link yet");
        follower.insert(
            "odom",
            "base_link",
            Transform3::planar(0.5, 0.0, 0.0),
            20,
            false,
        );
        let first = follower.due(t0).unwrap().expect("a pose");
        assert_eq!(first.map_from_base_link.x_m, 1.5);
        assert_eq!(first.stamp_ns, 10);
        follower.insert(
            "odom",
            "base_link",
            Transform3::planar(0.6, 0.0, 0.0),
            30,
            false,
        );
        assert_eq!(follower.due(t0 + Duration::from_millis(10)).unwrap(), None);
        let second = follower
            .due(t0 + Duration::from_millis(60))
            .unwrap()
            .expect("due");
        assert!((second.map_from_base_link.x_m - 1.6).abs() < 1e-12);
        assert_eq!(follower.due(t0 + Duration::from_secs(1)).unwrap(), None);
    }
}
