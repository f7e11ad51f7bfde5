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
    /// The trinary value of every cell, kept as each cell changes: the map is read at every leg
    /// of a drive, and must not cost a pass over the whole of it each time.
    trinary: Vec<i8>,
    /// The cells whose trinary value changed since [`take_changed`](Self::take_changed).
    changed: Option<CellRect>,
    /// The cells of one beam (kept to save an allocation per beam).
    beam: Vec<(i64, i64)>,
}

/// A rectangle of cells, bounds included.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct CellRect {
    pub x_min: u32,
    pub y_min: u32,
    pub x_max: u32,
    pub y_max: u32,
}

impl CellRect {
    pub fn cell(x: u32, y: u32) -> Self {
        Self {
            x_min: x,
            y_min: y,
            x_max: x,
            y_max: y,
        }
    }

    pub fn including(self, x: u32, y: u32) -> Self {
        Self {
            x_min: self.x_min.min(x),
            y_min: self.y_min.min(y),
            x_max: self.x_max.max(x),
            y_max: self.y_max.max(y),
        }
    }

    /// Grown by `by` cells on every side, kept within a `width` x `height` grid.
    pub fn grown(self, by: u32, width: u32, height: u32) -> Self {
        Self {
            x_min: self.x_min.saturating_sub(by),
            y_min: self.y_min.saturating_sub(by),
            x_max: self.x_max.saturating_add(by).min(width.saturating_sub(1)),
            y_max: self.y_max.saturating_add(by).min(height.saturating_sub(1)),
        }
    }

    pub fn width(&self) -> u32 {
        self.x_max - self.x_min + 1
    }

    pub fn height(&self) -> u32 {
        self.y_max - self.y_min + 1
    }
}

/// GMapping's trinary value of a cell, from its probability.
fn trinary_by_probability(log_odds: f32, seen: bool) -> i8 {
    if !seen {
        return -1;
    }
    let p = 1.0 - 1.0 / (1.0 + log_odds.exp());
    if p >= P_OCCUPIED {
        100
    } else if p <= P_FREE {
        0
    } else {
        -1
    }
}

/// The log-odds at and above which a cell is occupied, and at and below which it is free: the
/// thresholds of [`trinary_by_probability`] found on the f32 line itself (the probability grows
/// with the log-odds), so comparing with them gives its answer exactly, with no `exp` per cell.
fn log_odds_thresholds() -> (f32, f32) {
    static THRESHOLDS: std::sync::OnceLock<(f32, f32)> = std::sync::OnceLock::new();
    *THRESHOLDS.get_or_init(|| {
        // The first f32 in (lo, hi] where `holds` turns true, `holds(lo)` false, `holds(hi)` true.
        let first_true = |mut lo: f32, mut hi: f32, holds: &dyn Fn(f32) -> bool| loop {
            let mid = lo + (hi - lo) / 2.0;
            if mid <= lo || mid >= hi {
                return hi;
            }
            if holds(mid) {
                hi = mid;
            } else {
                lo = mid;
            }
        };
        let occupied_from = first_true(-10.0, 10.0, &|l| trinary_by_probability(l, true) == 100);
        let not_free_from = first_true(-10.0, 10.0, &|l| trinary_by_probability(l, true) != 0);
        (occupied_from, not_free_from)
    })
}

