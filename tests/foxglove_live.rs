//! tapmap in Foxglove: during a real `tapmap mission`, a client that speaks the Foxglove
//! WebSocket protocol (written here from the protocol's spec: JSON control messages, binary
//! message frames) connects, subscribes and decodes markers as they arrive; after it, the
//! mission's `mission.mcap` is read with PyPI's `mcap` package (an independent reader) and
//! checked against the report.
//!
//! Needs `python3` with `mcap` (`./test` installs it).

use std::{
    collections::{BTreeMap, BTreeSet},
    path::{Path, PathBuf},
    process::Command,
    time::{Duration, Instant},
};

use foxglove::messages::{FrameTransforms, Grid, SceneUpdate};
use futures_util::{SinkExt, StreamExt};
use prost::Message as _;
use tapmap_runtime::testing;
use tokio_tungstenite::tungstenite::{self, client::IntoClientRequest, http::HeaderValue};

use crate::common;

const MISSION_TIMEOUT: Duration = Duration::from_secs(600);

fn world(name: &str) -> PathBuf {
    common::repo().join("worlds").join(format!("{name}.yaml"))
}

/// One message the server sent on a channel.
struct Received {
    topic: String,
    log_time_ns: u64,
    payload: Vec<u8>,
}

/// A Foxglove WebSocket client: the advertised channels, and what arrived on them.
struct FoxgloveClient {
    socket: tokio_tungstenite::WebSocketStream<
        tokio_tungstenite::MaybeTlsStream<tokio::net::TcpStream>,
    >,
    /// channel id → (topic, schema name)
    channels: BTreeMap<u64, (String, String)>,
    /// subscription id → topic
    subscriptions: BTreeMap<u32, String>,
}

impl FoxgloveClient {
    async fn connect(port: u16, timeout: Duration) -> Self {
        let deadline = Instant::now() + timeout;
        loop {
            let mut request = format!("ws://127.0.0.1:{port}")
                .into_client_request()
                .unwrap();
            request.headers_mut().insert(
                "Sec-WebSocket-Protocol",
                HeaderValue::from_static("foxglove.sdk.v1"),
            );
            match tokio_tungstenite::connect_async(request).await {
                Ok((socket, response)) => {
                    assert_eq!(
                        response.headers().get("Sec-WebSocket-Protocol"),
                        Some(&HeaderValue::from_static("foxglove.sdk.v1")),
                        "the server must agree on the subprotocol"
                    );
                    return Self {
                        socket,
                        channels: BTreeMap::new(),
                        subscriptions: BTreeMap::new(),
                    };
                }
                Err(err) => {
                    assert!(
                        Instant::now() < deadline,
                        "the Foxglove server never came up: {err}"
                    );
                    tokio::time::sleep(Duration::from_millis(100)).await;
                }
            }
        }
    }

    /// Reads frames until one message arrives on a subscribed channel (handling the control
    /// messages on the way); `None` when the server closed the connection.
    async fn next(&mut self) -> Option<Received> {
        loop {
            let frame = tokio::time::timeout(Duration::from_secs(60), self.socket.next())
                .await
                .expect("the server went silent for a minute")?;
            match frame {
                Ok(tungstenite::Message::Text(text)) => {
                    let message: serde_json::Value = serde_json::from_str(&text).unwrap();
                    if message["op"] == "advertise" {
                        self.take_advertise(&message).await;
                    }
                }
                Ok(tungstenite::Message::Binary(bytes)) => {
                    // Opcode 1: message data (u32 subscription id, u64 log time, payload).
                    if bytes.first() == Some(&1) && bytes.len() >= 13 {
                        let subscription = u32::from_le_bytes(bytes[1..5].try_into().unwrap());
                        let log_time_ns = u64::from_le_bytes(bytes[5..13].try_into().unwrap());
                        let topic = self.subscriptions[&subscription].clone();
                        return Some(Received {
                            topic,
                            log_time_ns,
                            payload: bytes[13..].to_vec(),
                        });
                    }
                }
                Ok(tungstenite::Message::Close(_)) | Err(_) => return None,
                Ok(_) => {}
            }
        }
    }

