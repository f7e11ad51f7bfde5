//! The shipped router configs (deploy/zenoh/) keep an operator read-only: robot router ←
//! base-station router ← operator client, on loopback, with the files' own logins and access
//! rules. A denied publish or command must not reach the robot, while what an operator may do
//! (subscribe, read the map and progress) still works; the same test with access control turned
//! off shows the publish would arrive, so the denial is what stops it.

use std::{path::PathBuf, time::Duration};

use tapmap_runtime::{
    testing::free_loopback_port,
    typed::{self, TypedPublisher, TypedQueryable, TypedSubscriber},
};
use tapmap_schemas::{
    encode, Keys, MissionCounters, MissionPhase, MissionProgress, NavGoal, Pose2D, RobotPose, TapId,
};

fn deploy_file(name: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../deploy/zenoh")
        .join(name)
}

/// A shipped Zenoh file with its endpoints and dictionary path made fit for this test.
fn config(file: &str, edits: &[(&str, String)]) -> zenoh::Config {
    let path = deploy_file(file);
    let mut config =
        zenoh::Config::from_file(&path).unwrap_or_else(|err| panic!("{}: {err}", path.display()));
    for (key, value) in edits {
        config
            .insert_json5(key, value)
            .unwrap_or_else(|err| panic!("{file}: {key} = {value}: {err}"));
    }
    config
}

fn endpoints(endpoint: &str) -> String {
    format!("[\"{endpoint}\"]")
}

fn dictionary(name: &str) -> String {
    format!("\"{}\"", deploy_file(name).display())
}

struct Topology {
    _robot_router: zenoh::Session,
    _base_router: zenoh::Session,
    robot: zenoh::Session,
    operator: zenoh::Session,
    base_endpoint: String,
}

async fn topology(access_control: bool) -> Topology {
    let robot_endpoint = format!("tcp/127.0.0.1:{}", free_loopback_port());
    let base_endpoint = format!("tcp/127.0.0.1:{}", free_loopback_port());
    let acl = access_control.to_string();
    let robot_router = zenoh::open(config(
        "robot-router.json5",
        &[
            ("listen/endpoints", endpoints(&robot_endpoint)),
            (
                "transport/auth/usrpwd/dictionary_file",
                dictionary("robot-users.txt"),
            ),
            ("access_control/enabled", acl.clone()),
            // Loopback is not the Wi-Fi: no downsampling in this test.
            ("downsampling", "[]".into()),
        ],
    ))
    .await
    .expect("robot router");
    let robot = zenoh::open(config(
        "robot-services.json5",
        &[("connect/endpoints", endpoints(&robot_endpoint))],
    ))
    .await
    .expect("a robot service logs in");
    let base_router = zenoh::open(config(
        "base-station-router.json5",
        &[
            ("listen/endpoints", endpoints(&base_endpoint)),
            ("connect/endpoints", endpoints(&robot_endpoint)),
            (
                "transport/auth/usrpwd/dictionary_file",
                dictionary("base-station-users.txt"),
            ),
            ("access_control/enabled", acl),
        ],
    ))
    .await
    .expect("base-station router");
    let operator = zenoh::open(config(
        "operator.json5",
        &[("connect/endpoints", endpoints(&base_endpoint))],
    ))
    .await
    .expect("the operator logs in");
    Topology {
        _robot_router: robot_router,
        _base_router: base_router,
        robot,
        operator,
        base_endpoint,
    }
}

fn progress() -> MissionProgress {
    MissionProgress {
        stamp_ns: 1,
        phase: MissionPhase::Tapping,
        counters: MissionCounters {
            rounds: 1,
            ..MissionCounters::default()
        },
        taps_done: 7,
        taps_left: 3,
        exploration_complete: false,
        detail: String::new(),
        tour_left: vec![],
        frontier_goal: None,
        frontiers_left: Vec::new(),
        tap_points_unreachable: Vec::new(),
    }
}

/// What reached the robot of the operator's writes and commands.
#[derive(Debug, Default, PartialEq)]
struct Reached {
    goals: usize,
    tap_requests: usize,
}

