//! The robot's state on disk, written so that a save costs what changed, not the whole map.
//!
//! Two files: the snapshot (everything, replaced atomically; see [`super::snapshot`]) and beside
//! it a journal, `<path>.journal`, of records appended since. Each record holds what changed
//! after the one before: the robot's state, the sweeps the SLAM inserted, the taps fired, the
//! goals that ended and the goal in flight. A save appends one record and syncs it. Once the
//! journal has grown as large as the snapshot, the next save writes a new snapshot instead and
//! starts the journal afresh: the bytes written per save stay flat as the map grows, and a
//! restart replays at most a snapshot's worth of records.
//!
//! The journal names the snapshot generation it follows, so a journal left from before the
//! latest snapshot (a crash between the two writes) is never replayed over it. Each record is
//! framed by its length and CRC-32: a torn last record (a crash while it was written, so its
//! save never returned) is left out.

use std::{
    collections::VecDeque,
    fs::File,
    io::Write,
    path::{Path, PathBuf},
};

use serde::{Deserialize, Serialize};
use tapmap_schemas::{NavGoal, NavStatus, TapContact};

use super::{
    snapshot::{JournalScan, SavedState, SimSnapshot, SnapshotError, FINISHED_GOALS_KEPT},
    Simulation,
};

const JOURNAL_MAGIC: &[u8; 7] = b"TAPSIMJ";
/// 2: the state holds where the robot bumped.
const JOURNAL_VERSION: u8 = 2;
const HEADER_LEN: usize = JOURNAL_MAGIC.len() + 1 + 8;
/// A journal may always grow this far, however small the snapshot.
const MIN_JOURNAL_BYTES: u64 = 1 << 20;

/// What changed in the simulation since the last save (kept once a store has saved it).
#[derive(Debug, Clone, Default)]
pub(super) struct Unsaved {
    pub scans: Vec<JournalScan>,
    pub contacts: Vec<TapContact>,
}

#[derive(Debug, Serialize, Deserialize)]
struct JournalRecord {
    state: SavedState,
    scans: Vec<JournalScan>,
    contacts: Vec<TapContact>,
    /// Goals that ended since the record before, in the order they ended.
    finished_goals: Vec<NavStatus>,
    goal_in_flight: Option<NavGoal>,
}

/// The service's goals, saved with the robot.
pub struct ServiceGoals<'a> {
    /// The latest finished goals (at most [`FINISHED_GOALS_KEPT`]), the newest last.
    pub finished: &'a VecDeque<NavStatus>,
    /// How many of `finished`, at its end, ended since the last save.
    pub newly_finished: usize,
    pub in_flight: Option<&'a NavGoal>,
}

/// How a save was written.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Saved {
    /// A record appended to the journal.
    Journal,
    /// A whole snapshot, and a fresh journal.
    Snapshot,
}

/// Writes the robot's state to a snapshot and its journal.
#[derive(Debug)]
pub struct SimStore {
    path: PathBuf,
    generation: u64,
    snapshot_bytes: u64,
    journal: Option<File>,
    journal_bytes: u64,
}

pub fn journal_path(path: &Path) -> PathBuf {
    let mut name = path.file_name().unwrap_or_default().to_os_string();
    name.push(".journal");
    path.with_file_name(name)
}

fn io(path: &Path) -> impl Fn(std::io::Error) -> SnapshotError + '_ {
    move |source| SnapshotError::Io {
        path: path.to_path_buf(),
        source,
    }
}

fn sync_folder(path: &Path) {
    if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
        // A new or renamed entry survives a power loss once its folder is synced.
        if let Ok(dir) = File::open(dir) {
            let _ = dir.sync_all();
        }
    }
}

