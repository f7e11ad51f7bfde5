//! The convolution's kernels for x86-64 with fused multiply-adds, in explicit vectors.
//!
//! The portable kernel's multiply and add are two instructions and two roundings, and Rust
//! does not let the compiler fuse them (nor does `f32::mul_add` vectorise there). Here every
//! step is one `vfmadd` per pixel: eight independent accumulators, enough to cover the
//! instruction's latency on both of the CPU's FMA units, share each weight load. The layouts
//! are the portable kernel's (`Conv::weights` `[kh][kw][c_in][c_out rounded up to 16]`, the
//! input channels-last and padded), so the results differ from it only by the roundings an
//! FMA saves, as ONNX Runtime's do.

use std::arch::x86_64::{
    __m256, __m512, _mm256_fmadd_ps, _mm256_loadu_ps, _mm256_set1_ps, _mm256_storeu_ps,
    _mm512_fmadd_ps, _mm512_loadu_ps, _mm512_set1_ps, _mm512_storeu_ps,
};

use super::{store_block, Conv, CHANNEL_BLOCK};

/// The start of each pixel's input channels in the padded input, for a block of `N` output
/// pixels from `ox0` (the last valid pixel repeated past the row's end), at kernel tap
/// (`y`, `kx`).
#[inline(always)]
fn pixel_starts<const N: usize>(
    conv: &Conv,
    padded_w: usize,
    y: usize,
    kx: usize,
    ox0: usize,
    pixels: usize,
) -> [usize; N] {
    std::array::from_fn(|p| {
        let x = (ox0 + p.min(pixels - 1)) * conv.stride[1] + kx * conv.dilation[1];
        (y * padded_w + x) * conv.c_in
    })
}

/// One kernel body for both vector widths, so that the loop tested on one CPU is the loop
/// that runs on another: `$pixels` output pixels per block, each with an accumulator of type
/// `$acc` holding CHANNEL_BLOCK channels, and the three vector operations on it.
macro_rules! fma_kernel {
    (
        $(#[$attr:meta])*
        fn $name:ident, pixels $pixels:expr, accumulator $acc:ty,
        load |$load_from:ident| $load:expr,
        fmadd |$x:ident, $w:ident, $sum:ident| $fmadd:expr,
        store |$store_to:ident, $stored:ident| $store:expr $(,)?
    ) => {
        $(#[$attr])*
        pub(super) unsafe fn $name(conv: &Conv, padded: &[f32], padded_w: usize, out: &mut [f32]) {
            const PIXELS: usize = $pixels;
            let Conv {
                c_in,
                c_out,
                kernel: [kh, kw],
                stride: [sy, _],
                dilation: [dy, _],
                out_h,
                out_w,
                ref weights,
                ref bias,
                ..
            } = *conv;
            let blocks = c_out.div_ceil(CHANNEL_BLOCK);
            let c_out_padded = blocks * CHANNEL_BLOCK;
            let taps_len = c_in * c_out_padded;
            for oy in 0..out_h {
                for ox0 in (0..out_w).step_by(PIXELS) {
                    let pixels = (out_w - ox0).min(PIXELS);
                    for block in 0..blocks {
                        let co0 = block * CHANNEL_BLOCK;
                        let $load_from: &[f32; CHANNEL_BLOCK] = block_of(bias, co0);
                        let mut acc: [$acc; PIXELS] = [$load; PIXELS];
                        for ky in 0..kh {
                            let y = oy * sy + ky * dy;
                            for kx in 0..kw {
                                let taps = &weights[(ky * kw + kx) * taps_len..][..taps_len];
                                let starts =
                                    pixel_starts::<PIXELS>(conv, padded_w, y, kx, ox0, pixels);
                                let inputs: [&[f32]; PIXELS] =
                                    std::array::from_fn(|p| &padded[starts[p]..starts[p] + c_in]);
                                for ci in 0..c_in {
                                    let $load_from = block_of(taps, ci * c_out_padded + co0);
                                    let $w: $acc = $load;
                                    for p in 0..PIXELS {
                                        let $x = inputs[p][ci];
                                        let $sum = acc[p];
                                        acc[p] = $fmadd;
                                    }
                                }
                            }
                        }
                        let mut rows = [[0.0f32; CHANNEL_BLOCK]; PIXELS];
                        for (row, &value) in rows.iter_mut().zip(&acc) {
                            let ($store_to, $stored): (&mut [f32; CHANNEL_BLOCK], $acc) = (row, value);
                            $store;
                        }
                        store_block(conv, &rows[..pixels], co0, oy * out_w + ox0, out);
                    }
                }
            }
        }
    };
}

/// CHANNEL_BLOCK floats of `values` from `start`.
#[inline(always)]
fn block_of(values: &[f32], start: usize) -> &[f32; CHANNEL_BLOCK] {
    match values[start..][..CHANNEL_BLOCK].try_into() {
        Ok(block) => block,
        Err(_) => unreachable!("the slice is CHANNEL_BLOCK long"),
    }
}

const HALF: usize = CHANNEL_BLOCK / 2;

// SAFETY (of every vector load and store below): each is of 16 (or twice 8) floats, within a
// `&[f32; CHANNEL_BLOCK]`.
fma_kernel! {
    /// 8 pixels × 16 channels in eight 512-bit accumulators.
    ///
    /// # Safety
    /// The CPU must have AVX-512F.
    #[target_feature(enable = "avx512f")]
    fn convolve_avx512, pixels 8, accumulator __m512,
    load |from| unsafe { _mm512_loadu_ps(from.as_ptr()) },
    fmadd |x, w, sum| _mm512_fmadd_ps(_mm512_set1_ps(x), w, sum),
    store |to, value| unsafe { _mm512_storeu_ps(to.as_mut_ptr(), value) },
}

fma_kernel! {
    /// 4 pixels × 16 channels in eight 256-bit accumulators (two per pixel).
    ///
    /// # Safety
    /// The CPU must have AVX2 and FMA.
    #[target_feature(enable = "avx2,fma")]
    fn convolve_avx2, pixels 4, accumulator [__m256; 2],
    load |from| unsafe {
        [_mm256_loadu_ps(from.as_ptr()), _mm256_loadu_ps(from[HALF..].as_ptr())]
    },
    fmadd |x, w, sum| {
        let x = _mm256_set1_ps(x);
        [_mm256_fmadd_ps(x, w[0], sum[0]), _mm256_fmadd_ps(x, w[1], sum[1])]
    },
    store |to, value| unsafe {
        _mm256_storeu_ps(to.as_mut_ptr(), value[0]);
        _mm256_storeu_ps(to[HALF..].as_mut_ptr(), value[1]);
    },
}
