//! The ROS 1 node: subscribes GMapping's map, tf, the LiDAR and move_base's status and result;
//! publishes move_base's goals and cancels; carries each to or from its tapmap key.

use std::{
    fmt::Display,
    sync::Arc,
    time::{Duration, Instant},
};

use roslibrust::ros1::{MasterClient, NodeHandle, RosMasterError};
use tapmap_runtime::{
    typed::{TypedPublisher, TypedSubscriber},
    wall_clock_ns, CancellationToken, Session, StatusReporter,
};
use tapmap_schemas::{
    Keys, LaserScan, NavCancel, NavGoal, NavStatus, OccupancyGrid, RobotPose, ServiceState,
};

use super::msgs::{actionlib_msgs, move_base_msgs, nav_msgs, sensor_msgs, tf2_msgs};
use crate::{
    convert::{self, time_to_ns},
    goals::{tell_tapmap, Action, GoalPolicy, GoalTracker},
    pose::PoseFollower,
    trouble::Trouble,
    BridgeError, RosBridgeArgs, SERVICE,
};

struct TapmapSide {
    grid: TypedPublisher<OccupancyGrid>,
    pose: TypedPublisher<RobotPose>,
    scan: TypedPublisher<LaserScan>,
    nav_status: TypedPublisher<NavStatus>,
}

struct RosSide {
    goal: roslibrust::ros1::Publisher<move_base_msgs::MoveBaseActionGoal>,
    cancel: roslibrust::ros1::Publisher<actionlib_msgs::GoalID>,
}

struct Bridge {
    args: RosBridgeArgs,
    tapmap: TapmapSide,
    ros: RosSide,
    status: StatusReporter,
    poses: PoseFollower,
    goals: GoalTracker,
    trouble: Trouble,
    last_grid: Option<(Arc<OccupancyGrid>, Instant)>,
    maps: u64,
    pose_count: u64,
    scans: u64,
}

fn topic(ns: &str, name: &str) -> String {
    format!("{}/{name}", ns.trim_end_matches('/'))
}

fn ros_error(what: &str, err: impl Display) -> BridgeError {
    BridgeError::Ros(format!("{what}: {err}"))
}

/// The ROS side of one registration with the rosmaster: the node and its subscriptions (its
/// publishers are the bridge's [`RosSide`]). A rosmaster that restarts forgets them all, so
/// they are made again together.
struct RosLink {
    _node: NodeHandle,
    maps: roslibrust::ros1::Subscriber<nav_msgs::OccupancyGrid>,
    tfs: roslibrust::ros1::Subscriber<tf2_msgs::TFMessage>,
    tf_statics: roslibrust::ros1::Subscriber<tf2_msgs::TFMessage>,
    scans: roslibrust::ros1::Subscriber<sensor_msgs::LaserScan>,
    goal_statuses: roslibrust::ros1::Subscriber<actionlib_msgs::GoalStatusArray>,
    results: roslibrust::ros1::Subscriber<move_base_msgs::MoveBaseActionResult>,
}

impl RosLink {
    async fn open(nh: NodeHandle, args: &RosBridgeArgs) -> Result<(Self, RosSide), BridgeError> {
        let ns = &args.move_base_ns;
        let subscribe_error =
            |topic: &str, err| ros_error(&format!("cannot subscribe {topic}"), err);
        let maps = nh
            .subscribe::<nav_msgs::OccupancyGrid>(&args.map_topic, 2)
            .await
            .map_err(|e| subscribe_error(&args.map_topic, e))?;
        let tfs = nh
            .subscribe::<tf2_msgs::TFMessage>(&args.tf_topic, 256)
            .await
            .map_err(|e| subscribe_error(&args.tf_topic, e))?;
        let tf_statics = nh
            .subscribe::<tf2_msgs::TFMessage>(&args.tf_static_topic, 64)
            .await
            .map_err(|e| subscribe_error(&args.tf_static_topic, e))?;
        let scans = nh
            .subscribe::<sensor_msgs::LaserScan>(&args.scan_topic, 4)
            .await
            .map_err(|e| subscribe_error(&args.scan_topic, e))?;
        let status_topic = topic(ns, "status");
        let goal_statuses = nh
            .subscribe::<actionlib_msgs::GoalStatusArray>(&status_topic, 64)
            .await
            .map_err(|e| subscribe_error(&status_topic, e))?;
        let result_topic = topic(ns, "result");
        let results = nh
            .subscribe::<move_base_msgs::MoveBaseActionResult>(&result_topic, 64)
            .await
            .map_err(|e| subscribe_error(&result_topic, e))?;
        let goal_topic = topic(ns, "goal");
        let cancel_topic = topic(ns, "cancel");
        let publishers = RosSide {
            goal: nh
                .advertise(&goal_topic, 64, false)
                .await
                .map_err(|e| ros_error(&format!("cannot advertise {goal_topic}"), e))?,
            cancel: nh
                .advertise(&cancel_topic, 64, false)
                .await
                .map_err(|e| ros_error(&format!("cannot advertise {cancel_topic}"), e))?,
        };
        let link = Self {
            _node: nh,
            maps,
            tfs,
            tf_statics,
            scans,
            goal_statuses,
            results,
        };
        Ok((link, publishers))
    }
}

