//! The inner loops the per-tap work spends its time in: a dot product and an axpy.
//!
//! [`dot`] and [`axpy`] are portable, written so that the compiler vectorises them (partial
//! sums kept apart: a float sum in order is one dependency chain that cannot use the vector
//! lanes) and `#[inline(always)]`, so that a caller compiled for wider vectors gets them at its
//! own width. The compiler splits a reduction's partial sums into pairs, though, so on x86-64
//! [`avx2`] has the same two written with AVX2 + FMA intrinsics; [`Kernels`] lets one loop be
//! compiled with either ([`Portable`] or [`Avx2`]), chosen at run time.

/// Partial sums kept apart: one 256-bit register's worth (the compiler keeps an array of
/// eight as one vector; wider arrays it splits into pairs).
const LANES: usize = 8;

/// `a · b` over the shorter of the two.
#[inline(always)]
pub fn dot(a: &[f32], b: &[f32]) -> f32 {
    let len = a.len().min(b.len());
    let (a, b) = (&a[..len], &b[..len]);
    let mut front = [0.0f32; LANES];
    let mut back = [0.0f32; LANES];
    let mut a_chunks = a.chunks_exact(2 * LANES);
    let mut b_chunks = b.chunks_exact(2 * LANES);
    for (x, y) in a_chunks.by_ref().zip(b_chunks.by_ref()) {
        let (x0, x1) = x.split_at(LANES);
        let (y0, y1) = y.split_at(LANES);
        for lane in 0..LANES {
            front[lane] += x0[lane] * y0[lane];
        }
        for lane in 0..LANES {
            back[lane] += x1[lane] * y1[lane];
        }
    }
    let mut sum = 0.0f32;
    for (x, y) in a_chunks.remainder().iter().zip(b_chunks.remainder()) {
        sum += x * y;
    }
    for lane in 0..LANES {
        front[lane] += back[lane];
    }
    // Pairwise, as a vector reduction would.
    let [p0, p1, p2, p3, p4, p5, p6, p7] = front;
    ((p0 + p4) + (p2 + p6)) + ((p1 + p5) + (p3 + p7)) + sum
}

/// `y ← y + a x` over the shorter of the two.
#[inline(always)]
pub fn axpy(y: &mut [f32], a: f32, x: &[f32]) {
    for (y, x) in y.iter_mut().zip(x) {
        *y += a * x;
    }
}

/// Whether every sample is finite: a check on every clip before the DSP, with no early exit
/// (a fold over the whole slice vectorises; `iter().any(…)` stops to test each sample and
/// does not).
#[inline]
pub fn all_finite(samples: &[f32]) -> bool {
    samples
        .chunks(256)
        .all(|chunk| chunk.iter().fold(true, |finite, s| finite & s.is_finite()))
}

/// The inner loops as a type, so that a hot loop generic over it is compiled once per
/// instruction set.
pub trait Kernels {
    fn dot(a: &[f32], b: &[f32]) -> f32;
    fn axpy(y: &mut [f32], a: f32, x: &[f32]);
    /// `w ← w + a x`, then `w · y`, in one pass over `w` (all four the same length).
    fn axpy_dot(w: &mut [f32], a: f32, x: &[f32], y: &[f32]) -> f32;
}

/// The portable kernels.
pub struct Portable;

impl Kernels for Portable {
    #[inline(always)]
    fn dot(a: &[f32], b: &[f32]) -> f32 {
        dot(a, b)
    }

    #[inline(always)]
    fn axpy(y: &mut [f32], a: f32, x: &[f32]) {
        axpy(y, a, x)
    }

    #[inline(always)]
    fn axpy_dot(w: &mut [f32], a: f32, x: &[f32], y: &[f32]) -> f32 {
        axpy(w, a, x);
        dot(w, y)
    }
}

/// AVX2 + FMA kernels. Only for code that runs after [`Avx2::available`] said yes: the loop
/// that uses them must itself be compiled with `#[target_feature(enable = "avx2,fma")]`.
#[cfg(target_arch = "x86_64")]
pub struct Avx2;

