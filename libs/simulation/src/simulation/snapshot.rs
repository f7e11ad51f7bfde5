//! What the simulated robot keeps across a restart of its service, as a real robot's world
//! would: its true pose (the estimate and its error), the map it has built, its clock and
//! odometry, the taps it fired, its random generator's place, and the service's goals (those
//! finished, and the one in flight).
//!
//! The file is `TAPSIM` + a format version + postcard bytes, written atomically (a temporary
//! file beside it, synced, then renamed), so a `kill -9` at any moment leaves either the old
//! snapshot or the new one. A snapshot names the world it was taken in (a fingerprint of its
//! geometry and cells) and is refused for another.

use std::path::{Path, PathBuf};

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};
use tapmap_schemas::{LaserScan, NavGoal, NavStatus, Point2, Pose2D, TapContact, TapId};

use super::{NoiseParams, RobotParams, Simulation};
use crate::world::{Cell, World};

const MAGIC: &[u8; 6] = b"TAPSIM";
/// 2: the state and the map apart, a generation for the journal. 3: where the robot bumped.
const FORMAT_VERSION: u8 = 3;
/// The most finished goals a snapshot keeps (to answer a resend with its status).
pub const FINISHED_GOALS_KEPT: usize = 1024;

/// Why a snapshot cannot be used.
#[derive(Debug, thiserror::Error)]
pub enum SnapshotError {
    #[error("{path}: {source}")]
    Io {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error("not a tapmap sim snapshot (no TAPSIM header)")]
    NotASnapshot,
    #[error("snapshot format {found}, this build reads {FORMAT_VERSION}")]
    Version { found: u8 },
    #[error("snapshot is malformed: {0}")]
    Malformed(String),
    #[error("the snapshot was taken in another world (or another version of this one)")]
    OtherWorld,
}

/// The simulation's state but for its map and its taps: small enough to journal at every save.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub(super) struct SavedState {
    estimate: Pose2D,
    error: Pose2D,
    clock_ns: u64,
    distance_m: f64,
    rotation_rad: f64,
    goals: u64,
    rng_seed: [u8; 32],
    rng_stream: u64,
    rng_word_pos: u128,
    since_scan_m: f64,
    since_scan_rad: f64,
    /// Where the robot bumped into what its map does not show, oldest first.
    bumps: Vec<Point2>,
}

/// The simulation's own state.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
struct SavedSim {
    world_fingerprint: u64,
    state: SavedState,
    contacts: Vec<TapContact>,
    log_odds: Vec<f32>,
    /// One bit per cell: has any beam touched it.
    seen: Vec<u8>,
}

/// A sweep as the SLAM inserted it: replayed onto the snapshot's map, it gives the map again,
/// bit for bit.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct JournalScan {
    pub scan: LaserScan,
    pub at: Pose2D,
}

/// A restartable picture of the simulated robot and its service's goals.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SimSnapshot {
    /// Counts the snapshots written at one path: a journal belongs to the generation it names.
    pub generation: u64,
    sim: SavedSim,
    /// Goals that ended, with their final status (the latest [`FINISHED_GOALS_KEPT`]).
    pub finished_goals: Vec<NavStatus>,
    /// The goal being driven when the snapshot was taken.
    pub goal_in_flight: Option<NavGoal>,
    /// Sweeps from the journal, to insert after the map is restored.
    #[serde(skip)]
    pub(super) replay: Vec<JournalScan>,
    /// Journal records read over the snapshot, and bytes of a torn last record left out.
    #[serde(skip)]
    pub journal_records: usize,
    #[serde(skip)]
    pub journal_torn_bytes: usize,
}

/// A stable fingerprint of a world's geometry and cells (FNV-1a: the same in every build).
pub fn world_fingerprint(world: &World) -> u64 {
    let mut hash = 0xcbf2_9ce4_8422_2325u64;
    let mut eat = |bytes: &[u8]| {
        for byte in bytes {
            hash = (hash ^ u64::from(*byte)).wrapping_mul(0x0000_0100_0000_01b3);
        }
    };
    eat(&world.resolution_m.to_le_bytes());
    eat(&world.origin.x_m.to_le_bytes());
    eat(&world.origin.y_m.to_le_bytes());
    eat(&world.width.to_le_bytes());
    eat(&world.height.to_le_bytes());
    for y in 0..world.height as i64 {
        for x in 0..world.width as i64 {
            match world.cell(x, y) {
                Some(Cell::Solid(material)) => {
                    eat(&[1]);
                    eat(material.name().as_bytes());
                }
                _ => eat(&[0]),
            }
        }
    }
    hash
}

