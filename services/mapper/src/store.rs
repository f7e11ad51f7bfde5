//! The mapper's database: SQLite (bundled), WAL journal, `synchronous = FULL`, so a committed
//! observation survives `kill -9` and power loss alike. Every write is one transaction.
//!
//! Messages are stored as their wire encoding (with its version byte), plus the columns a
//! person or a training script would query (`tap_id`, `label`, position). Rows of an older wire
//! version read through the schemas crate's decoder of that version (version 2, before
//! observations named their classes, reads as the paper's eight); a version it cannot read
//! would need a migration here.

use std::path::Path;

use rusqlite::{params, Connection, OptionalExtension};
use tapmap_schemas::{
    decode, encode, CleanClip, DecodeError, MaterialObservation, OccupancyGrid, StoredObservation,
    TapId,
};

#[derive(Debug, thiserror::Error)]
pub enum StoreError {
    #[error("cannot create {path}")]
    Io {
        path: std::path::PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error("database: {0}")]
    Sqlite(#[from] rusqlite::Error),
    #[error("{path} can only be read (a read-only disk, folder or file)")]
    ReadOnly { path: std::path::PathBuf },
    #[error("stored record {what} does not decode (database written by another version?)")]
    Corrupt {
        what: String,
        #[source]
        source: DecodeError,
    },
}

/// The outcome of storing an observation.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Stored {
    pub seq: u64,
    /// The tap id was already stored; the first copy is kept.
    pub duplicate: bool,
}

pub struct Store {
    connection: Connection,
}

const SCHEMA: &str = "
CREATE TABLE IF NOT EXISTS observations (
    seq         INTEGER PRIMARY KEY,
    tap_id      TEXT NOT NULL UNIQUE,
    label       TEXT NOT NULL,
    x_m         REAL NOT NULL,
    y_m         REAL NOT NULL,
    model_id    TEXT NOT NULL,
    stored_ns   INTEGER NOT NULL,
    message     BLOB NOT NULL
);
CREATE TABLE IF NOT EXISTS occupancy (
    id          INTEGER PRIMARY KEY CHECK (id = 1),
    stamp_ns    INTEGER NOT NULL,
    width       INTEGER NOT NULL,
    height      INTEGER NOT NULL,
    message     BLOB NOT NULL
);
CREATE TABLE IF NOT EXISTS clean_audio (
    tap_id      TEXT PRIMARY KEY,
    sample_rate INTEGER NOT NULL,
    samples     INTEGER NOT NULL,
    message     BLOB NOT NULL
);
";

