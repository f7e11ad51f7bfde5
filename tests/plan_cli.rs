//! `tapmap plan` on a real map: the JSON fields scripts rely on, and the picture.

use std::process::Command;

use crate::common;

#[test]
fn plan_prints_the_documented_json_and_draws_a_png() {
    let map = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../../shared/maps/tb3_world_gmapping.yaml");
    let dir = tempfile::tempdir().unwrap();
    let png = dir.path().join("plan.png");
    let output = Command::new(env!("CARGO_BIN_EXE_tapmap"))
        .args([
            "plan",
            "--gamma",
            "1.0",
            "--json",
            "--robot",
            "-2.0,-0.5",
            "--map",
        ])
        .arg(&map)
        .arg("--png")
        .arg(&png)
        .output()
        .unwrap();
    let plan = common::json_output(&output);
    let taps = plan["taps"].as_array().unwrap();
    assert!(taps.len() > 20, "{} taps", taps.len());
    for tap in taps {
        assert!(tap["x"].is_f64() && tap["y"].is_f64() && tap["yaw"].is_f64());
    }
    assert!(plan["tour_length_m"].as_f64().unwrap() > 5.0);
    assert!(plan["frontiers"].is_array());
    assert!(
        plan.get("goal").is_some(),
        "goal is present (null when exploration is complete)"
    );
    // The turtlebot world is closed: no frontier, so exploration is complete.
    assert!(plan["goal"].is_null());
    assert_eq!(plan["exploration_complete"], true);
    for stage in [
        "classify",
        "boundary",
        "corners",
        "segments",
        "taps",
        "distances",
        "tour",
        "frontiers",
    ] {
        assert!(plan["timings_ms"][stage].is_f64(), "timing of {stage}");
    }
    assert!(plan["tap_points_ms"].as_f64().is_some_and(|ms| ms > 0.0));
    let picture = std::fs::read(&png).unwrap();
    assert_eq!(&picture[1..4], b"PNG");
}

#[test]
fn plan_refuses_bad_arguments_clearly() {
    let output = Command::new(env!("CARGO_BIN_EXE_tapmap"))
        .args(["plan", "--map", "/nonexistent/map.yaml"])
        .output()
        .unwrap();
    assert!(!output.status.success());
    assert!(String::from_utf8_lossy(&output.stderr).contains("/nonexistent/map.yaml"));
    let output = Command::new(env!("CARGO_BIN_EXE_tapmap"))
        .args(["plan", "--map", "x.yaml", "--robot", "1,two"])
        .output()
        .unwrap();
    assert!(!output.status.success());
}