    /// Subscribes to every advertised channel tapmap draws with.
    async fn take_advertise(&mut self, message: &serde_json::Value) {
        let mut subscribe = Vec::new();
        for channel in message["channels"].as_array().unwrap() {
            let id = channel["id"].as_u64().unwrap();
            let topic = channel["topic"].as_str().unwrap().to_string();
            let schema = channel["schemaName"].as_str().unwrap_or("").to_string();
            self.channels.insert(id, (topic.clone(), schema));
            let subscription = self.subscriptions.len() as u32 + 1;
            self.subscriptions.insert(subscription, topic);
            subscribe.push(serde_json::json!({"id": subscription, "channelId": id}));
        }
        let request = serde_json::json!({"op": "subscribe", "subscriptions": subscribe});
        self.socket
            .send(tungstenite::Message::Text(request.to_string().into()))
            .await
            .unwrap();
    }
}

fn read_mcap(path: &Path) -> serde_json::Value {
    let output = Command::new("python3")
        .arg(common::repo().join("tests/python/read_mcap.py"))
        .arg(path)
        .output()
        .expect("python3 runs");
    assert!(
        output.status.success(),
        "PyPI's mcap could not read {} (install it: python3 -m pip install mcap): {}",
        path.display(),
        String::from_utf8_lossy(&output.stderr)
    );
    serde_json::from_slice(&output.stdout).unwrap()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn foxglove_sees_the_mission_live_and_its_mcap_replays_it() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("run");
    let endpoint = format!("tcp/127.0.0.1:{}", testing::free_loopback_port());
    let port = testing::free_loopback_port();
    let log = std::fs::File::create(dir.path().join("mission.log")).unwrap();
    // At 20× real time the small world takes several seconds: markers arrive while we watch.
    let mut mission = common::Stopped(
        Command::new(env!("CARGO_BIN_EXE_tapmap"))
            .args(["mission", "--listen", &endpoint, "--world"])
            .arg(world("small"))
            .arg("--out")
            .arg(&out)
            .args([
                "--gamma",
                "1.0",
                "--no-dashboard",
                "--real-time-factor",
                "20",
            ])
            .args(["--foxglove", &format!("127.0.0.1:{port}")])
            .stdout(log.try_clone().unwrap())
            .stderr(log)
            .spawn()
            .expect("cannot start tapmap mission"),
    );

    let mut client = FoxgloveClient::connect(port, Duration::from_secs(120)).await;
    // The router is up (the mission's Foxglove service is on it): record the deployment too.
    let recording = dir.path().join("recorded.mcap");
    let recorder = common::Stopped(
        Command::new(env!("CARGO_BIN_EXE_tapmap"))
            .args(["record", "--out"])
            .arg(&recording)
            .args(["--connect", &endpoint])
            .stdout(std::process::Stdio::null())
            .stderr(std::fs::File::create(dir.path().join("record.log")).unwrap())
            .spawn()
            .expect("cannot start tapmap record"),
    );
    let mut markers: BTreeSet<String> = BTreeSet::new();
    let mut live_markers = 0;
    let mut grids = 0;
    let mut poses = 0;
    let mut last_tap_time = 0;
    while let Some(message) = client.next().await {
        match message.topic.as_str() {
            "/taps" => {
                let update = SceneUpdate::decode(message.payload.as_slice()).unwrap();
                // A live marker is one new tap; a replay (on subscribing) holds all so far.
                if update.entities.len() == 1 && !markers.contains(&update.entities[0].id) {
                    live_markers += 1;
                    assert!(message.log_time_ns >= last_tap_time, "taps out of order");
                    last_tap_time = message.log_time_ns;
                }
                for entity in &update.entities {
                    assert!(entity.id.starts_with("tap/"), "{}", entity.id);
                    assert_eq!(entity.frame_id, "map");
                    assert_eq!(entity.spheres.len(), 1);
                    assert!(entity.metadata.iter().any(|kv| kv.key == "label"));
                    markers.insert(entity.id.clone());
                }
            }
            "/map" => {
                let grid = Grid::decode(message.payload.as_slice()).unwrap();
                // Whole rows of one int8 cell each, in the map frame.
                assert_eq!(grid.frame_id, "map");
                assert_eq!((grid.cell_stride, grid.row_stride), (1, grid.column_count));
                assert!(grid.column_count > 0 && !grid.data.is_empty());
                assert_eq!(grid.data.len() % grid.column_count as usize, 0);
                assert_eq!(grid.fields[0].name, "occupancy");
                grids += 1;
            }
            "/tf" => {
                let tf = FrameTransforms::decode(message.payload.as_slice()).unwrap();
                assert_eq!(tf.transforms[0].child_frame_id, "base_link");
                poses += 1;
            }
            _ => {}
        }
        if live_markers >= 3 && grids >= 1 && poses >= 1 {
            break;
        }
    }
    let topics: BTreeSet<&str> = client.channels.values().map(|(t, _)| t.as_str()).collect();
    for topic in tapmap_foxglove::TOPICS {
        assert!(topics.contains(topic), "{topic} not advertised: {topics:?}");
    }
    assert!(
        live_markers >= 3,
        "only {live_markers} markers arrived live ({} in all)",
        markers.len()
    );
    drop(client);

    let ok = mission.wait_success(MISSION_TIMEOUT);
    let text = std::fs::read_to_string(dir.path().join("mission.log")).unwrap_or_default();
    assert!(ok, "the mission failed:\n{text}");

    // The recording, read by an independent reader.
    let report: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("report.json")).unwrap()).unwrap();
    let taps = report["taps_total"].as_u64().unwrap();
    let sim_time_ns = (report["sim_time_s"].as_f64().unwrap() * 1e9) as u64;
    let mcap = read_mcap(&out.join("mission.mcap"));
    let channels = &mcap["channels"];
    let expect = [
        ("/map", "foxglove.Grid"),
        ("/tf", "foxglove.FrameTransforms"),
        ("/scan", "foxglove.LaserScan"),
        ("/taps", "foxglove.SceneUpdate"),
        ("/segments", "foxglove.SceneUpdate"),
        ("/plan", "foxglove.SceneUpdate"),
        ("/audio", "foxglove.RawAudio"),
        ("/mission/progress", "tapmap.MissionProgress"),
    ];
    for (topic, schema) in expect {
        let channel = &channels[topic];
        assert_eq!(channel["schema_name"], schema, "{topic}: {mcap:#}");
        assert!(channel["schema_bytes"].as_u64().unwrap() > 0, "{topic}");
        assert!(channel["count"].as_u64().unwrap() >= 1, "{topic} is empty");
        // Sim clock: nothing before the mission's start or after its end.
        assert!(
            channel["last_log_time_ns"].as_u64().unwrap() <= sim_time_ns + 1_000_000_000,
            "{topic} logged past the sim's end: {channel}"
        );
    }
    assert_eq!(channels["/taps"]["count"], taps, "one marker per tap");
    assert_eq!(channels["/audio"]["count"], taps, "one clip per tap");
    assert_eq!(channels["/mission/progress"]["message_encoding"], "json");
    for topic in ["/tf", "/taps", "/mission/progress"] {
        assert_eq!(
            channels[topic]["monotonic"], true,
            "{topic} goes back in time"
        );
    }
    // The poses span the mission: the first at the start, the last at its end.
    assert!(channels["/tf"]["first_log_time_ns"].as_u64().unwrap() < 1_000_000_000);
    let last_pose = channels["/tf"]["last_log_time_ns"].as_u64().unwrap();
    assert!(
        last_pose + 2_000_000_000 >= sim_time_ns,
        "last pose at {last_pose} ns, mission ended at {sim_time_ns} ns"
    );
    assert_eq!(mcap["progress_last"]["phase"], "Complete");
    assert_eq!(mcap["progress_last"]["taps_done"], taps);
    assert_eq!(mcap["metadata"]["tapmap"]["robot_id"], "robot1");

    // `tapmap record`, stopped like Ctrl-C, finished its file: every tap's marker is in it
    // (those before it joined came from the mapper's whole map).
    let status = recorder.stop(Duration::from_secs(60));
    let text = std::fs::read_to_string(dir.path().join("record.log")).unwrap_or_default();
    assert!(status.success(), "tapmap record failed:\n{text}");
    let recorded = read_mcap(&recording);
    assert_eq!(recorded["channels"]["/taps"]["count"], taps, "{recorded:#}");
    assert!(recorded["channels"]["/tf"]["count"].as_u64().unwrap() >= 1);
}
