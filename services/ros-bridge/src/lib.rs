//! The ros-bridge: the sim's twin on a real robot.
//!
//! It speaks ROS 1's own protocol (XML-RPC to the rosmaster, TCPROS to the nodes, through
//! roslibrust; no ROS install on tapmap's side) and publishes what the sim publishes, on the
//! same keys, so no other service knows which one is running:
//!
//! | ROS 1 (names configurable)                    | tapmap key     |
//! |-----------------------------------------------|----------------|
//! | `/map` nav_msgs/OccupancyGrid (GMapping)      | `map/occupancy` |
//! | `/tf`, `/tf_static`: map ← odom ← base_link    | `pose`         |
//! | `/scan` sensor_msgs/LaserScan, into base_link | `scan`         |
//! | `/move_base/goal`, `/move_base/cancel`        | ← `nav/goal`, `nav/cancel` |
//! | `/move_base/status`, `/move_base/result`      | `nav/status`   |
//!
//! Goals are confirmed through move_base's status array and re-sent until listed (see
//! [`goals`]).
//!
//! With `--ros-version 2` it joins a ROS 2 robot's graph as a node over rmw_zenoh instead (see
//! [`ros2`]): `/map` (transient local, from slam_toolbox or map_server), `/tf`, `/tf_static`
//! and `/scan` in, and `nav/goal` as Nav2 NavigateToPose goals (Humble or Jazzy).

pub mod convert;
pub mod goals;
pub mod pose;
#[cfg(feature = "ros1")]
pub mod ros1;
pub mod ros2;
pub mod testing;
pub mod tf;
mod trouble;

use std::time::Duration;

use tapmap_runtime::{CancellationToken, RuntimeError, Session};
use tapmap_schemas::Keys;

/// What a build without ROS 1 says when asked for it.
pub const NO_ROS1: &str = "this tapmap is built without ROS 1 (roslibrust, left out of the \
    default build to keep it quick): rebuild with `--features ros`, or use `--ros-version 2` \
    for a ROS 2 robot on rmw_zenoh";

/// The service's name: its liveliness token is `alive/ros-bridge`.
pub const SERVICE: &str = tapmap_schemas::services::ROS_BRIDGE;

#[derive(Debug, thiserror::Error)]
pub enum BridgeError {
    #[error(transparent)]
    Runtime(#[from] RuntimeError),
    #[error("ROS 1: {0}")]
    Ros(String),
    #[error("{0}")]
    Args(String),
}

/// Which ROS the robot runs.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum RosVersion {
    /// ROS 1 (Noetic and earlier): the rosmaster, TCPROS.
    #[value(name = "1")]
    Ros1,
    /// ROS 2 with rmw_zenoh: slam_toolbox's map, tf, the LiDAR and Nav2's NavigateToPose.
    #[value(name = "2")]
    Ros2,
}

/// The bridge's command-line options (beside the shared `CommonArgs`). Robots differ: every
/// topic and frame can be renamed.
#[derive(Debug, Clone, clap::Args)]
pub struct RosBridgeArgs {
    /// Which ROS the robot runs.
    #[arg(long, value_enum, default_value = "1")]
    pub ros_version: RosVersion,
    /// ROS 2: the domain (ROS_DOMAIN_ID), the first segment of rmw_zenoh's keys.
    #[arg(long, env = "ROS_DOMAIN_ID", default_value_t = 0)]
    pub ros2_domain: u32,
    /// ROS 2: the robot's rmw_zenoh router (e.g. tcp/192.168.1.10:7447); by default the Zenoh
    /// network tapmap is on.
    #[arg(long, value_name = "ENDPOINT")]
    pub ros2_connect: Vec<String>,
    /// The rosmaster (as ROS_MASTER_URI). Set ROS_IP or ROS_HOSTNAME to the address the robot's
    /// nodes can reach this machine at, as for any ROS node.
    #[arg(long, env = "ROS_MASTER_URI", default_value = "http://127.0.0.1:11311")]
    pub ros_master_uri: String,
    /// This node's name in the ROS graph.
    #[arg(long, default_value = "tapmap_bridge")]
    pub node_name: String,
    #[arg(long, default_value = "/map")]
    pub map_topic: String,
    #[arg(long, default_value = "/tf")]
    pub tf_topic: String,
    #[arg(long, default_value = "/tf_static")]
    pub tf_static_topic: String,
    #[arg(long, default_value = "/scan")]
    pub scan_topic: String,
    /// The action namespace of move_base (`<ns>/goal`, `<ns>/cancel`, `<ns>/status`,
    /// `<ns>/result`).
    #[arg(long, default_value = "/move_base")]
    pub move_base_ns: String,
    /// ROS 2: Nav2's NavigateToPose action (`<name>/_action/send_goal`, …).
    #[arg(long, default_value = "/navigate_to_pose")]
    pub nav2_action: String,
    /// ROS 2: the material map as visualization_msgs/MarkerArray (transient local), for RViz2.
    #[arg(long, default_value = "/material_markers")]
    pub material_markers_topic: String,
    /// ROS 2: the material layer as a nav_msgs/OccupancyGrid on the SLAM map's cells
    /// (transient local): -1 unknown, 1 + the class's index (metal 1, plastic 2, …).
    #[arg(long, default_value = "/material_layer")]
    pub material_layer_topic: String,
    /// ROS 2: the material map is sent again at most this often (ms) while it changes.
    #[arg(long, default_value_t = 1000)]
    pub material_every_ms: u64,
    #[arg(long, default_value = "map")]
    pub map_frame: String,
    #[arg(long, default_value = "base_link")]
    pub base_frame: String,
    /// Poses are published at most this often (ms); tf comes at 20–50 Hz.
    #[arg(long, default_value_t = 50)]
    pub pose_every_ms: u64,
    /// The last map is published again this often (ms) when GMapping sends none, for late
    /// joiners; 0 never. (The mapper also keeps it and answers queries.)
    #[arg(long, default_value_t = 5000)]
    pub map_republish_ms: u64,
    /// An unconfirmed goal or cancel is sent to move_base again this often (ms).
    #[arg(long, default_value_t = 500)]
    pub goal_resend_ms: u64,
    /// A goal move_base has not listed in this long is reported aborted (s).
    #[arg(long, default_value_t = 30.0)]
    pub goal_confirm_s: f64,
    /// A listed, unfinished goal missing from move_base's status this long is reported
    /// aborted (s).
    #[arg(long, default_value_t = 10.0)]
    pub goal_lost_s: f64,
}

