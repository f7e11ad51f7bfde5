//! The order of the taps: an open tour from the robot through every approach pose, by path
//! length through free space (not straight lines through walls).
//!
//! Distances come from Dijkstra on a coarsened grid (cells of about 0.2 m: one that holds any
//! occupied cell is blocked), one search per stop that ends when the later stops are settled;
//! the tour is built nearest-neighbour first, then improved by 2-opt and Or-opt moves until
//! neither finds a shorter one. `tools/compare_tsp.py` compares it with LKH-3.

use tapmap_schemas::Point2;

use crate::{
    grid::{CellClass, ClassifiedGrid},
    paths::DistanceField,
};

/// Coarse cells of about this size (metres) for path distances.
pub const COARSE_CELL_M: f64 = 0.2;

/// The symmetric matrix of path distances between `stops` (metres). Pairs no path joins get the
/// straight-line distance times `UNREACHABLE_PENALTY`, so a tour still exists.
#[allow(clippy::needless_range_loop)] // a symmetric matrix reads best by index
pub fn path_distances(grid: &ClassifiedGrid, stops: &[Point2]) -> Vec<Vec<f64>> {
    const UNREACHABLE_PENALTY: f64 = 10.0;
    // A coarse cell is blocked if any of its cells is occupied.
    let coarse = grid.coarsened_by_max((COARSE_CELL_M / grid.resolution_m).round().max(1.0) as u32);
    let cells: Vec<Option<(i32, i32)>> = stops.iter().map(|p| nearest_free(&coarse, *p)).collect();
    let n = stops.len();
    let mut matrix = vec![vec![0.0; n]; n];
    let mut field = DistanceField::new(&coarse);
    for i in 0..n {
        // The matrix is symmetric: one search from each stop to the stops after it.
        let targets: Vec<usize> = cells[i + 1..]
            .iter()
            .flatten()
            .map(|(x, y)| coarse.index(*x, *y))
            .collect();
        let start = match cells[i] {
            Some(start) if !targets.is_empty() => Some(start),
            _ => None,
        };
        if let Some(start) = start {
            field.search(&coarse, start, &targets);
        }
        for j in i + 1..n {
            let straight = stops[i].distance_to(&stops[j]);
            let through = start
                .and(cells[j])
                .and_then(|(x, y)| field.metres(coarse.index(x, y)));
            let d = match through {
                // Coarse distances run between cell centres; never shorter than straight.
                Some(through) => through.max(straight),
                None => straight * UNREACHABLE_PENALTY,
            };
            matrix[i][j] = d;
            matrix[j][i] = d;
        }
    }
    matrix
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

/// Length of the open path `order` (node indices) under `distances`.
pub fn length(distances: &[Vec<f64>], order: &[usize]) -> f64 {
    // fold from +0.0: an empty sum of f64 is -0.0, which prints as "-0.0 m"
    order
        .windows(2)
        .fold(0.0, |total, w| total + distances[w[0]][w[1]])
}

/// An open tour over nodes 0..n starting at node 0 (the robot): nearest neighbour, then 2-opt
/// and Or-opt to a local optimum, then an iterated local search (double-bridge kicks, kept when
/// they lead somewhere shorter). Deterministic. Returns the node order, starting with 0.
pub fn solve(distances: &[Vec<f64>]) -> Vec<usize> {
    let n = distances.len();
    if n <= 3 {
        let mut order: Vec<usize> = (0..n).collect();
        local_search(distances, &mut order);
        return order;
    }
    let mut order = vec![0usize];
    let mut left: Vec<usize> = (1..n).collect();
    while !left.is_empty() {
        let last = *order.last().unwrap_or(&0);
        let (pick, _) = left
            .iter()
            .enumerate()
            .min_by(|a, b| distances[last][*a.1].total_cmp(&distances[last][*b.1]))
            .unwrap_or((0, &0));
        order.push(left.swap_remove(pick));
    }
    local_search(distances, &mut order);
    let mut best_length = length(distances, &order);
    let mut seed = 0x9E37_79B9_7F4A_7C15u64;
    let mut random = move |bound: usize| {
        seed ^= seed << 13;
        seed ^= seed >> 7;
        seed ^= seed << 17;
        (seed % bound as u64) as usize
    };
    let kicks = (2000 / n).clamp(10, 100);
    for _ in 0..kicks {
        // Double bridge on positions 1..n: A B C D -> A C B D.
        let mut cuts = [1 + random(n - 1), 1 + random(n - 1), 1 + random(n - 1)];
        cuts.sort_unstable();
        let [a, b, c] = cuts;
        if a == b || b == c {
            continue;
        }
        let mut candidate = order[..a].to_vec();
        candidate.extend_from_slice(&order[b..c]);
        candidate.extend_from_slice(&order[a..b]);
        candidate.extend_from_slice(&order[c..]);
        local_search(distances, &mut candidate);
        let candidate_length = length(distances, &candidate);
        if candidate_length + 1e-9 < best_length {
            best_length = candidate_length;
            order = candidate;
        }
    }
    order
}

/// 2-opt and Or-opt moves on an open path with a fixed start, until neither improves.
fn local_search(d: &[Vec<f64>], order: &mut [usize]) {
    const EPS: f64 = 1e-9;
    let n = order.len();
    if n < 3 {
        return;
    }
    loop {
        let mut improved = false;
        // 2-opt: reverse order[i..=j] (i >= 1).
        for i in 1..n - 1 {
            for j in i + 1..n {
                let (a, b, c) = (order[i - 1], order[i], order[j]);
                let (before, after) = match order.get(j + 1) {
                    Some(&e) => (d[a][b] + d[c][e], d[a][c] + d[b][e]),
                    None => (d[a][b], d[a][c]),
                };
                if after + EPS < before {
                    order[i..=j].reverse();
                    improved = true;
                }
            }
        }
        // Or-opt: move a run of 1-3 stops elsewhere, either way round.
        for run in 1..=3usize.min(n - 2) {
            let mut i = 1;
            while i + run <= n {
                if or_move(d, order, i, run) {
                    improved = true;
                }
                i += 1;
            }
        }
        if !improved {
            return;
        }
    }
}

/// Moves order[i..i + run] to its best other place if that shortens the path.
fn or_move(d: &[Vec<f64>], order: &mut [usize], i: usize, run: usize) -> bool {
    let n = order.len();
    let (first, last) = (order[i], order[i + run - 1]);
    let before = order[i - 1];
    let after = order.get(i + run).copied();
    let gain = d[before][first] + after.map_or(0.0, |q| d[last][q] - d[before][q]);
    // Candidate edges (u, v) of the path without the run; v = None past the end.
    let mut best: Option<(f64, usize, bool)> = None;
    for at in 0..n {
        if (i - 1..i + run).contains(&at) {
            continue; // edges touching the run (the joined edge is considered as `i - 1`)
        }
        let u = order[at];
        let v = order.get(at + 1).copied();
        if at + 1 == i {
            continue;
        }
        for reversed in [false, true] {
            let (head, tail) = if reversed {
                (last, first)
            } else {
                (first, last)
            };
            let cost = d[u][head] + v.map_or(0.0, |v| d[tail][v] - d[u][v]);
            if cost + 1e-9 < gain && best.is_none_or(|b| cost < b.0) {
                best = Some((cost, at, reversed));
            }
        }
    }
    let Some((_, at, reversed)) = best else {
        return false;
    };
    let mut segment: Vec<usize> = order[i..i + run].to_vec();
    if reversed {
        segment.reverse();
    }
    let mut rest: Vec<usize> = order[..i].to_vec();
    rest.extend_from_slice(&order[i + run..]);
    // Position of `u` in `rest`.
    let u_in_rest = if at < i { at } else { at - run };
    let mut moved = rest[..=u_in_rest].to_vec();
    moved.extend_from_slice(&segment);
    moved.extend_from_slice(&rest[u_in_rest + 1..]);
    order.copy_from_slice(&moved);
    true
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The optimal open tour from node 0 (Held-Karp), for checking the heuristic.
    fn optimal(d: &[Vec<f64>]) -> f64 {
        let n = d.len();
        let full = 1usize << n;
        let mut best = vec![vec![f64::INFINITY; n]; full];
        best[1][0] = 0.0;
        for mask in 1..full {
            if mask & 1 == 0 {
                continue;
            }
            for last in 0..n {
                let here = best[mask][last];
                if !here.is_finite() || mask & (1 << last) == 0 {
                    continue;
                }
                for next in 0..n {
                    if mask & (1 << next) == 0 {
                        let to = mask | (1 << next);
                        best[to][next] = best[to][next].min(here + d[last][next]);
                    }
                }
            }
        }
        best[full - 1].iter().copied().fold(f64::INFINITY, f64::min)
    }

    #[test]
    fn the_heuristic_is_within_5_percent_of_optimal_on_random_instances() {
        let mut seed = 12345u64;
        let mut random = move || {
            seed ^= seed << 13;
            seed ^= seed >> 7;
            seed ^= seed << 17;
            (seed % 10_000) as f64 / 1000.0
        };
        let mut worst: f64 = 1.0;
        for _ in 0..40 {
            let points: Vec<Point2> = (0..11).map(|_| Point2::new(random(), random())).collect();
            let d: Vec<Vec<f64>> = points
                .iter()
                .map(|a| points.iter().map(|b| a.distance_to(b)).collect())
                .collect();
            let order = solve(&d);
            assert_eq!(order[0], 0);
            let mut sorted = order.clone();
            sorted.sort_unstable();
            assert_eq!(sorted, (0..11).collect::<Vec<_>>());
            worst = worst.max(length(&d, &order) / optimal(&d));
        }
        println!("worst ratio to the optimal open tour over 40 instances: {worst:.4}");
        assert!(worst <= 1.05, "worst ratio to optimal {worst}");
    }
}
