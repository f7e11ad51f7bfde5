//! The simulated robot: its true pose in the world, what its SLAM believes, the map it builds,
//! driving to goals, and what the solenoid meets. Time is simulated: driving, turning and
//! tapping advance the clock by what they would take on the robot.

use std::collections::HashMap;

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};
use tapmap_schemas::{
    wrap_angle_rad, ContactHit, LaserScan, NavGoal, NavState, OccupancyGrid, Point2, Pose2D,
    RobotPose, SimState, TapContact, TapId,
};

use crate::{
    lidar::{self, LidarParams},
    nav::{NavMap, PathParams},
    slam::OccupancyMapper,
    world::{Cell, World},
};

/// The robot's body and how it moves and taps. The defaults are the paper's robot, a Clearpath
/// Jackal, as its stock ROS navigation drives it (`jackal_navigation`'s local planner:
/// `max_vel_x` 0.5 m/s, `max_vel_theta` 2.0 rad/s), with the paper's solenoid.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RobotParams {
    pub radius_m: f64,
    /// Driving speed.
    pub speed_mps: f64,
    /// Turning speed (the sim's robot turns in place).
    pub turn_rate_radps: f64,
    /// Distance from base_link to the solenoid's tip at rest, along x.
    pub tip_rest_m: f64,
    /// How far the tip travels when it fires (the paper's solenoid: about 15 mm).
    pub stroke_m: f64,
    /// Simulated time one tap takes (fire, record 1.02 s, settle).
    pub tap_duration_s: f64,
}

impl Default for RobotParams {
    fn default() -> Self {
        Self {
            radius_m: 0.2,
            speed_mps: 0.5,
            turn_rate_radps: 2.0,
            tip_rest_m: 0.25,
            stroke_m: 0.015,
            tap_duration_s: 1.5,
        }
    }
}

/// How wrong the robot's senses are.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct NoiseParams {
    /// Standard deviation of the localisation error in x and in y, redrawn after each
    /// longer drive (metres).
    pub pose_m: f64,
    /// Standard deviation of the heading error (radians).
    pub yaw_rad: f64,
    /// Standard deviation of each LiDAR range (metres).
    pub lidar_m: f64,
}

impl NoiseParams {
    /// The default noise times `scale` (0: a perfect robot).
    pub fn scaled(scale: f64) -> Self {
        Self {
            pose_m: 0.01 * scale,
            yaw_rad: 0.5f64.to_radians() * scale,
            lidar_m: 0.004 * scale,
        }
    }
}

/// One thing that happened on the way to a goal, for the service to publish in order.
#[derive(Debug, Clone)]
pub enum SimEvent {
    Pose(RobotPose),
    Scan(LaserScan),
    Grid(OccupancyGrid),
}

/// How a goal ended.
#[derive(Debug, Clone, PartialEq)]
pub struct NavOutcome {
    pub state: NavState,
    pub detail: String,
}

/// Time between two LiDAR sweeps (a 10 Hz LiDAR), seconds.
const SWEEP_PERIOD_S: f64 = 0.1;
/// Drives this far between scans.
const SCAN_EVERY_M: f64 = 0.25;
const SCAN_EVERY_RAD: f64 = 0.6;
/// Motion is simulated in steps of at most this.
const STEP_M: f64 = 0.05;
const STEP_RAD: f64 = 0.2;
/// How far the robot backs off after a bump.
const BACK_OFF_M: f64 = 0.15;
/// A drive longer than this ends with a fresh localisation error.
const RELOCALISE_AFTER_M: f64 = 0.5;
/// Drive this far on one plan before planning again on the grown map.
pub const REPLAN_EVERY_M: f64 = 0.5;
/// A goal is given up after this many bumps (each marked on the navigation's map for the rest
/// of the goal, and the way planned again round it, as a real base's recovery does).
const BUMPS_PER_GOAL: usize = 3;
/// A goal is given up once the drive to it has gone this many times its first path's length ...
const DETOUR_FACTOR: f64 = 3.0;
/// ... plus this, metres.
const DETOUR_ALLOWANCE_M: f64 = 10.0;

