//! The whole mission through real processes: `tapmap mission` starts the router, the sim, the
//! mapper, the planner, the tap pipeline and the executor as child processes, explores a small
//! world until no frontier is left, and writes its run folder. The report is checked against
//! the world's ground truth; a second mission has its executor, its classifier and then the
//! sim (the robot) `kill -9`ed half-way and must still finish with every tap stored exactly
//! once and the sim's counters exact.

use std::{
    collections::BTreeSet,
    path::{Path, PathBuf},
    process::Command,
    time::{Duration, Instant},
};

use nix::sys::signal::{kill, Signal};
use nix::unistd::Pid;
use tapmap_runtime::{testing, typed};
use tapmap_schemas::{Keys, MissionProgress, ServiceStatus, SimState};

const ROBOT: &str = "robot1";
const MISSION_TIMEOUT: Duration = Duration::from_secs(600);

fn tapmap() -> Command {
    Command::new(env!("CARGO_BIN_EXE_tapmap"))
}

fn world(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../worlds")
        .join(format!("{name}.yaml"))
}

use crate::common;
use common::Stopped as MissionProcess;

fn start_mission(out: &Path, endpoint: &str, extra: &[&str]) -> MissionProcess {
    let log = std::fs::File::create(out.with_extension("log")).unwrap();
    let mut command = tapmap();
    command
        .args(["mission", "--listen", endpoint, "--world"])
        .arg(world("small"))
        .arg("--out")
        .arg(out)
        .args(["--timeout-s", "600"])
        .args(extra)
        .stdout(log.try_clone().unwrap())
        .stderr(log);
    MissionProcess(command.spawn().expect("cannot start tapmap mission"))
}

fn read_json(path: &Path) -> serde_json::Value {
    let text = std::fs::read_to_string(path)
        .unwrap_or_else(|err| panic!("cannot read {}: {err}", path.display()));
    serde_json::from_str(&text).unwrap()
}

fn strings(value: &serde_json::Value) -> BTreeSet<String> {
    value
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_str().unwrap().to_string())
        .collect()
}

/// Checks what every finished run folder must hold; returns the report.
fn check_run_folder(out: &Path) -> serde_json::Value {
    let report = read_json(&out.join("report.json"));
    assert_eq!(report["exploration_complete"], true, "{report:#}");
    for file in [
        "report.md",
        "map/occupancy.yaml",
        "map/occupancy.pgm",
        "map/materials.yaml",
        "map/materials.png",
        "map/overlay.png",
        "map/material_map.json",
        "taps/taps.csv",
    ] {
        assert!(out.join(file).exists(), "{file} missing");
    }
    // Every tap once: in the CSV, as a clip, and fired once by the solenoid.
    let csv = std::fs::read_to_string(out.join("taps/taps.csv")).unwrap();
    let ids: Vec<String> = csv
        .lines()
        .skip(1)
        .map(|line| line.split(',').nth(1).unwrap().to_string())
        .collect();
    let unique: BTreeSet<&String> = ids.iter().collect();
    assert_eq!(unique.len(), ids.len(), "a tap id twice in taps.csv");
    let taps_total = report["taps_total"].as_u64().unwrap();
    assert_eq!(ids.len() as u64, taps_total);
    assert!(taps_total >= 8, "only {taps_total} taps");
    assert_eq!(
        report["taps_fired"].as_u64().unwrap(),
        taps_total,
        "taps fired by the solenoid and taps stored differ: one was lost or done twice"
    );
    for id in &ids {
        assert!(
            out.join("taps").join(format!("{id}.wav")).exists(),
            "no clip for {id}"
        );
    }
    // Every tap the executor asked for is stored.
    let journal = std::fs::read_to_string(out.join("executor.json.journal")).unwrap();
    for line in journal.lines() {
        if let Some(id) = line.strip_prefix("requested ") {
            assert!(
                unique.contains(&id.to_string()),
                "tap {id} was asked for but not stored"
            );
        }
    }
    report
}

