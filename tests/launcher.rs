//! End to end with real processes: `tapmap up` (router + mapper child), observations streamed
//! through Zenoh, the mapper `kill -9`ed mid-stream and restarted by the launcher, then the CLI's
//! `map get --json`, `status --json`, `map import` and `map export`.

use std::{
    collections::BTreeSet,
    path::{Path, PathBuf},
    process::{Command, Stdio},
    time::Duration,
};

use nix::sys::signal::{kill, Signal};
use nix::unistd::Pid;
use tapmap_mapper_client::send_observation;
use tapmap_runtime::{testing, CancellationToken, RetryPolicy};
use tapmap_schemas::*;

const WAIT: Duration = Duration::from_secs(60);
const ROBOT: &str = "e2e";

fn tapmap() -> Command {
    Command::new(env!("CARGO_BIN_EXE_tapmap"))
}

use crate::common;
use common::Stopped as Launcher;

/// `tapmap up --profile PROFILE`; stopped (SIGTERM, then SIGKILL) even when the test fails.
fn start_launcher(profile: &Path) -> Launcher {
    let child = tapmap()
        .args(["up", "--profile"])
        .arg(profile)
        .env("RUST_LOG", "info")
        .stdin(Stdio::null())
        .spawn()
        .expect("cannot start tapmap up");
    Launcher(child)
}

fn write_profile(dir: &Path, endpoint: &str) -> PathBuf {
    let profile = dir.join("profile.toml");
    let db = dir.join("mapper.sqlite");
    std::fs::write(
        &profile,
        format!(
            "robot_id = \"{ROBOT}\"\n[router]\nlisten = [\"{endpoint}\"]\n\n[[services]]\nname = \"mapper\"\nrestart = \"on-failure\"\nargs = [\"--db\", \"{}\"]\n[services.backoff]\ninitial_ms = 100\nmax_ms = 1000\n",
            db.display()
        ),
    )
    .unwrap();
    profile
}

fn observation(n: u32) -> MaterialObservation {
    let label = Material::ALL[n as usize % 7];
    let mut probabilities = vec![0.01f32; Material::COUNT];
    probabilities[label.paper_index().unwrap()] = 0.93;
    MaterialObservation {
        stamp_ns: n as u64,
        context: TapContext {
            tap_id: TapId::new(format!("e2e-{n:04}")).unwrap(),
            tap_point: Point2::new(n as f64 * 0.5, 0.0),
            tap_yaw_rad: -1.5,
            map_from_base_link: Pose2D::new(n as f64 * 0.5, 0.4, -1.5),
            segment: None,
            ground_truth: Some(label),
        },
        classes: Material::ALL.to_vec(),
        probabilities,
        label,
        model_id: "e2e".into(),
    }
}