/// How often the bridge asks the rosmaster whether it still knows this node.
const MASTER_CHECK_EVERY: Duration = Duration::from_secs(1);
/// How long one such question may take.
const MASTER_CHECK_TIMEOUT: Duration = Duration::from_secs(2);

/// What the rosmaster says of this node.
enum MasterSays {
    /// It knows the node: its registrations stand.
    Registered,
    /// It answers but does not know the node: it was restarted (and forgot every
    /// registration), so the node must register again.
    Forgotten,
    /// It does not answer.
    Unreachable(String),
}

async fn ask_master(master: &MasterClient, node: &str) -> MasterSays {
    match tokio::time::timeout(MASTER_CHECK_TIMEOUT, master.lookup_node(node)).await {
        Ok(Ok(_)) => MasterSays::Registered,
        Ok(Err(RosMasterError::MasterError(_))) => MasterSays::Forgotten,
        Ok(Err(err)) => MasterSays::Unreachable(err.to_string()),
        Err(_) => MasterSays::Unreachable(format!("no answer within {MASTER_CHECK_TIMEOUT:?}")),
    }
}

pub(crate) async fn run(
    session: Session,
    keys: Keys,
    args: RosBridgeArgs,
    policy: GoalPolicy,
    shutdown: CancellationToken,
) -> Result<(), BridgeError> {
    let status = StatusReporter::start(&session, &keys, SERVICE).await?;
    status
        .set_state(
            ServiceState::Degraded,
            format!("waiting for the rosmaster at {}", args.ros_master_uri),
        )
        .await;
    let Some(nh) = connect(&args, &shutdown).await else {
        return Ok(());
    };
    let (mut link, ros) = RosLink::open(nh, &args).await?;
    let tapmap = TapmapSide {
        grid: TypedPublisher::declare(&session, &keys.occupancy()).await?,
        pose: TypedPublisher::declare(&session, &keys.pose()).await?,
        scan: TypedPublisher::declare(&session, &keys.scan()).await?,
        nav_status: TypedPublisher::declare(&session, &keys.nav_status()).await?,
    };
    let nav_goals = TypedSubscriber::<NavGoal>::declare(&session, &keys.nav_goal()).await?;
    let nav_cancels = TypedSubscriber::<NavCancel>::declare(&session, &keys.nav_cancel()).await?;
    let node_name = format!("/{}", args.node_name.trim_start_matches('/'));
    let master = MasterClient::new(&args.ros_master_uri, "http://127.0.0.1:0/", &node_name)
        .await
        .map_err(|e| ros_error("cannot ask the rosmaster", e))?;
    let ready = format!("ROS 1 at {} as {node_name}", args.ros_master_uri);
    status.set_state(ServiceState::Ready, ready.clone()).await;
    tracing::info!(
        "bridging {} {} {} {} and {} at {}",
        args.map_topic,
        args.tf_topic,
        args.tf_static_topic,
        args.scan_topic,
        args.move_base_ns,
        args.ros_master_uri
    );

    let tick_every = Duration::from_millis(args.pose_every_ms.max(10))
        .min(policy.resend_every / 2)
        .max(Duration::from_millis(10));
    let poses = PoseFollower::new(
        &args.map_frame,
        &args.base_frame,
        Duration::from_millis(args.pose_every_ms),
    );
    let mut bridge = Bridge {
        args,
        tapmap,
        ros,
        status,
        poses,
        goals: GoalTracker::new(policy),
        trouble: Trouble::default(),
        last_grid: None,
        maps: 0,
        pose_count: 0,
        scans: 0,
    };
    let mut tick = tokio::time::interval(tick_every);
    tick.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Skip);
    let mut master_check = tokio::time::interval(MASTER_CHECK_EVERY);
    master_check.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Skip);
    let mut master_unreachable = false;
    let mut registrations = 1u64;
    bridge.status.set_counter("registrations", registrations);
    loop {
        tokio::select! {
            biased;
            _ = shutdown.cancelled() => break,
            Some(received) = nav_goals.recv() => {
                let actions = bridge.goals.goal(received.message, wall_clock_ns(), Instant::now());
                bridge.carry_out(actions).await;
            }
            Some(received) = nav_cancels.recv() => {
                let actions = bridge.goals.cancel(received.message.goal_id, Instant::now());
                bridge.carry_out(actions).await;
            }
            Some(message) = link.goal_statuses.next() => match message {
                Ok(array) => bridge.on_goal_statuses(array).await,
                Err(err) => bridge.trouble.report("bad move_base status", err),
            },
            Some(message) = link.results.next() => match message {
                Ok(result) => bridge.on_result(result).await,
                Err(err) => bridge.trouble.report("bad move_base result", err),
            },
            Some(message) = link.tfs.next() => match message {
                Ok(tf) => bridge.on_tf(tf, false).await,
                Err(err) => bridge.trouble.report("bad tf message", err),
            },
            Some(message) = link.tf_statics.next() => match message {
                Ok(tf) => bridge.on_tf(tf, true).await,
                Err(err) => bridge.trouble.report("bad tf_static message", err),
            },
            Some(message) = link.maps.next() => match message {
                Ok(map) => bridge.on_map(map).await,
                Err(err) => bridge.trouble.report("bad map", err),
            },
            Some(message) = link.scans.next() => match message {
                Ok(scan) => bridge.on_scan(scan).await,
                Err(err) => bridge.trouble.report("bad scan", err),
            },
            _ = tick.tick() => bridge.on_tick().await,
            _ = master_check.tick() => match ask_master(&master, &node_name).await {
                MasterSays::Registered => {
                    if master_unreachable {
                        master_unreachable = false;
                        tracing::info!("the rosmaster answers again");
                        bridge.status.set_state(ServiceState::Ready, ready.clone()).await;
                    }
                }
                MasterSays::Unreachable(reason) => {
                    if !master_unreachable {
                        master_unreachable = true;
                        tracing::warn!("the rosmaster does not answer ({reason})");
                        bridge
                            .status
                            .set_state(
                                ServiceState::Degraded,
                                format!("the rosmaster does not answer: {reason}"),
                            )
                            .await;
                    }
                }
                MasterSays::Forgotten => {
                    tracing::warn!(
                        "the rosmaster at {} does not know {node_name} (it was restarted): \
                         registering again",
                        bridge.args.ros_master_uri
                    );
                    bridge
                        .status
                        .set_state(ServiceState::Degraded, "the rosmaster restarted: registering again")
                        .await;
                    // The old node goes first, so the new one takes its name cleanly.
                    drop(link);
                    let Some(nh) = connect(&bridge.args, &shutdown).await else { break };
                    let (new_link, publishers) = RosLink::open(nh, &bridge.args).await?;
                    link = new_link;
                    bridge.ros = publishers;
                    registrations += 1;
                    master_unreachable = false;
                    bridge.status.set_counter("registrations", registrations);
                    bridge.status.set_state(ServiceState::Ready, ready.clone()).await;
                    tracing::info!("registered again with the rosmaster ({registrations} registrations)");
                    // Goals in flight are sent again until the new move_base lists them.
                    let actions = bridge.goals.tick(wall_clock_ns(), Instant::now());
                    bridge.carry_out(actions).await;
                }
            },
        }
    }
    bridge
        .status
        .set_state(ServiceState::Stopping, "shutting down")
        .await;
    Ok(())
}

