//! ROS messages to tapmap's and back: maps, poses, scans, goals and goal states. What any ROS
//! shares (a map's parts, a sweep) is here for both; the ROS 1 message types' conversions come
//! with the `ros1` feature.

#[cfg(feature = "ros1")]
use roslibrust::codegen::integral_types::Time;
use tapmap_schemas::{InvalidMessage, LaserScan, OccupancyGrid, Pose2D};
#[cfg(feature = "ros1")]
use tapmap_schemas::{NavGoal, NavState};

#[cfg(feature = "ros1")]
use crate::ros1::msgs::{
    actionlib_msgs, geometry_msgs, move_base_msgs, nav_msgs, sensor_msgs, std_msgs,
};
use crate::tf::Transform3;

#[derive(Debug, thiserror::Error)]
pub enum ConvertError {
    #[error("map of {width} x {height} cells carries {cells} values")]
    CellCount {
        width: u32,
        height: u32,
        cells: usize,
    },
    #[error("map is in frame {got:?}, expected {expected:?}")]
    Frame { got: String, expected: String },
    #[error("map origin is tilted by {0:.3} rad: tapmap's maps are planar")]
    TiltedOrigin(f64),
    #[error("map origin has no valid orientation")]
    BadOrigin,
    #[error("{0}")]
    Invalid(#[from] InvalidMessage),
}

/// ROS time (seconds and nanoseconds since the epoch) as nanoseconds; times before the epoch
/// (which ROS does not use) are 0.
#[cfg(feature = "ros1")]
pub fn time_to_ns(time: &Time) -> u64 {
    if time.secs < 0 || time.nsecs < 0 {
        return 0;
    }
    time.secs as u64 * 1_000_000_000 + time.nsecs as u64
}

#[cfg(feature = "ros1")]
pub fn ns_to_time(ns: u64) -> Time {
    Time {
        secs: (ns / 1_000_000_000).min(i32::MAX as u64) as i32,
        nsecs: (ns % 1_000_000_000) as i32,
    }
}

#[cfg(feature = "ros1")]
pub fn transform_from_pose(pose: &geometry_msgs::Pose) -> Transform3 {
    Transform3 {
        translation: [pose.position.x, pose.position.y, pose.position.z],
        rotation: [
            pose.orientation.x,
            pose.orientation.y,
            pose.orientation.z,
            pose.orientation.w,
        ],
    }
}

#[cfg(feature = "ros1")]
pub fn transform_from_ros(transform: &geometry_msgs::Transform) -> Transform3 {
    Transform3 {
        translation: [
            transform.translation.x,
            transform.translation.y,
            transform.translation.z,
        ],
        rotation: [
            transform.rotation.x,
            transform.rotation.y,
            transform.rotation.z,
            transform.rotation.w,
        ],
    }
}

pub fn pose_from_transform(transform: &Transform3) -> Pose2D {
    Pose2D::new(
        transform.translation[0],
        transform.translation[1],
        transform.yaw_rad(),
    )
}

#[cfg(feature = "ros1")]
fn ros_pose(pose: &Pose2D) -> geometry_msgs::Pose {
    let half = pose.yaw_rad / 2.0;
    geometry_msgs::Pose {
        position: geometry_msgs::Point {
            x: pose.x_m,
            y: pose.y_m,
            z: 0.0,
        },
        orientation: geometry_msgs::Quaternion {
            x: 0.0,
            y: 0.0,
            z: half.sin(),
            w: half.cos(),
        },
    }
}

/// The largest tilt of a map's origin accepted as planar (about 0.6°).
const MAX_TILT_RAD: f64 = 0.01;

/// A map's geometry and cells, as ROS 1 and ROS 2 both carry them.
pub struct MapParts {
    pub frame_id: String,
    pub stamp_ns: u64,
    pub resolution_m: f32,
    pub width: u32,
    pub height: u32,
    pub origin: Transform3,
    pub cells: Vec<i8>,
}

/// A ROS map as tapmap's grid, cell for cell (both are row-major from the origin's corner,
/// `-1` unknown, `0..=100` occupied percent).
pub fn grid_from_parts(map: MapParts, map_frame: &str) -> Result<OccupancyGrid, ConvertError> {
    let frame = crate::tf::frame_name(&map.frame_id);
    // An empty frame is what a careless publisher leaves; it is taken to be the map frame.
    if !frame.is_empty() && frame != crate::tf::frame_name(map_frame) {
        return Err(ConvertError::Frame {
            got: map.frame_id,
            expected: map_frame.to_string(),
        });
    }
    let expected = map.width as u64 * map.height as u64;
    if map.cells.len() as u64 != expected {
        return Err(ConvertError::CellCount {
            width: map.width,
            height: map.height,
            cells: map.cells.len(),
        });
    }
    let origin = map.origin.normalised().ok_or(ConvertError::BadOrigin)?;
    if origin.tilt_rad() > MAX_TILT_RAD {
        return Err(ConvertError::TiltedOrigin(origin.tilt_rad()));
    }
    Ok(OccupancyGrid::new(
        map.stamp_ns,
        map.resolution_m,
        map.width,
        map.height,
        pose_from_transform(&origin),
        map.cells,
    )?)
}

/// GMapping's map (ROS 1) as tapmap's grid.
#[cfg(feature = "ros1")]
pub fn grid_from_ros(
    map: nav_msgs::OccupancyGrid,
    map_frame: &str,
) -> Result<OccupancyGrid, ConvertError> {
    let parts = MapParts {
        stamp_ns: time_to_ns(&map.header.stamp),
        frame_id: map.header.frame_id,
        resolution_m: map.info.resolution,
        width: map.info.width,
        height: map.info.height,
        origin: transform_from_pose(&map.info.origin),
        cells: map.data,
    };
    grid_from_parts(parts, map_frame)
}

/// tapmap's grid as a nav_msgs/OccupancyGrid (for tests and for a bridge that publishes maps).
#[cfg(feature = "ros1")]
pub fn grid_to_ros(grid: &OccupancyGrid, map_frame: &str) -> nav_msgs::OccupancyGrid {
    nav_msgs::OccupancyGrid {
        header: std_msgs::Header {
            seq: 0,
            stamp: ns_to_time(grid.stamp_ns),
            frame_id: map_frame.to_string(),
        },
        info: nav_msgs::MapMetaData {
            map_load_time: ns_to_time(grid.stamp_ns),
            resolution: grid.resolution_m,
            width: grid.width,
            height: grid.height,
            origin: ros_pose(&grid.origin),
        },
        data: grid.cells_i8().collect(),
    }
}

/// A sweep in the laser's frame as one in base_link's, as the executor reads it (beam angles
/// counter-clockwise from the robot's x axis).
///
/// When the laser sits at base_link's origin (turned or not) the beams are only re-labelled.
/// Otherwise each return is moved into base_link and binned again on the same angular grid,
/// keeping the nearest return per beam.
#[cfg(feature = "ros1")]
pub fn scan_to_base_link(scan: &sensor_msgs::LaserScan, base_from_laser: &Transform3) -> LaserScan {
    sweep_to_base_link(
        &Sweep {
            stamp_ns: time_to_ns(&scan.header.stamp),
            angle_min: scan.angle_min,
            angle_increment: scan.angle_increment,
            range_min: scan.range_min,
            range_max: scan.range_max,
            ranges: &scan.ranges,
        },
        base_from_laser,
    )
}

/// A LiDAR sweep in the laser's frame, whichever ROS it came from.
#[derive(Debug, Clone, Copy)]
pub struct Sweep<'a> {
    pub stamp_ns: u64,
    pub angle_min: f32,
    pub angle_increment: f32,
    pub range_min: f32,
    pub range_max: f32,
    pub ranges: &'a [f32],
}