#[cfg(target_arch = "x86_64")]
impl Avx2 {
    pub fn available() -> bool {
        std::arch::is_x86_feature_detected!("avx2") && std::arch::is_x86_feature_detected!("fma")
    }
}

#[cfg(target_arch = "x86_64")]
impl Kernels for Avx2 {
    #[inline(always)]
    fn dot(a: &[f32], b: &[f32]) -> f32 {
        // SAFETY: `Avx2` is used only where `Avx2::available()` holds (see the type's doc).
        unsafe { avx2::dot(a, b) }
    }

    #[inline(always)]
    fn axpy(y: &mut [f32], a: f32, x: &[f32]) {
        // SAFETY: as above.
        unsafe { avx2::axpy(y, a, x) }
    }

    #[inline(always)]
    fn axpy_dot(w: &mut [f32], a: f32, x: &[f32], y: &[f32]) -> f32 {
        // SAFETY: as above.
        unsafe { avx2::axpy_dot(w, a, x, y) }
    }
}

/// [`dot`] and [`axpy`] in AVX2 + FMA intrinsics.
#[cfg(target_arch = "x86_64")]
pub mod avx2 {
    use std::arch::x86_64::*;

    /// `a · b` over the shorter of the two, with two 8-lane accumulators.
    ///
    /// # Safety
    /// The CPU must have AVX2 and FMA.
    #[inline]
    #[target_feature(enable = "avx2,fma")]
    pub unsafe fn dot(a: &[f32], b: &[f32]) -> f32 {
        let len = a.len().min(b.len());
        let (pa, pb) = (a.as_ptr(), b.as_ptr());
        let (mut acc0, mut acc1) = (_mm256_setzero_ps(), _mm256_setzero_ps());
        let mut i = 0;
        // SAFETY (all loads): `i + 8 <= len` or `i + 16 <= len`, within both slices.
        while i + 16 <= len {
            acc0 = _mm256_fmadd_ps(_mm256_loadu_ps(pa.add(i)), _mm256_loadu_ps(pb.add(i)), acc0);
            acc1 = _mm256_fmadd_ps(
                _mm256_loadu_ps(pa.add(i + 8)),
                _mm256_loadu_ps(pb.add(i + 8)),
                acc1,
            );
            i += 16;
        }
        if i + 8 <= len {
            acc0 = _mm256_fmadd_ps(_mm256_loadu_ps(pa.add(i)), _mm256_loadu_ps(pb.add(i)), acc0);
            i += 8;
        }
        let mut sum = horizontal_sum(_mm256_add_ps(acc0, acc1));
        while i < len {
            sum += a[i] * b[i];
            i += 1;
        }
        sum
    }

    /// `w ← w + a x`, then `w · y`, over the shortest of the three, in one pass.
    ///
    /// # Safety
    /// The CPU must have AVX2 and FMA.
    #[inline]
    #[target_feature(enable = "avx2,fma")]
    pub unsafe fn axpy_dot(w: &mut [f32], a: f32, x: &[f32], y: &[f32]) -> f32 {
        let len = w.len().min(x.len()).min(y.len());
        let (pw, px, py) = (w.as_mut_ptr(), x.as_ptr(), y.as_ptr());
        let scale = _mm256_set1_ps(a);
        let (mut acc0, mut acc1) = (_mm256_setzero_ps(), _mm256_setzero_ps());
        let mut i = 0;
        // Eight weights updated and stored, returned for the dot product.
        // SAFETY (callers): `i + 8 <= len`, within `w` and `x`.
        let update = |i: usize| {
            let updated = _mm256_fmadd_ps(
                scale,
                _mm256_loadu_ps(px.add(i)),
                _mm256_loadu_ps(pw.add(i)),
            );
            _mm256_storeu_ps(pw.add(i), updated);
            updated
        };
        // SAFETY (all loads and stores): `i + 16 <= len` or `i + 8 <= len`, within all three.
        while i + 16 <= len {
            acc0 = _mm256_fmadd_ps(update(i), _mm256_loadu_ps(py.add(i)), acc0);
            acc1 = _mm256_fmadd_ps(update(i + 8), _mm256_loadu_ps(py.add(i + 8)), acc1);
            i += 16;
        }
        if i + 8 <= len {
            acc0 = _mm256_fmadd_ps(update(i), _mm256_loadu_ps(py.add(i)), acc0);
            i += 8;
        }
        let mut sum = horizontal_sum(_mm256_add_ps(acc0, acc1));
        while i < len {
            w[i] += a * x[i];
            sum += w[i] * y[i];
            i += 1;
        }
        sum
    }

