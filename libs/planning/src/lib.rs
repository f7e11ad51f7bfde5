//! The paper's Section V and Algorithm 1: where to tap, and where to explore next.
//!
//! The pipeline, each step its own module:
//! 1. [`grid`]: classify every cell free / occupied / unknown by thresholds (never `== 0`).
//! 2. [`boundary`]: boundary cells (occupied with a free 8-neighbour), the boundary graph
//!    (petgraph), its connected components, and dropping those shorter than σ.
//! 3. [`corners`]: Shi-Tomasi corners with OpenCV's goodFeaturesToTrack response and selection.
//! 4. [`segments`]: components split into segments at the corners where the boundary turns
//!    ([`corners::turning`]), each ordered into a polyline.
//! 5. [`taps`]: tap points spaced γ apart (midpoint below 1.5 γ), the yaw that faces the
//!    boundary, and an approach pose in reachable free space.
//!
//! [`change`] says how much new boundary a newer map shows near a place (whether a tour is
//! worth planning again).
//!
//! Coordinates: cells are (column, row) with row 0 at the grid's origin (bottom), as in
//! nav_msgs/OccupancyGrid; points are metres in the map frame.

pub mod boundary;
pub mod change;
pub mod corners;
pub mod distances;
pub mod fit;
pub mod frontiers;
pub mod grid;
pub mod near;
pub mod paths;
pub mod segments;
pub mod taps;
pub mod tour;

pub use grid::{CellClass, ClassifiedGrid, Thresholds};

use std::time::Instant;

use tapmap_schemas::{OccupancyGrid, PlanParams, Pose2D};

use crate::{
    boundary::Boundary, corners::Corner, paths::DistanceField, segments::Segment, taps::TapPoint,
};

/// The robot's footprint radius the planner assumes unless told (`PlanParams::robot_radius_m`),
/// metres: the simulated robot's.
pub const DEFAULT_ROBOT_RADIUS_M: f64 = 0.2;