/// [`scan_to_base_link`] for any ROS's sweep.
pub fn sweep_to_base_link(scan: &Sweep<'_>, base_from_laser: &Transform3) -> LaserScan {
    let stamp_ns = scan.stamp_ns;
    let yaw = base_from_laser.yaw_rad() as f32;
    let offset = base_from_laser.translation[0].hypot(base_from_laser.translation[1]);
    if offset < 1e-3 {
        return LaserScan {
            stamp_ns,
            angle_min_rad: scan.angle_min + yaw,
            angle_increment_rad: scan.angle_increment,
            range_min_m: scan.range_min,
            range_max_m: scan.range_max,
            ranges_m: scan.ranges.to_vec(),
        };
    }
    let beams = scan.ranges.len();
    let mut ranges = vec![f32::INFINITY; beams];
    let increment = scan.angle_increment;
    let angle_min = scan.angle_min + yaw;
    let mut range_min = f32::INFINITY;
    let mut range_max = 0.0f32;
    // A full sweep wraps around; a partial one keeps only the returns inside its fan.
    let full = (increment.abs() * beams as f32) >= std::f32::consts::TAU - increment.abs();
    let binnable = increment.is_finite() && increment.abs() >= f32::EPSILON;
    for (i, range) in scan.ranges.iter().enumerate() {
        if !(range.is_finite() && *range >= scan.range_min && *range <= scan.range_max) {
            continue;
        }
        let angle = scan.angle_min + i as f32 * increment;
        let at = base_from_laser.apply([
            (*range * angle.cos()) as f64,
            (*range * angle.sin()) as f64,
            0.0,
        ]);
        let (bearing, distance) = (at[1].atan2(at[0]) as f32, at[0].hypot(at[1]) as f32);
        range_min = range_min.min(distance);
        range_max = range_max.max(distance);
        if !binnable {
            continue;
        }
        // How far round from the first beam, in the sweep's own direction, in [0, 2π).
        let round = if increment > 0.0 {
            (bearing - angle_min).rem_euclid(std::f32::consts::TAU)
        } else {
            (angle_min - bearing).rem_euclid(std::f32::consts::TAU)
        };
        let steps = (round / increment.abs()).round() as usize;
        if !full && steps >= beams {
            continue;
        }
        let bin = steps % beams;
        if distance < ranges[bin] {
            ranges[bin] = distance;
        }
    }
    let range_min_m = scan.range_min.min(range_min).max(0.0);
    let range_max_m = (scan.range_max + offset as f32)
        .max(range_max)
        .max(range_min_m + 0.01);
    LaserScan {
        stamp_ns,
        angle_min_rad: angle_min,
        angle_increment_rad: increment,
        range_min_m,
        range_max_m,
        ranges_m: ranges,
    }
}