/// Length of the path from `from` through `waypoints`, metres.
fn path_length_m(from: Point2, waypoints: &[Point2]) -> f64 {
    let mut at = from;
    let mut length_m = 0.0;
    for waypoint in waypoints {
        length_m += at.distance_to(waypoint);
        at = *waypoint;
    }
    length_m
}

/// The robot's bumper stopped a drive.
struct Bump {
    /// Where it stopped (the step it did not take), map frame.
    at: Point2,
    /// What it touched: the obstacle's nearest point, seen from the robot (map frame);
    /// `None` off the world.
    contact: Option<Point2>,
}

impl Bump {
    fn reason(&self) -> String {
        format!(
            "stopped before an obstacle at ({:.2}, {:.2})",
            self.at.x_m, self.at.y_m
        )
    }
}

pub mod snapshot;
pub mod store;

pub struct Simulation {
    pub world: World,
    pub robot: RobotParams,
    pub noise: NoiseParams,
    pub lidar: LidarParams,
    pub path: PathParams,
    mapper: OccupancyMapper,
    /// The navigation's view of `mapper`'s map, brought up to date where it changed.
    nav: NavMap,
    /// Where the SLAM believes the robot is; the controller drives this exactly to goals.
    estimate: Pose2D,
    /// true = estimate + error (x, y, yaw), in the map frame.
    error: Pose2D,
    clock_ns: u64,
    distance_m: f64,
    rotation_rad: f64,
    goals: u64,
    contacts: HashMap<TapId, TapContact>,
    world_clearance_m: Vec<f64>,
    /// [`snapshot::world_fingerprint`] of `world`, checked when a snapshot is resumed.
    world_fingerprint: u64,
    rng: ChaCha8Rng,
    since_scan_m: f64,
    since_scan_rad: f64,
    /// What changed since the last save, once a store records it.
    unsaved: Option<store::Unsaved>,
}

impl Simulation {
    pub fn new(world: World, robot: RobotParams, noise: NoiseParams, seed: u64) -> Self {
        let mut sim = Self::without_first_look(world, robot, noise, seed);
        // The robot's first look around (a 360° LiDAR sees the whole circle at once).
        let _ = sim.sense();
        sim
    }

    fn without_first_look(world: World, robot: RobotParams, noise: NoiseParams, seed: u64) -> Self {
        let lidar = LidarParams {
            noise_m: noise.lidar_m,
            ..LidarParams::default()
        };
        let mapper =
            OccupancyMapper::new(world.resolution_m, world.origin, world.width, world.height);
        // At the published grid's resolution (f32), as the planner sees the map.
        let nav = NavMap::from_cells(
            mapper.width,
            mapper.height,
            mapper.resolution_m as f32 as f64,
            mapper.origin,
            mapper.trinary_cells(),
        );
        let world_clearance_m = world.clearance_m();
        let world_fingerprint = snapshot::world_fingerprint(&world);
        Self {
            estimate: world.start,
            error: Pose2D::default(),
            world,
            robot,
            noise,
            lidar,
            path: PathParams {
                radius_m: robot.radius_m,
                ..PathParams::default()
            },
            mapper,
            nav,
            clock_ns: 0,
            distance_m: 0.0,
            rotation_rad: 0.0,
            goals: 0,
            contacts: HashMap::new(),
            world_clearance_m,
            world_fingerprint,
            rng: ChaCha8Rng::seed_from_u64(seed),
            since_scan_m: 0.0,
            since_scan_rad: 0.0,
            unsaved: None,
        }
    }

    /// From now on, keeps what changes for [`store::SimStore`] to journal.
    fn start_recording(&mut self) {
        self.unsaved = Some(store::Unsaved::default());
    }

    /// What changed since the last call (`None`: nothing was recorded).
    fn take_unsaved(&mut self) -> Option<store::Unsaved> {
        self.unsaved.as_mut().map(std::mem::take)
    }

    pub fn clock_ns(&self) -> u64 {
        self.clock_ns
    }

    pub fn estimate(&self) -> RobotPose {
        RobotPose {
            stamp_ns: self.clock_ns,
            map_from_base_link: self.estimate,
        }
    }