/// Everything the tap-point stage computes, for the service, the CLI and its pictures.
#[derive(Debug, Clone)]
pub struct TapPlanning {
    pub boundary_cells: usize,
    pub components: usize,
    pub dropped_components: usize,
    pub corners: Vec<Corner>,
    pub segments: Vec<Segment>,
    pub taps: Vec<TapPoint>,
    /// Milliseconds per stage, in order. The corners, the boundary and the segments are found on
    /// one thread while the reach is computed on another (and a plan's frontiers beside its
    /// distances and tour), so stages overlap.
    pub timings_ms: Vec<(&'static str, f64)>,
    /// Wall-clock milliseconds from classifying the grid to the last tap placed.
    pub wall_ms: f64,
}

/// Algorithm 1, lines 6–25, on one grid. With a robot pose, approach poses must be reachable
/// from it through free space. `tapped` are the points already tapped (from the mapper): only
/// what they do not cover is planned.
pub fn plan_taps(
    grid: &OccupancyGrid,
    params: &PlanParams,
    thresholds: Thresholds,
    robot: Option<Pose2D>,
    tapped: &[tapmap_schemas::Point2],
) -> TapPlanning {
    tap_points(grid, params, thresholds, robot, tapped, false).0
}

/// The tap-point stages, and the classified grid and search from the robot they used;
/// `boxed_in` as [`fit::RobotFit::start_near_m`] has it.
fn tap_points(
    grid: &OccupancyGrid,
    params: &PlanParams,
    thresholds: Thresholds,
    robot: Option<Pose2D>,
    tapped: &[tapmap_schemas::Point2],
    boxed_in: bool,
) -> (TapPlanning, ClassifiedGrid, Reach) {
    let started = Instant::now();
    // Single undecided cells between walls and free space count as wall (see `bridged`).
    let classified = ClassifiedGrid::new(grid, thresholds).bridged();
    let classify_ms = started.elapsed().as_secs_f64() * 1e3;
    let corner_params = corners::CornerParams {
        quality_level: params.corner_quality_level,
        min_distance_cells: params.corner_min_distance_m / classified.resolution_m,
        block_size: params.corner_block_size,
        max_corners: 0,
    };
    let lap = |clock: &mut Instant| {
        let ms = clock.elapsed().as_secs_f64() * 1e3;
        *clock = Instant::now();
        ms
    };
    // The corners need only the grid: they are found beside the reach and the boundary.
    // Where the robot fits, the model the navigation shares: searches from the robot keep to
    // it, and approach poses stand only where it does, so what is planned can be driven to.
    let fit = fit::RobotFit {
        radius_m: params.robot_radius_m,
        ..fit::RobotFit::default()
    };
    // Two threads: the corners, the boundary and the segments split from them on one; the
    // reach (clearance, the grid the robot fits on, the search from the robot) on the other.
    let (reach, reach_ms, (boundary, boundary_ms), (corners, corners_ms), (segments, segments_ms)) =
        std::thread::scope(|scope| {
            let shapes = scope.spawn(|| {
                let mut clock = Instant::now();
                let corners = corners::good_features_to_track(&classified, corner_params);
                let corners_ms = lap(&mut clock);
                let boundary = Boundary::extract(&classified, params.sigma_cells as usize);
                let boundary_ms = lap(&mut clock);
                // Split only where the boundary turns, not at every step of a blurred wall's
                // face.
                let turning = corners::turning(
                    &classified,
                    |cell| boundary.node(cell).is_some(),
                    &corners,
                    corners::TURN_RADIUS_M,
                    corners::MIN_TURN_SPREAD,
                );
                let segments = segments::split(&classified, &boundary, &turning, 1, 2);
                let segments_ms = lap(&mut clock);
                (
                    (boundary, boundary_ms),
                    (corners, corners_ms),
                    (segments, segments_ms),
                )
            });
            let mut clock = Instant::now();
            let clearance_m = fit.clearance_m(&classified);
            let reach_grid = fit.reach_grid(
                &classified,
                &clearance_m,
                robot.map(|r| r.position()),
                boxed_in,
            );
            // One search from the robot serves the approach poses and the frontiers. Boxed
            // in, it may cross unknown cells the robot fits on, as the navigation does.
            let unknown_room = if boxed_in {
                fit.unknown_room(&classified, &clearance_m)
            } else {
                Vec::new()
            };
            let travel_grid = (!unknown_room.is_empty()).then(|| {
                reach_grid
                    .clone()
                    .with_free_cells(unknown_room.iter().copied())
            });
            let robot_field = robot
                .and_then(|pose| reach_grid.cell_of(pose.position()))
                .map(|start| {
                    DistanceField::from_start(travel_grid.as_ref().unwrap_or(&reach_grid), start)
                });
            let reach_ms = lap(&mut clock);
            let (boundary, corners, segments) = shapes
                .join()
                .unwrap_or_else(|panic| std::panic::resume_unwind(panic));
            let reach = Reach {
                clearance_m,
                grid: reach_grid,
                robot_field,
                unknown_room,
            };
            (reach, reach_ms, boundary, corners, segments)
        });
    let mut clock = Instant::now();
    let taps = taps::place(
        &classified,
        &segments,
        taps::TapParams {
            gamma_m: params.gamma_m,
            standoff_m: params.standoff_m,
            fit,
            segment_ends: params.tap_segment_ends,
        },
        reach.robot_field.as_ref(),
        &reach.clearance_m,
        tapped,
    );
    let taps_ms = lap(&mut clock);
    let planning = TapPlanning {
        boundary_cells: boundary.cell_count(),
        components: boundary.components.len(),
        dropped_components: boundary.dropped_components,
        corners,
        segments,
        taps,
        timings_ms: vec![
            ("classify", classify_ms),
            ("reach", reach_ms),
            ("boundary", boundary_ms),
            ("corners", corners_ms),
            ("segments", segments_ms),
            ("taps", taps_ms),
        ],
        wall_ms: started.elapsed().as_secs_f64() * 1e3,
    };
    (planning, classified, reach)
}

/// Where the robot can go: each cell's clearance, the grid its searches run on (free cells it
/// does not fit turned occupied), the search from the robot and the unknown cells that search
/// could cross (only for a robot boxed in: [`fit::RobotFit::unknown_room`]).
struct Reach {
    clearance_m: Vec<f64>,
    grid: ClassifiedGrid,
    robot_field: Option<DistanceField>,
    unknown_room: Vec<usize>,
}

/// A whole plan: the taps, the order to visit them, and where to explore next.
#[derive(Debug, Clone)]
pub struct Plan {
    pub planning: TapPlanning,
    /// Indices into `planning.taps` (only taps with an approach pose, and within the horizon
    /// where one was set: [`plan_within`]), in visiting order.
    pub tour: Vec<usize>,
    /// Path length from the robot through the tour's approach poses, metres.
    pub tour_length_m: f64,
    /// The path distances the tour was solved on, metres: node 0 is the robot, node k the k-th
    /// tap the tour was solved through (in `planning.taps` order). For comparing with other
    /// solvers.
    pub tour_distances_m: Vec<Vec<f64>>,
    pub exploration: frontiers::Exploration,
    /// Whether the plan was made with the robot taken as boxed in
    /// ([`fit::RobotFit::start_near_m`]): the usual rule left it nothing to do while frontiers
    /// or tap points stayed out of reach.
    pub boxed_in: bool,
}

/// Algorithm 1's planning for a robot at `robot`: tap points (only what `tapped` does not cover),
/// the tour through them, and the next frontier (skipping `blacklist`ed goals).
///
/// A plan that leaves the robot nothing to do while some frontier or tap point is out of its
/// reach would end the mission; before it does, the robot is taken as boxed in (the way it came
/// in counts as a way out, [`fit::RobotFit::start_near_m`], and its search crosses unknown
/// space it fits in, [`fit::RobotFit::unknown_room`], as the navigation's always does) and the
/// plan is made again. The navigation falls back to the same rule when its usual one finds no
/// path.
pub fn plan(
    grid: &OccupancyGrid,
    params: &PlanParams,
    thresholds: Thresholds,
    robot: Pose2D,
    tapped: &[tapmap_schemas::Point2],
    blacklist: &[tapmap_schemas::Point2],
) -> Plan {
    plan_within(grid, params, thresholds, robot, tapped, blacklist, None)
}

/// The tour of a plan made with [`plan_within`] goes through at most this many tap points: the
/// nearest to the robot by path. A mission's robot drives only the start of each tour before it
/// plans again (the LiDAR keeps showing more), so ordering the whole building's tap points at
/// every plan is wasted: on a large floor, hundreds are seen long before they are tapped, and
/// their path distances were most of a plan's time (a receding horizon, as exploration planners
/// such as TARE order only the robot's surroundings in detail).
pub const TOUR_HORIZON_STOPS: usize = 150;

/// [`plan`] with the tour through at most `horizon_stops` tap points (`None`: every one), those
/// with the shortest path from the robot to their approach pose; the others stay in
/// `planning.taps` for later plans.
pub fn plan_within(
    grid: &OccupancyGrid,
    params: &PlanParams,
    thresholds: Thresholds,
    robot: Pose2D,
    tapped: &[tapmap_schemas::Point2],
    blacklist: &[tapmap_schemas::Point2],
    horizon_stops: Option<usize>,
) -> Plan {
    let make = |boxed_in| {
        plan_with(
            grid,
            params,
            thresholds,
            robot,
            tapped,
            blacklist,
            boxed_in,
            horizon_stops,
        )
    };
    let usual = make(false);
    let idle = usual.tour.is_empty() && usual.exploration.goal.is_none();
    let out_of_reach = usual.exploration.any_out_of_reach()
        || usual.planning.taps.iter().any(|t| t.approach.is_none());
    if idle && out_of_reach {
        make(true)
    } else {
        usual
    }
}

/// [`plan_within`] with `boxed_in` chosen.
#[allow(clippy::too_many_arguments)]
fn plan_with(
    grid: &OccupancyGrid,
    params: &PlanParams,
    thresholds: Thresholds,
    robot: Pose2D,
    tapped: &[tapmap_schemas::Point2],
    blacklist: &[tapmap_schemas::Point2],
    boxed_in: bool,
    horizon_stops: Option<usize>,
) -> Plan {
    let (mut planning, classified, reach) =
        tap_points(grid, params, thresholds, Some(robot), tapped, boxed_in);
    // The taps the tour visits, in `planning.taps` order: those with an approach pose, and
    // past the horizon only the nearest by path from the robot (ties by index: a plan is the
    // same for the same map).
    let mut visitable: Vec<usize> = (0..planning.taps.len())
        .filter(|i| planning.taps[*i].approach.is_some())
        .collect();
    if let Some(horizon) = horizon_stops.filter(|h| visitable.len() > *h) {
        let path_m = |i: usize| {
            planning.taps[i]
                .approach
                .and_then(|approach| reach.grid.cell_of(approach.position()))
                .and_then(|(x, y)| {
                    let field = reach.robot_field.as_ref()?;
                    field.metres(reach.grid.index(x, y))
                })
                .unwrap_or(f64::INFINITY)
        };
        let mut by_path: Vec<(f64, usize)> = visitable.iter().map(|&i| (path_m(i), i)).collect();
        by_path.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
        visitable = by_path.into_iter().take(horizon).map(|(_, i)| i).collect();
        visitable.sort_unstable();
    }
    // The frontiers on a thread of their own while the tour is solved: neither needs the other.
    let ((distances, distances_ms, order, tour_ms), (exploration, frontiers_ms)) =
        std::thread::scope(|scope| {
            let frontiers = scope.spawn(|| {
                let clock = Instant::now();
                let exploration = frontiers::explore_from(
                    &classified,
                    &reach.grid,
                    &reach.clearance_m,
                    reach.robot_field.as_ref(),
                    params.robot_radius_m,
                    frontiers::FrontierParams::default(),
                    blacklist,
                );
                (exploration, clock.elapsed().as_secs_f64() * 1e3)
            });
            let clock = Instant::now();
            let stops: Vec<tapmap_schemas::Point2> = std::iter::once(robot.position())
                .chain(
                    visitable
                        .iter()
                        .filter_map(|i| planning.taps[*i].approach.map(|a| a.position())),
                )
                .collect();
            // On the classified grid: its coarse cells (a block is blocked when any cell is)
            // would close the narrow passages of the fit grid; the distances only order the
            // stops. Boxed in, the stops were reached across unknown cells: so are the
            // distances between them.
            let distances = if reach.unknown_room.is_empty() {
                distances::path_distances(&classified, &stops)
            } else {
                let travel = classified
                    .clone()
                    .with_free_cells(reach.unknown_room.iter().copied());
                distances::path_distances(&travel, &stops)
            };
            let distances_ms = clock.elapsed().as_secs_f64() * 1e3;
            let clock = Instant::now();
            let order = tour::solve(&distances);
            let tour_ms = clock.elapsed().as_secs_f64() * 1e3;
            let frontiers = frontiers
                .join()
                .unwrap_or_else(|panic| std::panic::resume_unwind(panic));
            ((distances, distances_ms, order, tour_ms), frontiers)
        });
    let tour_length_m = tour::length(&distances, &order);
    let tour: Vec<usize> = order
        .iter()
        .skip(1)
        .map(|node| visitable[node - 1])
        .collect();
    planning.timings_ms.extend([
        ("distances", distances_ms),
        ("tour", tour_ms),
        ("frontiers", frontiers_ms),
    ]);
    Plan {
        planning,
        tour,
        tour_length_m,
        tour_distances_m: distances,
        exploration,
        boxed_in,
    }
}

impl Plan {
    /// The plan as the wire message the planner service answers with.
    pub fn to_message(&self, map_stamp_ns: u64, params: PlanParams) -> tapmap_schemas::TapPlan {
        let segments = &self.planning.segments;
        let taps: Vec<tapmap_schemas::PlannedTap> = self
            .tour
            .iter()
            .filter_map(|i| {
                let tap = &self.planning.taps[*i];
                let approach = tap.approach?;
                let segment = &segments[tap.segment as usize];
                Some(tapmap_schemas::PlannedTap {
                    tap_point: tap.tap_point,
                    tap_yaw_rad: tap.tap_yaw_rad,
                    approach,
                    segment: tapmap_schemas::SegmentRef {
                        segment_id: segment.id,
                        start: segment.start,
                        end: segment.end,
                    },
                })
            })
            .collect();
        tapmap_schemas::TapPlan {
            map_stamp_ns,
            params,
            tour: (0..taps.len() as u32).collect(),
            taps,
            tour_length_m: self.tour_length_m,
            frontier_goal: self.exploration.goal.map(|(_, pose)| pose),
            exploration_complete: self.exploration.goal.is_none()
                && self.exploration.left().next().is_none(),
            frontiers_left: self.exploration.left().map(|f| f.centroid).collect(),
        }
    }
}
