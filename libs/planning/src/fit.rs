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
    /// How near the start "near" is for a robot that stands where it does not fit
    /// (clearance at most `radius_m`: it came in near a goal, and the map has since grown
    /// around it), so that the way it came in still counts as a way out, metres.
    pub escape_m: f64,
}

impl Default for RobotFit {
    fn default() -> Self {
        Self {
            radius_m: crate::DEFAULT_ROBOT_RADIUS_M,
            close_clearance_m: 0.12,
            near_m: 0.45,
            escape_m: 1.5,
        }
    }
}

impl RobotFit {
    /// Whether the robot may stand where the clearance is `clearance_m`; `near_end`: within
    /// `near_m` of the trip's start or goal.
    pub fn passable(&self, clearance_m: f64, near_end: bool) -> bool {
        clearance_m > self.radius_m || (near_end && clearance_m > self.close_clearance_m)
    }

    /// Whether the robot may stand where the clearance is `clearance_m` near the start of a trip
    /// from where the clearance is `start_clearance_m`: as [`Self::passable`] near an end, and,
    /// for a robot that stands closer to an obstacle than `close_clearance_m` (its belief was
    /// off, or the map grew a wall beside it), also wherever it is no closer to one than it is
    /// now, so that it can always move away (the simulated robot's bumper allows the same).
    pub fn passable_near_start(&self, clearance_m: f64, start_clearance_m: f64) -> bool {
        self.passable(clearance_m, true)
            || (start_clearance_m <= self.close_clearance_m
                && clearance_m > 0.0
                && clearance_m >= start_clearance_m)
    }

