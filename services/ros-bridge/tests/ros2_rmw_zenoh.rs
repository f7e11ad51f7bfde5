//! ROS 2 over rmw_zenoh: the bridge's CDR is byte for byte what the Python `rosbags` package
//! serialises (a third party's serializer and type hashes); a ROS 2 robot's map and tf, put on
//! rmw_zenoh's keys with its attachment, come out as tapmap's grid and pose; and against a
//! stand-in robot built on rclpy's own serializer and eclipse-zenoh's Python API
//! (`tests/ros2_standin.py`), the bridge joins the robot's graph as a node that the robot can
//! see, gets slam_toolbox's map only because it holds a subscription token, gets a map served
//! before it joined from the publisher's cache, and refuses bad traffic.
//!
//! Needs `python3` with `rosbags`, and the venv `target/ros2-venv` with the ros-jazzy wheels,
//! eclipse-zenoh and rosbags (or `TAPMAP_ROS2_PYTHON`); `./test` makes both.

use std::{
    io::{BufRead, BufReader, Write},
    process::{Child, ChildStdin, Command, Stdio},
    time::Duration,
};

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
    typed::{self, TypedSubscriber},
    CancellationToken,
};
use tapmap_schemas::{
    Keys, LaserScan, Material, MaterialObservation, NavCancel, NavGoal, NavState, NavStatus,
    OccupancyGrid as Grid, Point2, Pose2D, RobotPose, SegmentRef, ServiceStatus, TapContext, TapId,
};
use tokio::sync::mpsc;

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

fn observation(n: u32, x: f64, label: Material) -> MaterialObservation {
    let mut probabilities = vec![0.05f32; Material::COUNT];
    probabilities[label.paper_index().expect("a paper class")] = 0.65;
    MaterialObservation {
        stamp_ns: n as u64 + 1,
        context: TapContext {
            tap_id: TapId::new(format!("ros2-tap-{n}")).expect("tap id"),
            tap_point: Point2::new(x, 0.0),
            tap_yaw_rad: -std::f64::consts::FRAC_PI_2,
            map_from_base_link: Pose2D::new(x, 0.4, -std::f64::consts::FRAC_PI_2),
            segment: Some(SegmentRef {
                segment_id: 1,
                start: Point2::new(0.0, 0.0),
                end: Point2::new(1.5, 0.0),
            }),
            ground_truth: Some(label),
        },
        classes: Material::ALL.to_vec(),
        probabilities,
        label,
        model_id: "test-model".into(),
    }
}

/// Three taps (metal, metal, wood) on one segment, with one span fused.
fn material_map() -> tapmap_schemas::MaterialMap {
    let stored = |seq: u64, x: f64, label: Material| tapmap_schemas::StoredObservation {
        seq,
        observation: observation(seq as u32, x, label),
    };
    tapmap_schemas::MaterialMap {
        seq: 3,
        observations: vec![
            stored(1, 0.2, Material::Metal),
            stored(2, 0.6, Material::Metal),
            stored(3, 1.0, Material::Wood),
        ],
        segments: vec![tapmap_schemas::FusedSegment {
            segment_id: 1,
            start: Point2::new(0.0, 0.0),
            end: Point2::new(1.5, 0.0),
            spans: vec![tapmap_schemas::MaterialSpan {
                from_m: 0.0,
                to_m: 0.8,
                material: Material::Metal,
                confidence: 0.8,
                taps: 2,
            }],
        }],
    }
}

/// The stand-in robot (`tests/ros2_standin.py`), killed when dropped; its JSON lines arrive on
/// `lines`.
struct StandinRobot {
    child: Child,
    stdin: ChildStdin,
    lines: mpsc::UnboundedReceiver<serde_json::Value>,
    /// Every line read so far.
    seen: Vec<serde_json::Value>,
}

impl Drop for StandinRobot {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

use tapmap_ros_bridge::testing::ros2_python;

impl StandinRobot {
    async fn start(endpoint: &str, domain: u32, mode: &str, side: u32) -> Self {
        Self::start_with(
            endpoint,
            domain,
            &["--mode", mode, "--side", &side.to_string()],
        )
        .await
    }

