//! The mission where robotics people look: Foxglove, live and recorded.
//!
//! This service follows the robot over Zenoh (occupancy grid, pose, LiDAR, the material map,
//! each tap's clean audio, the mission's progress) and logs it on Foxglove channels in
//! Foxglove's own schemas, to two kinds of sink:
//!
//! * a **Foxglove WebSocket server** (`--ws-listen`, default `127.0.0.1:8765`): open Foxglove,
//!   *Open connection → Foxglove WebSocket*, `ws://127.0.0.1:8765`, and load
//!   `dashboards/foxglove/tapmap-layout.json`. A client that subscribes late gets the latest grid,
//!   pose, plan, segments and every tap marker at once (the protocol has no latching; the
//!   service replays them to that client only).
//! * an **MCAP file** (`--mcap FILE`): the same channels, every message logged at its time on
//!   the robot's clock (the sim's clock in a simulated mission). `tapmap mission` writes
//!   `mission.mcap` into the run folder; `tapmap record` records any running deployment.
//!
//! | topic | schema | what |
//! |---|---|---|
//! | `/map` | foxglove.Grid | the occupancy grid (`int8` field `occupancy`, nav_msgs values) |
//! | `/tf` | foxglove.FrameTransforms | `map` → `base_link` |
//! | `/scan` | foxglove.LaserScan | the LiDAR in `base_link` |
//! | `/taps` | foxglove.SceneUpdate | one message per tap: a marker in its class's colour |
//! | `/segments` | foxglove.SceneUpdate | the fused segments, coloured by span |
//! | `/plan` | foxglove.SceneUpdate | the tour left, the frontier goal, frontiers, unreachable points |
//! | `/audio` | foxglove.RawAudio | each tap's clean clip (16-bit PCM) |
//! | `/mission/progress` | JSON (`tapmap.MissionProgress`) | phase, counters, detail |

mod recorder;
pub mod scene;

use std::{
    net::SocketAddr,
    path::{Path, PathBuf},
};

use tapmap_runtime::{CancellationToken, RuntimeError, Session, StatusReporter};
use tapmap_schemas::{Keys, ServiceState};

pub use recorder::{Recorder, TOPICS};

/// The service's name: its liveliness token is `alive/foxglove`.
pub const SERVICE: &str = tapmap_schemas::services::FOXGLOVE;

#[derive(Debug, thiserror::Error)]
pub enum FoxgloveError {
    #[error(transparent)]
    Runtime(#[from] RuntimeError),
    #[error("cannot serve Foxglove's WebSocket protocol on {addr}: {reason}")]
    Serve { addr: SocketAddr, reason: String },
    #[error("cannot record into {path}: {reason}")]
    Mcap { path: PathBuf, reason: String },
    #[error("{0}")]
    Args(String),
}

/// The service's command-line options (beside the shared `CommonArgs`).
#[derive(Debug, Clone, clap::Args)]
pub struct FoxgloveArgs {
    /// Where Foxglove connects (`ws://HOST:PORT`); loopback by default, 0.0.0.0:PORT for a LAN.
    #[arg(long, default_value = "127.0.0.1:8765")]
    pub ws_listen: SocketAddr,
    /// Serve no WebSocket (only record, with --mcap).
    #[arg(long)]
    pub no_server: bool,
    /// Record every channel into this MCAP file. A file already there (a previous run of this
    /// service, killed or restarted) is kept as FILE.1.mcap, FILE.2.mcap, ...
    #[arg(long, value_name = "FILE")]
    pub mcap: Option<PathBuf>,
    /// The grid goes out at most once per this many seconds of the robot's clock (the last one
    /// is always sent): a 4000 × 4000 map is 16 MB.
    #[arg(long, default_value_t = 1.0)]
    pub grid_period_s: f64,
    /// LiDAR sweeps go out at most once per this many seconds of the robot's clock.
    #[arg(long, default_value_t = 0.2)]
    pub scan_period_s: f64,
}

impl FoxgloveArgs {
    fn check(&self) -> Result<(), FoxgloveError> {
        for (name, value) in [
            ("--grid-period-s", self.grid_period_s),
            ("--scan-period-s", self.scan_period_s),
        ] {
            if !(value.is_finite() && value >= 0.0) {
                return Err(FoxgloveError::Args(format!(
                    "{name} must be a number of seconds ≥ 0, not {value}"
                )));
            }
        }
        if self.no_server && self.mcap.is_none() {
            return Err(FoxgloveError::Args(
                "--no-server without --mcap would do nothing".into(),
            ));
        }
        Ok(())
    }
}

/// `path` if nothing is there; else the file there is moved aside to the first free
/// `stem.N.mcap`, so a restarted recorder never overwrites what an earlier one wrote.
fn keep_previous(path: &Path) -> Result<(), FoxgloveError> {
    if !path.exists() {
        return Ok(());
    }
    let stem = path
        .file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_else(|| "recording".into());
    for n in 1..10_000 {
        let aside = path.with_file_name(format!("{stem}.{n}.mcap"));
        if !aside.exists() {
            tracing::warn!(
                "{} exists (an earlier recorder's): kept as {}",
                path.display(),
                aside.display()
            );
            return std::fs::rename(path, &aside).map_err(|err| FoxgloveError::Mcap {
                path: path.to_path_buf(),
                reason: format!("cannot move the earlier file aside: {err}"),
            });
        }
    }
    Err(FoxgloveError::Mcap {
        path: path.to_path_buf(),
        reason: "too many earlier recordings beside it".into(),
    })
}

/// Follows the robot and serves / records it until `shutdown` fires; the MCAP file is
/// finished (summary and index written) before this returns.
pub async fn run(
    session: Session,
    keys: Keys,
    args: FoxgloveArgs,
    shutdown: CancellationToken,
) -> Result<(), FoxgloveError> {
    args.check()?;
    if let Some(path) = &args.mcap {
        keep_previous(path)?;
    }
    let mut recorder = Recorder::start(&session, &keys, &args).await?;
    let status = StatusReporter::start(&session, &keys, SERVICE).await?;
    let mut detail = Vec::new();
    if let Some(port) = recorder.port() {
        let addr = SocketAddr::new(args.ws_listen.ip(), port);
        tracing::info!("Foxglove: open a Foxglove WebSocket connection to ws://{addr}");
        detail.push(format!("ws://{addr}"));
    }
    if let Some(path) = &args.mcap {
        tracing::info!("recording MCAP into {}", path.display());
        detail.push(path.display().to_string());
    }
    status
        .set_state(ServiceState::Ready, detail.join(", "))
        .await;
    let result = recorder.follow(Some(&status), &shutdown).await;
    status
        .set_state(ServiceState::Stopping, "finishing the recording")
        .await;
    let finished = recorder.finish().await;
    result.and(finished)
}

/// Records (and, unless `args.no_server`, serves) like [`run`], but as a tool rather than a
/// service: no liveliness token or status, so it can sit beside a deployment's own `foxglove`
/// service. An MCAP file already at `args.mcap` is refused, not moved aside.
pub async fn record(
    session: Session,
    keys: Keys,
    args: FoxgloveArgs,
    shutdown: CancellationToken,
) -> Result<(), FoxgloveError> {
    args.check()?;
    if let Some(path) = args.mcap.as_ref().filter(|path| path.exists()) {
        return Err(FoxgloveError::Mcap {
            path: path.clone(),
            reason: "the file exists; choose another --out".into(),
        });
    }
    let mut recorder = Recorder::start(&session, &keys, &args).await?;
    let result = recorder.follow(None, &shutdown).await;
    let finished = recorder.finish().await;
    result.and(finished)
}

#[cfg(test)]
mod tests {
    use clap::Parser;