/// The actionlib goal id tapmap's goal travels under. One per tapmap goal, so a re-send is
/// recognised by the action server as the same goal (and ignored when it already has it).
#[cfg(feature = "ros1")]
pub fn ros_goal_id(goal_id: u64) -> String {
    format!("tapmap-{goal_id}")
}

/// tapmap's goal id back from an actionlib id; `None` for other clients' goals (RViz's, say).
#[cfg(feature = "ros1")]
pub fn tapmap_goal_id(ros_id: &str) -> Option<u64> {
    ros_id.strip_prefix("tapmap-")?.parse().ok()
}

#[cfg(feature = "ros1")]
pub fn move_base_goal(
    goal: &NavGoal,
    map_frame: &str,
    stamp_ns: u64,
) -> move_base_msgs::MoveBaseActionGoal {
    let stamp = ns_to_time(stamp_ns);
    move_base_msgs::MoveBaseActionGoal {
        header: std_msgs::Header {
            seq: 0,
            stamp: stamp.clone(),
            frame_id: String::new(),
        },
        goal_id: actionlib_msgs::GoalID {
            stamp: stamp.clone(),
            id: ros_goal_id(goal.goal_id),
        },
        goal: move_base_msgs::MoveBaseGoal {
            target_pose: geometry_msgs::PoseStamped {
                header: std_msgs::Header {
                    seq: 0,
                    stamp,
                    frame_id: map_frame.to_string(),
                },
                pose: ros_pose(&goal.target),
            },
        },
    }
}

#[cfg(feature = "ros1")]
pub fn cancel_of(goal_id: u64) -> actionlib_msgs::GoalID {
    actionlib_msgs::GoalID {
        stamp: Time::default(),
        id: ros_goal_id(goal_id),
    }
}

/// An actionlib status as tapmap's state (PREEMPTING and RECALLING are still active; LOST is
/// a failure); `None` for a code actionlib does not define.
#[cfg(feature = "ros1")]
pub fn nav_state(status: u8) -> Option<NavState> {
    use actionlib_msgs::GoalStatus as S;
    Some(match status {
        S::PENDING => NavState::Pending,
        S::ACTIVE | S::PREEMPTING | S::RECALLING => NavState::Active,
        S::PREEMPTED | S::RECALLED => NavState::Preempted,
        S::SUCCEEDED => NavState::Succeeded,
        S::ABORTED | S::LOST => NavState::Aborted,
        S::REJECTED => NavState::Rejected,
        _ => return None,
    })
}

#[cfg(all(test, feature = "ros1"))]
mod tests {
    use super::*;

    fn ros_map(width: u32, height: u32, data: Vec<i8>) -> nav_msgs::OccupancyGrid {
        let mut map = nav_msgs::OccupancyGrid::default();
        map.header.frame_id = "map".into();
        map.header.stamp = Time {
            secs: 12,
            nsecs: 500,
        };
        map.info.width = width;
        map.info.height = height;
        map.info.resolution = 0.05;
        map.info.origin.position.x = -100.0;
        map.info.origin.position.y = -50.0;
        map.info.origin.orientation.w = 1.0;
        map.data = data;
        map
    }

    #[test]
    fn map_round_trips_cell_for_cell() {
        let data: Vec<i8> = (0..12).map(|i| [-1, 0, 100, 37][i % 4]).collect();
        let grid = grid_from_ros(ros_map(4, 3, data.clone()), "/map").expect("valid map");
        assert_eq!(grid.cells_i8().collect::<Vec<_>>(), data);
        assert_eq!(grid.stamp_ns, 12_000_000_500);
        assert_eq!(grid.origin, Pose2D::new(-100.0, -50.0, 0.0));
        let back = grid_to_ros(&grid, "map");
        assert_eq!(back.data, data);
        assert_eq!(back.info.width, 4);
    }

