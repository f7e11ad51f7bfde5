//! Where the robot fits: one model of its footprint, shared by the planner (approach poses,
//! frontier goals, the reach and the tour's path lengths) and the navigation (the simulated
//! robot's planner; on a real robot, the costmap's inflation that the planner is told), so the
//! planner never offers a place that the navigation will refuse.
//!
//! A cell is passable when its clearance (the distance from its centre to the nearest occupied
//! cell's centre) is more than the robot's radius; near the ends of a trip (leaving a wall just
//! tapped, closing in on one) down to `close_clearance_m`.

use tapmap_schemas::Point2;

use crate::grid::{CellClass, ClassifiedGrid};

/// The robot's footprint as both the planner and the navigation see it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RobotFit {
    /// The footprint's radius plus any inflation the navigation keeps, metres.
    pub radius_m: f64,
    /// Near the start and the goal the robot may pass closer to obstacles: down to this.
    pub close_clearance_m: f64,
    /// How near the start or the goal "near" is, metres.
    pub near_m: f64,
}

impl Default for RobotFit {
    fn default() -> Self {
        Self {
            radius_m: crate::DEFAULT_ROBOT_RADIUS_M,
            close_clearance_m: 0.12,
            near_m: 0.45,
        }
    }
}

impl RobotFit {
    /// Whether the robot may stand where the clearance is `clearance_m`; `near_end`: within
    /// `near_m` of the trip's start or goal.
    pub fn passable(&self, clearance_m: f64, near_end: bool) -> bool {
        clearance_m > self.radius_m || (near_end && clearance_m > self.close_clearance_m)
    }

    /// Each cell's clearance on a classified grid (occupied cells are the obstacles), capped a
    /// little above what any decision needs.
    pub fn clearance_m(&self, grid: &ClassifiedGrid) -> Vec<f64> {
        let classes = grid.classes();
        solid_distance(
            grid.width,
            grid.height,
            grid.resolution_m,
            |i| classes[i] == CellClass::Occupied,
            self.radius_m * 2.0 + grid.resolution_m,
        )
    }

    /// The grid the robot's searches run on: free cells it cannot pass become occupied
    /// (cells near `start` keep the looser clearance a trip's start is allowed, and the start's
    /// own cell stays free).
    pub fn reach_grid(
        &self,
        grid: &ClassifiedGrid,
        clearance_m: &[f64],
        start: Option<Point2>,
    ) -> ClassifiedGrid {
        let start_index = start
            .and_then(|point| grid.cell_of(point))
            .map(|(x, y)| grid.index(x, y));
        grid.restricted(|index| {
            // The robot stands where it stands: its own cell is always a place to start from.
            if Some(index) == start_index {
                return true;
            }
            let near = start.is_some_and(|start| {
                let (x, y) = grid.coords(index);
                grid.centre(x as f64, y as f64).distance_to(&start) < self.near_m
            });
            self.passable(clearance_m[index], near)
        })
    }
}

/// For every cell, the distance (m) to the nearest cell where `solid` holds, capped at
/// `cap_m` (cells farther than that get `cap_m`). Runs a two-pass chamfer transform.
pub fn solid_distance(
    width: u32,
    height: u32,
    resolution_m: f64,
    solid: impl Fn(usize) -> bool,
    cap_m: f64,
) -> Vec<f64> {
    let (w, h) = (width as usize, height as usize);
    let big = cap_m / resolution_m;
    let mut d: Vec<f64> = (0..w * h)
        .map(|i| if solid(i) { 0.0 } else { big })
        .collect();
    let diag = std::f64::consts::SQRT_2;
    for y in 0..h {
        for x in 0..w {
            let i = y * w + x;
            let mut best = d[i];
            if x > 0 {
                best = best.min(d[i - 1] + 1.0);
            }
            if y > 0 {
                best = best.min(d[i - w] + 1.0);
                if x > 0 {
                    best = best.min(d[i - w - 1] + diag);
                }
                if x + 1 < w {
                    best = best.min(d[i - w + 1] + diag);
                }
            }
            d[i] = best;
        }
    }
    for y in (0..h).rev() {
        for x in (0..w).rev() {
            let i = y * w + x;
            let mut best = d[i];
            if x + 1 < w {
                best = best.min(d[i + 1] + 1.0);
            }
            if y + 1 < h {
                best = best.min(d[i + w] + 1.0);
                if x + 1 < w {
                    best = best.min(d[i + w + 1] + diag);
                }
                if x > 0 {
                    best = best.min(d[i + w - 1] + diag);
                }
            }
            d[i] = best;
        }
    }
    d.into_iter()
        .map(|cells| (cells * resolution_m).min(cap_m))
        .collect()
}
