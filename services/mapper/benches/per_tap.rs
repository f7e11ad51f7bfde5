//! Cost per tap as the material map grows.
//!
//! The executor's data path for one tap, against a real mapper service on a Zenoh loopback with
//! its SQLite database on disk: deliver the observation until the mapper has stored and
//! acknowledged it (the mapper fuses it into its segment and publishes the update), then read
//! the tap's label back. Two read-backs in the same run, each with a fresh mapper:
//!
//! - `one observation`: what the executor does (`fetch_observation`, a reply the size of one
//!   tap);
//! - `whole map`: what it did before (`fetch_map` after every tap), the baseline.
//!
//! The taps lie along many walls (five per 5 m wall, walls in rows), so the map holds thousands
//! of fused segments by the end. Printed: milliseconds per tap in each window of taps.
//!
//! `cargo bench -p tapmap-mapper --bench per_tap` (TAPMAP_BENCH_TAPS=5000 and
//! TAPMAP_BENCH_STEP=500 set the size).

use std::time::{Duration, Instant};

use tapmap_mapper::MapperArgs;
use tapmap_mapper_client::{fetch_map, fetch_observation, send_observation};
use tapmap_runtime::{
    testing::{loopback_client, loopback_router, wait_until_alive},
    CancellationToken, RetryPolicy,
};
use tapmap_schemas::{
    Keys, Material, MaterialObservation, Point2, Pose2D, SegmentRef, TapContext, TapId,
};

const WAIT: Duration = Duration::from_secs(30);
const TAPS_PER_WALL: usize = 5;
const WALLS_PER_ROW: usize = 40;

fn observation(k: usize) -> MaterialObservation {
    let wall = k / TAPS_PER_WALL;
    let (x0, y0) = (
        (wall % WALLS_PER_ROW) as f64 * 7.0,
        (wall / WALLS_PER_ROW) as f64 * 3.0,
    );
    let along = (k % TAPS_PER_WALL) as f64 + 0.5;
    let label = Material::ALL[(wall + k / 2) % 7];
    let mut probabilities = vec![0.01f32; Material::COUNT];
    probabilities[label.paper_index().unwrap()] = 1.0 - 0.01 * (Material::COUNT - 1) as f32;
    MaterialObservation {
        stamp_ns: k as u64 + 1,
        context: TapContext {
            tap_id: TapId::new(format!("bench-{k:05}")).unwrap_or_else(|e| panic!("{e}")),
            tap_point: Point2::new(x0 + along, y0),
            tap_yaw_rad: -std::f64::consts::FRAC_PI_2,
            map_from_base_link: Pose2D::new(x0 + along, y0 + 0.4, -std::f64::consts::FRAC_PI_2),
            segment: Some(SegmentRef {
                segment_id: wall as u64,
                start: Point2::new(x0, y0),
                end: Point2::new(x0 + 5.0, y0),
            }),
            ground_truth: Some(label),
        },
        classes: Material::ALL.to_vec(),
        probabilities,
        label,
        model_id: "bench".into(),
    }
}

#[derive(Clone, Copy, PartialEq)]
enum ReadBack {
    OneObservation,
    WholeMap,
}

/// Milliseconds per tap in each window of `step` taps.
async fn run(read_back: ReadBack, taps: usize, step: usize) -> Vec<f64> {
    let dir = tempfile::tempdir().unwrap_or_else(|e| panic!("{e}"));
    let (router, endpoint) = loopback_router().await.unwrap_or_else(|e| panic!("{e}"));
    let client = loopback_client(&endpoint)
        .await
        .unwrap_or_else(|e| panic!("{e}"));
    let keys = Keys::new("bench").unwrap_or_else(|e| panic!("{e}"));
    let shutdown = CancellationToken::new();
    let mapper = tokio::spawn({
        let (session, keys, shutdown) = (router.clone(), keys.clone(), shutdown.clone());
        let args = MapperArgs::with_db(dir.path().join("map.sqlite"));
        async move { tapmap_mapper::run(session, keys, args, shutdown).await }
    });
    let alive = keys.alive("mapper").unwrap_or_else(|e| panic!("{e}"));
    assert!(wait_until_alive(&client, &alive, WAIT).await, "no mapper");
    let policy = RetryPolicy {
        attempt_timeout: WAIT,
        ..RetryPolicy::default()
    };
    let mut windows = Vec::new();
    let mut clock = Instant::now();
    for k in 0..taps {
        let sent = observation(k);
        send_observation(&client, &keys, &sent, policy, &shutdown)
            .await
            .unwrap_or_else(|e| panic!("tap {k}: {e}"));
        let label = match read_back {
            ReadBack::OneObservation => {
                fetch_observation(&client, &keys, sent.tap_id(), WAIT)
                    .await
                    .unwrap_or_else(|e| panic!("tap {k}: {e}"))
                    .label
            }
            ReadBack::WholeMap => fetch_map(&client, &keys, WAIT)
                .await
                .unwrap_or_else(|e| panic!("tap {k}: {e}"))
                .observations
                .iter()
                .find(|s| s.observation.tap_id() == sent.tap_id())
                .map(|s| s.observation.label)
                .unwrap_or_else(|| panic!("tap {k} not in the map")),
        };
        assert_eq!(label, sent.label);
        if (k + 1) % step == 0 {
            windows.push(clock.elapsed().as_secs_f64() * 1e3 / step as f64);
            clock = Instant::now();
        }
    }
    shutdown.cancel();
    let _ = mapper.await;
    windows
}

fn main() {
    let number = |name: &str, default: usize| {
        std::env::var(name)
            .ok()
            .and_then(|v| v.parse().ok())
            .filter(|v: &usize| *v > 0)
            .unwrap_or(default)
    };
    let taps = number("TAPMAP_BENCH_TAPS", 5000);
    let step = number("TAPMAP_BENCH_STEP", 500).min(taps);
    let runtime = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()
        .unwrap_or_else(|e| panic!("{e}"));
    let one = runtime.block_on(run(ReadBack::OneObservation, taps, step));
    let whole = runtime.block_on(run(ReadBack::WholeMap, taps, step));
    println!("ms per tap (deliver + store + fuse + read back), {taps} taps, windows of {step}");
    println!(
        "{:>12} {:>16} {:>12} {:>8}",
        "taps", "one observation", "whole map", "ratio"
    );
    for (i, (a, b)) in one.iter().zip(&whole).enumerate() {
        println!(
            "{:>5}-{:<6} {a:16.2} {b:12.2} {:8.1}",
            i * step + 1,
            (i + 1) * step,
            b / a
        );
    }
    if let (Some(first), Some(last)) = (one.first(), one.last()) {
        println!(
            "one observation: last window / first window = {:.2}",
            last / first
        );
    }
}
