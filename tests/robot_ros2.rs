//! `deploy/robot-ros2.toml` as shipped (but for the tap head, which replays WAV files instead
//! of recording a sound card, and the address of the robot's rmw_zenoh router) against the
//! ROS 2 stand-in robot (rclpy's serializer, eclipse-zenoh; slam_toolbox's transient-local /map
//! of a real map from ../shared/maps, tf, a ray-cast /scan and Nav2's NavigateToPose driving it).
//! The planner plans from the ROS 2 map, the executor drives through Nav2 and taps, and the
//! material map goes back into ROS 2. Needs the ROS 2 venv (`./test` makes it).

use crate::common;

use std::{path::PathBuf, time::Duration};

use common::{copy_zenoh_files, login, profile, ros::counter, up_with_env};
use tapmap_runtime::testing::{free_loopback_port, loopback_router};
use tapmap_schemas::Keys;

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_ros2_profile_plans_drives_through_nav2_and_taps_from_the_ros2_map() {
    let dir = tempfile::tempdir().unwrap();
    let dir = dir.path();
    copy_zenoh_files(dir);

    let tap_head = common::ros::replayed_tap_head(dir);

    // The robot's rmw_zenohd, and the ROS 2 nodes on it.
    let (_rmw_zenohd, rmw_endpoint) = loopback_router().await.expect("rmw_zenoh's router");
    let map_yaml =
        PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../shared/maps/tb3_world_gmapping.yaml");
    let _ros2 = tapmap_ros_bridge::testing::start_ros2_standin(
        &rmw_endpoint,
        &[
            "--domain",
            "0",
            "--nav2",
            "jazzy",
            "--map-yaml",
            map_yaml.to_str().unwrap(),
            "--start",
            "-2.0",
            "-0.5",
            "0.0",
            "--speed",
            "2.0",
        ],
        Duration::from_secs(90),
    )
    .unwrap_or_else(|err| panic!("{err}"));

    let robot_profile = profile(
        dir,
        "robot-ros2.toml",
        &[
            tap_head,
            ("\"tcp/127.0.0.1:7447\"", format!("{rmw_endpoint:?}")),
        ],
    );
    let endpoint = format!("tcp/127.0.0.1:{}", free_loopback_port());
    let _robot = up_with_env(
        dir,
        &robot_profile,
        &["--listen".to_string(), endpoint.clone()],
        "robot.log",
        &[("ROS_DOMAIN_ID", "0")],
    );
    let on_robot = login(dir, "robot-services.json5", &endpoint).await;
    let keys = Keys::new("robot1").unwrap();

    // The grid every service sees is the ROS 2 map (tb3_world_gmapping: 384 × 384); the
    // executor drives through Nav2, and the material map goes back into ROS 2.
    let (_, bridge) = common::ros::taps_from_the_ros_map(&on_robot, &keys, (384, 384), |s| {
        counter(s, "material_maps_sent") >= 1
    })
    .await;
    assert!(counter(&bridge, "scans") >= 1, "{bridge:?}");
}
