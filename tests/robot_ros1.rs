//! `deploy/robot-ros1.toml` as shipped (but for the tap head, which replays WAV files instead
//! of recording a sound card) against real ROS 1 processes: Debian's rosmaster and the rospy
//! stand-in for GMapping and move_base, serving a real GMapping map from ../shared/maps. The
//! planner plans from the ROS map, the executor drives through move_base's actionlib topics and
//! taps. Needs Debian's ROS 1 packages (`.ci/run` installs them).

use crate::common;

use std::{path::PathBuf, time::Duration};

use common::{copy_zenoh_files, login, profile, up_with_env};
use tapmap_runtime::testing::free_loopback_port;
use tapmap_schemas::Keys;

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_ros1_profile_plans_drives_and_taps_from_the_ros_map() {
    let dir = tempfile::tempdir().unwrap();
    let dir = dir.path();
    copy_zenoh_files(dir);
    let ros_logs = dir.join("ros");
    std::fs::create_dir_all(&ros_logs).unwrap();

    let tap_head = common::ros::replayed_tap_head(dir);

    let map_yaml =
        PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../shared/maps/tb3_world_gmapping.yaml");
    let ros = tapmap_ros_bridge::testing::start_ros(
        &[
            "--map-yaml",
            map_yaml.to_str().unwrap(),
            "--start",
            "-2.0",
            "-0.5",
            "0.0",
            "--speed",
            "2.0",
        ],
        &ros_logs,
        Duration::from_secs(90),
    )
    .unwrap_or_else(|err| panic!("{err}"));

    let robot_profile = profile(dir, "robot-ros1.toml", &[tap_head]);
    let endpoint = format!("tcp/127.0.0.1:{}", free_loopback_port());
    let ros_logs = ros_logs.to_str().unwrap();
    let _robot = up_with_env(
        dir,
        &robot_profile,
        &["--listen".to_string(), endpoint.clone()],
        "robot.log",
        &[
            ("ROS_MASTER_URI", ros.master_uri.as_str()),
            ("ROS_IP", "127.0.0.1"),
            ("ROS_HOME", ros_logs),
            ("ROS_LOG_DIR", ros_logs),
        ],
    );
    let on_robot = login(dir, "robot-services.json5", &endpoint).await;
    let keys = Keys::new("robot1").unwrap();

    // The grid every service sees is GMapping's map (the stand-in serves the 384 × 384 map).
    common::ros::taps_from_the_ros_map(&on_robot, &keys, (384, 384), |_| true).await;
    drop(ros);
}
