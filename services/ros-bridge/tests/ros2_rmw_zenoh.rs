//! ROS 2 readiness: the bridge's CDR is byte for byte what the Python `rosbags` package
//! serialises (a third party's serializer and type hashes), and a ROS 2 robot's map and tf, put
//! on rmw_zenoh's keys with its attachment, come out as tapmap's grid and pose.
//!
//! Needs `python3` with `rosbags` (`.ci/run` installs it with pip).

use std::{process::Command, time::Duration};

use tapmap_ros_bridge::{
    ros2::{
        msgs::{
            Header, MapMetaData, OccupancyGrid, Point, Pose, Quaternion, Ros2Type, TFMessage, Time,
            Transform, TransformStamped, Vector3,
        },
        wire::{self, Attachment},
    },
    RosBridgeArgs, RosVersion,
};
use tapmap_runtime::{
    testing::{loopback_client, loopback_router},
    typed::TypedSubscriber,
    CancellationToken,
};
use tapmap_schemas::{Keys, OccupancyGrid as Grid, RobotPose};

const SEC: i32 = 1_765_000_000;

fn fixture_grid() -> OccupancyGrid {
    OccupancyGrid {
        header: Header {
            stamp: Time {
                sec: SEC,
                nanosec: 123_456_789,
            },
            frame_id: "map".into(),
        },
        info: MapMetaData {
            map_load_time: Time {
                sec: SEC,
                nanosec: 5,
            },
            resolution: 0.05,
            width: 7,
            height: 5,
            origin: Pose {
                position: Point {
                    x: -3.5,
                    y: -2.25,
                    z: 0.0,
                },
                orientation: Quaternion {
                    x: 0.0,
                    y: 0.0,
                    z: 0.6,
                    w: 0.8,
                },
            },
        },
        data: (0..35).map(|i| ((i * 37) % 102 - 1) as i8).collect(),
    }
}

fn stamped(
    parent: &str,
    child: &str,
    nanosec: u32,
    x: f64,
    y: f64,
    z: f64,
    w: f64,
) -> TransformStamped {
    TransformStamped {
        header: Header {
            stamp: Time { sec: SEC, nanosec },
            frame_id: parent.into(),
        },
        child_frame_id: child.into(),
        transform: Transform {
            translation: Vector3 { x, y, z: 0.0 },
            rotation: Quaternion {
                x: 0.0,
                y: 0.0,
                z,
                w,
            },
        },
    }
}

fn fixture_tf() -> TFMessage {
    TFMessage {
        transforms: vec![
            stamped("map", "odom", 200, 0.4, -0.3, 0.6, 0.8),
            stamped("odom", "base_link", 300, 1.25, 0.5, -0.28, 0.96),
        ],
    }
}

struct Reference {
    hash: String,
    cdr: Vec<u8>,
}

fn rosbags() -> (Reference, Reference) {
    let script = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/ros2_rosbags.py");
    let output = Command::new("python3")
        .arg(script)
        .output()
        .expect("python3 runs");
    assert!(
        output.status.success(),
        "rosbags' reference failed (install it: python3 -m pip install rosbags): {}",
        String::from_utf8_lossy(&output.stderr)
    );
    let json: serde_json::Value =
        serde_json::from_slice(&output.stdout).expect("the reference prints JSON");
    let reference = |name: &str| {
        let hex = json[name]["cdr"].as_str().expect("cdr");
        Reference {
            hash: json[name]["hash"].as_str().expect("hash").to_string(),
            cdr: (0..hex.len())
                .step_by(2)
                .map(|i| u8::from_str_radix(&hex[i..i + 2], 16).expect("hex"))
                .collect(),
        }
    };
    (reference("occupancy_grid"), reference("tf_message"))
}

#[test]
fn cdr_bytes_and_type_hashes_match_rosbags() {
    let (grid, tf) = rosbags();
    assert_eq!(wire::encode(&fixture_grid()).unwrap(), grid.cdr);
    assert_eq!(wire::encode(&fixture_tf()).unwrap(), tf.cdr);
    assert_eq!(
        wire::decode::<OccupancyGrid>(&grid.cdr).unwrap(),
        fixture_grid()
    );
    assert_eq!(wire::decode::<TFMessage>(&tf.cdr).unwrap(), fixture_tf());
    assert_eq!(OccupancyGrid::TYPE_HASH, grid.hash);
    assert_eq!(TFMessage::TYPE_HASH, tf.hash);
}

