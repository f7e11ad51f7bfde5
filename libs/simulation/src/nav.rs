//! Navigation on the map the robot has built (not the world it cannot see): A* over cells kept
//! clear of obstacles by the robot's radius (unknown space passable but dearer, as navfn's
//! `allow_unknown`), then the path pulled straight where the map allows (line of sight). The
//! simulation replans every half metre on the map as it grows, as move_base does.

use tapmap_planning::fit::RobotFit;
use tapmap_schemas::{OccupancyGrid, Point2};

use crate::{
    grid_astar::{astar, SearchScratch, NEIGHBOURS},
    raster::traverse,
    slam::CellRect,
    world::solid_distance,
};

/// Occupancy at or above this is an obstacle, at or below `FREE_MAX` free (never `== 0`).
const OCCUPIED_MIN: i8 = 65;
const FREE_MAX: i8 = 25;

/// The robot's footprint: the planner's own model ([`tapmap_planning::fit`]), so that what the
/// planner offers, this navigation can reach.
pub type PathParams = RobotFit;

/// The map prepared for planning: free cells and their clearance from obstacles.
#[derive(Debug, Clone, PartialEq)]
pub struct NavMap {
    width: i64,
    height: i64,
    res: f64,
    origin: Point2,
    /// 0 free, 1 unknown (passable, as navfn's allow_unknown), 2 occupied.
    class: Vec<u8>,
    clearance_m: Vec<f64>,
    /// Where the robot bumped into something the map does not show (a real base's bumper
    /// layer in its costmap): points in the map frame whose cells stay blocked whatever the
    /// map says, and those cells.
    bumps: Vec<Point2>,
    bumped: Vec<bool>,
    /// The A* search's arrays, reused by every plan on this map.
    search: SearchScratch,
}

/// One trip's ends, how near an obstacle the robot stands at its start, and how far from the
/// start the start's looser clearance holds ([`RobotFit::start_near_m`]).
struct Trip<'a> {
    start: Point2,
    goal: Point2,
    start_clearance_m: f64,
    start_near_m: f64,
    fit: &'a PathParams,
}

const FREE: u8 = 0;
const UNKNOWN: u8 = 1;
const BLOCKED: u8 = 2;

/// How far clearance is measured, metres: beyond it every cell is as clear as any (the robot's
/// radius and the near-goal allowance are well under it).
const CLEARANCE_CAP_M: f64 = 1.0;

fn class_of(cell: i8) -> u8 {
    if (0..=FREE_MAX).contains(&cell) {
        FREE
    } else if cell >= OCCUPIED_MIN {
        BLOCKED
    } else {
        UNKNOWN
    }
}

impl NavMap {
    pub fn new(grid: &OccupancyGrid) -> Self {
        let cells: Vec<i8> = grid.cells_i8().collect();
        Self::from_cells(
            grid.width,
            grid.height,
            grid.resolution_m as f64,
            grid.origin.position(),
            &cells,
        )
    }

    /// The map of `cells` (row by row, `width` x `height`, occupancy −1 or 0–100).
    pub fn from_cells(width: u32, height: u32, res: f64, origin: Point2, cells: &[i8]) -> Self {
        let class = cells.iter().map(|c| class_of(*c)).collect();
        let clearance_m = solid_distance(
            width,
            height,
            res,
            |i| cells[i] >= OCCUPIED_MIN,
            CLEARANCE_CAP_M,
        );
        Self {
            width: width as i64,
            height: height as i64,
            res,
            origin,
            class,
            clearance_m,
            bumps: Vec::new(),
            bumped: vec![false; cells.len()],
            search: SearchScratch::default(),
        }
    }

    /// Blocks the cell at `at` (map frame), where the robot bumped into something `cells` (the
    /// map it was built from) does not show, for every trip until [`Self::clear_bumps`].
    pub fn mark_bump(&mut self, cells: &[i8], at: Point2) {
        let (x, y) = self.cell_of(at);
        let Some(index) = self.index((x, y)) else {
            return;
        };
        if !self.bumped[index] {
            self.bumped[index] = true;
            self.bumps.push(at);
            self.update(cells, CellRect::cell(x as u32, y as u32));
        }
    }