impl SimStore {
    /// A store at `path`; `resumed` is the snapshot the robot was resumed from, if any. The
    /// first save writes a whole snapshot.
    pub fn new(path: PathBuf, resumed: Option<&SimSnapshot>) -> Self {
        Self {
            path,
            generation: resumed.map_or(0, |snapshot| snapshot.generation),
            snapshot_bytes: 0,
            journal: None,
            journal_bytes: 0,
        }
    }

    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Saves what changed since the last save: a journal record, or a whole snapshot when the
    /// journal has grown as large as the snapshot (or nothing is journalled yet). After an
    /// error the next save is a whole snapshot.
    pub fn save(
        &mut self,
        sim: &mut Simulation,
        goals: &ServiceGoals<'_>,
    ) -> Result<Saved, SnapshotError> {
        let unsaved = sim.take_unsaved();
        if let (Some(journal), Some(unsaved)) = (self.journal.as_mut(), unsaved) {
            let newly = goals.newly_finished.min(goals.finished.len());
            let record = JournalRecord {
                state: sim.saved_state(),
                scans: unsaved.scans,
                contacts: unsaved.contacts,
                finished_goals: goals
                    .finished
                    .iter()
                    .skip(goals.finished.len() - newly)
                    .cloned()
                    .collect(),
                goal_in_flight: goals.in_flight.cloned(),
            };
            // Plain data into a Vec: postcard cannot fail on it.
            let body = postcard::to_stdvec(&record).unwrap_or_default();
            let framed = body.len() as u64 + 8;
            if self.journal_bytes + framed <= self.snapshot_bytes.max(MIN_JOURNAL_BYTES) {
                let mut frame = Vec::with_capacity(body.len() + 8);
                frame.extend_from_slice(&(body.len() as u32).to_le_bytes());
                frame.extend_from_slice(&crc32fast::hash(&body).to_le_bytes());
                frame.extend_from_slice(&body);
                let written = journal
                    .write_all(&frame)
                    .and_then(|()| journal.sync_data())
                    .map_err(io(&self.path));
                if let Err(err) = written {
                    self.journal = None;
                    return Err(err);
                }
                self.journal_bytes += framed;
                return Ok(Saved::Journal);
            }
        }
        self.journal = None;
        let mut snapshot = sim.snapshot();
        snapshot.generation = self.generation + 1;
        snapshot.finished_goals = goals.finished.iter().cloned().collect();
        snapshot.goal_in_flight = goals.in_flight.cloned();
        self.snapshot_bytes = snapshot.save(&self.path)?;
        self.generation = snapshot.generation;
        let journal_path = journal_path(&self.path);
        let mut journal = File::create(&journal_path).map_err(io(&journal_path))?;
        let mut header = JOURNAL_MAGIC.to_vec();
        header.push(JOURNAL_VERSION);
        header.extend_from_slice(&self.generation.to_le_bytes());
        journal
            .write_all(&header)
            .and_then(|()| journal.sync_all())
            .map_err(io(&journal_path))?;
        sync_folder(&journal_path);
        self.journal = Some(journal);
        self.journal_bytes = HEADER_LEN as u64;
        sim.start_recording();
        Ok(Saved::Snapshot)
    }
}

impl SimSnapshot {
    /// Applies the journal beside `path` (if it follows this snapshot's generation): its
    /// state, taps and goals now, its sweeps when the robot is resumed.
    pub(super) fn apply_journal(&mut self, path: &Path) -> Result<(), SnapshotError> {
        let journal_path = journal_path(path);
        let bytes = match std::fs::read(&journal_path) {
            Ok(bytes) => bytes,
            Err(err) if err.kind() == std::io::ErrorKind::NotFound => return Ok(()),
            Err(source) => {
                return Err(SnapshotError::Io {
                    path: journal_path,
                    source,
                })
            }
        };
        let Some(header) = bytes.get(..HEADER_LEN) else {
            // Torn while it was started: it held no record yet.
            return Ok(());
        };
        let mut generation = [0u8; 8];
        generation.copy_from_slice(&header[JOURNAL_MAGIC.len() + 1..]);
        if &header[..JOURNAL_MAGIC.len()] != JOURNAL_MAGIC
            || header[JOURNAL_MAGIC.len()] != JOURNAL_VERSION
            || u64::from_le_bytes(generation) != self.generation
        {
            return Ok(());
        }
        let mut rest = &bytes[HEADER_LEN..];
        while !rest.is_empty() {
            let Some(record) = next_record(rest) else {
                self.journal_torn_bytes = rest.len();
                break;
            };
            let (record, used) = record;
            rest = &rest[used..];
            self.apply(record);
            self.journal_records += 1;
        }
        Ok(())
    }

