//! Path distances through free space: Dijkstra on the 8-connected free cells (its priority
//! queue two FIFO queues, one per step cost), with buffers kept between searches (a tour runs
//! one search per stop), a search that stops as soon as the cells it was asked about are
//! settled, and one that stops at a radius.

use std::collections::VecDeque;

use crate::grid::{CellClass, ClassifiedGrid};

/// Step costs: straight 70, diagonal 99 (99 / 70 = 1.41429, √2 within 0.005 %), integers so
/// that costs compare exactly.
const STRAIGHT: u32 = 70;
const DIAGONAL: u32 = 99;
const BLOCKED: u32 = 0;
const UNREACHED: u32 = u32::MAX;

/// One search's result and the buffers for the next. Cells the last search did not reach read
/// as unreachable. Internally the grid has a one-cell frame of blocked cells, so a neighbour is
/// an index offset with no bounds check.
#[derive(Debug, Clone)]
pub struct DistanceField {
    width: usize,
    padded_width: usize,
    /// Per framed cell: `BLOCKED` (not free, never entered), `UNREACHED` (free, not reached by
    /// the last search), or the path cost + 1. One array, so a neighbour costs one load and one
    /// comparison: nothing improves on `BLOCKED`, anything improves on `UNREACHED`.
    cost: Vec<u32>,
    touched: Vec<u32>,
    /// The cells reached by a straight step and by a diagonal one, as (cost, framed cell) in
    /// the order pushed, which is also the order of cost. Rings, so that they hold only the
    /// search's front.
    straight_queue: VecDeque<(u32, u32)>,
    diagonal_queue: VecDeque<(u32, u32)>,
    /// Per framed cell: the number of the search for which it is a target (a stamp, so no
    /// clearing between searches).
    target_of: Vec<u32>,
    search_number: u32,
    /// The last search settled every cell up to this cost (`u32::MAX`: no radius).
    limit: u32,
    resolution_m: f64,
}

impl DistanceField {
    /// A full search from `start` (a cell): every cell reachable through free space.
    pub fn from_start(grid: &ClassifiedGrid, start: (i32, i32)) -> Self {
        let mut field = Self::new(grid);
        field.search(grid, start, &[]);
        field
    }

    pub fn new(grid: &ClassifiedGrid) -> Self {
        let (width, height) = (grid.width as usize, grid.height as usize);
        let padded_width = width + 2;
        let mut cost = vec![BLOCKED; padded_width * (height + 2)];
        for (y, row) in grid.classes().chunks_exact(width.max(1)).enumerate() {
            let out = &mut cost[(y + 1) * padded_width + 1..][..width];
            for (c, class) in out.iter_mut().zip(row) {
                if *class == CellClass::Free {
                    *c = UNREACHED;
                }
            }
        }
        Self {
            width,
            padded_width,
            cost,
            touched: Vec::new(),
            straight_queue: VecDeque::new(),
            diagonal_queue: VecDeque::new(),
            target_of: Vec::new(),
            search_number: 0,
            limit: u32::MAX,
            resolution_m: grid.resolution_m,
        }
    }

    fn padded(&self, index: usize) -> usize {
        let (x, y) = match (u32::try_from(index), u32::try_from(self.width)) {
            // 32-bit division where it fits (several times faster on x86-64).
            (Ok(index), Ok(width)) if width > 0 => {
                ((index % width) as usize, (index / width) as usize)
            }
            _ => (index % self.width.max(1), index / self.width.max(1)),
        };
        (y + 1) * self.padded_width + x + 1
    }

    /// Searches from `start` through free cells until every cell of `targets` (grid indices)
    /// is settled or nothing is left to reach; an empty `targets` searches everything.
    pub fn search(&mut self, grid: &ClassifiedGrid, start: (i32, i32), targets: &[usize]) {
        self.run(grid, start, targets, u32::MAX);
    }

    /// Searches from `start` through free cells out to a path length of `radius_m`: afterwards
    /// [`Self::metres`] answers for the cells within it and reads the rest as unreached.
    pub fn search_within(&mut self, grid: &ClassifiedGrid, start: (i32, i32), radius_m: f64) {
        // A hair over, so that a radius of whole steps keeps its last cells despite rounding.
        let limit =
            (radius_m / self.resolution_m * STRAIGHT as f64 + 1e-6).clamp(0.0, u32::MAX as f64);
        self.run(grid, start, &[], limit as u32);
    }

