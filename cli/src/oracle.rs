//! The yardstick a simulated mission is measured against: the same planner run once on the
//! world's true map from the start pose, as if the robot had known the building. Its tour
//! length at the robot's speed plus one tap's time per tap point is the least time any
//! exploring robot could need; a mission's coverage is the share of its tap points that the
//! mission tapped near.

use serde::{Deserialize, Serialize};
use tapmap_planning::{plan, Thresholds};
use tapmap_schemas::{Material, PlanParams, Point2};
use tapmap_simulation::{simulation::RobotParams, world::Cell, World};

/// The known-map plan's figures.
#[derive(Debug, Clone, PartialEq)]
pub struct Oracle {
    /// Tour length / the robot's speed + one tap's time per tap point.
    pub time_s: f64,
    /// The tour's path length from the start pose through every reachable tap point.
    pub distance_m: f64,
    /// The tap points whose approach pose the robot can reach.
    pub tap_points: Vec<Point2>,
    /// Where the material changes along the boundaries those tap points are on.
    pub changes: Vec<Point2>,
}

/// Plans on the world's true map with the mission's γ and standoff (the planner's own code and
/// defaults, as the planner service runs them).
pub fn known_map_plan(world: &World, gamma_m: f64, standoff_m: f64) -> Oracle {
    let robot = RobotParams::default();
    let params = PlanParams {
        gamma_m,
        standoff_m,
        ..PlanParams::default()
    };
    let known = plan(
        &world.true_grid(),
        &params,
        Thresholds::default(),
        world.start,
        &[],
        &[],
    );
    let tap_points: Vec<Point2> = known
        .tour
        .iter()
        .map(|i| known.planning.taps[*i].tap_point)
        .collect();
    Oracle {
        time_s: known.tour_length_m / robot.speed_mps
            + tap_points.len() as f64 * robot.tap_duration_s,
        distance_m: known.tour_length_m,
        changes: material_changes(world, &tap_points),
        tap_points,
    }
}

/// The share of `wanted` points with a point of `tapped` within `radius_m` (1 when nothing was
/// wanted: there was nothing to miss).
pub fn coverage(wanted: &[Point2], tapped: &[Point2], radius_m: f64) -> f64 {
    if wanted.is_empty() {
        return 1.0;
    }
    let near = wanted
        .iter()
        .filter(|w| tapped.iter().any(|t| t.distance_to(w) <= radius_m))
        .count();
    near as f64 / wanted.len() as f64
}

/// Changes closer than this are one change.
const SAME_CHANGE_M: f64 = 0.2;
/// A change counts only on a boundary the known-map plan taps: within this of its tap points.
const TAPPED_BOUNDARY_M: f64 = 1.0;

/// Where the world's material changes along its boundaries: the midpoints of 8-neighbouring
/// boundary cells (solid, with a free 4-neighbour) of different materials, merged within
/// `SAME_CHANGE_M`, on boundaries the known-map plan taps (within `TAPPED_BOUNDARY_M` of one of
/// `tap_points`).
pub fn material_changes(world: &World, tap_points: &[Point2]) -> Vec<Point2> {
    let (width, height) = (world.width as i64, world.height as i64);
    let material = |x: i64, y: i64| -> Option<Material> {
        match world.cell(x, y)? {
            Cell::Solid(material) => {
                let free = [(1, 0), (-1, 0), (0, 1), (0, -1)]
                    .iter()
                    .any(|(dx, dy)| world.cell(x + dx, y + dy) == Some(Cell::Free));
                free.then_some(material)
            }
            Cell::Free => None,
        }
    };
    let centre = |x: i64, y: i64| {
        Point2::new(
            world.origin.x_m + (x as f64 + 0.5) * world.resolution_m,
            world.origin.y_m + (y as f64 + 0.5) * world.resolution_m,
        )
    };
    let mut changes: Vec<Point2> = Vec::new();
    for y in 0..height {
        for x in 0..width {
            let Some(here) = material(x, y) else { continue };
            // Each pair once: right, and the three neighbours above.
            for (dx, dy) in [(1, 0), (-1, 1), (0, 1), (1, 1)] {
                let Some(there) = material(x + dx, y + dy) else {
                    continue;
                };
                if there == here {
                    continue;
                }
                let (a, b) = (centre(x, y), centre(x + dx, y + dy));
                let point = Point2::new((a.x_m + b.x_m) / 2.0, (a.y_m + b.y_m) / 2.0);
                let tapped = tap_points
                    .iter()
                    .any(|t| t.distance_to(&point) <= TAPPED_BOUNDARY_M);
                if tapped
                    && changes
                        .iter()
                        .all(|c| c.distance_to(&point) > SAME_CHANGE_M)
                {
                    changes.push(point);
                }
            }
        }
    }
    changes
}

