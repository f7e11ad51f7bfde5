//! tapmap as a ROS 2 node over rmw_zenoh. A ROS 2 robot running rmw_zenoh publishes on plain
//! Zenoh keys, so the bridge joins its graph as rmw_zenoh does (liveliness tokens for the node
//! and each of its subscriptions, transient-local topics through zenoh-ext's advanced
//! subscriber) and decodes the CDR itself: no ROS 2 install on tapmap's side.
//!
//! | ROS 2 (names configurable)                         | QoS                           | tapmap key |
//! |----------------------------------------------------|-------------------------------|------------|
//! | `/map` nav_msgs/msg/OccupancyGrid (slam_toolbox)   | reliable, transient local, 1  | `map/occupancy` |
//! | `/tf` tf2_msgs/msg/TFMessage                       | reliable, volatile, 100       | `pose` |
//! | `/tf_static`                                       | reliable, transient local, 100 | `pose` |
//! | `/scan` sensor_msgs/msg/LaserScan, into base_link  | sensor data (best effort, 5)  | `scan` |

use std::{
    sync::Arc,
    time::{Duration, Instant},
};

use tapmap_runtime::{
    open_session, typed::TypedPublisher, CancellationToken, CommonArgs, RuntimeError, Session,
    StatusReporter,
};
use tapmap_schemas::{Keys, LaserScan, OccupancyGrid, RobotPose, ServiceState};
use zenoh::{
    handlers::{FifoChannelHandler, RingChannel, RingChannelHandler},
    liveliness::LivelinessToken,
    pubsub::Subscriber,
    sample::Sample,
};
use zenoh_ext::{AdvancedSubscriber, AdvancedSubscriberBuilderExt, HistoryConfig, RecoveryConfig};

use super::{
    graph::{self, EntityKind, NodeName, Qos, TopicName},
    msgs::{self, Ros2Type, TFMessage},
    wire::{self, Attachment},
};
use crate::{
    convert::{self, MapParts, Sweep},
    pose::PoseFollower,
    tf::Transform3,
    trouble::Trouble,
    BridgeError, RosBridgeArgs, SERVICE,
};

/// Humble's rmw_zenoh writes this where later distributions write the RIHS01 hash.
pub const HASH_NOT_SUPPORTED: &str = "TypeHashNotSupported";

/// How long a transient-local subscription waits for a publisher's history.
const HISTORY_QUERY_TIMEOUT: Duration = Duration::from_secs(300);

pub fn time_to_ns(time: &msgs::Time) -> u64 {
    if time.sec < 0 {
        return 0;
    }
    time.sec as u64 * 1_000_000_000 + time.nanosec as u64
}

fn transform(t: &msgs::Transform) -> Transform3 {
    Transform3 {
        translation: [t.translation.x, t.translation.y, t.translation.z],
        rotation: [t.rotation.x, t.rotation.y, t.rotation.z, t.rotation.w],
    }
}

/// A ROS 2 map as tapmap's grid.
pub fn grid_from_ros2(
    map: msgs::OccupancyGrid,
    map_frame: &str,
) -> Result<OccupancyGrid, convert::ConvertError> {
    let origin = &map.info.origin;
    let parts = MapParts {
        stamp_ns: time_to_ns(&map.header.stamp),
        frame_id: map.header.frame_id,
        resolution_m: map.info.resolution,
        width: map.info.width,
        height: map.info.height,
        origin: Transform3 {
            translation: [origin.position.x, origin.position.y, origin.position.z],
            rotation: [
                origin.orientation.x,
                origin.orientation.y,
                origin.orientation.z,
                origin.orientation.w,
            ],
        },
        cells: map.data,
    };
    convert::grid_from_parts(parts, map_frame)
}

/// Why a sample from the robot was not taken.
#[derive(Debug, thiserror::Error)]
pub enum SampleError {
    #[error(
        "type hash {found} on {key} is not {name}'s ({expected}): another version of the type"
    )]
    TypeHash {
        key: String,
        found: String,
        name: &'static str,
        expected: &'static str,
    },
    #[error("no rmw_zenoh attachment on {0} (rmw_zenoh drops such samples too)")]
    NoAttachment(String),
    #[error("on {key}: {error}")]
    Wire { key: String, error: wire::WireError },
}

