//! The ROS 2 messages the bridge reads, as their Jazzy definitions lay them out in CDR (field
//! order is wire order). No ROS 2 packages ship in Debian, so these are written out here; the
//! tests check their bytes and type hashes against the `rosbags` package's.

use serde::{Deserialize, Serialize};

/// A ROS 2 message type: its DDS name (the third segment of an rmw_zenoh key) and its RIHS01
/// type hash (the fourth).
pub trait Ros2Type: Serialize + for<'de> Deserialize<'de> {
    /// As `ros2 topic info` prints it.
    const NAME: &'static str;
    const DDS_NAME: &'static str;
    const TYPE_HASH: &'static str;
}

#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct Time {
    pub sec: i32,
    pub nanosec: u32,
}

#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct Header {
    pub stamp: Time,
    pub frame_id: String,
}

#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct Point {
    pub x: f64,
    pub y: f64,
    pub z: f64,
}

#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct Vector3 {
    pub x: f64,
    pub y: f64,
    pub z: f64,
}

#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct Quaternion {
    pub x: f64,
    pub y: f64,
    pub z: f64,
    pub w: f64,
}

#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct Pose {
    pub position: Point,
    pub orientation: Quaternion,
}

#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct Transform {
    pub translation: Vector3,
    pub rotation: Quaternion,
}

#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct TransformStamped {
    pub header: Header,
    pub child_frame_id: String,
    pub transform: Transform,
}

#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct MapMetaData {
    pub map_load_time: Time,
    pub resolution: f32,
    pub width: u32,
    pub height: u32,
    pub origin: Pose,
}

/// nav_msgs/msg/OccupancyGrid.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct OccupancyGrid {
    pub header: Header,
    pub info: MapMetaData,
    pub data: Vec<i8>,
}

impl Ros2Type for OccupancyGrid {
    const NAME: &'static str = "nav_msgs/msg/OccupancyGrid";
    const DDS_NAME: &'static str = "nav_msgs::msg::dds_::OccupancyGrid_";
    const TYPE_HASH: &'static str =
        "RIHS01_8d348150c12913a31ee0ec170fbf25089e4745d17035792a1ba94d6f0bc0cfc7";
}

/// tf2_msgs/msg/TFMessage (on /tf and /tf_static).
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct TFMessage {
    pub transforms: Vec<TransformStamped>,
}

impl Ros2Type for TFMessage {
    const NAME: &'static str = "tf2_msgs/msg/TFMessage";
    const DDS_NAME: &'static str = "tf2_msgs::msg::dds_::TFMessage_";
    const TYPE_HASH: &'static str =
        "RIHS01_e369d0f05a23ae52508854b66f6aa0437f3449d652e8cbf22d5abe85d020f087";
}

/// sensor_msgs/msg/LaserScan.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct LaserScan {
    pub header: Header,
    pub angle_min: f32,
    pub angle_max: f32,
    pub angle_increment: f32,
    pub time_increment: f32,
    pub scan_time: f32,
    pub range_min: f32,
    pub range_max: f32,
    pub ranges: Vec<f32>,
    pub intensities: Vec<f32>,
}

impl Ros2Type for LaserScan {
    const NAME: &'static str = "sensor_msgs/msg/LaserScan";
    const DDS_NAME: &'static str = "sensor_msgs::msg::dds_::LaserScan_";
    const TYPE_HASH: &'static str =
        "RIHS01_64c191398013af96509d518dac71d5164f9382553fce5c1f8cca5be7924bd828";
}
