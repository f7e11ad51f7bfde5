//! The bridge against real ROS 1 processes: Debian's rosmaster, and a rospy node
//! (`ros1_standin.py`) that stands in for GMapping and move_base (which Debian does not
//! package): it publishes /map and /tf as GMapping does and serves a real
//! `actionlib.SimpleActionServer` for MoveBaseAction.
//!
//! Needs Debian's python3-rosmaster, python3-rospy, python3-actionlib and the message packages
//! (`.ci/run` installs them).

use std::{
    collections::{HashMap, HashSet},
    path::{Path, PathBuf},
    time::{Duration, Instant},
};

use tapmap_ros_bridge::{
    testing::{self, RosGraph},
    RosBridgeArgs,
};
use tapmap_runtime::{
    testing::{loopback_client, loopback_router, wait_until_alive},
    typed::{self, TypedPublisher, TypedSubscriber},
    CancellationToken,
};
use tapmap_schemas::{
    Keys, LaserScan, NavCancel, NavGoal, NavState, NavStatus, OccupancyGrid, Pose2D, RobotPose,
    ServiceStatus,
};

/// Generous: the machine is shared and rospy starts slowly.
const TIMEOUT: Duration = Duration::from_secs(90);

fn start_ros(standin_args: &[&str], log_dir: &Path) -> RosGraph {
    testing::start_ros(standin_args, log_dir, TIMEOUT).unwrap_or_else(|err| panic!("{err}"))
}

/// The bridge's zenoh side, and the test's own session beside it.
struct Bridged {
    keys: Keys,
    observer: zenoh::Session,
    shutdown: CancellationToken,
    bridge: tokio::task::JoinHandle<Result<(), tapmap_ros_bridge::BridgeError>>,
    _router: zenoh::Session,
}

async fn start_bridge(master_uri: &str) -> Bridged {
    // roslibrust reads these as any ROS node does; every test sets the same values.
    std::env::set_var("ROS_IP", "127.0.0.1");
    std::env::remove_var("ROS_HOSTNAME");
    let (router, endpoint) = loopback_router().await.expect("router");
    let bridge_session = loopback_client(&endpoint).await.expect("bridge session");
    let observer = loopback_client(&endpoint).await.expect("observer session");
    let keys = Keys::new("ros1test").expect("keys");
    let shutdown = CancellationToken::new();
    let bridge = tokio::spawn(tapmap_ros_bridge::run(
        bridge_session,
        keys.clone(),
        RosBridgeArgs::for_master(master_uri),
        shutdown.clone(),
    ));
    assert!(
        wait_until_alive(
            &observer,
            &keys.alive(tapmap_ros_bridge::SERVICE).expect("key"),
            TIMEOUT
        )
        .await,
        "the bridge did not come up"
    );
    Bridged {
        keys,
        observer,
        shutdown,
        bridge,
        _router: router,
    }
}

impl Bridged {
    async fn stop(self) {
        self.shutdown.cancel();
        let stopped = tokio::time::timeout(TIMEOUT, self.bridge)
            .await
            .expect("the bridge stops on shutdown");
        stopped
            .expect("bridge task")
            .expect("the bridge ran cleanly");
    }
}

async fn next<M: tapmap_schemas::Message>(subscriber: &TypedSubscriber<M>, what: &str) -> M {
    tokio::time::timeout(TIMEOUT, subscriber.recv())
        .await
        .unwrap_or_else(|_| panic!("no {what} within {TIMEOUT:?}"))
        .unwrap_or_else(|| panic!("the {what} subscriber closed"))
        .message
}

/// The map the stand-in published, from its dump.
struct Dumped {
    cells: Vec<i8>,
    width: u32,
    height: u32,
    resolution: f64,
    origin: [f64; 3],
}