    use super::*;

    #[derive(Parser)]
    struct Wrapper {
        #[command(flatten)]
        args: FoxgloveArgs,
    }

    #[test]
    fn arguments_that_would_do_nothing_or_nonsense_are_refused() {
        let parse = |words: &[&str]| {
            Wrapper::parse_from(std::iter::once("foxglove").chain(words.iter().copied())).args
        };
        assert!(parse(&[]).check().is_ok());
        assert!(parse(&["--no-server"]).check().is_err());
        assert!(parse(&["--no-server", "--mcap", "x.mcap"]).check().is_ok());
        assert!(parse(&["--grid-period-s=-1"]).check().is_err());
        assert!(parse(&["--scan-period-s", "NaN"]).check().is_err());
    }

    #[test]
    fn an_earlier_recording_is_moved_aside_not_overwritten() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("mission.mcap");
        keep_previous(&path).unwrap();
        std::fs::write(&path, b"first").unwrap();
        keep_previous(&path).unwrap();
        std::fs::write(&path, b"second").unwrap();
        keep_previous(&path).unwrap();
        assert!(!path.exists());
        assert_eq!(
            std::fs::read(dir.path().join("mission.1.mcap")).unwrap(),
            b"first"
        );
        assert_eq!(
            std::fs::read(dir.path().join("mission.2.mcap")).unwrap(),
            b"second"
        );
    }

    /// The panels named in the layout's tree.
    fn panels(node: &serde_json::Value, out: &mut Vec<String>) {
        match node {
            serde_json::Value::String(id) => out.push(id.clone()),
            serde_json::Value::Object(split) => {
                for side in ["first", "second"] {
                    panels(&split[side], out);
                }
            }
            _ => panic!("odd layout node {node}"),
        }
    }

    #[test]
    fn the_shipped_layout_draws_only_channels_this_service_sends() {
        let layout: serde_json::Value = serde_json::from_str(include_str!(
            "../../../dashboards/foxglove/tapmap-layout.json"
        ))
        .unwrap();
        let configs = layout["configById"].as_object().unwrap();
        let mut tree = Vec::new();
        panels(&layout["layout"], &mut tree);
        assert_eq!(tree.len(), configs.len());
        let topic_of = |path: &str| {
            let end = path[1..].find(['.', '[']).map_or(path.len(), |i| i + 1);
            path[..end].to_string()
        };
        let mut drawn = Vec::new();
        for id in &tree {
            let config = &configs[id.as_str()];
            match id.split('!').next().unwrap() {
                "3D" => drawn.extend(config["topics"].as_object().unwrap().keys().cloned()),
                "RawMessages" => drawn.push(topic_of(config["topicPath"].as_str().unwrap())),
                "Plot" => drawn.extend(
                    config["paths"]
                        .as_array()
                        .unwrap()
                        .iter()
                        .map(|p| topic_of(p["value"].as_str().unwrap())),
                ),
                other => panic!("a {other} panel: check what it reads"),
            }
        }
        for topic in &drawn {
            assert!(TOPICS.contains(&topic.as_str()), "the layout reads {topic}");
        }
        for topic in [
            "/map",
            "/scan",
            "/taps",
            "/segments",
            "/plan",
            "/mission/progress",
        ] {
            assert!(
                drawn.iter().any(|t| t == topic),
                "the layout does not show {topic}"
            );
        }
    }
}