    pub fn true_pose(&self) -> Pose2D {
        Pose2D::new(
            self.estimate.x_m + self.error.x_m,
            self.estimate.y_m + self.error.y_m,
            wrap_angle_rad(self.estimate.yaw_rad + self.error.yaw_rad),
        )
    }

    pub fn grid(&self) -> OccupancyGrid {
        self.mapper.to_grid(self.clock_ns)
    }

    pub fn state(&self) -> SimState {
        SimState {
            sim_time_ns: self.clock_ns,
            distance_m: self.distance_m,
            rotation_rad: self.rotation_rad,
            goals: self.goals,
            taps: self.contacts.len() as u64,
            true_map_from_base_link: self.true_pose(),
        }
    }

    /// Takes a scan from the true pose and maps it at the estimate.
    fn sense(&mut self) -> LaserScan {
        let scan = lidar::scan(
            &self.world,
            self.true_pose(),
            self.lidar,
            self.clock_ns,
            &mut self.rng,
        );
        self.mapper.insert(&scan, self.estimate);
        if let Some(unsaved) = &mut self.unsaved {
            unsaved.scans.push(snapshot::JournalScan {
                scan: scan.clone(),
                at: self.estimate,
            });
        }
        self.since_scan_m = 0.0;
        self.since_scan_rad = 0.0;
        scan
    }

    fn advance(&mut self, seconds: f64) {
        self.clock_ns += (seconds.max(0.0) * 1e9) as u64;
    }

    /// The true clearance (m) of the robot's centre at estimated pose `at`; `None` off the world.
    fn true_clearance_m(&self, at: Pose2D) -> Option<f64> {
        let truth = Point2::new(at.x_m + self.error.x_m, at.y_m + self.error.y_m);
        let (x, y) = self.world.cell_coords(truth);
        if x < 0 || y < 0 || x >= self.world.width as i64 || y >= self.world.height as i64 {
            return None;
        }
        Some(self.world_clearance_m[(y * self.world.width as i64 + x) as usize])
    }

    /// The obstacle nearest to the robot's real position at estimated pose `at`, within
    /// `within_m`, as the robot sees it (map frame: where its bumper felt it).
    fn contact_near(&self, at: Pose2D, within_m: f64) -> Option<Point2> {
        let truth = Point2::new(at.x_m + self.error.x_m, at.y_m + self.error.y_m);
        let (cx, cy) = self.world.cell_coords(truth);
        let r = (within_m / self.world.resolution_m).ceil() as i64 + 1;
        let res = self.world.resolution_m;
        let mut nearest: Option<(f64, Point2)> = None;
        for y in cy - r..=cy + r {
            for x in cx - r..=cx + r {
                if !self.world.cell(x, y).is_some_and(Cell::is_solid) {
                    continue;
                }
                let centre = Point2::new(
                    self.world.origin.x_m + (x as f64 + 0.5) * res,
                    self.world.origin.y_m + (y as f64 + 0.5) * res,
                );
                let d = centre.distance_to(&truth);
                if nearest.is_none_or(|(best, _)| d < best) {
                    nearest = Some((d, centre));
                }
            }
        }
        nearest.map(|(_, p)| Point2::new(p.x_m - self.error.x_m, p.y_m - self.error.y_m))
    }

    /// True when the robot's real body would overlap an obstacle at estimated pose `at` (its
    /// bumper, or the LiDAR's last look, stops it first). A step that takes it no closer to
    /// the obstacle than it is now is never stopped: a robot that ended up too close (its
    /// belief was off) can back away or slide along, as a real one's recovery does.
    fn would_collide(&self, at: Pose2D) -> bool {
        let Some(clearance) = self.true_clearance_m(at) else {
            return true;
        };
        let limit = self.robot.radius_m * 0.5;
        clearance < limit
            && self
                .true_clearance_m(self.estimate)
                .is_none_or(|now| clearance < now)
    }