/// Checks what rmw_zenoh's subscribers check (the attachment, the type hash in the key), then
/// decodes the CDR.
pub fn accept<T: Ros2Type>(sample: &Sample) -> Result<(T, Attachment), SampleError> {
    let attachment = check_envelope::<T>(sample)?;
    let message =
        wire::decode::<T>(&sample.payload().to_bytes()).map_err(|error| SampleError::Wire {
            key: sample.key_expr().to_string(),
            error,
        })?;
    Ok((message, attachment))
}

fn check_envelope<T: Ros2Type>(sample: &Sample) -> Result<Attachment, SampleError> {
    let key = sample.key_expr().as_str();
    let found = key.rsplit('/').next().unwrap_or_default();
    if found != T::TYPE_HASH && found != HASH_NOT_SUPPORTED {
        return Err(SampleError::TypeHash {
            key: key.to_string(),
            found: found.to_string(),
            name: T::NAME,
            expected: T::TYPE_HASH,
        });
    }
    let bytes = sample
        .attachment()
        .ok_or_else(|| SampleError::NoAttachment(key.to_string()))?
        .to_bytes();
    Attachment::from_bytes(&bytes).map_err(|error| SampleError::Wire {
        key: key.to_string(),
        error,
    })
}

/// This node's place in the robot's ROS 2 graph: the liveliness tokens of the node and of each
/// endpoint, held for as long as it runs (a Zenoh client declares them again after a
/// reconnection to the robot's router).
struct GraphPresence {
    session: Session,
    name: NodeName,
    next_entity_id: u64,
    tokens: Vec<LivelinessToken>,
}

impl GraphPresence {
    async fn join(session: &Session, name: NodeName) -> Result<Self, BridgeError> {
        let mut presence = Self {
            session: session.clone(),
            next_entity_id: name.node_id + 1,
            name,
            tokens: Vec::new(),
        };
        let token = presence.name.node_token();
        presence.declare(token).await?;
        Ok(presence)
    }

    async fn declare(&mut self, key: String) -> Result<(), BridgeError> {
        let token = self
            .session
            .liveliness()
            .declare_token(key)
            .await
            .map_err(RuntimeError::from)?;
        self.tokens.push(token);
        Ok(())
    }

    /// Declares an endpoint's token; returns its GID.
    async fn announce(
        &mut self,
        kind: EntityKind,
        topic: &TopicName,
    ) -> Result<[u8; 16], BridgeError> {
        let entity_id = self.next_entity_id;
        self.next_entity_id += 1;
        let key = self.name.entity_token(entity_id, kind, topic);
        let gid = graph::gid_of(&key);
        self.declare(key).await?;
        Ok(gid)
    }
}

/// A transient-local subscription, newest samples first.
type Latched = AdvancedSubscriber<RingChannelHandler<Sample>>;

/// A transient-local subscription as rmw_zenoh makes one: it asks every publisher's cache for
/// its last `depth` samples, also of publishers that appear later, and recovers a missed last
/// sample from the publisher's heartbeat. It keeps the newest `capacity` samples unread.
async fn latched_subscriber(
    ros: &Session,
    key: String,
    topic: &TopicName,
    capacity: usize,
) -> Result<Latched, BridgeError> {
    let history = HistoryConfig::default()
        .detect_late_publishers()
        .max_samples(topic.qos.depth() as usize);
    Ok(ros
        .declare_subscriber(key)
        .with(RingChannel::new(capacity))
        .history(history)
        .recovery(RecoveryConfig::default().heartbeat())
        .subscriber_detection()
        .query_timeout(HISTORY_QUERY_TIMEOUT)
        .await
        .map_err(RuntimeError::from)?)
}

/// The robot's topics, subscribed as an rmw_zenoh node subscribes them.
struct RobotTopics {
    maps: Latched,
    tf: Subscriber<FifoChannelHandler<Sample>>,
    tf_static: Latched,
    scans: Subscriber<RingChannelHandler<Sample>>,
    _graph: GraphPresence,
}

fn topic_error(err: wire::WireError) -> BridgeError {
    BridgeError::Args(err.to_string())
}

