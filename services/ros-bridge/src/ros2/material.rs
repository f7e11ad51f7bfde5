//! The material map in ROS 2's own messages, for RViz2 and Foxglove on the robot:
//!
//! - `visualization_msgs/MarkerArray`: a DELETEALL first (so a tap the map no longer holds goes
//!   too), then a sphere per tap in the paper's colour of its class (namespace `taps`), the
//!   label and probability above it (`tap_labels`), and each fused segment's spans as line
//!   strips in their material's colour (`segments`);
//! - the material layer as a `nav_msgs/OccupancyGrid` on the SLAM map's cells: -1 where no
//!   material is known, else 1 + the class's place in the layer's class order (the paper's
//!   eight first: metal 1, plastic 2, … as tapmap_mapio's material layer orders them).

use tapmap_schemas::{FusedSegment, Material, MaterialMap, OccupancyGrid, Point2, Pose2D};

use super::{
    msgs::{
        ColorRgba, Header, MapMetaData, Marker, MarkerArray, OccupancyGrid as Ros2Grid, Point,
        Pose, Quaternion, Vector3,
    },
    nav2::ros2_time,
};

/// A planar pose as ROS 2's.
pub fn ros2_pose(pose: &Pose2D) -> Pose {
    let half = pose.yaw_rad / 2.0;
    Pose {
        position: Point {
            x: pose.x_m,
            y: pose.y_m,
            z: 0.0,
        },
        orientation: Quaternion {
            x: 0.0,
            y: 0.0,
            z: half.sin(),
            w: half.cos(),
        },
    }
}

fn color(material: Material) -> ColorRgba {
    let [r, g, b] = material.color_rgb();
    ColorRgba {
        r: f32::from(r) / 255.0,
        g: f32::from(g) / 255.0,
        b: f32::from(b) / 255.0,
        a: 1.0,
    }
}

fn at(point: &Point2, z_m: f64) -> Pose {
    let mut pose = ros2_pose(&Pose2D::new(point.x_m, point.y_m, 0.0));
    pose.position.z = z_m;
    pose
}

/// A point along a segment, a little above the map so the line shows over the wall.
fn along(segment: &FusedSegment, distance_m: f64) -> Point {
    let point = segment.point_at(distance_m);
    Point {
        x: point.x_m,
        y: point.y_m,
        z: 0.02,
    }
}

/// The whole material map as markers in `map_frame`.
pub fn marker_array(map: &MaterialMap, map_frame: &str, stamp_ns: u64) -> MarkerArray {
    let header = Header {
        stamp: ros2_time(stamp_ns),
        frame_id: map_frame.to_string(),
    };
    let marker = |ns: &str, id: usize, r#type: i32| Marker {
        header: header.clone(),
        ns: ns.to_string(),
        id: id.min(i32::MAX as usize) as i32,
        r#type,
        action: Marker::ADD,
        pose: at(&Point2::default(), 0.0),
        ..Marker::default()
    };
    let mut markers = vec![Marker {
        action: Marker::DELETEALL,
        ..marker("", 0, 0)
    }];
    for (index, stored) in map.observations.iter().enumerate() {
        let observation = &stored.observation;
        let tap_point = &observation.context.tap_point;
        let probability = observation.probability(observation.label);
        markers.push(Marker {
            pose: at(tap_point, 0.0),
            scale: Vector3 {
                x: 0.15,
                y: 0.15,
                z: 0.15,
            },
            color: color(observation.label),
            ..marker("taps", index, Marker::SPHERE)
        });
        markers.push(Marker {
            pose: at(tap_point, 0.25),
            scale: Vector3 {
                x: 0.0,
                y: 0.0,
                z: 0.12,
            },
            color: color(observation.label),
            text: format!(
                "{} {:.0}%",
                observation.label.name(),
                f64::from(probability) * 100.0
            ),
            ..marker("tap_labels", index, Marker::TEXT_VIEW_FACING)
        });
    }
    let mut span_id = 0;
    for segment in &map.segments {
        for span in &segment.spans {
            markers.push(Marker {
                scale: Vector3 {
                    x: 0.08,
                    y: 0.0,
                    z: 0.0,
                },
                color: color(span.material),
                points: vec![along(segment, span.from_m), along(segment, span.to_m)],
                ..marker("segments", span_id, Marker::LINE_STRIP)
            });
            span_id += 1;
        }
    }
    MarkerArray { markers }
}

/// The material layer on `grid`'s cells as a ROS 2 OccupancyGrid in `map_frame`.
pub fn layer_grid(grid: &OccupancyGrid, map: &MaterialMap, map_frame: &str) -> Ros2Grid {
    let layer = tapmap_mapio::material_layer(grid, map);
    Ros2Grid {
        header: Header {
            stamp: ros2_time(grid.stamp_ns),
            frame_id: map_frame.to_string(),
        },
        info: MapMetaData {
            map_load_time: ros2_time(grid.stamp_ns),
            resolution: grid.resolution_m,
            width: grid.width,
            height: grid.height,
            origin: ros2_pose(&grid.origin),
        },
        data: layer
            .into_iter()
            .map(|index| if index == 0 { -1 } else { index.min(100) as i8 })
            .collect(),
    }
}