impl Simulation {
    /// The robot as it is now; `finished_goals` and `goal_in_flight` are the service's to fill.
    pub fn snapshot(&self) -> SimSnapshot {
        let (log_odds, seen) = self.mapper.cells();
        let mut seen_bits = vec![0u8; seen.len().div_ceil(8)];
        for (index, _) in seen.iter().enumerate().filter(|(_, seen)| **seen) {
            seen_bits[index / 8] |= 1 << (index % 8);
        }
        let mut contacts: Vec<TapContact> = self.contacts.values().cloned().collect();
        contacts.sort_by(|a, b| a.stamp_ns.cmp(&b.stamp_ns).then(a.tap_id.cmp(&b.tap_id)));
        SimSnapshot {
            generation: 0,
            sim: SavedSim {
                world_fingerprint: self.world_fingerprint,
                state: self.saved_state(),
                contacts,
                log_odds: log_odds.to_vec(),
                seen: seen_bits,
            },
            finished_goals: Vec::new(),
            goal_in_flight: None,
            replay: Vec::new(),
            journal_records: 0,
            journal_torn_bytes: 0,
        }
    }

    pub(super) fn saved_state(&self) -> SavedState {
        SavedState {
            estimate: self.estimate,
            error: self.error,
            clock_ns: self.clock_ns,
            distance_m: self.distance_m,
            rotation_rad: self.rotation_rad,
            goals: self.goals,
            rng_seed: self.rng.get_seed(),
            rng_stream: self.rng.get_stream(),
            rng_word_pos: self.rng.get_word_pos(),
            since_scan_m: self.since_scan_m,
            since_scan_rad: self.since_scan_rad,
            bumps: self.nav.bumps().to_vec(),
        }
    }

    /// The robot of `snapshot`, in `world` (which must be the world it was taken in).
    pub fn resume(
        world: World,
        robot: RobotParams,
        noise: NoiseParams,
        snapshot: &SimSnapshot,
    ) -> Result<Self, SnapshotError> {
        let saved = &snapshot.sim;
        let mut sim = Self::without_first_look(world, robot, noise, 0);
        if saved.world_fingerprint != sim.world_fingerprint {
            return Err(SnapshotError::OtherWorld);
        }
        let cells = sim.world.width as usize * sim.world.height as usize;
        if saved.log_odds.len() != cells || saved.seen.len() != cells.div_ceil(8) {
            return Err(SnapshotError::Malformed(format!(
                "{} map cells for a world of {cells}",
                saved.log_odds.len()
            )));
        }
        let state = &saved.state;
        let finite = [
            state.estimate.x_m,
            state.estimate.y_m,
            state.estimate.yaw_rad,
            state.error.x_m,
            state.error.y_m,
            state.error.yaw_rad,
            state.distance_m,
            state.rotation_rad,
            state.since_scan_m,
            state.since_scan_rad,
        ];
        let bumps_finite = state
            .bumps
            .iter()
            .all(|b| b.x_m.is_finite() && b.y_m.is_finite());
        if finite.iter().any(|v| !v.is_finite())
            || !bumps_finite
            || saved.log_odds.iter().any(|v| !v.is_finite())
        {
            return Err(SnapshotError::Malformed("a value is not finite".into()));
        }
        let seen: Vec<bool> = (0..cells)
            .map(|index| saved.seen[index / 8] & (1 << (index % 8)) != 0)
            .collect();
        sim.mapper.restore_cells(saved.log_odds.clone(), seen);
        for replayed in &snapshot.replay {
            sim.mapper.insert(&replayed.scan, replayed.at);
        }
        for bump in &state.bumps {
            sim.nav.mark_bump(sim.mapper.trinary_cells(), *bump);
        }
        sim.estimate = state.estimate;
        sim.error = state.error;
        sim.clock_ns = state.clock_ns;
        sim.distance_m = state.distance_m;
        sim.rotation_rad = state.rotation_rad;
        sim.goals = state.goals;
        sim.contacts = saved
            .contacts
            .iter()
            .map(|contact| (contact.tap_id.clone(), contact.clone()))
            .collect::<std::collections::HashMap<TapId, TapContact>>();
        let mut rng = ChaCha8Rng::from_seed(state.rng_seed);
        rng.set_stream(state.rng_stream);
        rng.set_word_pos(state.rng_word_pos);
        sim.rng = rng;
        sim.since_scan_m = state.since_scan_m;
        sim.since_scan_rad = state.since_scan_rad;
        Ok(sim)
    }
}

