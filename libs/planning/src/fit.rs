//! Where the robot fits: one model of its footprint, shared by the planner (approach poses,
//! frontier goals and the reach search) and the navigation (the simulated robot's planner; on a
//! real robot, the costmap's inflation that the planner is told through
//! `PlanParams::robot_radius_m`), so the planner never offers a place that the navigation will
//! refuse. (The tour's path lengths, which only order the stops, run on the classified grid.)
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
            let clearance = clearance_m[index];
            // The distance to the start only where the clearance alone does not decide.
            self.passable(clearance, false)
                || start.is_some_and(|start| {
                    let (x, y) = grid.coords(index);
                    grid.centre(x as f64, y as f64).distance_to(&start) < self.near_m
                        && self.passable(clearance, true)
                })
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
    if w == 0 {
        return d;
    }
    // Forward: from the left and the row below; row slices keep the loops free of bounds checks.
    for y in 0..h {
        let (done, rest) = d.split_at_mut(y * w);
        let row = &mut rest[..w];
        let below = (y > 0).then(|| &done[(y - 1) * w..]);
        for x in 0..w {
            let mut best = row[x];
            if x > 0 {
                best = best.min(row[x - 1] + 1.0);
            }
            if let Some(below) = below {
                best = best.min(below[x] + 1.0);
                if x > 0 {
                    best = best.min(below[x - 1] + diag);
                }
                if x + 1 < w {
                    best = best.min(below[x + 1] + diag);
                }
            }
            row[x] = best;
        }
    }
    // Backward: from the right and the row above.
    for y in (0..h).rev() {
        let (row_part, done) = d.split_at_mut((y + 1) * w);
        let row = &mut row_part[y * w..];
        let above = (y + 1 < h).then(|| &done[..w]);
        for x in (0..w).rev() {
            let mut best = row[x];
            if x + 1 < w {
                best = best.min(row[x + 1] + 1.0);
            }
            if let Some(above) = above {
                best = best.min(above[x] + 1.0);
                if x + 1 < w {
                    best = best.min(above[x + 1] + diag);
                }
                if x > 0 {
                    best = best.min(above[x - 1] + diag);
                }
            }
            row[x] = best;
        }
    }
    for cells in &mut d {
        *cells = (*cells * resolution_m).min(cap_m);
    }
    d
}
