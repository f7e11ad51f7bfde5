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

/// A ROS 2 service type: the DDS name and RIHS01 hash rmw_zenoh puts in the service's key (the
/// service type's, with `Request_`/`Response_` dropped), and its request and response.
pub trait Ros2Service {
    const NAME: &'static str;
    const DDS_NAME: &'static str;
    /// Jazzy's and later distributions' hash (Humble writes `TypeHashNotSupported`).
    const TYPE_HASH: &'static str;
}

/// builtin_interfaces/msg/Duration.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct Duration {
    pub sec: i32,
    pub nanosec: u32,
}

/// unique_identifier_msgs/msg/UUID: 16 bytes, no length on the wire.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub struct Uuid {
    pub uuid: [u8; 16],
}

/// geometry_msgs/msg/PoseStamped.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct PoseStamped {
    pub header: Header,
    pub pose: Pose,
}

/// action_msgs/msg/GoalInfo.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct GoalInfo {
    pub goal_id: Uuid,
    pub stamp: Time,
}

/// action_msgs/msg/GoalStatus.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct GoalStatus {
    pub goal_info: GoalInfo,
    pub status: i8,
}

impl GoalStatus {
    pub const UNKNOWN: i8 = 0;
    pub const ACCEPTED: i8 = 1;
    pub const EXECUTING: i8 = 2;
    pub const CANCELING: i8 = 3;
    pub const SUCCEEDED: i8 = 4;
    pub const CANCELED: i8 = 5;
    pub const ABORTED: i8 = 6;
}

/// action_msgs/msg/GoalStatusArray: an action's `_action/status` topic (transient local).
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct GoalStatusArray {
    pub status_list: Vec<GoalStatus>,
}

impl Ros2Type for GoalStatusArray {
    const NAME: &'static str = "action_msgs/msg/GoalStatusArray";
    const DDS_NAME: &'static str = "action_msgs::msg::dds_::GoalStatusArray_";
    const TYPE_HASH: &'static str =
        "RIHS01_6c1684b00f177d37438febe6e709fc4e2b0d4248dca4854946f9ed8b30cda83e";
}

/// nav2_msgs/action/NavigateToPose_Goal.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct NavigateToPoseGoal {
    pub pose: PoseStamped,
    /// Empty: Nav2's default behaviour tree.
    pub behavior_tree: String,
}

/// nav2_msgs/action/NavigateToPose_SendGoal_Request.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct SendGoalRequest {
    pub goal_id: Uuid,
    pub goal: NavigateToPoseGoal,
}

/// nav2_msgs/action/NavigateToPose_SendGoal_Response.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct SendGoalResponse {
    pub accepted: bool,
    pub stamp: Time,
}

/// nav2_msgs/action/NavigateToPose_SendGoal.
pub struct SendGoal;

impl Ros2Service for SendGoal {
    const NAME: &'static str = "nav2_msgs/action/NavigateToPose_SendGoal";
    const DDS_NAME: &'static str = "nav2_msgs::action::dds_::NavigateToPose_SendGoal_";
    const TYPE_HASH: &'static str =
        "RIHS01_a4fcb3bee1bf32e21a0e541a943b221aa0826996e2c98f079b47022b256f48b5";
}

/// nav2_msgs/action/NavigateToPose_GetResult_Request.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct GetResultRequest {
    pub goal_id: Uuid,
}

/// Jazzy's nav2_msgs/action/NavigateToPose_Result.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct NavigateToPoseResult {
    pub error_code: u16,
    pub error_msg: String,
}

/// Jazzy's nav2_msgs/action/NavigateToPose_GetResult_Response.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct GetResultResponse {
    pub status: i8,
    pub result: NavigateToPoseResult,
}

/// std_msgs/msg/Empty: ROS 2 gives an empty message one byte.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct Empty {
    pub structure_needs_at_least_one_member: u8,
}

/// Humble's nav2_msgs/action/NavigateToPose_Result (`std_msgs/Empty result`).
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct HumbleNavigateToPoseResult {
    pub result: Empty,
}

/// Humble's nav2_msgs/action/NavigateToPose_GetResult_Response.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct HumbleGetResultResponse {
    pub status: i8,
    pub result: HumbleNavigateToPoseResult,
}

/// nav2_msgs/action/NavigateToPose_GetResult.
pub struct GetResult;