impl RobotTopics {
    async fn subscribe(ros: &Session, args: &RosBridgeArgs) -> Result<Self, BridgeError> {
        let domain = args.ros2_domain;
        let name = NodeName {
            domain,
            zid: ros.zid().to_string(),
            node_id: 0,
            namespace: "/".into(),
            name: args.node_name.clone(),
            enclave: "/".into(),
        };
        let mut graph = GraphPresence::join(ros, name).await?;
        let map = TopicName::of::<msgs::OccupancyGrid>(&args.map_topic, Qos::latched(1));
        let tf = TopicName::of::<TFMessage>(&args.tf_topic, Qos::reliable(100));
        let tf_static = TopicName::of::<TFMessage>(&args.tf_static_topic, Qos::latched(100));
        let scan = TopicName::of::<msgs::LaserScan>(&args.scan_topic, Qos::sensor_data());
        let key = |topic: &TopicName| -> Result<String, BridgeError> {
            let key = wire::subscription_key_named(domain, &topic.topic, &topic.dds_type)
                .map_err(topic_error)?;
            Ok(key)
        };
        let maps = latched_subscriber(ros, key(&map)?, &map, 2).await?;
        let tf_subscriber = ros
            .declare_subscriber(key(&tf)?)
            .await
            .map_err(RuntimeError::from)?;
        let tf_static_subscriber =
            latched_subscriber(ros, key(&tf_static)?, &tf_static, 256).await?;
        let scans = ros
            .declare_subscriber(key(&scan)?)
            .with(RingChannel::new(4))
            .await
            .map_err(RuntimeError::from)?;
        // The tokens go last: slam_toolbox starts publishing when it sees one, and then the
        // subscribers are there to take the map.
        for topic in [&map, &tf, &tf_static, &scan] {
            graph.announce(EntityKind::Subscription, topic).await?;
        }
        tracing::info!(
            "joined ROS 2 domain {domain} as node {} ({}, {}, {}, {})",
            args.node_name,
            map.topic,
            tf.topic,
            tf_static.topic,
            scan.topic
        );
        Ok(Self {
            maps,
            tf: tf_subscriber,
            tf_static: tf_static_subscriber,
            scans,
            _graph: graph,
        })
    }
}

/// tapmap's side: what the sim publishes, from the robot's topics.
struct Bridge {
    args: RosBridgeArgs,
    grid_out: TypedPublisher<OccupancyGrid>,
    pose_out: TypedPublisher<RobotPose>,
    scan_out: TypedPublisher<LaserScan>,
    status: StatusReporter,
    poses: PoseFollower,
    trouble: Trouble,
    last_grid: Option<(Arc<OccupancyGrid>, Instant)>,
    maps: u64,
    poses_sent: u64,
    scans: u64,
}

impl Bridge {
    async fn on_map(&mut self, sample: Sample) {
        if let Err(err) = check_envelope::<msgs::OccupancyGrid>(&sample) {
            return self.trouble.report("ROS 2 map refused", err);
        }
        let payload = sample.payload().to_bytes().into_owned();
        let map_frame = self.args.map_frame.clone();
        // A 4000 × 4000 map is 16 MB to decode and check: off the loop.
        let converted = tokio::task::spawn_blocking(move || {
            wire::decode::<msgs::OccupancyGrid>(&payload)
                .map_err(|e| e.to_string())
                .and_then(|map| grid_from_ros2(map, &map_frame).map_err(|e| e.to_string()))
        })
        .await;
        match converted {
            Ok(Ok(grid)) => {
                if let Err(err) = self.grid_out.put(&grid).await {
                    tracing::warn!("map not published: {err}");
                }
                self.last_grid = Some((Arc::new(grid), Instant::now()));
                self.maps += 1;
                self.status.set_counter("maps", self.maps);
            }
            Ok(Err(err)) => self.trouble.report("ROS 2 map refused", err),
            Err(err) => self.trouble.report("ROS 2 map conversion failed", err),
        }
    }

    fn on_tf(&mut self, sample: Sample, is_static: bool) {
        let message = match accept::<TFMessage>(&sample) {
            Ok((message, _)) => message,
            Err(err) => return self.trouble.report("bad ROS 2 tf message", err),
        };
        for t in &message.transforms {
            if !self.poses.insert(
                &t.header.frame_id,
                &t.child_frame_id,
                transform(&t.transform),
                time_to_ns(&t.header.stamp),
                is_static,
            ) {
                self.trouble.report(
                    "bad transform",
                    format!("{} <- {}", t.header.frame_id, t.child_frame_id),
                );
            }
        }
    }

