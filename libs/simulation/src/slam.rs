//! Occupancy mapping the way a SLAM does it: each beam lowers the log-odds of the cells it
//! passes and raises that of the cell it ends in; the output is GMapping's trinary grid
//! (−1 unknown, 0 free, 100 occupied).
//!
//! Scans are inserted at the pose the SLAM believes (the estimate, with its error), so a
//! localisation error blurs the map as it would on a robot.

use tapmap_schemas::{LaserScan, OccupancyGrid, Point2, Pose2D};

use crate::raster::traverse;

/// Log-odds added per observation, and the clamps (in the style of GMapping and OctoMap).
const L_FREE: f32 = -0.4;
const L_OCCUPIED: f32 = 0.85;
const L_MIN: f32 = -2.0;
const L_MAX: f32 = 3.5;
/// Probability thresholds of the trinary output.
const P_OCCUPIED: f32 = 0.65;
const P_FREE: f32 = 0.25;

#[derive(Debug, Clone)]
pub struct OccupancyMapper {
    pub resolution_m: f64,
    pub origin: Point2,
    pub width: u32,
    pub height: u32,
    log_odds: Vec<f32>,
    seen: Vec<bool>,
}

impl OccupancyMapper {
    pub fn new(resolution_m: f64, origin: Point2, width: u32, height: u32) -> Self {
        let n = width as usize * height as usize;
        Self {
            resolution_m,
            origin,
            width,
            height,
            log_odds: vec![0.0; n],
            seen: vec![false; n],
        }
    }

    fn index(&self, x: i64, y: i64) -> Option<usize> {
        (x >= 0 && y >= 0 && x < self.width as i64 && y < self.height as i64)
            .then(|| y as usize * self.width as usize + x as usize)
    }

    fn add(&mut self, x: i64, y: i64, delta: f32) {
        if let Some(i) = self.index(x, y) {
            self.log_odds[i] = (self.log_odds[i] + delta).clamp(L_MIN, L_MAX);
            self.seen[i] = true;
        }
    }

    /// The log-odds and seen flags of every cell (for a snapshot).
    pub(crate) fn cells(&self) -> (&[f32], &[bool]) {
        (&self.log_odds, &self.seen)
    }

    /// Puts back cells taken with [`cells`](Self::cells); the caller checks the lengths.
    pub(crate) fn restore_cells(&mut self, log_odds: Vec<f32>, seen: Vec<bool>) {
        if log_odds.len() == self.log_odds.len() && seen.len() == self.seen.len() {
            self.log_odds = log_odds;
            self.seen = seen;
        }
    }

    /// Inserts one sweep taken at `estimated` (the SLAM's pose of base_link).
    pub fn insert(&mut self, scan: &LaserScan, estimated: Pose2D) {
        let res = self.resolution_m;
        let from = estimated.position();
        for (i, range) in scan.ranges_m.iter().enumerate() {
            let angle = estimated.yaw_rad
                + scan.angle_min_rad as f64
                + i as f64 * scan.angle_increment_rad as f64;
            let (hit, length) = if range.is_finite() && *range <= scan.range_max_m {
                (true, *range as f64)
            } else {
                (false, scan.range_max_m as f64)
            };
            let direction = Point2::new(angle.cos(), angle.sin());
            // The beam ends on the obstacle's face: free space stops half a cell short of it,
            // the occupied mark goes a quarter of a cell past it, so noise of a few mm does not
            // put the mark in the free cell in front of the face.
            let free_to = if hit { length - res * 0.5 } else { length };
            let mut cells = Vec::new();
            traverse(
                self.origin,
                res,
                from,
                direction,
                free_to.max(0.0),
                |x, y, _| {
                    cells.push((x, y));
                    true
                },
            );
            for (x, y) in cells {
                self.add(x, y, L_FREE);
            }
            if hit {
                let end = Point2::new(
                    from.x_m + direction.x_m * (length + res * 0.25),
                    from.y_m + direction.y_m * (length + res * 0.25),
                );
                let x = ((end.x_m - self.origin.x_m) / res).floor() as i64;
                let y = ((end.y_m - self.origin.y_m) / res).floor() as i64;
                // Undo the free update this cell may have had from this very beam.
                self.add(x, y, L_OCCUPIED);
            }
        }
    }

    /// The map as a nav_msgs/OccupancyGrid.
    pub fn to_grid(&self, stamp_ns: u64) -> OccupancyGrid {
        let cells: Vec<i8> = self
            .log_odds
            .iter()
            .zip(&self.seen)
            .map(|(l, seen)| {
                if !seen {
                    return -1;
                }
                let p = 1.0 - 1.0 / (1.0 + l.exp());
                if p >= P_OCCUPIED {
                    100
                } else if p <= P_FREE {
                    0
                } else {
                    -1
                }
            })
            .collect();
        let mut grid = OccupancyGrid::unknown(
            stamp_ns,
            self.resolution_m as f32,
            self.width,
            self.height,
            Pose2D::new(self.origin.x_m, self.origin.y_m, 0.0),
        );
        // Row by row: no division per cell (this runs on the whole map at every leg of a drive).
        for (y, row) in cells.chunks_exact(self.width.max(1) as usize).enumerate() {
            for (x, value) in row.iter().enumerate() {
                if *value != -1 {
                    grid.set_cell(x as u32, y as u32, *value);
                }
            }
        }
        grid
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{
        lidar::{scan, LidarParams},
        world::World,
    };
    use rand::SeedableRng;
    use tapmap_schemas::Material;

    #[test]
    fn a_sweep_maps_free_space_and_the_walls_around_it() {
        // A 3 m x 2 m room with walls one cell thick, at 0.05 m.
        let (w, h) = (60u32, 40u32);
        let world = World::walled_room(0.05, w, h, Material::Wall, Pose2D::new(1.5, 1.0, 0.0));
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        let mut mapper = OccupancyMapper::new(0.05, world.origin, w, h);
        let sweep = scan(
            &world,
            world.start,
            LidarParams {
                beams: 720,
                ..LidarParams::default()
            },
            1,
            &mut rng,
        );
        mapper.insert(&sweep, world.start);
        mapper.insert(&sweep, world.start);
        let grid = mapper.to_grid(1);
        // The walls facing the robot are occupied, the room inside free.
        assert_eq!(grid.cell(30, 0), Some(100));
        assert_eq!(grid.cell(0, 20), Some(100));
        assert_eq!(grid.cell(59, 20), Some(100));
        assert_eq!(grid.cell(30, 20), Some(0));
        assert_eq!(grid.cell(5, 35), Some(0));
        let free = grid.cells_i8().filter(|c| *c == 0).count();
        assert!(free > (58 * 38) * 9 / 10, "{free} free cells");
    }
}