fn read_dump(path: &Path) -> Dumped {
    let cells = std::fs::read(path)
        .expect("dumped cells")
        .into_iter()
        .map(|b| b as i8)
        .collect();
    let meta: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(path.with_extension("bin.json")).expect("dumped metadata"),
    )
    .expect("metadata JSON");
    let origin = meta["origin"].as_array().expect("origin");
    Dumped {
        cells,
        width: meta["width"].as_u64().expect("width") as u32,
        height: meta["height"].as_u64().expect("height") as u32,
        resolution: meta["resolution"].as_f64().expect("resolution"),
        origin: [0, 1, 2].map(|i| origin[i].as_f64().expect("origin value")),
    }
}

fn assert_same_map(grid: &OccupancyGrid, dumped: &Dumped) {
    assert_eq!((grid.width, grid.height), (dumped.width, dumped.height));
    assert!((grid.resolution_m as f64 - dumped.resolution).abs() < 1e-6);
    assert!((grid.origin.x_m - dumped.origin[0]).abs() < 1e-9);
    assert!((grid.origin.y_m - dumped.origin[1]).abs() < 1e-9);
    assert!((grid.origin.yaw_rad - dumped.origin[2]).abs() < 1e-9);
    let differing = grid
        .cells_i8()
        .zip(&dumped.cells)
        .filter(|(a, b)| a != *b)
        .count();
    assert_eq!(grid.cell_count(), dumped.cells.len());
    assert_eq!(differing, 0, "{differing} cells differ");
}

impl Dumped {
    fn centre_of(&self, index: usize) -> (f64, f64) {
        let (col, row) = (index % self.width as usize, index / self.width as usize);
        (
            self.origin[0] + (col as f64 + 0.5) * self.resolution,
            self.origin[1] + (row as f64 + 0.5) * self.resolution,
        )
    }

    /// The centre of the cell nearest `(x, y)` whose value passes `wanted`.
    fn nearest(&self, x: f64, y: f64, wanted: impl Fn(i8) -> bool) -> (f64, f64) {
        self.by_distance(x, y, wanted, std::cmp::Ordering::Less)
    }

    /// The centre of the cell farthest from `(x, y)` whose value passes `wanted`.
    fn farthest(&self, x: f64, y: f64, wanted: impl Fn(i8) -> bool) -> (f64, f64) {
        self.by_distance(x, y, wanted, std::cmp::Ordering::Greater)
    }

    fn by_distance(
        &self,
        x: f64,
        y: f64,
        wanted: impl Fn(i8) -> bool,
        keep: std::cmp::Ordering,
    ) -> (f64, f64) {
        let distance = |p: &(f64, f64)| (p.0 - x).hypot(p.1 - y);
        (0..self.cells.len())
            .filter(|&i| wanted(self.cells[i]))
            .map(|i| self.centre_of(i))
            .reduce(|best, p| {
                if distance(&p).total_cmp(&distance(&best)) == keep {
                    p
                } else {
                    best
                }
            })
            .expect("such a cell")
    }
}

struct Driver {
    goals: TypedPublisher<NavGoal>,
    cancels: TypedPublisher<NavCancel>,
    statuses: TypedSubscriber<NavStatus>,
    finals: HashMap<u64, NavStatus>,
    active: HashSet<u64>,
}

impl Driver {
    async fn new(bridged: &Bridged) -> Self {
        Self {
            goals: TypedPublisher::declare(&bridged.observer, &bridged.keys.nav_goal())
                .await
                .expect("goal publisher"),
            cancels: TypedPublisher::declare(&bridged.observer, &bridged.keys.nav_cancel())
                .await
                .expect("cancel publisher"),
            statuses: TypedSubscriber::declare(&bridged.observer, &bridged.keys.nav_status())
                .await
                .expect("status subscriber"),
            finals: HashMap::new(),
            active: HashSet::new(),
        }
    }

    fn goal(goal_id: u64, x: f64, y: f64, yaw: f64) -> NavGoal {
        NavGoal {
            goal_id,
            stamp_ns: goal_id,
            target: Pose2D::new(x, y, yaw),
            position_tolerance_m: 0.05,
            yaw_tolerance_rad: 0.05,
        }
    }

    async fn send(&self, goal: &NavGoal) {
        self.goals.put(goal).await.expect("goal sent");
    }

