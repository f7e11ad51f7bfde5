//! The whole planning pipeline (tap points, tour, frontiers) on square grids tiled from a real
//! SLAM map (uos_avz5floor_open, 5 cm cells). The baseline in the same run is one classifying
//! pass over the same cells, so figures can be quoted as ratios to it.
//!
//! `cargo bench -p tapmap-planning --bench pipeline` (set TAPMAP_BENCH_SIDES=400,1000 to choose).

use std::hint::black_box;

use criterion::{criterion_group, criterion_main, BenchmarkId, Criterion};
use tapmap_planning::{plan, ClassifiedGrid, Thresholds};
use tapmap_schemas::{OccupancyGrid, PlanParams, Pose2D};

fn tiled(side: u32) -> OccupancyGrid {
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../../../shared/maps/uos_avz5floor_open.yaml");
    let source = tapmap_mapio::load_map(&path).expect("the shared maps sit beside the checkout");
    let cells: Vec<i8> = (0..side * side)
        .map(|i| {
            let (x, y) = (i % side, i / side);
            source
                .cell(x % source.width, y % source.height)
                .unwrap_or(-1)
        })
        .collect();
    OccupancyGrid::new(0, source.resolution_m, side, side, Pose2D::default(), cells).unwrap()
}

fn bench(c: &mut Criterion) {
    let sides: Vec<u32> = std::env::var("TAPMAP_BENCH_SIDES")
        .ok()
        .map(|s| s.split(',').filter_map(|p| p.trim().parse().ok()).collect())
        .unwrap_or_else(|| vec![400, 1000, 2000, 4000]);
    let mut group = c.benchmark_group("planner");
    group.sample_size(10);
    for side in sides {
        let grid = tiled(side);
        // The robot in the first tile's corridor.
        let robot = Pose2D::new(22.6, 15.8, 0.0);
        let params = PlanParams::default();
        let once = plan(&grid, &params, Thresholds::default(), robot, &[], &[]);
        println!(
            "planner {side}x{side}: {} segments, {} taps, {} in the tour; stage ms {:?}",
            once.planning.segments.len(),
            once.planning.taps.len(),
            once.tour.len(),
            once.planning
                .timings_ms
                .iter()
                .map(|(stage, ms)| format!("{stage} {ms:.1}"))
                .collect::<Vec<_>>()
        );
        group.bench_function(BenchmarkId::new("baseline classify", side), |b| {
            b.iter(|| ClassifiedGrid::new(black_box(&grid), Thresholds::default()))
        });
        group.bench_function(BenchmarkId::new("pipeline", side), |b| {
            b.iter(|| {
                plan(
                    black_box(&grid),
                    &params,
                    Thresholds::default(),
                    robot,
                    &[],
                    &[],
                )
            })
        });
    }
    group.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