impl Store {
    pub fn open(path: &Path) -> Result<Self, StoreError> {
        if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
            std::fs::create_dir_all(dir).map_err(|source| StoreError::Io {
                path: dir.to_path_buf(),
                source,
            })?;
        }
        let connection = Connection::open(path)?;
        // SQLite falls back to reading when it may not write; a store that can never take
        // an observation is refused here, so the caller tries again once it can.
        if connection.is_readonly(rusqlite::MAIN_DB)? {
            return Err(StoreError::ReadOnly {
                path: path.to_path_buf(),
            });
        }
        connection.pragma_update(None, "journal_mode", "WAL")?;
        connection.pragma_update(None, "synchronous", "FULL")?;
        connection.busy_timeout(std::time::Duration::from_secs(5))?;
        connection.execute_batch(SCHEMA)?;
        Ok(Self { connection })
    }

    /// SQLite's `quick_check`: the problems it finds in the database file (none: it is sound).
    pub fn integrity_problems(&self) -> Result<Vec<String>, StoreError> {
        let mut statement = self.connection.prepare("PRAGMA quick_check")?;
        let rows = statement.query_map([], |row| row.get::<_, String>(0))?;
        let mut problems = Vec::new();
        for row in rows {
            let row = row?;
            if row != "ok" {
                problems.push(row);
            }
        }
        Ok(problems)
    }

    /// Stores an observation once per tap id; a repeat returns the first one's sequence number.
    pub fn insert_observation(
        &mut self,
        observation: &MaterialObservation,
        stored_ns: u64,
    ) -> Result<Stored, StoreError> {
        let transaction = self.connection.transaction()?;
        let tap_id = observation.tap_id().as_str();
        let message = encode(observation);
        let existing: Option<(i64, Vec<u8>)> = transaction
            .query_row(
                "SELECT seq, message FROM observations WHERE tap_id = ?1",
                params![tap_id],
                |row| Ok((row.get(0)?, row.get(1)?)),
            )
            .optional()?;
        if let Some((seq, stored)) = existing {
            if stored != message {
                // A retry carries the same bytes; different ones mean two taps share an id.
                tracing::warn!(
                    "tap {tap_id} was sent again with different content; the first is kept"
                );
            }
            return Ok(Stored {
                seq: seq as u64,
                duplicate: true,
            });
        }
        let seq: i64 = transaction.query_row(
            "SELECT COALESCE(MAX(seq), 0) + 1 FROM observations",
            [],
            |row| row.get(0),
        )?;
        transaction.execute(
            "INSERT INTO observations (seq, tap_id, label, x_m, y_m, model_id, stored_ns, message)
             VALUES (?1, ?2, ?3, ?4, ?5, ?6, ?7, ?8)",
            params![
                seq,
                tap_id,
                observation.label.name(),
                observation.context.tap_point.x_m,
                observation.context.tap_point.y_m,
                observation.model_id,
                stored_ns as i64,
                message,
            ],
        )?;
        transaction.commit()?;
        Ok(Stored {
            seq: seq as u64,
            duplicate: false,
        })
    }

    /// Every observation, in the order it was stored.
    pub fn observations(&self) -> Result<Vec<StoredObservation>, StoreError> {
        let mut statement = self
            .connection
            .prepare("SELECT seq, tap_id, message FROM observations ORDER BY seq")?;
        let rows = statement.query_map([], |row| {
            Ok((
                row.get::<_, i64>(0)?,
                row.get::<_, String>(1)?,
                row.get::<_, Vec<u8>>(2)?,
            ))
        })?;
        let mut observations = Vec::new();
        for row in rows {
            let (seq, tap_id, bytes) = row?;
            let observation =
                decode::<MaterialObservation>(&bytes).map_err(|source| StoreError::Corrupt {
                    what: format!("observation {tap_id}"),
                    source,
                })?;
            observations.push(StoredObservation {
                seq: seq as u64,
                observation,
            });
        }
        Ok(observations)
    }

    /// Replaces the stored occupancy grid with `grid`.
    pub fn store_grid(&mut self, grid: &OccupancyGrid) -> Result<(), StoreError> {
        self.connection.execute(
            "INSERT INTO occupancy (id, stamp_ns, width, height, message) VALUES (1, ?1, ?2, ?3, ?4)
             ON CONFLICT(id) DO UPDATE SET stamp_ns = ?1, width = ?2, height = ?3, message = ?4",
            params![grid.stamp_ns as i64, grid.width, grid.height, encode(grid)],
        )?;
        Ok(())
    }

    pub fn latest_grid(&self) -> Result<Option<OccupancyGrid>, StoreError> {
        let bytes: Option<Vec<u8>> = self
            .connection
            .query_row("SELECT message FROM occupancy WHERE id = 1", [], |row| {
                row.get(0)
            })
            .optional()?;
        bytes
            .map(|bytes| {
                decode::<OccupancyGrid>(&bytes).map_err(|source| StoreError::Corrupt {
                    what: "occupancy grid".into(),
                    source,
                })
            })
            .transpose()
    }

    /// Stores a tap's clean audio once (the training set a mission grows).
    pub fn store_clean_clip(&mut self, clip: &CleanClip) -> Result<bool, StoreError> {
        let inserted = self.connection.execute(
            "INSERT OR IGNORE INTO clean_audio (tap_id, sample_rate, samples, message)
             VALUES (?1, ?2, ?3, ?4)",
            params![
                clip.context.tap_id.as_str(),
                clip.sample_rate_hz,
                clip.samples.len() as i64,
                encode(clip)
            ],
        )?;
        Ok(inserted == 1)
    }

    pub fn clean_clip(&self, tap_id: &TapId) -> Result<Option<CleanClip>, StoreError> {
        let bytes: Option<Vec<u8>> = self
            .connection
            .query_row(
                "SELECT message FROM clean_audio WHERE tap_id = ?1",
                params![tap_id.as_str()],
                |row| row.get(0),
            )
            .optional()?;
        bytes
            .map(|bytes| {
                decode::<CleanClip>(&bytes).map_err(|source| StoreError::Corrupt {
                    what: format!("clip {tap_id}"),
                    source,
                })
            })
            .transpose()
    }

    pub fn clean_clip_count(&self) -> Result<u64, StoreError> {
        Ok(self
            .connection
            .query_row("SELECT COUNT(*) FROM clean_audio", [], |row| {
                row.get::<_, i64>(0)
            })? as u64)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use tapmap_schemas::{Material, Point2, Pose2D, TapContext};

    fn observation(tap: &str) -> MaterialObservation {
        MaterialObservation {
            stamp_ns: 1,
            context: TapContext {
                tap_id: TapId::new(tap).unwrap(),
                tap_point: Point2::new(1.0, 2.0),
                tap_yaw_rad: 0.0,
                map_from_base_link: Pose2D::default(),
                segment: None,
                ground_truth: None,
            },
            classes: Material::ALL.to_vec(),
            probabilities: vec![0.125; Material::COUNT],
            label: Material::Glass,
            model_id: "m".into(),
        }
    }

    #[test]
    fn writes_are_idempotent_and_durable_across_reopen() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("nested/map.sqlite");
        {
            let mut store = Store::open(&path).unwrap();
            let first = Stored {
                seq: 1,
                duplicate: false,
            };
            assert_eq!(
                store.insert_observation(&observation("a"), 1).unwrap(),
                first
            );
            let second = Stored {
                seq: 2,
                duplicate: false,
            };
            assert_eq!(
                store.insert_observation(&observation("b"), 2).unwrap(),
                second
            );
            let retry = Stored {
                seq: 1,
                duplicate: true,
            };
            assert_eq!(
                store.insert_observation(&observation("a"), 3).unwrap(),
                retry
            );
        }
        let store = Store::open(&path).unwrap();
        let stored = store.observations().unwrap();
        assert_eq!(stored.iter().map(|s| s.seq).collect::<Vec<_>>(), vec![1, 2]);
        assert_eq!(stored[0].observation, observation("a"));
        assert_eq!(store.latest_grid().unwrap(), None);
    }

    #[test]
    fn a_file_that_is_not_a_database_is_a_clear_error() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("junk.sqlite");
        std::fs::write(&path, vec![0x42u8; 8192]).unwrap();
        let err = Store::open(&path).err().expect("junk opened as a database");
        assert!(err.to_string().contains("not a database"), "{err}");
    }

    #[test]
    fn a_database_written_before_observations_named_their_classes_still_reads() {
        // A row as wire version 2 stored it: the paper's eight as an enum index, no class list
        // (tap m1-0003, wood at 0.75; the bytes of schemas' version-2 golden observation).
        const V2_OBSERVATION: &str = "02092a076d312d30303033000000000000f83f000000000000d0bf000000000000f03f000000000000f83f000000000000e8bf000000000000f03f01070000000000000000000000000000000000000000000000400000000000000000010108000000000000403f000000000000003e00000000000000000000003e000000000105636e6e2d31";
        let bytes: Vec<u8> = (0..V2_OBSERVATION.len())
            .step_by(2)
            .map(|i| u8::from_str_radix(&V2_OBSERVATION[i..i + 2], 16).unwrap())
            .collect();
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("old.sqlite");
        let mut store = Store::open(&path).unwrap();
        store
            .connection
            .execute(
                "INSERT INTO observations (seq, tap_id, label, x_m, y_m, model_id, stored_ns, \
                 message) VALUES (1, 'm1-0003', 'wood', 1.5, -0.25, 'cnn-1', 1, ?1)",
                [&bytes],
            )
            .unwrap();
        // A new row beside it, with a class of another model.
        let mut custom = observation("c");
        let ceramic = Material::named("ceramic").unwrap();
        custom.classes = vec![ceramic, Material::Empty];
        custom.probabilities = vec![0.9, 0.1];
        custom.label = ceramic;
        store.insert_observation(&custom, 2).unwrap();
        drop(store);
        let stored = Store::open(&path).unwrap().observations().unwrap();
        let old = &stored[0].observation;
        assert_eq!(old.tap_id().as_str(), "m1-0003");
        assert_eq!(old.classes, Material::ALL.to_vec());
        assert_eq!(old.label, Material::Wood);
        assert!((old.probability(Material::Wood) - 0.75).abs() < 1e-6);
        assert_eq!(stored[1].observation, custom);
    }
}
