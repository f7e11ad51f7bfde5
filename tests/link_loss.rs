//! Robot and base station as separate `tapmap up` processes (each its own router), from the
//! shipped profiles and Zenoh files: the base station's router is stopped mid-mission, the
//! mission goes on, and once the base station is back its replica of the map equals the robot's
//! within seconds (and its operator page shows it).

use crate::common;

use std::time::{Duration, Instant};

use common::{copy_zenoh_files, login, profile, repo, up, wait_for};
use tapmap_mapper_client::fetch_map_at;
use tapmap_runtime::{testing::free_loopback_port, typed};
use tapmap_schemas::{Keys, MaterialMap, MissionProgress};

async fn taps_done(session: &zenoh::Session, keys: &Keys) -> Option<u32> {
    typed::get::<MissionProgress>(session, &keys.mission_progress(), Duration::from_secs(2))
        .await
        .ok()
        .map(|p| p.taps_done)
}

fn tap_ids(map: &MaterialMap) -> Vec<String> {
    map.observations
        .iter()
        .map(|s| format!("{}@{}", s.observation.tap_id(), s.seq))
        .collect()
}

fn dashboard_markers(port: u16) -> Option<usize> {
    let mut response = ureq::get(&format!("http://127.0.0.1:{port}/api/snapshot"))
        .call()
        .ok()?;
    let snapshot: serde_json::Value = response.body_mut().read_json().ok()?;
    Some(snapshot["markers"].as_array()?.len())
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_mission_survives_the_base_station_and_its_replica_catches_up() {
    let dir = tempfile::tempdir().unwrap();
    let dir = dir.path();
    copy_zenoh_files(dir);
    // The hallway as shipped, at 10× real time: a mission of minutes, of which the test sees
    // the first taps.
    let world = repo().join("worlds/hallway.yaml");
    let robot_profile = profile(
        dir,
        "robot.toml",
        &[
            (
                "\"worlds/hallway.yaml\"",
                format!("{:?}", world.display().to_string()),
            ),
            (
                "\"--real-time-factor\", \"1\"",
                "\"--real-time-factor\", \"10\"".into(),
            ),
        ],
    );
    let page_port = free_loopback_port();
    let base_profile = profile(
        dir,
        "base-station.toml",
        &[("127.0.0.1:8090", format!("127.0.0.1:{page_port}"))],
    );
    let robot_endpoint = format!("tcp/127.0.0.1:{}", free_loopback_port());
    let base_endpoint = format!("tcp/127.0.0.1:{}", free_loopback_port());
    let base_flags = vec![
        "--listen".to_string(),
        base_endpoint.clone(),
        "--connect".to_string(),
        robot_endpoint.clone(),
    ];
    let keys = Keys::new("robot1").unwrap();
    let replica_key = keys.replica_material_map("base").unwrap();

    let _robot = up(
        dir,
        &robot_profile,
        &["--listen".to_string(), robot_endpoint.clone()],
        "robot.log",
    );
    let on_robot = login(dir, "robot-services.json5", &robot_endpoint).await;
    wait_for("the first taps", Duration::from_secs(180), async || {
        taps_done(&on_robot, &keys).await.filter(|n| *n >= 2)
    })
    .await;

    let mut base = Some(up(dir, &base_profile, &base_flags, "base-1.log"));
    let on_base = login(dir, "base-station-services.json5", &base_endpoint).await;
    wait_for(
        "the replica to follow",
        Duration::from_secs(60),
        async || {
            let replica = fetch_map_at(&on_base, &replica_key, Duration::from_secs(2))
                .await
                .ok()?;
            (replica.seq >= 2).then_some(())
        },
    )
    .await;
    wait_for(
        "the page to show markers",
        Duration::from_secs(60),
        async || dashboard_markers(page_port).filter(|n| *n >= 2),
    )
    .await;
    drop(on_base);

    // The base station goes away (its router, replica and page with it).
    drop(base.take());
    let before = taps_done(&on_robot, &keys)
        .await
        .expect("the robot answers");
    wait_for(
        "the mission to go on without the base station",
        Duration::from_secs(120),
        async || {
            taps_done(&on_robot, &keys)
                .await
                .filter(|n| *n >= before + 3)
        },
    )
    .await;

    // It comes back, with the database it had; it must catch up with what it missed.
    let _base = up(dir, &base_profile, &base_flags, "base-2.log");
    let back = Instant::now();
    let on_base = login(dir, "base-station-services.json5", &base_endpoint).await;
    let robot_map_key = keys.material_map();
    let (replica, robot) = wait_for(
        "the replica to equal the robot's map",
        Duration::from_secs(60),
        async || {
            let replica = fetch_map_at(&on_base, &replica_key, Duration::from_secs(2))
                .await
                .ok()?;
            let robot = fetch_map_at(&on_robot, &robot_map_key, Duration::from_secs(2))
                .await
                .ok()?;
            (tap_ids(&replica) == tap_ids(&robot)).then_some((replica, robot))
        },
    )
    .await;
    let caught_up = back.elapsed();
    eprintln!(
        "replica equal to the robot's map (seq {}, {} taps) {:.1} s after the base station \
         was restarted",
        robot.seq,
        robot.observations.len(),
        caught_up.as_secs_f64()
    );
    assert!(
        replica.seq > before as u64,
        "the replica holds taps made while it was away"
    );
    assert!(
        caught_up < Duration::from_secs(30),
        "catching up took {caught_up:?}"
    );
    // The page shows the replica's map.
    wait_for(
        "the page to catch up",
        Duration::from_secs(30),
        async || dashboard_markers(page_port).filter(|n| *n >= replica.observations.len()),
    )
    .await;
}
