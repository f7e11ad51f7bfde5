//! Algorithm 1: plan → tour → for each tap point drive, orient, close in, tap, wait for the
//! observation to be stored → next frontier → again, until no frontier is left.
//!
//! Everything that matters survives a restart: the taps are in the mapper (the planner plans
//! only what they do not cover), and the tap in flight, the points given up and the counters
//! are in the state file. A restarted executor first resends the tap it had in flight, under
//! the same id: the tap head answers a finished tap from memory and the mapper stores a tap id
//! once, so no tap is lost or done twice.

use std::time::Duration;

use tapmap_mapper_client::{fetch_map, fetch_observation};
use tapmap_planning::{
    change::{new_boundary_cells, Window},
    Thresholds,
};
use tapmap_runtime::{
    deliver_until_acked, typed, CancellationToken, RetryPolicy, RuntimeError, Session,
};
use tapmap_schemas::{
    wrap_angle_rad, Keys, LaserScan, Material, MissionPhase, MissionProgress, ObservationAck,
    OccupancyGrid, PlanParams, PlanRequest, PlannedTap, Point2, Pose2D, TapContext, TapId, TapPlan,
    TapRequest,
};
use tokio::sync::watch;

use crate::{
    robot::{Drive, Robot},
    state::{MissionState, StateError, StateFile},
    ExecutorArgs, Strategy,
};

