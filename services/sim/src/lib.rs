//! The sim service: the embedded stand-in for GMapping, the navigation stack and the robot's
//! hardware. It publishes what the ros-bridge publishes on a robot (`map/occupancy`, `pose`,
//! `scan`, `nav/status`), takes goals on `nav/goal` and `nav/cancel`, answers the simulated tap
//! head on `sim/contact`, and reports its clock and odometry on `sim/state`.
//!
//! A goal is driven on a blocking thread; its poses, scans and the map it ends with are
//! published in order before its final status, so whoever plans after a `Succeeded` sees the map
//! it was reached with. A goal sent again with the same id is answered with its status, not
//! driven twice.
//!
//! With `--state FILE` the robot survives a restart of this service (`kill -9` included): its
//! true pose, the map it has built, its clock, odometry and solenoid count, and the goals
//! finished and in flight are written atomically after every leg of a drive (half a metre; on a
//! map so big that writing it takes long, no more than a fifth of the time), at every goal's
//! start and end, and before every tap is answered; a restarted service resumes from the file
//! and drives the goal in flight on.

use std::{
    collections::{HashMap, VecDeque},
    path::PathBuf,
    sync::{
        atomic::{AtomicBool, Ordering},
        Arc, Mutex,
    },
    time::{Duration, Instant},
};

use tapmap_runtime::{
    typed::{TypedPublisher, TypedQuery, TypedQueryable, TypedSubscriber},
    CancellationToken, RuntimeError, Session, StatusReporter,
};
use tapmap_schemas::{
    Keys, LaserScan, NavCancel, NavGoal, NavState, NavStatus, OccupancyGrid, RobotPose,
    ServiceState, SimState, TapRequest,
};
use tokio::sync::mpsc;

use tapmap_simulation::{
    simulation::{
        snapshot::{SimSnapshot, FINISHED_GOALS_KEPT},
        store::{ServiceGoals, SimStore},
        NavOutcome, NoiseParams, RobotParams, SimEvent, Simulation,
    },
    world::{World, WorldError},
};

/// While driving, the wall time between two saves is at least this many times what the last one
/// took to write (so saving costs at most a fifth of the drive), and at least
/// [`MIN_SAVE_INTERVAL`]. Saves that must not wait (a tap fired, a goal begun or ended) are
/// made at once.
const SAVE_SPACING: u32 = 4;
const MIN_SAVE_INTERVAL: Duration = Duration::from_millis(500);

pub const SERVICE: &str = tapmap_schemas::services::SIM;

