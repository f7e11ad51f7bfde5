//! Frontier exploration (Yamauchi 1997), with the frontiers a robot can see and the one that
//! pays most for the trip.
//!
//! A frontier cell is a free cell with an unknown 4-neighbour that is *open*: no occupied cell
//! touches it. Unknown cells that touch an occupied one are the cells a SLAM left undecided
//! along a wall face (a LiDAR grazing the wall, localisation error blurring it) or behind a
//! gap in a wall line; driving to them shows nothing new, so they are not frontiers. Frontiers
//! are 8-connected clusters of at least `min_cells`, in a free region the robot gets into
//! (through cells clear of obstacles by `passage_clearance_m`, not the gaps a blur leaves in a
//! wall line; free cells carved beyond a wall line by a blurred localisation, or the outside
//! seen past a building's wall, are not; as explore_lite, which searches outwards from the
//! robot through free space), that
//! face unknown with room for it too (within `gain_depth_m`, an unknown cell with no known
//! cell within the robot's radius, or the map's edge): the unknown inside a shelf or a thick
//! wall, behind a face the LiDAR grazed into free specks, has none.
//!
//! Each frontier is visited from where the robot fits (the reach grid of [`crate::fit`], the
//! navigation's own model): the goal is the cell of that grid nearest the frontier by a
//! 4-connected path through free cells (in sight, not through a wall line), within `view_m`;
//! of equals, the one the robot reaches soonest. A frontier with no such cell is unreachable.
//! The goal is the frontier with the most expected new area per metre driven: the open unknown
//! cells within `gain_depth_m` of it (through unknown cells), over the path length plus
//! `fixed_cost_m`. Frontiers near a blacklisted goal (one the robot failed to reach, or
//! reached and still saw offered) are skipped; exploration is complete when no reachable
//! frontier is left.

use std::collections::VecDeque;

use tapmap_schemas::{Point2, Pose2D};

use crate::{
    fit::RobotFit,
    grid::{CellClass, ClassifiedGrid, NEIGHBOURS_8},
    paths::DistanceField,
};

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FrontierParams {
    pub min_cells: usize,
    /// How far from its goal a frontier may lie (the robot looks at it from there), metres.
    pub view_m: f64,
    /// How deep into the unknown the expected new area is counted, metres.
    pub gain_depth_m: f64,
    /// Added to every trip's length when weighing area against distance (a trip costs a stop
    /// and a look around however short it is), metres.
    pub fixed_cost_m: f64,
    /// A frontier with a cell this close to a blacklisted goal is skipped.
    pub blacklist_radius_m: f64,
    /// The searches from a frontier (to room the robot fits in, to where it is seen from) pass
    /// only cells at least this far from any obstacle: not through a gap in a wall line (free
    /// cells a blurred localisation carved into it, with more of them smeared beyond the wall),
    /// which no robot passes and no LiDAR sees through, so no trip goes to look at what lies
    /// beyond one, metres.
    pub passage_clearance_m: f64,
}

impl Default for FrontierParams {
    fn default() -> Self {
        Self {
            min_cells: 10,
            view_m: 1.0,
            gain_depth_m: 1.5,
            fixed_cost_m: 2.0,
            blacklist_radius_m: 0.5,
            passage_clearance_m: 0.1,
        }
    }
}

#[derive(Debug, Clone, PartialEq)]
pub struct Frontier {
    pub cells: Vec<usize>,
    pub centroid: Point2,
    pub size_m: f64,
    /// Expected new area: open unknown within `gain_depth_m`, square metres.
    pub gain_m2: f64,
    /// Path distance from the robot to the frontier's goal; `None` when unreachable.
    pub distance_m: Option<f64>,
    /// Where the robot goes to see it (its goal cell), or its first cell when unreachable.
    pub nearest: Point2,
    /// Metres driven per square metre of expected new area (lower is better); `None` when
    /// unreachable.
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

impl Exploration {
    /// Frontiers left that no goal was chosen for: unreachable or given up (an ending that
    /// leaves any is not a complete exploration).
    pub fn left(&self) -> impl Iterator<Item = &Frontier> {
        self.frontiers
            .iter()
            .filter(|f| f.blacklisted || f.distance_m.is_none())
    }