    /// Unblocks every bump's cell ([`Self::mark_bump`]): `cells` decide them again.
    pub fn clear_bumps(&mut self, cells: &[i8]) {
        for at in std::mem::take(&mut self.bumps) {
            let (x, y) = self.cell_of(at);
            if let Some(index) = self.index((x, y)) {
                self.bumped[index] = false;
                self.update(cells, CellRect::cell(x as u32, y as u32));
            }
        }
    }

    /// Where the robot bumped ([`Self::mark_bump`]), oldest first.
    pub fn bumps(&self) -> &[Point2] {
        &self.bumps
    }

    /// Takes in `cells` where they changed: only inside `changed`, whose clearance (and that
    /// of cells within the clearance's reach of it) is measured again on a window around it.
    /// The result is the same, bit for bit, as [`from_cells`](Self::from_cells) on the new
    /// cells with the bumps marked as occupied cells: a cell's capped clearance depends only on
    /// cells within the cap, and the chamfer transform's shortest paths stay in the box between
    /// a cell and its nearest obstacle.
    pub fn update(&mut self, cells: &[i8], changed: CellRect) {
        let (width, height) = (self.width as u32, self.height as u32);
        if cells.len() != self.class.len() || changed.x_max >= width || changed.y_max >= height {
            let bumps = std::mem::take(&mut self.bumps);
            *self = Self::from_cells(width, height, self.res, self.origin, cells);
            for at in bumps {
                self.mark_bump(cells, at);
            }
            return;
        }
        let w = width as usize;
        for y in changed.y_min..=changed.y_max {
            let row = y as usize * w;
            for x in changed.x_min as usize..=changed.x_max as usize {
                let i = row + x;
                self.class[i] = if self.bumped[i] {
                    BLOCKED
                } else {
                    class_of(cells[i])
                };
            }
        }
        let bumped = &self.bumped;
        let reach = (CLEARANCE_CAP_M / self.res).ceil() as u32 + 1;
        let affected = changed.grown(reach, width, height);
        let window = affected.grown(reach, width, height);
        let (ww, wx, wy) = (
            window.width() as usize,
            window.x_min as usize,
            window.y_min as usize,
        );
        let clearance = solid_distance(
            window.width(),
            window.height(),
            self.res,
            |i| {
                let cell = (wy + i / ww) * w + wx + i % ww;
                cells[cell] >= OCCUPIED_MIN || bumped[cell]
            },
            CLEARANCE_CAP_M,
        );
        for y in affected.y_min as usize..=affected.y_max as usize {
            let from = (y - wy) * ww + affected.x_min as usize - wx;
            let to = y * w + affected.x_min as usize;
            let n = affected.width() as usize;
            self.clearance_m[to..to + n].copy_from_slice(&clearance[from..from + n]);
        }
    }

    fn index(&self, (x, y): (i64, i64)) -> Option<usize> {
        (x >= 0 && y >= 0 && x < self.width && y < self.height)
            .then(|| (y * self.width + x) as usize)
    }

    pub fn cell_of(&self, p: Point2) -> (i64, i64) {
        (
            ((p.x_m - self.origin.x_m) / self.res).floor() as i64,
            ((p.y_m - self.origin.y_m) / self.res).floor() as i64,
        )
    }

    pub fn centre(&self, (x, y): (i64, i64)) -> Point2 {
        Point2::new(
            self.origin.x_m + (x as f64 + 0.5) * self.res,
            self.origin.y_m + (y as f64 + 0.5) * self.res,
        )
    }