/// Registers with the rosmaster, trying again every second until it answers; `None` on
/// shutdown.
async fn connect(args: &RosBridgeArgs, shutdown: &CancellationToken) -> Option<NodeHandle> {
    let mut warned = false;
    loop {
        match NodeHandle::new(&args.ros_master_uri, &args.node_name).await {
            Ok(nh) => {
                if warned {
                    tracing::info!("the rosmaster at {} answers", args.ros_master_uri);
                }
                return Some(nh);
            }
            Err(err) if !warned => {
                tracing::warn!(
                    "no rosmaster at {} yet ({err}); trying every second",
                    args.ros_master_uri
                );
                warned = true;
            }
            Err(err) => tracing::debug!("rosmaster still unreachable: {err}"),
        }
        tokio::select! {
            _ = shutdown.cancelled() => return None,
            _ = tokio::time::sleep(Duration::from_secs(1)) => {}
        }
    }
}

impl Bridge {
    async fn carry_out(&mut self, actions: Vec<Action>) {
        // The counts first: whoever hears a goal's end and then asks for the status sees it
        // counted.
        self.goals.counters().report(&self.status);
        for action in actions {
            match action {
                Action::SendGoal { goal, stamp_ns } => {
                    let message = convert::move_base_goal(&goal, &self.args.map_frame, stamp_ns);
                    if let Err(err) = self.ros.goal.publish(&message).await {
                        // The tracker sends it again until move_base lists it.
                        self.trouble.report("cannot publish a goal", err);
                    }
                }
                Action::SendCancel { goal_id } => {
                    if let Err(err) = self.ros.cancel.publish(&convert::cancel_of(goal_id)).await {
                        self.trouble.report("cannot publish a cancel", err);
                    }
                }
                Action::Report(status) => tell_tapmap(&self.tapmap.nav_status, &status).await,
            }
        }
    }

