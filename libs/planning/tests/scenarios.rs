//! The tap-point pipeline on small hand-made grids with known answers, and on the real maps.

use std::f64::consts::{FRAC_PI_2, PI};

use tapmap_planning::{plan_taps, ClassifiedGrid, TapPlanning, Thresholds};
use tapmap_schemas::{OccupancyGrid, PlanParams, Pose2D};

const RESOLUTION: f32 = 0.05;

/// A plan with no taps made yet.
fn plan(
    grid: &OccupancyGrid,
    params: &PlanParams,
    thresholds: Thresholds,
    robot: Option<Pose2D>,
) -> TapPlanning {
    plan_taps(grid, params, thresholds, robot, &[])
}

/// A grid drawn top row first: '#' occupied, '.' free, '?' unknown; `occupied`/`free` set the
/// values used (graded maps).
fn draw(rows: &[String], occupied: i8, free: i8) -> OccupancyGrid {
    let (width, height) = (rows[0].len() as u32, rows.len() as u32);
    let mut cells = vec![-1i8; (width * height) as usize];
    for (from_top, row) in rows.iter().enumerate() {
        let y = height as usize - 1 - from_top;
        for (x, c) in row.chars().enumerate() {
            cells[y * width as usize + x] = match c {
                '#' => occupied,
                '.' => free,
                _ => -1,
            };
        }
    }
    OccupancyGrid::new(0, RESOLUTION, width, height, Pose2D::default(), cells).unwrap()
}

/// A canvas of `width` × `height` free cells with filled rectangles (x0, y0, x1, y1 exclusive,
/// y counted from the bottom).
fn canvas(width: usize, height: usize, rects: &[(usize, usize, usize, usize)]) -> Vec<String> {
    let mut grid = vec![vec!['.'; width]; height];
    for &(x0, y0, x1, y1) in rects {
        for row in grid.iter_mut().take(y1).skip(y0) {
            for cell in row.iter_mut().take(x1).skip(x0) {
                *cell = '#';
            }
        }
    }
    grid.reverse(); // drawn top row first
    grid.into_iter()
        .map(|row| row.into_iter().collect())
        .collect()
}

fn params(gamma_m: f64) -> PlanParams {
    PlanParams {
        gamma_m,
        sigma_cells: 5,
        ..PlanParams::default()
    }
}

fn angle_difference(a: f64, b: f64) -> f64 {
    let d = (a - b).rem_euclid(2.0 * PI);
    d.min(2.0 * PI - d)
}

/// Every approach pose is free, clear, and faces its tap point.
fn check_approaches(grid: &OccupancyGrid, planning: &TapPlanning) {
    let classified = ClassifiedGrid::new(grid, Thresholds::default());
    for tap in &planning.taps {
        let Some(approach) = tap.approach else {
            continue;
        };
        let (x, y) = classified.cell_of(approach.position()).unwrap();
        assert_eq!(
            classified.class(x, y),
            tapmap_planning::CellClass::Free,
            "{tap:?}"
        );
        let towards = (tap.tap_point.y_m - approach.y_m).atan2(tap.tap_point.x_m - approach.x_m);
        assert!(
            angle_difference(towards, approach.yaw_rad) < 0.05,
            "{tap:?} does not face its point"
        );
        assert!(angle_difference(tap.tap_yaw_rad, approach.yaw_rad) < 1e-9);
    }
}

#[test]
fn a_box_against_a_wall_gives_its_three_sides_and_the_wall_either_side() {
    // Wall along the bottom (3 cells thick), a 0.5 m × 0.45 m box on it.
    let rows = canvas(60, 40, &[(0, 0, 60, 3), (22, 3, 32, 12)]);
    let grid = draw(&rows, 100, 0);
    let robot = Pose2D::new(1.5, 1.5, 0.0);
    let planning = plan(&grid, &params(1.0), Thresholds::default(), Some(robot));
    assert_eq!(planning.components, 1, "box and wall touch: one boundary");
    assert_eq!(
        planning.segments.len(),
        5,
        "{:#?}",
        planning
            .segments
            .iter()
            .map(|s| s.length_m)
            .collect::<Vec<_>>()
    );
    assert!(
        planning.taps.iter().all(|t| t.approach.is_some()),
        "all reachable: {:#?}",
        planning.taps
    );
    check_approaches(&grid, &planning);
    // The box's top: a tap whose robot faces down (-y), above the box.
    let top = planning
        .taps
        .iter()
        .find(|t| t.tap_point.y_m > 0.55 && (1.1..1.6).contains(&t.tap_point.x_m))
        .expect("a tap on the box's top");
    assert!(
        angle_difference(top.tap_yaw_rad, -FRAC_PI_2) < 0.2,
        "{top:?}"
    );
    // Its sides: robots facing +x (left side) and -x (right side).
    assert!(planning
        .taps
        .iter()
        .any(|t| angle_difference(t.tap_yaw_rad, 0.0) < 0.2 && t.tap_point.y_m > 0.15));
    assert!(planning
        .taps
        .iter()
        .any(|t| angle_difference(t.tap_yaw_rad, PI) < 0.2 && t.tap_point.y_m > 0.15));
}