impl RosBridgeArgs {
    /// Defaults for a rosmaster at `master_uri` (tests and embedding).
    pub fn for_master(master_uri: &str) -> Self {
        use clap::Parser;
        #[derive(clap::Parser)]
        struct Wrapper {
            #[command(flatten)]
            args: RosBridgeArgs,
        }
        let mut args = Wrapper::parse_from(["ros-bridge"]).args;
        args.ros_master_uri = master_uri.to_string();
        args
    }

    fn check(&self) -> Result<goals::GoalPolicy, BridgeError> {
        let seconds = |name: &str, value: f64| {
            if value.is_finite() && value > 0.0 {
                Ok(Duration::from_secs_f64(value))
            } else {
                Err(BridgeError::Args(format!(
                    "{name} must be a positive number of seconds, not {value}"
                )))
            }
        };
        if !self.ros_master_uri.starts_with("http://") {
            return Err(BridgeError::Args(format!(
                "--ros-master-uri must be an http:// URI, not {:?}",
                self.ros_master_uri
            )));
        }
        for (name, topic) in [
            ("--map-topic", &self.map_topic),
            ("--tf-topic", &self.tf_topic),
            ("--tf-static-topic", &self.tf_static_topic),
            ("--scan-topic", &self.scan_topic),
            ("--move-base-ns", &self.move_base_ns),
            ("--nav2-action", &self.nav2_action),
            ("--material-markers-topic", &self.material_markers_topic),
            ("--material-layer-topic", &self.material_layer_topic),
        ] {
            if !topic.starts_with('/') || topic.len() < 2 || topic.contains(char::is_whitespace) {
                return Err(BridgeError::Args(format!(
                    "{name} must be a global ROS name such as /map, not {topic:?}"
                )));
            }
        }
        if self.goal_resend_ms == 0 {
            return Err(BridgeError::Args("--goal-resend-ms must be above 0".into()));
        }
        Ok(goals::GoalPolicy {
            resend_every: Duration::from_millis(self.goal_resend_ms),
            confirm_within: seconds("--goal-confirm-s", self.goal_confirm_s)?,
            lost_after: seconds("--goal-lost-s", self.goal_lost_s)?,
            ..goals::GoalPolicy::default()
        })
    }
}

/// Runs the bridge until `shutdown`: waits for the rosmaster (logging once), then carries
/// messages both ways.
pub async fn run(
    session: Session,
    keys: Keys,
    args: RosBridgeArgs,
    shutdown: CancellationToken,
) -> Result<(), BridgeError> {
    let policy = args.check()?;
    match args.ros_version {
        #[cfg(feature = "ros1")]
        RosVersion::Ros1 => ros1::run(session, keys, args, policy, shutdown).await,
        #[cfg(not(feature = "ros1"))]
        RosVersion::Ros1 => Err(BridgeError::Args(NO_ROS1.into())),
        RosVersion::Ros2 => ros2::run(session, keys, args, policy, shutdown).await,
    }
}