#[derive(Debug, thiserror::Error)]
pub enum MissionError {
    #[error(transparent)]
    State(#[from] StateError),
    #[error(transparent)]
    Runtime(#[from] RuntimeError),
    #[error("{0}")]
    GaveUp(String),
}

/// A tap point and a frontier goal count as the same place within these.
const SAME_POINT_M: f64 = 0.1;
const SAME_FRONTIER_M: f64 = 0.5;
/// Where nothing lies ahead at a tap point, the robot turns to the LiDAR return nearest to where
/// the map has the point, if one ends within this of it, metres, ...
const FIND_SURFACE_M: f64 = 0.3;
/// ... and no more than this far off straight ahead, radians.
const FIND_SURFACE_TURN_RAD: f64 = std::f64::consts::FRAC_PI_4;
/// A frontier reached this many times and still offered is given up.
const FRONTIER_VISITS: usize = 2;
/// A tap point whose approach cannot be driven to is planned once more on a newer map (the map
/// changes while a long tour is driven: what was reachable when the tour was planned may be
/// cut off now, and a fresh approach pose may not be); failing again, it is given up.
const PLANS_PER_POINT: usize = 2;
/// How long a plan round waits for a map as new as the robot's last stop (wall clock).
const FRESH_MAP_WAIT: Duration = Duration::from_secs(15);
/// A tour is planned again before a leg longer than this (straight line between approach poses,
/// metres): the LiDAR saw more of where the robot has been tapping than the tour knew of when
/// it was planned, and what it saw is best tapped before the robot leaves, not on a trip back.
const REPLAN_BEFORE_LEG_M: f64 = 3.0;
/// A robot that finds nothing in reach while frontiers are left backs off to where it stood
/// before, at least this far away and at most [`RETREAT_MAX_M`] (straight line, metres), and
/// plans again: its map may have closed the way it came in (a scan from a tight spot), which
/// the navigation can still drive.
const RETREAT_MIN_M: f64 = 1.5;
/// Farther than this is no way out of a pocket but a trip across the building.
const RETREAT_MAX_M: f64 = 5.0;
/// At most this many such retreats while no frontier is in reach (the taps a retreat finds do
/// not count: they are the pocket's own) before the mission ends as it stands.
const MAX_RETREATS: usize = 3;
/// New boundary is looked for this far around the approach poses a tour has visited (metres):
/// what the LiDAR saw while the robot tapped there, near enough to be worth a tap before it
/// leaves.
const NEW_BOUNDARY_MARGIN_M: f64 = 4.0;
/// How many of the robot's latest stops are kept to back off to.
const STOPS_KEPT: usize = 32;

pub struct Mission {
    session: Session,
    keys: Keys,
    args: ExecutorArgs,
    robot: Robot,
    file: StateFile,
    state: MissionState,
    progress: watch::Sender<MissionProgress>,
    taps_done: u32,
    taps_left: u32,
    /// The current tour's tap points still to visit, for displays.
    tour_left: Vec<Point2>,
    frontier_goal: Option<Point2>,
    clock_ns: u64,
    stale_map_said: bool,
    /// Set when an approach failed for the first time: the tour stops and is planned again.
    replan_now: bool,
    /// The map the current tour was planned on (the mapper's copy), to tell what was seen
    /// since; only for a tour with a leg over [`REPLAN_BEFORE_LEG_M`].
    plan_grid: Option<OccupancyGrid>,
}

impl Mission {
    pub async fn start(
        session: &Session,
        keys: &Keys,
        args: ExecutorArgs,
        progress: watch::Sender<MissionProgress>,
        shutdown: &CancellationToken,
    ) -> Result<Self, MissionError> {
        let file = StateFile::new(&args.state);
        let state = file.load_or_new(&args.mission_id)?;
        let robot = Robot::connect(
            session,
            keys,
            Duration::from_secs(args.drive_timeout_s),
            shutdown,
        )
        .await?;
        Ok(Self {
            session: session.clone(),
            keys: keys.clone(),
            args,
            robot,
            file,
            state,
            progress,
            taps_done: 0,
            taps_left: 0,
            tour_left: Vec::new(),
            frontier_goal: None,
            clock_ns: 0,
            stale_map_said: false,
            replan_now: false,
            plan_grid: None,
        })
    }

    fn publish(&self, phase: MissionPhase, detail: impl Into<String>) {
        let counters = self.state.counters;
        let progress = MissionProgress {
            stamp_ns: self.clock_ns,
            phase,
            counters,
            taps_done: self.taps_done,
            taps_left: self.taps_left,
            exploration_complete: phase == MissionPhase::Complete
                && self.state.frontiers_left.is_empty(),
            detail: detail.into(),
            tour_left: self.tour_left.clone(),
            frontier_goal: if phase == MissionPhase::Exploring {
                self.frontier_goal
            } else {
                None
            },
            frontiers_left: self.state.frontiers_left.clone(),
            tap_points_unreachable: self.state.skipped.clone(),
        };
        self.progress.send_replace(progress);
    }

    /// How the mission ended, in words: complete only when no frontier is left at all.
    fn ending(&self) -> String {
        let (frontiers, points) = (self.state.frontiers_left.len(), self.state.skipped.len());
        if frontiers == 0 && points == 0 {
            return "complete: no frontier left and every tap point tapped".into();
        }
        let listed = |points: &[Point2]| {
            let mut text: Vec<String> = points
                .iter()
                .take(5)
                .map(|p| format!("({:.1}, {:.1})", p.x_m, p.y_m))
                .collect();
            if points.len() > 5 {
                text.push(format!("and {} more", points.len() - 5));
            }
            text.join(", ")
        };
        let mut parts = Vec::new();
        if frontiers > 0 {
            parts.push(format!(
                "{frontiers} frontier(s) unreachable or given up at {}",
                listed(&self.state.frontiers_left)
            ));
        }
        if points > 0 {
            parts.push(format!(
                "{points} tap point(s) unreachable at {}",
                listed(&self.state.skipped)
            ));
        }
        format!("stopped with {}", parts.join("; "))
    }

    fn save(&self) -> Result<(), MissionError> {
        Ok(self.file.save(&self.state)?)
    }

    /// Runs the mission to its end (or shutdown). Returns the final phase.
    pub async fn run(
        &mut self,
        shutdown: &CancellationToken,
    ) -> Result<MissionPhase, MissionError> {
        self.publish(MissionPhase::Starting, "waiting for the robot's pose");
        let Some(pose) = self.robot.pose(shutdown).await else {
            return Ok(MissionPhase::Starting);
        };
        self.clock_ns = pose.stamp_ns;
        self.count_done().await;
        if self.state.complete {
            let ending = format!("already ended: {}", self.ending());
            self.publish(MissionPhase::Complete, ending);
            return Ok(MissionPhase::Complete);
        }
        if let Some(request) = self.state.in_flight.clone() {
            tracing::info!(
                "resuming: tap {} was in flight; sending it again",
                request.context.tap_id
            );
            if self.deliver(&request, shutdown).await?.is_none() {
                return Ok(MissionPhase::Starting);
            }
        }
        loop {
            if shutdown.is_cancelled() {
                return Ok(MissionPhase::Starting);
            }
            if self.state.counters.rounds >= self.args.max_rounds {
                let detail = format!("gave up after {} rounds", self.args.max_rounds);
                self.publish(MissionPhase::Failed, detail.clone());
                return Err(MissionError::GaveUp(detail));
            }
            self.state.counters.rounds += 1;
            self.save()?;
            let Some(plan) = self.plan(shutdown).await? else {
                return Ok(MissionPhase::Starting);
            };
            if plan.frontier_goal.is_some() {
                // Some frontier is in reach again: out of any pocket.
                self.state.retreats.clear();
            }
            let taps: Vec<PlannedTap> = plan
                .tour
                .iter()
                .filter_map(|i| plan.taps.get(*i as usize))
                .filter(|tap| {
                    !self
                        .state
                        .skipped
                        .iter()
                        .any(|s| s.distance_to(&tap.tap_point) < SAME_POINT_M)
                })
                .copied()
                .collect();
            if !taps.is_empty() {
                // The tour's map, to tell what was seen since: needed only before a long leg.
                self.plan_grid = if taps.windows(2).any(|pair| long_leg(&pair[0], &pair[1])) {
                    self.robot
                        .grid_after(plan.map_stamp_ns, FRESH_MAP_WAIT, shutdown)
                        .await
                        .filter(|grid| grid.stamp_ns >= plan.map_stamp_ns)
                } else {
                    None
                };
                self.tour(&taps, shutdown).await?;
                continue;
            }
            match plan.frontier_goal {
                None => {
                    if !plan.frontiers_left.is_empty() {
                        match self.retreat(plan.frontiers_left.len(), shutdown).await? {
                            None => return Ok(MissionPhase::Starting),
                            Some(true) => continue,
                            Some(false) => {}
                        }
                    }
                    self.state.complete = true;
                    self.state.frontiers_left = plan.frontiers_left.clone();
                    self.save()?;
                    self.taps_left = 0;
                    self.tour_left.clear();
                    let ending = self.ending();
                    self.publish(MissionPhase::Complete, ending);
                    return Ok(MissionPhase::Complete);
                }
                Some(goal) => {
                    if !self.explore(goal, shutdown).await? {
                        return Ok(MissionPhase::Starting);
                    }
                }
            }
        }
    }

    /// How many taps of this mission the mapper holds.
    async fn count_done(&mut self) {
        let prefix = format!("{}-", self.args.mission_id);
        match fetch_map(&self.session, &self.keys, Duration::from_secs(5)).await {
            Ok(map) => {
                self.taps_done = map
                    .observations
                    .iter()
                    .filter(|s| s.observation.tap_id().as_str().starts_with(&prefix))
                    .count() as u32;
            }
            Err(err) => tracing::warn!("the mapper does not answer yet ({err})"),
        }
    }

    /// Asks the planner until it answers with a plan made from a map at least as new as the
    /// robot's last stop. A map that stays older than that for `FRESH_MAP_WAIT` (a SLAM that
    /// publishes its map every few seconds, or none at all) is planned on anyway, said once;
    /// waiting for the fresh one first keeps a simulated mission's decisions independent of how
    /// fast the map travels.
    async fn plan(
        &mut self,
        shutdown: &CancellationToken,
    ) -> Result<Option<TapPlan>, MissionError> {
        let mut warned = false;
        let fresh_deadline = tokio::time::Instant::now() + FRESH_MAP_WAIT;
        loop {
            let Some(pose) = self.robot.pose(shutdown).await else {
                return Ok(None);
            };
            let request = PlanRequest {
                map_from_base_link: pose.map_from_base_link,
                params: PlanParams {
                    gamma_m: self.args.gamma_m,
                    standoff_m: self.args.standoff_m,
                    robot_radius_m: self.args.robot_radius_m,
                    tap_segment_ends: self.args.strategy == Strategy::Adaptive,
                    ..PlanParams::default()
                },
                blacklist: self.state.blacklist.clone(),
            };
            let key = self.keys.plan_taps();
            let answer = tokio::select! {
                _ = shutdown.cancelled() => return Ok(None),
                answer = typed::query::<PlanRequest, TapPlan>(
                    &self.session,
                    &key,
                    Some(&request),
                    Duration::from_secs(30),
                ) => answer,
            };
            match answer {
                Ok(plan) if plan.map_stamp_ns >= self.clock_ns => return Ok(Some(plan)),
                Ok(plan) if tokio::time::Instant::now() >= fresh_deadline => {
                    if !self.stale_map_said {
                        tracing::warn!(
                            "the map is {:.1} s older than the robot's last stop after {} s of \
                             waiting; planning on it (said once)",
                            self.clock_ns.saturating_sub(plan.map_stamp_ns) as f64 / 1e9,
                            FRESH_MAP_WAIT.as_secs()
                        );
                        self.stale_map_said = true;
                    }
                    return Ok(Some(plan));
                }
                Ok(_) => {}
                Err(err) => {
                    if !warned {
                        tracing::warn!("no plan yet ({err}); asking again");
                        warned = true;
                    }
                }
            }
            tokio::select! {
                _ = shutdown.cancelled() => return Ok(None),
                _ = tokio::time::sleep(Duration::from_millis(50)) => {}
            }
        }
    }

    /// Whether the map shows enough new boundary near the approach poses `visited` since the
    /// tour was planned to plan it again ([`worth_replanning`]), with the map as new as the
    /// robot's last stop.
    async fn seen_more_since_plan(
        &mut self,
        visited: &[PlannedTap],
        shutdown: &CancellationToken,
    ) -> bool {
        let now = self
            .robot
            .grid_after(self.clock_ns, FRESH_MAP_WAIT, shutdown)
            .await;
        worth_replanning(
            self.plan_grid.as_ref(),
            now.as_ref(),
            visited,
            self.args.gamma_m,
        )
    }

    async fn tour(
        &mut self,
        taps: &[PlannedTap],
        shutdown: &CancellationToken,
    ) -> Result<(), MissionError> {
        let mut labelled: Vec<(PlannedTap, Material)> = Vec::new();
        self.replan_now = false;
        for (k, tap) in taps.iter().enumerate() {
            if k > 0
                && long_leg(&taps[k - 1], tap)
                && self.seen_more_since_plan(&taps[..k], shutdown).await
            {
                // About to leave: what the taps here revealed joins the tour before the robot
                // drives off (else it is fetched on a trip back later).
                break;
            }
            self.taps_left = (taps.len() - k) as u32;
            self.tour_left = taps[k..].iter().map(|t| t.tap_point).collect();
            self.publish(
                MissionPhase::Tapping,
                format!(
                    "tap point ({:.2}, {:.2})",
                    tap.tap_point.x_m, tap.tap_point.y_m
                ),
            );
            let Some(mut label) = self.visit(tap, 0, shutdown).await? else {
                if shutdown.is_cancelled() {
                    return Ok(());
                }
                if self.replan_now {
                    // The map moved under the tour: plan the rest again.
                    break;
                }
                continue;
            };
            if label == Material::Empty && self.args.retry_empty {
                // The tip met nothing: approach again (a fresh localisation) and tap once more.
                self.state.counters.taps_retried += 1;
                self.save()?;
                if let Some(again) = self.visit(tap, 1, shutdown).await? {
                    label = again;
                }
            }
            labelled.push((*tap, label));
            if self.replan_now {
                break;
            }
        }
        if self.args.strategy == Strategy::Adaptive {
            self.refine(labelled, shutdown).await?;
        }
        self.taps_left = 0;
        self.tour_left.clear();
        Ok(())
    }

    /// The adaptive strategy, after the tour (which the planner laid out ends first): between
    /// two neighbouring taps of one segment that heard different materials, tap the midpoint,
    /// and keep bisecting the half where the labels still differ until the change is located
    /// within `min_gap_m` (a door flush with a wall gets its edges found with a few taps, not a
    /// dense γ everywhere). The nearest pair is bisected next, so they are driven as one sweep.
    async fn refine(
        &mut self,
        labelled: Vec<(PlannedTap, Material)>,
        shutdown: &CancellationToken,
    ) -> Result<(), MissionError> {
        let mut pairs = changes(&labelled, self.args.min_gap_m);
        let mut at = labelled.last().map(|(tap, _)| tap.approach);
        while !pairs.is_empty() {
            if shutdown.is_cancelled() {
                return Ok(());
            }
            let (a, b) = pairs.swap_remove(nearest_pair(&pairs, at));
            let Some(middle) = midpoint(&a.0, &b.0) else {
                continue;
            };
            at = Some(middle.approach);
            self.publish(
                MissionPhase::Tapping,
                format!(
                    "bisecting {} | {} at ({:.2}, {:.2})",
                    a.1, b.1, middle.tap_point.x_m, middle.tap_point.y_m
                ),
            );
            self.state.counters.taps_bisected += 1;
            let Some(label) = self.visit(&middle, 0, shutdown).await? else {
                continue;
            };
            let gap = a.0.tap_point.distance_to(&b.0.tap_point) / 2.0;
            if gap <= self.args.min_gap_m || label == Material::Empty {
                continue;
            }
            if label != a.1 {
                pairs.push((a, (middle, label)));
            }
            if label != b.1 {
                pairs.push(((middle, label), b));
            }
        }
        Ok(())
    }

    /// Drives to a tap point, closes in, taps; the label it got, or `None` when the point was
    /// given up (or shutdown came).
    async fn visit(
        &mut self,
        tap: &PlannedTap,
        attempt: u32,
        shutdown: &CancellationToken,
    ) -> Result<Option<Material>, MissionError> {
        let stamp_ns = match self.robot.drive(tap.approach, 0.03, shutdown).await? {
            Drive::Arrived { stamp_ns } => stamp_ns,
            Drive::Cancelled => return Ok(None),
            Drive::Failed { state, detail } => {
                self.state.counters.nav_failures += 1;
                tracing::info!(
                    "approach to ({:.2}, {:.2}) {state:?}: {detail}",
                    tap.tap_point.x_m,
                    tap.tap_point.y_m
                );
                let failures = self
                    .state
                    .failed_approaches
                    .iter()
                    .filter(|p| p.distance_to(&tap.tap_point) < SAME_POINT_M)
                    .count()
                    + 1;
                if failures >= PLANS_PER_POINT {
                    self.state.counters.taps_skipped += 1;
                    self.state.skipped.push(tap.tap_point);
                } else {
                    // Plan again on the map as it is now before giving the point up.
                    self.state.failed_approaches.push(tap.tap_point);
                    self.replan_now = true;
                }
                self.save()?;
                return Ok(None);
            }
        };
        self.clock_ns = self.clock_ns.max(stamp_ns);
        self.stopped_at(tap.approach);
        let stamp_ns = self.close_in(stamp_ns, tap.tap_point, shutdown).await?;
        let Some(pose) = self.robot.pose_after(stamp_ns, shutdown).await else {
            return Ok(None);
        };
        self.clock_ns = self.clock_ns.max(pose.stamp_ns);
        let tap_id = tap_id(&self.args.mission_id, tap.tap_point, attempt)
            .map_err(|err| MissionError::GaveUp(format!("bad tap id: {err}")))?;
        let request = TapRequest {
            stamp_ns: pose.stamp_ns,
            context: TapContext {
                tap_id: tap_id.clone(),
                tap_point: tap.tap_point,
                tap_yaw_rad: tap.tap_yaw_rad,
                map_from_base_link: pose.map_from_base_link,
                segment: Some(tap.segment),
                ground_truth: None,
            },
        };
        let Some(_ack) = self.deliver(&request, shutdown).await? else {
            return Ok(None);
        };
        // One small read of this tap's observation, not the whole map: the cost of a tap does
        // not grow with the map.
        let label =
            match fetch_observation(&self.session, &self.keys, &tap_id, Duration::from_secs(5))
                .await
            {
                Ok(observation) => Some(observation.label),
                Err(err) => {
                    tracing::warn!("cannot read back tap {tap_id}: {err}");
                    None
                }
            };
        Ok(Some(label.unwrap_or(Material::Empty)))
    }

    /// At the approach pose: reads the range straight ahead and drives so that the surface lies
    /// in the middle of the solenoid's stroke. Where nothing lies ahead within reach of that
    /// (the map has the surface off from where it is: a wall's end, a small object, the robot's
    /// belief off), it first turns to face the LiDAR return nearest to where the map puts
    /// `tap_point`, within [`FIND_SURFACE_M`], and reads again. Returns the stamp to read the
    /// pose after.
    async fn close_in(
        &mut self,
        mut stamp_ns: u64,
        tap_point: Point2,
        shutdown: &CancellationToken,
    ) -> Result<u64, MissionError> {
        let middle_m = self.args.tip_rest_m + self.args.stroke_m / 2.0;
        for look in 0..2 {
            let Some(scan) = self.robot.scan_after(stamp_ns, shutdown).await else {
                tracing::debug!("no sweep after arriving; tapping from where it stands");
                return Ok(stamp_ns);
            };
            let forward = scan
                .range_ahead(2f32.to_radians())
                .map(|range| range as f64 - middle_m)
                .filter(|forward| (-0.2..=0.5).contains(forward));
            if forward.is_some_and(|forward| forward.abs() < 0.002) {
                return Ok(stamp_ns);
            }
            let Some(pose) = self.robot.pose_after(stamp_ns, shutdown).await else {
                return Ok(stamp_ns);
            };
            let at = pose.map_from_base_link;
            let target = match forward {
                Some(forward) => Pose2D::new(
                    at.x_m + forward * at.yaw_rad.cos(),
                    at.y_m + forward * at.yaw_rad.sin(),
                    at.yaw_rad,
                ),
                None if look == 0 => match facing_the_surface(at, tap_point, &scan) {
                    Some(facing) => facing,
                    None => return Ok(stamp_ns),
                },
                None => return Ok(stamp_ns),
            };
            match self.robot.drive(target, 0.005, shutdown).await? {
                Drive::Arrived { stamp_ns: arrived } => {
                    self.clock_ns = self.clock_ns.max(arrived);
                    stamp_ns = arrived;
                    if forward.is_some() {
                        return Ok(stamp_ns);
                    }
                }
                Drive::Cancelled => return Ok(stamp_ns),
                Drive::Failed { detail, .. } => {
                    tracing::debug!("could not close in ({detail}); tapping from where it stands");
                    return Ok(stamp_ns);
                }
            }
        }
        Ok(stamp_ns)
    }

    /// Asks the tap head for the tap until the mapper has stored it.
    async fn deliver(
        &mut self,
        request: &TapRequest,
        shutdown: &CancellationToken,
    ) -> Result<Option<ObservationAck>, MissionError> {
        let tap_id = &request.context.tap_id;
        self.state.in_flight = Some(request.clone());
        self.save()?;
        self.file.journal(&format!("requested {tap_id}"))?;
        let policy = RetryPolicy {
            attempt_timeout: Duration::from_secs(10),
            ..RetryPolicy::default()
        };
        let ack: ObservationAck = match deliver_until_acked(
            &self.session,
            &self.keys.tap_request(tap_id),
            request,
            policy,
            shutdown,
        )
        .await
        {
            Ok(ack) => ack,
            Err(RuntimeError::Cancelled) => return Ok(None),
            Err(RuntimeError::Refused { reason, .. }) => {
                // The tap can never be made (the tap head or a stage refused it for good).
                tracing::warn!("tap {tap_id} refused: {reason}");
                self.state.in_flight = None;
                self.state.counters.taps_skipped += 1;
                self.state.skipped.push(request.context.tap_point);
                self.save()?;
                self.file.journal(&format!("refused {tap_id}"))?;
                return Ok(None);
            }
            Err(err) => return Err(err.into()),
        };
        self.state.in_flight = None;
        self.save()?;
        self.file
            .journal(&format!("stored {tap_id} {} {}", ack.seq, ack.duplicate))?;
        if !ack.duplicate {
            self.taps_done += 1;
        }
        self.publish(MissionPhase::Tapping, format!("tap {tap_id} stored"));
        Ok(Some(ack))
    }

    /// Drives to a frontier; false on shutdown.
    async fn explore(
        &mut self,
        goal: Pose2D,
        shutdown: &CancellationToken,
    ) -> Result<bool, MissionError> {
        let at = goal.position();
        self.frontier_goal = Some(at);
        self.publish(
            MissionPhase::Exploring,
            format!("frontier ({:.2}, {:.2})", at.x_m, at.y_m),
        );
        let reached_before = self
            .state
            .frontiers_reached
            .iter()
            .filter(|p| p.distance_to(&at) < SAME_FRONTIER_M)
            .count();
        if reached_before >= FRONTIER_VISITS {
            // Reached before and still offered: whatever is unknown there cannot be seen.
            self.blacklist(at)?;
            return Ok(true);
        }
        match self.robot.drive(goal, 0.5, shutdown).await? {
            Drive::Arrived { stamp_ns } => {
                self.clock_ns = self.clock_ns.max(stamp_ns);
                self.state.counters.frontiers_visited += 1;
                self.state.frontiers_reached.push(at);
                self.stopped_at(goal);
                self.save()?;
                Ok(true)
            }
            Drive::Cancelled => Ok(false),
            Drive::Failed { state, detail } => {
                tracing::info!(
                    "frontier ({:.2}, {:.2}) {state:?}: {detail}",
                    at.x_m,
                    at.y_m
                );
                self.state.counters.nav_failures += 1;
                self.blacklist(at)?;
                Ok(true)
            }
        }
    }

    /// Remembers where the robot arrived, to back off to (see [`Self::retreat`]).
    fn stopped_at(&mut self, at: Pose2D) {
        self.state.stops.push(at);
        let extra = self.state.stops.len().saturating_sub(STOPS_KEPT);
        self.state.stops.drain(..extra);
    }

    /// With nothing in reach while frontiers are left: drives back to the latest stop
    /// [`RETREAT_MIN_M`] to [`RETREAT_MAX_M`] away not backed off to already, and says true (plan
    /// again from there); false when there is none, or after [`MAX_RETREATS`] since a plan last
    /// had a frontier in reach; `None` on shutdown.
    ///
    /// Why: the map can close the way the robot came in (a wall's face blurred across a narrow
    /// gap by a scan from a tight spot, where the planner keeps a margin) while the navigation,
    /// which came through it, still drives it.
    async fn retreat(
        &mut self,
        frontiers_left: usize,
        shutdown: &CancellationToken,
    ) -> Result<Option<bool>, MissionError> {
        if self.state.retreats.len() >= MAX_RETREATS {
            return Ok(Some(false));
        }
        let Some(here) = self.robot.pose(shutdown).await else {
            return Ok(None);
        };
        let here = here.map_from_base_link.position();
        let Some(back_to) = retreat_target(&self.state.stops, &self.state.retreats, here) else {
            return Ok(Some(false));
        };
        self.state.retreats.push(back_to.position());
        self.save()?;
        let detail = format!(
            "nothing in reach from ({:.2}, {:.2}) with {} frontier(s) left: backing off to \
             ({:.2}, {:.2}), where it stood before (retreat {} of at most {MAX_RETREATS})",
            here.x_m,
            here.y_m,
            frontiers_left,
            back_to.x_m,
            back_to.y_m,
            self.state.retreats.len()
        );
        tracing::info!("{detail}");
        // Not a frontier: the page should not show the last one as where the robot is going.
        self.frontier_goal = None;
        self.publish(MissionPhase::Exploring, detail);
        match self.robot.drive(back_to, 0.3, shutdown).await? {
            Drive::Arrived { stamp_ns } => self.clock_ns = self.clock_ns.max(stamp_ns),
            Drive::Cancelled => return Ok(None),
            Drive::Failed { state, detail } => {
                self.state.counters.nav_failures += 1;
                tracing::info!(
                    "backing off to ({:.2}, {:.2}) {state:?}: {detail}",
                    back_to.x_m,
                    back_to.y_m
                );
                self.save()?;
            }
        }
        Ok(Some(true))
    }

    fn blacklist(&mut self, at: Point2) -> Result<(), MissionError> {
        self.state.blacklist.push(at);
        self.state.counters.frontiers_blacklisted += 1;
        self.save()
    }
}

/// Where a robot at `here` with nothing in reach backs off to: the latest of its `stops`
/// (oldest first) [`RETREAT_MIN_M`] to [`RETREAT_MAX_M`] away and not near a place it backed off
/// to already (`tried`).
fn retreat_target(stops: &[Pose2D], tried: &[Point2], here: Point2) -> Option<Pose2D> {
    stops.iter().rev().copied().find(|stop| {
        let at = stop.position();
        (RETREAT_MIN_M..=RETREAT_MAX_M).contains(&at.distance_to(&here))
            && !tried.iter().any(|t| t.distance_to(&at) < RETREAT_MIN_M)
    })
}

/// Two neighbouring taps of one segment that heard different materials.
type ChangePair = ((PlannedTap, Material), (PlannedTap, Material));

/// Neighbouring taps of one segment (in order along it) whose labels differ, farther apart than
/// `min_gap_m`. Empty taps say nothing about the material and are left out.
fn changes(labelled: &[(PlannedTap, Material)], min_gap_m: f64) -> Vec<ChangePair> {
    let mut by_segment: std::collections::BTreeMap<u64, Vec<(PlannedTap, Material)>> =
        Default::default();
    for (tap, label) in labelled {
        if *label != Material::Empty {
            by_segment
                .entry(tap.segment.segment_id)
                .or_default()
                .push((*tap, *label));
        }
    }
    let mut pairs = Vec::new();
    for taps in by_segment.values_mut() {
        let start = taps[0].0.segment.start;
        taps.sort_by(|a, b| {
            start
                .distance_to(&a.0.tap_point)
                .total_cmp(&start.distance_to(&b.0.tap_point))
        });
        for pair in taps.windows(2) {
            if pair[0].1 != pair[1].1
                && pair[0].0.tap_point.distance_to(&pair[1].0.tap_point) > min_gap_m
            {
                pairs.push((pair[0], pair[1]));
            }
        }
    }
    pairs
}

/// Which of `pairs` to bisect next: the one whose middle is nearest to `at` (where the robot
/// stands), so the bisections are driven as one sweep, not in the order they were found.
fn nearest_pair(pairs: &[ChangePair], at: Option<Pose2D>) -> usize {
    let Some(at) = at else {
        return 0;
    };
    let away = |(a, b): &ChangePair| {
        let x = (a.0.approach.x_m + b.0.approach.x_m) / 2.0 - at.x_m;
        let y = (a.0.approach.y_m + b.0.approach.y_m) / 2.0 - at.y_m;
        x.hypot(y)
    };
    (0..pairs.len())
        .min_by(|i, j| away(&pairs[*i]).total_cmp(&away(&pairs[*j])))
        .unwrap_or(0)
}

/// The tap halfway between two taps of one straight stretch: the point, the approach pose and
/// the heading interpolated. `None` when they face different ways (not one flat surface).
fn midpoint(a: &PlannedTap, b: &PlannedTap) -> Option<PlannedTap> {
    let turn = wrap_angle_rad(b.tap_yaw_rad - a.tap_yaw_rad);
    if turn.abs() > 0.2 {
        return None;
    }
    let mid = |p: f64, q: f64| (p + q) / 2.0;
    let yaw = a.tap_yaw_rad + turn / 2.0;
    Some(PlannedTap {
        tap_point: Point2::new(
            mid(a.tap_point.x_m, b.tap_point.x_m),
            mid(a.tap_point.y_m, b.tap_point.y_m),
        ),
        tap_yaw_rad: yaw,
        approach: Pose2D::new(
            mid(a.approach.x_m, b.approach.x_m),
            mid(a.approach.y_m, b.approach.y_m),
            yaw,
        ),
        segment: a.segment,
    })
}

/// A tap's id: the mission, the point in centimetres, and the attempt (`-r1` for a retry).
/// The same point gets the same id, so a replanned point already tapped is stored once.
pub fn tap_id(
    mission_id: &str,
    point: Point2,
    attempt: u32,
) -> Result<TapId, tapmap_schemas::InvalidMessage> {
    let x = (point.x_m * 100.0).round() as i64;
    let y = (point.y_m * 100.0).round() as i64;
    let id = if attempt == 0 {
        format!("{mission_id}-{x}_{y}")
    } else {
        format!("{mission_id}-{x}_{y}-r{attempt}")
    };
    TapId::new(id)
}

/// Where a robot at `at` that sees nothing straight ahead should face to tap `tap_point`: the
/// LiDAR return in `scan` nearest to where the map puts the point, if one ends within
/// [`FIND_SURFACE_M`] of it and lies within [`FIND_SURFACE_TURN_RAD`] of straight ahead.
fn facing_the_surface(at: Pose2D, tap_point: Point2, scan: &LaserScan) -> Option<Pose2D> {
    let (dx, dy) = (tap_point.x_m - at.x_m, tap_point.y_m - at.y_m);
    let (cos, sin) = (at.yaw_rad.cos(), at.yaw_rad.sin());
    let expected = ((dx * cos + dy * sin) as f32, (dy * cos - dx * sin) as f32);
    let (bearing, _) = scan
        .return_nearest(expected, FIND_SURFACE_M as f32)
        .filter(|(bearing, _)| bearing.abs() <= FIND_SURFACE_TURN_RAD as f32)?;
    Some(Pose2D::new(
        at.x_m,
        at.y_m,
        wrap_angle_rad(at.yaw_rad + f64::from(bearing)),
    ))
}

/// Whether the drive from `from`'s approach pose to `to`'s is a leg over
/// [`REPLAN_BEFORE_LEG_M`] (straight line).
fn long_leg(from: &PlannedTap, to: &PlannedTap) -> bool {
    from.approach
        .position()
        .distance_to(&to.approach.position())
        > REPLAN_BEFORE_LEG_M
}

/// Whether `now` shows at least a tap's worth (γ) of boundary within [`NEW_BOUNDARY_MARGIN_M`]
/// of the approach poses `visited` that `planned_on` (the tour's map) did not. Without both
/// maps, or with no map newer than the tour's, it is taken as yes: planning again is the safe
/// side.
fn worth_replanning(
    planned_on: Option<&OccupancyGrid>,
    now: Option<&OccupancyGrid>,
    visited: &[PlannedTap],
    gamma_m: f64,
) -> bool {
    let (Some(before), Some(now)) = (planned_on, now) else {
        return true;
    };
    let Some(window) = Window::around(
        visited.iter().map(|tap| tap.approach.position()),
        NEW_BOUNDARY_MARGIN_M,
    ) else {
        return true;
    };
    if now.stamp_ns <= before.stamp_ns {
        return true;
    }
    let new_cells = new_boundary_cells(before, now, Thresholds::default(), window);
    let enough = (gamma_m / now.resolution_m.max(1e-3) as f64).ceil() as usize;
    tracing::debug!(
        "{new_cells} new boundary cells near the {} stops of this tour (replanning from {enough})",
        visited.len()
    );
    new_cells >= enough
}

#[cfg(test)]
mod tests {
    use super::*;

    fn planned(x: f64, segment_id: u64) -> PlannedTap {
        PlannedTap {
            tap_point: Point2::new(x, 4.0),
            tap_yaw_rad: std::f64::consts::FRAC_PI_2,
            approach: Pose2D::new(x, 3.65, std::f64::consts::FRAC_PI_2),
            segment: tapmap_schemas::SegmentRef {
                segment_id,
                start: Point2::new(0.0, 4.0),
                end: Point2::new(10.0, 4.0),
            },
        }
    }

    #[test]
    fn label_changes_along_a_segment_are_found_and_halved() {
        // Wall, wall, wood (a door), wall along one segment; an empty tap says nothing.
        let labelled = vec![
            (planned(3.0, 1), Material::Wood),
            (planned(1.0, 1), Material::Wall),
            (planned(2.0, 1), Material::Wall),
            (planned(4.0, 1), Material::Wall),
            (planned(5.0, 1), Material::Empty),
            (planned(6.0, 2), Material::Metal),
        ];
        let pairs = changes(&labelled, 0.25);
        let spans: Vec<(f64, f64)> = pairs
            .iter()
            .map(|(a, b)| (a.0.tap_point.x_m, b.0.tap_point.x_m))
            .collect();
        assert_eq!(spans, vec![(2.0, 3.0), (3.0, 4.0)]);
        assert!(changes(&labelled, 1.5).is_empty(), "closer than the gap");
        let middle = midpoint(&pairs[0].0 .0, &pairs[0].1 .0).unwrap();
        assert_eq!(middle.tap_point, Point2::new(2.5, 4.0));
        assert_eq!(middle.approach.position(), Point2::new(2.5, 3.65));
        // Taps that face different ways are not one surface.
        let mut turned = planned(2.0, 1);
        turned.tap_yaw_rad = 0.0;
        assert!(midpoint(&planned(1.0, 1), &turned).is_none());
    }

    #[test]
    fn a_robot_that_sees_nothing_ahead_turns_to_the_return_nearest_the_tap_point() {
        // The robot at (1, 1) faces +y; the map puts the tap point 0.35 m ahead, at (1, 1.35).
        // The LiDAR (one beam a degree) sees a post 10 cm to the right of it, and a wall far
        // to the left.
        let at = Pose2D::new(1.0, 1.0, std::f64::consts::FRAC_PI_2);
        let beam = |bearing_deg: f32, range: f32| (bearing_deg.round() as i32 + 180, range);
        let mut ranges = vec![f32::INFINITY; 360];
        let post = (-0.1f32).atan2(0.35).to_degrees();
        let (i, r) = beam(post, 0.1f32.hypot(0.35));
        ranges[i as usize] = r;
        let (i, r) = beam(60.0, 0.5);
        ranges[i as usize] = r;
        let scan = LaserScan {
            stamp_ns: 0,
            angle_min_rad: -std::f32::consts::PI,
            angle_increment_rad: 1f32.to_radians(),
            range_min_m: 0.05,
            range_max_m: 8.0,
            ranges_m: ranges,
        };
        let facing = facing_the_surface(at, Point2::new(1.0, 1.35), &scan).unwrap();
        assert_eq!(facing.position(), at.position(), "it turns where it stands");
        let expected = std::f64::consts::FRAC_PI_2 + f64::from(post.round()).to_radians();
        assert!((facing.yaw_rad - expected).abs() < 1e-6, "{facing:?}");
        // Nothing within reach of where the map has it (or far off to the side): no turn.
        assert_eq!(facing_the_surface(at, Point2::new(1.6, 1.0), &scan), None);
        let mut far = scan.clone();
        far.ranges_m = vec![f32::INFINITY; 360];
        let (i, r) = beam(60.0, 0.4);
        far.ranges_m[i as usize] = r;
        assert_eq!(
            facing_the_surface(at, Point2::new(1.0 - 0.3, 1.0 + 0.25), &far),
            None,
            "60 degrees off is too far to turn"
        );
    }

    #[test]
    fn a_robot_backs_off_to_its_latest_stop_a_few_metres_away_once() {
        let stops: Vec<Pose2D> = [(0.0, 0.0), (2.0, 0.0), (9.0, 0.0), (10.5, 0.0), (11.0, 0.0)]
            .iter()
            .map(|(x, y)| Pose2D::new(*x, *y, 0.0))
            .collect();
        let here = Point2::new(11.0, 0.0);
        // Not where it stands, nor 0.5 m off, nor across the building: 9 m along.
        let first = retreat_target(&stops, &[], here).expect("a stop to back off to");
        assert_eq!(first.position(), Point2::new(9.0, 0.0));
        // Backed off there once, it is not tried again, and nothing else is in range.
        assert_eq!(retreat_target(&stops, &[first.position()], here), None);
        // From 3.5 m along, the latest in range is the one at 2 m.
        let from = Point2::new(3.5, 0.0);
        assert_eq!(
            retreat_target(&stops, &[], from).map(|s| s.position()),
            Some(Point2::new(2.0, 0.0))
        );
        assert_eq!(retreat_target(&[], &[], here), None);
    }

    /// A 20 m × 8 m floor at 0.05 m, stamped `stamp_ns`: free inside, a wall along y = 4 m
    /// from x = 0 to `wall_to_m`, unknown above it.
    fn floor(stamp_ns: u64, wall_to_m: f64) -> OccupancyGrid {
        let (width, height) = (400u32, 160u32);
        let mut cells = vec![0i8; (width * height) as usize];
        for y in 80..height {
            for x in 0..width {
                let wall = y == 80 && (x as f64 + 0.5) * 0.05 <= wall_to_m;
                cells[(y * width + x) as usize] = if wall { 100 } else { -1 };
            }
        }
        OccupancyGrid::new(stamp_ns, 0.05, width, height, Pose2D::default(), cells).unwrap()
    }

    #[test]
    fn a_tour_is_planned_again_only_for_new_boundary_near_where_it_tapped() {
        let planned_on = floor(1, 5.0);
        let visited = [planned(2.0, 1), planned(4.0, 1)];
        let worth =
            |now: &OccupancyGrid| worth_replanning(Some(&planned_on), Some(now), &visited, 1.0);
        // Nothing seen since, or only noise: the tour goes on.
        assert!(!worth(&floor(2, 5.0)));
        assert!(!worth(&floor(2, 5.5)), "0.5 m of wall is less than γ");
        // 2 m more of the wall, near the stops (within 4 m of x = 4 m): planned again.
        assert!(worth(&floor(2, 7.0)));
        // Wall seen only far from the stops does not count: 9–11 m is over 4 m from x = 4 m.
        let mut far = floor(2, 5.0);
        for x in 180..220u32 {
            far.set_cell(x, 80, 100);
        }
        assert!(!worth(&far));
        // Without the tour's map, without a newer one, or with no stop yet: planned again.
        assert!(worth_replanning(None, Some(&floor(2, 5.0)), &visited, 1.0));
        assert!(worth_replanning(Some(&planned_on), None, &visited, 1.0));
        assert!(worth_replanning(
            Some(&planned_on),
            Some(&floor(1, 5.0)),
            &visited,
            1.0
        ));
        assert!(worth_replanning(
            Some(&planned_on),
            Some(&floor(2, 5.0)),
            &[],
            1.0
        ));
    }

    #[test]
    fn tap_ids_name_the_point_and_the_attempt() {
        assert_eq!(
            tap_id("m1", Point2::new(1.234, -0.5), 0).unwrap().as_str(),
            "m1-123_-50"
        );
        assert_eq!(
            tap_id("m1", Point2::new(1.234, -0.5), 1).unwrap().as_str(),
            "m1-123_-50-r1"
        );
    }
}
