//! Tap → marker latency at a remote operator: from the classifier handing an observation to the
//! mapper on the robot, to the map update arriving at an operator's session that is a client of
//! the base station's router (robot router ← base-station router ← operator, with the shipped
//! logins and access rules of deploy/zenoh/, on loopback). The recording window (1 s of audio)
//! and the classifier's own time are outside it. The baseline, measured in the same run, is a
//! plain publish of a message of the same size over the same two hops: the difference is what
//! the mapper adds (the SQLite commit, fusion, the update).
//!
//! `cargo bench -p tapmap --bench operator_latency` (prints its figures; `-- N` sets the taps)

use std::{path::PathBuf, time::Duration};

use tapmap_mapper::MapperArgs;
use tapmap_mapper_client::send_observation;
use tapmap_runtime::{
    testing::free_loopback_port,
    typed::{TypedPublisher, TypedSubscriber},
    CancellationToken, RetryPolicy,
};
use tapmap_schemas::{
    encode, Keys, Material, MaterialMapUpdate, MaterialObservation, Point2, Pose2D, TapContext,
    TapId,
};
use tokio::time::Instant;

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

fn observation(n: usize) -> MaterialObservation {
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

fn summary(name: &str, mut samples: Vec<Duration>) -> f64 {
    samples.sort();
    let ms = |d: Duration| d.as_secs_f64() * 1e3;
    let at = |q: f64| samples[((samples.len() - 1) as f64 * q).round() as usize];
    println!(
        "{name:<44} n {:>4}  median {:>7.3} ms  p90 {:>7.3} ms  p99 {:>7.3} ms  max {:>7.3} ms",
        samples.len(),
        ms(at(0.5)),
        ms(at(0.9)),
        ms(at(0.99)),
        ms(*samples.last().expect("samples"))
    );
    ms(at(0.5))
}

#[tokio::main(flavor = "multi_thread", worker_threads = 2)]
async fn main() {
    let taps: usize = std::env::args()
        .skip(1)
        .find_map(|a| a.parse().ok())
        .unwrap_or(200);
    let robot_endpoint = format!("tcp/127.0.0.1:{}", free_loopback_port());
    let base_endpoint = format!("tcp/127.0.0.1:{}", free_loopback_port());
    let list = |e: &str| format!("[\"{e}\"]");
    let dictionary = |f: &str| format!("\"{}\"", deploy_file(f).display());
    let _robot_router = zenoh::open(config(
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
    let _base_router = zenoh::open(config(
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

    let keys = Keys::new("robot1").expect("keys");
    let db = tempfile::tempdir().expect("temp dir");
    let shutdown = CancellationToken::new();
    let mapper = tokio::spawn(tapmap_mapper::run(
        robot.clone(),
        keys.clone(),
        MapperArgs::with_db(db.path().join("mapper.sqlite")),
        shutdown.clone(),
    ));
    let updates = TypedSubscriber::<MaterialMapUpdate>::declare(&operator, &keys.material_map())
        .await
        .expect("operator subscribes");

    // Warm up until the operator hears the mapper (the subscription has crossed both routers).
    let policy = RetryPolicy::default();
    let mut n = 0;
    loop {
        send_observation(&robot, &keys, &observation(n), policy, &shutdown)
            .await
            .expect("warm-up observation");
        n += 1;
        if tokio::time::timeout(Duration::from_millis(500), updates.recv())
            .await
            .is_ok()
        {
            break;
        }
    }
    while tokio::time::timeout(Duration::from_millis(200), updates.recv())
        .await
        .is_ok()
    {}

    // Baseline: a plain publish of a map update's size over the same hops.
    let sample_update = encode(&MaterialMapUpdate {
        seq: 1,
        observation: observation(0),
        segments: vec![],
    });
    let probe_key = format!("{}/bench/probe", keys.all().trim_end_matches("/**"));
    let probe_sub = TypedSubscriber::<MaterialMapUpdate>::declare(&operator, &probe_key)
        .await
        .expect("probe subscriber");
    let probe_pub = TypedPublisher::<MaterialMapUpdate>::declare(&robot, &probe_key)
        .await
        .expect("probe publisher");
    let mut baseline = Vec::new();
    let mut warmed = false;
    for i in 0..taps + 20 {
        let message = MaterialMapUpdate {
            seq: i as u64 + 1,
            observation: observation(i),
            segments: vec![],
        };
        let start = Instant::now();
        probe_pub.put(&message).await.expect("probe put");
        match tokio::time::timeout(Duration::from_secs(2), probe_sub.recv()).await {
            Ok(Some(_)) => {
                if warmed {
                    baseline.push(start.elapsed());
                }
                warmed = warmed || i >= 20;
            }
            // Before the first arrives, the subscription may still be crossing the routers.
            _ if warmed => println!("probe {i} lost"),
            _ => {}
        }
    }

    // Tap → marker: the observation delivered to the mapper until its update is at the operator.
    let mut to_operator = Vec::new();
    let mut to_ack = Vec::new();
    for i in 0..taps {
        let observation = observation(n + i);
        let tap_id = observation.tap_id().clone();
        let start = Instant::now();
        let sent = send_observation(&robot, &keys, &observation, policy, &shutdown);
        let heard = async {
            loop {
                match updates.recv().await {
                    Some(update) if update.message.observation.tap_id() == &tap_id => {
                        return start.elapsed()
                    }
                    Some(_) => continue,
                    None => panic!("operator session closed"),
                }
            }
        };
        let (ack, heard) = tokio::join!(
            async {
                sent.await.expect("observation stored");
                start.elapsed()
            },
            tokio::time::timeout(Duration::from_secs(5), heard)
        );
        to_ack.push(ack);
        to_operator.push(heard.expect("the operator hears every tap"));
    }

    println!(
        "operator latency over robot router → base-station router → operator client \
         ({taps} taps, {} bytes per update)",
        sample_update.len()
    );
    let base = summary("baseline: plain publish, same hops", baseline);
    summary("mapper ack at the classifier (stored)", to_ack);
    let tap = summary("tap → marker at the operator", to_operator);
    println!(
        "ratio tap → marker / baseline (medians): {:.1}×",
        tap / base
    );
    shutdown.cancel();
    let _ = mapper.await;
}