    async fn on_goal_statuses(&mut self, array: actionlib_msgs::GoalStatusArray) {
        let now = Instant::now();
        let stamp_ns = time_to_ns(&array.header.stamp);
        let mut actions = Vec::new();
        for status in &array.status_list {
            actions.extend(self.goals.observed(
                &status.goal_id.id,
                status.status,
                &status.text,
                stamp_ns,
                now,
            ));
        }
        self.carry_out(actions).await;
    }

    async fn on_result(&mut self, result: move_base_msgs::MoveBaseActionResult) {
        let actions = self.goals.observed(
            &result.status.goal_id.id,
            result.status.status,
            &result.status.text,
            time_to_ns(&result.header.stamp),
            Instant::now(),
        );
        self.carry_out(actions).await;
    }

    async fn on_tf(&mut self, message: tf2_msgs::TFMessage, is_static: bool) {
        for transform in &message.transforms {
            if !self.poses.insert(
                &transform.header.frame_id,
                &transform.child_frame_id,
                convert::transform_from_ros(&transform.transform),
                time_to_ns(&transform.header.stamp),
                is_static,
            ) {
                self.trouble.report(
                    "bad transform",
                    format!(
                        "{} <- {} is not a rigid transform",
                        transform.header.frame_id, transform.child_frame_id
                    ),
                );
            }
        }
        self.publish_pose_if_due().await;
    }

    async fn publish_pose_if_due(&mut self) {
        match self.poses.due(Instant::now()) {
            Ok(Some(pose)) => {
                if let Err(err) = self.tapmap.pose.put(&pose).await {
                    tracing::warn!("pose not published: {err}");
                    return;
                }
                self.pose_count += 1;
                self.status.set_counter("poses", self.pose_count);
            }
            Ok(None) => {}
            Err(err) => self.trouble.note("no pose yet", err),
        }
    }

    async fn on_map(&mut self, map: nav_msgs::OccupancyGrid) {
        let (width, height) = (map.info.width, map.info.height);
        let map_frame = self.args.map_frame.clone();
        // A 4000 × 4000 map is 16 MB to check and copy: off the loop that carries poses.
        let converted =
            tokio::task::spawn_blocking(move || convert::grid_from_ros(map, &map_frame)).await;
        let grid = match converted {
            Ok(Ok(grid)) => Arc::new(grid),
            Ok(Err(err)) => return self.trouble.report("map refused", err),
            Err(err) => return self.trouble.report("map conversion failed", err),
        };
        self.publish_grid(&grid).await;
        self.maps += 1;
        self.status.set_counter("maps", self.maps);
        tracing::debug!("map {width} x {height} published");
    }

    async fn publish_grid(&mut self, grid: &Arc<OccupancyGrid>) {
        if let Err(err) = self.tapmap.grid.put(grid).await {
            tracing::warn!("map not published: {err}");
        }
        self.last_grid = Some((Arc::clone(grid), Instant::now()));
    }

    async fn on_scan(&mut self, scan: sensor_msgs::LaserScan) {
        let base_from_laser = match self.poses.base_from_frame(&scan.header.frame_id) {
            Ok(found) => found,
            Err(err) => return self.trouble.note("scan frame unknown", err),
        };
        let scan = convert::scan_to_base_link(&scan, &base_from_laser);
        if let Err(err) = self.tapmap.scan.put(&scan).await {
            tracing::warn!("scan not published: {err}");
            return;
        }
        self.scans += 1;
        self.status.set_counter("scans", self.scans);
    }

    async fn on_tick(&mut self) {
        let actions = self.goals.tick(wall_clock_ns(), Instant::now());
        if !actions.is_empty() {
            self.carry_out(actions).await;
        }
        self.publish_pose_if_due().await;
        let republish = Duration::from_millis(self.args.map_republish_ms);
        if let Some((grid, at)) = &self.last_grid {
            if !republish.is_zero() && at.elapsed() >= republish {
                let grid = Arc::clone(grid);
                self.publish_grid(&grid).await;
            }
        }
        self.status.set_counter("bad_messages", self.trouble.count);
    }
}
