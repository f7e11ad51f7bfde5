//! ROS 1 messages as the ros-bridge receives them over TCPROS (roslibrust's serde_rosmsg, the
//! 4-byte length first), each decoded and then carried through the bridge's conversion to
//! tapmap's types: none may panic, hang or allocate beyond the fuzzer's bound.
#![no_main]

use libfuzzer_sys::fuzz_target;
use roslibrust_serde_rosmsg::from_slice;
use tapmap_ros_bridge::{
    convert,
    ros1::msgs::{actionlib_msgs, move_base_msgs, nav_msgs, sensor_msgs, tf2_msgs},
    tf::{TfBuffer, Transform3},
};

fuzz_target!(|bytes: &[u8]| {
    if let Ok(map) = from_slice::<nav_msgs::OccupancyGrid>(bytes) {
        let _ = convert::grid_from_ros(map, "map");
    }
    if let Ok(scan) = from_slice::<sensor_msgs::LaserScan>(bytes) {
        let _ = convert::scan_to_base_link(&scan, &Transform3::planar(0.1, 0.0, 0.3));
    }
    if let Ok(tf) = from_slice::<tf2_msgs::TFMessage>(bytes) {
        let mut buffer = TfBuffer::default();
        for t in &tf.transforms {
            buffer.insert(
                &t.header.frame_id,
                &t.child_frame_id,
                convert::transform_from_ros(&t.transform),
                convert::time_to_ns(&t.header.stamp),
            );
        }
        for t in &tf.transforms {
            let _ = buffer.lookup("map", &t.child_frame_id);
        }
    }
    if let Ok(status) = from_slice::<actionlib_msgs::GoalStatusArray>(bytes) {
        for goal in &status.status_list {
            let _ = convert::nav_state(goal.status);
            let _ = convert::tapmap_goal_id(&goal.goal_id.id);
        }
    }
    if let Ok(result) = from_slice::<move_base_msgs::MoveBaseActionResult>(bytes) {
        let _ = convert::nav_state(result.status.status);
        let _ = convert::tapmap_goal_id(&result.status.goal_id.id);
    }
    if let Ok(feedback) = from_slice::<move_base_msgs::MoveBaseActionFeedback>(bytes) {
        let _ = convert::transform_from_pose(&feedback.feedback.base_position.pose);
    }
});
