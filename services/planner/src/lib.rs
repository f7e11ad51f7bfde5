//! The paper's Section V and Algorithm 1: where to tap, and where to explore next.
//!
//! The pipeline, each step its own module:
//! 1. [`grid`]: classify every cell free / occupied / unknown by thresholds (never `== 0`).
//! 2. [`boundary`]: boundary cells (occupied with a free 8-neighbour), the boundary graph
//!    (petgraph), its connected components, and dropping those shorter than σ.
//! 3. [`corners`]: Shi-Tomasi corners with OpenCV's goodFeaturesToTrack response and selection.
//! 4. [`segments`]: components split at corners into segments, each ordered into a polyline.
//! 5. [`taps`]: tap points spaced γ apart (midpoint below 1.5 γ), the yaw that faces the
//!    boundary, and an approach pose in reachable free space.
//!
//! Coordinates: cells are (column, row) with row 0 at the grid's origin (bottom), as in
//! nav_msgs/OccupancyGrid; points are metres in the map frame.

pub mod boundary;
pub mod corners;
pub mod frontiers;
pub mod grid;
pub mod segments;
pub mod taps;
pub mod tour;

pub use grid::{CellClass, ClassifiedGrid, Thresholds};

use std::time::Instant;

use tapmap_schemas::{OccupancyGrid, PlanParams, Pose2D};

use crate::{boundary::Boundary, corners::Corner, segments::Segment, taps::TapPoint};

/// The robot's footprint radius used for approach clearance, metres.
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
    /// Milliseconds per stage, in order.
    pub timings_ms: Vec<(&'static str, f64)>,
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
    let mut timings_ms = Vec::new();
    let mut clock = Instant::now();
    let mut lap = |name: &'static str, timings: &mut Vec<(&'static str, f64)>| {
        timings.push((name, clock.elapsed().as_secs_f64() * 1e3));
        clock = Instant::now();
    };
    let classified = ClassifiedGrid::new(grid, thresholds);
    lap("classify", &mut timings_ms);
    let boundary = Boundary::extract(&classified, params.sigma_cells as usize);
    lap("boundary", &mut timings_ms);
    let corners = corners::good_features_to_track(
        &classified,
        corners::CornerParams {
            quality_level: params.corner_quality_level,
            min_distance_cells: params.corner_min_distance_m / classified.resolution_m,
            block_size: params.corner_block_size,
            max_corners: 0,
        },
    );
    lap("corners", &mut timings_ms);
    let segments = segments::split(&classified, &boundary, &corners, 1, 2);
    lap("segments", &mut timings_ms);
    let reachable = robot
        .and_then(|pose| classified.cell_of(pose.position()))
        .map(|start| taps::reachable_from(&classified, start));
    let taps = taps::place(
        &classified,
        &segments,
        taps::TapParams {
            gamma_m: params.gamma_m,
            standoff_m: params.standoff_m,
            robot_radius_m: DEFAULT_ROBOT_RADIUS_M,
        },
        reachable.as_deref(),
        tapped,
    );
    lap("taps", &mut timings_ms);
    TapPlanning {
        boundary_cells: boundary.cell_count(),
        components: boundary.components.len(),
        dropped_components: boundary.dropped_components,
        corners,
        segments,
        taps,
        timings_ms,
    }
}
