//! ROS 2 as rmw_zenoh delivers it: the CDR payload (either byte order) of each type the bridge
//! reads (the map, tf, the LiDAR, Nav2's status, feedback and service replies, Humble's and
//! Jazzy's), carried through its conversion; the 33-byte attachment; and liveliness token keys
//! as the bridge reads them (the bytes as text). None may panic, hang or allocate beyond the
//! fuzzer's bound.
#![no_main]

use libfuzzer_sys::fuzz_target;
use tapmap_ros_bridge::{
    convert::{sweep_to_base_link, Sweep},
    ros2::{graph, grid_from_ros2, msgs, nav2, wire},
    tf::{TfBuffer, Transform3},
};

fuzz_target!(|bytes: &[u8]| {
    let _ = wire::Attachment::from_bytes(bytes);
    if let Ok(text) = std::str::from_utf8(bytes) {
        if let Some(entity) = graph::parse_token(text) {
            if let Some((_, _, hash)) = entity.topic {
                let _ = nav2::Distro::of_hash(&hash);
            }
        }
    }
    if let Ok(map) = wire::decode::<msgs::OccupancyGrid>(bytes) {
        let _ = grid_from_ros2(map, "map");
    }
    if let Ok(tf) = wire::decode::<msgs::TFMessage>(bytes) {
        let mut buffer = TfBuffer::default();
        for t in &tf.transforms {
            let [tx, ty, tz] = [t.transform.translation.x, t.transform.translation.y, t.transform.translation.z];
            let r = &t.transform.rotation;
            buffer.insert(
                &t.header.frame_id,
                &t.child_frame_id,
                Transform3 { translation: [tx, ty, tz], rotation: [r.x, r.y, r.z, r.w] },
                0,
            );
            let _ = buffer.lookup("map", &t.child_frame_id);
        }
    }
    if let Ok(scan) = wire::decode::<msgs::LaserScan>(bytes) {
        let sweep = Sweep {
            stamp_ns: 0,
            angle_min: scan.angle_min,
            angle_increment: scan.angle_increment,
            range_min: scan.range_min,
            range_max: scan.range_max,
            ranges: &scan.ranges,
        };
        let _ = sweep_to_base_link(&sweep, &Transform3::planar(0.2, 0.0, 3.0));
    }
    if let Ok(statuses) = wire::decode::<msgs::GoalStatusArray>(bytes) {
        for status in &statuses.status_list {
            let _ = nav2::goal_of_uuid(&status.goal_info.goal_id);
            let _ = nav2::nav_state(status.status);
        }
    }
    let _ = wire::decode::<msgs::NavigateToPoseFeedbackMessage>(bytes);
    let _ = wire::decode::<msgs::SendGoalResponse>(bytes);
    let _ = wire::decode::<msgs::GetResultResponse>(bytes);
    let _ = wire::decode::<msgs::HumbleGetResultResponse>(bytes);
    let _ = wire::decode::<msgs::CancelGoalResponse>(bytes);
    let _ = wire::decode::<msgs::MarkerArray>(bytes);
});
