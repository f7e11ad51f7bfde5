//! The executor: Algorithm 1's mission loop ([`mission`]), driving the robot through the same
//! keys on the sim and on a real robot ([`robot`]), resumable after a restart ([`state`]).

pub mod mission;
pub mod robot;
pub mod state;

use std::path::PathBuf;

use tapmap_runtime::{
    typed::TypedQueryable, CancellationToken, RuntimeError, Session, StatusReporter,
};
use tapmap_schemas::{Keys, MissionCounters, MissionPhase, MissionProgress, ServiceState};
use tokio::sync::watch;

pub use mission::{Mission, MissionError};

/// The service's name: its liveliness token is `alive/executor`.
pub const SERVICE: &str = tapmap_schemas::services::EXECUTOR;

/// How tap points are chosen along a segment.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, clap::ValueEnum)]
pub enum Strategy {
    /// The paper's: taps γ apart (the midpoint of segments under 1.5 γ).
    #[default]
    Uniform,
    /// Ends first: a tap beside each real end of every segment (a corner, a wall's end), the
    /// rest spread evenly between them, at most γ apart; then bisection between neighbouring
    /// taps that heard different materials until each change is located within --min-gap-m.
    Adaptive,
}

impl Strategy {
    pub fn name(self) -> &'static str {
        match self {
            Self::Uniform => "uniform",
            Self::Adaptive => "adaptive",
        }
    }
}

/// Distance from the boundary to the robot's base when it taps, metres (the default of
/// `--standoff-m`).
pub const DEFAULT_STANDOFF_M: f64 = 0.35;

#[derive(Debug, Clone, clap::Args)]
pub struct ExecutorArgs {
    /// How tap points are chosen.
    #[arg(long, value_enum, default_value = "uniform")]
    pub strategy: Strategy,
    /// The adaptive strategy bisects until neighbouring taps are this close, metres.
    #[arg(long, default_value_t = 0.25)]
    pub min_gap_m: f64,
    /// Spacing of taps along a segment (the paper's γ), metres.
    #[arg(long = "gamma", default_value_t = 1.0)]
    pub gamma_m: f64,
    /// Distance from the boundary to the robot's base when it arrives to tap, metres.
    #[arg(long, default_value_t = DEFAULT_STANDOFF_M)]
    pub standoff_m: f64,
    /// The robot's radius plus the inflation its navigation keeps from obstacles (on ROS, the
    /// costmap's inscribed radius), metres: the planner offers only approach poses and
    /// frontiers the navigation will take.
    #[arg(long, default_value_t = 0.2)]
    pub robot_radius_m: f64,
    /// Distance from base_link to the solenoid's tip at rest, metres.
    #[arg(long, default_value_t = 0.25)]
    pub tip_rest_m: f64,
    /// The solenoid's stroke, metres (the robot closes in so the surface is mid-stroke).
    #[arg(long, default_value_t = 0.015)]
    pub stroke_m: f64,
    /// The mission's name: it prefixes every tap id, and the state file belongs to it.
    #[arg(long, default_value = "m1")]
    pub mission_id: String,
    /// The executor's state file (the tap in flight, points given up, counters).
    #[arg(long, default_value = "tapmap-executor.json")]
    pub state: PathBuf,
    /// Tap an empty tap's point once more after a fresh approach.
    #[arg(long, default_value_t = true, action = clap::ArgAction::Set)]
    pub retry_empty: bool,
    /// The longest one drive may take (wall clock), seconds.
    #[arg(long, default_value_t = 120)]
    pub drive_timeout_s: u64,
    /// Give up after this many plan rounds.
    #[arg(long, default_value_t = 400)]
    pub max_rounds: u32,
    /// Exit once the mission is complete (otherwise keep serving its progress).
    #[arg(long)]
    pub exit_when_done: bool,
}