#[derive(Debug, thiserror::Error)]
pub enum SimError {
    #[error(transparent)]
    World(#[from] WorldError),
    #[error(transparent)]
    Runtime(#[from] RuntimeError),
    #[error("{0}")]
    Args(String),
}

#[derive(Debug, Clone, clap::Args)]
pub struct SimArgs {
    /// The world: a YAML naming a material-coloured PNG (see worlds/README.md).
    #[arg(long)]
    pub world: PathBuf,
    /// Seed of every random draw (LiDAR noise, localisation error).
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Scale of the sensor noise: 1 is a robot like the paper's (1 cm, 0.5° localisation
    /// error; 4 mm LiDAR noise), 0 a perfect one.
    #[arg(long, default_value_t = 1.0)]
    pub noise: f64,
    /// Simulated seconds per wall second; 0 runs as fast as the other services keep up.
    #[arg(long, default_value_t = 0.0)]
    pub real_time_factor: f64,
    /// Driving speed, m/s.
    #[arg(long, default_value_t = RobotParams::default().speed_mps)]
    pub speed_mps: f64,
    /// Turning speed, rad/s.
    #[arg(long, default_value_t = RobotParams::default().turn_rate_radps)]
    pub turn_rate_radps: f64,
    /// Distance from base_link to the solenoid's tip at rest, m (the executor must agree).
    #[arg(long, default_value_t = RobotParams::default().tip_rest_m)]
    pub tip_rest_m: f64,
    /// How often the map, pose and state are published again while idle, ms (for late
    /// joiners).
    #[arg(long, default_value_t = 1000)]
    pub republish_ms: u64,
    /// Keep the robot's state in this file and resume from it when the service starts again
    /// (see the module's documentation); without it a restart starts the robot afresh.
    #[arg(long)]
    pub state: Option<PathBuf>,
}

impl SimArgs {
    fn check(&self) -> Result<(), SimError> {
        let positive = |name: &str, v: f64, allow_zero: bool| {
            if v.is_finite() && (v > 0.0 || allow_zero && v == 0.0) {
                Ok(())
            } else {
                Err(SimError::Args(format!(
                    "{name} must be a positive number, not {v}"
                )))
            }
        };
        positive("--noise", self.noise, true)?;
        positive("--real-time-factor", self.real_time_factor, true)?;
        positive("--speed-mps", self.speed_mps, false)?;
        positive("--turn-rate-radps", self.turn_rate_radps, false)?;
        positive("--tip-rest-m", self.tip_rest_m, false)
    }
}

type Shared = Arc<Mutex<Simulation>>;

fn lock<T>(shared: &Mutex<T>) -> std::sync::MutexGuard<'_, T> {
    shared
        .lock()
        .unwrap_or_else(|poisoned| poisoned.into_inner())
}

/// Writes the robot's state to `--state` (a snapshot and a journal of what changed since),
/// with the service's goals.
struct Persister {
    store: Option<SimStore>,
    finished: VecDeque<NavStatus>,
    /// How many of `finished`, at its end, ended since the last save.
    newly_finished: usize,
    in_flight: Option<NavGoal>,
    last_save: Option<Instant>,
    /// How long the last write took.
    last_save_took: Duration,
    /// The last write failed (said once until one succeeds again).
    failing: bool,
}

type SharedPersister = Arc<Mutex<Persister>>;

impl Persister {
    /// Saves now, or (unless `force`) only when the last save is [`MIN_SAVE_INTERVAL`] old and
    /// [`SAVE_SPACING`] times its own writing time.
    fn save(&mut self, sim: &mut Simulation, force: bool) {
        let Some(store) = &mut self.store else { return };
        if !force
            && self.last_save.is_some_and(|at| {
                at.elapsed() < (self.last_save_took * SAVE_SPACING).max(MIN_SAVE_INTERVAL)
            })
        {
            return;
        }
        let started = Instant::now();
        let goals = ServiceGoals {
            finished: &self.finished,
            newly_finished: self.newly_finished,
            in_flight: self.in_flight.as_ref(),
        };
        match store.save(sim, &goals) {
            Ok(_) => {
                if self.failing {
                    tracing::info!(
                        "the robot's state is written to {} again",
                        store.path().display()
                    );
                }
                self.failing = false;
                self.newly_finished = 0;
                self.last_save = Some(Instant::now());
                self.last_save_took = started.elapsed();
            }
            Err(err) if !self.failing => {
                tracing::error!("cannot save the robot's state (a restart would lose it): {err}");
                self.failing = true;
            }
            Err(_) => {}
        }
    }

