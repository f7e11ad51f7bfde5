//! NLMS on one stereo clip (22 528 samples, 64 taps), against a baseline in the same run: one
//! 64-tap FIR pass over the clip (the filtering alone, without adaptation).
//!
//! `cargo bench -p tapmap-audio --bench nlms`

use std::hint::black_box;

use criterion::{criterion_group, criterion_main, Criterion};
use tapmap_audio::{Nlms, NlmsParams};

fn bench(c: &mut Criterion) {
    let len = 22_528;
    let rear: Vec<f32> = (0..len).map(|i| (i as f32 * 0.37).sin() * 0.1).collect();
    let front: Vec<f32> = (0..len)
        .map(|i| (i as f32 * 0.37 + 0.3).sin() * 0.08)
        .collect();
    let weights = vec![0.01f32; 64];
    c.bench_function("baseline fir 64 taps", |b| {
        b.iter(|| {
            let rear = black_box(&rear);
            (0..len)
                .map(|n| {
                    (0..64.min(n + 1))
                        .map(|k| weights[k] * rear[n - k])
                        .sum::<f32>()
                })
                .collect::<Vec<f32>>()
        })
    });
    let mut filter = Nlms::new(NlmsParams::default()).unwrap();
    c.bench_function("nlms 64 taps", |b| {
        b.iter(|| filter.process(black_box(&front), black_box(&rear)).unwrap())
    });
}

criterion_group!(benches, bench);
criterion_main!(benches);