/// Where a mission located material changes: the midpoint of every two taps within
/// `max_gap_m` that heard different materials and are neighbours, in that no other tap lies
/// nearer their midpoint than they do (the Gabriel graph's edges: along a boundary, the taps
/// next to each other, across a corner too). Empty taps say nothing about the material and are
/// left out.
pub fn located_changes(taps: &[(Point2, Material)], max_gap_m: f64) -> Vec<Point2> {
    let taps: Vec<(Point2, Material)> =
        taps.iter().filter(|t| t.1.is_material()).copied().collect();
    let near = tapmap_planning::near::NearPoints::new(taps.iter().map(|t| t.0), max_gap_m);
    let mut located = Vec::new();
    for (i, (point, label)) in taps.iter().enumerate() {
        for j in near.around(*point, max_gap_m) {
            let (other, other_label) = taps[j];
            let gap = point.distance_to(&other);
            if j <= i || other_label == *label || gap > max_gap_m {
                continue;
            }
            let middle = Point2::new((point.x_m + other.x_m) / 2.0, (point.y_m + other.y_m) / 2.0);
            let half = gap / 2.0;
            let blocked = near
                .around(middle, half)
                .any(|k| k != i && k != j && taps[k].0.distance_to(&middle) < half - 1e-9);
            if !blocked {
                located.push(middle);
            }
        }
    }
    located.sort_by(|a, b| a.x_m.total_cmp(&b.x_m).then(a.y_m.total_cmp(&b.y_m)));
    located
}

/// How well a mission located the world's material changes (the adaptive strategy's score).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct BoundaryError {
    /// Mean over the true changes of the distance to the nearest located change, metres.
    pub mean_m: f64,
    pub max_m: f64,
    /// True changes scored.
    pub changes: u32,
}

