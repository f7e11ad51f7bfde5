//! ROS 1 messages as the ros-bridge receives them over TCPROS: the input is a message body,
//! framed as roslibrust frames what it read (its true length first) and decoded by
//! roslibrust's serde_rosmsg as its subscriber does, then carried through the bridge's
//! conversion to tapmap's types. None may panic, hang or allocate beyond the fuzzer's bound.
//! (The frame's length itself comes from the publisher, and roslibrust reserves that much before
//! reading: a bound only roslibrust can set.)
#![no_main]

use libfuzzer_sys::fuzz_target;
use roslibrust_serde_rosmsg::from_slice;
use tapmap_ros_bridge::{
    convert,
    ros1::msgs::{actionlib_msgs, move_base_msgs, nav_msgs, sensor_msgs, tf2_msgs},
    tf::{TfBuffer, Transform3},
};

fuzz_target!(|body: &[u8]| {
    let mut frame = (body.len() as u32).to_le_bytes().to_vec();
    frame.extend_from_slice(body);
    let bytes = frame.as_slice();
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
