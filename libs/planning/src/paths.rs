//! Path distances through free space: Dijkstra (with Dial's bucket queue) on the 8-connected
//! free cells, with buffers kept between searches (a tour runs one search per stop) and a
//! search that stops as soon as the cells it was asked about are settled.

use crate::grid::{CellClass, ClassifiedGrid};

/// Step costs: straight 70, diagonal 99 (99 / 70 = 1.41429, √2 within 0.005 %). Small integer
/// costs let the queue be a ring of buckets (Dial's algorithm): every push and pop is O(1).
const STRAIGHT: u32 = 70;
const DIAGONAL: u32 = 99;
const BUCKETS: usize = DIAGONAL as usize + 1;

/// One search's result and the buffers for the next. Cells the last search did not reach read
/// as unreachable. Internally the grid has a one-cell frame of blocked cells, so a neighbour is
/// an index offset with no bounds check.
#[derive(Debug, Clone)]
pub struct DistanceField {
    width: usize,
    padded_width: usize,
    free: Vec<bool>,
    /// Path cost + 1 per framed cell; 0: not reached.
    cost: Vec<u32>,
    touched: Vec<usize>,
    /// Bucket `c % BUCKETS` holds the cells pushed with cost `c` (costs in flight never span
    /// more than one step, so the ring never mixes two costs in one bucket).
    buckets: Vec<Vec<usize>>,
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
        let mut free = vec![false; padded_width * (height + 2)];
        for (y, row) in grid.classes().chunks_exact(width.max(1)).enumerate() {
            let out = &mut free[(y + 1) * padded_width + 1..][..width];
            for (f, class) in out.iter_mut().zip(row) {
                *f = *class == CellClass::Free;
            }
        }
        Self {
            width,
            padded_width,
            // Zeroed memory comes lazily from the OS: only the pages a search reaches are touched.
            cost: vec![0; free.len()],
            free,
            touched: Vec::new(),
            buckets: vec![Vec::new(); BUCKETS],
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
            self.cost[index] = 0;
        }
        for bucket in &mut self.buckets {
            bucket.clear();
        }
        if grid.class(start.0, start.1) != CellClass::Free {
            return;
        }
        let start_index = self.padded(grid.index(start.0, start.1));
        self.cost[start_index] = 1;
        self.touched.push(start_index);
        self.buckets[0].push(start_index);
        let mut pending = 1usize;
        // Targets may repeat; count each cell once.
        let mut is_target: Vec<usize> = targets.iter().map(|t| self.padded(*t)).collect();
        is_target.sort_unstable();
        is_target.dedup();
        let mut targets_left = is_target.len();
        let row = self.padded_width;
        let steps = [
            (1, STRAIGHT),
            (row - 1, DIAGONAL),
            (row, STRAIGHT),
            (row + 1, DIAGONAL),
        ];
        let mut cost = 0u32;
        while pending > 0 {
            let bucket = cost as usize % BUCKETS;
            let Some(index) = self.buckets[bucket].pop() else {
                cost += 1;
                continue;
            };
            pending -= 1;
            if cost + 1 > self.cost[index] {
                continue; // a stale entry: the cell was settled cheaper
            }
            if !is_target.is_empty() && is_target.binary_search(&index).is_ok() {
                targets_left -= 1;
                if targets_left == 0 {
                    return;
                }
            }
            // The frame keeps index ± row ± 1 inside the arrays for every interior cell.
            for (offset, step) in steps {
                for next in [index + offset, index - offset] {
                    if !self.free[next] {
                        continue;
                    }
                    let candidate = cost + step;
                    let known = self.cost[next];
                    if known == 0 || candidate + 1 < known {
                        if known == 0 {
                            self.touched.push(next);
                        }
                        self.cost[next] = candidate + 1;
                        self.buckets[candidate as usize % BUCKETS].push(next);
                        pending += 1;
                    }
                }
            }
        }
    }

    /// Whether the last search reached cell `index` (a grid index).
    pub fn reached(&self, index: usize) -> bool {
        self.cost.get(self.padded(index)).is_some_and(|c| *c != 0)
    }

    /// Path distance (metres) from the last search's start to cell `index`, if it was reached.
    /// (With targets, only the targets' distances are final.)
    pub fn metres(&self, index: usize) -> Option<f64> {
        let stored = *self.cost.get(self.padded(index))?;
        (stored != 0).then(|| (stored - 1) as f64 / STRAIGHT as f64 * self.resolution_m)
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