/// `None` when the world has no change to locate or the mission located none.
pub fn boundary_error(changes: &[Point2], located: &[Point2]) -> Option<BoundaryError> {
    if changes.is_empty() || located.is_empty() {
        return None;
    }
    let errors: Vec<f64> = changes
        .iter()
        .map(|c| {
            located
                .iter()
                .map(|l| l.distance_to(c))
                .fold(f64::INFINITY, f64::min)
        })
        .collect();
    Some(BoundaryError {
        mean_m: errors.iter().sum::<f64>() / errors.len() as f64,
        max_m: errors.iter().copied().fold(0.0, f64::max),
        changes: errors.len() as u32,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn coverage_counts_wanted_points_with_a_tap_near() {
        let wanted = [
            Point2::new(0.0, 0.0),
            Point2::new(1.0, 0.0),
            Point2::new(2.0, 0.0),
        ];
        let tapped = [Point2::new(0.1, 0.0), Point2::new(2.55, 0.0)];
        assert!((coverage(&wanted, &tapped, 0.5) - 1.0 / 3.0).abs() < 1e-12);
        assert_eq!(coverage(&wanted, &tapped, 0.6), 2.0 / 3.0);
        assert_eq!(coverage(&[], &tapped, 0.5), 1.0);
        assert_eq!(coverage(&wanted, &[], 0.5), 0.0);
    }

    #[test]
    fn material_changes_are_found_and_scored() {
        // A room of hardboard with a wooden stretch in its bottom wall from x = 1.5 to 2.5 m.
        let start = tapmap_schemas::Pose2D::new(2.0, 1.5, 0.0);
        let mut world = World::walled_room(0.05, 80, 60, Material::Wall, start);
        for x in 30..50 {
            world.set(x, 0, Cell::Solid(Material::Wood));
        }
        let everywhere = [Point2::new(2.0, 0.0)];
        let changes = material_changes(&world, &everywhere);
        assert_eq!(changes.len(), 2, "{changes:?}");
        let xs: Vec<f64> = changes.iter().map(|c| c.x_m).collect();
        assert!(
            (xs[0] - 1.5).abs() < 0.05 && (xs[1] - 2.5).abs() < 0.05,
            "{xs:?}"
        );
        assert!(material_changes(&world, &[Point2::new(10.0, 10.0)]).is_empty());
        // Taps 1 m apart: wall at 1.0, wood at 2.0, wall at 3.0: changes located at 1.5, 2.5.
        let taps = [
            (Point2::new(1.0, 0.05), Material::Wall),
            (Point2::new(2.0, 0.05), Material::Wood),
            (Point2::new(3.0, 0.05), Material::Wall),
            (Point2::new(3.2, 0.05), Material::Empty),
        ];
        let located = located_changes(&taps, 1.5);
        let error = boundary_error(&changes, &located).unwrap();
        assert!(error.max_m < 0.1, "{error:?}");
        assert_eq!(error.changes, 2);
        // Only one side located: the other change is a metre off.
        let error = boundary_error(&changes, &located[..1]).unwrap();
        assert!((0.9..1.1).contains(&error.max_m), "{error:?}");
        assert_eq!(boundary_error(&changes, &[]), None);
        // Where a wall meets a cabinet: the last wall tap and the cabinet's first are neighbours
        // though each has a nearer tap of its own material; the wall's two taps, and a tap
        // with another between it and the cabinet, are not.
        let corner = [
            (Point2::new(3.18, 0.5), Material::Concrete),
            (Point2::new(4.18, 0.5), Material::Concrete),
            (Point2::new(5.5, 0.58), Material::Metal),
            (Point2::new(5.5, 1.38), Material::Metal),
        ];
        let located = located_changes(&corner, 1.5);
        assert_eq!(located.len(), 1, "{located:?}");
        assert!(located[0].distance_to(&Point2::new(4.84, 0.54)) < 1e-9);
    }

    #[test]
    fn the_known_map_plan_taps_a_walled_room_all_round() {
        // A 4 m × 3 m room inside 3-cell hardboard walls, with free space around it that the
        // robot cannot reach: every inner wall is tapped, nothing outside is.
        use tapmap_simulation::world::Cell;
        let (width, height) = (96u32, 76u32);
        let mut cells = vec![Cell::Free; (width * height) as usize];
        for (i, cell) in cells.iter_mut().enumerate() {
            let (x, y) = (i as u32 % width, i as u32 / width);
            let ring = |v: u32, size: u32| (5..8).contains(&v) || (size - 8..size - 5).contains(&v);
            let inside = |v: u32, size: u32| (5..size - 5).contains(&v);
            if (ring(x, width) && inside(y, height)) || (ring(y, height) && inside(x, width)) {
                *cell = Cell::Solid(tapmap_schemas::Material::Wall);
            }
        }
        let start = tapmap_schemas::Pose2D::new(2.4, 1.9, 0.0);
        let world = World::from_cells("room", 0.05, width, height, cells, start);
        let oracle = known_map_plan(&world, 1.0, 0.35);
        let inner = |p: &Point2| (0.35..4.45).contains(&p.x_m) && (0.35..3.45).contains(&p.y_m);
        assert!(oracle.tap_points.iter().all(inner), "{oracle:?}");
        for (side, on_side) in [
            (
                "left",
                Box::new(|p: &Point2| p.x_m < 0.6) as Box<dyn Fn(&Point2) -> bool>,
            ),
            ("right", Box::new(|p: &Point2| p.x_m > 4.2)),
            ("bottom", Box::new(|p: &Point2| p.y_m < 0.6)),
            ("top", Box::new(|p: &Point2| p.y_m > 3.2)),
        ] {
            assert!(
                oracle.tap_points.iter().any(on_side),
                "no tap on the {side} wall: {oracle:?}"
            );
        }
        assert!(oracle.distance_m > 4.0, "{oracle:?}");
        let expected = oracle.distance_m / 0.5 + 1.5 * oracle.tap_points.len() as f64;
        assert!((oracle.time_s - expected).abs() < 1e-9);
    }
}