    /// Whether the robot may stand on `cell` on `trip`: not occupied, and clear of obstacles
    /// by the robot's radius (less near the start and the goal).
    fn passable(&self, cell: (i64, i64), trip: &Trip) -> bool {
        let Some(i) = self.index(cell) else {
            return false;
        };
        if self.class[i] == BLOCKED {
            return false;
        }
        let clearance_m = self.clearance_m[i];
        let p = trip.fit;
        // Most cells are decided by their clearance alone: the distances to the trip's ends
        // (two square roots) are worked out only for a cell that is passable near them but not
        // elsewhere.
        let anywhere = p.passable(clearance_m, false);
        let near_start = p.passable_near_start(clearance_m, trip.start_clearance_m);
        let near_goal = p.passable(clearance_m, true);
        if anywhere || !(near_start || near_goal) {
            return anywhere;
        }
        let at = self.centre(cell);
        (near_start && at.distance_to(&trip.start) < trip.start_near_m)
            || (near_goal && at.distance_to(&trip.goal) < p.near_m)
    }

    /// The nearest passable cell to the trip's goal within `tolerance_m`.
    fn snap(&self, trip: &Trip, tolerance_m: f64) -> Option<(i64, i64)> {
        let goal = trip.goal;
        let (gx, gy) = self.cell_of(goal);
        let r = (tolerance_m / self.res).ceil() as i64;
        let mut best: Option<(f64, (i64, i64))> = None;
        for dy in -r..=r {
            for dx in -r..=r {
                let cell = (gx + dx, gy + dy);
                let d = self.centre(cell).distance_to(&goal);
                if (dx, dy) != (0, 0) && d > tolerance_m {
                    continue;
                }
                if self.passable(cell, trip) && best.is_none_or(|(b, _)| d < b) {
                    best = Some((d, cell));
                }
            }
        }
        best.map(|(_, cell)| cell)
    }

    fn line_clear(&self, a: Point2, b: Point2, trip: &Trip) -> bool {
        let length = a.distance_to(&b);
        if length < 1e-9 {
            return true;
        }
        let direction = Point2::new((b.x_m - a.x_m) / length, (b.y_m - a.y_m) / length);
        let mut clear = true;
        traverse(self.origin, self.res, a, direction, length, |x, y, _| {
            clear = self.passable((x, y), trip);
            clear
        });
        clear
    }

    /// Waypoints from `start` to (near) `goal`, the start excluded; `Err` says why there is none.
    ///
    /// When the usual rule finds no way, the robot is taken as boxed in (the way it came in
    /// counts as a way out, [`RobotFit::start_near_m`]), as the planner does before it gives
    /// up, so that whatever the planner offers, the navigation finds.
    pub fn plan(
        &self,
        start: Point2,
        goal: Point2,
        tolerance_m: f64,
        p: &PathParams,
    ) -> Result<Vec<Point2>, String> {
        let start_cell = self.cell_of(start);
        let Some(start_index) = self.index(start_cell) else {
            return Err("the robot is outside the map".into());
        };
        let start_clearance_m = self.clearance_m[start_index];
        let trip = |boxed_in: bool| Trip {
            start,
            goal,
            start_clearance_m,
            start_near_m: p.start_near_m(start_clearance_m, boxed_in),
            fit: p,
        };
        let (usual, boxed_in) = (trip(false), trip(true));
        self.plan_trip(start_index, tolerance_m, &usual)
            .or_else(|reason| {
                if boxed_in.start_near_m > usual.start_near_m {
                    self.plan_trip(start_index, tolerance_m, &boxed_in)
                        .map_err(|_| reason)
                } else {
                    Err(reason)
                }
            })
    }

