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
    collections::{HashMap, HashSet},
    sync::Arc,
    time::{Duration, Instant},
};

use tapmap_mapper_client::MapFollower;
use tapmap_runtime::{
    open_session,
    typed::{TypedPublisher, TypedSubscriber},
    wall_clock_ns, CancellationToken, CommonArgs, RuntimeError, Session, StatusReporter,
};
use tapmap_schemas::{
    Keys, LaserScan, MaterialMap, NavCancel, NavGoal, NavState, NavStatus, OccupancyGrid,
    RobotPose, ServiceState,
};
use zenoh::{
    handlers::{FifoChannelHandler, RingChannel, RingChannelHandler},
    liveliness::LivelinessToken,
    pubsub::Subscriber,
    sample::Sample,
};
use zenoh_ext::{AdvancedSubscriber, AdvancedSubscriberBuilderExt, HistoryConfig, RecoveryConfig};

use super::{
    graph::{self, EntityKind, NodeName, Qos, TopicName},
    material,
    msgs::{
        self, GoalStatusArray, MarkerArray, NavigateToPoseFeedbackMessage, Ros2Type, TFMessage,
    },
    nav2::{self, CallError, Nav2, Outcome, ServerChange},
    publish::LatchedPublisher,
    wire::{self, Attachment},
};
use crate::{
    convert::{self, MapParts, Sweep},
    goals::{tell_tapmap, Action, GoalPolicy, GoalTracker},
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
pub(crate) struct GraphPresence {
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
    pub(crate) async fn announce(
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
pub(crate) type Latched = AdvancedSubscriber<RingChannelHandler<Sample>>;

/// A transient-local subscription as rmw_zenoh makes one: it asks every publisher's cache for
/// its last `depth` samples, also of publishers that appear later, and recovers a missed last
/// sample from the publisher's heartbeat. It keeps the newest `capacity` samples unread.
pub(crate) async fn latched_subscriber(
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
}

fn topic_error(err: wire::WireError) -> BridgeError {
    BridgeError::Args(err.to_string())
}

impl RobotTopics {
    async fn subscribe(
        ros: &Session,
        graph: &mut GraphPresence,
        args: &RosBridgeArgs,
    ) -> Result<Self, BridgeError> {
        let domain = args.ros2_domain;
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
        })
    }
}

/// Publishes what [`wire::encode`] made, saying once in the log what went wrong.
async fn put_encoded<T: Ros2Type>(
    publisher: &mut LatchedPublisher<T>,
    encoded: Result<Vec<u8>, wire::WireError>,
) {
    let sent = match encoded {
        Ok(bytes) => publisher
            .put_encoded(bytes)
            .await
            .map_err(|e| e.to_string()),
        Err(err) => Err(err.to_string()),
    };
    if let Err(err) = sent {
        tracing::warn!("{} not published: {err}", publisher.topic());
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
    nav_status: TypedPublisher<NavStatus>,
    goals: GoalTracker,
    nav2: Nav2,
    markers_out: LatchedPublisher<MarkerArray>,
    layer_out: LatchedPublisher<msgs::OccupancyGrid>,
    /// When the material map (or the grid under its layer) changed and was not sent yet.
    material_changed: Option<Instant>,
    material_sent: Option<Instant>,
    material_sent_count: u64,
    /// tapmap's unfinished goals in Nav2's last status array. Nav2 sends its status only when
    /// a goal changes state, so while its server is in the graph these count as seen.
    listed: HashSet<u64>,
    /// Endings the status topic told while the goal's get_result, which says why, was still
    /// out: told from the result, or from here if the result does not come.
    endings: HashMap<u64, (NavState, u64)>,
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
                self.material_changed.get_or_insert_with(Instant::now);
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

    async fn carry_out(&mut self, actions: Vec<Action>) {
        // The counts first: whoever hears a goal's end and then asks for the status sees it
        // counted.
        self.goals.counters().report(&self.status);
        for action in actions {
            match action {
                Action::SendGoal { goal, stamp_ns } => {
                    // Without a server the tracker sends it again, and gives up in time.
                    if !self.nav2.send_goal(&goal, stamp_ns) {
                        self.trouble.note(
                            "no Nav2 action server",
                            format!("{} is not in the ROS graph", self.nav2.action()),
                        );
                    }
                }
                Action::SendCancel { goal_id } => {
                    self.nav2.cancel(goal_id);
                }
                Action::Report(status) => tell_tapmap(&self.nav_status, &status).await,
            }
        }
    }

    async fn on_server_token(&mut self, sample: Sample) {
        let action = self.nav2.action().to_string();
        match self.nav2.on_server_token(&sample) {
            ServerChange::None => {}
            ServerChange::Joined(distro) => {
                tracing::info!("Nav2's {action} action server is in the graph ({distro:?})");
                self.status
                    .set_state(
                        ServiceState::Ready,
                        format!(
                            "ROS 2 node {}, Nav2 {distro:?} at {action}",
                            self.args.node_name
                        ),
                    )
                    .await;
            }
            ServerChange::Unknown(hash) => self.trouble.report(
                "Nav2 speaks another NavigateToPose",
                format!(
                    "{action}'s send_goal has type hash {hash}, neither Jazzy's nor Humble's: \
                     goals are not sent to it"
                ),
            ),
            ServerChange::Left => {
                let detail = format!(
                    "Nav2's {action} action server left the ROS graph (stopped or restarted) \
                     before the goal finished"
                );
                tracing::warn!("{detail}");
                self.status
                    .set_state(ServiceState::Degraded, detail.clone())
                    .await;
                self.listed.clear();
                let actions = self.goals.abort_open(&detail, wall_clock_ns());
                self.carry_out(actions).await;
            }
        }
    }

    async fn on_goal_statuses(&mut self, sample: Sample) {
        let array = match accept::<GoalStatusArray>(&sample) {
            Ok((array, _)) => array,
            Err(err) => return self.trouble.report("bad Nav2 status", err),
        };
        let now = Instant::now();
        let mut actions = Vec::new();
        self.listed.clear();
        for status in &array.status_list {
            let Some(goal_id) = nav2::goal_of_uuid(&status.goal_info.goal_id) else {
                continue;
            };
            let mut state = nav2::nav_state(status.status);
            if !state.is_some_and(NavState::is_final) {
                self.listed.insert(goal_id);
            }
            let stamp_ns = time_to_ns(&status.goal_info.stamp);
            match state {
                Some(ending) if ending.is_final() && self.nav2.awaits_result(goal_id) => {
                    // The result says why; until it comes, the goal is only known alive.
                    self.endings.insert(goal_id, (ending, stamp_ns));
                    state = None;
                }
                Some(_) => self.nav2.await_result(goal_id),
                None => {}
            }
            actions.extend(self.goals.observed_state(goal_id, state, "", stamp_ns, now));
        }
        self.carry_out(actions).await;
    }

    fn on_feedback(&mut self, sample: Sample) {
        let message = match accept::<NavigateToPoseFeedbackMessage>(&sample) {
            Ok((message, _)) => message,
            Err(err) => return self.trouble.report("bad Nav2 feedback", err),
        };
        if let Some(goal_id) = nav2::goal_of_uuid(&message.goal_id) {
            // Feedback says the goal is alive; its state comes from the status topic.
            let _ = self
                .goals
                .observed_state(goal_id, None, "", wall_clock_ns(), Instant::now());
        }
    }

    async fn on_outcome(&mut self, outcome: Outcome) {
        let now = Instant::now();
        let actions = match outcome {
            Outcome::Sent { goal_id, reply } => match reply {
                Ok(reply) if reply.accepted => {
                    self.nav2.await_result(goal_id);
                    self.goals.observed_state(
                        goal_id,
                        Some(NavState::Pending),
                        "",
                        time_to_ns(&reply.stamp),
                        now,
                    )
                }
                Ok(_) => self.goals.observed_state(
                    goal_id,
                    Some(NavState::Rejected),
                    "Nav2 rejected the goal",
                    wall_clock_ns(),
                    now,
                ),
                // Not trusted either way: the status topic may list it; if not, the tracker
                // sends it again.
                Err(CallError::NoReply(_)) => Vec::new(),
                Err(err) => {
                    self.trouble
                        .report("send_goal failed", format!("goal {goal_id}: {err}"));
                    Vec::new()
                }
            },
            Outcome::Ended { goal_id, reply } => {
                self.nav2.result_done(goal_id);
                let told = self.endings.remove(&goal_id);
                match reply {
                    Ok((status, detail)) => self.goals.observed_state(
                        goal_id,
                        nav2::nav_state(status).or(told.map(|(state, _)| state)),
                        &detail,
                        wall_clock_ns(),
                        now,
                    ),
                    Err(err) => {
                        if !matches!(err, CallError::NoReply(_)) {
                            self.trouble
                                .report("get_result failed", format!("goal {goal_id}: {err}"));
                        }
                        match told {
                            Some((state, stamp_ns)) => {
                                self.goals
                                    .observed_state(goal_id, Some(state), "", stamp_ns, now)
                            }
                            // Still open: asked again when the status topic next lists it.
                            None => Vec::new(),
                        }
                    }
                }
            }
            Outcome::Cancelled { goal_id, reply } => {
                match reply {
                    Ok(reply) => tracing::debug!(
                        "cancel of goal {goal_id}: return code {}, {} canceling",
                        reply.return_code,
                        reply.goals_canceling.len()
                    ),
                    Err(err) => self
                        .trouble
                        .report("cancel_goal failed", format!("goal {goal_id}: {err}")),
                }
                Vec::new()
            }
        };
        self.carry_out(actions).await;
    }

    /// Sends the material map into ROS 2 when it changed, at most every
    /// `--material-every-ms`; the layer once there is a grid to lay it on.
    async fn publish_material(&mut self, map: &MaterialMap) {
        let every = Duration::from_millis(self.args.material_every_ms);
        if self.material_changed.is_none()
            || self
                .material_sent
                .is_some_and(|sent| sent.elapsed() < every)
        {
            return;
        }
        self.material_changed = None;
        self.material_sent = Some(Instant::now());
        let (map, grid, frame) = (
            map.clone(),
            self.last_grid.as_ref().map(|(grid, _)| Arc::clone(grid)),
            self.args.map_frame.clone(),
        );
        // A 4000 × 4000 layer is 16 M cells to draw and encode: off the loop.
        let encoded = tokio::task::spawn_blocking(move || {
            let markers = wire::encode(&material::marker_array(&map, &frame, wall_clock_ns()));
            let layer = grid.map(|grid| wire::encode(&material::layer_grid(&grid, &map, &frame)));
            (markers, layer)
        })
        .await;
        let Ok((markers, layer)) = encoded else {
            return self
                .trouble
                .report("material map not drawn", "the drawing task failed");
        };
        put_encoded(&mut self.markers_out, markers).await;
        if let Some(layer) = layer {
            put_encoded(&mut self.layer_out, layer).await;
        }
        self.material_sent_count += 1;
        self.status
            .set_counter("material_maps_sent", self.material_sent_count);
    }

    async fn on_tick(&mut self) {
        let now = Instant::now();
        if self.nav2.server_distro().is_some() {
            for goal_id in &self.listed {
                let _ = self
                    .goals
                    .observed_state(*goal_id, None, "", wall_clock_ns(), now);
            }
        }
        let actions = self.goals.tick(wall_clock_ns(), now);
        self.carry_out(actions).await;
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
    policy: GoalPolicy,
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
    let name = NodeName {
        domain,
        zid: ros.zid().to_string(),
        node_id: 0,
        namespace: "/".into(),
        name: args.node_name.clone(),
        enclave: "/".into(),
    };
    let mut graph = GraphPresence::join(&ros, name).await?;
    let topics = RobotTopics::subscribe(&ros, &mut graph, &args).await?;
    let (nav2, mut nav2_inputs) =
        Nav2::join(&ros, &mut graph, domain, &args.nav2_action, &args.map_frame).await?;
    let markers_out =
        LatchedPublisher::declare(&ros, &mut graph, domain, &args.material_markers_topic).await?;
    let layer_out =
        LatchedPublisher::declare(&ros, &mut graph, domain, &args.material_layer_topic).await?;
    let mut material = MapFollower::start(&session, &keys, Duration::from_secs(10))
        .await?
        .resync_when_alive(
            &keys
                .alive(tapmap_schemas::services::MAPPER)
                .map_err(|e| BridgeError::Args(e.to_string()))?,
        )
        .await?;
    // Subscribed before the liveliness token goes up: whoever sees the bridge alive can send.
    let nav_goals = TypedSubscriber::<NavGoal>::declare(&session, &keys.nav_goal()).await?;
    let nav_cancels = TypedSubscriber::<NavCancel>::declare(&session, &keys.nav_cancel()).await?;
    let status = StatusReporter::start(&session, &keys, SERVICE).await?;
    status
        .set_state(
            ServiceState::Degraded,
            format!(
                "ROS 2 node {} in domain {domain}: no Nav2 action server at {} yet",
                args.node_name, args.nav2_action
            ),
        )
        .await;
    // Nav2 gets a send_goal at a time per goal: the next only once the last went unanswered.
    let policy = GoalPolicy {
        resend_every: policy
            .resend_every
            .max(nav2::CALL_TIMEOUT + Duration::from_secs(1)),
        server: "Nav2",
        ..policy
    };
    let mut bridge = Bridge {
        poses: PoseFollower::new(
            &args.map_frame,
            &args.base_frame,
            Duration::from_millis(args.pose_every_ms),
        ),
        grid_out: TypedPublisher::declare(&session, &keys.occupancy()).await?,
        pose_out: TypedPublisher::declare(&session, &keys.pose()).await?,
        scan_out: TypedPublisher::declare(&session, &keys.scan()).await?,
        nav_status: TypedPublisher::declare(&session, &keys.nav_status()).await?,
        goals: GoalTracker::new(policy),
        nav2,
        endings: HashMap::new(),
        listed: HashSet::new(),
        markers_out,
        layer_out,
        material_changed: None,
        material_sent: None,
        material_sent_count: 0,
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
            Some(received) = nav_goals.recv() => {
                let actions = bridge.goals.goal(received.message, wall_clock_ns(), Instant::now());
                bridge.carry_out(actions).await;
            }
            Some(received) = nav_cancels.recv() => {
                let actions = bridge.goals.cancel(received.message.goal_id, Instant::now());
                bridge.carry_out(actions).await;
            }
            Ok(sample) = nav2_inputs.servers.recv_async() => bridge.on_server_token(sample).await,
            Ok(sample) = nav2_inputs.statuses.recv_async() => bridge.on_goal_statuses(sample).await,
            Ok(sample) = nav2_inputs.feedback.recv_async() => bridge.on_feedback(sample),
            Some(outcome) = nav2_inputs.outcomes.recv() => bridge.on_outcome(outcome).await,
            // `event` is cancel-safe, `handle` (which may fetch the map) runs to the end here.
            Some(event) = material.event() => {
                if material.handle(event).await.is_some() {
                    bridge.material_changed.get_or_insert_with(Instant::now);
                }
            }
            _ = tick.tick() => {
                bridge.on_tick().await;
                bridge.publish_material(material.map()).await;
            }
        }
        bridge.publish_pose_if_due().await;
    }
    bridge
        .status
        .set_state(ServiceState::Stopping, "shutting down")
        .await;
    Ok(())
}
