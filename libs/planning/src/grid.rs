//! Free, occupied and unknown, by thresholds: graded maps (Cartographer-style, 0..100) work.

use tapmap_schemas::{OccupancyGrid, Point2};

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(u8)]
pub enum CellClass {
    Unknown = 0,
    Free = 1,
    Occupied = 2,
}

/// A cell is free below `free_below`, occupied from `occupied_from` up; in between, and -1,
/// it is unknown.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Thresholds {
    pub free_below: i8,
    pub occupied_from: i8,
}

impl Default for Thresholds {
    /// map_server's 0.196 / 0.65 (the thresholds of every map in the wild).
    fn default() -> Self {
        Self {
            free_below: 20,
            occupied_from: 65,
        }
    }
}

/// The 8 neighbours of a cell, as (dx, dy).
pub const NEIGHBOURS_8: [(i32, i32); 8] = [
    (-1, -1),
    (0, -1),
    (1, -1),
    (-1, 0),
    (1, 0),
    (-1, 1),
    (0, 1),
    (1, 1),
];

/// An occupancy grid reduced to three classes, with the grid's geometry.
#[derive(Debug, Clone)]
pub struct ClassifiedGrid {
    pub width: u32,
    pub height: u32,
    pub resolution_m: f64,
    pub origin_x_m: f64,
    pub origin_y_m: f64,
    classes: Vec<CellClass>,
}

impl ClassifiedGrid {
    pub fn new(grid: &OccupancyGrid, thresholds: Thresholds) -> Self {
        let classes = grid
            .cells_i8()
            .map(|cell| {
                if cell < 0 {
                    CellClass::Unknown
                } else if cell < thresholds.free_below {
                    CellClass::Free
                } else if cell >= thresholds.occupied_from {
                    CellClass::Occupied
                } else {
                    CellClass::Unknown
                }
            })
            .collect();
        Self {
            width: grid.width,
            height: grid.height,
            resolution_m: grid.resolution_m as f64,
            origin_x_m: grid.origin.x_m,
            origin_y_m: grid.origin.y_m,
            classes,
        }
    }

    /// The class at (x, y); outside the grid is unknown.
    pub fn class(&self, x: i32, y: i32) -> CellClass {
        if x < 0 || y < 0 || x >= self.width as i32 || y >= self.height as i32 {
            return CellClass::Unknown;
        }
        self.classes[y as usize * self.width as usize + x as usize]
    }

    /// Every cell's class, row-major from the origin's row.
    pub fn classes(&self) -> &[CellClass] {
        &self.classes
    }

    pub fn class_at(&self, index: usize) -> CellClass {
        self.classes[index]
    }

    pub fn len(&self) -> usize {
        self.classes.len()
    }

    pub fn is_empty(&self) -> bool {
        self.classes.is_empty()
    }

    pub fn index(&self, x: i32, y: i32) -> usize {
        y as usize * self.width as usize + x as usize
    }

    pub fn coords(&self, index: usize) -> (i32, i32) {
        // 32-bit division where the index fits: several times faster than 64-bit on x86-64,
        // and every pass over a grid's cells calls this.
        match u32::try_from(index) {
            Ok(index) => ((index % self.width) as i32, (index / self.width) as i32),
            Err(_) => (
                (index % self.width as usize) as i32,
                (index / self.width as usize) as i32,
            ),
        }
    }

    /// Map-frame centre of a cell. (The origin's yaw is ignored, as map_server does.)
    pub fn centre(&self, x: f64, y: f64) -> Point2 {
        Point2::new(
            self.origin_x_m + (x + 0.5) * self.resolution_m,
            self.origin_y_m + (y + 0.5) * self.resolution_m,
        )
    }

    /// The cell holding a map-frame point, if it is on the grid.
    pub fn cell_of(&self, point: Point2) -> Option<(i32, i32)> {
        let x = ((point.x_m - self.origin_x_m) / self.resolution_m).floor();
        let y = ((point.y_m - self.origin_y_m) / self.resolution_m).floor();
        if x < 0.0 || y < 0.0 || x >= self.width as f64 || y >= self.height as f64 {
            return None;
        }
        Some((x as i32, y as i32))
    }

    /// A grid of `factor` × `factor` blocks (the last row and column of blocks may be
    /// partial), each of the highest class among its cells: occupied over free over unknown.
    pub fn coarsened_by_max(&self, factor: u32) -> Self {
        let factor = factor.max(1) as usize;
        let (width, height) = (self.width as usize, self.height as usize);
        let coarse_width = width.div_ceil(factor);
        let coarse_height = height.div_ceil(factor);
        let mut classes = Vec::with_capacity(coarse_width * coarse_height);
        // Per block row: the column-wise maximum of its rows (a vectorised byte max), then
        // the maximum of each block of columns.
        let mut column_max = vec![0u8; width];
        for block_rows in self.classes.chunks(width.max(1) * factor) {
            column_max.fill(0);
            for row in block_rows.chunks_exact(width.max(1)) {
                for (m, c) in column_max.iter_mut().zip(row) {
                    *m = (*m).max(*c as u8);
                }
            }
            classes.extend(column_max.chunks(factor).map(|block| {
                match block.iter().copied().max().unwrap_or(0) {
                    2 => CellClass::Occupied,
                    1 => CellClass::Free,
                    _ => CellClass::Unknown,
                }
            }));
        }
        Self {
            width: coarse_width as u32,
            height: coarse_height as u32,
            resolution_m: self.resolution_m * factor as f64,
            origin_x_m: self.origin_x_m,
            origin_y_m: self.origin_y_m,
            classes,
        }
    }