impl ExecutorArgs {
    fn check(&self) -> Result<(), ExecutorError> {
        let ok_id = !self.mission_id.is_empty()
            && self.mission_id.len() <= 24
            && self
                .mission_id
                .bytes()
                .all(|b| b.is_ascii_alphanumeric() || b == b'-' || b == b'_');
        if !ok_id {
            return Err(ExecutorError::Args(format!(
                "--mission-id {:?} must be 1-24 characters of A-Z a-z 0-9 - _",
                self.mission_id
            )));
        }
        for (name, value) in [
            ("--gamma", self.gamma_m),
            ("--standoff-m", self.standoff_m),
            ("--robot-radius-m", self.robot_radius_m),
            ("--tip-rest-m", self.tip_rest_m),
            ("--stroke-m", self.stroke_m),
            ("--min-gap-m", self.min_gap_m),
        ] {
            if !(value.is_finite() && value > 0.0) {
                return Err(ExecutorError::Args(format!(
                    "{name} must be a positive number, not {value}"
                )));
            }
        }
        Ok(())
    }
}

#[derive(Debug, thiserror::Error)]
pub enum ExecutorError {
    #[error(transparent)]
    Mission(#[from] MissionError),
    #[error(transparent)]
    Runtime(#[from] RuntimeError),
    #[error("{0}")]
    Args(String),
}

pub async fn run(
    session: Session,
    keys: Keys,
    args: ExecutorArgs,
    shutdown: CancellationToken,
) -> Result<(), ExecutorError> {
    args.check()?;
    tracing::info!(
        "mission {} under way: {} γ = {} m, state in {}",
        args.mission_id,
        args.strategy.name(),
        args.gamma_m,
        args.state.display()
    );
    let status = StatusReporter::start(&session, &keys, SERVICE).await?;
    let (progress_tx, progress_rx) = watch::channel(MissionProgress {
        stamp_ns: 0,
        phase: MissionPhase::Starting,
        counters: MissionCounters::default(),
        taps_done: 0,
        taps_left: 0,
        exploration_complete: false,
        detail: String::new(),
        tour_left: Vec::new(),
        frontier_goal: None,
        frontiers_left: Vec::new(),
        tap_points_unreachable: Vec::new(),
    });
    let server = tokio::spawn(serve_progress(
        session.clone(),
        keys.clone(),
        progress_rx,
        shutdown.clone(),
    ));
    let exit_when_done = args.exit_when_done;
    let mut mission = Mission::start(&session, &keys, args, progress_tx, &shutdown).await?;
    status
        .set_state(ServiceState::Ready, "mission under way")
        .await;
    let result = mission.run(&shutdown).await;
    match &result {
        Ok(MissionPhase::Complete) => {
            status
                .set_state(ServiceState::Ready, "mission complete")
                .await;
            if !exit_when_done {
                shutdown.cancelled().await;
            }
        }
        Ok(_) => {}
        Err(err) => {
            status
                .set_state(ServiceState::Degraded, format!("mission failed: {err}"))
                .await;
            tracing::error!("mission failed: {err}");
            // Keep serving the failure until stopped: the launcher and operators read it.
            shutdown.cancelled().await;
        }
    }
    shutdown.cancel();
    let _ = server.await;
    result.map(|_| ()).map_err(ExecutorError::from)
}

/// Publishes each change of the progress on `mission/progress` and answers queries there.
async fn serve_progress(
    session: Session,
    keys: Keys,
    mut progress: watch::Receiver<MissionProgress>,
    shutdown: CancellationToken,
) -> Result<(), RuntimeError> {
    let publisher =
        tapmap_runtime::typed::TypedPublisher::declare(&session, &keys.mission_progress()).await?;
    let queries = TypedQueryable::declare(&session, &keys.mission_progress()).await?;
    loop {
        tokio::select! {
            _ = shutdown.cancelled() => break,
            changed = progress.changed() => {
                if changed.is_err() {
                    break;
                }
                let latest = progress.borrow_and_update().clone();
                if let Err(err) = publisher.put(&latest).await {
                    tracing::warn!("progress not published: {err}");
                }
            }
            Some(query) = queries.recv() => {
                let latest = progress.borrow().clone();
                if let Err(err) = query.reply(&latest).await {
                    tracing::debug!("progress reply failed: {err}");
                }
            }
        }
    }
    Ok(())
}