    /// A short filter's weights held in `V` vector registers (8 each) for the length of a loop:
    /// the NLMS filter of 64 taps is eight of them, read and updated on every sample. Kept in
    /// memory instead, each sample stores them and loads them back, and the loop waits on
    /// those stores: on an AMD EPYC (Zen 3), 0.34–0.65 ms a 22 528-sample clip against
    /// 0.21–0.25 ms, the slow end depending on where the allocator put the buffers
    /// (`cargo bench -p tapmap --bench tap` gives the NLMS stage).
    ///
    /// A value exists only where the CPU has AVX2 and FMA: [`Registers::load`], the only way
    /// to make one, requires it.
    #[derive(Clone, Copy)]
    pub struct Registers<const V: usize>([__m256; V]);

    impl<const V: usize> Registers<V> {
        /// The first `8 V` weights of `w`.
        ///
        /// # Safety
        /// The CPU must have AVX2 and FMA.
        #[inline]
        #[target_feature(enable = "avx2,fma")]
        pub unsafe fn load(w: &[f32]) -> Self {
            let w = &w[..8 * V];
            let mut vectors = [_mm256_setzero_ps(); V];
            for (v, vector) in vectors.iter_mut().enumerate() {
                // SAFETY: `8 v + 8 <= 8 V = w.len()`.
                *vector = unsafe { _mm256_loadu_ps(w.as_ptr().add(8 * v)) };
            }
            Self(vectors)
        }

        /// Writes the weights to the first `8 V` of `w`.
        ///
        /// # Safety
        /// The CPU must have AVX2 and FMA, which a `Registers` value already proves (it is made
        /// only by [`Registers::load`]); calls from code compiled without those features must
        /// be marked unsafe all the same.
        #[inline]
        #[target_feature(enable = "avx2,fma")]
        pub fn store(&self, w: &mut [f32]) {
            let w = &mut w[..8 * V];
            for (v, vector) in self.0.iter().enumerate() {
                // SAFETY: `8 v + 8 <= 8 V = w.len()`.
                unsafe { _mm256_storeu_ps(w.as_mut_ptr().add(8 * v), *vector) };
            }
        }

        /// `w · y` over the first `8 V` of `y`, in two accumulators as [`dot`] (the same
        /// result bit for bit).
        ///
        /// # Safety
        /// The CPU must have AVX2 and FMA, which a `Registers` value already proves (it is made
        /// only by [`Registers::load`]); calls from code compiled without those features must
        /// be marked unsafe all the same.
        #[inline]
        #[target_feature(enable = "avx2,fma")]
        pub fn dot(&self, y: &[f32]) -> f32 {
            let y = &y[..8 * V];
            let (mut acc0, mut acc1) = (_mm256_setzero_ps(), _mm256_setzero_ps());
            // SAFETY (all loads): `8 v + 8 <= 8 V = y.len()`.
            let load = |v: usize| unsafe { _mm256_loadu_ps(y.as_ptr().add(8 * v)) };
            let mut v = 0;
            while v + 2 <= V {
                acc0 = _mm256_fmadd_ps(self.0[v], load(v), acc0);
                acc1 = _mm256_fmadd_ps(self.0[v + 1], load(v + 1), acc1);
                v += 2;
            }
            if v < V {
                acc0 = _mm256_fmadd_ps(self.0[v], load(v), acc0);
            }
            horizontal_sum(_mm256_add_ps(acc0, acc1))
        }

