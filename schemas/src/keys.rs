//! Every key expression tapmap uses, built from a robot id: `tapmap/<robot_id>/…`.
//!
//! This is the only place a key is spelled out. Services ask [`Keys`] for them.

use crate::TapId;

/// Errors from building keys out of names.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum KeyError {
    #[error("{what} {value:?} must be 1-{max} characters of A-Z a-z 0-9 - _ .")]
    BadName {
        what: &'static str,
        value: String,
        max: usize,
    },
}

/// True when `value` can be one chunk of a key expression (no `/`, `*`, `$`, `?`, `#`, ...).
pub(crate) fn is_key_segment(value: &str, max_len: usize) -> bool {
    !value.is_empty()
        && value.len() <= max_len
        && value
            .bytes()
            .all(|b| b.is_ascii_alphanumeric() || matches!(b, b'-' | b'_' | b'.'))
        && value != "."
        && value != ".."
}

const ROOT: &str = "tapmap";
const NAME_MAX: usize = 64;

/// The key expressions of one robot.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Keys {
    prefix: String,
}

impl Keys {
    pub fn new(robot_id: &str) -> Result<Self, KeyError> {
        check_name("robot id", robot_id)?;
        Ok(Self {
            prefix: format!("{ROOT}/{robot_id}"),
        })
    }

    /// The robot these keys belong to.
    pub fn robot_id(&self) -> &str {
        &self.prefix[ROOT.len() + 1..]
    }

    fn key(&self, suffix: &str) -> String {
        format!("{}/{suffix}", self.prefix)
    }

    /// Everything of this robot (for access-control rules and recording).
    pub fn all(&self) -> String {
        self.key("**")
    }

    /// The SLAM occupancy grid (published by sim or ros-bridge; the mapper answers queries with
    /// the latest one it stored).
    pub fn occupancy(&self) -> String {
        self.key("map/occupancy")
    }

    /// The robot's pose in the map frame.
    pub fn pose(&self) -> String {
        self.key("pose")
    }

    /// The 2D LiDAR's sweeps (sensor_msgs/LaserScan in `base_link`).
    pub fn scan(&self) -> String {
        self.key("scan")
    }

    pub fn nav_goal(&self) -> String {
        self.key("nav/goal")
    }

    pub fn nav_status(&self) -> String {
        self.key("nav/status")
    }

    pub fn nav_cancel(&self) -> String {
        self.key("nav/cancel")
    }

    /// Where one tap is asked of the tap head (a query carrying the
    /// [`TapRequest`](crate::TapRequest)). The reply is the mapper's acknowledgement once the
    /// tap's observation is stored, so the asker knows the tap is done, and resends (same tap
    /// id) until then; a resend of a finished tap is answered without tapping again.
    pub fn tap_request(&self, tap_id: &TapId) -> String {
        self.key(&format!("tap/request/{tap_id}"))
    }

    pub fn tap_request_all(&self) -> String {
        self.key("tap/request/*")
    }

    pub fn audio_raw(&self, tap_id: &TapId) -> String {
        self.key(&format!("audio/raw/{tap_id}"))
    }

    pub fn audio_raw_all(&self) -> String {
        self.key("audio/raw/*")
    }

    pub fn audio_clean(&self, tap_id: &TapId) -> String {
        self.key(&format!("audio/clean/{tap_id}"))
    }

    pub fn audio_clean_all(&self) -> String {
        self.key("audio/clean/*")
    }

    /// Where the tap head delivers one raw clip to the denoiser (a query carrying the
    /// [`RawClip`](crate::RawClip); the reply is the mapper's acknowledgement, passed back along
    /// the pipeline once the observation is stored).
    pub fn denoise(&self, tap_id: &TapId) -> String {
        self.key(&format!("pipeline/denoise/{tap_id}"))
    }

    pub fn denoise_all(&self) -> String {
        self.key("pipeline/denoise/*")
    }

    /// Where the denoiser delivers one clean clip to the classifier (a query carrying the
    /// [`CleanClip`](crate::CleanClip); the reply is the mapper's acknowledgement).
    pub fn classify(&self, tap_id: &TapId) -> String {
        self.key(&format!("pipeline/classify/{tap_id}"))
    }

    pub fn classify_all(&self) -> String {
        self.key("pipeline/classify/*")
    }

    /// Where one observation is delivered to the mapper (a query carrying the observation; the
    /// reply is the mapper's acknowledgement), and read back (a query without a payload; the
    /// reply is the stored `MaterialObservation`).
    pub fn observation(&self, tap_id: &TapId) -> String {
        self.key(&format!("material/observation/{tap_id}"))
    }

