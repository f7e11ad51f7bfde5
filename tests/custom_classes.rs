//! A model of classes other than the paper's eight, end to end: a labelled set collected with
//! the simulated tap head under names of its own (steel, hardboard, timber and the empty tap),
//! a model fine-tuned on it, a mission classified by that model, and then its names everywhere
//! a user looks: the report, the exported material layer and map JSON, `tapmap map get --json`
//! from a mapper serving the mission's database, and the operator page in a real browser.

use std::{
    collections::BTreeSet,
    process::{Command, Stdio},
    time::Duration,
};

use serde_json::Value;
use tapmap_runtime::testing::free_loopback_port;

use crate::common::{self, Stopped};
use crate::dashboard_browser::{wait_until, Browser};
use crate::train_cli::{ok, s, tapmap};

const ROBOT: &str = "custom1";
const CUSTOM: [&str; 3] = ["steel", "hardboard", "timber"];

/// The labels of a map JSON's observations.
fn labels(map: &Value) -> BTreeSet<String> {
    map["observations"]
        .as_array()
        .unwrap()
        .iter()
        .map(|o| o["label"].as_str().unwrap().to_string())
        .collect()
}

fn allowed() -> BTreeSet<String> {
    CUSTOM
        .iter()
        .chain(&["empty"])
        .map(|s| s.to_string())
        .collect()
}