    /// This grid's geometry with other classes.
    fn with_classes(&self, classes: Vec<CellClass>) -> Self {
        Self {
            width: self.width,
            height: self.height,
            resolution_m: self.resolution_m,
            origin_x_m: self.origin_x_m,
            origin_y_m: self.origin_y_m,
            classes,
        }
    }

    /// This grid with every unknown cell that touches both a free and an occupied cell (its
    /// 8-neighbours) turned occupied: one pass, so only single undecided cells between a wall
    /// and free space are bridged. A SLAM leaves such cells along wall faces (a LiDAR grazing
    /// the wall, localisation error blurring it; anti-aliased map edits do the same), and they
    /// break a wall's boundary into pieces shorter than σ and seed false corners.
    pub fn bridged(&self) -> Self {
        let (width, height) = (self.width as usize, self.height as usize);
        let mut classes = self.classes.clone();
        // Per row, the classes present in each cell's 3 × 3 block, as bits (1 free, 2
        // occupied): a column pass over three rows, then a row pass, with no bounds checks.
        let bit = |class: CellClass| match class {
            CellClass::Free => 1u8,
            CellClass::Occupied => 2,
            CellClass::Unknown => 0,
        };
        let mut column = vec![0u8; width];
        for y in 0..height {
            column.fill(0);
            for row in y.saturating_sub(1)..(y + 2).min(height) {
                let cells = &self.classes[row * width..(row + 1) * width];
                for (c, class) in column.iter_mut().zip(cells) {
                    *c |= bit(*class);
                }
            }
            let here = &self.classes[y * width..(y + 1) * width];
            let out = &mut classes[y * width..(y + 1) * width];
            for x in 0..width {
                if here[x] != CellClass::Unknown {
                    continue;
                }
                let block = column[x.saturating_sub(1)]
                    | column[x]
                    | column.get(x + 1).copied().unwrap_or(0);
                if block == 3 {
                    out[x] = CellClass::Occupied;
                }
            }
        }
        self.with_classes(classes)
    }

    /// This grid with the cells at `indices` free, whatever their class (the reach grid's cells
    /// near the robot: where it stands is a place to start from, whatever the map says of it).
    pub fn with_free_cells(mut self, indices: impl IntoIterator<Item = usize>) -> Self {
        for index in indices {
            if let Some(class) = self.classes.get_mut(index) {
                *class = CellClass::Free;
            }
        }
        self
    }

    /// This grid with every free cell where `keep` is false turned occupied (a grid for
    /// searches that must keep out of such cells).
    pub fn restricted(&self, keep: impl Fn(usize) -> bool) -> Self {
        let classes: Vec<CellClass> = self
            .classes
            .iter()
            .enumerate()
            .map(|(i, class)| match class {
                CellClass::Free if !keep(i) => CellClass::Occupied,
                other => *other,
            })
            .collect();
        self.with_classes(classes)
    }

    /// True when (x, y) is a boundary cell: occupied, with a free 8-neighbour.
    pub fn is_boundary(&self, x: i32, y: i32) -> bool {
        self.class(x, y) == CellClass::Occupied && self.has_neighbour(x, y, CellClass::Free)
    }

    /// True when any 8-neighbour of (x, y) has class `class`.
    pub fn has_neighbour(&self, x: i32, y: i32, class: CellClass) -> bool {
        NEIGHBOURS_8
            .iter()
            .any(|(dx, dy)| self.class(x + dx, y + dy) == class)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use tapmap_schemas::Pose2D;

    #[test]
    fn graded_cells_are_thresholded_not_compared_with_zero() {
        let grid =
            OccupancyGrid::new(0, 0.1, 5, 1, Pose2D::default(), vec![0, 12, 50, 70, -1]).unwrap();
        let classified = ClassifiedGrid::new(&grid, Thresholds::default());
        let classes: Vec<_> = (0..5).map(|x| classified.class(x, 0)).collect();
        use CellClass::*;
        assert_eq!(classes, vec![Free, Free, Unknown, Occupied, Unknown]);
        assert_eq!(classified.class(-1, 0), Unknown);
    }

    #[test]
    fn coarsening_takes_the_highest_class_of_each_block() {
        let cells: Vec<i8> = (0..7 * 5)
            .map(|i| [0, -1, 100, 0, 0, -1, 50][i % 7])
            .collect();
        let grid = OccupancyGrid::new(0, 0.1, 7, 5, Pose2D::default(), cells).unwrap();
        let classified = ClassifiedGrid::new(&grid, Thresholds::default());
        for factor in 1..=4i32 {
            let coarse = classified.coarsened_by_max(factor as u32);
            let side = |n: u32| (n as i32 + factor - 1) / factor;
            assert_eq!(
                (coarse.width as i32, coarse.height as i32),
                (side(7), side(5))
            );
            for by in 0..coarse.height as i32 {
                for bx in 0..coarse.width as i32 {
                    // Off-grid cells read as unknown, the lowest class: they never win.
                    let expected = (0..factor)
                        .flat_map(|dy| (0..factor).map(move |dx| (dx, dy)))
                        .map(|(dx, dy)| classified.class(bx * factor + dx, by * factor + dy))
                        .max_by_key(|c| *c as u8)
                        .unwrap();
                    assert_eq!(
                        coarse.class(bx, by),
                        expected,
                        "factor {factor} ({bx}, {by})"
                    );
                }
            }
        }
    }
}