    /// One motion step; `events` gets a pose and, every so often, a scan.
    fn step(&mut self, to: Pose2D, events: &mut Vec<SimEvent>) {
        let moved = self.estimate.position().distance_to(&to.position());
        let turned = wrap_angle_rad(to.yaw_rad - self.estimate.yaw_rad).abs();
        self.estimate = to;
        self.distance_m += moved;
        self.rotation_rad += turned;
        self.since_scan_m += moved;
        self.since_scan_rad += turned;
        self.advance(moved / self.robot.speed_mps + turned / self.robot.turn_rate_radps);
        if self.since_scan_m >= SCAN_EVERY_M || self.since_scan_rad >= SCAN_EVERY_RAD {
            let scan = self.sense();
            events.push(SimEvent::Scan(scan));
        }
        events.push(SimEvent::Pose(self.estimate()));
    }

    fn turn_to(&mut self, yaw: f64, events: &mut Vec<SimEvent>) {
        loop {
            let left = wrap_angle_rad(yaw - self.estimate.yaw_rad);
            if left.abs() < 1e-9 {
                return;
            }
            let step = left.clamp(-STEP_RAD, STEP_RAD);
            let next = Pose2D::new(
                self.estimate.x_m,
                self.estimate.y_m,
                wrap_angle_rad(self.estimate.yaw_rad + step),
            );
            self.step(next, events);
        }
    }

    fn drive_to(&mut self, to: Point2, events: &mut Vec<SimEvent>) -> Result<(), Bump> {
        let from = self.estimate.position();
        let length = from.distance_to(&to);
        if length < 1e-6 {
            return Ok(());
        }
        let heading = (to.y_m - from.y_m).atan2(to.x_m - from.x_m);
        // Close moves nearly ahead or behind (docking at a wall, backing off) are driven
        // straight, as a local controller would; others turn to face the way first.
        let off = wrap_angle_rad(heading - self.estimate.yaw_rad).abs();
        let straight = length < 0.3 && !(0.3..=std::f64::consts::PI - 0.3).contains(&off);
        if !straight {
            self.turn_to(heading, events);
        }
        let steps = (length / STEP_M).ceil().max(1.0) as usize;
        for k in 1..=steps {
            let f = k as f64 / steps as f64;
            let next = Pose2D::new(
                from.x_m + (to.x_m - from.x_m) * f,
                from.y_m + (to.y_m - from.y_m) * f,
                self.estimate.yaw_rad,
            );
            if self.would_collide(next) {
                let contact = self.contact_near(next, self.robot.radius_m);
                self.back_off(from, to, events);
                return Err(Bump {
                    at: next.position(),
                    contact,
                });
            }
            self.step(next, events);
        }
        Ok(())
    }

    /// After a bump on the way from `from` to `to`: backs off the way it came by up to
    /// [`BACK_OFF_M`] (as far as it can without a bump), as a real base's recovery does, so the
    /// next goal does not start pressed against the obstacle.
    fn back_off(&mut self, from: Point2, to: Point2, events: &mut Vec<SimEvent>) {
        let length = from.distance_to(&to);
        if length < 1e-9 {
            return;
        }
        let (ux, uy) = ((from.x_m - to.x_m) / length, (from.y_m - to.y_m) / length);
        let steps = (BACK_OFF_M / STEP_M).round() as usize;
        for _ in 0..steps {
            let next = Pose2D::new(
                self.estimate.x_m + ux * STEP_M,
                self.estimate.y_m + uy * STEP_M,
                self.estimate.yaw_rad,
            );
            if self.would_collide(next) {
                return;
            }
            self.step(next, events);
        }
    }