    fn run(&mut self, grid: &ClassifiedGrid, start: (i32, i32), targets: &[usize], limit: u32) {
        self.limit = limit;
        for index in self.touched.drain(..) {
            self.cost[index as usize] = UNREACHED;
        }
        self.straight_queue.clear();
        self.diagonal_queue.clear();
        if grid.class(start.0, start.1) != CellClass::Free {
            return;
        }
        // Cells are numbered in u32 (half the queue's memory traffic). A grid of 4 G cells
        // (4 GB of occupancy) is beyond any map; it reads as reaching nothing.
        if u32::try_from(self.cost.len()).is_err() {
            return;
        }
        let start_index = self.padded(grid.index(start.0, start.1)) as u32;
        // Targets may repeat; count each cell once.
        let mut targets_left = 0usize;
        if !targets.is_empty() {
            if self.target_of.len() != self.cost.len() {
                self.target_of = vec![0; self.cost.len()];
            }
            self.search_number = self.search_number.wrapping_add(1);
            if self.search_number == 0 {
                self.target_of.fill(0);
                self.search_number = 1;
            }
            for target in targets {
                let cell = self.padded(*target);
                if let Some(mark) = self.target_of.get_mut(cell) {
                    if *mark != self.search_number {
                        *mark = self.search_number;
                        targets_left += 1;
                    }
                }
            }
        }
        let searching_all = targets.is_empty();
        let number = self.search_number;
        let cost_of = &mut self.cost;
        let touched = &mut self.touched;
        let (straight_queue, diagonal_queue) = (&mut self.straight_queue, &mut self.diagonal_queue);
        let target_of = &self.target_of;
        cost_of[start_index as usize] = 1;
        touched.push(start_index);
        straight_queue.push_back((0, start_index));
        let row = self.padded_width;
        // With two step costs, cells are settled in order of cost, so each queue is pushed in
        // order of cost too: the cheapest entry is the cheaper of the two queues' heads. Every
        // push and pop is O(1) (no heap, no buckets to scan).
        loop {
            let from_straight = match (straight_queue.front(), diagonal_queue.front()) {
                (Some(straight), Some(diagonal)) => straight.0 <= diagonal.0,
                (Some(_), None) => true,
                (None, Some(_)) => false,
                (None, None) => return,
            };
            let next = if from_straight {
                straight_queue.pop_front()
            } else {
                diagonal_queue.pop_front()
            };
            let Some((cost, index)) = next else {
                return;
            };
            let index = index as usize;
            if cost + 1 > cost_of[index] {
                continue; // a stale entry: the cell was settled cheaper
            }
            if cost > limit {
                return; // every cell within the radius is settled
            }
            if !searching_all && target_of[index] == number {
                targets_left -= 1;
                if targets_left == 0 {
                    return;
                }
            }
            // The frame keeps index ± row ± 1 inside the arrays for every interior cell.
            for (neighbours, step, queue) in [
                (
                    [index + 1, index - 1, index + row, index - row],
                    STRAIGHT,
                    &mut *straight_queue,
                ),
                (
                    [
                        index + row + 1,
                        index + row - 1,
                        index - row + 1,
                        index - row - 1,
                    ],
                    DIAGONAL,
                    &mut *diagonal_queue,
                ),
            ] {
                let candidate = cost + step;
                for next in neighbours {
                    let known = cost_of[next];
                    if candidate + 1 < known {
                        if known == UNREACHED {
                            touched.push(next as u32);
                        }
                        cost_of[next] = candidate + 1;
                        queue.push_back((candidate, next as u32));
                    }
                }
            }
        }
    }