    async fn on_scan(&mut self, sample: Sample) {
        let scan = match accept::<msgs::LaserScan>(&sample) {
            Ok((scan, _)) => scan,
            Err(err) => return self.trouble.report("bad ROS 2 scan", err),
        };
        let base_from_laser = match self.poses.base_from_frame(&scan.header.frame_id) {
            Ok(found) => found,
            Err(err) => return self.trouble.note("scan frame unknown", err),
        };
        let sweep = Sweep {
            stamp_ns: time_to_ns(&scan.header.stamp),
            angle_min: scan.angle_min,
            angle_increment: scan.angle_increment,
            range_min: scan.range_min,
            range_max: scan.range_max,
            ranges: &scan.ranges,
        };
        let scan = convert::sweep_to_base_link(&sweep, &base_from_laser);
        if let Err(err) = self.scan_out.put(&scan).await {
            tracing::warn!("scan not published: {err}");
            return;
        }
        self.scans += 1;
        self.status.set_counter("scans", self.scans);
    }

    async fn on_tick(&mut self) {
        let republish = Duration::from_millis(self.args.map_republish_ms);
        if let Some((grid, at)) = self.last_grid.as_mut() {
            if !republish.is_zero() && at.elapsed() >= republish {
                if let Err(err) = self.grid_out.put(grid).await {
                    tracing::warn!("map not published: {err}");
                }
                *at = Instant::now();
            }
        }
        self.status.set_counter("bad_messages", self.trouble.count);
    }

    async fn publish_pose_if_due(&mut self) {
        match self.poses.due(Instant::now()) {
            Ok(Some(pose)) => match self.pose_out.put(&pose).await {
                Ok(()) => {
                    self.poses_sent += 1;
                    self.status.set_counter("poses", self.poses_sent);
                }
                Err(err) => tracing::warn!("pose not published: {err}"),
            },
            Ok(None) => {}
            Err(err) => self.trouble.note("no pose yet", err),
        }
    }
}

pub(crate) async fn run(
    session: Session,
    keys: Keys,
    args: RosBridgeArgs,
    shutdown: CancellationToken,
) -> Result<(), BridgeError> {
    let domain = args.ros2_domain;
    // The ROS 2 robot's Zenoh network: its own router, or the one tapmap is on.
    let ros = if args.ros2_connect.is_empty() {
        session.clone()
    } else {
        open_session(&CommonArgs {
            connect: args.ros2_connect.clone(),
            ..CommonArgs::client_of("", keys.robot_id())
        })
        .await?
    };
    let topics = RobotTopics::subscribe(&ros, &args).await?;
    let status = StatusReporter::start(&session, &keys, SERVICE).await?;
    status
        .set_state(
            ServiceState::Ready,
            format!(
                "ROS 2 node {} in domain {domain} over rmw_zenoh",
                args.node_name
            ),
        )
        .await;
    let mut bridge = Bridge {
        poses: PoseFollower::new(
            &args.map_frame,
            &args.base_frame,
            Duration::from_millis(args.pose_every_ms),
        ),
        grid_out: TypedPublisher::declare(&session, &keys.occupancy()).await?,
        pose_out: TypedPublisher::declare(&session, &keys.pose()).await?,
        scan_out: TypedPublisher::declare(&session, &keys.scan()).await?,
        status,
        trouble: Trouble::default(),
        last_grid: None,
        maps: 0,
        poses_sent: 0,
        scans: 0,
        args,
    };
    let mut tick = tokio::time::interval(Duration::from_millis(bridge.args.pose_every_ms.max(10)));
    tick.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Skip);
    loop {
        tokio::select! {
            biased;
            _ = shutdown.cancelled() => break,
            Ok(sample) = topics.tf.recv_async() => bridge.on_tf(sample, false),
            Ok(sample) = topics.tf_static.recv_async() => bridge.on_tf(sample, true),
            Ok(sample) = topics.scans.recv_async() => bridge.on_scan(sample).await,
            Ok(sample) = topics.maps.recv_async() => bridge.on_map(sample).await,
            _ = tick.tick() => bridge.on_tick().await,
        }
        bridge.publish_pose_if_due().await;
    }
    bridge
        .status
        .set_state(ServiceState::Stopping, "shutting down")
        .await;
    Ok(())
}