#[test]
fn a_small_world_is_mapped_end_to_end_and_matches_its_ground_truth() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("run");
    let endpoint = format!("tcp/127.0.0.1:{}", testing::free_loopback_port());
    let mut mission = start_mission(&out, &endpoint, &["--gamma", "1.0"]);
    let ok = mission.wait_success(MISSION_TIMEOUT);
    let log = std::fs::read_to_string(out.with_extension("log")).unwrap_or_default();
    assert!(ok, "the mission failed:\n{log}");
    let report = check_run_folder(&out);
    // The world's truth: hardboard walls, a metal cabinet, a wooden door, all reachable.
    assert_eq!(
        strings(&report["materials_present"]),
        ["metal", "wall", "wood"].map(String::from).into()
    );
    let reachable = strings(&report["materials_reachable"]);
    let found = strings(&report["materials_found"]);
    assert!(
        found.is_superset(&reachable),
        "found {found:?} of {reachable:?}"
    );
    let accuracy = report["accuracy"].as_f64().unwrap();
    assert!(accuracy >= 0.8, "accuracy {accuracy}\n{report:#}");
    assert!(report["sim_time_s"].as_f64().unwrap() > 0.0);
    assert!(report["distance_m"].as_f64().unwrap() > 1.0);
    let per_material = &report["per_material"];
    let correct: u64 = per_material
        .as_object()
        .unwrap()
        .values()
        .map(|s| s["correct"].as_u64().unwrap())
        .sum();
    assert_eq!(correct, report["taps_correct"].as_u64().unwrap());
    // Against the known map: the same planner on the world's true map.
    assert_eq!(report["exploration_complete"], true);
    assert!(
        report["ending"].as_str().unwrap().starts_with("complete"),
        "{report:#}"
    );
    assert_eq!(report["frontiers_left"].as_array().unwrap().len(), 0);
    assert_eq!(report["coverage"].as_f64().unwrap(), 1.0, "{report:#}");
    assert!(report["oracle_taps"].as_u64().unwrap() >= 8, "{report:#}");
    let oracle_time_s = report["oracle_time_s"].as_f64().unwrap();
    let oracle_distance_m = report["oracle_distance_m"].as_f64().unwrap();
    assert!(oracle_distance_m > 3.0, "{report:#}");
    assert!(
        oracle_time_s > oracle_distance_m / 0.5,
        "tour time plus tap time: {report:#}"
    );
    let ratio = report["time_ratio"].as_f64().unwrap();
    let sim_time_s = report["sim_time_s"].as_f64().unwrap();
    assert!((ratio - sim_time_s / oracle_time_s).abs() < 1e-9);
    assert!(
        ratio > 1.0,
        "a mission cannot beat the known map: {report:#}"
    );
}

/// The same world, γ, seed and noise give the same taps and the same report, even when three
/// missions share the machine at once (the sim clock and the executor's decisions must not
/// depend on message timing).
#[test]
fn the_same_seed_gives_the_same_mission_run_after_run() {
    let dir = tempfile::tempdir().unwrap();
    let mut runs = Vec::new();
    for k in 0..3 {
        let out = dir.path().join(format!("run{k}"));
        let endpoint = format!("tcp/127.0.0.1:{}", testing::free_loopback_port());
        let mission = start_mission(
            &out,
            &endpoint,
            &["--gamma", "0.7", "--seed", "3", "--no-dashboard"],
        );
        runs.push((out, mission));
    }
    let mut results = Vec::new();
    for (out, mut mission) in runs {
        let ok = mission.wait_success(MISSION_TIMEOUT);
        let log = std::fs::read_to_string(out.with_extension("log")).unwrap_or_default();
        assert!(ok, "the mission failed:\n{log}");
        let taps = std::fs::read_to_string(out.join("taps/taps.csv")).unwrap();
        let mut report = read_json(&out.join("report.json"));
        let object = report.as_object_mut().unwrap();
        assert!(object.remove("wall_time_s").is_some());
        results.push((taps, report));
    }
    assert!(results[0].0.lines().count() > 5, "{}", results[0].0);
    for (k, (taps, report)) in results.iter().enumerate().skip(1) {
        assert_eq!(
            taps, &results[0].0,
            "taps.csv of run {k} differs from run 0"
        );
        assert_eq!(
            report, &results[0].1,
            "report of run {k} differs from run 0"
        );
    }
}

async fn progress(session: &zenoh::Session, keys: &Keys) -> Option<MissionProgress> {
    typed::get(session, &keys.mission_progress(), Duration::from_secs(2))
        .await
        .ok()
}

