//! MFCC of one clip (22 528 samples, 40 × 45), against a baseline in the same run: copying
//! the clip's samples into f64 (the first thing the MFCC does).
//!
//! `cargo bench -p tapmap-audio --bench mfcc`

use std::hint::black_box;

use criterion::{criterion_group, criterion_main, Criterion};
use tapmap_audio::{Mfcc, MfccSettings};

fn bench(c: &mut Criterion) {
    let clip: Vec<f32> = (0..22_528)
        .map(|i| ((i as f32 * 0.05).sin() + (i as f32 * 0.31).sin()) * 0.3)
        .collect();
    let mfcc = Mfcc::new(MfccSettings::default()).unwrap();
    c.bench_function("baseline copy to f64", |b| {
        b.iter(|| {
            black_box(&clip)
                .iter()
                .map(|s| *s as f64)
                .collect::<Vec<f64>>()
        })
    });
    c.bench_function("mfcc 40x45", |b| {
        b.iter(|| mfcc.compute(black_box(&clip)).unwrap())
    });
}

criterion_group!(benches, bench);
criterion_main!(benches);