    pub fn observation_all(&self) -> String {
        self.key("material/observation/*")
    }

    /// The material map: queryable (the whole map) and live updates (one per change).
    pub fn material_map(&self) -> String {
        self.key("material/map")
    }

    /// A site's replica of the material map (a base station's mapper in replica mode): the
    /// same queryable and live updates as [`Keys::material_map`], kept when the link to the
    /// robot drops.
    pub fn replica_material_map(&self, site: &str) -> Result<String, KeyError> {
        check_name("site name", site)?;
        Ok(self.key(&format!("replica/{site}/material/map")))
    }

    /// A site replica's store of clean clips (as [`Keys::audio_clean`]).
    pub fn replica_audio_clean_all(&self, site: &str) -> Result<String, KeyError> {
        check_name("site name", site)?;
        Ok(self.key(&format!("replica/{site}/audio/clean/*")))
    }

    pub fn replica_audio_clean(&self, site: &str, tap_id: &TapId) -> Result<String, KeyError> {
        check_name("site name", site)?;
        Ok(self.key(&format!("replica/{site}/audio/clean/{tap_id}")))
    }

    /// A site replica's copy of the latest occupancy grid.
    pub fn replica_occupancy(&self, site: &str) -> Result<String, KeyError> {
        check_name("site name", site)?;
        Ok(self.key(&format!("replica/{site}/map/occupancy")))
    }

    /// The planner's queryable for tap plans.
    pub fn plan_taps(&self) -> String {
        self.key("plan/taps")
    }

    /// The executor's mission progress (published, and answered on query).
    pub fn mission_progress(&self) -> String {
        self.key("mission/progress")
    }

    /// The simulator's tapper: a query carrying the [`TapRequest`](crate::TapRequest) is
    /// answered with the [`TapContact`](crate::TapContact) the solenoid makes now.
    pub fn sim_contact(&self) -> String {
        self.key("sim/contact")
    }

    /// The simulator's clock and odometry (published, and answered on query).
    pub fn sim_state(&self) -> String {
        self.key("sim/state")
    }

    /// The liveliness token of one service.
    pub fn alive(&self, service: &str) -> Result<String, KeyError> {
        check_name("service name", service)?;
        Ok(self.key(&format!("alive/{service}")))
    }

    pub fn alive_all(&self) -> String {
        self.key("alive/*")
    }

    /// A service's status reports (published, and answered on query).
    pub fn status(&self, service: &str) -> Result<String, KeyError> {
        check_name("service name", service)?;
        Ok(self.key(&format!("status/{service}")))
    }

    pub fn status_all(&self) -> String {
        self.key("status/*")
    }

    /// The last chunk of a key expression (the tap id of `audio/raw/<tap_id>`, the service of
    /// `alive/<service>`).
    pub fn last_segment(key: &str) -> &str {
        key.rsplit('/').next().unwrap_or(key)
    }
}

fn check_name(what: &'static str, value: &str) -> Result<(), KeyError> {
    if is_key_segment(value, NAME_MAX) {
        Ok(())
    } else {
        Err(KeyError::BadName {
            what,
            value: value.to_string(),
            max: NAME_MAX,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn keys_are_under_the_robot() {
        let keys = Keys::new("jackal-1").unwrap();
        assert_eq!(keys.robot_id(), "jackal-1");
        assert_eq!(keys.occupancy(), "tapmap/jackal-1/map/occupancy");
        assert_eq!(keys.material_map(), "tapmap/jackal-1/material/map");
        let tap = TapId::new("m1-0007").unwrap();
        assert_eq!(
            keys.audio_clean(&tap),
            "tapmap/jackal-1/audio/clean/m1-0007"
        );
        assert_eq!(
            keys.alive("mapper").unwrap(),
            "tapmap/jackal-1/alive/mapper"
        );
        assert_eq!(Keys::last_segment(&keys.audio_raw(&tap)), "m1-0007");
        assert_eq!(
            keys.denoise(&tap),
            "tapmap/jackal-1/pipeline/denoise/m1-0007"
        );
        assert_eq!(keys.classify_all(), "tapmap/jackal-1/pipeline/classify/*");
    }

    #[test]
    fn names_that_would_break_a_key_are_refused() {
        for bad in ["", "a/b", "a*", "**", "x$y", "..", "a b", &"r".repeat(65)] {
            assert!(Keys::new(bad).is_err(), "{bad:?} accepted");
        }
        let keys = Keys::new("r").unwrap();
        assert!(keys.alive("map/per").is_err());
        assert!(TapId::new("t#1").is_err());
    }
}