    /// Drives to `goal` on the map built so far, replanning every [`REPLAN_EVERY_M`] as the map
    /// grows. After each leg, `between(events, sim)` may take the events so far (to publish
    /// them, pace the clock, save the robot); it returns true to cancel.
    pub fn navigate(
        &mut self,
        goal: &NavGoal,
        events: &mut Vec<SimEvent>,
        mut between: impl FnMut(&mut Vec<SimEvent>, &mut Simulation) -> bool,
    ) -> NavOutcome {
        self.goals += 1;
        let start_distance = self.distance_m;
        let mut outcome = NavOutcome {
            state: NavState::Succeeded,
            detail: String::new(),
        };
        // Enough legs to cross any world several times over.
        let max_legs =
            20 + (4.0 * (self.world.width_m() + self.world.height_m()) / REPLAN_EVERY_M) as usize;
        let mut arrived = false;
        // A bump's mark lives as long as its goal: by the next, the robot's belief has moved (a
        // mark kept for good would stand in a doorway, off from what it marked, where the
        // planner cannot see it).
        if !self.nav.bumps().is_empty() {
            self.nav.clear_bumps(self.mapper.trinary_cells());
        }
        let mut bumps = 0;
        // What the first plan's path asked of the drive, and how much more it may take (a
        // base's planner patience): a map that keeps changing under the plan can send the robot
        // back and forth for long without getting closer.
        let mut first_path_m: Option<f64> = None;
        for _ in 0..max_legs {
            if let Some(changed) = self.mapper.take_changed() {
                self.nav.update(self.mapper.trinary_cells(), changed);
            }
            let waypoints = match self.nav.plan(
                self.estimate.position(),
                goal.target.position(),
                goal.position_tolerance_m as f64,
                &self.path,
            ) {
                Ok(waypoints) => waypoints,
                Err(reason) => {
                    outcome = NavOutcome {
                        state: NavState::Aborted,
                        detail: reason,
                    };
                    break;
                }
            };
            let path_m = path_length_m(self.estimate.position(), &waypoints);
            let first_m = *first_path_m.get_or_insert(path_m);
            let driven_m = self.distance_m - start_distance;
            if driven_m > DETOUR_FACTOR * first_m + DETOUR_ALLOWANCE_M {
                outcome = NavOutcome {
                    state: NavState::Aborted,
                    detail: format!(
                        "no progress: drove {driven_m:.1} m towards a goal whose first path was \
                         {first_m:.1} m, and {path_m:.1} m are still left"
                    ),
                };
                break;
            }
            match self.drive_along(&waypoints, REPLAN_EVERY_M, events) {
                Ok(done) => arrived = done,
                Err(bump) => {
                    // The map did not show it (the robot's belief is off, or the map is):
                    // marked where the robot felt it, the next plan goes round it.
                    if let Some(contact) = bump.contact {
                        self.nav.mark_bump(self.mapper.trinary_cells(), contact);
                    }
                    bumps += 1;
                    if bumps >= BUMPS_PER_GOAL {
                        outcome = NavOutcome {
                            state: NavState::Aborted,
                            detail: bump.reason(),
                        };
                        break;
                    }
                }
            }
            if between(events, self) {
                outcome = NavOutcome {
                    state: NavState::Preempted,
                    detail: "cancelled".into(),
                };
                break;
            }
            if arrived {
                break;
            }
        }
        if outcome.state == NavState::Succeeded && !arrived {
            outcome = NavOutcome {
                state: NavState::Aborted,
                detail: format!("still not there after {max_legs} replans"),
            };
        }
        if outcome.state == NavState::Succeeded {
            self.turn_to(goal.target.yaw_rad, events);
        }
        if self.distance_m - start_distance > RELOCALISE_AFTER_M {
            self.relocalise();
        }
        // A last look from where it stopped, and the map with it, one LiDAR sweep later: every
        // pose the goal published before (the one it arrived with, before the relocalisation
        // moved the belief) is stamped earlier, so whoever asks for the pose at or after the
        // goal's final stamp gets this one, however the messages were timed.
        self.advance(SWEEP_PERIOD_S);
        let scan = self.sense();
        events.push(SimEvent::Scan(scan));
        events.push(SimEvent::Pose(self.estimate()));
        events.push(SimEvent::Grid(self.grid()));
        outcome
    }