impl SimSnapshot {
    pub fn sim_time_ns(&self) -> u64 {
        self.sim.state.clock_ns
    }

    pub fn taps(&self) -> usize {
        self.sim.contacts.len()
    }

    pub(super) fn set_state(&mut self, state: SavedState) {
        self.sim.state = state;
    }

    pub(super) fn add_contacts(&mut self, contacts: Vec<TapContact>) {
        self.sim.contacts.extend(contacts);
    }

    pub fn to_bytes(&self) -> Vec<u8> {
        let mut bytes = MAGIC.to_vec();
        bytes.push(FORMAT_VERSION);
        // Plain data into a Vec: postcard cannot fail on it.
        postcard::to_extend(self, bytes).unwrap_or_default()
    }

    pub fn from_bytes(bytes: &[u8]) -> Result<Self, SnapshotError> {
        let body = bytes
            .strip_prefix(MAGIC.as_slice())
            .ok_or(SnapshotError::NotASnapshot)?;
        let (&version, body) = body.split_first().ok_or(SnapshotError::NotASnapshot)?;
        if version != FORMAT_VERSION {
            return Err(SnapshotError::Version { found: version });
        }
        let (snapshot, rest) = postcard::take_from_bytes::<Self>(body)
            .map_err(|err| SnapshotError::Malformed(err.to_string()))?;
        if !rest.is_empty() {
            return Err(SnapshotError::Malformed(format!(
                "{} bytes after the snapshot",
                rest.len()
            )));
        }
        Ok(snapshot)
    }

    /// Writes the snapshot to `path` atomically: the old file stays whole until the new one is.
    /// Returns the bytes written.
    pub fn save(&self, path: &Path) -> Result<u64, SnapshotError> {
        let io = |source| SnapshotError::Io {
            path: path.to_path_buf(),
            source,
        };
        let mut name = path.file_name().unwrap_or_default().to_os_string();
        name.push(".tmp");
        let temporary = path.with_file_name(name);
        let bytes = self.to_bytes();
        if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
            std::fs::create_dir_all(dir).map_err(io)?;
        }
        {
            use std::io::Write;
            let mut file = std::fs::File::create(&temporary).map_err(io)?;
            file.write_all(&bytes).map_err(io)?;
            file.sync_all().map_err(io)?;
        }
        std::fs::rename(&temporary, path).map_err(io)?;
        if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
            // The rename itself survives a power loss once the folder is synced.
            if let Ok(dir) = std::fs::File::open(dir) {
                let _ = dir.sync_all();
            }
        }
        Ok(bytes.len() as u64)
    }

    /// The snapshot at `path` with its journal applied (see [`super::store`]); `None` when
    /// there is none yet.
    pub fn load(path: &Path) -> Result<Option<Self>, SnapshotError> {
        match std::fs::read(path) {
            Ok(bytes) => {
                let mut snapshot = Self::from_bytes(&bytes)?;
                snapshot.apply_journal(path)?;
                Ok(Some(snapshot))
            }
            Err(err) if err.kind() == std::io::ErrorKind::NotFound => Ok(None),
            Err(source) => Err(SnapshotError::Io {
                path: path.to_path_buf(),
                source,
            }),
        }
    }
}

#[cfg(test)]
pub(super) mod tests {
    use super::*;
    use crate::simulation::SimEvent;
    use tapmap_schemas::NavState;

