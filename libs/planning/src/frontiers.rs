//! Frontier exploration (Yamauchi 1997), chosen the way explore_lite does, by path distance.
//!
//! A frontier cell is a free cell with an unknown 4-neighbour; frontiers are 8-connected
//! clusters of at least `min_cells`. The goal is the frontier with the lowest cost
//! `potential_scale · path_distance − gain_scale · size` (explore_lite's cost, with the path
//! through free space instead of a straight line), and within it the cell nearest the robot.
//! Frontiers no path reaches, and those near a blacklisted goal (one the robot failed to reach),
//! are skipped; exploration is complete when none is left.

use std::collections::VecDeque;

use tapmap_schemas::{Point2, Pose2D};

use crate::{
    grid::{CellClass, ClassifiedGrid, NEIGHBOURS_8},
    paths::DistanceField,
};

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FrontierParams {
    pub min_cells: usize,
    pub potential_scale: f64,
    pub gain_scale: f64,
    /// A frontier with a cell this close to a blacklisted goal is skipped.
    pub blacklist_radius_m: f64,
}

impl Default for FrontierParams {
    fn default() -> Self {
        Self {
            min_cells: 10,
            potential_scale: 3.0,
            gain_scale: 1.0,
            blacklist_radius_m: 0.5,
        }
    }
}

#[derive(Debug, Clone, PartialEq)]
pub struct Frontier {
    pub cells: Vec<usize>,
    pub centroid: Point2,
    pub size_m: f64,
    /// Path distance from the robot to its nearest cell; `None` when unreachable.
    pub distance_m: Option<f64>,
    /// Its cell nearest the robot by path.
    pub nearest: Point2,
    pub cost: Option<f64>,
    pub blacklisted: bool,
}

#[derive(Debug, Clone, PartialEq)]
pub struct Exploration {
    pub frontiers: Vec<Frontier>,
    /// Index into `frontiers` of the chosen one, and the goal pose at its nearest cell facing
    /// its centroid; `None` when exploration is complete.
    pub goal: Option<(usize, Pose2D)>,
}

/// Finds the frontiers and chooses the next goal for a robot at `robot`.
pub fn explore(
    grid: &ClassifiedGrid,
    robot: Pose2D,
    params: FrontierParams,
    blacklist: &[Point2],
) -> Exploration {
    let field = grid
        .cell_of(robot.position())
        .map(|start| DistanceField::from_start(grid, start));
    explore_from(grid, field.as_ref(), params, blacklist)
}

