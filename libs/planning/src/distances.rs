//! Path distances between the tour's stops: Dijkstra through free space on a coarsened grid
//! (cells of about 0.2 m; one that holds any occupied cell is blocked).
//!
//! The exact matrix is one search per stop over the whole free space. At a thousand stops that
//! is most of a plan's time, so past [`EXACT_UP_TO`] stops the matrix is built from hubs:
//! - every stop searches only its neighbourhood, out to [`NEAR_M`] of path: exact distances to
//!   the stops there, which are the edges a good tour is made of;
//! - hubs are stops picked so that every stop has one within [`HUB_SPACING_M`]; each hub
//!   searches the whole free space;
//! - a farther pair gets the shortest of the paths through a hub near either end,
//!   `min d(i, h) + d(h, j)`. That is the length of a real path, so never shorter than the
//!   exact distance; it is exact when a hub lies on a shortest path, and at most
//!   `2 HUB_SPACING_M` longer.
//!
//! `tools/plan_speed.py --tour-only` scores tours solved on this matrix against LKH-3 on the
//! exact one.

use tapmap_schemas::Point2;

use crate::{
    grid::{CellClass, ClassifiedGrid},
    paths::DistanceField,
};

/// Coarse cells of about this size (metres) for path distances.
pub const COARSE_CELL_M: f64 = 0.2;

/// Up to this many stops the matrix is exact (a search from every stop).
pub const EXACT_UP_TO: usize = 300;

/// Pairs of stops this close by path (metres) get their exact distance.
pub const NEAR_M: f64 = 6.0;

/// Every stop has a hub within this path distance (metres).
pub const HUB_SPACING_M: f64 = 3.0;

/// Pairs no path joins get the straight-line distance times this, so a tour still exists.
const UNREACHABLE_PENALTY: f64 = 10.0;

/// The symmetric matrix of path distances between `stops` (metres): exact up to
/// [`EXACT_UP_TO`] stops, through hubs beyond (see the module's notes). The searches run on
/// every core.
pub fn path_distances(grid: &ClassifiedGrid, stops: &[Point2]) -> Vec<Vec<f64>> {
    let stops = Stops::new(grid, stops);
    if stops.points.len() <= EXACT_UP_TO {
        stops.exact()
    } else {
        stops.through_hubs()
    }
}

/// The exact matrix whatever the number of stops: a search from every stop (for comparing the
/// hub matrix with).
pub fn exact_path_distances(grid: &ClassifiedGrid, stops: &[Point2]) -> Vec<Vec<f64>> {
    Stops::new(grid, stops).exact()
}

/// The stops on the coarse grid.
struct Stops<'a> {
    coarse: ClassifiedGrid,
    points: &'a [Point2],
    /// Each stop's free coarse cell (index), if it has one.
    cells: Vec<Option<(i32, i32)>>,
}

impl<'a> Stops<'a> {
    fn new(grid: &ClassifiedGrid, points: &'a [Point2]) -> Self {
        let coarse =
            grid.coarsened_by_max((COARSE_CELL_M / grid.resolution_m).round().max(1.0) as u32);
        let cells = points.iter().map(|p| nearest_free(&coarse, *p)).collect();
        Self {
            coarse,
            points,
            cells,
        }
    }