#[test]
fn a_door_flush_with_a_wall_is_one_segment_tapped_every_gamma() {
    // A 6 m straight wall across the whole map (a door in it looks the same to the LiDAR).
    let rows = canvas(120, 30, &[(0, 0, 120, 3)]);
    let grid = draw(&rows, 100, 0);
    for (gamma, expected) in [(0.5, 12), (1.0, 6), (2.0, 3)] {
        let planning = plan(&grid, &params(gamma), Thresholds::default(), None);
        assert_eq!(planning.segments.len(), 1, "gamma {gamma}");
        assert_eq!(planning.taps.len(), expected, "gamma {gamma}");
        let xs: Vec<f64> = planning.taps.iter().map(|t| t.tap_point.x_m).collect();
        for pair in xs.windows(2) {
            assert!(
                ((pair[1] - pair[0]).abs() - gamma).abs() < 0.08,
                "spacing {xs:?}"
            );
        }
        for tap in &planning.taps {
            assert!(
                angle_difference(tap.tap_yaw_rad, -FRAC_PI_2) < 1e-6,
                "faces the wall below"
            );
        }
    }
}

#[test]
fn an_l_shaped_room_splits_at_its_six_corners() {
    // Inside: x 2..46, y 2..20, plus x 2..20, y 2..38 (cells); walls elsewhere.
    let mut rows = canvas(48, 40, &[(0, 0, 48, 40)]);
    let mut cells: Vec<Vec<char>> = rows.iter().map(|r| r.chars().collect()).collect();
    for (from_top, row) in cells.iter_mut().enumerate() {
        let y = 40 - 1 - from_top;
        for (x, c) in row.iter_mut().enumerate() {
            if (2..46).contains(&x) && (2..20).contains(&y)
                || (2..20).contains(&x) && (2..38).contains(&y)
            {
                *c = '.';
            }
        }
    }
    rows = cells.into_iter().map(|r| r.into_iter().collect()).collect();
    let grid = draw(&rows, 100, 0);
    let planning = plan(
        &grid,
        &params(0.5),
        Thresholds::default(),
        Some(Pose2D::new(0.5, 0.5, 0.0)),
    );
    assert_eq!(planning.components, 1);
    assert_eq!(planning.corners.len(), 6, "{:?}", planning.corners);
    assert_eq!(planning.segments.len(), 6);
    assert!(planning.taps.iter().all(|t| t.approach.is_some()));
    check_approaches(&grid, &planning);
}

#[test]
fn a_graded_map_plans_like_its_trinary_twin() {
    let rows = canvas(60, 40, &[(0, 0, 60, 3), (22, 3, 32, 12)]);
    let trinary = plan(
        &draw(&rows, 100, 0),
        &params(1.0),
        Thresholds::default(),
        None,
    );
    let graded = plan(
        &draw(&rows, 78, 7),
        &params(1.0),
        Thresholds::default(),
        None,
    );
    assert_eq!(trinary.taps, graded.taps);
}

#[test]
fn a_box_the_robot_cannot_reach_gets_no_approach() {
    // A box inside a closed pen; the robot is outside it.
    let rows = canvas(
        80,
        60,
        &[
            (30, 20, 60, 22),
            (30, 40, 60, 42),
            (30, 20, 32, 42),
            (58, 20, 60, 42),
            (42, 28, 48, 34),
        ],
    );
    let grid = draw(&rows, 100, 0);
    let planning = plan(
        &grid,
        &params(1.0),
        Thresholds::default(),
        Some(Pose2D::new(0.5, 0.5, 0.0)),
    );
    let inside = |t: &tapmap_planning::taps::TapPoint| {
        (1.6..2.9).contains(&t.tap_point.x_m) && (1.1..2.0).contains(&t.tap_point.y_m)
    };
    assert!(planning.taps.iter().filter(|t| inside(t)).count() >= 4);
    assert!(planning
        .taps
        .iter()
        .filter(|t| inside(t))
        .all(|t| t.approach.is_none()));
    assert!(planning
        .taps
        .iter()
        .filter(|t| !inside(t))
        .any(|t| t.approach.is_some()));
}

