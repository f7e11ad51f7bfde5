//! ROS 2 samples as rmw_zenoh delivers them: the CDR payload (either byte order) of each type
//! the bridge subscribes to, carried through its conversion, and the 33-byte attachment. None
//! may panic, hang or allocate beyond the fuzzer's bound.
#![no_main]

use libfuzzer_sys::fuzz_target;
use tapmap_ros_bridge::{
    ros2::{grid_from_ros2, msgs, wire},
    tf::{TfBuffer, Transform3},
};

fuzz_target!(|bytes: &[u8]| {
    let _ = wire::Attachment::from_bytes(bytes);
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
});