    /// How near the start of a trip from where the clearance is `start_clearance_m` the looser
    /// clearance of [`Self::passable_near_start`] holds, metres. `boxed_in`: the usual rule left
    /// the robot nowhere to go, so the way out it came in by counts within `escape_m` wherever it
    /// stands (it may stand where it fits, ringed by the narrower cells it came in over, farther
    /// than `near_m` away: the map closed in, or its estimate moved, after it arrived).
    pub fn start_near_m(&self, start_clearance_m: f64, boxed_in: bool) -> f64 {
        if boxed_in || start_clearance_m <= self.radius_m {
            self.escape_m.max(self.near_m)
        } else {
            self.near_m
        }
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

    /// The grid the robot's searches run on: free cells it cannot pass become occupied. Near
    /// `start` the looser clearance a trip's start is allowed ([`Self::passable_near_start`],
    /// within [`Self::start_near_m`], `boxed_in` as there) holds on the cells the robot reaches
    /// from where it stands (not on pockets it cannot get to, which would read as room it fits
    /// in), and the start's own cell is free whatever the map says.
    pub fn reach_grid(
        &self,
        grid: &ClassifiedGrid,
        clearance_m: &[f64],
        start: Option<Point2>,
        boxed_in: bool,
    ) -> ClassifiedGrid {
        let reach = grid.restricted(|index| self.passable(clearance_m[index], false));
        let Some((start, (start_x, start_y))) =
            start.and_then(|point| Some((point, grid.cell_of(point)?)))
        else {
            return reach;
        };
        let start_clearance_m = clearance_m[grid.index(start_x, start_y)];
        let near_m = self.start_near_m(start_clearance_m, boxed_in);
        // A flood from the start over the free cells within `near_m` that the looser clearance
        // allows, on a window just large enough to hold them.
        let r = (near_m / grid.resolution_m).ceil() as i32 + 1;
        let side = (2 * r + 1) as usize;
        let slot =
            |x: i32, y: i32| ((y - start_y + r) as usize) * side + (x - start_x + r) as usize;
        let mut seen = vec![false; side * side];
        seen[slot(start_x, start_y)] = true;
        let mut queue = vec![(start_x, start_y)];
        let mut near_cells = vec![grid.index(start_x, start_y)];
        while let Some((x, y)) = queue.pop() {
            for (dx, dy) in crate::grid::NEIGHBOURS_8 {
                let (nx, ny) = (x + dx, y + dy);
                if (nx - start_x).abs() > r
                    || (ny - start_y).abs() > r
                    || grid.class(nx, ny) != CellClass::Free
                    || std::mem::replace(&mut seen[slot(nx, ny)], true)
                {
                    continue;
                }
                let index = grid.index(nx, ny);
                let clearance = clearance_m[index];
                if grid.centre(nx as f64, ny as f64).distance_to(&start) < near_m
                    && self.passable_near_start(clearance, start_clearance_m)
                {
                    near_cells.push(index);
                    queue.push((nx, ny));
                }
            }
        }
        reach.with_free_cells(near_cells)
    }

    /// The unknown cells of `grid` the robot would fit on (clearance more than its radius):
    /// where a search from a boxed-in robot may pass too, as the navigation always lets it
    /// (navfn's `allow_unknown`; the robot is still only sent to known free cells). A robot can
    /// drive into a room over cells its map later leaves unknown (a LiDAR shadow, a sliver the
    /// scans never swept) and then have no way out through known free space: the navigation
    /// would still take it out, so the plan must not end the mission there.
    pub fn unknown_room(&self, grid: &ClassifiedGrid, clearance_m: &[f64]) -> Vec<usize> {
        grid.classes()
            .iter()
            .enumerate()
            .filter(|(i, class)| {
                **class == CellClass::Unknown && self.passable(clearance_m[*i], false)
            })
            .map(|(i, _)| i)
            .collect()
    }
}

/// For every cell, the distance (m) to the nearest cell where `solid` holds, capped at
/// `cap_m` (cells farther than that get `cap_m`). Runs a two-pass chamfer transform (steps 1
/// and √2 cells).
///
/// Each pass takes a row in two steps: from the row before it (independent per cell, so the
/// compiler vectorises it), then along the row (a running minimum). That is the same
/// arithmetic as the textbook single loop, bit for bit. The first pass also reads `solid`, and
/// the second also scales to metres, so the grid is swept twice, not four times.
pub fn solid_distance(
    width: u32,
    height: u32,
    resolution_m: f64,
    solid: impl Fn(usize) -> bool,
    cap_m: f64,
) -> Vec<f64> {
    let (w, h) = (width as usize, height as usize);
    let big = cap_m / resolution_m;
    let mut d = vec![0.0f64; w * h];
    if w == 0 {
        return d;
    }
    // Forward: from the row below, then from the left.
    for y in 0..h {
        let (done, rest) = d.split_at_mut(y * w);
        let row = &mut rest[..w];
        for (x, cell) in row.iter_mut().enumerate() {
            *cell = if solid(y * w + x) { 0.0 } else { big };
        }
        if y > 0 {
            from_row(row, &done[(y - 1) * w..]);
        }
        running_min(row);
    }
    // Backward: from the row above (its values before scaling), then from the right; then to
    // metres.
    let mut above = vec![0.0f64; w];
    let mut current = vec![0.0f64; w];
    for y in (0..h).rev() {
        let row = &mut d[y * w..(y + 1) * w];
        current.copy_from_slice(row);
        if y + 1 < h {
            from_row(&mut current, &above);
        }
        current.reverse();
        running_min(&mut current);
        current.reverse();
        for (out, cells) in row.iter_mut().zip(&current) {
            *out = smaller(*cells * resolution_m, cap_m);
        }
        std::mem::swap(&mut above, &mut current);
    }
    d
}

/// `row[x] = min(row[x], row[x - 1] + 1)` from left to right.
///
/// The running minimum is one long chain of dependent steps. It is run on four quarters of the
/// row at once (four independent chains), each as if nothing came before it; then what each
/// quarter's left neighbour carries in is merged, `min(own, carried + 1 + 1 …)`. That equals
/// the single chain exactly, because rounding is monotonic (`fl(min(a, b) + 1) = min(fl(a + 1),
/// fl(b + 1))`). The carry stops where it no longer wins: from there on it never does again
/// (the row's own values grow by at most 1 a cell, the carry by exactly 1), which with capped
/// values is a few cells in.
fn running_min(row: &mut [f64]) {
    const CHAINS: usize = 4;
    let w = row.len();
    let quarter = w / CHAINS;
    if quarter < 64 {
        for x in 1..w {
            row[x] = smaller(row[x], row[x - 1] + 1.0);
        }
        return;
    }
    // Quarters 0..3 are `quarter` long; the last also takes the remainder.
    {
        let (a, rest) = row.split_at_mut(quarter);
        let (b, rest) = rest.split_at_mut(quarter);
        let (c, d) = rest.split_at_mut(quarter);
        for x in 1..quarter {
            a[x] = smaller(a[x], a[x - 1] + 1.0);
            b[x] = smaller(b[x], b[x - 1] + 1.0);
            c[x] = smaller(c[x], c[x - 1] + 1.0);
            d[x] = smaller(d[x], d[x - 1] + 1.0);
        }
        for x in quarter.max(1)..d.len() {
            d[x] = smaller(d[x], d[x - 1] + 1.0);
        }
    }
    for start in (1..CHAINS).map(|k| k * quarter) {
        let mut carried = row[start - 1];
        for cell in &mut row[start..] {
            carried += 1.0;
            if carried >= *cell {
                break;
            }
            *cell = carried;
        }
    }
}

/// `row[x] = min(row[x], next[x] + 1, next[x ± 1] + √2)`: a chamfer step from a neighbouring
/// row.
fn from_row(row: &mut [f64], next: &[f64]) {
    let diag = std::f64::consts::SQRT_2;
    let w = row.len();
    if w == 1 {
        row[0] = smaller(row[0], next[0] + 1.0);
        return;
    }
    row[0] = smaller(smaller(row[0], next[0] + 1.0), next[1] + diag);
    for (cell, three) in row[1..w - 1].iter_mut().zip(next.windows(3)) {
        let straight = three[1] + 1.0;
        let diagonal = smaller(three[0] + diag, three[2] + diag);
        *cell = smaller(*cell, smaller(straight, diagonal));
    }
    row[w - 1] = smaller(smaller(row[w - 1], next[w - 1] + 1.0), next[w - 2] + diag);
}

/// The smaller of two distances (never NaN here); a plain comparison, which vectorises.
#[inline(always)]
fn smaller(a: f64, b: f64) -> f64 {
    if b < a {
        b
    } else {
        a
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The textbook two-pass chamfer transform, one loop per pass.
    fn textbook(w: usize, h: usize, res: f64, solid: &[bool], cap_m: f64) -> Vec<f64> {
        let big = cap_m / res;
        let diag = std::f64::consts::SQRT_2;
        let mut d: Vec<f64> = solid.iter().map(|s| if *s { 0.0 } else { big }).collect();
        for y in 0..h {
            for x in 0..w {
                let mut best = d[y * w + x];
                if x > 0 {
                    best = best.min(d[y * w + x - 1] + 1.0);
                }
                if y > 0 {
                    best = best.min(d[(y - 1) * w + x] + 1.0);
                    if x > 0 {
                        best = best.min(d[(y - 1) * w + x - 1] + diag);
                    }
                    if x + 1 < w {
                        best = best.min(d[(y - 1) * w + x + 1] + diag);
                    }
                }
                d[y * w + x] = best;
            }
        }
        for y in (0..h).rev() {
            for x in (0..w).rev() {
                let mut best = d[y * w + x];
                if x + 1 < w {
                    best = best.min(d[y * w + x + 1] + 1.0);
                }
                if y + 1 < h {
                    best = best.min(d[(y + 1) * w + x] + 1.0);
                    if x + 1 < w {
                        best = best.min(d[(y + 1) * w + x + 1] + diag);
                    }
                    if x > 0 {
                        best = best.min(d[(y + 1) * w + x - 1] + diag);
                    }
                }
                d[y * w + x] = best;
            }
        }
        d.iter().map(|c| (c * res).min(cap_m)).collect()
    }

    #[test]
    fn the_transform_equals_the_textbook_one_bit_for_bit() {
        let mut seed = 0x2545_F491_4F6C_DD1Du64;
        let mut random = move |bound: u64| {
            seed ^= seed << 13;
            seed ^= seed >> 7;
            seed ^= seed << 17;
            seed % bound
        };
        for case in 0..80 {
            // Narrow grids, and wide ones whose rows are run in quarters.
            let (w, h) = if case % 2 == 0 {
                (1 + random(40) as usize, 1 + random(40) as usize)
            } else {
                (200 + random(600) as usize, 1 + random(12) as usize)
            };
            // From empty to dense: the cap and the edges both matter.
            let density = random(100);
            let solid: Vec<bool> = (0..w * h).map(|_| random(100) < density / 4).collect();
            let res = [0.05, 0.1, 0.025][case % 3];
            let cap_m = [0.45, 0.2, 3.0][case % 3];
            let ours = solid_distance(w as u32, h as u32, res, |i| solid[i], cap_m);
            let reference = textbook(w, h, res, &solid, cap_m);
            for (i, (a, b)) in ours.iter().zip(&reference).enumerate() {
                assert_eq!(
                    a.to_bits(),
                    b.to_bits(),
                    "{w}x{h}, cell {i}: {a} against {b}"
                );
            }
        }
    }
}
