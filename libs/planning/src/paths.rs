//! Path distances through free space: Dijkstra (with Dial's bucket queue) on the 8-connected
//! free cells, with buffers kept between searches (a tour runs one search per stop) and a
//! search that stops as soon as the cells it was asked about are settled.

use crate::grid::{CellClass, ClassifiedGrid};

/// Step costs: straight 70, diagonal 99 (99 / 70 = 1.41429, √2 within 0.005 %). Small integer
/// costs let the queue be a ring of buckets (Dial's algorithm): every push and pop is O(1).
const STRAIGHT: u32 = 70;
const DIAGONAL: u32 = 99;
/// A ring of buckets wider than the largest step, a power of two so that a bit mask of the
/// non-empty ones skips the (many) empty costs in one instruction.
const BUCKETS: usize = 128;
const BLOCKED: u32 = 0;
const UNREACHED: u32 = u32::MAX;
const _: () = assert!(BUCKETS > DIAGONAL as usize && BUCKETS == u128::BITS as usize);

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
    /// Bucket `c % BUCKETS` holds the cells pushed with cost `c` (costs in flight never span
    /// more than one step, so the ring never mixes two costs in one bucket).
    buckets: Vec<Vec<u32>>,
    /// Per framed cell: the number of the search for which it is a target (a stamp, so no
    /// clearing between searches).
    target_of: Vec<u32>,
    search_number: u32,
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
            buckets: vec![Vec::new(); BUCKETS],
            target_of: Vec::new(),
            search_number: 0,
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
        for index in self.touched.drain(..) {
            self.cost[index as usize] = UNREACHED;
        }
        for bucket in &mut self.buckets {
            bucket.clear();
        }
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
        let buckets = &mut self.buckets;
        let target_of = &self.target_of;
        cost_of[start_index as usize] = 1;
        touched.push(start_index);
        buckets[0].push(start_index);
        // Bit b: bucket b may hold entries.
        let mut nonempty: u128 = 1;
        let row = self.padded_width;
        let steps = [
            (1, STRAIGHT),
            (row - 1, DIAGONAL),
            (row, STRAIGHT),
            (row + 1, DIAGONAL),
        ];
        let mut cost = 0u32;
        loop {
            let slot = cost as usize & (BUCKETS - 1);
            let Some(index) = buckets[slot].pop() else {
                nonempty &= !(1u128 << slot);
                if nonempty == 0 {
                    return;
                }
                // On to the next cost that has entries (costs in flight span less than the ring).
                cost += nonempty.rotate_right(slot as u32).trailing_zeros();
                continue;
            };
            let index = index as usize;
            if cost + 1 > cost_of[index] {
                continue; // a stale entry: the cell was settled cheaper
            }
            if !searching_all && target_of[index] == number {
                targets_left -= 1;
                if targets_left == 0 {
                    return;
                }
            }
            // The frame keeps index ± row ± 1 inside the arrays for every interior cell.
            for (offset, step) in steps {
                for next in [index + offset, index - offset] {
                    let candidate = cost + step;
                    let known = cost_of[next];
                    if candidate + 1 < known {
                        if known == UNREACHED {
                            touched.push(next as u32);
                        }
                        cost_of[next] = candidate + 1;
                        let slot = candidate as usize & (BUCKETS - 1);
                        buckets[slot].push(next as u32);
                        nonempty |= 1u128 << slot;
                    }
                }
            }
        }
    }

    /// Whether the last search reached cell `index` (a grid index).
    pub fn reached(&self, index: usize) -> bool {
        self.cost
            .get(self.padded(index))
            .is_some_and(|c| *c != BLOCKED && *c != UNREACHED)
    }

    /// Path distance (metres) from the last search's start to cell `index`, if it was reached.
    /// (With targets, only the targets' distances are final.)
    pub fn metres(&self, index: usize) -> Option<f64> {
        let stored = *self.cost.get(self.padded(index))?;
        (stored != BLOCKED && stored != UNREACHED)
            .then(|| (stored - 1) as f64 / STRAIGHT as f64 * self.resolution_m)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::boundary::tests::draw;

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
