//! What the operator benches share: the deployment's three hops on loopback (robot router ←
//! base-station router ← operator client) with the shipped logins and access rules of
//! deploy/zenoh/, and the observations they send.

use std::path::PathBuf;

use tapmap_runtime::testing::free_loopback_port;
use tapmap_schemas::{Material, MaterialObservation, Point2, Pose2D, TapContext, TapId};

fn deploy_file(name: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../deploy/zenoh")
        .join(name)
}

fn config(file: &str, edits: &[(&str, String)]) -> zenoh::Config {
    let mut config = zenoh::Config::from_file(deploy_file(file)).expect("shipped Zenoh file");
    for (key, value) in edits {
        config.insert_json5(key, value).expect("Zenoh setting");
    }
    config
}

/// The sessions: the robot's services' and the operator's (the routers are kept open).
pub struct Topology {
    pub robot: zenoh::Session,
    pub operator: zenoh::Session,
    _routers: [zenoh::Session; 2],
}

pub async fn open() -> Topology {
    let robot_endpoint = format!("tcp/127.0.0.1:{}", free_loopback_port());
    let base_endpoint = format!("tcp/127.0.0.1:{}", free_loopback_port());
    let list = |e: &str| format!("[\"{e}\"]");
    let dictionary = |f: &str| format!("\"{}\"", deploy_file(f).display());
    let robot_router = zenoh::open(config(
        "robot-router.json5",
        &[
            ("listen/endpoints", list(&robot_endpoint)),
            (
                "transport/auth/usrpwd/dictionary_file",
                dictionary("robot-users.txt"),
            ),
            ("downsampling", "[]".into()),
        ],
    ))
    .await
    .expect("robot router");
    let robot = zenoh::open(config(
        "robot-services.json5",
        &[("connect/endpoints", list(&robot_endpoint))],
    ))
    .await
    .expect("robot session");
    let base_router = zenoh::open(config(
        "base-station-router.json5",
        &[
            ("listen/endpoints", list(&base_endpoint)),
            ("connect/endpoints", list(&robot_endpoint)),
            (
                "transport/auth/usrpwd/dictionary_file",
                dictionary("base-station-users.txt"),
            ),
        ],
    ))
    .await
    .expect("base-station router");
    let operator = zenoh::open(config(
        "operator.json5",
        &[("connect/endpoints", list(&base_endpoint))],
    ))
    .await
    .expect("operator session");
    Topology {
        robot,
        operator,
        _routers: [robot_router, base_router],
    }
}

/// Tap `n`'s observation: the paper's classes in turn, on a 50-wide grid of points.
pub fn observation(n: usize) -> MaterialObservation {
    let label = Material::ALL[n % Material::COUNT];
    let mut probabilities = vec![0.01f32; Material::COUNT];
    probabilities[label.paper_index().unwrap()] = 1.0 - 0.01 * (Material::COUNT - 1) as f32;
    MaterialObservation {
        stamp_ns: n as u64,
        context: TapContext {
            tap_id: TapId::new(format!("bench-{n}")).expect("tap id"),
            tap_point: Point2::new((n % 50) as f64 * 0.5, (n / 50) as f64 * 2.0),
            tap_yaw_rad: 0.0,
            map_from_base_link: Pose2D::new(
                (n % 50) as f64 * 0.5,
                (n / 50) as f64 * 2.0 - 0.4,
                1.57,
            ),
            segment: None,
            ground_truth: None,
        },
        classes: Material::ALL.to_vec(),
        probabilities,
        label,
        model_id: "bench".into(),
    }
}

/// Prints a latency line (median, p90, p99, max) and gives the median in ms.
pub fn summary(name: &str, mut samples: Vec<std::time::Duration>) -> f64 {
    if samples.is_empty() {
        println!("{name:<44} n    0");
        return f64::NAN;
    }
    samples.sort();
    let ms = |d: std::time::Duration| d.as_secs_f64() * 1e3;
    let at = |q: f64| samples[((samples.len() - 1) as f64 * q).round() as usize];
    println!(
        "{name:<44} n {:>5}  median {:>8.3} ms  p90 {:>8.3} ms  p99 {:>8.3} ms  max {:>8.3} ms",
        samples.len(),
        ms(at(0.5)),
        ms(at(0.9)),
        ms(at(0.99)),
        ms(*samples.last().expect("samples"))
    );
    ms(at(0.5))
}

/// Sends taps until the operator hears the mapper's update of one (its subscription has
/// crossed both routers), then drains what is still on its way; gives the taps it sent.
pub async fn warm_up(
    robot: &zenoh::Session,
    keys: &tapmap_schemas::Keys,
    updates: &tapmap_runtime::typed::TypedSubscriber<tapmap_schemas::MaterialMapUpdate>,
    shutdown: &tapmap_runtime::CancellationToken,
) -> usize {
    let policy = tapmap_runtime::RetryPolicy::default();
    let mut sent = 0;
    loop {
        tapmap_mapper_client::send_observation(robot, keys, &observation(sent), policy, shutdown)
            .await
            .expect("warm-up observation");
        sent += 1;
        if tokio::time::timeout(std::time::Duration::from_millis(500), updates.recv())
            .await
            .is_ok()
        {
            break;
        }
    }
    while tokio::time::timeout(std::time::Duration::from_millis(300), updates.recv())
        .await
        .is_ok()
    {}
    sent
}

/// The robot's mapper, in this process on the robot's session, with a database of its own.
pub struct Mapper {
    pub task: tokio::task::JoinHandle<Result<(), tapmap_mapper::MapperError>>,
    pub shutdown: tapmap_runtime::CancellationToken,
    _db: tempfile::TempDir,
}

pub fn start_mapper(robot: &zenoh::Session, keys: &tapmap_schemas::Keys) -> Mapper {
    let db = tempfile::tempdir().expect("temp dir");
    let shutdown = tapmap_runtime::CancellationToken::new();
    let task = tokio::spawn(tapmap_mapper::run(
        robot.clone(),
        keys.clone(),
        tapmap_mapper::MapperArgs::with_db(db.path().join("mapper.sqlite")),
        shutdown.clone(),
    ));
    Mapper {
        task,
        shutdown,
        _db: db,
    }
}