    /// Whether some frontier not given up has no goal the robot reaches.
    pub fn any_out_of_reach(&self) -> bool {
        self.frontiers
            .iter()
            .any(|f| !f.blacklisted && f.distance_m.is_none())
    }
}

/// Finds the frontiers and chooses the next goal for a robot of footprint `fit` at `robot`.
pub fn explore(
    grid: &ClassifiedGrid,
    robot: Pose2D,
    params: FrontierParams,
    fit: RobotFit,
    blacklist: &[Point2],
) -> Exploration {
    let clearance_m = fit.clearance_m(grid);
    let explore_with = |boxed_in: bool| {
        let reach_grid = fit.reach_grid(grid, &clearance_m, Some(robot.position()), boxed_in);
        // Boxed in, the search may cross unknown cells the robot fits on, as the navigation does
        // ([`RobotFit::unknown_room`]); goals stay on known free cells.
        let travel_grid = boxed_in.then(|| {
            reach_grid
                .clone()
                .with_free_cells(fit.unknown_room(grid, &clearance_m))
        });
        let field = reach_grid.cell_of(robot.position()).map(|start| {
            DistanceField::from_start(travel_grid.as_ref().unwrap_or(&reach_grid), start)
        });
        explore_from(
            grid,
            &reach_grid,
            &clearance_m,
            field.as_ref(),
            fit.radius_m,
            params,
            blacklist,
        )
    };
    // As the whole plan does ([`crate::plan`]): with no goal while a frontier is out of reach,
    // the robot is taken as boxed in (the way it came in counts as a way out, and so does
    // unknown space).
    let usual = explore_with(false);
    if usual.goal.is_none() && usual.any_out_of_reach() {
        explore_with(true)
    } else {
        usual
    }
}

/// [`explore`] with each cell's clearance ([`RobotFit::clearance_m`]) and the robot's search
/// already made on `reach_grid` (`None`: the robot is off the grid), for a robot of
/// `robot_radius_m` ([`RobotFit::radius_m`]).
pub fn explore_from(
    grid: &ClassifiedGrid,
    reach_grid: &ClassifiedGrid,
    clearance_m: &[f64],
    robot_field: Option<&DistanceField>,
    robot_radius_m: f64,
    params: FrontierParams,
    blacklist: &[Point2],
) -> Exploration {
    let (width, height) = (grid.width as i32, grid.height as i32);
    let classes = grid.classes();
    // Open unknown: unknown (or off the grid) with no occupied 8-neighbour.
    let open_unknown = |x: i32, y: i32| -> bool {
        grid.class(x, y) == CellClass::Unknown && !grid.has_neighbour(x, y, CellClass::Occupied)
    };
    let mut frontier = vec![false; grid.len()];
    for (index, class) in classes.iter().enumerate() {
        if *class != CellClass::Free {
            continue;
        }
        let (x, y) = grid.coords(index);
        if STEPS_4.iter().any(|(dx, dy)| open_unknown(x + dx, y + dy)) {
            frontier[index] = true;
        }
    }
    let mut flood = Flood {
        stamp: vec![0; grid.len()],
        round: 0,
    };
    let is_free = |x: i32, y: i32| grid.class(x, y) == CellClass::Free;
    let passable = |x: i32, y: i32| {
        is_free(x, y) && clearance_m[grid.index(x, y)] >= params.passage_clearance_m - 1e-9
    };
    let view_cells = (params.view_m / grid.resolution_m).round().max(1.0) as u32;
    let gain_cells = (params.gain_depth_m / grid.resolution_m).round().max(1.0) as u32;
    let cell_area_m2 = grid.resolution_m * grid.resolution_m;
    let centre = |cell: usize| {
        let (x, y) = grid.coords(cell);
        grid.centre(x as f64, y as f64)
    };
    // The cell offsets within the robot's radius.
    let room_cells = robot_radius_m / grid.resolution_m;
    let reach_cells = room_cells.floor() as i32;
    let disk: Vec<(i32, i32)> = (-reach_cells..=reach_cells)
        .flat_map(|dy| (-reach_cells..=reach_cells).map(move |dx| (dx, dy)))
        .filter(|(dx, dy)| ((dx * dx + dy * dy) as f64) <= room_cells * room_cells + 1e-9)
        .collect();
    // On the map's edge, the unknown runs on beyond it.
    let on_edge = |cell: usize| {
        let (x, y) = grid.coords(cell);
        x == 0 || y == 0 || x == width - 1 || y == height - 1
    };
    // An unknown cell with room for the robot: on the map's edge, or with no known cell within
    // the robot's radius.
    let unknown_room = |cell: usize| {
        let (x, y) = grid.coords(cell);
        on_edge(cell)
            || disk
                .iter()
                .all(|(dx, dy)| grid.class(x + dx, y + dy) == CellClass::Unknown)
    };
    let mut frontiers = Vec::new();
    for index in 0..grid.len() {
        if !frontier[index] {
            continue;
        }
        // A frontier cell's flag is cleared when its cluster takes it.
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
        // Free space the robot cannot get into is not a place to explore: skip frontiers of
        // free regions (through passable cells, not wall gaps) without a cell the robot
        // reaches, or, with the robot off the map, without one it fits on. A sliver carved
        // beyond a wall line by a blurred localisation, or the outside seen past a building's
        // wall, is such a region: as explore_lite, which looks for frontiers outwards from the
        // robot through free space, and unlike it not through the gaps a blur leaves.
        let mut roomy = false;
        flood.run(
            grid,
            &cells,
            &NEIGHBOURS_8,
            u32::MAX,
            passable,
            |cell, _| {
                roomy = match robot_field {
                    Some(field) => field.reached(cell),
                    None => reach_grid.class_at(cell) == CellClass::Free,
                };
                !roomy
            },
        );
        if !roomy {
            continue;
        }
        // Expected new area: open unknown cells within `gain_depth_m` of the frontier. Unknown
        // with no room for the robot anywhere in that reach (no disk of its radius without a
        // known cell, and not running off the map) is the inside of something the LiDAR sees
        // only the faces of, a shelf or a thick wall whose face it grazed into a row of free
        // specks: no place to go, and nothing to see from the frontier that is not seen.
        let mut gain = 0usize;
        let mut room = cells.iter().any(|cell| on_edge(*cell));
        flood.run(
            grid,
            &cells,
            &STEPS_4,
            gain_cells,
            open_unknown,
            |cell, depth| {
                if depth > 0 {
                    gain += 1;
                    room = room || unknown_room(cell);
                }
                true
            },
        );
        if !room {
            continue;
        }
        let gain_m2 = gain as f64 * cell_area_m2;
        let (sum_x, sum_y) = cells.iter().fold((0.0, 0.0), |(sx, sy), c| {
            let p = centre(*c);
            (sx + p.x_m, sy + p.y_m)
        });
        let centroid = Point2::new(sum_x / cells.len() as f64, sum_y / cells.len() as f64);

        // Where to see it from: the cells in sight within `view_m` that the robot fits on and
        // reaches; of those nearest the frontier, the one it reaches soonest.
        let mut goal: Option<(usize, f64)> = None;
        let mut goal_depth = u32::MAX;
        flood.run(
            grid,
            &cells,
            &STEPS_4,
            view_cells,
            passable,
            |cell, depth| {
                if depth > goal_depth {
                    return false;
                }
                if reach_grid.class_at(cell) == CellClass::Free {
                    if let Some(metres) = robot_field.and_then(|field| field.metres(cell)) {
                        if goal.is_none_or(|(_, best)| metres < best) {
                            goal = Some((cell, metres));
                            goal_depth = depth;
                        }
                    }
                }
                true
            },
        );

        let size_m = cells.len() as f64 * grid.resolution_m;
        let blacklisted = blacklist.iter().any(|bad| {
            cells
                .iter()
                .any(|c| centre(*c).distance_to(bad) <= params.blacklist_radius_m)
                || goal
                    .is_some_and(|(g, _)| centre(g).distance_to(bad) <= params.blacklist_radius_m)
        });
        let distance_m = goal.map(|(_, m)| m);
        frontiers.push(Frontier {
            cost: distance_m.map(|d| (d + params.fixed_cost_m) / gain_m2.max(cell_area_m2)),
            nearest: centre(goal.map_or(cells[0], |(g, _)| g)),
            cells,
            centroid,
            size_m,
            gain_m2,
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

const STEPS_4: [(i32, i32); 4] = [(1, 0), (-1, 0), (0, 1), (0, -1)];

/// Breadth-first searches bounded around one frontier, with per-cell stamps so that no search
/// clears what the last one marked.
struct Flood {
    stamp: Vec<u32>,
    round: u32,
}

impl Flood {
    /// From `seeds` (depth 0) into the cells `enter` accepts, `steps` apart, at most
    /// `max_depth` deep. `visit(cell, depth)` sees every cell reached, in order of depth, and
    /// stops the search by returning false.
    fn run(
        &mut self,
        grid: &ClassifiedGrid,
        seeds: &[usize],
        steps: &[(i32, i32)],
        max_depth: u32,
        enter: impl Fn(i32, i32) -> bool,
        mut visit: impl FnMut(usize, u32) -> bool,
    ) {
        self.round += 1;
        let round = self.round;
        let (width, height) = (grid.width as i32, grid.height as i32);
        let mut queue: VecDeque<(usize, u32)> = VecDeque::new();
        for seed in seeds {
            self.stamp[*seed] = round;
            queue.push_back((*seed, 0));
        }
        while let Some((cell, depth)) = queue.pop_front() {
            if !visit(cell, depth) {
                return;
            }
            if depth == max_depth {
                continue;
            }
            let (x, y) = grid.coords(cell);
            for (dx, dy) in steps {
                let (nx, ny) = (x + dx, y + dy);
                if nx < 0 || ny < 0 || nx >= width || ny >= height || !enter(nx, ny) {
                    continue;
                }
                let next = grid.index(nx, ny);
                if self.stamp[next] != round {
                    self.stamp[next] = round;
                    queue.push_back((next, depth + 1));
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::boundary::tests::draw;

    /// A robot small enough for the drawn maps' 0.1 m cells.
    fn small_robot() -> RobotFit {
        RobotFit {
            radius_m: 0.12,
            close_clearance_m: 0.06,
            near_m: 0.3,
            escape_m: 0.9,
        }
    }

    fn params() -> FrontierParams {
        FrontierParams {
            min_cells: 2,
            ..FrontierParams::default()
        }
    }

    /// Explores a drawn map for the small robot at (x, y).
    fn explore_at(grid: &ClassifiedGrid, (x, y): (f64, f64), blacklist: &[Point2]) -> Exploration {
        explore(
            grid,
            Pose2D::new(x, y, 0.0),
            params(),
            small_robot(),
            blacklist,
        )
    }

    #[test]
    fn the_nearest_reachable_frontier_is_chosen_and_blacklists_work() {
        // A corridor with unknown at both ends; the robot near the left end. A walled-off
        // pocket on the right, with its own unknown edge, is free space no robot gets into
        // from here (as explore_lite, which looks for frontiers outwards from the robot): no
        // frontier.
        let grid = draw(&[
            "#################################",
            "?...........................#...?",
            "?...........................#...?",
            "?...........................#...?",
            "?...........................#...?",
            "?...........................#...?",
            "#################################",
        ]);
        let robot = Pose2D::new(0.55, 0.35, 0.0);
        let exploration = explore_at(&grid, (robot.x_m, robot.y_m), &[]);
        assert_eq!(
            exploration.frontiers.len(),
            1,
            "the left end, not the pocket's edge: {:?}",
            exploration.frontiers
        );
        let (index, goal) = exploration.goal.expect("a goal");
        assert!(goal.x_m < 0.5, "the left end: {goal:?}");
        assert!(exploration.frontiers[index].distance_m.is_some());
        assert!(exploration.frontiers[index].gain_m2 > 0.0);
        // Blacklisting the left end leaves it as the one frontier left, with no goal (an
        // honest ending says so).
        let exploration = explore_at(&grid, (robot.x_m, robot.y_m), &[goal.position()]);
        assert_eq!(exploration.goal, None);
        assert_eq!(exploration.left().count(), 1);
    }

    #[test]
    fn a_robot_on_a_cell_the_map_calls_occupied_still_explores() {
        // A phantom obstacle under the robot (its belief was off, or a scan caught its own
        // mount): where it stands is still where its trips start.
        let grid = draw(&[
            "##########",
            "?........?",
            "?........?",
            "?....#...?",
            "?........?",
            "?........?",
            "##########",
        ]);
        let exploration = explore_at(&grid, (0.55, 0.35), &[]);
        assert_eq!(exploration.frontiers.len(), 2);
        assert!(exploration.frontiers.iter().all(|f| f.distance_m.is_some()));
        assert!(exploration.goal.is_some());
    }

    #[test]
    fn a_robot_in_a_pocket_it_does_not_fit_explores_beyond_it() {
        // The robot stands at the dead end of a passage one cell wide (it came in near a goal;
        // the map has since closed in around it). The way out is longer than near_m.
        let grid = draw(&[
            "##############",
            "#########....?",
            "#########....?",
            "#............?",
            "#########....?",
            "#########....?",
            "##############",
        ]);
        let exploration = explore_at(&grid, (0.15, 0.35), &[]);
        let (_, goal) = exploration.goal.expect("a goal");
        assert!(goal.x_m > 0.9, "in the room: {goal:?}");
        let trapped = RobotFit {
            escape_m: small_robot().near_m,
            ..small_robot()
        };
        let exploration = explore(&grid, Pose2D::new(0.15, 0.35, 0.0), params(), trapped, &[]);
        // Trapped, the best it could do is look from inside the passage.
        let (_, goal) = exploration.goal.expect("a goal");
        assert!(goal.x_m < 0.5, "in the passage: {goal:?}");
    }

    #[test]
    fn a_robot_where_it_fits_ringed_by_a_passage_it_does_not_explores_beyond_it() {
        // The robot stands in the middle of a small room, where it fits; the only way out is a
        // passage one cell wide that begins farther than near_m away (it came in near a goal;
        // its estimate or the map has moved since). With nowhere to go by the usual rule, it
        // is taken as boxed in, and the room beyond is its goal.
        let grid = draw(&[
            "##############",
            "#.....####...?",
            "#.....####...?",
            "#............?",
            "#.....####...?",
            "#.....####...?",
            "##############",
        ]);
        // Seen only from the room beyond, not from the passage's mouth.
        let near_sight = FrontierParams {
            view_m: 0.3,
            ..params()
        };
        let robot = Pose2D::new(0.35, 0.35, 0.0);
        let exploration = explore(&grid, robot, near_sight, small_robot(), &[]);
        let (_, goal) = exploration.goal.expect("a goal");
        assert!(goal.x_m > 1.0, "in the room beyond: {goal:?}");
        let trapped = RobotFit {
            escape_m: small_robot().near_m,
            ..small_robot()
        };
        let exploration = explore(&grid, robot, near_sight, trapped, &[]);
        assert_eq!(exploration.goal, None);
        assert!(exploration.any_out_of_reach());
    }

    #[test]
    fn a_robot_cut_off_by_a_sliver_of_unknown_explores_across_it() {
        // The robot drove into the left room over cells its map has since left unknown (a
        // LiDAR shadow): no way out through known free space it fits in (the gap along the
        // bottom is too narrow), but the navigation crosses unknown space, so the room beyond
        // is its goal, not the end of the mission.
        let drawn = |between: char| {
            let mut rows = vec!["######################".to_string()];
            rows.extend(std::iter::repeat_n(
                format!("#............{between}.......?"),
                4,
            ));
            rows.push("#............#.......?".into());
            rows.push("#....................?".into());
            rows.push("######################".into());
            draw(&rows.iter().map(String::as_str).collect::<Vec<_>>())
        };
        let robot = (0.25, 0.45);
        let exploration = explore_at(&drawn('?'), robot, &[]);
        let (index, goal) = exploration.goal.expect("a goal across the sliver");
        assert!(goal.x_m > 1.4, "in the room beyond: {goal:?}");
        assert!(exploration.frontiers[index].distance_m.is_some());
        // The sliver is no frontier of its own (no room for the robot in it).
        assert_eq!(
            exploration.frontiers.len(),
            1,
            "{:?}",
            exploration.frontiers
        );
        // A wall there is no way: the room beyond is out of reach, and the ending says so.
        let walled = explore_at(&drawn('#'), robot, &[]);
        assert_eq!(walled.goal, None);
        assert!(walled.any_out_of_reach(), "{:?}", walled.frontiers);
    }

    #[test]
    fn unknown_beyond_a_gap_in_a_wall_line_is_no_frontier() {
        // A blurred localisation carved a one-cell gap into the room's top wall, and smeared a
        // strip of free cells beyond it, against the unknown outside. Through a passage that
        // narrow no robot goes and no LiDAR sees: no goal to see it from, where the searches
        // keep to cells at least passage_clearance_m from obstacles (here more than a diagonal
        // step), so the strip is a free region the robot does not get into: no frontier.
        let grid = draw(&[
            "??????????????",
            "..............",
            "######.#######",
            "#............#",
            "#............#",
            "#............#",
            "#............#",
            "#............#",
            "#............#",
            "#............#",
            "#............#",
            "#............#",
            "#............#",
            "#............#",
            "#............#",
            "##############",
        ]);
        // Farther from the gap than a boxed-in robot's looser clearance holds.
        let robot = Pose2D::new(0.65, 0.25, 0.0);
        let blind = FrontierParams {
            passage_clearance_m: 0.0,
            ..params()
        };
        let through_the_gap = explore(&grid, robot, blind, small_robot(), &[]);
        assert!(through_the_gap.goal.is_some(), "{through_the_gap:?}");
        let sighted = FrontierParams {
            passage_clearance_m: 0.15,
            ..params()
        };
        let exploration = explore(&grid, robot, sighted, small_robot(), &[]);
        assert_eq!(exploration.goal, None, "no trip to it: {exploration:?}");
        assert!(exploration.frontiers.is_empty(), "{exploration:?}");
    }

    #[test]
    fn unknown_inside_something_the_robot_does_not_fit_in_is_no_frontier() {
        // A shelf in a closed room: its far face mapped, its near face grazed into free specks
        // by the LiDAR, so the free cells where that face is touch the shelf's unknown inside,
        // two cells (0.2 m) deep: no room there for a robot of radius 0.12 m, nothing to go to.
        let shelf = |inside: &[&'static str]| {
            let mut rows = vec![
                "################",
                "#..............#",
                "#..............#",
                "#.###########..#",
            ];
            rows.extend_from_slice(inside);
            rows.extend_from_slice(&[
                "#..............#",
                "#..............#",
                "#..............#",
                "################",
            ]);
            draw(&rows)
        };
        let robot = (0.35, 0.25);
        let thin = shelf(&["#.#?????????#..#", "#.#?????????#..#"]);
        let exploration = explore_at(&thin, robot, &[]);
        assert!(
            exploration.frontiers.is_empty(),
            "no room inside: {:?}",
            exploration.frontiers
        );
        assert_eq!(exploration.goal, None);
        // Four cells deep, a robot of that radius would fit: unexplored space it is.
        let deep = shelf(&[
            "#.#?????????#..#",
            "#.#?????????#..#",
            "#.#?????????#..#",
            "#.#?????????#..#",
        ]);
        let exploration = explore_at(&deep, robot, &[]);
        assert_eq!(
            exploration.frontiers.len(),
            1,
            "{:?}",
            exploration.frontiers
        );
        assert!(exploration.goal.is_some());
    }

    #[test]
    fn a_closed_map_has_no_frontier() {
        let grid = draw(&["######", "#....#", "#....#", "######"]);
        let exploration = explore(
            &grid,
            Pose2D::new(0.25, 0.15, 0.0),
            FrontierParams::default(),
            small_robot(),
            &[],
        );
        assert!(exploration.frontiers.is_empty());
        assert_eq!(exploration.goal, None);
    }

    #[test]
    fn undecided_cells_along_walls_are_not_frontiers() {
        // A room whose wall lines have gaps and undecided cells at their faces (what a LiDAR
        // grazing a wall and a blurred localisation leave): nothing there to explore.
        let grid = draw(&[
            "####?###??####",
            "#.....?......#",
            "?............#",
            "#............?",
            "#...........?#",
            "##??##########",
        ]);
        let exploration = explore(
            &grid,
            Pose2D::new(0.65, 0.35, 0.0),
            FrontierParams {
                min_cells: 1,
                ..FrontierParams::default()
            },
            small_robot(),
            &[],
        );
        assert!(
            exploration.frontiers.is_empty(),
            "{:?}",
            exploration.frontiers
        );
    }

    #[test]
    fn free_slivers_beyond_a_wall_line_are_no_frontier_rooms_beyond_one_are() {
        // Localisation error carved free cells beyond the room's bottom wall; unknown lies
        // below them. The robot cannot see them from the room: not a goal.
        let grid = draw(&[
            "##############",
            "#............#",
            "#............#",
            "#............#",
            "##############",
            "...........???",
            "??????????????",
        ]);
        let exploration = explore_at(&grid, (0.65, 0.55), &[]);
        assert!(
            exploration.frontiers.is_empty(),
            "a sliver with no room for the robot is no frontier: {:?}",
            exploration.frontiers
        );
        assert_eq!(exploration.goal, None);
        // Where the free space beyond the wall has room (another room, seen through a gap the
        // robot cannot pass), its frontier is real.
        let grid = draw(&[
            "##############",
            "#............#",
            "#............#",
            "#............#",
            "#######.######",
            ".............?",
            ".............?",
            ".............?",
            "??????????????",
        ]);
        let exploration = explore_at(&grid, (0.25, 0.65), &[]);
        assert!(!exploration.frontiers.is_empty());
        // Too narrow to pass, but the LiDAR sees through it: the goal is on the robot's side.
        let (_, goal) = exploration.goal.expect("a place to look from");
        assert!(goal.y_m > 0.5, "{goal:?}");
        // Given up, it is left over: not a complete exploration.
        let exploration = explore_at(&grid, (0.25, 0.65), &[goal.position()]);
        assert_eq!(exploration.goal, None);
        assert!(exploration.left().count() > 0);
    }
}