    async fn start_with(endpoint: &str, domain: u32, options: &[&str]) -> Self {
        let python = ros2_python();
        assert!(
            python.exists(),
            "{} is missing: `./test --deps-only` makes the ROS 2 venv (rclpy's wheels, \
             eclipse-zenoh, rosbags)",
            python.display()
        );
        let mut child = Command::new(&python)
            .arg(concat!(
                env!("CARGO_MANIFEST_DIR"),
                "/tests/ros2_standin.py"
            ))
            .args(["--connect", endpoint, "--domain", &domain.to_string()])
            .args(options)
            .stdin(Stdio::piped())
            .stdout(Stdio::piped())
            .stderr(Stdio::inherit())
            .spawn()
            .expect("the ROS 2 stand-in starts");
        let stdout = child.stdout.take().expect("stdout");
        let stdin = child.stdin.take().expect("stdin");
        let (tx, lines) = mpsc::unbounded_channel();
        std::thread::spawn(move || {
            for line in BufReader::new(stdout).lines().map_while(Result::ok) {
                match serde_json::from_str(&line) {
                    Ok(value) => {
                        if tx.send(value).is_err() {
                            break;
                        }
                    }
                    Err(_) => eprintln!("stand-in: {line}"),
                }
            }
        });
        let mut robot = Self {
            child,
            stdin,
            lines,
            seen: Vec::new(),
        };
        robot
            .wait_for("ready", |line| line.get("ready").is_some())
            .await;
        robot
    }

    /// The next line that `matches`, within a minute.
    async fn wait_for(
        &mut self,
        what: &str,
        matches: impl Fn(&serde_json::Value) -> bool,
    ) -> serde_json::Value {
        let found = tokio::time::timeout(Duration::from_secs(60), async {
            while let Some(line) = self.lines.recv().await {
                self.seen.push(line.clone());
                if matches(&line) {
                    return Some(line);
                }
            }
            None
        })
        .await;
        match found {
            Ok(Some(line)) => line,
            Ok(None) => panic!("the stand-in ended before {what}"),
            Err(_) => panic!("no {what} from the stand-in within a minute"),
        }
    }

    fn send(&mut self, command: &str) {
        writeln!(self.stdin, "{command}").expect("stand-in stdin");
        self.stdin.flush().expect("flush");
    }
}

struct Running {
    keys: Keys,
    observer: zenoh::Session,
    shutdown: CancellationToken,
    bridge: tokio::task::JoinHandle<Result<(), tapmap_ros_bridge::BridgeError>>,
}

/// The bridge on the Zenoh network at `endpoint`, joining the ROS 2 domain there (or on
/// the robot's own router at `ros2_connect`), once it is alive.
async fn start_bridge(endpoint: &str, domain: u32) -> Running {
    start_bridge_with(endpoint, domain, &[]).await
}

async fn start_bridge_with(endpoint: &str, domain: u32, ros2_connect: &[String]) -> Running {
    let keys = Keys::new("ros2standin").expect("keys");
    let session = loopback_client(endpoint).await.expect("bridge session");
    let mut args = RosBridgeArgs::for_master("http://127.0.0.1:11311");
    args.ros_version = RosVersion::Ros2;
    args.ros2_domain = domain;
    args.ros2_connect = ros2_connect.to_vec();
    // A listed goal that goes unmentioned this long would be given up as lost.
    args.goal_lost_s = 2.0;
    let shutdown = CancellationToken::new();
    let bridge = tokio::spawn(tapmap_ros_bridge::run(
        session,
        keys.clone(),
        args,
        shutdown.clone(),
    ));
    let running = Running {
        keys,
        observer: loopback_client(endpoint).await.expect("observer"),
        shutdown,
        bridge,
    };
    let alive = running.keys.alive(tapmap_ros_bridge::SERVICE).expect("key");
    assert!(
        tapmap_runtime::testing::wait_until_alive(
            &running.observer,
            &alive,
            Duration::from_secs(60)
        )
        .await,
        "the bridge did not come up"
    );
    running
}

impl Running {
    async fn counter(&self, name: &str) -> u64 {
        let key = self
            .keys
            .status(tapmap_ros_bridge::SERVICE)
            .expect("status key");
        match typed::get::<ServiceStatus>(&self.observer, &key, Duration::from_secs(5)).await {
            Ok(status) => status
                .counters
                .iter()
                .find(|c| c.name == name)
                .map_or(0, |c| c.value),
            Err(_) => 0,
        }
    }