    /// Drives along `waypoints` for at most `budget_m`; true when the last one was reached.
    fn drive_along(
        &mut self,
        waypoints: &[Point2],
        budget_m: f64,
        events: &mut Vec<SimEvent>,
    ) -> Result<bool, Bump> {
        let mut left = budget_m;
        for (i, waypoint) in waypoints.iter().enumerate() {
            let from = self.estimate.position();
            let length = from.distance_to(waypoint);
            if length > left && i + 1 < waypoints.len() || length > left + 0.3 {
                // Stop part-way (a leg shorter than 0.3 m beyond the budget is finished).
                let f = left / length;
                let stop = Point2::new(
                    from.x_m + (waypoint.x_m - from.x_m) * f,
                    from.y_m + (waypoint.y_m - from.y_m) * f,
                );
                self.drive_to(stop, events)?;
                return Ok(false);
            }
            self.drive_to(*waypoint, events)?;
            left -= length;
        }
        Ok(true)
    }

    /// A fresh localisation error: the robot is not quite where SLAM says.
    fn relocalise(&mut self) {
        let truth = self.true_pose();
        let draw = |sigma: f64, rng: &mut ChaCha8Rng| {
            Normal::new(0.0, sigma.max(0.0))
                .map(|n| n.sample(rng))
                .unwrap_or(0.0)
        };
        self.error = Pose2D::new(
            draw(self.noise.pose_m, &mut self.rng),
            draw(self.noise.pose_m, &mut self.rng),
            draw(self.noise.yaw_rad, &mut self.rng),
        );
        // The robot stays where it is; its belief moves.
        self.estimate = Pose2D::new(
            truth.x_m - self.error.x_m,
            truth.y_m - self.error.y_m,
            wrap_angle_rad(truth.yaw_rad - self.error.yaw_rad),
        );
    }

