//! encode + decode of the two largest messages: GMapping's default 4000 × 4000 grid and a 1 s
//! stereo clip at 22 050 Hz. The baseline in the same run is a plain copy of the same bytes
//! (`memcpy`), so the figure to quote is the ratio codec / copy.

use criterion::{criterion_group, criterion_main, BenchmarkId, Criterion, Throughput};
use std::hint::black_box;
use tapmap_schemas::*;

fn grid_4000() -> OccupancyGrid {
    let side = 4000u32;
    let cells = (0..side as usize * side as usize)
        .map(|i| match i % 7 {
            0 => 100,
            1 | 2 => -1,
            _ => 0,
        })
        .collect();
    OccupancyGrid::new(1, 0.05, side, side, Pose2D::new(-100.0, -100.0, 0.0), cells).unwrap()
}

fn stereo_clip_1s() -> RawClip {
    let n = 22_050;
    let front: Vec<f32> = (0..n).map(|i| (i as f32 * 0.01).sin() * 0.5).collect();
    let rear: Vec<f32> = (0..n).map(|i| (i as f32 * 0.003).cos() * 0.1).collect();
    RawClip {
        stamp_ns: 1,
        context: TapContext {
            tap_id: TapId::new("bench-1").unwrap(),
            tap_point: Point2::new(1.0, 2.0),
            tap_yaw_rad: 0.5,
            map_from_base_link: Pose2D::new(1.0, 1.5, 0.5),
            segment: None,
            ground_truth: None,
        },
        sample_rate_hz: 22_050,
        front: Samples::from_f32(&front),
        rear: Samples::from_f32(&rear),
    }
}

fn bench(c: &mut Criterion) {
    let mut group = c.benchmark_group("codec");
    group.sample_size(20);

    let grid = grid_4000();
    let grid_bytes = encode(&grid);
    group.throughput(Throughput::Bytes(grid_bytes.len() as u64));
    group.bench_function(BenchmarkId::new("encode+decode", "grid 4000x4000"), |b| {
        b.iter(|| {
            let bytes = encode(black_box(&grid));
            decode::<OccupancyGrid>(black_box(&bytes)).unwrap()
        })
    });
    group.bench_function(BenchmarkId::new("encode", "grid 4000x4000"), |b| {
        b.iter(|| encode(black_box(&grid)))
    });
    group.bench_function(BenchmarkId::new("decode", "grid 4000x4000"), |b| {
        b.iter(|| decode::<OccupancyGrid>(black_box(&grid_bytes)).unwrap())
    });
    group.bench_function(BenchmarkId::new("baseline copy", "grid 4000x4000"), |b| {
        b.iter(|| black_box(grid.cell_bytes()).to_vec())
    });

    let clip = stereo_clip_1s();
    let clip_bytes = encode(&clip);
    group.throughput(Throughput::Bytes(clip_bytes.len() as u64));
    group.bench_function(BenchmarkId::new("encode+decode", "stereo clip 1 s"), |b| {
        b.iter(|| {
            let bytes = encode(black_box(&clip));
            decode::<RawClip>(black_box(&bytes)).unwrap()
        })
    });
    group.bench_function(BenchmarkId::new("baseline copy", "stereo clip 1 s"), |b| {
        b.iter(|| black_box(&clip_bytes).to_vec())
    });
    group.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