    async fn take_status(&mut self, wait: Duration) -> bool {
        match tokio::time::timeout(wait, self.statuses.recv()).await {
            Ok(Some(received)) => {
                let status = received.message;
                if status.state.is_final() {
                    self.finals.entry(status.goal_id).or_insert(status);
                } else if status.state == NavState::Active {
                    self.active.insert(status.goal_id);
                }
                true
            }
            _ => false,
        }
    }

    /// Sends a goal the way the executor does (again every second until an answer: the zenoh
    /// side of the bridge may not be subscribed yet) and returns its final status.
    async fn drive(&mut self, goal: &NavGoal) -> NavStatus {
        let started = Instant::now();
        let mut last_sent: Option<Instant> = None;
        loop {
            if let Some(done) = self.finals.get(&goal.goal_id) {
                return done.clone();
            }
            assert!(
                started.elapsed() < TIMEOUT,
                "goal {} never ended",
                goal.goal_id
            );
            if last_sent.is_none_or(|at| at.elapsed() > Duration::from_secs(1)) {
                self.send(goal).await;
                last_sent = Some(Instant::now());
            }
            self.take_status(Duration::from_millis(200)).await;
        }
    }

    async fn wait_active(&mut self, goal_id: u64) {
        let started = Instant::now();
        while !self.active.contains(&goal_id) && !self.finals.contains_key(&goal_id) {
            assert!(
                started.elapsed() < TIMEOUT,
                "goal {goal_id} never became active"
            );
            self.take_status(Duration::from_millis(200)).await;
        }
    }
}

fn shared_map(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../../../shared/maps")
        .join(name)
}

