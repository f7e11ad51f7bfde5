//! The tap pipeline through real processes: `tapmap up` runs the mapper, the tap head
//! (simulated backend), the denoiser and the classifier (the shipped model) as children; tap
//! requests go in over Zenoh, each is answered once its observation is stored, the classifier is
//! `kill -9`ed mid-stream and restarted by the launcher, and `tapmap map get --json` ends up
//! with every tap exactly once, labelled by the shipped model.

use std::{
    collections::BTreeMap,
    path::{Path, PathBuf},
    process::{Command, Stdio},
    time::{Duration, Instant},
};

use nix::sys::signal::{kill, Signal};
use nix::unistd::Pid;
use tapmap_runtime::{deliver_until_acked, testing, typed, CancellationToken, RetryPolicy};
use tapmap_schemas::*;

const WAIT: Duration = Duration::from_secs(120);
const ROBOT: &str = "pipe";

fn tapmap() -> Command {
    Command::new(env!("CARGO_BIN_EXE_tapmap"))
}

use crate::common;
use common::Stopped as Launcher;

fn write_profile(dir: &Path, endpoint: &str) -> PathBuf {
    let profile = dir.join("profile.toml");
    let db = dir.join("mapper.sqlite");
    let restart = "restart = \"on-failure\"\n[services.backoff]\ninitial_ms = 100\nmax_ms = 1000\n";
    std::fs::write(
        &profile,
        format!(
            "robot_id = \"{ROBOT}\"\n[router]\nlisten = [\"{endpoint}\"]\n\n\
             [[services]]\nname = \"mapper\"\nargs = [\"--db\", \"{}\"]\n{restart}\n\
             [[services]]\nname = \"audio-capture\"\nargs = [\"--backend\", \"simulated\", \"--seed\", \"7\"]\n{restart}\n\
             [[services]]\nname = \"denoiser\"\n{restart}\n\
             [[services]]\nname = \"classifier\"\n{restart}\n",
            db.display()
        ),
    )
    .unwrap();
    profile
}

/// The pid a service reports once it is alive and answering (and is not `not`).
fn request(n: usize) -> TapRequest {
    let material = Material::ALL[n % Material::COUNT];
    TapRequest {
        stamp_ns: n as u64,
        context: TapContext {
            tap_id: TapId::new(format!("pipe-{n:03}")).unwrap(),
            tap_point: Point2::new(n as f64 * 0.3, 1.0),
            tap_yaw_rad: std::f64::consts::FRAC_PI_2,
            map_from_base_link: Pose2D::new(n as f64 * 0.3, 0.6, std::f64::consts::FRAC_PI_2),
            segment: None,
            ground_truth: Some(material),
        },
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn taps_go_from_request_to_the_map_through_every_stage_and_survive_a_killed_classifier() {
    let dir = tempfile::tempdir().unwrap();
    let endpoint = format!("tcp/127.0.0.1:{}", testing::free_loopback_port());
    let _launcher = Launcher(
        tapmap()
            .args(["up", "--profile"])
            .arg(write_profile(dir.path(), &endpoint))
            .env("RUST_LOG", "info")
            .stdin(Stdio::null())
            .spawn()
            .expect("cannot start tapmap up"),
    );
    let session = common::connect(&endpoint, WAIT).await;
    let keys = Keys::new(ROBOT).unwrap();
    for service in ["mapper", "audio-capture", "denoiser"] {
        common::service_pid(&session, &keys, service, None, WAIT).await;
    }
    let classifier_pid = common::service_pid(&session, &keys, "classifier", None, WAIT).await;

    let policy = RetryPolicy {
        attempt_timeout: Duration::from_secs(5),
        initial_backoff: Duration::from_millis(100),
        max_backoff: Duration::from_secs(1),
    };
    let shutdown = CancellationToken::new();
    const TOTAL: usize = 16;
    const KILL_AFTER: usize = 8;
    let mut acks = Vec::new();
    for n in 0..TOTAL {
        if n == KILL_AFTER {
            kill(Pid::from_raw(classifier_pid as i32), Signal::SIGKILL).unwrap();
        }
        let request = request(n);
        let ack: ObservationAck = tokio::time::timeout(
            WAIT,
            deliver_until_acked(
                &session,
                &keys.tap_request(&request.context.tap_id),
                &request,
                policy,
                &shutdown,
            ),
        )
        .await
        .expect("tap never acknowledged")
        .expect("tap refused");
        assert_eq!(ack.tap_id, request.context.tap_id);
        acks.push(ack);
    }
    let new_pid =
        common::service_pid(&session, &keys, "classifier", Some(classifier_pid), WAIT).await;
    assert_ne!(
        new_pid, classifier_pid,
        "the launcher restarted the classifier"
    );

    // A resent request of a finished tap is answered without a second observation.
    let again: ObservationAck = deliver_until_acked(
        &session,
        &keys.tap_request(&request(3).context.tap_id),
        &request(3),
        policy,
        &shutdown,
    )
    .await
    .unwrap();
    assert_eq!(again.seq, acks[3].seq);

    let output = tapmap()
        .args([
            "map",
            "get",
            "--json",
            "--connect",
            &endpoint,
            "--robot-id",
            ROBOT,
        ])
        .stdin(Stdio::null())
        .output()
        .unwrap();
    let map = common::json_output(&output);
    let observations = map["observations"].as_array().unwrap();
    assert_eq!(observations.len(), TOTAL, "every tap stored exactly once");
    let mut by_tap = BTreeMap::new();
    for observation in observations {
        by_tap.insert(
            observation["tap_id"].as_str().unwrap().to_string(),
            observation.clone(),
        );
    }
    assert_eq!(by_tap.len(), TOTAL);
    let mut correct = 0;
    let mut wrong = Vec::new();
    for n in 0..TOTAL {
        let observation = &by_tap[&format!("pipe-{n:03}")];
        assert!(
            observation["model_id"]
                .as_str()
                .unwrap()
                .starts_with("tapmap-default@"),
            "{observation}"
        );
        let probabilities = observation["probabilities"].as_object().unwrap();
        assert_eq!(probabilities.len(), Material::COUNT);
        let sum: f64 = probabilities.values().map(|p| p.as_f64().unwrap()).sum();
        assert!((sum - 1.0).abs() < 1e-3, "probabilities sum to {sum}");
        if observation["label"] == Material::ALL[n % Material::COUNT].name() {
            correct += 1;
        } else {
            wrong.push(format!(
                "{} heard as {}",
                Material::ALL[n % Material::COUNT],
                observation["label"]
            ));
        }
    }
    assert!(
        correct >= TOTAL - 1,
        "only {correct} of {TOTAL} taps labelled as what was hit: {wrong:?}"
    );

    // The denoiser's clean clip of each tap reaches the mapper's store.
    let tap = request(5).context.tap_id;
    let deadline = Instant::now() + WAIT;
    let clip = loop {
        match typed::get::<CleanClip>(&session, &keys.audio_clean(&tap), Duration::from_secs(2))
            .await
        {
            Ok(clip) => break clip,
            Err(_) if Instant::now() < deadline => {
                tokio::time::sleep(Duration::from_millis(100)).await
            }
            Err(err) => panic!("no clean clip of {tap}: {err}"),
        }
    };
    assert_eq!(clip.samples.len(), tapmap_audio::CLIP_SAMPLES);
    assert!(clip.noise_reduction_db > 0.0, "{}", clip.noise_reduction_db);
    session.close().await.ok();
}