        /// `w ← w + a x` over the first `8 V` of `x`.
        ///
        /// # Safety
        /// The CPU must have AVX2 and FMA, which a `Registers` value already proves (it is made
        /// only by [`Registers::load`]); calls from code compiled without those features must
        /// be marked unsafe all the same.
        #[inline]
        #[target_feature(enable = "avx2,fma")]
        pub fn axpy(&mut self, a: f32, x: &[f32]) {
            let x = &x[..8 * V];
            let scale = _mm256_set1_ps(a);
            for (v, vector) in self.0.iter_mut().enumerate() {
                // SAFETY: `8 v + 8 <= 8 V = x.len()`.
                let x = unsafe { _mm256_loadu_ps(x.as_ptr().add(8 * v)) };
                *vector = _mm256_fmadd_ps(scale, x, *vector);
            }
        }
    }

    /// The sum of a vector's eight lanes.
    #[inline]
    #[target_feature(enable = "avx2,fma")]
    fn horizontal_sum(acc: __m256) -> f32 {
        let quad = _mm_add_ps(_mm256_castps256_ps128(acc), _mm256_extractf128_ps::<1>(acc));
        let pair = _mm_add_ps(quad, _mm_movehl_ps(quad, quad));
        let single = _mm_add_ss(pair, _mm_shuffle_ps::<0x55>(pair, pair));
        _mm_cvtss_f32(single)
    }

    /// `y ← y + a x` over the shorter of the two.
    ///
    /// # Safety
    /// The CPU must have AVX2 and FMA.
    #[inline]
    #[target_feature(enable = "avx2,fma")]
    pub unsafe fn axpy(y: &mut [f32], a: f32, x: &[f32]) {
        let len = y.len().min(x.len());
        let (py, px) = (y.as_mut_ptr(), x.as_ptr());
        let scale = _mm256_set1_ps(a);
        let mut i = 0;
        // SAFETY (all loads and stores): `i + 8 <= len`, within both slices.
        while i + 8 <= len {
            let sum = _mm256_fmadd_ps(
                scale,
                _mm256_loadu_ps(px.add(i)),
                _mm256_loadu_ps(py.add(i)),
            );
            _mm256_storeu_ps(py.add(i), sum);
            i += 8;
        }
        while i < len {
            y[i] += a * x[i];
            i += 1;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn all_finite_finds_a_bad_sample_anywhere() {
        assert!(all_finite(&[]));
        for len in [1, 255, 256, 257, 1000] {
            let clean: Vec<f32> = (0..len).map(|i| (i as f32 * 0.37).sin() * 1e30).collect();
            assert!(all_finite(&clean), "length {len}");
            for at in [0, len / 2, len - 1] {
                for bad in [f32::NAN, f32::INFINITY, f32::NEG_INFINITY] {
                    let mut samples = clean.clone();
                    samples[at] = bad;
                    assert!(!all_finite(&samples), "length {len}, {bad} at {at}");
                }
            }
        }
    }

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
            #[cfg(target_arch = "x86_64")]
            if Avx2::available() {
                assert!(
                    (<Avx2 as Kernels>::dot(&a, &b) - plain).abs() < 1e-5,
                    "length {len}"
                );
                let mut y = b.clone();
                <Avx2 as Kernels>::axpy(&mut y, 0.5, &a);
                for i in 0..len {
                    assert!((y[i] - (b[i] + 0.5 * a[i])).abs() < 1e-6);
                }
            }
            let other: Vec<f32> = (0..len).map(|i| (i as f32 * 0.7).sin()).collect();
            let updated: Vec<f32> = b.iter().zip(&a).map(|(w, x)| w + 0.25 * x).collect();
            let expected: f32 = updated.iter().zip(&other).map(|(w, y)| w * y).sum();
            let mut w = b.clone();
            assert!((Portable::axpy_dot(&mut w, 0.25, &a, &other) - expected).abs() < 1e-5);
            assert_eq!(w, updated);
            #[cfg(target_arch = "x86_64")]
            if Avx2::available() {
                let mut w = b.clone();
                let fused = <Avx2 as Kernels>::axpy_dot(&mut w, 0.25, &a, &other);
                assert!((fused - expected).abs() < 1e-5, "length {len}");
                for i in 0..len {
                    assert!((w[i] - updated[i]).abs() < 1e-6);
                }
            }
        }
    }
}