/// SE(2) composition, written out independently of the bridge's quaternions.
fn planar(x: f64, y: f64, z: f64, w: f64) -> (f64, f64, f64) {
    (x, y, 2.0 * z.atan2(w))
}

fn compose(a: (f64, f64, f64), b: (f64, f64, f64)) -> (f64, f64, f64) {
    let (c, s) = (a.2.cos(), a.2.sin());
    (a.0 + c * b.0 - s * b.1, a.1 + s * b.0 + c * b.1, a.2 + b.2)
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_ros2_robots_map_and_tf_arrive_as_tapmaps_grid_and_pose() {
    let (grid_reference, tf_reference) = rosbags();
    let (_router, endpoint) = loopback_router().await.expect("router");
    let bridge_session = loopback_client(&endpoint).await.expect("bridge session");
    let robot = loopback_client(&endpoint)
        .await
        .expect("the ROS 2 robot's session");
    let keys = Keys::new("ros2test").expect("keys");
    let grids = TypedSubscriber::<Grid>::declare_latest(&robot, &keys.occupancy())
        .await
        .expect("grid subscriber");
    let poses = TypedSubscriber::<RobotPose>::declare_latest(&robot, &keys.pose())
        .await
        .expect("pose subscriber");
    let shutdown = CancellationToken::new();
    let mut args = RosBridgeArgs::for_master("http://127.0.0.1:11311");
    args.ros_version = RosVersion::Ros2;
    args.ros2_domain = 3;
    let bridge = tokio::spawn(tapmap_ros_bridge::run(
        bridge_session,
        keys.clone(),
        args,
        shutdown.clone(),
    ));

    // What an rmw_zenoh publisher puts: rosbags' CDR on the typed key, with the attachment.
    let map_key = wire::topic_key::<OccupancyGrid>(3, "/map").unwrap();
    let tf_key = wire::topic_key::<TFMessage>(3, "/tf").unwrap();
    let publish = async |sequence_number: i64| {
        for (key, payload) in [
            (&map_key, &grid_reference.cdr),
            (&tf_key, &tf_reference.cdr),
        ] {
            let attachment = Attachment {
                sequence_number,
                source_timestamp_ns: 1_765_000_000_000_000_000,
                source_gid: [7; 16],
            };
            robot
                .put(key.as_str(), payload.clone())
                .attachment(attachment.to_bytes().to_vec())
                .await
                .expect("put");
        }
    };
    let deadline = tokio::time::Instant::now() + Duration::from_secs(60);
    let mut sequence_number = 0;
    let (grid, pose) = loop {
        sequence_number += 1;
        publish(sequence_number).await;
        let got = tokio::time::timeout(Duration::from_millis(300), async {
            let grid = grids.recv().await?.message;
            let pose = poses.recv().await?.message;
            Some((grid, pose))
        })
        .await;
        if let Ok(Some(both)) = got {
            break both;
        }
        assert!(
            tokio::time::Instant::now() < deadline,
            "no grid and pose from the bridge"
        );
    };

    let fixture = fixture_grid();
    assert_eq!((grid.width, grid.height), (7, 5));
    assert_eq!(grid.cells_i8().collect::<Vec<_>>(), fixture.data);
    assert_eq!(grid.stamp_ns, SEC as u64 * 1_000_000_000 + 123_456_789);
    assert!((grid.origin.yaw_rad - 2.0 * 0.6f64.atan2(0.8)).abs() < 1e-12);

    let expected = compose(planar(0.4, -0.3, 0.6, 0.8), planar(1.25, 0.5, -0.28, 0.96));
    let got = pose.map_from_base_link;
    assert!(
        (got.x_m - expected.0).abs() < 1e-9
            && (got.y_m - expected.1).abs() < 1e-9
            && (got.yaw_rad - expected.2).abs() < 1e-9,
        "pose {got:?}, expected {expected:?}"
    );
    shutdown.cancel();
    bridge
        .await
        .expect("bridge task")
        .expect("the bridge ran cleanly");
}