fn cli(endpoint: &str, args: &[&str]) -> std::process::Output {
    let output = tapmap()
        .args(args)
        .args(["--connect", endpoint, "--robot-id", ROBOT])
        .stdin(Stdio::null())
        .output()
        .expect("cannot run tapmap");
    assert!(
        output.status.success(),
        "tapmap {args:?} failed: {}",
        String::from_utf8_lossy(&output.stderr)
    );
    output
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_mapper_killed_mid_stream_loses_nothing_and_stores_nothing_twice() {
    let dir = tempfile::tempdir().unwrap();
    let endpoint = format!("tcp/127.0.0.1:{}", testing::free_loopback_port());
    let launcher = start_launcher(&write_profile(dir.path(), &endpoint));
    let session = common::connect(&endpoint, WAIT).await;
    let keys = Keys::new(ROBOT).unwrap();
    let first_pid = common::service_pid(&session, &keys, "mapper", None, WAIT).await;

    const TOTAL: u32 = 120;
    const KILL_AFTER: u32 = 40;
    let (acked_tx, mut acked_rx) = tokio::sync::mpsc::unbounded_channel();
    let sender = tokio::spawn({
        let (session, keys) = (session.clone(), keys.clone());
        async move {
            let shutdown = CancellationToken::new();
            let policy = RetryPolicy {
                attempt_timeout: Duration::from_secs(2),
                initial_backoff: Duration::from_millis(50),
                max_backoff: Duration::from_millis(500),
            };
            for n in 0..TOTAL {
                let ack = send_observation(&session, &keys, &observation(n), policy, &shutdown)
                    .await
                    .expect("delivery failed");
                let _ = acked_tx.send(ack);
            }
        }
    });
    let mut acked = 0;
    while acked < KILL_AFTER {
        tokio::time::timeout(WAIT, acked_rx.recv())
            .await
            .unwrap()
            .unwrap();
        acked += 1;
    }
    kill(Pid::from_raw(first_pid as i32), Signal::SIGKILL).unwrap();
    let second_pid = common::service_pid(&session, &keys, "mapper", Some(first_pid), WAIT).await;
    assert_ne!(first_pid, second_pid);
    tokio::time::timeout(WAIT, sender)
        .await
        .expect("sender stuck")
        .unwrap();

    let output = cli(&endpoint, &["map", "get", "--json"]);
    let map: serde_json::Value = serde_json::from_slice(&output.stdout).unwrap();
    let tap_ids: Vec<&str> = map["observations"]
        .as_array()
        .unwrap()
        .iter()
        .map(|o| o["tap_id"].as_str().unwrap())
        .collect();
    let unique: BTreeSet<&str> = tap_ids.iter().copied().collect();
    assert_eq!(
        tap_ids.len(),
        TOTAL as usize,
        "every observation exactly once"
    );
    assert_eq!(unique.len(), TOTAL as usize);
    let expected: BTreeSet<String> = (0..TOTAL).map(|n| format!("e2e-{n:04}")).collect();
    assert!(unique.iter().all(|id| expected.contains(*id)));
    assert_eq!(map["seq"], TOTAL as u64);

    // A client in another language: PyPI's eclipse-zenoh asks for JSON and gets the same map.
    let map_key = keys.material_map();
    let status_key = keys.status("mapper").unwrap();
    let output = Command::new("python3")
        .arg(common::repo().join("tests/python/zenoh_json.py"))
        .args([endpoint.as_str(), map_key.as_str(), status_key.as_str()])
        .output()
        .expect("python3 runs");
    assert!(
        output.status.success(),
        "eclipse-zenoh's client failed (install it: python3 -m pip install eclipse-zenoh==1.10.2): {}",
        String::from_utf8_lossy(&output.stderr)
    );
    let answers: serde_json::Value = serde_json::from_slice(&output.stdout).unwrap();
    let replies = answers[map_key.as_str()].as_array().unwrap();
    assert_eq!(replies.len(), 1, "{answers:#}");
    assert_eq!(replies[0]["encoding"], "application/json");
    assert_eq!(
        replies[0]["value"], map,
        "the JSON reply differs from `map get --json`"
    );
    let status = &answers[status_key.as_str()][0]["value"];
    assert_eq!(status["service"], "mapper", "{answers:#}");

    let status: serde_json::Value =
        serde_json::from_slice(&cli(&endpoint, &["status", "--json"]).stdout).unwrap();
    let services = status["services"].as_array().unwrap();
    assert_eq!(services.len(), 1);
    assert_eq!(services[0]["name"], "mapper");
    assert_eq!(services[0]["pid"], second_pid);
    assert_eq!(services[0]["counters"]["observations"], TOTAL as u64);

    // Import a real map, export everything, and read the export back.
    let shared =
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../../shared/maps/tb3_world_gmapping.yaml");
    cli(&endpoint, &["map", "import", shared.to_str().unwrap()]);
    let out = dir.path().join("export");
    cli(
        &endpoint,
        &["map", "export", "--out", out.to_str().unwrap()],
    );
    let original = tapmap_mapio::load_map(&shared).unwrap();
    let exported = tapmap_mapio::load_map(&out.join("occupancy.yaml")).unwrap();
    assert_eq!(exported.cell_bytes(), original.cell_bytes());
    for file in [
        "occupancy.pgm",
        "materials.yaml",
        "materials.png",
        "overlay.png",
        "material_map.json",
    ] {
        assert!(out.join(file).is_file(), "{file} missing");
    }
    let materials = std::fs::read_to_string(out.join("materials.yaml")).unwrap();
    assert!(materials.contains("classes:") && materials.contains("name: cardboard"));

    session.close().await.ok();
    let status = launcher.stop(WAIT);
    assert!(status.success(), "tapmap up exited with {status}");
}

#[test]
fn a_bad_profile_is_a_clear_error() {
    let dir = tempfile::tempdir().unwrap();
    let profile = dir.path().join("bad.toml");
    std::fs::write(&profile, "[[services]]\nname = \"warp-drive\"\n").unwrap();
    let output = tapmap()
        .args(["up", "--profile"])
        .arg(&profile)
        .output()
        .unwrap();
    assert!(!output.status.success());
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert!(
        stderr.contains("unknown service \"warp-drive\""),
        "{stderr}"
    );
}

#[test]
fn commands_without_a_router_fail_clearly() {
    let endpoint = format!("tcp/127.0.0.1:{}", testing::free_loopback_port());
    for args in [&["status"][..], &["map", "get"][..]] {
        let output = tapmap()
            .args(args)
            .args(["--connect", &endpoint])
            .stdin(Stdio::null())
            .output()
            .unwrap();
        assert!(
            !output.status.success(),
            "{args:?} succeeded with no router"
        );
        let stderr = String::from_utf8_lossy(&output.stderr);
        assert!(
            stderr.contains("is `tapmap up` running?"),
            "{args:?}: {stderr}"
        );
    }
}