#[test]
fn every_shared_map_gets_tap_points_with_valid_approaches() {
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../../shared/maps");
    for entry in std::fs::read_dir(&dir).unwrap() {
        let path = entry.unwrap().path();
        if path.extension().is_none_or(|e| e != "yaml") {
            continue;
        }
        let grid = tapmap_mapio::load_map(&path).unwrap();
        let planning = plan(&grid, &PlanParams::default(), Thresholds::default(), None);
        check_approaches(&grid, &planning);
        // turtlebot_willow is GIMP-edited: its walls are rimmed with anti-aliased grey
        // (unknown) pixels, so almost no occupied cell touches a free one; the planner bridges
        // single undecided cells between wall and free space, so its walls are tapped too.
        assert!(planning.segments.len() > 5, "{}", path.display());
        let with_approach = planning
            .taps
            .iter()
            .filter(|t| t.approach.is_some())
            .count();
        assert!(
            with_approach * 2 > planning.taps.len(),
            "{}: most taps need an approach",
            path.display()
        );
    }
}

#[test]
fn a_wall_that_grew_is_tapped_only_where_it_is_new() {
    // First the robot saw 3 m of wall and tapped it every metre; then the wall grew to 6 m.
    let short = draw(&canvas(60, 30, &[(0, 0, 60, 3)]), 100, 0);
    let first = plan(&short, &params(1.0), Thresholds::default(), None);
    assert_eq!(first.taps.len(), 3);
    let tapped: Vec<_> = first.taps.iter().map(|t| t.tap_point).collect();
    let mut rows = canvas(120, 30, &[(0, 0, 120, 3)]);
    // The new part was unknown before; now all of it is mapped.
    rows.iter_mut().for_each(|r| r.truncate(120));
    let long = draw(&rows, 100, 0);
    let second = plan_taps(&long, &params(1.0), Thresholds::default(), None, &tapped);
    let xs: Vec<f64> = second.taps.iter().map(|t| t.tap_point.x_m).collect();
    assert_eq!(xs.len(), 3, "only the new 3 m: {xs:?}");
    let last_old = tapped.iter().map(|p| p.x_m).fold(f64::MIN, f64::max);
    assert!(
        (xs[0] - last_old - 1.0).abs() < 0.08,
        "spaced γ from the last tap: {xs:?} after {last_old}"
    );
}

#[test]
fn a_robot_ringed_by_a_passage_it_does_not_fit_plans_its_way_out_once_its_room_is_tapped() {
    // A 1 m room whose only way out is a passage 0.3 m wide (narrower than the robot's
    // diameter: clearance 0.15 m against its radius of 0.2 m) and 0.6 m long, into a hall
    // whose far side is unknown. The robot stands in the room's middle, where it fits, more
    // than near_m from the passage. While the room has walls to tap, the tour is its work;
    // once they are tapped, the usual rule leaves it nothing, and the plan is made with the
    // robot taken as boxed in: the hall beyond is in reach.
    let mut rows = canvas(
        100,
        60,
        &[
            (0, 0, 33, 20),
            (0, 40, 33, 60),
            (0, 20, 1, 40),
            (21, 20, 33, 27),
            (21, 33, 33, 40),
            (33, 0, 100, 1),
            (33, 59, 100, 60),
        ],
    );
    for row in rows.iter_mut().skip(1).take(58) {
        row.replace_range(99..100, "?");
    }
    let grid = draw(&rows, 100, 0);
    let robot = Pose2D::new(0.525, 1.525, 0.0);
    let mut tapped = Vec::new();
    for _ in 0..10 {
        let plan = tapmap_planning::plan(
            &grid,
            &params(1.0),
            Thresholds::default(),
            robot,
            &tapped,
            &[],
        );
        let tour_x: Vec<f64> = plan
            .tour
            .iter()
            .filter_map(|i| plan.planning.taps[*i].approach.map(|a| a.x_m))
            .collect();
        if !plan.boxed_in {
            assert!(
                tour_x.iter().all(|x| *x < 1.05),
                "by the usual rule, only the room is in reach: {tour_x:?}"
            );
            assert!(!tour_x.is_empty() || plan.exploration.goal.is_some());
            tapped.extend(plan.tour.iter().map(|i| plan.planning.taps[*i].tap_point));
            continue;
        }
        let goal_x = plan.exploration.goal.map(|(_, g)| g.x_m);
        assert!(
            tour_x.iter().any(|x| *x > 1.65) || goal_x.is_some_and(|x| x > 1.65),
            "boxed in, the hall is in reach: tour {tour_x:?}, goal {goal_x:?}"
        );
        return;
    }
    panic!("the room's walls were tapped ten times over and the robot never left");
}