    async fn stop(self) {
        self.shutdown.cancel();
        self.bridge
            .await
            .expect("bridge task")
            .expect("the bridge ran cleanly");
    }
}

async fn next<T: tapmap_schemas::Message>(subscriber: &TypedSubscriber<T>, what: &str) -> T {
    tokio::time::timeout(Duration::from_secs(60), subscriber.recv())
        .await
        .unwrap_or_else(|_| panic!("no {what} from the bridge within a minute"))
        .unwrap_or_else(|| panic!("{what} subscriber closed"))
        .message
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_robot_sees_tapmap_as_a_node_and_its_map_scan_and_tf_arrive() {
    let (_router, endpoint) = loopback_router().await.expect("router");
    let domain = 7;
    let mut robot = StandinRobot::start(&endpoint, domain, "slam", 64).await;
    let running = start_bridge(&endpoint, domain).await;
    let grids =
        TypedSubscriber::<Grid>::declare_latest(&running.observer, &running.keys.occupancy())
            .await
            .expect("grid subscriber");
    let poses =
        TypedSubscriber::<RobotPose>::declare_latest(&running.observer, &running.keys.pose())
            .await
            .expect("pose subscriber");
    let scans =
        TypedSubscriber::<LaserScan>::declare_latest(&running.observer, &running.keys.scan())
            .await
            .expect("scan subscriber");

    // The robot's graph shows the bridge as rmw_zenoh's graph cache reads it: a node in the
    // root namespace and one subscription per topic, each with the QoS a ROS 2 node would use.
    let node = robot
        .wait_for("the bridge's node token", |line| line.get("node").is_some())
        .await;
    assert_eq!(node["node"]["node"], "tapmap_bridge");
    assert_eq!(node["node"]["namespace"], "/");
    assert_eq!(node["node"]["domain"], domain);
    let mut endpoints = std::collections::BTreeMap::new();
    while endpoints.len() < 4 {
        let line = robot
            .wait_for("the bridge's subscriptions", |line| {
                line.get("endpoint").is_some()
            })
            .await;
        let endpoint = &line["endpoint"];
        assert_eq!(endpoint["kind"], "subscription", "{endpoint}");
        assert_eq!(endpoint["node"], "tapmap_bridge");
        endpoints.insert(
            endpoint["topic"].as_str().expect("topic").to_string(),
            endpoint.clone(),
        );
    }
    let qos = |topic: &str| {
        let q = &endpoints[topic]["qos"];
        (
            q["reliability"].as_str().unwrap().to_string(),
            q["durability"].as_str().unwrap().to_string(),
            q["depth"].as_u64().unwrap(),
        )
    };
    assert_eq!(
        qos("/map"),
        ("reliable".into(), "transient_local".into(), 1)
    );
    assert_eq!(qos("/tf"), ("reliable".into(), "volatile".into(), 100));
    assert_eq!(
        qos("/tf_static"),
        ("reliable".into(), "transient_local".into(), 100)
    );
    assert_eq!(qos("/scan"), ("best_effort".into(), "volatile".into(), 5));
    assert_eq!(endpoints["/map"]["type"], OccupancyGrid::DDS_NAME);
    assert_eq!(endpoints["/map"]["hash"], OccupancyGrid::TYPE_HASH);
    assert_eq!(
        endpoints["/scan"]["hash"],
        tapmap_ros_bridge::ros2::msgs::LaserScan::TYPE_HASH,
        "the stand-in reads the hash from the installed type description"
    );

    // slam_toolbox publishes its map only because the bridge's token counts as a subscriber.
    robot
        .wait_for("a map", |line| line.get("map_published").is_some())
        .await;
    let grid = next(&grids, "grid").await;
    assert_eq!((grid.width, grid.height), (64, 33));
    let cells: Vec<i8> = grid.cells_i8().collect();
    assert_eq!(cells[0], 100);
    assert_eq!(cells[3], -1);
    assert_eq!(cells[1], 0);
    assert!((grid.origin.x_m + 2.5).abs() < 1e-9 && (grid.origin.y_m + 1.0).abs() < 1e-9);

    let pose = next(&poses, "pose").await.map_from_base_link;
    let expected = compose(planar(0.4, -0.3, 0.6, 0.8), planar(1.25, 0.5, -0.28, 0.96));
    assert!(
        (pose.x_m - expected.0).abs() < 1e-9 && (pose.y_m - expected.1).abs() < 1e-9,
        "pose {pose:?}, expected {expected:?}"
    );

    // The sweep comes in base_link: the laser sits 0.2 m ahead, turned round, and sees a
    // circle of 2 m, so straight ahead is 2.2 m away and straight behind 1.8 m.
    let scan = loop {
        let scan = next(&scans, "scan").await;
        if scan.ranges_m.iter().any(|r| r.is_finite()) {
            break scan;
        }
    };
    let range_at = |bearing: f32| {
        let beams = scan.ranges_m.len() as f32;
        let step = ((bearing - scan.angle_min_rad) / scan.angle_increment_rad)
            .round()
            .rem_euclid(beams) as usize;
        scan.ranges_m[step]
    };
    assert!(
        (range_at(0.0) - 2.2).abs() < 0.02,
        "ahead: {}",
        range_at(0.0)
    );
    assert!(
        (range_at(std::f32::consts::PI) - 1.8).abs() < 0.02,
        "behind: {}",
        range_at(std::f32::consts::PI)
    );

    // The material map goes back into ROS 2: a mapper (here a queryable serving three taps
    // on the mapper's key, alive under its name) holds the map, and the robot (as RViz2
    // would) gets markers and the material layer on its map's cells.
    let queryable = typed::TypedQueryable::declare(&running.observer, &running.keys.material_map())
        .await
        .expect("map queryable");
    let served = material_map();
    let server = tokio::spawn(async move {
        while let Some(query) = queryable.recv().await {
            let _ = query.reply(&served).await;
        }
    });
    let _mapper_alive = running
        .observer
        .liveliness()
        .declare_token(running.keys.alive("mapper").expect("key"))
        .await
        .expect("the mapper's token");
    let markers = robot
        .wait_for("all three taps as markers", |line| {
            line.get("markers")
                .is_some_and(|m| m["spheres"].as_u64() == Some(3))
        })
        .await;
    let markers = &markers["markers"];
    assert_eq!(markers["attachment"], true, "{markers}");
    assert_eq!(markers["rosbags_identical"], true, "{markers}");
    assert_eq!(markers["hash_ok"], true, "{markers}");
    assert_eq!(markers["first_action"], 3, "a DELETEALL first: {markers}");
    assert_eq!(markers["frame"], "map");
    assert!(markers["lines"].as_u64().unwrap_or(0) >= 1, "{markers}");
    let texts: Vec<&str> = markers["texts"]
        .as_array()
        .expect("texts")
        .iter()
        .filter_map(|t| t.as_str())
        .collect();
    assert_eq!(
        texts.iter().filter(|t| t.starts_with("metal ")).count(),
        2,
        "{texts:?}"
    );
    assert_eq!(
        texts.iter().filter(|t| t.starts_with("wood ")).count(),
        1,
        "{texts:?}"
    );
    let layer = robot
        .wait_for("the material layer", |line| {
            line.get("layer")
                .is_some_and(|l| l["known"].as_u64() > Some(0))
        })
        .await;
    let layer = &layer["layer"];
    assert_eq!(
        (layer["width"].as_u64(), layer["height"].as_u64()),
        (Some(64), Some(33))
    );
    assert_eq!(layer["rosbags_identical"], true, "{layer}");
    assert_eq!(layer["attachment"], true, "{layer}");
    // The layer's classes are the paper's eight first, in their order.
    let metal = 1 + Material::ALL
        .iter()
        .position(|m| *m == Material::Metal)
        .expect("metal is a class") as u64;
    assert!(
        layer["classes"]
            .as_array()
            .expect("classes")
            .iter()
            .any(|c| c.as_u64() == Some(metal)),
        "{layer}"
    );
    server.abort();

    // Bad traffic is refused and counted, and the bridge goes on.
    let bad_before = running.counter("bad_messages").await;
    let scans_before = running.counter("scans").await;
    robot.send("bad");
    robot
        .wait_for("bad traffic", |line| line.get("bad_sent").is_some())
        .await;
    let deadline = tokio::time::Instant::now() + Duration::from_secs(60);
    loop {
        let bad = running.counter("bad_messages").await;
        let more_scans = running.counter("scans").await > scans_before;
        if bad >= bad_before + 5 && more_scans {
            break;
        }
        assert!(
            tokio::time::Instant::now() < deadline,
            "bad_messages went from {bad_before} to {bad}; scans after it: {more_scans}"
        );
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
    robot.send("quit");
    running.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_large_map_served_before_tapmap_joined_arrives_from_the_publishers_cache() {
    let (_router, endpoint) = loopback_router().await.expect("router");
    let domain = 8;
    // Nav2's map_server: one 4000 × 4000 map (16 MB), published once, transient local.
    let mut robot = StandinRobot::start_with(
        &endpoint,
        domain,
        &["--mode", "map_server", "--side", "4000", "--height", "4000"],
    )
    .await;
    let running = start_bridge(&endpoint, domain).await;
    let grids =
        TypedSubscriber::<Grid>::declare_latest(&running.observer, &running.keys.occupancy())
            .await
            .expect("grid subscriber");
    let grid = tokio::time::timeout(Duration::from_secs(120), grids.recv())
        .await
        .expect("the served map arrives from the publisher's cache")
        .expect("grid")
        .message;
    assert_eq!((grid.width, grid.height), (4000, 4000));
    let cells: Vec<i8> = grid.cells_i8().collect();
    assert_eq!(cells.len(), 4000 * 4000);
    assert_eq!(
        cells.iter().filter(|c| **c == 100).count(),
        cells.len().div_ceil(7) - {
            // cells both ≡ 0 (mod 7) and ≡ 3 (mod 11) were overwritten as unknown
            (0..cells.len()).step_by(7).filter(|i| i % 11 == 3).count()
        }
    );
    robot.send("quit");
    running.stop().await;
}

/// tapmap's side of navigation: goals out, their states back.
struct Navigator {
    goals: typed::TypedPublisher<NavGoal>,
    cancels: typed::TypedPublisher<NavCancel>,
    statuses: TypedSubscriber<NavStatus>,
    ended: std::collections::HashMap<u64, NavStatus>,
    active: std::collections::HashSet<u64>,
}

impl Navigator {
    async fn new(running: &Running) -> Self {
        Self {
            goals: typed::TypedPublisher::declare(&running.observer, &running.keys.nav_goal())
                .await
                .expect("goal publisher"),
            cancels: typed::TypedPublisher::declare(&running.observer, &running.keys.nav_cancel())
                .await
                .expect("cancel publisher"),
            statuses: TypedSubscriber::declare(&running.observer, &running.keys.nav_status())
                .await
                .expect("status subscriber"),
            ended: Default::default(),
            active: Default::default(),
        }
    }

    async fn send(&self, goal_id: u64, x_m: f64, y_m: f64) {
        let goal = NavGoal {
            goal_id,
            stamp_ns: 1,
            target: Pose2D::new(x_m, y_m, 0.5),
            position_tolerance_m: 0.1,
            yaw_tolerance_rad: 0.1,
        };
        self.goals.put(&goal).await.expect("goal sent");
    }

    async fn cancel(&self, goal_id: u64) {
        self.cancels
            .put(&NavCancel { goal_id })
            .await
            .expect("cancel sent");
    }

    async fn wait(&mut self, what: &str, done: impl Fn(&Self) -> bool) {
        let deadline = tokio::time::Instant::now() + Duration::from_secs(60);
        while !done(self) {
            let left = deadline.saturating_duration_since(tokio::time::Instant::now());
            let status = tokio::time::timeout(left, self.statuses.recv())
                .await
                .unwrap_or_else(|_| panic!("{what}: not within a minute; ended {:?}", self.ended))
                .expect("statuses")
                .message;
            if status.state.is_final() {
                self.ended.insert(status.goal_id, status);
            } else if status.state == NavState::Active {
                self.active.insert(status.goal_id);
            }
        }
    }

    async fn assert_ended(&mut self, goal_id: u64, state: NavState) {
        let ending = self.ending(goal_id).await;
        assert_eq!(ending.state, state, "goal {goal_id}: {ending:?}");
    }

    async fn ending(&mut self, goal_id: u64) -> NavStatus {
        self.wait(&format!("goal {goal_id}'s end"), |n| {
            n.ended.contains_key(&goal_id)
        })
        .await;
        self.ended[&goal_id].clone()
    }
}

fn goal_uuid_hex(goal_id: u64) -> String {
    tapmap_ros_bridge::ros2::nav2::goal_uuid(goal_id)
        .uuid
        .iter()
        .map(|b| format!("{b:02x}"))
        .collect()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn nav2_goals_succeed_fail_and_cancel_and_none_reaches_nav2_twice() {
    let (_router, endpoint) = loopback_router().await.expect("router");
    let domain = 9;
    let mut robot = StandinRobot::start_with(
        &endpoint,
        domain,
        &["--nav2", "jazzy", "--drop-first-reply", "--no-feedback"],
    )
    .await;
    let running = start_bridge(&endpoint, domain).await;
    let mut nav = Navigator::new(&running).await;

    // Nav2 takes goal 1 but its send_goal reply is lost: the status topic lists the goal, so
    // the bridge does not send it again (rclcpp_action would throw on the same UUID).
    nav.send(1, 1.0, 1.0).await;
    nav.assert_ended(1, NavState::Succeeded).await;
    nav.send(2, -1.0, 1.0).await;
    let rejected = nav.ending(2).await;
    assert_eq!(rejected.state, NavState::Rejected);
    nav.send(3, 1.0, -1.0).await;
    let aborted = nav.ending(3).await;
    assert_eq!(aborted.state, NavState::Aborted);
    assert!(
        aborted.detail.contains("9000") && aborted.detail.contains("no valid path"),
        "Jazzy's result says why: {:?}",
        aborted.detail
    );

    // A long goal: Nav2 says nothing more about it (no feedback, and its status is sent only on
    // a change), which must not read as a lost goal while its server is in the graph.
    nav.send(4, 6.0, 0.0).await;
    nav.wait("goal 4 active", |n| n.active.contains(&4)).await;
    tokio::time::sleep(Duration::from_secs(4)).await;
    nav.cancel(4).await;
    nav.assert_ended(4, NavState::Preempted).await;

    // Nav2 restarts under a running goal: the goal ends aborted with the reason, and the new
    // server takes the next goal.
    nav.send(5, 7.0, 0.0).await;
    nav.wait("goal 5 active", |n| n.active.contains(&5)).await;
    robot.send("restart_nav2");
    let lost = nav.ending(5).await;
    assert_eq!(lost.state, NavState::Aborted);
    assert!(
        lost.detail.contains("left the ROS graph"),
        "{:?}",
        lost.detail
    );
    robot
        .wait_for("the new Nav2", |line| line.get("nav2_started").is_some())
        .await;
    nav.send(6, 2.0, 2.0).await;
    nav.assert_ended(6, NavState::Succeeded).await;

    // Every goal reached Nav2 exactly once.
    robot.send("quit");
    while robot.lines.recv().await.is_some_and(|line| {
        robot.seen.push(line);
        true
    }) {}
    let received: Vec<String> = robot
        .seen
        .iter()
        .filter_map(|line| line.get("goal_received"))
        .map(|goal| goal["uuid"].as_str().unwrap_or_default().to_string())
        .collect();
    for goal_id in 1..=6 {
        let uuid = goal_uuid_hex(goal_id);
        assert_eq!(
            received.iter().filter(|u| **u == uuid).count(),
            1,
            "goal {goal_id} reached Nav2 {received:?}"
        );
    }
    assert!(
        !robot
            .seen
            .iter()
            .any(|line| line.get("duplicate_goal").is_some()),
        "a goal was sent twice"
    );
    assert!(robot
        .seen
        .iter()
        .any(|line| line.get("reply_dropped").is_some()));
    assert_eq!(running.counter("goals_sent").await, 6);
    assert_eq!(running.counter("goals_resent").await, 0);
    running.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_humble_nav2_that_starts_late_gets_the_goal_sent_before_it_came() {
    let (_router, endpoint) = loopback_router().await.expect("router");
    let domain = 10;
    let mut robot = StandinRobot::start_with(
        &endpoint,
        domain,
        &["--nav2", "humble", "--nav2-late", "--wrong-first-reply"],
    )
    .await;
    let running = start_bridge(&endpoint, domain).await;
    let mut nav = Navigator::new(&running).await;
    nav.send(1, 1.0, 1.0).await;
    robot.send("start_nav2");
    robot
        .wait_for("Nav2", |line| line.get("nav2_started").is_some())
        .await;
    // Its send_goal reply carried another request's sequence number: refused and counted, and
    // the status topic told the goal's fate.
    nav.assert_ended(1, NavState::Succeeded).await;
    assert!(running.counter("bad_messages").await >= 1);
    // Humble's result is empty: the status says how it ended.
    nav.send(2, 1.0, -1.0).await;
    nav.assert_ended(2, NavState::Aborted).await;
    assert!(running.counter("goals_resent").await >= 1);
    robot.send("quit");
    running.stop().await;
}

#[test]
fn nav2_type_hashes_are_ros_2s_own() {
    let output = Command::new(ros2_python())
        .arg(concat!(env!("CARGO_MANIFEST_DIR"), "/tests/nav2_types.py"))
        .output()
        .expect("the type-hash script runs");
    assert!(
        output.status.success(),
        "{}",
        String::from_utf8_lossy(&output.stderr)
    );
    let hashes: serde_json::Value = serde_json::from_slice(&output.stdout).expect("JSON");
    use tapmap_ros_bridge::ros2::msgs::{
        CancelGoal, GetResult, GoalStatusArray, NavigateToPoseFeedbackMessage, Ros2Service,
        SendGoal,
    };
    for (name, ours) in [
        (SendGoal::NAME, SendGoal::TYPE_HASH),
        (GetResult::NAME, GetResult::TYPE_HASH),
        (CancelGoal::NAME, CancelGoal::TYPE_HASH),
        (GoalStatusArray::NAME, GoalStatusArray::TYPE_HASH),
        (
            NavigateToPoseFeedbackMessage::NAME,
            NavigateToPoseFeedbackMessage::TYPE_HASH,
        ),
    ] {
        assert_eq!(hashes[name], ours, "{name}");
    }
}

#[test]
fn what_the_bridge_writes_is_what_rclpy_writes() {
    use tapmap_ros_bridge::ros2::{material, msgs};
    let scan = msgs::LaserScan {
        header: msgs::Header {
            stamp: Time {
                sec: SEC,
                nanosec: 7,
            },
            frame_id: "laser".into(),
        },
        angle_min: -3.0,
        angle_max: 3.0,
        angle_increment: 0.5,
        range_min: 0.1,
        range_max: 12.0,
        ranges: vec![1.0, 2.5, 11.5],
        intensities: vec![7.0],
        ..Default::default()
    };
    let goal_info = msgs::GoalInfo {
        goal_id: tapmap_ros_bridge::ros2::nav2::goal_uuid(12),
        stamp: Time { sec: 5, nanosec: 6 },
    };
    let statuses = msgs::GoalStatusArray {
        status_list: vec![
            msgs::GoalStatus {
                goal_info: goal_info.clone(),
                status: msgs::GoalStatus::EXECUTING,
            },
            msgs::GoalStatus {
                goal_info: goal_info.clone(),
                status: msgs::GoalStatus::ABORTED,
            },
        ],
    };
    let cancel_request = msgs::CancelGoalRequest {
        goal_info: goal_info.clone(),
    };
    let cancel_response = msgs::CancelGoalResponse {
        return_code: 2,
        goals_canceling: vec![goal_info.clone(), goal_info],
    };
    let goal = tapmap_ros_bridge::ros2::nav2::navigate_to_pose(
        &NavGoal {
            goal_id: 3,
            stamp_ns: 0,
            target: Pose2D::new(1.5, -2.0, 0.7),
            position_tolerance_m: 0.1,
            yaw_tolerance_rad: 0.1,
        },
        "map",
        1_765_000_000_123_000_000,
    );
    let map = material_map();
    let markers = material::marker_array(&map, "map", 1_765_000_000_000_000_007);
    fn case<T: serde::Serialize>(name: &str, message: &T) -> (String, serde_json::Value, Vec<u8>) {
        (
            name.to_string(),
            serde_json::to_value(message).unwrap(),
            wire::encode(message).unwrap(),
        )
    }
    let cases = [
        case("sensor_msgs/msg/LaserScan", &scan),
        case("nav_msgs/msg/OccupancyGrid", &fixture_grid()),
        case("geometry_msgs/msg/PoseStamped", &goal.pose),
        case("action_msgs/msg/GoalStatusArray", &statuses),
        case("action_msgs/srv/CancelGoal_Request", &cancel_request),
        case("action_msgs/srv/CancelGoal_Response", &cancel_response),
        case("visualization_msgs/msg/MarkerArray", &markers),
    ];
    let mut input = String::new();
    for (name, fields, cdr) in &cases {
        let hex: String = cdr.iter().map(|b| format!("{b:02x}")).collect();
        input += &serde_json::json!({ "type": name, "fields": fields, "cdr": hex }).to_string();
        input.push('\n');
    }
    let mut child = Command::new(ros2_python())
        .arg(concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/tests/ros2_rclpy_bytes.py"
        ))
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::inherit())
        .spawn()
        .expect("rclpy's check runs (./test makes target/ros2-venv)");
    child
        .stdin
        .take()
        .expect("stdin")
        .write_all(input.as_bytes())
        .expect("written");
    let output = child.wait_with_output().expect("rclpy's check ends");
    assert!(output.status.success());
    let lines: Vec<serde_json::Value> = String::from_utf8_lossy(&output.stdout)
        .lines()
        .map(|line| serde_json::from_str(line).expect("JSON"))
        .collect();
    assert_eq!(lines.len(), cases.len());
    for line in &lines {
        assert_eq!(line["equal"], true, "{line}");
        assert_eq!(line["same_length"], true, "{line}");
        assert_eq!(line["differing"], serde_json::json!([]), "{line}");
    }
}

/// A router on `endpoint` (the robot's rmw_zenohd), as the test restarts it.
async fn router_on(endpoint: &str) -> zenoh::Session {
    let args = tapmap_runtime::CommonArgs {
        mode: tapmap_runtime::Mode::Router,
        listen: vec![endpoint.to_string()],
        connect: vec![],
        ..tapmap_runtime::CommonArgs::client_of(endpoint, "test")
    };
    let deadline = tokio::time::Instant::now() + Duration::from_secs(30);
    loop {
        match tapmap_runtime::open_session(&args).await {
            Ok(session) => return session,
            // The old router's port may take a moment to be free again.
            Err(err) if tokio::time::Instant::now() < deadline => {
                eprintln!("router not up yet: {err}");
                tokio::time::sleep(Duration::from_millis(200)).await;
            }
            Err(err) => panic!("no router on {endpoint}: {err}"),
        }
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_bridge_is_back_in_the_graph_after_the_robots_router_restarts() {
    // tapmap's own network, and the robot's rmw_zenohd apart from it.
    let (_tapmap_router, tapmap_endpoint) = loopback_router().await.expect("tapmap's router");
    let (rmw_zenohd, rmw_endpoint) = loopback_router().await.expect("the robot's router");
    let domain = 11;
    let mut robot = StandinRobot::start(&rmw_endpoint, domain, "slam", 64).await;
    let running = start_bridge_with(
        &tapmap_endpoint,
        domain,
        std::slice::from_ref(&rmw_endpoint),
    )
    .await;
    // slam_toolbox publishes its map once it sees the bridge's subscription token.
    robot
        .wait_for("a map", |line| line.get("map_published").is_some())
        .await;
    let deadline = tokio::time::Instant::now() + Duration::from_secs(60);
    while running.counter("maps").await == 0 {
        assert!(
            tokio::time::Instant::now() < deadline,
            "no map through the bridge"
        );
        tokio::time::sleep(Duration::from_millis(100)).await;
    }

    // The robot's router restarts: every token goes, and slam_toolbox stops publishing. Both
    // sides reconnect to the new router; the bridge's node and subscriptions come back, and
    // with them the map.
    rmw_zenohd.close().await.expect("router closed");
    let _new_rmw_zenohd = router_on(&rmw_endpoint).await;
    let before = running.counter("maps").await;
    let deadline = tokio::time::Instant::now() + Duration::from_secs(90);
    while running.counter("maps").await <= before + 1 {
        assert!(
            tokio::time::Instant::now() < deadline,
            "no map after the robot's router restarted (maps: {before})"
        );
        tokio::time::sleep(Duration::from_millis(200)).await;
    }
    robot.send("quit");
    running.stop().await;
}