    /// [`Self::plan`] on one rule for the trip's start.
    fn plan_trip(
        &self,
        start_index: usize,
        tolerance_m: f64,
        trip: &Trip,
    ) -> Result<Vec<Point2>, String> {
        let (start, goal) = (trip.start, trip.goal);
        let goal_cell = self
            .snap(trip, tolerance_m.max(self.res * 0.5))
            .ok_or_else(|| {
                format!(
                    "no free cell clear of obstacles within {tolerance_m:.2} m of the goal \
                     ({:.2}, {:.2})",
                    goal.x_m, goal.y_m
                )
            })?;
        let diagonal = (self.res * std::f64::consts::SQRT_2 * 1000.0).round() as u64;
        let straight = (self.res * 1000.0).round() as u64;
        let width = self.width;
        let goal_index = (goal_cell.1 * width + goal_cell.0) as usize;
        let found = astar(
            &self.search,
            self.class.len(),
            start_index,
            goal_index,
            |index, push| {
                let (x, y) = (index as i64 % width, index as i64 / width);
                for (dx, dy) in NEIGHBOURS {
                    let cell = (x + dx, y + dy);
                    if self.passable(cell, trip) {
                        let step = if dx != 0 && dy != 0 {
                            diagonal
                        } else {
                            straight
                        };
                        // `passable` checked that the cell is on the map.
                        let next = (cell.1 * width + cell.0) as usize;
                        // Unknown space is passable but dearer: known free space first.
                        let unknown = self.class[next] == UNKNOWN;
                        push(next, if unknown { step * 3 } else { step });
                    }
                }
            },
            |index| {
                let (x, y) = (index as i64 % width, index as i64 / width);
                let (ax, ay) = ((x - goal_cell.0).abs(), (y - goal_cell.1).abs());
                let (lo, hi) = (ax.min(ay) as u64, ax.max(ay) as u64);
                lo * diagonal + (hi - lo) * straight
            },
        );
        let Some((cells, _)) = found else {
            return Err(format!(
                "no path to ({:.2}, {:.2}) clear of obstacles",
                goal.x_m, goal.y_m
            ));
        };
        let cells: Vec<(i64, i64)> = cells
            .into_iter()
            .map(|index| (index as i64 % width, index as i64 / width))
            .collect();
        // The exact goal when it is the snapped cell's own point, else the cell's centre.
        let end = if self.cell_of(goal) == goal_cell {
            goal
        } else {
            self.centre(goal_cell)
        };
        let mut points: Vec<Point2> = cells.iter().skip(1).map(|c| self.centre(*c)).collect();
        if let Some(last) = points.last_mut() {
            *last = end;
        } else if start.distance_to(&end) > 1e-9 {
            points.push(end);
        }
        // Pull the path straight: from each kept point, jump to the farthest one in sight.
        let mut pulled = Vec::new();
        let mut from = start;
        let mut i = 0;
        while i < points.len() {
            let mut j = points.len() - 1;
            while j > i && !self.line_clear(from, points[j], trip) {
                j -= 1;
            }
            pulled.push(points[j]);
            from = points[j];
            i = j + 1;
        }
        Ok(pulled)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use tapmap_schemas::Pose2D;

    /// A 6 m x 3 m free map at 0.05 m with a wall across x = 3 m except a 1 m gap at the top.
    fn map_with_gap() -> OccupancyGrid {
        let (w, h) = (120u32, 60u32);
        let mut cells = vec![0i8; (w * h) as usize];
        for y in 0..40 {
            cells[(y * w + 60) as usize] = 100;
        }
        OccupancyGrid::new(0, 0.05, w, h, Pose2D::default(), cells).unwrap()
    }

    #[test]
    fn the_path_goes_round_the_wall_through_the_gap() {
        let map = NavMap::new(&map_with_gap());
        let params = PathParams::default();
        let path = map
            .plan(Point2::new(1.0, 0.5), Point2::new(5.0, 0.5), 0.05, &params)
            .unwrap();
        assert_eq!(*path.last().unwrap(), Point2::new(5.0, 0.5));
        // Through the gap: some waypoint above the wall's end (y = 2 m) plus the radius.
        assert!(path.iter().any(|p| p.y_m > 2.15), "{path:?}");
        // Straight lines, not cell-by-cell steps.
        assert!(path.len() <= 4, "{path:?}");
    }

    #[test]
    fn a_robot_standing_closer_to_an_obstacle_than_allowed_can_still_move_away() {
        // A wall cell 5 cm beside the robot (its belief was off, or the map grew it): every
        // neighbouring cell is closer to it than a trip's end may be, yet the robot must be
        // able to leave, as it can in the world. Also from a start the map calls occupied.
        let (w, h) = (120u32, 60u32);
        let mut cells = vec![0i8; (w * h) as usize];
        for y in 20..40 {
            cells[(y * w + 61) as usize] = 100;
        }
        cells[(30 * w + 40) as usize] = 100;
        let map =
            NavMap::new(&OccupancyGrid::new(0, 0.05, w, h, Pose2D::default(), cells).unwrap());
        let params = PathParams::default();
        for start in [Point2::new(3.025, 1.525), Point2::new(2.025, 1.525)] {
            let path = map
                .plan(start, Point2::new(1.0, 0.5), 0.05, &params)
                .unwrap_or_else(|err| panic!("from {start:?}: {err}"));
            assert_eq!(*path.last().unwrap(), Point2::new(1.0, 0.5));
        }
    }

    #[test]
    fn a_robot_in_a_pocket_it_does_not_fit_leaves_the_way_it_came() {
        // A dead-end passage 0.3 m wide (clearance 0.15 m at its middle, less than the robot's
        // radius) and 1.5 m long off a room: the robot came in near a goal. Leaving,
        // the looser clearance holds for the passage's length, not only near_m.
        let (w, h) = (80u32, 60u32);
        let mut cells = vec![0i8; (w * h) as usize];
        for y in 0..h {
            for x in 0..30 {
                if !(10..=15).contains(&y) || x == 0 {
                    cells[(y * w + x) as usize] = 100;
                }
            }
        }
        let map =
            NavMap::new(&OccupancyGrid::new(0, 0.05, w, h, Pose2D::default(), cells).unwrap());
        let (start, goal) = (Point2::new(0.325, 0.675), Point2::new(3.0, 1.5));
        let params = PathParams::default();
        let path = map.plan(start, goal, 0.05, &params).unwrap();
        assert_eq!(*path.last().unwrap(), goal);
        // Without the escape allowance it is trapped.
        let trapped = PathParams {
            escape_m: params.near_m,
            ..params
        };
        assert!(map.plan(start, goal, 0.05, &trapped).is_err());
    }

    #[test]
    fn a_robot_where_it_fits_ringed_by_a_passage_it_does_not_leaves_by_the_passage() {
        // A 1 m room whose only way out is a passage 0.3 m wide (clearance 0.15 m: narrower
        // than the robot's radius, wider than a trip's end may come) and 0.6 m long; the robot
        // stands in the room's middle, where it fits, more than near_m from the passage (it
        // came in near a goal, and its estimate or the map has moved since). The usual rule
        // finds no way; taken as boxed in, it leaves by the passage.
        let (w, h) = (80u32, 60u32);
        let mut cells = vec![0i8; (w * h) as usize];
        for y in 0..h {
            for x in 0..33 {
                let room = (1..21).contains(&x) && (20..40).contains(&y);
                let passage = (21..33).contains(&x) && (27..33).contains(&y);
                if !(room || passage) {
                    cells[(y * w + x) as usize] = 100;
                }
            }
        }
        let map =
            NavMap::new(&OccupancyGrid::new(0, 0.05, w, h, Pose2D::default(), cells).unwrap());
        let (start, goal) = (Point2::new(0.525, 1.525), Point2::new(3.0, 1.5));
        let params = PathParams::default();
        let path = map.plan(start, goal, 0.05, &params).unwrap();
        assert_eq!(*path.last().unwrap(), goal);
        // The start fits and the passage begins beyond near_m: only the boxed-in rule, whose
        // reach is escape_m, finds the way.
        assert!(map.clearance_m[map.index(map.cell_of(start)).unwrap()] > params.radius_m);
        let trapped = PathParams {
            escape_m: params.near_m,
            ..params
        };
        assert!(map.plan(start, goal, 0.05, &trapped).is_err());
    }

    #[test]
    fn a_bump_blocks_its_cell_through_updates_of_the_map() {
        // A bump in the open: the cell is blocked and the clearance around it drops, as for a
        // wall cell; the map brought up to date there (the SLAM calls it free again), or
        // rebuilt for a new size, keeps it; and the result equals the map built with that
        // wall cell, clearance bit for bit.
        let grid = map_with_gap();
        let cells: Vec<i8> = grid.cells_i8().collect();
        let mut map = NavMap::new(&grid);
        let bump = Point2::new(1.525, 2.025);
        map.mark_bump(&cells, bump);
        map.mark_bump(&cells, bump);
        assert_eq!(map.bumps(), &[bump]);
        let mut walled = cells.clone();
        let (x, y) = map.cell_of(bump);
        walled[(y * map.width + x) as usize] = 100;
        let expected =
            NavMap::new(&OccupancyGrid::new(0, 0.05, 120, 60, Pose2D::default(), walled).unwrap());
        assert_eq!(map.class, expected.class);
        assert_eq!(map.clearance_m, expected.clearance_m);
        map.update(&cells, CellRect::cell(x as u32, y as u32));
        assert_eq!(map.class, expected.class);
        assert_eq!(map.clearance_m, expected.clearance_m);
        let params = PathParams::default();
        let path = map
            .plan(
                Point2::new(1.0, 2.025),
                Point2::new(2.0, 2.025),
                0.05,
                &params,
            )
            .unwrap();
        assert!(
            path.iter().all(|p| p.distance_to(&bump) > params.radius_m),
            "round the bump: {path:?}"
        );
        // Cleared, the map is the map again.
        map.clear_bumps(&cells);
        let fresh = NavMap::new(&grid);
        assert!(map.bumps().is_empty());
        assert_eq!(map.class, fresh.class);
        assert_eq!(map.clearance_m, fresh.clearance_m);
    }

    #[test]
    fn unreachable_goals_are_refused_with_a_reason() {
        let map = NavMap::new(&map_with_gap());
        let params = PathParams::default();
        // Inside the wall, with no free cell within the tolerance.
        let err = map
            .plan(Point2::new(1.0, 0.5), Point2::new(3.02, 1.0), 0.05, &params)
            .unwrap_err();
        assert!(err.contains("no free cell"), "{err}");
        // Outside the map.
        let err = map
            .plan(Point2::new(-1.0, 0.5), Point2::new(5.0, 0.5), 0.05, &params)
            .unwrap_err();
        assert!(err.contains("outside"), "{err}");
    }

    #[test]
    fn a_map_brought_up_to_date_where_it_changed_equals_one_built_afresh() {
        // Random maps, then random patches of change (walls appear, cells clear, unknown
        // turns free), near the edges too; after each, the updated map must equal a new one
        // bit for bit (clearances included).
        let mut state = 0x9e37_79b9_7f4a_7c15u64;
        let mut next = move |n: u32| {
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            (state % n as u64) as u32
        };
        // Walls one cell in `sparse`: sparse maps have cells a metre and more from any wall.
        for (w, h, res, sparse) in [
            (90u32, 70u32, 0.05, 10u32),
            (160, 45, 0.05, 400),
            (64, 64, 0.1, 50),
            (33, 120, 0.025, 2000),
            (120, 120, 0.05, 3000),
        ] {
            let mut cells: Vec<i8> = (0..w * h)
                .map(|_| match next(sparse) {
                    0 => 100,
                    1..=3 => -1,
                    _ => 0,
                })
                .collect();
            let mut map = NavMap::from_cells(w, h, res, Point2::new(-1.0, 2.0), &cells);
            for _ in 0..40 {
                let (x0, y0) = (next(w), next(h));
                let (x1, y1) = ((x0 + next(12)).min(w - 1), (y0 + next(12)).min(h - 1));
                let mut changed = None::<CellRect>;
                for y in y0..=y1 {
                    for x in x0..=x1 {
                        if next(3) == 0 {
                            cells[(y * w + x) as usize] = [100, 0, 0, -1, 50][next(5) as usize];
                            changed =
                                Some(changed.map_or(CellRect::cell(x, y), |r| r.including(x, y)));
                        }
                    }
                }
                if let Some(changed) = changed {
                    map.update(&cells, changed);
                }
                let fresh = NavMap::from_cells(w, h, res, Point2::new(-1.0, 2.0), &cells);
                assert!(
                    map == fresh,
                    "{w} x {h}: the updated map differs after a change in {changed:?}"
                );
            }
        }
    }
}