async fn pid_of(session: &zenoh::Session, keys: &Keys, service: &str) -> Option<u32> {
    typed::get::<ServiceStatus>(
        session,
        &keys.status(service).unwrap(),
        Duration::from_secs(2),
    )
    .await
    .ok()
    .map(|status| status.pid)
}

/// Waits for the mission to end; asserts it succeeded (`what` says what it went through) and
/// returns its checked report.
async fn finish(mission: MissionProcess, out: &Path, what: &str) -> serde_json::Value {
    let ok = tokio::task::spawn_blocking(move || {
        let mut mission = mission;
        let ok = mission.wait_success(MISSION_TIMEOUT);
        drop(mission);
        ok
    })
    .await
    .unwrap();
    let log = std::fs::read_to_string(out.with_extension("log")).unwrap_or_default();
    assert!(ok, "the mission failed {what}:\n{log}");
    check_run_folder(out)
}

/// Waits until `service` reports a pid other than `old` (the launcher restarted it).
async fn wait_restarted(session: &zenoh::Session, keys: &Keys, service: &str, old: u32) {
    let deadline = Instant::now() + MISSION_TIMEOUT;
    while pid_of(session, keys, service)
        .await
        .is_none_or(|pid| pid == old)
    {
        assert!(Instant::now() < deadline, "{service} was not restarted");
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
}

/// Waits until the mission has stored at least `taps` taps; returns the count.
async fn wait_for_taps(session: &zenoh::Session, keys: &Keys, taps: u32) -> u32 {
    let deadline = Instant::now() + MISSION_TIMEOUT;
    loop {
        if let Some(progress) = progress(session, keys).await {
            assert!(
                !progress.phase.is_final(),
                "the mission ended before {taps} taps: {progress:?}"
            );
            if progress.taps_done >= taps {
                return progress.taps_done;
            }
        }
        assert!(Instant::now() < deadline, "never reached {taps} taps");
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_mission_survives_kill_9_of_its_executor_its_classifier_and_its_sim() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("run");
    let endpoint = format!("tcp/127.0.0.1:{}", testing::free_loopback_port());
    // Paced at 20x real time, with taps every half metre: long enough to kill things mid-way.
    let mission = start_mission(
        &out,
        &endpoint,
        &["--gamma", "0.5", "--real-time-factor", "20"],
    );
    let keys = Keys::new(ROBOT).unwrap();
    let session = {
        let deadline = Instant::now() + Duration::from_secs(120);
        loop {
            match testing::loopback_client(&endpoint).await {
                Ok(session) => break session,
                Err(err) => {
                    assert!(Instant::now() < deadline, "no router at {endpoint}: {err}");
                    tokio::time::sleep(Duration::from_millis(100)).await;
                }
            }
        }
    };

    let done = wait_for_taps(&session, &keys, 3).await;
    let executor = pid_of(&session, &keys, "executor")
        .await
        .expect("executor pid");
    kill(Pid::from_raw(executor as i32), Signal::SIGKILL).unwrap();
    // The launcher restarts it; it resumes from the mapper and its state file.
    wait_restarted(&session, &keys, "executor", executor).await;
    let done = wait_for_taps(&session, &keys, done + 3).await;
    let classifier = pid_of(&session, &keys, "classifier")
        .await
        .expect("classifier pid");
    kill(Pid::from_raw(classifier as i32), Signal::SIGKILL).unwrap();
    let done = wait_for_taps(&session, &keys, done + 3).await;
    // The sim is the robot: killed, it comes back where it was, with its map, clock, odometry
    // and solenoid count (the report's counters below would be wrong otherwise).
    let sim = pid_of(&session, &keys, "sim").await.expect("sim pid");
    let before: SimState = typed::get(&session, &keys.sim_state(), Duration::from_secs(5))
        .await
        .expect("sim state");
    kill(Pid::from_raw(sim as i32), Signal::SIGKILL).unwrap();
    wait_restarted(&session, &keys, "sim", sim).await;
    let deadline = Instant::now() + MISSION_TIMEOUT;
    let after: SimState = loop {
        match typed::get::<SimState>(&session, &keys.sim_state(), Duration::from_secs(5)).await {
            Ok(state) => break state,
            Err(err) => assert!(Instant::now() < deadline, "no sim state: {err}"),
        }
        tokio::time::sleep(Duration::from_millis(50)).await;
    };
    // Every tap is on disk before it is answered; a drive loses at most its last leg (half a
    // metre and a turn: a few simulated seconds).
    assert!(
        after.taps >= before.taps && after.sim_time_ns + 10_000_000_000 >= before.sim_time_ns,
        "the sim came back with less than it had: {before:?} -> {after:?}"
    );
    wait_for_taps(&session, &keys, done + 3).await;
    session.close().await.ok();
    let report = finish(mission, &out, "after its kills").await;
    let executor_log = std::fs::read_to_string(out.join("logs/executor.log")).unwrap();
    assert!(
        executor_log.matches("under way").count() >= 2,
        "the executor log shows no restart:\n{executor_log}"
    );
    assert!(report["accuracy"].as_f64().unwrap() >= 0.7, "{report:#}");
    let sim_log = std::fs::read_to_string(out.join("logs/sim.log")).unwrap();
    assert!(
        sim_log.contains("resumed the robot from"),
        "the sim log shows no resume:\n{sim_log}"
    );
    assert!(report["sim_time_s"].as_f64().unwrap() * 1e9 >= before.sim_time_ns as f64);
}

/// How many `kill -9`s the chaos test makes; `TAPMAP_CHAOS_KILLS` asks for more by hand.
fn chaos_kills() -> usize {
    std::env::var("TAPMAP_CHAOS_KILLS")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(20)
}

/// A base station's replica of the map, as `tapmap up --profile deploy/base-station.toml` runs
/// it, here a client of the mission's router; killed when dropped.
fn start_replica(db: &Path, endpoint: &str, log: &Path) -> MissionProcess {
    let log = std::fs::OpenOptions::new()
        .create(true)
        .append(true)
        .open(log)
        .unwrap();
    let mut command = tapmap();
    command
        .args(["service", "mapper", "--replica-site", REPLICA_SITE, "--db"])
        .arg(db)
        .args([
            "--resync-ms",
            "500",
            "--robot-id",
            ROBOT,
            "--connect",
            endpoint,
        ])
        .stdout(log.try_clone().unwrap())
        .stderr(log);
    MissionProcess(command.spawn().expect("cannot start the replica"))
}

const REPLICA_SITE: &str = "base";

/// A seeded schedule `kill -9`s services of every kind while the mission runs (the sim, the
/// tap pipeline, the mapper, the planner, the executor, the operator-facing services and a base
/// station's replica of the map), each after a random wait, the next only once the last one is
/// back. The mission must finish with every tap the solenoid fired stored once and the sim's
/// counters exact, and the replica must hold the robot's map, tap for tap.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_mission_survives_a_seeded_schedule_of_kill_9s_of_every_service() {
    use rand::{Rng, SeedableRng};
    const REPLICA: &str = "replica-base";
    const VICTIMS: [&str; 10] = [
        REPLICA,
        "sim",
        "audio-capture",
        "denoiser",
        "classifier",
        "mapper",
        "planner",
        "executor",
        "dashboard",
        "foxglove",
    ];
    let kills_wanted = chaos_kills();
    let seed = std::env::var("TAPMAP_CHAOS_SEED")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(20u64);
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("run");
    let endpoint = format!("tcp/127.0.0.1:{}", testing::free_loopback_port());
    // Paced at 2x real time with taps every half metre (slower for more kills), so that the
    // kills land mid-mission (mid-drive, mid-tap, mid-plan) and all of them before it ends: at
    // 4x the small world's mission (about 150 s simulated) could end while a service killed late
    // waited for its restart, and the launcher restarts nothing once the mission is over.
    let real_time_factor = (40.0 / kills_wanted as f64).clamp(0.25, 4.0).to_string();
    let mission = start_mission(
        &out,
        &endpoint,
        &[
            "--gamma",
            "0.5",
            "--real-time-factor",
            &real_time_factor,
            "--dashboard",
            "127.0.0.1:0",
            "--foxglove",
            "127.0.0.1:0",
        ],
    );
    let keys = Keys::new(ROBOT).unwrap();
    let session = common::connect(&endpoint, Duration::from_secs(120)).await;
    let replica_db = dir.path().join("replica.sqlite");
    let replica_log = dir.path().join("replica.log");
    let mut replica = start_replica(&replica_db, &endpoint, &replica_log);
    wait_for_taps(&session, &keys, 1).await;
    let mut killed: Vec<&str> = Vec::new();
    while killed.len() < kills_wanted {
        let wait_ms = rng.gen_range(200..1200);
        tokio::time::sleep(Duration::from_millis(wait_ms)).await;
        // Every kind at least once, in a seeded order, then any.
        let victim = if killed.len() < VICTIMS.len() {
            let left: Vec<&str> = VICTIMS
                .iter()
                .copied()
                .filter(|v| !killed.contains(v))
                .collect();
            left[rng.gen_range(0..left.len())]
        } else {
            VICTIMS[rng.gen_range(0..VICTIMS.len())]
        };
        if let Some(progress) = progress(&session, &keys).await {
            assert!(
                !progress.phase.is_final(),
                "the mission ended after {} of {kills_wanted} kills ({killed:?}): make it longer",
                killed.len()
            );
        }
        let Some(pid) = pid_of(&session, &keys, victim).await else {
            // Between a kill and its restart a service has no status: try another.
            continue;
        };
        kill(Pid::from_raw(pid as i32), Signal::SIGKILL).unwrap();
        killed.push(victim);
        if victim == REPLICA {
            // Not the launcher's child: the base station's own launcher would restart it.
            drop(replica);
            replica = start_replica(&replica_db, &endpoint, &replica_log);
        }
        wait_restarted(&session, &keys, victim, pid).await;
    }
    session.close().await.ok();
    // Every tap once, fired once, stored once, and the sim's counters through its restarts.
    let report = finish(mission, &out, &format!("after kills {killed:?}")).await;
    eprintln!(
        "chaos: {} kills ({killed:?}), {} taps, sim time {:.0} s",
        killed.len(),
        report["taps_total"],
        report["sim_time_s"].as_f64().unwrap()
    );
    for kind in VICTIMS {
        assert!(killed.contains(&kind), "{kind} was never killed");
    }
    // The mission's router is gone with it. The robot's mapper comes back on the same endpoint
    // with the robot's database (a robot restarted after the mission); the replica, which lost
    // its router too, must reconnect on its own and then equal the robot's map tap for tap.
    let mut robot_mapper = tapmap();
    robot_mapper
        .args(["service", "mapper", "--db"])
        .arg(out.join("mapper.sqlite"))
        .args([
            "--robot-id",
            ROBOT,
            "--mode",
            "router",
            "--listen",
            &endpoint,
        ])
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::null());
    let _robot_mapper = MissionProcess(robot_mapper.spawn().expect("cannot start the mapper"));
    let session = common::connect(&endpoint, Duration::from_secs(120)).await;
    let tap_ids = |map: &tapmap_schemas::MaterialMap| -> Vec<String> {
        map.observations
            .iter()
            .map(|s| format!("{}@{}", s.observation.tap_id(), s.seq))
            .collect()
    };
    let replica_key = keys.replica_material_map(REPLICA_SITE).unwrap();
    let deadline = Instant::now() + Duration::from_secs(120);
    loop {
        let robot = tapmap_mapper_client::fetch_map(&session, &keys, Duration::from_secs(5)).await;
        let copy =
            tapmap_mapper_client::fetch_map_at(&session, &replica_key, Duration::from_secs(5))
                .await;
        if let (Ok(robot), Ok(copy)) = (&robot, &copy) {
            if tap_ids(robot) == tap_ids(copy) {
                assert_eq!(
                    robot.observations.len() as u64,
                    report["taps_total"].as_u64().unwrap()
                );
                break;
            }
        }
        assert!(
            Instant::now() < deadline,
            "the replica never equalled the robot's map: robot {:?}, replica {:?}\n{}",
            robot.map(|m| m.observations.len()),
            copy.map(|m| m.observations.len()),
            std::fs::read_to_string(&replica_log).unwrap_or_default()
        );
        tokio::time::sleep(Duration::from_millis(200)).await;
    }
    session.close().await.ok();
    drop(replica);
}