#[test]
fn ends_first_taps_beside_each_real_corner_and_not_where_the_map_stops() {
    // A 4.2 m × 3.2 m room inside 3-cell walls; its top-right corner is unknown, so the top
    // wall and the right wall run into it.
    let mut rows = canvas(
        90,
        70,
        &[
            (0, 0, 90, 3),
            (0, 0, 3, 70),
            (0, 67, 90, 70),
            (87, 0, 90, 70),
        ],
    );
    for row in rows.iter_mut().take(30) {
        row.replace_range(60.., &"?".repeat(30));
    }
    let grid = draw(&rows, 100, 0);
    let robot = Some(Pose2D::new(1.5, 1.5, 0.0));
    let ends_first = PlanParams {
        tap_segment_ends: true,
        ..params(1.0)
    };
    let uniform = plan(&grid, &params(1.0), Thresholds::default(), robot);
    let adaptive = plan(&grid, &ends_first, Thresholds::default(), robot);
    check_approaches(&grid, &adaptive);
    let nearest = |planning: &TapPlanning, x: f64, y: f64| {
        let corner = tapmap_schemas::Point2::new(x, y);
        planning
            .taps
            .iter()
            .filter(|t| t.approach.is_some())
            .map(|t| t.tap_point.distance_to(&corner))
            .fold(f64::INFINITY, f64::min)
    };
    // The room's three known inner corners: ends first puts a tap beside each (the robot's
    // radius plus a cell in from the cut segment's end), the paper's centred layout up to γ/2
    // off.
    for (x, y) in [(0.15, 0.15), (4.35, 0.15), (0.15, 3.35)] {
        let (near, centred) = (nearest(&adaptive, x, y), nearest(&uniform, x, y));
        assert!(
            near < 0.45,
            "ends first: nearest tap {near:.2} m from ({x}, {y})"
        );
        assert!(
            near < centred,
            "({x}, {y}): {near:.2} m, centred {centred:.2} m"
        );
    }
    let classified = ClassifiedGrid::new(&grid, Thresholds::default());
    let mut partial = 0;
    for segment in &adaptive.segments {
        let ends = tapmap_planning::taps::real_ends(&classified, segment, 0.25);
        // An end beside the unknown corner is where the map stops, not a real end.
        for (real, at) in [(ends.start, segment.start), (ends.end, segment.end)] {
            let by_unknown = at.x_m > 2.7 && at.y_m > 1.7;
            assert_eq!(real, !by_unknown, "segment {} at {at:?}", segment.id);
            partial += usize::from(by_unknown);
        }
    }
    assert_eq!(
        partial, 2,
        "the top and right walls each run into the unknown"
    );
}

#[test]
fn a_tour_with_a_horizon_goes_through_the_tap_points_nearest_the_robot() {
    // A 20 m × 2 m corridor, the robot at its west end: a tour through every tap point, and
    // one through the ten nearest by path, which here are the ten nearest by x.
    let rows = canvas(
        400,
        40,
        &[
            (0, 0, 400, 2),
            (0, 38, 400, 40),
            (0, 0, 2, 40),
            (398, 0, 400, 40),
        ],
    );
    let grid = draw(&rows, 100, 0);
    let robot = Pose2D::new(0.5, 1.0, 0.0);
    let within = |horizon| {
        tapmap_planning::plan_within(
            &grid,
            &params(0.5),
            Thresholds::default(),
            robot,
            &[],
            &[],
            horizon,
        )
    };
    let everything =
        tapmap_planning::plan(&grid, &params(0.5), Thresholds::default(), robot, &[], &[]);
    assert!(everything.tour.len() > 40, "{} taps", everything.tour.len());
    let near = within(Some(10));
    assert_eq!(near.tour.len(), 10);
    assert_eq!(near.tour_distances_m.len(), 11, "the robot and ten stops");
    assert_eq!(near.planning.taps.len(), everything.planning.taps.len());
    let approach_x = |i: &usize| near.planning.taps[*i].approach.map_or(f64::NAN, |a| a.x_m);
    let farthest_in = near.tour.iter().map(approach_x).fold(f64::MIN, f64::max);
    let nearest_out = (0..near.planning.taps.len())
        .filter(|i| near.planning.taps[*i].approach.is_some() && !near.tour.contains(i))
        .map(|i| approach_x(&i))
        .fold(f64::MAX, f64::min);
    assert!(
        farthest_in <= nearest_out + 0.3,
        "the tour reaches x = {farthest_in:.2} m while a tap at x = {nearest_out:.2} m waits"
    );
    // Without a horizon the same call plans what `plan` does.
    assert_eq!(within(None).tour, everything.tour);
}
