//! The inner loops the per-tap work spends its time in, written so that the compiler
//! vectorises them: a dot product with independent partial sums (a float sum in order would
//! be one long dependency chain that cannot use the vector lanes) and an axpy. They are
//! `#[inline(always)]` so that a caller compiled for wider vectors (see `multiversion` in
//! [`crate::nlms`]) gets them at its own width.

/// Partial sums kept apart: two 256-bit registers' worth, enough to hide an add's latency.
const LANES: usize = 16;

/// `a · b` over the shorter of the two.
#[inline(always)]
pub fn dot(a: &[f32], b: &[f32]) -> f32 {
    let len = a.len().min(b.len());
    let (a, b) = (&a[..len], &b[..len]);
    let mut partial = [0.0f32; LANES];
    let mut a_chunks = a.chunks_exact(LANES);
    let mut b_chunks = b.chunks_exact(LANES);
    for (x, y) in a_chunks.by_ref().zip(b_chunks.by_ref()) {
        for lane in 0..LANES {
            partial[lane] += x[lane] * y[lane];
        }
    }
    let mut sum = 0.0f32;
    for (x, y) in a_chunks.remainder().iter().zip(b_chunks.remainder()) {
        sum += x * y;
    }
    // Pairwise, as a vector reduction would.
    let mut width = LANES;
    while width > 1 {
        width /= 2;
        for lane in 0..width {
            partial[lane] += partial[lane + width];
        }
    }
    partial[0] + sum
}

/// `y ← y + a x` over the shorter of the two.
#[inline(always)]
pub fn axpy(y: &mut [f32], a: f32, x: &[f32]) {
    for (y, x) in y.iter_mut().zip(x) {
        *y += a * x;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn dot_and_axpy_match_the_plain_loops_at_every_length() {
        for len in [0, 1, 7, 15, 16, 17, 33, 64, 100] {
            let a: Vec<f32> = (0..len).map(|i| (i as f32 * 0.37).sin()).collect();
            let b: Vec<f32> = (0..len).map(|i| (i as f32 * 0.11).cos()).collect();
            let plain: f32 = a.iter().zip(&b).map(|(x, y)| x * y).sum();
            assert!((dot(&a, &b) - plain).abs() < 1e-5, "length {len}");
            let mut y = b.clone();
            axpy(&mut y, 0.5, &a);
            for i in 0..len {
                assert_eq!(y[i], b[i] + 0.5 * a[i]);
            }
        }
    }
}