    fn finish(&mut self, status: NavStatus) {
        self.in_flight = None;
        self.finished
            .retain(|known| known.goal_id != status.goal_id);
        self.finished.push_back(status);
        self.newly_finished += 1;
        while self.finished.len() > FINISHED_GOALS_KEPT {
            self.finished.pop_front();
        }
    }
}

/// The robot from `--state` if there is a usable snapshot there, else a fresh one.
fn start_robot(
    args: &SimArgs,
    robot: RobotParams,
    noise: NoiseParams,
) -> Result<(Simulation, Option<SimSnapshot>), SimError> {
    let world = World::load(&args.world)?;
    let Some(path) = &args.state else {
        return Ok((Simulation::new(world, robot, noise, args.seed), None));
    };
    let problem = match SimSnapshot::load(path) {
        Ok(None) => None,
        Ok(Some(snapshot)) => match Simulation::resume(world, robot, noise, &snapshot) {
            Ok(sim) => {
                if snapshot.journal_torn_bytes > 0 {
                    tracing::warn!(
                        "the last {} bytes of the journal beside {} are a torn record (a save \
                         cut short); left out",
                        snapshot.journal_torn_bytes,
                        path.display()
                    );
                }
                tracing::info!(
                    "resumed the robot from {} and {} journal records: sim time {:.1} s, {} taps \
                     fired, {} goals finished{}",
                    path.display(),
                    snapshot.journal_records,
                    snapshot.sim_time_ns() as f64 / 1e9,
                    snapshot.taps(),
                    snapshot.finished_goals.len(),
                    match &snapshot.goal_in_flight {
                        Some(goal) => format!(", goal {} in flight", goal.goal_id),
                        None => String::new(),
                    }
                );
                return Ok((sim, Some(snapshot)));
            }
            Err(err) => Some(err.to_string()),
        },
        Err(err) => Some(err.to_string()),
    };
    if let Some(problem) = problem {
        // Kept aside for a look, never resumed: the robot starts afresh.
        let mut aside = path.file_name().unwrap_or_default().to_os_string();
        aside.push(".unusable");
        let aside = path.with_file_name(aside);
        let _ = std::fs::rename(path, &aside);
        tracing::error!(
            "the robot's state in {} cannot be resumed ({problem}); it is kept as {} and the \
             robot starts afresh",
            path.display(),
            aside.display()
        );
    }
    Ok((
        Simulation::new(World::load(&args.world)?, robot, noise, args.seed),
        None,
    ))
}

struct Outputs {
    grid: TypedPublisher<OccupancyGrid>,
    pose: TypedPublisher<RobotPose>,
    scan: TypedPublisher<LaserScan>,
    nav_status: TypedPublisher<NavStatus>,
    state: TypedPublisher<SimState>,
}

impl Outputs {
    async fn event(&self, event: SimEvent) {
        let result = match &event {
            SimEvent::Pose(pose) => self.pose.put(pose).await,
            SimEvent::Scan(scan) => self.scan.put(scan).await,
            SimEvent::Grid(grid) => self.grid.put(grid).await,
        };
        if let Err(err) = result {
            tracing::warn!("could not publish: {err}");
        }
    }

    async fn status(&self, status: &NavStatus) {
        if let Err(err) = self.nav_status.put(status).await {
            tracing::warn!("nav status {} not published: {err}", status.goal_id);
        }
    }