impl Ros2Service for GetResult {
    const NAME: &'static str = "nav2_msgs/action/NavigateToPose_GetResult";
    const DDS_NAME: &'static str = "nav2_msgs::action::dds_::NavigateToPose_GetResult_";
    const TYPE_HASH: &'static str =
        "RIHS01_c407920357d566771e8882b4ef4d1f1a84ee922d609920ccd57faa6d6e391dc5";
}

/// action_msgs/srv/CancelGoal_Request.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct CancelGoalRequest {
    pub goal_info: GoalInfo,
}

/// action_msgs/srv/CancelGoal_Response.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct CancelGoalResponse {
    pub return_code: i8,
    pub goals_canceling: Vec<GoalInfo>,
}

/// action_msgs/srv/CancelGoal.
pub struct CancelGoal;

impl Ros2Service for CancelGoal {
    const NAME: &'static str = "action_msgs/srv/CancelGoal";
    const DDS_NAME: &'static str = "action_msgs::srv::dds_::CancelGoal_";
    const TYPE_HASH: &'static str =
        "RIHS01_573d8b0a534451d7bc2ac8c5ffde8ac14b8593b7001175d0cd6516dcbeb8689a";
}

/// nav2_msgs/action/NavigateToPose_Feedback (Humble's and Jazzy's).
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct NavigateToPoseFeedback {
    pub current_pose: PoseStamped,
    pub navigation_time: Duration,
    pub estimated_time_remaining: Duration,
    pub number_of_recoveries: i16,
    pub distance_remaining: f32,
}

/// nav2_msgs/action/NavigateToPose_FeedbackMessage: the action's `_action/feedback` topic.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct NavigateToPoseFeedbackMessage {
    pub goal_id: Uuid,
    pub feedback: NavigateToPoseFeedback,
}

impl Ros2Type for NavigateToPoseFeedbackMessage {
    const NAME: &'static str = "nav2_msgs/action/NavigateToPose_FeedbackMessage";
    const DDS_NAME: &'static str = "nav2_msgs::action::dds_::NavigateToPose_FeedbackMessage_";
    const TYPE_HASH: &'static str =
        "RIHS01_9d1f6fa2eb975ce733b419ac2e97b134d8ff92b6478b6559feed9a50bdfd82b3";
}

/// std_msgs/msg/ColorRGBA.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct ColorRgba {
    pub r: f32,
    pub g: f32,
    pub b: f32,
    pub a: f32,
}

/// visualization_msgs/msg/UVCoordinate.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct UvCoordinate {
    pub u: f32,
    pub v: f32,
}

/// visualization_msgs/msg/MeshFile.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct MeshFile {
    pub filename: String,
    pub data: Vec<u8>,
}

/// sensor_msgs/msg/CompressedImage.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct CompressedImage {
    pub header: Header,
    pub format: String,
    pub data: Vec<u8>,
}

/// visualization_msgs/msg/Marker (Humble's and Jazzy's).
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct Marker {
    pub header: Header,
    pub ns: String,
    pub id: i32,
    pub r#type: i32,
    pub action: i32,
    pub pose: Pose,
    pub scale: Vector3,
    pub color: ColorRgba,
    pub lifetime: Duration,
    pub frame_locked: bool,
    pub points: Vec<Point>,
    pub colors: Vec<ColorRgba>,
    pub texture_resource: String,
    pub texture: CompressedImage,
    pub uv_coordinates: Vec<UvCoordinate>,
    pub text: String,
    pub mesh_resource: String,
    pub mesh_file: MeshFile,
    pub mesh_use_embedded_materials: bool,
}

impl Marker {
    pub const SPHERE: i32 = 2;
    pub const LINE_STRIP: i32 = 4;
    pub const TEXT_VIEW_FACING: i32 = 9;
    pub const ADD: i32 = 0;
    pub const DELETEALL: i32 = 3;
}

/// visualization_msgs/msg/MarkerArray.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct MarkerArray {
    pub markers: Vec<Marker>,
}

impl Ros2Type for MarkerArray {
    const NAME: &'static str = "visualization_msgs/msg/MarkerArray";
    const DDS_NAME: &'static str = "visualization_msgs::msg::dds_::MarkerArray_";
    const TYPE_HASH: &'static str =
        "RIHS01_86cb8800b6fb05b5eff1abd7a56f62a5641d3ae9a1c29e78e67e704f1d067dcf";
}