/// GMapping's trinary value of a cell.
fn trinary(log_odds: f32, seen: bool) -> i8 {
    let (occupied_from, not_free_from) = log_odds_thresholds();
    if !seen {
        -1
    } else if log_odds >= occupied_from {
        100
    } else if log_odds < not_free_from {
        0
    } else {
        -1
    }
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
            trinary: vec![-1; n],
            changed: None,
            beam: Vec::new(),
        }
    }

    fn index(&self, x: i64, y: i64) -> Option<usize> {
        (x >= 0 && y >= 0 && x < self.width as i64 && y < self.height as i64)
            .then(|| y as usize * self.width as usize + x as usize)
    }

    fn add(&mut self, x: i64, y: i64, delta: f32) {
        if let Some(i) = self.index(x, y) {
            let log_odds = (self.log_odds[i] + delta).clamp(L_MIN, L_MAX);
            self.log_odds[i] = log_odds;
            self.seen[i] = true;
            let value = trinary(log_odds, true);
            if value != self.trinary[i] {
                self.trinary[i] = value;
                // In the grid: `index` checked it.
                let (x, y) = (x as u32, y as u32);
                self.changed = Some(match self.changed {
                    Some(rect) => rect.including(x, y),
                    None => CellRect::cell(x, y),
                });
            }
        }
    }

    /// The trinary value of every cell, row by row (−1 unknown, 0 free, 100 occupied).
    pub fn trinary_cells(&self) -> &[i8] {
        &self.trinary
    }

    /// The cells whose trinary value changed since the last call (`None`: none did).
    pub fn take_changed(&mut self) -> Option<CellRect> {
        self.changed.take()
    }

    /// The log-odds and seen flags of every cell (for a snapshot).
    pub(crate) fn cells(&self) -> (&[f32], &[bool]) {
        (&self.log_odds, &self.seen)
    }

    /// Puts back cells taken with [`cells`](Self::cells); the caller checks the lengths.
    pub(crate) fn restore_cells(&mut self, log_odds: Vec<f32>, seen: Vec<bool>) {
        if log_odds.len() == self.log_odds.len() && seen.len() == self.seen.len() {
            self.trinary = log_odds
                .iter()
                .zip(&seen)
                .map(|(l, seen)| trinary(*l, *seen))
                .collect();
            self.log_odds = log_odds;
            self.seen = seen;
            self.changed = (self.width > 0 && self.height > 0).then(|| CellRect {
                x_min: 0,
                y_min: 0,
                x_max: self.width - 1,
                y_max: self.height - 1,
            });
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
            let mut cells = std::mem::take(&mut self.beam);
            cells.clear();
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
            for (x, y) in cells.iter().copied() {
                self.add(x, y, L_FREE);
            }
            self.beam = cells;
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
        let origin = Pose2D::new(self.origin.x_m, self.origin.y_m, 0.0);
        // The cells' count is the mapper's own width x height.
        OccupancyGrid::new(
            stamp_ns,
            self.resolution_m as f32,
            self.width,
            self.height,
            origin,
            self.trinary.clone(),
        )
        .unwrap_or_else(|_| {
            OccupancyGrid::unknown(
                stamp_ns,
                self.resolution_m as f32,
                self.width,
                self.height,
                origin,
            )
        })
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

    #[test]
    fn the_kept_cells_and_their_changed_box_follow_every_sweep() {
        let (w, h) = (80u32, 50u32);
        let world = World::walled_room(0.05, w, h, Material::Wall, Pose2D::new(1.0, 1.0, 0.0));
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(5);
        let mut mapper = OccupancyMapper::new(0.05, world.origin, w, h);
        let mut before = mapper.trinary_cells().to_vec();
        for (k, (x, y)) in [(1.0, 1.0), (1.2, 1.1), (3.0, 1.5), (3.0, 1.5), (2.0, 0.6)]
            .into_iter()
            .enumerate()
        {
            let at = Pose2D::new(x, y, 0.3 * k as f64);
            let sweep = scan(&world, at, LidarParams::default(), k as u64, &mut rng);
            mapper.insert(&sweep, at);
            let (log_odds, seen) = mapper.cells();
            let recomputed: Vec<i8> = log_odds
                .iter()
                .zip(seen)
                .map(|(l, s)| trinary(*l, *s))
                .collect();
            assert_eq!(mapper.trinary_cells(), recomputed.as_slice());
            assert_eq!(mapper.to_grid(1).cells_i8().collect::<Vec<_>>(), recomputed);
            let changed = mapper.take_changed();
            let mut differing = 0;
            for (i, (old, new)) in before.iter().zip(&recomputed).enumerate() {
                if old != new {
                    differing += 1;
                    let (x, y) = (i as u32 % w, i as u32 / w);
                    let rect = changed.unwrap_or_else(|| panic!("cell ({x}, {y}) changed, no box"));
                    assert!(
                        (rect.x_min..=rect.x_max).contains(&x)
                            && (rect.y_min..=rect.y_max).contains(&y),
                        "cell ({x}, {y}) changed outside {rect:?}"
                    );
                }
            }
            assert!(k > 0 || differing > 1000, "the first sweep maps the room");
            before = recomputed;
        }
        assert_eq!(mapper.take_changed(), None, "taken: nothing changed since");
    }

    #[test]
    fn the_thresholds_give_what_the_probability_gives() {
        // Every log-odds the mapper can hold is in [L_MIN, L_MAX]; sweep it densely, and every
        // f32 within a thousand steps of each threshold.
        let check = |l: f32| {
            assert_eq!(
                trinary(l, true),
                trinary_by_probability(l, true),
                "log-odds {l}"
            );
        };
        for k in 0..=200_000 {
            check(L_MIN + (L_MAX - L_MIN) * k as f32 / 200_000.0);
        }
        let (occupied_from, not_free_from) = log_odds_thresholds();
        for threshold in [occupied_from, not_free_from] {
            let bits = threshold.to_bits() as i64;
            for d in -1000..=1000i64 {
                check(f32::from_bits((bits + d) as u32));
            }
        }
        assert_eq!(trinary(3.0, false), -1);
    }
}
