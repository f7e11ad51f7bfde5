//! The ROS fuzz targets' seeds (`fuzz/seeds/ros1`, `fuzz/seeds/ros2`) are messages of every
//! type the bridge reads, encoded as a ROS 1 publisher (roslibrust's serde_rosmsg; the body, the
//! target frames it) and a ROS 2 one over rmw_zenoh (CDR) send them. This test keeps them in step with the encoders: it fails
//! when a committed seed differs from what they write now, and each seed must decode and
//! convert. Rewrite them with `TAPMAP_WRITE_FUZZ_SEEDS=1 cargo test -p tapmap-ros-bridge --test
//! fuzz_seeds`.

use std::path::{Path, PathBuf};

use tapmap_ros_bridge::{
    convert,
    ros1::msgs::{actionlib_msgs, geometry_msgs, move_base_msgs, sensor_msgs, std_msgs, tf2_msgs},
    ros2::{self, wire},
};
use tapmap_schemas::{OccupancyGrid, Pose2D};

fn seeds(target: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../../fuzz/seeds")
        .join(target)
}

fn header(frame: &str, seq: u32) -> std_msgs::Header {
    std_msgs::Header {
        seq,
        stamp: convert::ns_to_time(1_700_000_000_250_000_000),
        frame_id: frame.to_string(),
    }
}

fn grid() -> OccupancyGrid {
    let cells = (0..12).map(|i| [-1i8, 0, 100, 42][i % 4]).collect();
    OccupancyGrid::new(5, 0.05, 4, 3, Pose2D::new(-1.0, 2.0, 0.5), cells).unwrap()
}

fn goal_status(id: &str, status: u8) -> actionlib_msgs::GoalStatus {
    actionlib_msgs::GoalStatus {
        goal_id: actionlib_msgs::GoalID {
            stamp: convert::ns_to_time(7),
            id: id.to_string(),
        },
        status,
        text: "seed".to_string(),
    }
}

fn transform(parent: &str, child: &str, x: f64, yaw: f64) -> geometry_msgs::TransformStamped {
    geometry_msgs::TransformStamped {
        header: header(parent, 3),
        child_frame_id: child.to_string(),
        transform: geometry_msgs::Transform {
            translation: geometry_msgs::Vector3 { x, y: 0.5, z: 0.0 },
            rotation: geometry_msgs::Quaternion {
                x: 0.0,
                y: 0.0,
                z: (yaw / 2.0).sin(),
                w: (yaw / 2.0).cos(),
            },
        },
    }
}

fn ros1_seeds() -> Vec<(&'static str, Vec<u8>)> {
    let to_vec = |bytes: Result<Vec<u8>, roslibrust_serde_rosmsg::Error>| bytes.unwrap();
    let scan = sensor_msgs::LaserScan {
        header: header("laser", 9),
        angle_min: -1.5,
        angle_max: 1.5,
        angle_increment: 0.75,
        time_increment: 0.0,
        scan_time: 0.1,
        range_min: 0.1,
        range_max: 12.0,
        ranges: vec![1.0, 2.5, f32::INFINITY, 0.05, 3.0],
        intensities: vec![],
    };
    let status = actionlib_msgs::GoalStatusArray {
        header: header("", 4),
        status_list: vec![
            goal_status(&convert::ros_goal_id(12), 1),
            goal_status("someone-else", 3),
        ],
    };
    let result = move_base_msgs::MoveBaseActionResult {
        header: header("", 5),
        status: goal_status(&convert::ros_goal_id(12), 4),
        ..Default::default()
    };
    let mut feedback = move_base_msgs::MoveBaseActionFeedback {
        header: header("", 6),
        status: goal_status(&convert::ros_goal_id(13), 1),
        ..Default::default()
    };
    feedback.feedback.base_position.header = header("map", 6);
    feedback.feedback.base_position.pose.orientation.w = 1.0;
    vec![
        (
            "map",
            to_vec(roslibrust_serde_rosmsg::to_vec_skip_length(
                &convert::grid_to_ros(&grid(), "map"),
            )),
        ),
        (
            "scan",
            to_vec(roslibrust_serde_rosmsg::to_vec_skip_length(&scan)),
        ),
        (
            "tf",
            to_vec(roslibrust_serde_rosmsg::to_vec_skip_length(
                &tf2_msgs::TFMessage {
                    transforms: vec![
                        transform("map", "odom", 1.0, 0.3),
                        transform("odom", "base_link", 2.0, -0.2),
                    ],
                },
            )),
        ),
        (
            "status",
            to_vec(roslibrust_serde_rosmsg::to_vec_skip_length(&status)),
        ),
        (
            "result",
            to_vec(roslibrust_serde_rosmsg::to_vec_skip_length(&result)),
        ),
        (
            "feedback",
            to_vec(roslibrust_serde_rosmsg::to_vec_skip_length(&feedback)),
        ),
    ]
}