    #[test]
    fn bad_maps_are_refused_with_the_reason() {
        let short = grid_from_ros(ros_map(4, 3, vec![0; 11]), "map");
        assert!(matches!(
            short,
            Err(ConvertError::CellCount { cells: 11, .. })
        ));
        let mut other_frame = ros_map(1, 1, vec![0]);
        other_frame.header.frame_id = "odom".into();
        assert!(matches!(
            grid_from_ros(other_frame, "map"),
            Err(ConvertError::Frame { .. })
        ));
        let out_of_range = grid_from_ros(ros_map(1, 1, vec![101]), "map");
        assert!(matches!(out_of_range, Err(ConvertError::Invalid(_))));
        let mut unset = ros_map(1, 1, vec![0]);
        unset.info.origin.orientation.w = 0.0;
        assert!(matches!(
            grid_from_ros(unset, "map"),
            Err(ConvertError::BadOrigin)
        ));
    }

    #[test]
    fn goal_ids_round_trip_and_others_are_not_ours() {
        assert_eq!(
            tapmap_goal_id(&ros_goal_id(1_765_000_000_123)),
            Some(1_765_000_000_123)
        );
        assert_eq!(tapmap_goal_id("/rviz-1-1700000000.000"), None);
        assert_eq!(tapmap_goal_id("tapmap-x"), None);
    }

    fn sweep(ranges: Vec<f32>) -> sensor_msgs::LaserScan {
        let beams = ranges.len();
        sensor_msgs::LaserScan {
            angle_min: -std::f32::consts::PI,
            angle_max: std::f32::consts::PI,
            angle_increment: std::f32::consts::TAU / beams as f32,
            range_min: 0.05,
            range_max: 10.0,
            ranges,
            ..Default::default()
        }
    }

    #[test]
    fn a_turned_laser_at_the_origin_is_relabelled() {
        let scan = sweep(vec![1.0; 8]);
        let turned = scan_to_base_link(&scan, &Transform3::planar(0.0, 0.0, 0.5));
        assert!((turned.angle_min_rad - (-std::f32::consts::PI + 0.5)).abs() < 1e-6);
        assert_eq!(turned.ranges_m, scan.ranges);
    }

    #[test]
    fn a_laser_ahead_of_base_link_reads_further_from_base_link() {
        // A wall 1 m ahead of a laser mounted 0.2 m ahead of base_link: straight ahead of
        // base_link it is 1.2 m away.
        let beams = 720;
        let scan_ranges: Vec<f32> = (0..beams)
            .map(|i| {
                let angle = -std::f32::consts::PI + i as f32 * std::f32::consts::TAU / beams as f32;
                if angle.cos() > 0.2 {
                    1.0 / angle.cos()
                } else {
                    f32::INFINITY
                }
            })
            .collect();
        let moved = scan_to_base_link(&sweep(scan_ranges), &Transform3::planar(0.2, 0.0, 0.0));
        let ahead = moved.range_ahead(0.02).expect("a return ahead");
        assert!((ahead - 1.2).abs() < 0.01, "ahead {ahead}");
    }

    #[test]
    fn a_fan_that_wraps_behind_the_robot_keeps_its_returns() {
        // A 120° fan on a laser 0.2 m ahead, turned 150°: it covers 90° ... 210° (= -150°) in
        // base_link. Its beam 30° left of its axis looks straight back, past base_link's
        // origin, at a point 0.8 m behind it.
        let fan = sensor_msgs::LaserScan {
            angle_min: -60f32.to_radians(),
            angle_max: 60f32.to_radians(),
            angle_increment: 1f32.to_radians(),
            range_min: 0.05,
            range_max: 10.0,
            ranges: vec![1.0; 121],
            ..Default::default()
        };
        let moved = scan_to_base_link(&fan, &Transform3::planar(0.2, 0.0, 150f64.to_radians()));
        let behind = ((180.0 - 90.0) / 1.0) as usize;
        assert!((moved.angle_min_rad - 90f32.to_radians()).abs() < 1e-5);
        assert!(
            (moved.ranges_m[behind] - 0.8).abs() < 0.01,
            "{}",
            moved.ranges_m[behind]
        );
    }

    #[test]
    fn actionlib_states_map_to_tapmap_states() {
        use actionlib_msgs::GoalStatus as S;
        assert_eq!(nav_state(S::SUCCEEDED), Some(NavState::Succeeded));
        assert_eq!(nav_state(S::RECALLED), Some(NavState::Preempted));
        assert_eq!(nav_state(S::PREEMPTING), Some(NavState::Active));
        assert_eq!(nav_state(S::LOST), Some(NavState::Aborted));
        assert_eq!(nav_state(42), None);
    }
}
