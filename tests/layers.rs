//! The crate graph in layers (ARCHITECTURE.md), read from `cargo metadata`: every workspace
//! crate depends only on crates of a lower layer (a library may use another library), no
//! service depends on another service (not even for its tests), and nothing below the runtime
//! names Zenoh or tokio; and every crate names its debug-build settings in Cargo.toml.

use std::{collections::BTreeMap, process::Command};

use serde_json::Value;

/// Where a crate sits; lower layers know nothing of higher ones.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
enum Layer {
    Schemas,
    Library,
    Runtime,
    Client,
    Service,
    Cli,
}

/// A crate's layer, from the folder it lives in.
fn layer_of(manifest_dir: &str) -> Option<Layer> {
    let top = manifest_dir.split('/').next()?;
    Some(match top {
        "schemas" => Layer::Schemas,
        "libs" => Layer::Library,
        "runtime" => Layer::Runtime,
        "clients" => Layer::Client,
        "services" => Layer::Service,
        "cli" => Layer::Cli,
        _ => return None,
    })
}

/// Crates that a layer below the runtime must not use: the network and the async runtime.
const NETWORK_CRATES: [&str; 4] = ["zenoh", "zenoh-ext", "tokio", "tokio-util"];

/// The workspace's own packages, from `cargo metadata`.
fn workspace_metadata() -> Value {
    let output = Command::new(env!("CARGO"))
        .args([
            "metadata",
            "--format-version",
            "1",
            "--no-deps",
            "--offline",
        ])
        .current_dir(concat!(env!("CARGO_MANIFEST_DIR"), "/.."))
        .output()
        .expect("cargo metadata runs");
    assert!(
        output.status.success(),
        "cargo metadata failed: {}",
        String::from_utf8_lossy(&output.stderr)
    );
    serde_json::from_slice(&output.stdout).expect("cargo metadata's JSON")
}

#[test]
fn crates_depend_only_downward() {
    let metadata = workspace_metadata();
    let root = metadata["workspace_root"].as_str().expect("workspace_root");
    let packages = metadata["packages"].as_array().expect("packages");

    let mut layers = BTreeMap::new();
    for package in packages {
        let name = package["name"].as_str().expect("name").to_string();
        let manifest = package["manifest_path"].as_str().expect("manifest_path");
        let dir = manifest
            .strip_prefix(root)
            .map(|rest| rest.trim_start_matches('/'))
            .expect("a workspace crate lives in the workspace");
        let layer = layer_of(dir).unwrap_or_else(|| panic!("{name} ({dir}) is in no layer"));
        layers.insert(name, layer);
    }
    assert!(layers.len() >= 15, "too few crates read: {layers:?}");

    let mut wrong = Vec::new();
    for package in packages {
        let name = package["name"].as_str().expect("name");
        let layer = layers[name];
        for dependency in package["dependencies"].as_array().expect("dependencies") {
            let used = dependency["name"].as_str().expect("dependency name");
            let kind = dependency["kind"].as_str().unwrap_or("normal");
            if let Some(&used_layer) = layers.get(used) {
                let allowed = used_layer < layer
                    || (used_layer == layer && matches!(layer, Layer::Library | Layer::Client));
                if !allowed {
                    wrong.push(format!(
                        "{name} ({layer:?}) -> {used} ({used_layer:?}) [{kind}]"
                    ));
                }
            } else if layer <= Layer::Library && NETWORK_CRATES.contains(&used) {
                wrong.push(format!(
                    "{name} ({layer:?}) -> {used}: no network below the runtime"
                ));
            }
        }
    }
    assert!(
        wrong.is_empty(),
        "dependencies against the layers:\n{}",
        wrong.join("\n")
    );

    // The trainer in particular runs offline: it links no Zenoh through any library.
    assert_eq!(layers.get("tapmap-train"), Some(&Layer::Library));
}

/// Every workspace crate names its own debug-build settings in the workspace's Cargo.toml:
/// the dev profile's own opt-level is the dependencies', so a crate left out would be built
/// optimised and without line tables (see the comment on `[profile.dev]`).
#[test]
fn every_crate_names_its_debug_build_settings() {
    let metadata = workspace_metadata();
    let manifest = std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/../Cargo.toml"))
        .expect("the workspace's Cargo.toml");
    let manifest: toml::Table = manifest.parse().expect("the workspace's Cargo.toml parses");
    let named = &manifest["profile"]["dev"]["package"];
    for package in metadata["packages"].as_array().expect("packages") {
        let name = package["name"].as_str().expect("a package name");
        let settings = named
            .get(name)
            .unwrap_or_else(|| panic!("[profile.dev.package.{name}] is missing from Cargo.toml"));
        assert_eq!(
            settings.get("debug").and_then(|d| d.as_str()),
            Some("line-tables-only"),
            "[profile.dev.package.{name}]: debug"
        );
        assert!(
            settings.get("opt-level").is_some(),
            "[profile.dev.package.{name}]: opt-level"
        );
    }
}