    async fn snapshot(&self, sim: &Shared) {
        let (grid, pose, state) = {
            let sim = lock(sim);
            (sim.grid(), sim.estimate(), sim.state())
        };
        self.event(SimEvent::Grid(grid)).await;
        self.event(SimEvent::Pose(pose)).await;
        if let Err(err) = self.state.put(&state).await {
            tracing::warn!("sim state not published: {err}");
        }
    }
}

struct ActiveGoal {
    goal_id: u64,
    cancel: Arc<AtomicBool>,
    handle: tokio::task::JoinHandle<(NavOutcome, u64)>,
}

pub async fn run(
    session: Session,
    keys: Keys,
    args: SimArgs,
    shutdown: CancellationToken,
) -> Result<(), SimError> {
    args.check()?;
    let robot = RobotParams {
        speed_mps: args.speed_mps,
        turn_rate_radps: args.turn_rate_radps,
        tip_rest_m: args.tip_rest_m,
        ..RobotParams::default()
    };
    let (simulation, resumed) = start_robot(&args, robot, NoiseParams::scaled(args.noise))?;
    let world = &simulation.world;
    tracing::info!(
        "world {}: {:.1} m x {:.1} m at {} m, materials {:?}",
        world.name,
        world.width_m(),
        world.height_m(),
        world.resolution_m,
        world.materials_present()
    );
    let world_name = world.name.clone();
    let persister: SharedPersister = Arc::new(Mutex::new(Persister {
        store: args
            .state
            .clone()
            .map(|path| SimStore::new(path, resumed.as_ref())),
        newly_finished: 0,
        finished: resumed
            .as_ref()
            .map(|snapshot| snapshot.finished_goals.iter().cloned().collect())
            .unwrap_or_default(),
        in_flight: None,
        last_save: None,
        last_save_took: Duration::ZERO,
        failing: false,
    }));
    let resumed_goal = resumed.and_then(|snapshot| snapshot.goal_in_flight);
    let sim: Shared = Arc::new(Mutex::new(simulation));
    // The first snapshot: a fresh robot's state is on disk before anyone drives it.
    // Locks are taken sim first, then the persister, everywhere.
    {
        let mut sim = lock(&sim);
        lock(&persister).save(&mut sim, true);
    }
    let outputs = Outputs {
        grid: TypedPublisher::declare(&session, &keys.occupancy()).await?,
        pose: TypedPublisher::declare(&session, &keys.pose()).await?,
        scan: TypedPublisher::declare(&session, &keys.scan()).await?,
        nav_status: TypedPublisher::declare(&session, &keys.nav_status()).await?,
        state: TypedPublisher::declare(&session, &keys.sim_state()).await?,
    };
    let goals = TypedSubscriber::<NavGoal>::declare(&session, &keys.nav_goal()).await?;
    let cancels = TypedSubscriber::<NavCancel>::declare(&session, &keys.nav_cancel()).await?;
    let contacts = TypedQueryable::declare(&session, &keys.sim_contact()).await?;
    let state_queries = TypedQueryable::declare(&session, &keys.sim_state()).await?;
    let status = StatusReporter::start(&session, &keys, SERVICE).await?;
    status
        .set_state(ServiceState::Ready, format!("world {world_name}"))
        .await;
    outputs.snapshot(&sim).await;

    let (events_tx, mut events_rx) = mpsc::unbounded_channel::<SimEvent>();
    let mut finished: HashMap<u64, NavStatus> = lock(&persister)
        .finished
        .iter()
        .map(|status| (status.goal_id, status.clone()))
        .collect();
    let mut active: Option<ActiveGoal> = None;
    if let Some(goal) = resumed_goal {
        tracing::info!("driving goal {} on from where the robot was", goal.goal_id);
        active = Some(
            start_goal(
                &sim,
                &persister,
                goal,
                &events_tx,
                &outputs,
                args.real_time_factor,
            )
            .await,
        );
    }
    let mut pending: Option<NavGoal> = None;
    let mut republish = tokio::time::interval(Duration::from_millis(args.republish_ms.max(50)));
    let (mut succeeded, mut failed, mut taps) = (0u64, 0u64, 0u64);
    loop {
        tokio::select! {
            biased;
            _ = shutdown.cancelled() => break,
            Some(event) = events_rx.recv() => outputs.event(event).await,
            joined = async {
                match active.as_mut() {
                    Some(goal) => (&mut goal.handle).await,
                    None => std::future::pending().await,
                }
            } => {
                let Some(done) = active.take() else { continue };
                // Everything the drive produced goes out before its final status.
                while let Ok(event) = events_rx.try_recv() {
                    outputs.event(event).await;
                }
                let final_status = match joined {
                    Ok((outcome, clock_ns)) => NavStatus {
                        goal_id: done.goal_id,
                        stamp_ns: clock_ns,
                        state: outcome.state,
                        detail: outcome.detail,
                    },
                    Err(err) => NavStatus {
                        goal_id: done.goal_id,
                        stamp_ns: lock(&sim).clock_ns(),
                        state: NavState::Aborted,
                        detail: format!("the simulator's drive failed: {err}"),
                    },
                };
                if final_status.state == NavState::Succeeded {
                    succeeded += 1;
                } else {
                    failed += 1;
                    let at = lock(&sim).estimate().map_from_base_link;
                    tracing::info!(
                        "goal {} {:?} with the robot at ({:.2}, {:.2}): {}",
                        final_status.goal_id,
                        final_status.state,
                        at.x_m,
                        at.y_m,
                        final_status.detail
                    );
                }
                status.set_counter("goals_succeeded", succeeded);
                status.set_counter("goals_failed", failed);
                outputs.status(&final_status).await;
                let state = lock(&sim).state();
                if let Err(err) = outputs.state.put(&state).await {
                    tracing::warn!("sim state not published: {err}");
                }
                {
                    let mut sim = lock(&sim);
                    let mut persister = lock(&persister);
                    persister.finish(final_status.clone());
                    persister.save(&mut sim, true);
                }
                finished.insert(done.goal_id, final_status);
                if let Some(next) = pending.take() {
                    active = Some(start_goal(&sim, &persister, next, &events_tx, &outputs, args.real_time_factor).await);
                }
            }
            Some(received) = goals.recv() => {
                let goal = received.message;
                if let Some(known) = finished.get(&goal.goal_id) {
                    outputs.status(known).await;
                } else if active.as_ref().is_some_and(|a| a.goal_id == goal.goal_id)
                    || pending.as_ref().is_some_and(|p| p.goal_id == goal.goal_id)
                {
                    // A resend of the goal being driven: it is under way.
                    outputs.status(&NavStatus {
                        goal_id: goal.goal_id,
                        stamp_ns: goal.stamp_ns,
                        state: NavState::Active,
                        detail: String::new(),
                    }).await;
                } else if let Some(current) = &active {
                    // A new goal preempts the one being driven (as move_base does).
                    current.cancel.store(true, Ordering::Relaxed);
                    pending = Some(goal);
                } else {
                    active = Some(start_goal(&sim, &persister, goal, &events_tx, &outputs, args.real_time_factor).await);
                }
            }
            Some(received) = cancels.recv() => {
                if let Some(current) = active.as_ref().filter(|a| a.goal_id == received.message.goal_id) {
                    current.cancel.store(true, Ordering::Relaxed);
                }
            }
            Some(query) = contacts.recv() => {
                if answer_contact(&sim, &persister, &query, active.is_some()).await {
                    taps += 1;
                    status.set_counter("taps", taps);
                }
            }
            Some(query) = state_queries.recv() => {
                let state = lock(&sim).state();
                if let Err(err) = query.reply(&state).await {
                    tracing::debug!("sim state reply failed: {err}");
                }
            }
            _ = republish.tick() => {
                if active.is_none() {
                    outputs.snapshot(&sim).await;
                }
            }
        }
    }
    if let Some(goal) = active {
        goal.cancel.store(true, Ordering::Relaxed);
    }
    status
        .set_state(ServiceState::Stopping, "shutting down")
        .await;
    Ok(())
}

async fn start_goal(
    sim: &Shared,
    persister: &SharedPersister,
    goal: NavGoal,
    events: &mpsc::UnboundedSender<SimEvent>,
    outputs: &Outputs,
    real_time_factor: f64,
) -> ActiveGoal {
    outputs
        .status(&NavStatus {
            goal_id: goal.goal_id,
            stamp_ns: goal.stamp_ns,
            state: NavState::Active,
            detail: String::new(),
        })
        .await;
    {
        let mut sim = lock(sim);
        let mut persister = lock(persister);
        persister.in_flight = Some(goal.clone());
        persister.save(&mut sim, true);
    }
    let cancel = Arc::new(AtomicBool::new(false));
    let goal_id = goal.goal_id;
    let handle = {
        let (sim, events, cancel) = (Arc::clone(sim), events.clone(), Arc::clone(&cancel));
        let persister = Arc::clone(persister);
        tokio::task::spawn_blocking(move || {
            let mut sim = lock(&sim);
            let mut buffer = Vec::new();
            let mut paced_to = sim.clock_ns();
            let outcome = sim.navigate(&goal, &mut buffer, |buffer, sim| {
                lock(&persister).save(sim, false);
                let clock_ns = sim.clock_ns();
                for event in buffer.drain(..) {
                    // The receiver lives as long as the service loop; a send after shutdown
                    // has no one to tell.
                    let _ = events.send(event);
                }
                if real_time_factor > 0.0 {
                    let wait = (clock_ns.saturating_sub(paced_to)) as f64 / 1e9 / real_time_factor;
                    std::thread::sleep(Duration::from_secs_f64(wait.min(60.0)));
                    paced_to = clock_ns;
                }
                cancel.load(Ordering::Relaxed)
            });
            for event in buffer.drain(..) {
                let _ = events.send(event);
            }
            (outcome, sim.clock_ns())
        })
    };
    ActiveGoal {
        goal_id,
        cancel,
        handle,
    }
}

/// Answers one `sim/contact` query; true when a contact was sent. The tap is on disk before
/// the answer leaves, so a restarted sim neither forgets it nor fires it twice.
async fn answer_contact(
    sim: &Shared,
    persister: &SharedPersister,
    query: &TypedQuery,
    driving: bool,
) -> bool {
    let Some(request) = query.payload_or_refuse::<TapRequest>("contact").await else {
        return false;
    };
    if driving {
        let reason = "the robot is driving; tap once it has stopped";
        tracing::warn!("contact refused: {reason}");
        query.refuse_or_log(reason).await;
        return false;
    }
    let contact = {
        let mut sim = lock(sim);
        let contact = sim.contact(&request.context.tap_id);
        lock(persister).save(&mut sim, true);
        contact
    };
    match query.reply(&contact).await {
        Ok(()) => true,
        Err(err) => {
            tracing::warn!("contact reply failed: {err}");
            false
        }
    }
}
