//! The 2D LiDAR: rays cast through the world's cells ([`World::cast`]), with Gaussian range
//! noise.

use rand::Rng;
use rand_distr::{Distribution, Normal};
use tapmap_schemas::{LaserScan, Pose2D};

use crate::world::World;

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LidarParams {
    pub beams: u32,
    pub range_min_m: f64,
    pub range_max_m: f64,
    /// Standard deviation of each range, metres.
    pub noise_m: f64,
}

impl Default for LidarParams {
    fn default() -> Self {
        Self {
            beams: 720,
            range_min_m: 0.05,
            range_max_m: 8.0,
            noise_m: 0.005,
        }
    }
}

/// One sweep from the robot's true pose.
pub fn scan(
    world: &World,
    true_pose: Pose2D,
    params: LidarParams,
    stamp_ns: u64,
    rng: &mut impl Rng,
) -> LaserScan {
    let increment = std::f64::consts::TAU / params.beams as f64;
    let angle_min = -std::f64::consts::PI;
    let noise = Normal::new(0.0, params.noise_m.max(0.0)).ok();
    let ranges_m = (0..params.beams)
        .map(|i| {
            let angle = angle_min + i as f64 * increment;
            match world.cast(
                true_pose.position(),
                true_pose.yaw_rad + angle,
                params.range_max_m,
            ) {
                Some((range, _)) => {
                    let jitter = noise.map_or(0.0, |n| n.sample(rng));
                    (range + jitter).max(params.range_min_m) as f32
                }
                None => f32::INFINITY,
            }
        })
        .collect();
    LaserScan {
        stamp_ns,
        angle_min_rad: angle_min as f32,
        angle_increment_rad: increment as f32,
        range_min_m: params.range_min_m as f32,
        range_max_m: params.range_max_m as f32,
        ranges_m,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::world::Cell;
    use tapmap_schemas::{Material, Point2};

    fn corridor() -> World {
        // 10 m x 2 m at 0.1 m with a wall on column 50 (x = 5.0 .. 5.1).
        let (w, h) = (100u32, 20u32);
        let mut cells = vec![Cell::Free; (w * h) as usize];
        for y in 0..h {
            cells[(y * w + 50) as usize] = Cell::Solid(Material::Wood);
        }
        World::from_cells("c", 0.1, w, h, cells, Pose2D::new(1.0, 1.0, 0.0))
    }

    #[test]
    fn rays_stop_at_the_face_of_the_first_solid_cell() {
        let world = corridor();
        let (range, cell) = world.cast(Point2::new(1.03, 1.04), 0.0, 8.0).unwrap();
        assert!((range - 3.97).abs() < 1e-9, "{range}");
        assert_eq!(cell, (50, 10));
        // 45 degrees up from (4.0, 0.52): the face at x = 5 is met at y = 1.52, sqrt 2 m on.
        let (range, cell) = world
            .cast(Point2::new(4.0, 0.52), 45f64.to_radians(), 8.0)
            .unwrap();
        assert!((range - 2f64.sqrt()).abs() < 1e-9, "{range}");
        assert_eq!(cell, (50, 15));
        assert!(world
            .cast(Point2::new(1.0, 1.0), std::f64::consts::PI, 8.0)
            .is_none());
        assert!(
            world.cast(Point2::new(1.0, 1.0), 0.0, 3.0).is_none(),
            "beyond max"
        );
    }

    #[test]
    fn a_sweep_sees_the_wall_ahead_and_nothing_behind() {
        let world = corridor();
        let mut rng = rand::thread_rng();
        let params = LidarParams {
            noise_m: 0.0,
            ..LidarParams::default()
        };
        let sweep = scan(&world, Pose2D::new(2.0, 1.0, 0.0), params, 7, &mut rng);
        assert_eq!(sweep.ranges_m.len(), 720);
        let ahead = sweep.range_ahead(0.01).unwrap();
        assert!((ahead - 3.0).abs() < 1e-3, "{ahead}");
        // Straight behind: the world's edge, no return.
        assert!(sweep.ranges_m[0].is_infinite());
    }
}