    /// Fires the solenoid (once per tap id: a resent request gets the same answer).
    pub fn contact(&mut self, tap_id: &TapId) -> TapContact {
        if let Some(known) = self.contacts.get(tap_id) {
            return known.clone();
        }
        self.advance(self.robot.tap_duration_s);
        let truth = self.true_pose();
        let reach = self.robot.tip_rest_m + self.robot.stroke_m;
        let hit = self
            .world
            .cast(truth.position(), truth.yaw_rad, reach + 0.05)
            .filter(|(range, _)| *range >= self.robot.tip_rest_m - 0.003 && *range <= reach)
            .and_then(|(range, (x, y))| {
                let Some(Cell::Solid(material)) = self.world.cell(x, y) else {
                    return None;
                };
                let point = Point2::new(
                    truth.x_m + truth.yaw_rad.cos() * range,
                    truth.y_m + truth.yaw_rad.sin() * range,
                );
                let (object, size, position) = match self.world.object_at(point) {
                    Some(object) => (object.name.clone(), object.size, object.position_of(point)),
                    None => {
                        // A plain wall: where along it does not matter much; vary it anyway.
                        let along = (point.x_m * 0.77 + point.y_m * 0.53).rem_euclid(1.0);
                        (String::new(), 1.0, along as f32)
                    }
                };
                Some(ContactHit {
                    material,
                    object,
                    size,
                    position,
                    depth_m: (range - self.robot.tip_rest_m) as f32,
                })
            });
        let contact = TapContact {
            stamp_ns: self.clock_ns,
            tap_id: tap_id.clone(),
            hit,
            true_map_from_base_link: truth,
        };
        self.contacts.insert(tap_id.clone(), contact.clone());
        if let Some(unsaved) = &mut self.unsaved {
            unsaved.contacts.push(contact.clone());
        }
        contact
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use tapmap_schemas::Material;

    /// An 8 m x 4 m room of hardboard with a metal cabinet against the far wall.
    fn room() -> World {
        let mut world =
            World::walled_room(0.05, 160, 80, Material::Wall, Pose2D::new(1.0, 2.0, 0.0));
        for y in 30..50 {
            for x in 150..159 {
                world.set(x, y, Cell::Solid(Material::Metal));
            }
        }
        world
    }

    fn goal(x: f64, y: f64, yaw: f64, tolerance: f32) -> NavGoal {
        NavGoal {
            goal_id: 1,
            stamp_ns: 0,
            target: Pose2D::new(x, y, yaw),
            position_tolerance_m: tolerance,
            yaw_tolerance_rad: 0.05,
        }
    }

    #[test]
    fn driving_to_a_goal_maps_on_the_way_and_takes_simulated_time() {
        let mut sim = Simulation::new(room(), RobotParams::default(), NoiseParams::scaled(0.0), 1);
        let mut events = Vec::new();
        let outcome = sim.navigate(&goal(6.0, 2.0, 0.0, 0.05), &mut events, |_, _| false);
        assert_eq!(outcome.state, NavState::Succeeded, "{}", outcome.detail);
        let pose = sim.estimate().map_from_base_link;
        assert!((pose.x_m - 6.0).abs() < 1e-6 && (pose.y_m - 2.0).abs() < 1e-6);
        // 5 m at 0.5 m/s: 10 s.
        let seconds = sim.clock_ns() as f64 / 1e9;
        assert!((seconds - 10.0).abs() < 0.5, "{seconds}");
        assert!(events.iter().any(|e| matches!(e, SimEvent::Scan(_))));
        assert!(matches!(events.last(), Some(SimEvent::Grid(_))));
        // The cabinet's face is mapped occupied.
        let grid = sim.grid();
        assert_eq!(grid.cell(150, 40), Some(100));
    }

    #[test]
    fn the_tip_hits_what_lies_within_its_stroke_and_misses_beyond() {
        let robot = RobotParams::default();
        let mut sim = Simulation::new(room(), robot, NoiseParams::scaled(0.0), 1);
        let mut events = Vec::new();
        // The cabinet's face is at x = 7.5; stand so the tip at rest is 5 mm short of it.
        let stand = 7.5 - robot.tip_rest_m - 0.005;
        let outcome = sim.navigate(&goal(stand, 2.0, 0.0, 0.01), &mut events, |_, _| false);
        assert_eq!(outcome.state, NavState::Succeeded, "{}", outcome.detail);
        let tap = TapId::new("t1").unwrap();
        let contact = sim.contact(&tap);
        let hit = contact.hit.as_ref().expect("a hit");
        assert_eq!(hit.material, Material::Metal);
        assert!((hit.depth_m - 0.005).abs() < 1e-3);
        // Resent: the same answer, no extra time.
        let clock = sim.clock_ns();
        assert_eq!(sim.contact(&tap), contact);
        assert_eq!(sim.clock_ns(), clock);
        // Back off 5 cm: beyond the 15 mm stroke, an empty tap.
        let outcome = sim.navigate(&goal(stand - 0.05, 2.0, 0.0, 0.01), &mut events, |_, _| {
            false
        });
        assert_eq!(outcome.state, NavState::Succeeded, "{}", outcome.detail);
        assert!(sim.contact(&TapId::new("t2").unwrap()).hit.is_none());
    }

    #[test]
    fn goals_in_walls_or_unseen_space_are_aborted() {
        let mut sim = Simulation::new(room(), RobotParams::default(), NoiseParams::scaled(0.0), 1);
        let mut events = Vec::new();
        let outcome = sim.navigate(&goal(0.0, 2.0, 0.0, 0.05), &mut events, |_, _| false);
        assert_eq!(outcome.state, NavState::Aborted);
        assert!(!outcome.detail.is_empty());
    }

    /// A 12 m x 40 m room split by a wall at x = 9.5 m, beyond the LiDAR's 8 m from the start
    /// at (1, 2), with a gap at `gap_y`: the first path to (11, 2) runs straight through unknown
    /// space, and the way round is found only on the way.
    fn split_room(gap_y: std::ops::Range<u32>) -> World {
        let mut world =
            World::walled_room(0.1, 120, 400, Material::Wall, Pose2D::new(1.0, 2.0, 0.0));
        for y in (1..399).filter(|y| !gap_y.contains(y)) {
            world.set(95, y, Cell::Solid(Material::Concrete));
        }
        world
    }

    #[test]
    fn a_drive_that_goes_far_beyond_its_first_path_is_given_up() {
        // The gap 8-10 m up: round the wall is about 26 m, within the budget (3 x 10 m + 10 m).
        let mut sim = Simulation::new(
            split_room(80..100),
            RobotParams::default(),
            NoiseParams::scaled(0.0),
            1,
        );
        let mut events = Vec::new();
        let near = sim.navigate(&goal(11.0, 2.0, 0.0, 0.1), &mut events, |events, _| {
            events.clear();
            false
        });
        assert_eq!(near.state, NavState::Succeeded, "{}", near.detail);
        // The gap 36-38 m up: round the wall is over 70 m; the drive stops once it has gone 40.
        let mut sim = Simulation::new(
            split_room(360..380),
            RobotParams::default(),
            NoiseParams::scaled(0.0),
            1,
        );
        let far = sim.navigate(&goal(11.0, 2.0, 0.0, 0.1), &mut events, |events, _| {
            events.clear();
            false
        });
        assert_eq!(far.state, NavState::Aborted, "{}", far.detail);
        assert!(far.detail.starts_with("no progress"), "{}", far.detail);
        let driven_m = sim.distance_m;
        assert!((40.0..41.0).contains(&driven_m), "{driven_m} m");
    }

    #[test]
    fn a_robot_too_close_to_a_wall_backs_away_but_never_into_it() {
        // It believes it is 20 cm from the bottom wall; it is really 8 cm from it.
        let mut sim = Simulation::new(room(), RobotParams::default(), NoiseParams::scaled(0.0), 1);
        sim.estimate = Pose2D::new(1.0, 0.2, std::f64::consts::FRAC_PI_2);
        sim.error = Pose2D::new(0.0, -0.12, 0.0);
        // Into the wall is stopped; along it (as close as now) or away from it is not.
        assert!(sim.would_collide(Pose2D::new(1.0, 0.15, 0.0)));
        assert!(!sim.would_collide(Pose2D::new(1.3, 0.2, 0.0)));
        assert!(!sim.would_collide(Pose2D::new(1.0, 0.25, 0.0)));
        let mut events = Vec::new();
        let away = sim.navigate(&goal(1.0, 1.2, 0.0, 0.05), &mut events, |_, _| false);
        assert_eq!(away.state, NavState::Succeeded, "{}", away.detail);
        assert!(sim.true_pose().y_m > 1.0, "{:?}", sim.true_pose());
    }

    #[test]
    fn a_robot_whose_belief_is_off_goes_round_what_it_bumped_into() {
        // A box juts from the top wall at x = 3.0-3.5 m, down to y = 3.6 m, and the map has it
        // there. The robot believes it drives along y = 3.2 m, 0.4 m clear of the box; it is
        // really 0.35 m further north, and its bumper stops it at the box's corner. Marked
        // there, the next plan goes round it, and the robot gets to its goal.
        let mut world = room();
        for y in 72..79 {
            for x in 60..70 {
                world.set(x, y, Cell::Solid(Material::Wood));
            }
        }
        let mut sim = Simulation::new(world, RobotParams::default(), NoiseParams::scaled(0.0), 1);
        let mut events = Vec::new();
        let start = sim.navigate(&goal(2.6, 3.2, 0.0, 0.05), &mut events, |_, _| false);
        assert_eq!(start.state, NavState::Succeeded, "{}", start.detail);
        sim.error = Pose2D::new(0.0, 0.35, 0.0);
        let outcome = sim.navigate(&goal(6.0, 3.2, 0.0, 0.05), &mut events, |_, _| false);
        assert_eq!(outcome.state, NavState::Succeeded, "{}", outcome.detail);
        let bumps = sim.nav.bumps();
        assert!(!bumps.is_empty(), "it bumped on the way");
        // Felt at the box's corner, as the robot believed it: 0.35 m south of the true one.
        assert!(
            bumps
                .iter()
                .all(|b| (2.9..3.6).contains(&b.x_m) && (3.2..3.4).contains(&b.y_m)),
            "{bumps:?}"
        );
        // The mark is kept in a snapshot.
        let snapshot = sim.snapshot();
        let resumed = Simulation::resume(
            sim.world.clone(),
            sim.robot,
            sim.noise,
            &snapshot::SimSnapshot::from_bytes(&snapshot.to_bytes()).unwrap(),
        )
        .unwrap();
        assert_eq!(resumed.nav.bumps(), bumps);
    }
}