async fn operator_tries_to_command(access_control: bool) -> Reached {
    let net = topology(access_control).await;
    let keys = Keys::new("robot1").unwrap();

    // The robot side: it takes goals and tap requests, publishes its pose, serves progress.
    let goals = TypedSubscriber::<NavGoal>::declare(&net.robot, &keys.nav_goal())
        .await
        .unwrap();
    let tap_requests = net
        .robot
        .declare_queryable(keys.tap_request_all())
        .await
        .unwrap();
    let progress_queries = TypedQueryable::declare(&net.robot, &keys.mission_progress())
        .await
        .unwrap();
    let server = tokio::spawn(async move {
        while let Some(query) = progress_queries.recv().await {
            let _ = query.reply(&progress()).await;
        }
    });
    let pose_out = TypedPublisher::<RobotPose>::declare(&net.robot, &keys.pose())
        .await
        .unwrap();
    let publisher = tokio::spawn(async move {
        loop {
            let pose = RobotPose {
                stamp_ns: 1,
                map_from_base_link: Pose2D::new(1.0, 2.0, 0.0),
            };
            if pose_out.put(&pose).await.is_err() {
                break;
            }
            tokio::time::sleep(Duration::from_millis(50)).await;
        }
    });

    // What an operator may do works: it hears the pose and reads the progress.
    let poses = TypedSubscriber::<RobotPose>::declare(&net.operator, &keys.pose())
        .await
        .unwrap();
    tokio::time::timeout(Duration::from_secs(30), poses.recv())
        .await
        .expect("the operator hears the robot's pose")
        .expect("pose");
    let read = |session: zenoh::Session| {
        let key = keys.mission_progress();
        async move {
            for _ in 0..60 {
                if let Ok(p) =
                    typed::get::<MissionProgress>(&session, &key, Duration::from_secs(2)).await
                {
                    return p;
                }
                tokio::time::sleep(Duration::from_millis(100)).await;
            }
            panic!("the operator cannot read the mission's progress");
        }
    };
    assert_eq!(read(net.operator.clone()).await.taps_done, 7);

    // The operator tries to command the robot: a navigation goal, a tap request, a wildcard
    // query that would reach the tap head, a forged map update.
    let goal = NavGoal {
        goal_id: 42,
        stamp_ns: 1,
        target: Pose2D::new(3.0, 0.0, 0.0),
        position_tolerance_m: 0.2,
        yaw_tolerance_rad: 0.5,
    };
    net.operator
        .put(keys.nav_goal(), encode(&goal))
        .await
        .unwrap();
    let tap_key = keys.tap_request(&TapId::new("op-1").unwrap());
    let _ = net
        .operator
        .get(tap_key)
        .timeout(Duration::from_secs(1))
        .await
        .unwrap()
        .recv_async()
        .await;
    let _ = net
        .operator
        .get("tapmap/robot1/*/request/*")
        .timeout(Duration::from_secs(1))
        .await
        .unwrap()
        .recv_async()
        .await;
    net.operator
        .put(keys.material_map(), vec![1u8, 2, 3])
        .await
        .unwrap();
    // A read sent after them on the same link: once its answer is back, anything sent before it
    // that was let through has reached the robot too (one reliable, ordered link per hop).
    read(net.operator.clone()).await;
    tokio::time::sleep(Duration::from_millis(300)).await;

    let mut reached = Reached::default();
    while let Ok(Some(_)) = tokio::time::timeout(Duration::from_millis(10), goals.recv()).await {
        reached.goals += 1;
    }
    while let Ok(Some(_)) = tap_requests.try_recv() {
        reached.tap_requests += 1;
    }

    // A wrong password gets no session at all.
    let mut bad = config(
        "operator.json5",
        &[("connect/endpoints", endpoints(&net.base_endpoint))],
    );
    bad.insert_json5("transport/auth/usrpwd/password", "\"guess\"")
        .unwrap();
    assert!(
        zenoh::open(bad).await.is_err(),
        "a wrong password must not log in"
    );

    server.abort();
    publisher.abort();
    reached
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn an_operator_can_read_but_its_commands_never_reach_the_robot() {
    let reached = operator_tries_to_command(true).await;
    assert_eq!(
        reached,
        Reached::default(),
        "a denied message reached the robot"
    );
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn without_access_control_the_same_commands_would_arrive() {
    // The control: the same topology and logins with the rules off. If this failed, the test
    // above would prove nothing.
    let reached = operator_tries_to_command(false).await;
    assert_eq!(reached.goals, 1);
    assert_eq!(reached.tap_requests, 2);
}

/// `tapmap status` against `endpoint` with `extra` arguments: (success, stderr).
async fn status(endpoint: &str, extra: &[String]) -> (bool, String) {
    let mut command = std::process::Command::new(env!("CARGO_BIN_EXE_tapmap"));
    command
        .args(["status", "--connect", endpoint])
        .args(extra)
        .env_remove("RUST_LOG");
    let output = tokio::task::spawn_blocking(move || command.output())
        .await
        .unwrap()
        .expect("cannot run tapmap");
    (
        output.status.success(),
        String::from_utf8_lossy(&output.stderr).into_owned(),
    )
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_refused_login_is_told_apart_from_a_missing_router() {
    let net = topology(true).await;
    // No login at all against the base station's router, which requires one.
    let (ok, stderr) = status(&net.base_endpoint, &[]).await;
    assert!(!ok);
    assert!(
        stderr.contains("is running but refused this session") && stderr.contains("--zenoh-config"),
        "{stderr}"
    );
    assert!(!stderr.contains("is `tapmap up` running"), "{stderr}");
    // One line, not a screen of transport warnings.
    assert_eq!(stderr.trim().lines().count(), 1, "{stderr}");
    // With the operator's config (and this test's endpoint on top) it logs in.
    let operator = [
        "--zenoh-config".to_string(),
        deploy_file("operator.json5").display().to_string(),
    ];
    let (ok, stderr) = status(&net.base_endpoint, &operator).await;
    assert!(ok, "{stderr}");
    // Nobody listening is the other error.
    let nobody = format!("tcp/127.0.0.1:{}", free_loopback_port());
    let (ok, stderr) = status(&nobody, &[]).await;
    assert!(!ok);
    assert!(stderr.contains("nothing listens there"), "{stderr}");
    assert!(stderr.contains("is `tapmap up` running"), "{stderr}");
}
