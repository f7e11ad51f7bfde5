//! Every convolution kernel this CPU can run against a plain reference convolution (in f64,
//! straight from the definition), on random shapes: channel counts that are and are not whole
//! blocks, rows that are and are not whole pixel blocks, strides, dilations and padding.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use super::{convolve_with, Conv, Kernel, CHANNEL_BLOCK};

fn random_conv(rng: &mut ChaCha8Rng) -> (Conv, Vec<f32>) {
    let c_in: usize = rng.gen_range(1..=40);
    let c_out: usize = rng.gen_range(1..=40);
    let kernel = [rng.gen_range(1..=3), rng.gen_range(1..=3)];
    let stride = [rng.gen_range(1..=2), rng.gen_range(1..=2)];
    let dilation = [rng.gen_range(1..=2), rng.gen_range(1..=2)];
    let pads = std::array::from_fn(|_| rng.gen_range(0..=1));
    let in_h = rng.gen_range(kernel[0] * dilation[0]..=12);
    let in_w = rng.gen_range(kernel[1] * dilation[1]..=21);
    let extent = |length: usize, before: usize, after: usize, k: usize, d: usize, s: usize| {
        (length + before + after - (k - 1) * d - 1) / s + 1
    };
    let out_h = extent(in_h, pads[0], pads[2], kernel[0], dilation[0], stride[0]);
    let out_w = extent(in_w, pads[1], pads[3], kernel[1], dilation[1], stride[1]);
    let c_out_padded = c_out.div_ceil(CHANNEL_BLOCK) * CHANNEL_BLOCK;
    let mut weights = vec![0.0f32; kernel[0] * kernel[1] * c_in * c_out_padded];
    for (i, w) in weights.iter_mut().enumerate() {
        if i % c_out_padded < c_out {
            *w = rng.gen_range(-1.0..1.0);
        }
    }
    let mut bias = vec![0.0f32; c_out_padded];
    for b in &mut bias[..c_out] {
        *b = rng.gen_range(-1.0..1.0);
    }
    let input = (0..c_in * in_h * in_w)
        .map(|_| rng.gen_range(-1.0..1.0))
        .collect();
    let conv = Conv {
        c_in,
        c_out,
        in_h,
        in_w,
        kernel,
        stride,
        dilation,
        pads,
        out_h,
        out_w,
        weights,
        bias,
    };
    (conv, input)
}

/// The convolution from its definition, NCHW, in f64; also the sum of the terms' magnitudes
/// per output, which bounds any f32 ordering's rounding error.
fn reference(conv: &Conv, input: &[f32]) -> (Vec<f64>, Vec<f64>) {
    let c_out_padded = conv.c_out.div_ceil(CHANNEL_BLOCK) * CHANNEL_BLOCK;
    let plane = conv.out_h * conv.out_w;
    let mut out = vec![0.0f64; conv.c_out * plane];
    let mut magnitude = vec![0.0f64; conv.c_out * plane];
    for co in 0..conv.c_out {
        for oy in 0..conv.out_h {
            for ox in 0..conv.out_w {
                let mut sum = f64::from(conv.bias[co]);
                let mut size = sum.abs();
                for ky in 0..conv.kernel[0] {
                    for kx in 0..conv.kernel[1] {
                        let y = (oy * conv.stride[0] + ky * conv.dilation[0]) as isize
                            - conv.pads[0] as isize;
                        let x = (ox * conv.stride[1] + kx * conv.dilation[1]) as isize
                            - conv.pads[1] as isize;
                        if y < 0 || x < 0 || y >= conv.in_h as isize || x >= conv.in_w as isize {
                            continue;
                        }
                        for ci in 0..conv.c_in {
                            let v = input[(ci * conv.in_h + y as usize) * conv.in_w + x as usize];
                            let w = conv.weights
                                [((ky * conv.kernel[1] + kx) * conv.c_in + ci) * c_out_padded + co];
                            let term = f64::from(v) * f64::from(w);
                            sum += term;
                            size += term.abs();
                        }
                    }
                }
                out[co * plane + oy * conv.out_w + ox] = sum;
                magnitude[co * plane + oy * conv.out_w + ox] = size;
            }
        }
    }
    (out, magnitude)
}

#[test]
fn every_kernel_this_cpu_runs_computes_the_convolution() {
    let kernels: Vec<Kernel> = Kernel::ALL
        .iter()
        .copied()
        .filter(|k| k.runs_here())
        .collect();
    assert!(kernels.contains(&Kernel::best()));
    eprintln!("convolution kernels this CPU runs: {kernels:?}");
    let mut rng = ChaCha8Rng::seed_from_u64(18);
    for case in 0..200 {
        let (conv, input) = random_conv(&mut rng);
        let (expected, magnitude) = reference(&conv, &input);
        for &kernel in &kernels {
            let ours = convolve_with(kernel, &conv, &input);
            assert_eq!(ours.len(), expected.len(), "case {case}, {kernel:?}");
            for (i, ((&got, &want), &size)) in
                ours.iter().zip(&expected).zip(&magnitude).enumerate()
            {
                // f32 sums of at most 360 terms: a few ulps of the terms' total magnitude.
                let allowed = 1e-5 * size.max(1.0);
                assert!(
                    (f64::from(got) - want).abs() <= allowed,
                    "case {case}, {kernel:?}, output {i}: {got} against {want} (c_in {} c_out {} kernel {:?} stride {:?} dilation {:?} pads {:?} in {}×{})", conv.c_in, conv.c_out, conv.kernel, conv.stride, conv.dilation, conv.pads, conv.in_h, conv.in_w
                );
            }
        }
    }
}