    /// The cells the last search reached (grid indices) with their path distances (metres), in
    /// no particular order. (With targets, only the targets' distances are final.)
    pub fn reached_cells(&self) -> impl Iterator<Item = (usize, f64)> + '_ {
        self.touched.iter().filter_map(|&framed| {
            let framed = framed as usize;
            let stored = self.cost[framed];
            (stored != UNREACHED && stored - 1 <= self.limit).then(|| {
                let (x, y) = (
                    framed % self.padded_width - 1,
                    framed / self.padded_width - 1,
                );
                (
                    y * self.width + x,
                    (stored - 1) as f64 / STRAIGHT as f64 * self.resolution_m,
                )
            })
        })
    }

    /// Whether the last search reached cell `index` (a grid index).
    pub fn reached(&self, index: usize) -> bool {
        self.cost
            .get(self.padded(index))
            .is_some_and(|c| *c != BLOCKED && *c != UNREACHED && *c - 1 <= self.limit)
    }

    /// Path distance (metres) from the last search's start to cell `index`, if it was reached.
    /// (With targets, only the targets' distances are final; with a radius, only those within
    /// it count as reached.)
    pub fn metres(&self, index: usize) -> Option<f64> {
        let stored = *self.cost.get(self.padded(index))?;
        self.reached(index)
            .then(|| (stored - 1) as f64 / STRAIGHT as f64 * self.resolution_m)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::boundary::tests::draw;

    /// Dijkstra with a binary heap on the same steps and costs: the reference.
    fn reference(grid: &ClassifiedGrid, start: (i32, i32)) -> Vec<Option<u32>> {
        use std::{cmp::Reverse, collections::BinaryHeap};
        let (w, h) = (grid.width as i32, grid.height as i32);
        let mut best = vec![None; (w * h) as usize];
        let mut heap = BinaryHeap::from([Reverse((0u32, start))]);
        while let Some(Reverse((cost, (x, y)))) = heap.pop() {
            let index = grid.index(x, y);
            if best[index].is_some() {
                continue;
            }
            best[index] = Some(cost);
            for (dx, dy) in [
                (-1, -1),
                (-1, 0),
                (-1, 1),
                (0, -1),
                (0, 1),
                (1, -1),
                (1, 0),
                (1, 1),
            ] {
                let (nx, ny) = (x + dx, y + dy);
                if grid.class(nx, ny) == CellClass::Free && best[grid.index(nx, ny)].is_none() {
                    let step = if dx != 0 && dy != 0 {
                        DIAGONAL
                    } else {
                        STRAIGHT
                    };
                    heap.push(Reverse((cost + step, (nx, ny))));
                }
            }
        }
        best
    }

    #[test]
    fn searches_match_a_binary_heap_dijkstra_and_radii_cut_exactly() {
        let mut seed = 0x9E37_79B9_7F4A_7C15u64;
        let mut random = move |bound: u64| {
            seed ^= seed << 13;
            seed ^= seed >> 7;
            seed ^= seed << 17;
            seed % bound
        };
        for _ in 0..30 {
            let (w, h) = (5 + random(60) as usize, 5 + random(60) as usize);
            let density = random(45);
            let rows: Vec<String> = (0..h)
                .map(|_| {
                    (0..w)
                        .map(|_| if random(100) < density { '#' } else { '.' })
                        .collect()
                })
                .collect();
            let rows: Vec<&str> = rows.iter().map(String::as_str).collect();
            let grid = draw(&rows);
            let free: Vec<usize> = (0..w * h)
                .filter(|i| grid.classes()[*i] == CellClass::Free)
                .collect();
            let Some(&start) = free.get(random(free.len().max(1) as u64) as usize) else {
                continue;
            };
            let start = grid.coords(start);
            let expected = reference(&grid, start);
            let mut field = DistanceField::new(&grid);
            field.search(&grid, start, &[]);
            let metres = |cost: u32| cost as f64 / STRAIGHT as f64 * grid.resolution_m;
            for (i, cost) in expected.iter().enumerate() {
                assert_eq!(field.metres(i), cost.map(metres), "cell {i}");
            }
            // Out to a radius: the cells within it, exactly, and nothing beyond.
            let radius_m = random(30) as f64 * grid.resolution_m;
            field.search_within(&grid, start, radius_m);
            let mut within: Vec<(usize, f64)> = field.reached_cells().collect();
            within.sort_by_key(|(i, _)| *i);
            let expected_within: Vec<(usize, f64)> = expected
                .iter()
                .enumerate()
                .filter_map(|(i, cost)| Some((i, metres((*cost)?))))
                .filter(|(_, m)| *m <= radius_m + 1e-9)
                .collect();
            assert_eq!(within, expected_within);
            for (i, cost) in expected.iter().enumerate() {
                let inside = cost.is_some_and(|c| metres(c) <= radius_m + 1e-9);
                assert_eq!(field.reached(i), inside, "cell {i} at radius {radius_m}");
            }
        }
    }

    #[test]
    fn distances_go_around_walls_and_stop_at_targets() {
        let grid = draw(&["..........", ".########.", ".........."]);
        let mut field = DistanceField::new(&grid);
        // From (0, 0) to (9, 0) along the bottom row: 9 cells straight.
        field.search(&grid, (0, 0), &[]);
        let resolution = grid.resolution_m;
        let metres = field.metres(grid.index(9, 0)).expect("reachable");
        assert!((metres - 9.0 * resolution).abs() < 1e-9, "{metres}");
        // (5, 2) on the top row: around the wall's end, not through it.
        let around = field.metres(grid.index(5, 2)).expect("reachable");
        assert!(around > 5.0 * resolution, "{around}");
        assert_eq!(field.metres(grid.index(5, 1)), None, "a wall cell");
        // A second search from elsewhere forgets the first.
        field.search(&grid, (9, 2), &[grid.index(8, 2)]);
        assert!((field.metres(grid.index(8, 2)).unwrap() - resolution).abs() < 1e-9);
        assert_eq!(
            field.metres(grid.index(0, 0)),
            None,
            "not reached before the target"
        );
    }
}