#[test]
fn a_mission_with_a_model_of_its_own_classes_shows_their_names_everywhere() {
    let dir = tempfile::tempdir().unwrap();
    let set = dir.path().join("set");
    for (label, played) in [
        ("steel", "metal"),
        ("hardboard", "wall"),
        ("timber", "wood"),
        ("empty", "empty"),
    ] {
        for (split, seed, count) in [("train", "1", "10"), ("test", "2", "3")] {
            let folder = set.join(split);
            let mut args = vec![
                "collect",
                "--label",
                label,
                "--count",
                count,
                "--out",
                s(&folder),
                "--interval-s",
                "0",
                "--seed",
                seed,
                "--keep-flagged",
            ];
            if label != played {
                args.extend(["--sim-material", played]);
            }
            ok(&args);
        }
    }
    let model = dir.path().join("custom.onnx");
    ok(&[
        "train",
        "--data",
        s(&set),
        "--out",
        s(&model),
        "--epochs",
        "8",
        "--augment",
        "2",
    ]);

    // The mission, classified by the custom model.
    let out = dir.path().join("run");
    let endpoint = format!("tcp/127.0.0.1:{}", free_loopback_port());
    let log = std::fs::File::create(dir.path().join("mission.log")).unwrap();
    let mut mission = Stopped(
        Command::new(env!("CARGO_BIN_EXE_tapmap"))
            .args([
                "mission",
                "--gamma",
                "1.0",
                "--no-dashboard",
                "--no-foxglove",
            ])
            .args(["--listen", &endpoint, "--robot-id", ROBOT])
            .arg("--world")
            .arg(common::repo().join("worlds/small.yaml"))
            .arg("--model")
            .arg(&model)
            .arg("--out")
            .arg(&out)
            .stdin(Stdio::null())
            .stdout(log.try_clone().unwrap())
            .stderr(log)
            .spawn()
            .expect("tapmap mission starts"),
    );
    let finished = mission.wait_success(Duration::from_secs(600));
    let log = std::fs::read_to_string(dir.path().join("mission.log")).unwrap_or_default();
    assert!(finished, "the mission failed:\n{log}");

    // The report counts the model's own labels.
    let report: Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("report.json")).unwrap()).unwrap();
    let heard: BTreeSet<String> = report["labels"]
        .as_object()
        .unwrap()
        .keys()
        .cloned()
        .collect();
    assert!(
        !heard.is_empty() && heard.is_subset(&allowed()),
        "{report:#}"
    );
    assert!(
        heard.iter().any(|l| CUSTOM.contains(&l.as_str())),
        "no tap got a custom label: {report:#}"
    );
    let markdown = std::fs::read_to_string(out.join("report.md")).unwrap();
    assert!(markdown.contains("Labels heard: "), "{markdown}");

    // The exports: the map JSON and the material layer's class table and colours.
    let exported: Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("map/material_map.json")).unwrap())
            .unwrap();
    assert!(labels(&exported).is_subset(&allowed()));
    let layer = std::fs::read_to_string(out.join("map/materials.yaml")).unwrap();
    for name in CUSTOM {
        assert!(
            layer.contains(&format!("name: {name}, color: [")),
            "{name} not in the layer's classes:\n{layer}"
        );
    }

    // `map get --json` from a mapper that serves the mission's database, and the operator page
    // that shows it.
    let page_port = free_loopback_port();
    let profile = dir.path().join("serve.toml");
    std::fs::write(
        &profile,
        format!(
            "robot_id = \"{ROBOT}\"\n[router]\nlisten = [\"{endpoint}\"]\n\n\
             [[services]]\nname = \"mapper\"\nargs = [\"--db\", \"{}\"]\n\n\
             [[services]]\nname = \"dashboard\"\nargs = [\"--http-listen\", \"127.0.0.1:{page_port}\"]\n",
            out.join("mapper.sqlite").display()
        ),
    )
    .unwrap();
    let _served = Stopped(
        Command::new(env!("CARGO_BIN_EXE_tapmap"))
            .args(["up", "--profile", s(&profile)])
            .stdin(Stdio::null())
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()
            .expect("tapmap up starts"),
    );
    let taps = report["taps_total"].as_u64().unwrap();
    let map = wait_until(
        "the mapper to serve the map",
        Duration::from_secs(120),
        || {
            let output = tapmap(&[
                "map",
                "get",
                "--json",
                "--connect",
                &endpoint,
                "--robot-id",
                ROBOT,
            ]);
            let map: Value = serde_json::from_slice(&output.stdout).ok()?;
            (map["observations"].as_array()?.len() as u64 == taps).then_some(map)
        },
    );
    assert_eq!(labels(&map), labels(&exported));
    let observation = &map["observations"][0];
    let classes: BTreeSet<String> = observation["probabilities"]
        .as_object()
        .unwrap()
        .keys()
        .cloned()
        .collect();
    assert_eq!(classes, allowed(), "each tap has the model's four classes");
    let listed: Vec<&str> = map["classes"]
        .as_array()
        .unwrap()
        .iter()
        .map(|c| c["name"].as_str().unwrap())
        .collect();
    for name in CUSTOM {
        assert!(listed.contains(&name), "{name} not in {listed:?}");
    }

    let page = format!("http://127.0.0.1:{page_port}/");
    wait_until("the page to be served", Duration::from_secs(60), || {
        ureq::get(&format!("{page}healthz")).call().ok()
    });
    let browser = Browser::start();
    browser.open(&page);
    wait_until(
        "the page to hold every tap",
        Duration::from_secs(60),
        || {
            let count = browser.eval("return window.tapmap ? window.tapmap.markerCount() : -1");
            (count.as_u64()? == taps).then_some(())
        },
    );
    let legend = browser
        .eval("return [...document.querySelectorAll('#legend li')].map(li => li.textContent)");
    let legend: Vec<&str> = legend
        .as_array()
        .unwrap()
        .iter()
        .filter_map(Value::as_str)
        .collect();
    for name in CUSTOM {
        assert!(
            legend.contains(&name),
            "{name} not in the page's legend {legend:?}"
        );
    }
    assert!(
        legend.contains(&"metal"),
        "the paper's eight stay in the legend"
    );
    let on_page = browser
        .eval("return [...window.tapmap.page.markers.values()].map(m => [m.label, m.color])");
    for pair in on_page.as_array().unwrap() {
        let label = pair[0].as_str().unwrap();
        assert!(allowed().contains(label), "{label} on the page");
        assert!(pair[1].as_str().unwrap().starts_with('#'));
    }
    browser.screenshot("dashboard-custom-classes.png");
}