    /// Makes one core's search buffers.
    fn buffers(&self) -> impl Fn() -> DistanceField + Sync + '_ {
        || DistanceField::new(&self.coarse)
    }

    fn cell_index(&self, stop: usize) -> Option<usize> {
        self.cells[stop].map(|(x, y)| self.coarse.index(x, y))
    }

    /// Path distances (metres) from the last search to every stop: infinite where unreached.
    fn row(&self, field: &DistanceField) -> Vec<f64> {
        (0..self.points.len())
            .map(|j| {
                self.cell_index(j)
                    .and_then(|cell| field.metres(cell))
                    .unwrap_or(f64::INFINITY)
            })
            .collect()
    }

    /// One search per stop, each ending when the later stops are settled (the matrix is
    /// symmetric).
    fn exact(&self) -> Vec<Vec<f64>> {
        let n = self.points.len();
        let later: Vec<Vec<usize>> = (0..n)
            .map(|i| {
                (i + 1..n)
                    .filter_map(|j| self.cell_index(j))
                    .collect::<Vec<_>>()
            })
            .collect();
        let rows = on_every_core(n, self.buffers(), |field, i| match self.cells[i] {
            Some(start) if !later[i].is_empty() => {
                field.search(&self.coarse, start, &later[i]);
                self.row(field)
            }
            _ => vec![f64::INFINITY; n],
        });
        let mut matrix = vec![vec![f64::INFINITY; n]; n];
        for (i, row) in rows.into_iter().enumerate() {
            for (j, d) in row.into_iter().enumerate().skip(i + 1) {
                matrix[i][j] = d;
                matrix[j][i] = d;
            }
        }
        self.finish(matrix)
    }

    fn through_hubs(&self) -> Vec<Vec<f64>> {
        let n = self.points.len();
        // The stops in each coarse cell, as linked lists.
        const NONE: u32 = u32::MAX;
        let mut first_stop_in = vec![NONE; self.coarse.classes().len()];
        let mut next_stop = vec![NONE; n];
        for j in (0..n).rev() {
            if let Some(cell) = self.cell_index(j) {
                next_stop[j] = first_stop_in[cell];
                first_stop_in[cell] = j as u32;
            }
        }
        // Each stop's neighbourhood: (stop, exact distance) for the stops within NEAR_M.
        let near: Vec<Vec<(usize, f64)>> = on_every_core(n, self.buffers(), |field, i| {
            let Some(start) = self.cells[i] else {
                return Vec::new();
            };
            field.search_within(&self.coarse, start, NEAR_M);
            let mut found = Vec::new();
            for (cell, d) in field.reached_cells() {
                let mut j = first_stop_in[cell];
                while j != NONE {
                    found.push((j as usize, d));
                    j = next_stop[j as usize];
                }
            }
            found
        });
        // Hubs in stop order (the robot first): each stop no hub covers yet becomes one.
        let mut hub_number = vec![None; n];
        let mut hubs = Vec::new();
        let mut covered = vec![false; n];
        for i in 0..n {
            if covered[i] || self.cells[i].is_none() {
                continue;
            }
            hub_number[i] = Some(hubs.len());
            hubs.push(i);
            for &(j, d) in &near[i] {
                if d <= HUB_SPACING_M {
                    covered[j] = true;
                }
            }
        }
        // Each hub's distances to every stop (a search that ends when all are settled).
        let all_cells: Vec<usize> = (0..n).filter_map(|j| self.cell_index(j)).collect();
        let hub_rows = on_every_core(hubs.len(), self.buffers(), |field, k| {
            if let Some(start) = self.cells[hubs[k]] {
                field.search(&self.coarse, start, &all_cells);
            }
            self.row(field)
        });
        // Row i: through each hub near i, then the exact distances near it.
        let rows: Vec<Vec<f64>> = on_every_core(
            n,
            || (),
            |_, i| {
                let mut row = vec![f64::INFINITY; n];
                for &(h, to_hub) in &near[i] {
                    if let Some(k) = hub_number[h] {
                        for (best, from_hub) in row.iter_mut().zip(&hub_rows[k]) {
                            *best = best.min(to_hub + from_hub);
                        }
                    }
                }
                for &(j, d) in &near[i] {
                    row[j] = d;
                }
                row
            },
        );
        self.finish(rows)
    }

    /// Makes the matrix symmetric (a pair takes the shorter of its two rows' values) and final:
    /// coarse distances run between cell centres, so never shorter than the straight line; pairs
    /// no path joins get the straight line times the penalty; the diagonal is zero.
    // Each pair is read and written at (i, j) and (j, i): indices, not iterators.
    #[allow(clippy::needless_range_loop)]
    fn finish(&self, mut matrix: Vec<Vec<f64>>) -> Vec<Vec<f64>> {
        let n = matrix.len();
        // In blocks, so that the column side of the pairs stays in the cache.
        const BLOCK: usize = 64;
        for i_block in (0..n).step_by(BLOCK) {
            for j_block in (i_block..n).step_by(BLOCK) {
                for i in i_block..(i_block + BLOCK).min(n) {
                    for j in j_block.max(i + 1)..(j_block + BLOCK).min(n) {
                        let (a, b) = (self.points[i], self.points[j]);
                        let straight = ((a.x_m - b.x_m).powi(2) + (a.y_m - b.y_m).powi(2)).sqrt();
                        let through = matrix[i][j].min(matrix[j][i]);
                        let d = if through.is_finite() {
                            through.max(straight)
                        } else {
                            straight * UNREACHABLE_PENALTY
                        };
                        matrix[i][j] = d;
                        matrix[j][i] = d;
                    }
                }
            }
        }
        for (i, row) in matrix.iter_mut().enumerate() {
            row[i] = 0.0;
        }
        matrix
    }
}