fn ros2_seeds() -> Vec<(&'static str, Vec<u8>)> {
    let ros1 = convert::grid_to_ros(&grid(), "map");
    let o = &ros1.info.origin;
    let mut map = ros2::msgs::OccupancyGrid::default();
    map.header.frame_id = "map".into();
    map.header.stamp.sec = 1_700_000_000;
    map.info.resolution = ros1.info.resolution;
    map.info.width = ros1.info.width;
    map.info.height = ros1.info.height;
    map.info.origin.position.x = o.position.x;
    map.info.origin.position.y = o.position.y;
    map.info.origin.orientation.z = o.orientation.z;
    map.info.origin.orientation.w = o.orientation.w;
    map.data = ros1.data.clone();
    let mut tf = ros2::msgs::TFMessage::default();
    for (parent, child, x) in [("map", "odom", 1.0), ("odom", "base_link", 0.5)] {
        let mut t = ros2::msgs::TransformStamped::default();
        t.header.frame_id = parent.into();
        t.child_frame_id = child.into();
        t.transform.translation.x = x;
        t.transform.rotation.w = 1.0;
        tf.transforms.push(t);
    }
    let attachment = wire::Attachment {
        sequence_number: 41,
        source_timestamp_ns: 1_700_000_000_000_000_000,
        source_gid: *b"0123456789abcdef",
    };
    use ros2::msgs;
    let scan = msgs::LaserScan {
        angle_min: -3.1,
        angle_increment: 0.1,
        range_max: 8.0,
        ranges: vec![1.0, 2.0, f32::INFINITY, 0.5],
        ..Default::default()
    };
    let goal_info = msgs::GoalInfo {
        goal_id: ros2::nav2::goal_uuid(12),
        stamp: msgs::Time::default(),
    };
    let statuses = msgs::GoalStatusArray {
        status_list: vec![msgs::GoalStatus {
            goal_info: goal_info.clone(),
            status: msgs::GoalStatus::EXECUTING,
        }],
    };
    let feedback = msgs::NavigateToPoseFeedbackMessage {
        goal_id: goal_info.goal_id,
        ..Default::default()
    };
    let result = msgs::GetResultResponse {
        status: msgs::GoalStatus::ABORTED,
        result: msgs::NavigateToPoseResult {
            error_code: 9000,
            error_msg: "no valid path".into(),
        },
    };
    let cancel = msgs::CancelGoalResponse {
        return_code: 0,
        goals_canceling: vec![goal_info],
    };
    let markers = msgs::MarkerArray {
        markers: vec![msgs::Marker {
            ns: "taps".into(),
            r#type: msgs::Marker::SPHERE,
            text: "metal 90%".into(),
            points: vec![msgs::Point::default()],
            ..Default::default()
        }],
    };
    let token = ros2::graph::NodeName {
        domain: 0,
        zid: "8b4b7d2b".into(),
        node_id: 0,
        namespace: "/".into(),
        name: "bt_navigator".into(),
        enclave: "/".into(),
    }
    .entity_token(
        3,
        ros2::graph::EntityKind::Service,
        &ros2::graph::TopicName {
            topic: "/navigate_to_pose/_action/send_goal".into(),
            dds_type: "nav2_msgs::action::dds_::NavigateToPose_SendGoal_".into(),
            type_hash: "TypeHashNotSupported".into(),
            qos: ros2::graph::Qos::reliable(10),
        },
    );
    vec![
        ("map", wire::encode(&map).unwrap()),
        ("tf", wire::encode(&tf).unwrap()),
        ("attachment", attachment.to_bytes().to_vec()),
        ("scan", wire::encode(&scan).unwrap()),
        ("goal_status", wire::encode(&statuses).unwrap()),
        ("feedback", wire::encode(&feedback).unwrap()),
        ("get_result", wire::encode(&result).unwrap()),
        ("cancel_goal", wire::encode(&cancel).unwrap()),
        ("markers", wire::encode(&markers).unwrap()),
        ("token", token.into_bytes()),
    ]
}

