//! The tour through a thousand stops: the path-distance matrix (through hubs, against the exact
//! matrix of one search per stop as the baseline in the same run) and the solver, on a real
//! building map (shared/maps/racecar_building_31, γ = 0.3 m: 1 100+ approach poses). It prints
//! how far the hub matrix is from the exact one and what that costs the tour, both tours scored
//! on the exact matrix.
//!
//! `cargo bench -p tapmap-planning --bench tour`

use std::hint::black_box;

use criterion::{criterion_group, criterion_main, Criterion};
use tapmap_planning::{distances, plan, tour, ClassifiedGrid, Thresholds};
use tapmap_schemas::{PlanParams, Point2, Pose2D};

fn bench(c: &mut Criterion) {
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../../../shared/maps/racecar_building_31.yaml");
    let map = tapmap_mapio::load_map(&path).expect("the shared maps sit beside the checkout");
    // `tapmap plan`'s default pose on this map.
    let robot = Pose2D::new(-8.675, 5.225, 0.0);
    let params = PlanParams {
        gamma_m: 0.3,
        ..PlanParams::default()
    };
    let once = plan(&map, &params, Thresholds::default(), robot, &[], &[]);
    let mut stops = vec![robot.position()];
    stops.extend(
        once.planning
            .taps
            .iter()
            .filter_map(|tap| tap.approach.map(|a| a.position())),
    );
    let grid = ClassifiedGrid::new(&map, Thresholds::default()).bridged();
    let exact = distances::exact_path_distances(&grid, &stops);
    let hubbed = distances::path_distances(&grid, &stops);
    report(&stops, &exact, &hubbed);

    let mut group = c.benchmark_group(format!("tour of {} stops", stops.len()));
    group.sample_size(10);
    group.bench_function("baseline: exact distances", |b| {
        b.iter(|| distances::exact_path_distances(black_box(&grid), &stops))
    });
    group.bench_function("distances through hubs", |b| {
        b.iter(|| distances::path_distances(black_box(&grid), &stops))
    });
    group.bench_function("solve", |b| b.iter(|| tour::solve(black_box(&hubbed))));
    group.finish();
}

fn report(stops: &[Point2], exact: &[Vec<f64>], hubbed: &[Vec<f64>]) {
    let n = stops.len();
    let (mut pairs, mut off, mut sum_ratio, mut worst_ratio) = (0usize, 0usize, 0.0, 1.0f64);
    for i in 0..n {
        for j in i + 1..n {
            let ratio = hubbed[i][j] / exact[i][j].max(1e-9);
            pairs += 1;
            if ratio > 1.0 + 1e-9 {
                off += 1;
            }
            sum_ratio += ratio;
            worst_ratio = worst_ratio.max(ratio);
        }
    }
    let on_exact = tour::length(exact, &tour::solve(hubbed));
    let exact_tour = tour::length(exact, &tour::solve(exact));
    println!(
        "{n} stops: {off} of {pairs} pairs longer through hubs than exact, mean ratio {:.5}, \
         worst {worst_ratio:.3}; tour solved on the hub matrix {on_exact:.1} m against \
         {exact_tour:.1} m solved on the exact one (both measured on the exact matrix): {:.4}",
        sum_ratio / pairs as f64,
        on_exact / exact_tour
    );
}

criterion_group!(benches, bench);
criterion_main!(benches);