/// `work(state, k)` for k in 0..count on every core, each core with its own `state()` (search
/// buffers, where the work searches); the results in order. Items are dealt out in turn (early
/// ones tend to be the larger).
fn on_every_core<S, T: Send>(
    count: usize,
    state: impl Fn() -> S + Sync,
    work: impl Fn(&mut S, usize) -> T + Sync,
) -> Vec<T> {
    let threads = std::thread::available_parallelism()
        .map_or(1, |cores| cores.get())
        .min(count.div_ceil(16))
        .max(1);
    let (state, work) = (&state, &work);
    let mut done: Vec<(usize, T)> = std::thread::scope(|scope| {
        let workers: Vec<_> = (0..threads)
            .map(|first| {
                scope.spawn(move || {
                    let mut own = state();
                    (first..count)
                        .step_by(threads)
                        .map(|k| (k, work(&mut own, k)))
                        .collect::<Vec<_>>()
                })
            })
            .collect();
        workers
            .into_iter()
            .flat_map(|worker| {
                worker
                    .join()
                    .unwrap_or_else(|panic| std::panic::resume_unwind(panic))
            })
            .collect()
    });
    done.sort_unstable_by_key(|(k, _)| *k);
    done.into_iter().map(|(_, result)| result).collect()
}

/// The free coarse cell holding `point`, or the nearest free one within two cells.
fn nearest_free(grid: &ClassifiedGrid, point: Point2) -> Option<(i32, i32)> {
    let (x, y) = grid.cell_of(point)?;
    let mut best: Option<((i32, i32), i32)> = None;
    for dy in -2..=2 {
        for dx in -2..=2 {
            if grid.class(x + dx, y + dy) == CellClass::Free {
                let d = dx * dx + dy * dy;
                if best.is_none_or(|(_, bd)| d < bd) {
                    best = Some(((x + dx, y + dy), d));
                }
            }
        }
    }
    best.map(|(cell, _)| cell)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::grid::Thresholds;
    use tapmap_schemas::{OccupancyGrid, Pose2D};

    /// A 36 × 24 m floor at 5 cm: rooms off a corridor, doors, pillars, a closed-off room, and
    /// `count` stops scattered over the free space.
    fn floor(count: usize, seed: u64) -> (ClassifiedGrid, Vec<Point2>) {
        let mut seed = seed;
        let mut random = move |bound: u64| {
            seed ^= seed << 13;
            seed ^= seed >> 7;
            seed ^= seed << 17;
            seed % bound.max(1)
        };
        let (w, h) = (720usize, 480usize);
        let mut cells = vec![0i8; w * h];
        let fill = |cells: &mut [i8], (x0, y0, x1, y1): (usize, usize, usize, usize), value| {
            for y in y0..y1.min(h) {
                for x in x0..x1.min(w) {
                    cells[y * w + x] = value;
                }
            }
        };
        let mut wall = |x0, y0, x1, y1| fill(&mut cells, (x0, y0, x1, y1), 100);
        wall(0, 0, w, 4);
        wall(0, h - 4, w, h);
        wall(0, 0, 4, h);
        wall(w - 4, 0, w, h);
        // A corridor along y 10-13 m; rooms above and below, each with a door of 1-2 m.
        wall(0, 200, w, 204);
        wall(0, 276, w, 280);
        for k in 0..6 {
            let x = 120 * k + 116;
            wall(x, 0, x + 4, 200);
            wall(x, 280, x + 4, h);
        }
        for _ in 0..40 {
            let (x, y) = (random(w as u64) as usize, random(h as u64) as usize);
            wall(x, y, x + 6, y + 6);
        }
        for k in 0..6 {
            let door = 20 + random(20) as usize;
            let at = 120 * k + 20 + random(60) as usize;
            for side in [200, 276] {
                fill(&mut cells, (at, side, at + door, side + 4), 0);
            }
        }
        // The last room below has no door at all.
        fill(&mut cells, (600, 196, w, 208), 100);
        let grid = OccupancyGrid::new(0, 0.05, w as u32, h as u32, Pose2D::default(), cells)
            .expect("a valid grid");
        let classified = ClassifiedGrid::new(&grid, Thresholds::default());
        let mut stops = Vec::new();
        while stops.len() < count {
            let (x, y) = (random(w as u64) as i32, random(h as u64) as i32);
            if classified.class(x, y) == CellClass::Free {
                stops.push(classified.centre(x as f64, y as f64));
            }
        }
        (classified, stops)
    }

    /// Whether a point lies in the room without a door.
    fn closed(point: Point2) -> bool {
        point.x_m > 30.0 && point.y_m < 9.8
    }

    #[test]
    fn the_hub_matrix_is_exact_near_and_never_short_or_far_off() {
        for seed in [7, 8] {
            let (grid, stops) = floor(EXACT_UP_TO + 150, seed);
            let exact = exact_path_distances(&grid, &stops);
            let hubbed = path_distances(&grid, &stops);
            let n = stops.len();
            let (mut near_pairs, mut off_pairs, mut unreachable) = (0, 0, 0);
            for i in 0..n {
                assert_eq!(hubbed[i][i], 0.0);
                for j in 0..n {
                    let (e, d) = (exact[i][j], hubbed[i][j]);
                    assert_eq!(d, hubbed[j][i], "symmetric");
                    if closed(stops[i]) != closed(stops[j]) {
                        // No path: the same penalty both ways.
                        let penalty = stops[i].distance_to(&stops[j]) * UNREACHABLE_PENALTY;
                        assert!((e - penalty).abs() < 1e-9, "{i}-{j}: {e} against {penalty}");
                        assert_eq!(d, e, "{i}-{j}");
                        unreachable += 1;
                    } else if e <= NEAR_M {
                        assert_eq!(d, e, "{i}-{j}: a near pair is exact");
                        near_pairs += 1;
                    } else {
                        assert!(d >= e - 1e-9, "{i}-{j}: {d} shorter than the path {e}");
                        assert!(
                            d <= e + 2.0 * HUB_SPACING_M + 1e-9,
                            "{i}-{j}: {d} against {e}"
                        );
                        if d > e + 1e-9 {
                            off_pairs += 1;
                        }
                    }
                }
            }
            println!("{near_pairs} near, {off_pairs} longer, {unreachable} unreachable pairs");
            assert!(near_pairs > 0 && unreachable > 0);
            // Solved on either matrix, the tour is about as long on the exact one.
            let on_hubs = crate::tour::length(&exact, &crate::tour::solve(&hubbed));
            let on_exact = crate::tour::length(&exact, &crate::tour::solve(&exact));
            assert!(on_hubs <= on_exact * 1.03, "{on_hubs} against {on_exact}");
        }
    }
}