    pub(in crate::simulation) fn world() -> World {
        World::load(&Path::new(env!("CARGO_MANIFEST_DIR")).join("../../worlds/small.yaml")).unwrap()
    }

    pub(in crate::simulation) fn sim() -> Simulation {
        Simulation::new(world(), RobotParams::default(), NoiseParams::scaled(1.0), 7)
    }

    pub(in crate::simulation) fn goal(id: u64, x: f64, y: f64) -> NavGoal {
        NavGoal {
            goal_id: id,
            stamp_ns: 0,
            target: Pose2D::new(x, y, 0.0),
            position_tolerance_m: 0.1,
            yaw_tolerance_rad: 0.2,
        }
    }

    /// Drives to `goal`, returning the final pose and the scans' first ranges.
    pub(in crate::simulation) fn drive(
        sim: &mut Simulation,
        goal: &NavGoal,
    ) -> (NavState, Vec<f32>) {
        let mut events = Vec::new();
        let outcome = sim.navigate(goal, &mut events, |_, _| false);
        let ranges = events
            .iter()
            .filter_map(|event| match event {
                SimEvent::Scan(scan) => scan.ranges_m.first().copied(),
                _ => None,
            })
            .collect();
        (outcome.state, ranges)
    }

    #[test]
    fn a_resumed_robot_goes_on_exactly_as_the_one_that_was_not_stopped() {
        let start = sim().true_pose().position();
        let there = goal(1, start.x_m + 1.0, start.y_m);
        let back = goal(2, start.x_m, start.y_m + 0.2);
        let mut straight_on = sim();
        drive(&mut straight_on, &there);
        let tap = TapId::new("t-1").unwrap();
        let contact = straight_on.contact(&tap);
        let mut snapshot = straight_on.snapshot();
        snapshot.goal_in_flight = Some(back.clone());
        let bytes = snapshot.to_bytes();
        let read = SimSnapshot::from_bytes(&bytes).unwrap();
        assert_eq!(read, snapshot);
        let mut resumed = Simulation::resume(
            world(),
            RobotParams::default(),
            NoiseParams::scaled(1.0),
            &read,
        )
        .unwrap();
        assert_eq!(resumed.state(), straight_on.state());
        assert_eq!(resumed.grid(), straight_on.grid());
        // The same tap asked again is the same contact, not a second firing.
        assert_eq!(resumed.contact(&tap), contact);
        assert_eq!(resumed.state().taps, 1);
        // And the random draws go on where they were: the next drive is the same.
        let a = drive(&mut straight_on, &back);
        let b = drive(&mut resumed, &back);
        assert_eq!(a, b);
        assert_eq!(resumed.state(), straight_on.state());
        assert_eq!(resumed.grid(), straight_on.grid());
    }

    #[test]
    fn a_snapshot_of_another_world_or_a_damaged_one_is_refused() {
        let snapshot = sim().snapshot();
        let other =
            World::load(&Path::new(env!("CARGO_MANIFEST_DIR")).join("../../worlds/hallway.yaml"))
                .unwrap();
        assert!(matches!(
            Simulation::resume(
                other,
                RobotParams::default(),
                NoiseParams::scaled(1.0),
                &snapshot
            ),
            Err(SnapshotError::OtherWorld)
        ));
        let bytes = snapshot.to_bytes();
        assert!(matches!(
            SimSnapshot::from_bytes(&bytes[..bytes.len() / 2]),
            Err(SnapshotError::Malformed(_))
        ));
        assert!(matches!(
            SimSnapshot::from_bytes(b"hello"),
            Err(SnapshotError::NotASnapshot)
        ));
        let mut future = bytes.clone();
        future[MAGIC.len()] = FORMAT_VERSION + 1;
        assert!(matches!(
            SimSnapshot::from_bytes(&future),
            Err(SnapshotError::Version { .. })
        ));
        // Saved and loaded through a file, atomically.
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("run/sim.state");
        assert!(SimSnapshot::load(&path).unwrap().is_none());
        snapshot.save(&path).unwrap();
        assert_eq!(SimSnapshot::load(&path).unwrap(), Some(snapshot));
        assert!(!dir.path().join("run/sim.state.tmp").exists());
    }
}
