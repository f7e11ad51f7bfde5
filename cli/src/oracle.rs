//! The yardstick a simulated mission is measured against: the same planner run once on the
//! world's true map from the start pose, as if the robot had known the building. Its tour
//! length at the robot's speed plus one tap's time per tap point is the least time any
//! exploring robot could need; a mission's coverage is the share of its tap points that the
//! mission tapped near.

use tapmap_planning::{plan, Thresholds};
use tapmap_schemas::{PlanParams, Point2};
use tapmap_simulation::{simulation::RobotParams, World};

/// The known-map plan's figures.
#[derive(Debug, Clone, PartialEq)]
pub struct Oracle {
    /// Tour length / the robot's speed + one tap's time per tap point.
    pub time_s: f64,
    /// The tour's path length from the start pose through every reachable tap point.
    pub distance_m: f64,
    /// The tap points whose approach pose the robot can reach.
    pub tap_points: Vec<Point2>,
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