fn check_or_write(target: &str, made: Vec<(&'static str, Vec<u8>)>) {
    let folder = seeds(target);
    let write = std::env::var_os("TAPMAP_WRITE_FUZZ_SEEDS").is_some();
    if write {
        std::fs::create_dir_all(&folder).unwrap();
    }
    for (name, bytes) in made {
        let path = folder.join(name);
        if write {
            std::fs::write(&path, &bytes).unwrap();
            continue;
        }
        let committed = std::fs::read(&path).unwrap_or_else(|err| {
            panic!("{}: {err} (write the seeds: see this file)", path.display())
        });
        assert_eq!(
            committed,
            bytes,
            "{} differs from what the encoder writes now (rewrite the seeds: see this file)",
            path.display()
        );
    }
}

#[test]
fn ros1_seeds_are_what_a_publisher_sends_and_the_bridge_reads_them() {
    let made = ros1_seeds();
    // As roslibrust hands a received frame to the decoder: its length, then the body.
    let frame = |body: &[u8]| [&(body.len() as u32).to_le_bytes()[..], body].concat();
    let map = roslibrust_serde_rosmsg::from_slice(&frame(&made[0].1)).unwrap();
    let read = convert::grid_from_ros(map, "map").unwrap();
    assert!(read.cells_i8().eq(grid().cells_i8()));
    assert!((read.origin.yaw_rad - 0.5).abs() < 1e-12);
    let status: actionlib_msgs::GoalStatusArray =
        roslibrust_serde_rosmsg::from_slice(&frame(&made[3].1)).unwrap();
    assert_eq!(
        convert::tapmap_goal_id(&status.status_list[0].goal_id.id),
        Some(12)
    );
    check_or_write("ros1", made);
}

#[test]
fn ros2_seeds_are_what_rmw_zenoh_carries_and_the_bridge_reads_them() {
    let made = ros2_seeds();
    let map = wire::decode::<ros2::msgs::OccupancyGrid>(&made[0].1).unwrap();
    let read = ros2::grid_from_ros2(map, "map").unwrap();
    assert!(read.cells_i8().eq(grid().cells_i8()));
    assert_eq!(read.width, 4);
    let tf = wire::decode::<ros2::msgs::TFMessage>(&made[1].1).unwrap();
    assert_eq!(tf.transforms.len(), 2);
    assert_eq!(
        wire::Attachment::from_bytes(&made[2].1)
            .unwrap()
            .sequence_number,
        41
    );
    let statuses = wire::decode::<ros2::msgs::GoalStatusArray>(&made[4].1).unwrap();
    assert_eq!(
        ros2::nav2::goal_of_uuid(&statuses.status_list[0].goal_info.goal_id),
        Some(12)
    );
    let token = std::str::from_utf8(&made[9].1).unwrap();
    assert!(ros2::graph::parse_token(token).is_some());
    check_or_write("ros2", made);
}
