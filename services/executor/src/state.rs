//! What the executor keeps on disk beside what the mapper holds: the tap in flight (resent under
//! the same id after a restart, so it is neither lost nor done twice), the tap points and
//! frontiers given up, and the mission's counters. Written atomically (a temporary file renamed
//! over the old one) after every change; a journal line per tap request and acknowledgement.

use std::{
    io::Write,
    path::{Path, PathBuf},
};

use serde::{Deserialize, Serialize};
use tapmap_schemas::{MissionCounters, Point2, Pose2D, TapRequest};

#[derive(Debug, thiserror::Error)]
pub enum StateError {
    #[error("cannot write {path}: {source}")]
    Write {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("cannot read {path}: {source}")]
    Read {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("{path} is not an executor state file: {reason}")]
    Corrupt { path: PathBuf, reason: String },
}

#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct MissionState {
    pub mission_id: String,
    /// The tap asked of the tap head and not yet acknowledged.
    pub in_flight: Option<TapRequest>,
    /// Tap points given up (no way to reach them).
    pub skipped: Vec<Point2>,
    /// Frontier goals given up.
    pub blacklist: Vec<Point2>,
    /// Frontier goals reached, to notice one that keeps coming back.
    pub frontiers_reached: Vec<Point2>,
    pub counters: MissionCounters,
    pub complete: bool,
    /// Tap points whose approach failed once (planned again before being given up).
    #[serde(default)]
    pub failed_approaches: Vec<Point2>,
    /// At the end: the frontiers the last plan could not send the robot to (centroids).
    #[serde(default)]
    pub frontiers_left: Vec<Point2>,
    /// Where the robot arrived to tap or explore, newest last (the latest few): where a robot
    /// that finds nothing in reach backs off to.
    #[serde(default)]
    pub stops: Vec<Pose2D>,
    /// Where it backed off to since a plan last had a frontier in reach.
    #[serde(default)]
    pub retreats: Vec<Point2>,
}

/// The state file and its journal.
pub struct StateFile {
    path: PathBuf,
    journal: PathBuf,
}

impl StateFile {
    pub fn new(path: &Path) -> Self {
        let mut journal = path.as_os_str().to_owned();
        journal.push(".journal");
        Self {
            path: path.to_owned(),
            journal: PathBuf::from(journal),
        }
    }

    pub fn journal_path(&self) -> &Path {
        &self.journal
    }

    /// The saved state, or a fresh one for `mission_id` when there is none. A state of another
    /// mission is an error: its taps are not this mission's.
    pub fn load_or_new(&self, mission_id: &str) -> Result<MissionState, StateError> {
        let text = match std::fs::read_to_string(&self.path) {
            Ok(text) => text,
            Err(err) if err.kind() == std::io::ErrorKind::NotFound => {
                return Ok(MissionState {
                    mission_id: mission_id.to_string(),
                    ..MissionState::default()
                })
            }
            Err(source) => {
                return Err(StateError::Read {
                    path: self.path.clone(),
                    source,
                })
            }
        };
        let state: MissionState =
            serde_json::from_str(&text).map_err(|err| StateError::Corrupt {
                path: self.path.clone(),
                reason: err.to_string(),
            })?;
        if state.mission_id != mission_id {
            return Err(StateError::Corrupt {
                path: self.path.clone(),
                reason: format!(
                    "it belongs to mission {:?}, not {mission_id:?}",
                    state.mission_id
                ),
            });
        }
        Ok(state)
    }

    pub fn save(&self, state: &MissionState) -> Result<(), StateError> {
        let write_error = |source| StateError::Write {
            path: self.path.clone(),
            source,
        };
        let mut temporary = self.path.as_os_str().to_owned();
        temporary.push(".tmp");
        let temporary = PathBuf::from(temporary);
        let bytes = serde_json::to_vec_pretty(state).map_err(|err| {
            write_error(std::io::Error::new(std::io::ErrorKind::InvalidData, err))
        })?;
        let mut file = std::fs::File::create(&temporary).map_err(write_error)?;
        file.write_all(&bytes).map_err(write_error)?;
        file.sync_all().map_err(write_error)?;
        std::fs::rename(&temporary, &self.path).map_err(write_error)
    }

    /// Appends one line to the journal (`requested <tap_id>`, `stored <tap_id> <seq>`).
    pub fn journal(&self, line: &str) -> Result<(), StateError> {
        let mut file = std::fs::OpenOptions::new()
            .create(true)
            .append(true)
            .open(&self.journal)
            .map_err(|source| StateError::Write {
                path: self.journal.clone(),
                source,
            })?;
        writeln!(file, "{line}").map_err(|source| StateError::Write {
            path: self.journal.clone(),
            source,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn state_survives_a_save_and_refuses_another_mission() {
        let dir = tempfile::tempdir().unwrap();
        let file = StateFile::new(&dir.path().join("executor.json"));
        let mut state = file.load_or_new("m1").unwrap();
        assert_eq!(state.mission_id, "m1");
        state.skipped.push(Point2::new(1.0, 2.0));
        state.counters.nav_failures = 3;
        file.save(&state).unwrap();
        assert_eq!(file.load_or_new("m1").unwrap(), state);
        let err = file.load_or_new("m2").unwrap_err().to_string();
        assert!(err.contains("belongs to mission"), "{err}");
        std::fs::write(dir.path().join("executor.json"), b"{ not json").unwrap();
        assert!(file.load_or_new("m1").is_err());
        file.journal("requested t1").unwrap();
        file.journal("stored t1 1").unwrap();
        let journal = std::fs::read_to_string(file.journal_path()).unwrap();
        assert_eq!(journal, "requested t1\nstored t1 1\n");
    }
}
