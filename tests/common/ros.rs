//! What the ROS 1 and ROS 2 robot tests check alike, once the robot profile runs against the
//! stand-in robot: the ROS map reaches the mapper, the executor taps, and the bridge counts
//! the goals the navigation reached.

use std::{path::Path, process::Command, time::Duration};

use tapmap_runtime::typed;
use tapmap_schemas::{Keys, MissionProgress, OccupancyGrid, ServiceStatus};

use super::wait_for;

/// The robot profiles' tap head on the sound card and solenoid, as they ship it.
const HARDWARE_TAP_HEAD: &str = "\"--backend\", \"alsa\", \"--solenoid\", \"gpio\", \
    \"--gpio-chip\", \"/dev/gpiochip0\", \"--gpio-line\", \"17\"";

/// Tapping sounds to replay in `dir` (one clip per class, as a tap head would record them), and
/// the robot profile's edit that makes its tap head replay them.
pub fn replayed_tap_head(dir: &Path) -> (&'static str, String) {
    let wavs = dir.join("wavs");
    let synth = Command::new(env!("CARGO_BIN_EXE_tapmap"))
        .args(["synth", "--per-class", "1", "--out"])
        .arg(&wavs)
        .output()
        .expect("tapmap synth runs");
    assert!(
        synth.status.success(),
        "{}",
        String::from_utf8_lossy(&synth.stderr)
    );
    (
        HARDWARE_TAP_HEAD,
        format!(
            "\"--backend\", \"replay\", \"--replay-dir\", {:?}",
            wavs.display().to_string()
        ),
    )
}

pub fn counter(status: &ServiceStatus, name: &str) -> u64 {
    status
        .counters
        .iter()
        .find(|c| c.name == name)
        .map_or(0, |c| c.value)
}

/// Waits until the mapper holds a `width` × `height` grid (the ROS map), then until two taps
/// are done; returns the progress and the bridge's status once `bridge_ready` holds for it.
pub async fn taps_from_the_ros_map(
    on_robot: &zenoh::Session,
    keys: &Keys,
    (width, height): (u32, u32),
    bridge_ready: impl Fn(&ServiceStatus) -> bool,
) -> (MissionProgress, ServiceStatus) {
    let grid = wait_for(
        "the ROS map at the mapper",
        Duration::from_secs(120),
        async || {
            typed::get::<OccupancyGrid>(on_robot, &keys.occupancy(), Duration::from_secs(2))
                .await
                .ok()
        },
    )
    .await;
    assert_eq!((grid.width, grid.height), (width, height));
    // The planner plans from it and the executor tours it through the robot's navigation.
    let progress = wait_for(
        "taps on the ROS robot",
        Duration::from_secs(240),
        async || {
            typed::get::<MissionProgress>(
                on_robot,
                &keys.mission_progress(),
                Duration::from_secs(2),
            )
            .await
            .ok()
            .filter(|p| p.taps_done >= 2)
        },
    )
    .await;
    let bridge = wait_for(
        "the ros-bridge's counts",
        Duration::from_secs(60),
        async || {
            typed::get::<ServiceStatus>(
                on_robot,
                &keys.status("ros-bridge").unwrap(),
                Duration::from_secs(5),
            )
            .await
            .ok()
            .filter(&bridge_ready)
        },
    )
    .await;
    assert!(
        counter(&bridge, "goals_succeeded") >= 2,
        "the navigation reached too few goals: {bridge:?}"
    );
    assert!(counter(&bridge, "maps") >= 1, "{bridge:?}");
    eprintln!(
        "{} taps done, {} goals sent ({} re-sent), {} reached",
        progress.taps_done,
        counter(&bridge, "goals_sent"),
        counter(&bridge, "goals_resent"),
        counter(&bridge, "goals_succeeded"),
    );
    (progress, bridge)
}