/// GMapping's map (a real one, from ../shared/maps), the tf chain, and move_base's three
/// endings and a burst, through one bridge.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn map_pose_goals_cancel_and_burst_through_real_ros1() {
    let dir = tempfile::tempdir().expect("temp dir");
    let dump = dir.path().join("map.bin");
    let map_yaml = shared_map("tb3_world_gmapping.yaml");
    let ros = start_ros(
        &[
            "--map-yaml",
            map_yaml.to_str().expect("utf-8 path"),
            "--dump",
            dump.to_str().expect("utf-8 path"),
            "--start",
            "-2.0",
            "-0.5",
            "0.3",
            "--map-from-odom",
            "0.4",
            "-0.3",
            "0.1",
            "--speed",
            "1.0",
            // move_base comes up late: the first goals are published before its subscriber is
            // connected and lost on the wire, so the bridge must re-send them.
            "--server-delay",
            "3",
        ],
        dir.path(),
    );
    let dumped = read_dump(&dump);
    let bridged = start_bridge(&ros.master_uri).await;
    let grids = TypedSubscriber::<OccupancyGrid>::declare_latest(
        &bridged.observer,
        &bridged.keys.occupancy(),
    )
    .await
    .expect("grid subscriber");
    let poses =
        TypedSubscriber::<RobotPose>::declare_latest(&bridged.observer, &bridged.keys.pose())
            .await
            .expect("pose subscriber");
    let scans =
        TypedSubscriber::<LaserScan>::declare_latest(&bridged.observer, &bridged.keys.scan())
            .await
            .expect("scan subscriber");
    let mut driver = Driver::new(&bridged).await;

    // The map, cell for cell (the bridge publishes it again every few seconds for late
    // joiners such as this subscriber).
    let grid = next(&grids, "map").await;
    assert_same_map(&grid, &dumped);

    // The pose is map ← odom ← base_link composed: the stand-in's pose in the map frame.
    let pose = next(&poses, "pose").await.map_from_base_link;
    assert!(
        (pose.x_m + 2.0).abs() < 1e-6
            && (pose.y_m + 0.5).abs() < 1e-6
            && (pose.yaw_rad - 0.3).abs() < 1e-6,
        "pose {pose:?} is not the tf chain's (-2, -0.5, 0.3)"
    );

    // The LiDAR, moved into base_link.
    let scan = next(&scans, "scan").await;
    assert_eq!(scan.ranges_m.len(), 360);
    assert!(
        scan.ranges_m.iter().any(|r| r.is_finite()),
        "the scan sees no wall"
    );

    // SUCCEEDED: a free cell about a metre away; the pose follows.
    let (fx, fy) = dumped.nearest(-1.2, -0.9, |v| v == 0);
    let succeeded = driver.drive(&Driver::goal(1, fx, fy, 1.0)).await;
    assert_eq!(succeeded.state, NavState::Succeeded, "{succeeded:?}");
    let reached = {
        let started = Instant::now();
        loop {
            let pose = next(&poses, "pose").await.map_from_base_link;
            if (pose.x_m - fx).abs() < 1e-6 && (pose.y_m - fy).abs() < 1e-6 {
                break pose;
            }
            assert!(
                started.elapsed() < TIMEOUT,
                "the pose never reached the goal: {pose:?}"
            );
        }
    };
    assert!((reached.yaw_rad - 1.0).abs() < 1e-6);

    // ABORTED: a goal inside an obstacle.
    let (ox, oy) = dumped.nearest(0.0, 0.0, |v| v >= 65);
    let aborted = driver.drive(&Driver::goal(2, ox, oy, 0.0)).await;
    assert_eq!(aborted.state, NavState::Aborted, "{aborted:?}");
    assert!(aborted.detail.contains("obstacle"), "{aborted:?}");

    // PREEMPTED: the farthest free cell (seconds of driving), cancelled once move_base works
    // on it.
    let (far_x, far_y) = dumped.farthest(fx, fy, |v| v == 0);
    let far = Driver::goal(3, far_x, far_y, 0.0);
    driver.send(&far).await;
    driver.wait_active(3).await;
    driver
        .cancels
        .put(&NavCancel { goal_id: 3 })
        .await
        .expect("cancel sent");
    let preempted = driver.drive(&far).await;
    assert_eq!(preempted.state, NavState::Preempted, "{preempted:?}");

    // A burst: each goal sent once, back to back. Every one ends (the simple action server
    // preempts or recalls all but the newest), and the newest is reached.
    let burst: Vec<NavGoal> = (0..20u64)
        .map(|i| {
            let (x, y) = dumped.nearest(fx - 0.3 + 0.05 * i as f64, fy, |v| v == 0);
            Driver::goal(100 + i, x, y, 0.0)
        })
        .collect();
    for goal in &burst {
        driver.send(goal).await;
    }
    let started = Instant::now();
    while !burst.iter().all(|g| driver.finals.contains_key(&g.goal_id)) {
        let missing: Vec<u64> = burst
            .iter()
            .map(|g| g.goal_id)
            .filter(|id| !driver.finals.contains_key(id))
            .collect();
        assert!(
            started.elapsed() < TIMEOUT,
            "goals lost in the burst: {missing:?}"
        );
        driver.take_status(Duration::from_millis(200)).await;
    }
    let last = &driver.finals[&119];
    assert_eq!(last.state, NavState::Succeeded, "{last:?}");
    for goal in &burst[..19] {
        let state = driver.finals[&goal.goal_id].state;
        assert!(
            matches!(state, NavState::Preempted | NavState::Succeeded),
            "goal {} ended {state:?}",
            goal.goal_id
        );
    }

    // The bridge gave move_base each goal once (re-sends aside) and counts what it did.
    let status = typed::get::<ServiceStatus>(
        &bridged.observer,
        &bridged
            .keys
            .status(tapmap_ros_bridge::SERVICE)
            .expect("key"),
        Duration::from_secs(10),
    )
    .await
    .expect("the bridge reports its status");
    let counter = |name: &str| {
        status
            .counters
            .iter()
            .find(|c| c.name == name)
            .map_or(0, |c| c.value)
    };
    eprintln!("bridge counters: {:?}", status.counters);
    assert_eq!(counter("goals_sent"), 23);
    assert!(
        counter("goals_resent") >= 1,
        "the late move_base needed no re-send?"
    );
    assert!(counter("goals_succeeded") >= 2);
    assert!(counter("maps") >= 1 && counter("poses") >= 1 && counter("scans") >= 1);

    bridged.stop().await;
    drop(ros);
}