/// [`explore`] with the robot's search already made (`None`: the robot is off the grid).
pub fn explore_from(
    grid: &ClassifiedGrid,
    robot_field: Option<&DistanceField>,
    params: FrontierParams,
    blacklist: &[Point2],
) -> Exploration {
    // Frontier cells, row by row (no division per cell): free with an unknown 4-neighbour
    // (off the grid counts as unknown).
    let (width, height) = (grid.width as i32, grid.height as i32);
    let classes = grid.classes();
    let row = width as usize;
    let mut frontier = vec![false; grid.len()];
    for y in 0..height as usize {
        let here = &classes[y * row..(y + 1) * row];
        let below = (y > 0).then(|| &classes[(y - 1) * row..y * row]);
        let above = (y + 1 < height as usize).then(|| &classes[(y + 1) * row..(y + 2) * row]);
        let out = &mut frontier[y * row..(y + 1) * row];
        for x in 0..row {
            if here[x] != CellClass::Free {
                continue;
            }
            let unknown = |c: Option<&CellClass>| c.is_none_or(|c| *c == CellClass::Unknown);
            // Written only where true: the zeroed array's other pages are never touched.
            if unknown(x.checked_sub(1).map(|l| &here[l]))
                || unknown(here.get(x + 1))
                || unknown(below.map(|r| &r[x]))
                || unknown(above.map(|r| &r[x]))
            {
                out[x] = true;
            }
        }
    }
    // A frontier cell's flag is cleared when its cluster takes it.
    let mut frontiers = Vec::new();
    for index in 0..grid.len() {
        if !frontier[index] {
            continue;
        }
        let mut cells = Vec::new();
        frontier[index] = false;
        let mut queue = VecDeque::from([index]);
        while let Some(cell) = queue.pop_front() {
            cells.push(cell);
            let (cx, cy) = grid.coords(cell);
            for (dx, dy) in NEIGHBOURS_8 {
                let (nx, ny) = (cx + dx, cy + dy);
                if nx < 0 || ny < 0 || nx >= width || ny >= height {
                    continue;
                }
                let next = grid.index(nx, ny);
                if frontier[next] {
                    frontier[next] = false;
                    queue.push_back(next);
                }
            }
        }
        if cells.len() < params.min_cells {
            continue;
        }
        let centre = |cell: usize| {
            let (x, y) = grid.coords(cell);
            grid.centre(x as f64, y as f64)
        };
        let (sum_x, sum_y) = cells.iter().fold((0.0, 0.0), |(sx, sy), c| {
            let p = centre(*c);
            (sx + p.x_m, sy + p.y_m)
        });
        let centroid = Point2::new(sum_x / cells.len() as f64, sum_y / cells.len() as f64);
        // The cell nearest the robot by path (the first of equals), and its distance.
        let (nearest_cell, distance_m) = match robot_field {
            Some(field) => cells.iter().fold((cells[0], None), |(best, best_m), cell| {
                match (field.metres(*cell), best_m) {
                    (Some(m), None) => (*cell, Some(m)),
                    (Some(m), Some(b)) if m < b => (*cell, Some(m)),
                    _ => (best, best_m),
                }
            }),
            None => (cells[0], None),
        };
        let size_m = cells.len() as f64 * grid.resolution_m;
        let blacklisted = blacklist.iter().any(|bad| {
            cells
                .iter()
                .any(|c| centre(*c).distance_to(bad) <= params.blacklist_radius_m)
        });
        frontiers.push(Frontier {
            cost: distance_m.map(|d| params.potential_scale * d - params.gain_scale * size_m),
            nearest: centre(nearest_cell),
            cells,
            centroid,
            size_m,
            distance_m,
            blacklisted,
        });
    }
    let goal = frontiers
        .iter()
        .enumerate()
        .filter(|(_, f)| !f.blacklisted)
        .filter_map(|(i, f)| f.cost.map(|c| (i, c)))
        .min_by(|a, b| a.1.total_cmp(&b.1))
        .map(|(i, _)| {
            let f = &frontiers[i];
            let yaw = (f.centroid.y_m - f.nearest.y_m).atan2(f.centroid.x_m - f.nearest.x_m);
            (i, Pose2D::new(f.nearest.x_m, f.nearest.y_m, yaw))
        });
    Exploration { frontiers, goal }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::boundary::tests::draw;

    #[test]
    fn the_nearest_reachable_frontier_is_chosen_and_blacklists_work() {
        // A corridor with unknown at both ends; the robot near the left end. A walled-off
        // pocket on the right with its own unknown edge is unreachable.
        let grid = draw(&[
            "##################################",
            "?...........................#...?",
            "?...........................#...?",
            "?...........................#...?",
            "##################################",
        ]);
        let params = FrontierParams {
            min_cells: 2,
            ..FrontierParams::default()
        };
        let robot = Pose2D::new(0.45, 0.25, 0.0);
        let exploration = explore(&grid, robot, params, &[]);
        assert_eq!(
            exploration.frontiers.len(),
            2,
            "left end and the pocket's edge"
        );
        let (index, goal) = exploration.goal.expect("a goal");
        assert!(goal.x_m < 0.2, "the left end: {goal:?}");
        assert!(exploration.frontiers[index].distance_m.is_some());
        assert!(
            exploration.frontiers.iter().any(|f| f.distance_m.is_none()),
            "the pocket is unreachable"
        );
        // Blacklisting the left end leaves only the unreachable pocket: complete.
        let exploration = explore(&grid, robot, params, &[goal.position()]);
        assert_eq!(exploration.goal, None);
    }

    #[test]
    fn a_closed_map_has_no_frontier() {
        let grid = draw(&["######", "#....#", "#....#", "######"]);
        let exploration = explore(
            &grid,
            Pose2D::new(0.25, 0.15, 0.0),
            FrontierParams::default(),
            &[],
        );
        assert!(exploration.frontiers.is_empty());
        assert_eq!(exploration.goal, None);
    }
}