    fn apply(&mut self, record: JournalRecord) {
        self.set_state(record.state);
        self.add_contacts(record.contacts);
        for status in record.finished_goals {
            self.finished_goals
                .retain(|known| known.goal_id != status.goal_id);
            self.finished_goals.push(status);
        }
        let excess = self
            .finished_goals
            .len()
            .saturating_sub(FINISHED_GOALS_KEPT);
        self.finished_goals.drain(..excess);
        self.goal_in_flight = record.goal_in_flight;
        self.replay.extend(record.scans);
    }
}

/// The record at the start of `bytes` and the bytes it takes; `None` when it is torn or
/// damaged.
fn next_record(bytes: &[u8]) -> Option<(JournalRecord, usize)> {
    let len = u32::from_le_bytes(bytes.get(..4)?.try_into().ok()?) as usize;
    let crc = u32::from_le_bytes(bytes.get(4..8)?.try_into().ok()?);
    let body = bytes.get(8..8usize.checked_add(len)?)?;
    if crc32fast::hash(body) != crc {
        return None;
    }
    match postcard::take_from_bytes(body) {
        Ok((record, [])) => Some((record, 8 + len)),
        _ => None,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::simulation::{
        snapshot::tests::{drive, goal, sim, world},
        NoiseParams, RobotParams,
    };
    use tapmap_schemas::{NavState, TapId};

    fn resume(path: &Path) -> (Simulation, SimSnapshot) {
        let snapshot = SimSnapshot::load(path).unwrap().expect("a snapshot");
        let sim = Simulation::resume(
            world(),
            RobotParams::default(),
            NoiseParams::scaled(1.0),
            &snapshot,
        )
        .unwrap();
        (sim, snapshot)
    }

    fn finished(ids: &[u64]) -> VecDeque<NavStatus> {
        ids.iter()
            .map(|id| NavStatus {
                goal_id: *id,
                stamp_ns: *id,
                state: NavState::Succeeded,
                detail: String::new(),
            })
            .collect()
    }

    /// Drives to and fro, tapping, saving after every goal and tap; returns what was saved.
    fn run(sim: &mut Simulation, store: &mut SimStore, trips: u64) -> Vec<Saved> {
        let start = world().start.position();
        let mut saved = Vec::new();
        for trip in 0..trips {
            let dx = if trip % 2 == 0 { 1.5 } else { 0.0 };
            drive(
                sim,
                &goal(trip, start.x_m + dx, start.y_m + 0.1 * trip as f64 % 0.5),
            );
            let ids: Vec<u64> = (0..=trip).collect();
            let goals = finished(&ids);
            let goals = ServiceGoals {
                finished: &goals,
                newly_finished: 1,
                in_flight: None,
            };
            saved.push(store.save(sim, &goals).unwrap());
            sim.contact(&TapId::new(format!("t-{trip}")).unwrap());
            saved.push(store.save(sim, &goals).unwrap());
        }
        saved
    }

    #[test]
    fn a_robot_resumed_from_snapshot_and_journal_is_the_robot_that_saved_them() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("sim.state");
        let mut robot = sim();
        let mut store = SimStore::new(path.clone(), None);
        let saved = run(&mut robot, &mut store, 6);
        assert_eq!(saved[0], Saved::Snapshot);
        assert!(saved[1..].iter().all(|s| *s == Saved::Journal), "{saved:?}");
        // The snapshot was written once; every save after it was a small record.
        let snapshot_bytes = std::fs::metadata(&path).unwrap().len();
        let journal_bytes = std::fs::metadata(journal_path(&path)).unwrap().len();
        assert!(
            journal_bytes < snapshot_bytes * 11,
            "{journal_bytes} vs {snapshot_bytes}"
        );

        let (mut resumed, snapshot) = resume(&path);
        assert_eq!(snapshot.journal_records, 11);
        assert_eq!(snapshot.journal_torn_bytes, 0);
        assert_eq!(resumed.state(), robot.state());
        assert_eq!(resumed.grid(), robot.grid());
        assert_eq!(snapshot.taps(), 6);
        let ids: Vec<u64> = snapshot.finished_goals.iter().map(|g| g.goal_id).collect();
        assert_eq!(ids, (0..6).collect::<Vec<_>>());
        // And it goes on exactly as the robot that never stopped.
        let next = goal(
            9,
            world().start.position().x_m + 0.8,
            world().start.position().y_m,
        );
        assert_eq!(drive(&mut resumed, &next), drive(&mut robot, &next));
        assert_eq!(resumed.grid(), robot.grid());
        assert_eq!(resumed.state(), robot.state());
    }

    #[test]
    fn a_torn_record_is_left_out_and_a_stale_journal_is_never_replayed() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("sim.state");
        let mut robot = sim();
        let mut store = SimStore::new(path.clone(), None);
        run(&mut robot, &mut store, 3);
        let state_before_last = {
            let (resumed, _) = resume(&path);
            resumed.state()
        };
        assert_eq!(state_before_last, robot.state());
        // One more trip, its last record cut short.
        let before = std::fs::metadata(journal_path(&path)).unwrap().len();
        let goals = finished(&[0, 1, 2, 3]);
        drive(&mut robot, &goal(3, 2.0, 1.5));
        let goals = ServiceGoals {
            finished: &goals,
            newly_finished: 1,
            in_flight: None,
        };
        assert_eq!(store.save(&mut robot, &goals).unwrap(), Saved::Journal);
        let after = std::fs::metadata(journal_path(&path)).unwrap().len();
        let file = std::fs::OpenOptions::new()
            .write(true)
            .open(journal_path(&path))
            .unwrap();
        file.set_len(after - 3).unwrap();
        let (resumed, snapshot) = resume(&path);
        assert_eq!(snapshot.journal_torn_bytes as u64, after - 3 - before);
        assert_eq!(resumed.state(), state_before_last);
        assert_eq!(snapshot.finished_goals.len(), 3);
        // A damaged byte inside a record ends the journal there too.
        file.set_len(after).unwrap();
        let mut bytes = std::fs::read(journal_path(&path)).unwrap();
        bytes[before as usize + 12] ^= 0x55;
        std::fs::write(journal_path(&path), &bytes).unwrap();
        assert_eq!(resume(&path).0.state(), state_before_last);

        // A new snapshot (generation 2), then the old journal (generation 1) put back, as a crash
        // between writing the snapshot and starting its journal would leave it: stale, left
        // alone.
        let journal = std::fs::read(journal_path(&path)).unwrap();
        let mut other = SimStore::new(path.clone(), Some(&snapshot));
        assert_eq!(other.save(&mut robot, &goals).unwrap(), Saved::Snapshot);
        std::fs::write(journal_path(&path), journal).unwrap();
        let (resumed, snapshot) = resume(&path);
        assert_eq!(snapshot.generation, 2);
        assert_eq!(snapshot.journal_records, 0);
        assert_eq!(resumed.state(), robot.state());
    }

    #[test]
    fn the_journal_gives_way_to_a_new_snapshot_once_it_is_as_large() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("sim.state");
        let mut robot = sim();
        let mut store = SimStore::new(path.clone(), None);
        // A store whose snapshot counts as tiny: the journal may grow to MIN_JOURNAL_BYTES.
        let saved = run(&mut robot, &mut store, 40);
        let snapshots = saved.iter().filter(|s| **s == Saved::Snapshot).count();
        assert!(snapshots >= 2, "{saved:?}");
        assert!(std::fs::metadata(journal_path(&path)).unwrap().len() <= MIN_JOURNAL_BYTES);
        let (resumed, snapshot) = resume(&path);
        assert_eq!(snapshot.generation, snapshots as u64);
        assert_eq!(resumed.state(), robot.state());
        assert_eq!(resumed.grid(), robot.grid());
        assert_eq!(snapshot.taps(), 40);
    }
}