/// GMapping's default map, 4000 × 4000 cells (16 MB), reaches tapmap intact each time it is
/// published.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_gmapping_sized_map_arrives_intact_every_time() {
    let dir = tempfile::tempdir().expect("temp dir");
    let dump = dir.path().join("map.bin");
    let ros = start_ros(
        &[
            "--width",
            "4000",
            "--height",
            "4000",
            "--seed",
            "7",
            "--scan-hz",
            "0",
            "--map-every",
            "3",
            "--dump",
            dump.to_str().expect("utf-8 path"),
        ],
        dir.path(),
    );
    let dumped = read_dump(&dump);
    let bridged = start_bridge(&ros.master_uri).await;
    let grids =
        TypedSubscriber::<OccupancyGrid>::declare(&bridged.observer, &bridged.keys.occupancy())
            .await
            .expect("grid subscriber");
    let mut stamps = HashSet::new();
    while stamps.len() < 3 {
        let grid = next(&grids, "4000 x 4000 map").await;
        assert_same_map(&grid, &dumped);
        stamps.insert(grid.stamp_ns);
    }
    bridged.stop().await;
    drop(ros);
}

/// roscore restarted under a running bridge (and its nodes respawned, as `respawn="true"`
/// does): the bridge notices that the new rosmaster does not know it, registers its
/// subscribers and publishers again, and goals and the map flow as before.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_bridge_registers_again_after_the_rosmaster_restarts() {
    let dir = tempfile::tempdir().expect("temp dir");
    let dump = dir.path().join("map.bin");
    let map_yaml = shared_map("tb3_world_gmapping.yaml");
    let standin_args = [
        "--map-yaml",
        map_yaml.to_str().expect("utf-8 path"),
        "--dump",
        dump.to_str().expect("utf-8 path"),
        "--start",
        "-2.0",
        "-0.5",
        "0.3",
        "--speed",
        "1.0",
    ];
    let mut ros = start_ros(&standin_args, dir.path());
    let dumped = read_dump(&dump);
    let bridged = start_bridge(&ros.master_uri).await;
    let mut driver = Driver::new(&bridged).await;
    let (fx, fy) = dumped.nearest(-1.2, -0.9, |v| v == 0);
    let before = driver.drive(&Driver::goal(1, fx, fy, 0.0)).await;
    assert_eq!(before.state, NavState::Succeeded, "{before:?}");

    ros.restart(&standin_args, dir.path(), TIMEOUT)
        .unwrap_or_else(|err| panic!("{err}"));
    // The bridge tells the operator what happened and comes back Ready, registered twice.
    let status_key = bridged
        .keys
        .status(tapmap_ros_bridge::SERVICE)
        .expect("key");
    let started = Instant::now();
    loop {
        let status =
            typed::get::<ServiceStatus>(&bridged.observer, &status_key, Duration::from_secs(5))
                .await;
        if let Ok(status) = status {
            let registrations = status
                .counters
                .iter()
                .find(|c| c.name == "registrations")
                .map_or(1, |c| c.value);
            if registrations >= 2 && status.state == tapmap_schemas::ServiceState::Ready {
                break;
            }
        }
        assert!(
            started.elapsed() < TIMEOUT,
            "the bridge did not register again with the new rosmaster"
        );
        tokio::time::sleep(Duration::from_millis(200)).await;
    }
    // A goal after the restart reaches the new move_base and ends, and the new map arrives.
    let (gx, gy) = dumped.nearest(-1.6, -0.4, |v| v == 0);
    let after = driver.drive(&Driver::goal(2, gx, gy, 0.5)).await;
    assert_eq!(after.state, NavState::Succeeded, "{after:?}");
    let grids = TypedSubscriber::<OccupancyGrid>::declare_latest(
        &bridged.observer,
        &bridged.keys.occupancy(),
    )
    .await
    .expect("grid subscriber");
    assert_same_map(&next(&grids, "map after the restart").await, &dumped);
    bridged.stop().await;
    drop(ros);
}
