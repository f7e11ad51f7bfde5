//! tapmap's own inference engine for small feed-forward CNNs such as the paper's: the ONNX
//! graph is read once ([`onnx`]), its shapes worked out for one input, constant sub-graphs
//! folded, convolution weights repacked, and each inference is then a fixed list of steps with
//! no allocation of graph structure and no dispatch beyond one match per node.
//!
//! Convolutions run channels-last: an output pixel's channels are one contiguous run, so every
//! multiply-add of the inner loop is an axpy over output channels. On x86-64 with AVX-512 or
//! AVX2 and FMA that loop is written in explicit fused multiply-adds ([`fma`]); elsewhere it
//! is plain Rust that the compiler vectorises for the CPU's widest vectors, chosen at run
//! time.
//!
//! What it runs: Conv (any stride, padding and dilation, one group), MaxPool, AveragePool and
//! GlobalAveragePool, Relu, LeakyRelu, BatchNormalization, Add/Sub/Mul/Div with numpy
//! broadcasting, MatMul and Gemm with constant weights, Reshape, Flatten, Softmax over the last
//! axis, Identity, Dropout and Constant: what `tapmap train` exports and the usual layers of an
//! audio CNN. A graph with anything else is refused when it is loaded, with the operator named,
//! and runs on tract or ONNX Runtime instead. `tests.rs` checks it against tract on the shipped
//! model and on random networks, `kernel_tests.rs` each convolution kernel the CPU can run
//! against the definition; `tools/tap_speed.py` checks it against ONNX Runtime.

#[cfg(target_arch = "x86_64")]
mod fma;
mod onnx;
pub mod weights;

use std::collections::HashMap;

use onnx::{AttributeProto, NodeProto, TensorData};
use tapmap_audio::kernels::axpy;

/// A dense f32 tensor, row-major.
#[derive(Debug, Clone, PartialEq)]
struct Tensor {
    shape: Vec<usize>,
    data: Vec<f32>,
}

impl Tensor {
    fn new(shape: Vec<usize>, data: Vec<f32>) -> Self {
        debug_assert_eq!(shape.iter().product::<usize>(), data.len());
        Self { shape, data }
    }
}

/// Where a step reads a value: a slot written by an earlier step, or a constant.
#[derive(Debug, Clone, Copy)]
enum Value {
    Slot(usize),
    Constant(usize),
}

#[derive(Debug, Clone, Copy, PartialEq)]
enum Arithmetic {
    Add,
    Sub,
    Mul,
    Div,
}

impl Arithmetic {
    fn apply(self, a: f32, b: f32) -> f32 {
        match self {
            Self::Add => a + b,
            Self::Sub => a - b,
            Self::Mul => a * b,
            Self::Div => a / b,
        }
    }
}

#[derive(Debug)]
struct Conv {
    c_in: usize,
    c_out: usize,
    in_h: usize,
    in_w: usize,
    kernel: [usize; 2],
    stride: [usize; 2],
    dilation: [usize; 2],
    /// top, left, bottom, right.
    pads: [usize; 4],
    out_h: usize,
    out_w: usize,
    /// `[kh][kw][c_in][c_out]`, c_out rounded up to whole channel blocks (zeros).
    weights: Vec<f32>,
    /// c_out biases, then zeros to the whole channel blocks.
    bias: Vec<f32>,
}

#[derive(Debug, Clone, Copy, PartialEq)]
enum PoolKind {
    Max,
    /// Padding excluded from the mean (ONNX's `count_include_pad = 0`).
    Average,
}

#[derive(Debug)]
struct Pool {
    kind: PoolKind,
    channels: usize,
    in_h: usize,
    in_w: usize,
    kernel: [usize; 2],
    stride: [usize; 2],
    pads: [usize; 4],
    out_h: usize,
    out_w: usize,
}

#[derive(Debug)]
enum Op {
    Binary {
        kind: Arithmetic,
        a: Value,
        b: Value,
        /// For each output element, the index into `a` and into `b` (broadcasting).
        a_index: Vec<u32>,
        b_index: Vec<u32>,
        same_shape: bool,
    },
    Conv(Box<Conv>),
    Pool(Pool),
    GlobalAveragePool {
        channels: usize,
        pixels: usize,
    },
    Relu,
    LeakyRelu(f32),
    /// Per channel (axis 1): `x * scale + shift`.
    ChannelAffine {
        scale: Vec<f32>,
        shift: Vec<f32>,
        pixels: usize,
    },
    /// `[m, k] × [k, n]` (+ `[n]` bias, broadcast over rows), weights constant.
    Dense {
        m: usize,
        k: usize,
        n: usize,
        /// `[k][n]`.
        weights: Vec<f32>,
        bias: Option<Vec<f32>>,
    },
    /// The data unchanged under a new shape.
    Reshape,
    Softmax {
        width: usize,
    },
}

#[derive(Debug)]
struct Step {
    op: Op,
    input: Value,
    output: usize,
    shape: Vec<usize>,
}

/// The slot the network's input is in (the compiler starts numbering after it).
const INPUT_SLOT: usize = 0;

/// A compiled network: one input of a fixed shape, one output.
#[derive(Debug)]
pub struct Network {
    input_shape: Vec<usize>,
    output: Value,
    output_shape: Vec<usize>,
    constants: Vec<Tensor>,
    steps: Vec<Step>,
    slots: usize,
}

/// What the compiler knows of a value: its shape, and its data when it is a constant.
#[derive(Debug, Clone)]
struct Known {
    value: Value,
    shape: Vec<usize>,
}

struct Compiler {
    names: HashMap<String, Known>,
    /// Integer constants (shapes), by name.
    ints: HashMap<String, Vec<i64>>,
    constants: Vec<Tensor>,
    steps: Vec<Step>,
    slots: usize,
}

fn attribute<'a>(node: &'a NodeProto, name: &str) -> Option<&'a AttributeProto> {
    node.attribute.iter().find(|a| a.name == name)
}

fn ints_attribute(node: &NodeProto, name: &str) -> Option<Vec<i64>> {
    attribute(node, name).map(|a| a.ints.clone())
}

fn int_attribute(node: &NodeProto, name: &str, default: i64) -> i64 {
    attribute(node, name).map_or(default, |a| a.i)
}

fn float_attribute(node: &NodeProto, name: &str, default: f32) -> f32 {
    attribute(node, name).map_or(default, |a| a.f)
}

fn to_usizes(values: &[i64], what: &str) -> Result<Vec<usize>, String> {
    values
        .iter()
        .map(|&v| usize::try_from(v).map_err(|_| format!("{what} {v} is negative")))
        .collect()
}

/// The most elements a tensor of the network may have (64 MiB of f32; the paper's CNN's
/// largest is under 60 000): a crafted file cannot make the compiler allocate beyond it.
const MAX_TENSOR_ELEMENTS: usize = 1 << 24;

/// The elements of `shape`, refused past [`MAX_TENSOR_ELEMENTS`] (or an overflow).
fn element_count(shape: &[usize]) -> Result<usize, String> {
    shape
        .iter()
        .try_fold(1usize, |total, &d| total.checked_mul(d))
        .filter(|&total| total <= MAX_TENSOR_ELEMENTS)
        .ok_or_else(|| {
            format!("a tensor of shape {shape:?} is larger than the engine takes ({MAX_TENSOR_ELEMENTS} elements)")
        })
}

/// numpy's broadcast of two shapes.
fn broadcast_shape(a: &[usize], b: &[usize]) -> Result<Vec<usize>, String> {
    let shape = broadcast_shape_unchecked(a, b)?;
    element_count(&shape)?;
    Ok(shape)
}

fn broadcast_shape_unchecked(a: &[usize], b: &[usize]) -> Result<Vec<usize>, String> {
    let rank = a.len().max(b.len());
    let dim = |s: &[usize], i: usize| {
        if i + s.len() >= rank {
            s[i + s.len() - rank]
        } else {
            1
        }
    };
    (0..rank)
        .map(|i| match (dim(a, i), dim(b, i)) {
            (x, y) if x == y => Ok(x),
            (1, y) => Ok(y),
            (x, 1) => Ok(x),
            (x, y) => Err(format!(
                "shapes {a:?} and {b:?} do not broadcast ({x} vs {y})"
            )),
        })
        .collect()
}

/// For each element of `out`, the flat index of the element of `shape` broadcast onto it.
fn broadcast_index(shape: &[usize], out: &[usize]) -> Vec<u32> {
    let rank = out.len();
    let padded: Vec<usize> = std::iter::repeat_n(1, rank - shape.len())
        .chain(shape.iter().copied())
        .collect();
    let mut strides = vec![0usize; rank];
    let mut stride = 1;
    for i in (0..rank).rev() {
        strides[i] = if padded[i] == 1 { 0 } else { stride };
        stride *= padded[i];
    }
    let total: usize = out.iter().product();
    let mut index = Vec::with_capacity(total);
    let mut position = vec![0usize; rank];
    for _ in 0..total {
        index.push(
            position
                .iter()
                .zip(&strides)
                .map(|(p, s)| p * s)
                .sum::<usize>() as u32,
        );
        for i in (0..rank).rev() {
            position[i] += 1;
            if position[i] < out[i] {
                break;
            }
            position[i] = 0;
        }
    }
    index
}

fn pair(values: Option<Vec<i64>>, default: usize, what: &str) -> Result<[usize; 2], String> {
    match values {
        None => Ok([default; 2]),
        Some(v) if v.len() == 2 => {
            let v = to_usizes(&v, what)?;
            if v.contains(&0) && default > 0 {
                return Err(format!("{what} {v:?}: zero"));
            }
            Ok([v[0], v[1]])
        }
        Some(v) => Err(format!("{what} {v:?}: only 2-D (two values) is supported")),
    }
}

fn pads(node: &NodeProto) -> Result<[usize; 4], String> {
    if let Some(auto_pad) = attribute(node, "auto_pad") {
        if !auto_pad.s.is_empty() && auto_pad.s != b"NOTSET" && auto_pad.s != b"VALID" {
            return Err(format!(
                "auto_pad {} is not supported",
                String::from_utf8_lossy(&auto_pad.s)
            ));
        }
    }
    match ints_attribute(node, "pads") {
        None => Ok([0; 4]),
        Some(v) if v.len() == 4 => {
            let v = to_usizes(&v, "pad")?;
            Ok([v[0], v[1], v[2], v[3]])
        }
        Some(v) => Err(format!("pads {v:?}: only 2-D (four values) is supported")),
    }
}

/// Output length of a window sliding over `length` (ONNX's floor formula).
fn windows(length: usize, pad: usize, extent: usize, stride: usize) -> Result<usize, String> {
    let span = length + pad;
    if span < extent {
        return Err(format!("a window of {extent} does not fit {span}"));
    }
    Ok((span - extent) / stride + 1)
}

impl Compiler {
    fn known(&self, name: &str) -> Result<Known, String> {
        self.names
            .get(name)
            .cloned()
            .ok_or_else(|| format!("value {name:?} is used before it is made"))
    }

    fn constant(&self, name: &str) -> Result<&Tensor, String> {
        match self.names.get(name).map(|k| k.value) {
            Some(Value::Constant(index)) => Ok(&self.constants[index]),
            _ => Err(format!("{name:?} must be a constant (an initialiser)")),
        }
    }

    fn add_constant(&mut self, name: &str, tensor: Tensor) {
        let index = self.constants.len();
        let shape = tensor.shape.clone();
        self.constants.push(tensor);
        self.names.insert(
            name.to_string(),
            Known {
                value: Value::Constant(index),
                shape,
            },
        );
    }

    fn input_of<'n>(&self, node: &'n NodeProto, index: usize) -> Result<&'n str, String> {
        node.input
            .get(index)
            .map(String::as_str)
            .filter(|name| !name.is_empty())
            .ok_or_else(|| format!("input {index} is missing"))
    }

    /// Adds a step from `input` to the node's first output.
    fn push(
        &mut self,
        node: &NodeProto,
        op: Op,
        input: Value,
        shape: Vec<usize>,
    ) -> Result<(), String> {
        element_count(&shape)?;
        let output = self.slots;
        self.slots += 1;
        let name = node.output.first().ok_or("the node has no output")?;
        self.names.insert(
            name.clone(),
            Known {
                value: Value::Slot(output),
                shape: shape.clone(),
            },
        );
        self.steps.push(Step {
            op,
            input,
            output,
            shape,
        });
        // A step on constants only is computed now (shapes, reshaped biases).
        if let Value::Constant(_) = input {
            let only_constants = match &self.steps.last().map(|s| &s.op) {
                Some(Op::Binary { b, .. }) => matches!(b, Value::Constant(_)),
                _ => true,
            };
            if only_constants {
                let step = self.steps.pop().ok_or("no step")?;
                let slots = vec![None; self.slots];
                let tensor = run_step(&step, &self.constants, &slots)?;
                self.add_constant(name, tensor);
            }
        }
        Ok(())
    }

    fn node(&mut self, node: &NodeProto) -> Result<(), String> {
        if !node.domain.is_empty() && node.domain != "ai.onnx" {
            return Err(format!("operator domain {:?}", node.domain));
        }
        let op = node.op_type.as_str();
        match op {
            "Constant" => {
                let name = node.output.first().ok_or("no output")?;
                let tensor = attribute(node, "value")
                    .and_then(|a| a.t.as_ref())
                    .ok_or("a Constant without a tensor value")?;
                match tensor.data()? {
                    TensorData::Float(data) => {
                        let shape = tensor.shape()?;
                        self.add_constant(name, Tensor::new(shape, data));
                    }
                    TensorData::Int(data) => {
                        self.ints.insert(name.clone(), data);
                    }
                }
                Ok(())
            }
            "Identity" | "Dropout" => {
                let input = self.input_of(node, 0)?.to_string();
                let output = node.output.first().ok_or("no output")?.clone();
                if let Some(ints) = self.ints.get(&input).cloned() {
                    self.ints.insert(output, ints);
                } else {
                    let known = self.known(&input)?;
                    self.names.insert(output, known);
                }
                Ok(())
            }
            "Add" | "Sub" | "Mul" | "Div" => {
                let kind = match op {
                    "Add" => Arithmetic::Add,
                    "Sub" => Arithmetic::Sub,
                    "Mul" => Arithmetic::Mul,
                    _ => Arithmetic::Div,
                };
                let a = self.known(self.input_of(node, 0)?)?;
                let b = self.known(self.input_of(node, 1)?)?;
                let shape = broadcast_shape(&a.shape, &b.shape)?;
                // The step's input is a non-constant side (when there is one), so that a
                // step on two constants is folded.
                let input = match (a.value, b.value) {
                    (Value::Constant(_), Value::Slot(_)) => b.value,
                    _ => a.value,
                };
                let op = Op::Binary {
                    kind,
                    a: a.value,
                    b: b.value,
                    a_index: broadcast_index(&a.shape, &shape),
                    b_index: broadcast_index(&b.shape, &shape),
                    same_shape: a.shape == shape && b.shape == shape,
                };
                self.push(node, op, input, shape)
            }
            "Relu" | "LeakyRelu" => {
                let x = self.known(self.input_of(node, 0)?)?;
                let op = if op == "Relu" {
                    Op::Relu
                } else {
                    Op::LeakyRelu(float_attribute(node, "alpha", 0.01))
                };
                self.push(node, op, x.value, x.shape)
            }
            "Conv" => self.conv(node),
            "MaxPool" | "AveragePool" => self.pool(node),
            "GlobalAveragePool" => {
                let x = self.known(self.input_of(node, 0)?)?;
                let [n, c, h, w] = four(&x.shape)?;
                if n != 1 {
                    return Err("a batch dimension other than 1".into());
                }
                let op = Op::GlobalAveragePool {
                    channels: c,
                    pixels: h * w,
                };
                self.push(node, op, x.value, vec![n, c, 1, 1])
            }
            "BatchNormalization" => {
                let x = self.known(self.input_of(node, 0)?)?;
                if x.shape.len() < 2 {
                    return Err(format!("input of shape {:?}", x.shape));
                }
                let channels = x.shape[1];
                let epsilon = float_attribute(node, "epsilon", 1e-5);
                let get = |i: usize| -> Result<Vec<f32>, String> {
                    let t = self.constant(self.input_of(node, i)?)?;
                    if t.data.len() != channels {
                        return Err(format!("{} values for {channels} channels", t.data.len()));
                    }
                    Ok(t.data.clone())
                };
                let (gamma, beta, mean, var) = (get(1)?, get(2)?, get(3)?, get(4)?);
                let scale: Vec<f32> = gamma
                    .iter()
                    .zip(&var)
                    .map(|(g, v)| g / (v + epsilon).sqrt())
                    .collect();
                let shift = beta
                    .iter()
                    .zip(&mean)
                    .zip(&scale)
                    .map(|((b, m), s)| b - m * s)
                    .collect();
                let pixels = x.shape[2..].iter().product();
                let op = Op::ChannelAffine {
                    scale,
                    shift,
                    pixels,
                };
                self.push(node, op, x.value, x.shape)
            }
            "Reshape" | "Flatten" => {
                let x = self.known(self.input_of(node, 0)?)?;
                let total: usize = x.shape.iter().product();
                let shape = if op == "Flatten" {
                    let axis = int_attribute(node, "axis", 1);
                    let axis = if axis < 0 {
                        axis + x.shape.len() as i64
                    } else {
                        axis
                    };
                    let axis = usize::try_from(axis)
                        .ok()
                        .filter(|&a| a <= x.shape.len())
                        .ok_or_else(|| format!("Flatten axis {axis}"))?;
                    let outer: usize = x.shape[..axis].iter().product();
                    vec![outer, total / outer.max(1)]
                } else {
                    let name = self.input_of(node, 1)?;
                    let wanted = self
                        .ints
                        .get(name)
                        .ok_or_else(|| format!("Reshape's shape {name:?} must be a constant"))?;
                    reshape(&x.shape, wanted)?
                };
                if shape.iter().product::<usize>() != total {
                    return Err(format!("cannot reshape {:?} to {shape:?}", x.shape));
                }
                self.push(node, Op::Reshape, x.value, shape)
            }
            "MatMul" | "Gemm" => self.dense(node),
            "Softmax" => {
                let x = self.known(self.input_of(node, 0)?)?;
                let axis = int_attribute(node, "axis", -1);
                let last = x.shape.len() as i64 - 1;
                if axis != -1 && axis != last {
                    return Err(format!("Softmax over axis {axis} (only the last)"));
                }
                let width = *x
                    .shape
                    .last()
                    .filter(|&&w| w > 0)
                    .ok_or("Softmax of nothing")?;
                self.push(node, Op::Softmax { width }, x.value, x.shape)
            }
            other => Err(format!("operator {other} is not in tapmap's own engine")),
        }
    }

    fn conv(&mut self, node: &NodeProto) -> Result<(), String> {
        let x = self.known(self.input_of(node, 0)?)?;
        let [n, c_in, in_h, in_w] = four(&x.shape)?;
        if n != 1 {
            return Err("a batch dimension other than 1".into());
        }
        if int_attribute(node, "group", 1) != 1 {
            return Err("grouped convolution".into());
        }
        let weight = self.constant(self.input_of(node, 1)?)?.clone();
        let [c_out, w_in, kh, kw] = four(&weight.shape)?;
        if [c_in, c_out, kh, kw].contains(&0) {
            return Err(format!(
                "weights {:?} for an input {:?}",
                weight.shape, x.shape
            ));
        }
        if w_in != c_in {
            return Err(format!(
                "weights for {w_in} input channels, input has {c_in}"
            ));
        }
        if let Some(kernel) = ints_attribute(node, "kernel_shape") {
            if to_usizes(&kernel, "kernel")? != [kh, kw] {
                return Err(format!(
                    "kernel_shape {kernel:?} and weights {:?} disagree",
                    weight.shape
                ));
            }
        }
        let bias = match node.input.get(2).filter(|n| !n.is_empty()) {
            Some(name) => {
                let bias = self.constant(name)?;
                if bias.data.len() != c_out {
                    return Err(format!("{} biases for {c_out} channels", bias.data.len()));
                }
                bias.data.clone()
            }
            None => vec![0.0; c_out],
        };
        let stride = pair(ints_attribute(node, "strides"), 1, "stride")?;
        let dilation = pair(ints_attribute(node, "dilations"), 1, "dilation")?;
        let pads = pads(node)?;
        let extent = |k: usize, d: usize| d * (k - 1) + 1;
        let out_h = windows(in_h, pads[0] + pads[2], extent(kh, dilation[0]), stride[0])?;
        let out_w = windows(in_w, pads[1] + pads[3], extent(kw, dilation[1]), stride[1])?;
        // `[kh][kw][c_in][c_out]`, c_out rounded up to whole channel blocks with zeros.
        let c_out_padded = c_out.div_ceil(CHANNEL_BLOCK) * CHANNEL_BLOCK;
        let mut packed = vec![0.0f32; kh * kw * c_in * c_out_padded];
        for co in 0..c_out {
            for ci in 0..c_in {
                for ky in 0..kh {
                    for kx in 0..kw {
                        packed[((ky * kw + kx) * c_in + ci) * c_out_padded + co] =
                            weight.data[((co * c_in + ci) * kh + ky) * kw + kx];
                    }
                }
            }
        }
        let mut bias = bias;
        bias.resize(c_out_padded, 0.0);
        let conv = Conv {
            c_in,
            c_out,
            in_h,
            in_w,
            kernel: [kh, kw],
            stride,
            dilation,
            pads,
            out_h,
            out_w,
            weights: packed,
            bias,
        };
        self.push(
            node,
            Op::Conv(Box::new(conv)),
            x.value,
            vec![1, c_out, out_h, out_w],
        )
    }

    fn pool(&mut self, node: &NodeProto) -> Result<(), String> {
        let x = self.known(self.input_of(node, 0)?)?;
        let [n, channels, in_h, in_w] = four(&x.shape)?;
        if n != 1 {
            return Err("a batch dimension other than 1".into());
        }
        let kind = if node.op_type == "MaxPool" {
            PoolKind::Max
        } else {
            if int_attribute(node, "count_include_pad", 0) != 0 {
                return Err("count_include_pad".into());
            }
            PoolKind::Average
        };
        if int_attribute(node, "ceil_mode", 0) != 0 {
            return Err("ceil_mode".into());
        }
        if node.output.len() > 1 && node.output[1..].iter().any(|o| !o.is_empty()) {
            return Err("MaxPool's indices output".into());
        }
        let kernel = pair(ints_attribute(node, "kernel_shape"), 0, "kernel")?;
        if kernel.contains(&0) {
            return Err("no kernel_shape".into());
        }
        let stride = pair(ints_attribute(node, "strides"), 1, "stride")?;
        if pair(ints_attribute(node, "dilations"), 1, "dilation")? != [1, 1] {
            return Err("dilated pooling".into());
        }
        let pads = pads(node)?;
        let out_h = windows(in_h, pads[0] + pads[2], kernel[0], stride[0])?;
        let out_w = windows(in_w, pads[1] + pads[3], kernel[1], stride[1])?;
        let pool = Pool {
            kind,
            channels,
            in_h,
            in_w,
            kernel,
            stride,
            pads,
            out_h,
            out_w,
        };
        self.push(
            node,
            Op::Pool(pool),
            x.value,
            vec![1, channels, out_h, out_w],
        )
    }

    fn dense(&mut self, node: &NodeProto) -> Result<(), String> {
        let x = self.known(self.input_of(node, 0)?)?;
        let gemm = node.op_type == "Gemm";
        if x.shape.len() != 2 {
            return Err(format!("{} of a {}-D input", node.op_type, x.shape.len()));
        }
        let b = self.constant(self.input_of(node, 1)?)?;
        let (k, n, weights) = dense_matrix(node, b)?;
        let m = x.shape[0];
        if x.shape[1] != k {
            return Err(format!("{:?} × {:?}", x.shape, b.shape));
        }
        let bias = match node.input.get(2).filter(|name| gemm && !name.is_empty()) {
            Some(name) => {
                let c = self.constant(name)?;
                let beta = float_attribute(node, "beta", 1.0);
                let bias: Vec<f32> = match c.data.len() {
                    1 => vec![c.data[0] * beta; n],
                    len if len == n && c.shape.iter().rev().skip(1).all(|&d| d == 1) => {
                        c.data.iter().map(|v| v * beta).collect()
                    }
                    _ => return Err(format!("Gemm's C of shape {:?}", c.shape)),
                };
                Some(bias)
            }
            None => None,
        };
        let op = Op::Dense {
            m,
            k,
            n,
            weights,
            bias,
        };
        self.push(node, op, x.value, vec![m, n])
    }
}

/// MatMul's or Gemm's constant B as `[k, n]` row-major (`transB` undone, `alpha` applied).
fn dense_matrix(node: &NodeProto, b: &Tensor) -> Result<(usize, usize, Vec<f32>), String> {
    let gemm = node.op_type == "Gemm";
    if gemm && int_attribute(node, "transA", 0) != 0 {
        return Err("Gemm with transA".into());
    }
    let [b_rows, b_cols] = match b.shape[..] {
        [r, c] => [r, c],
        _ => return Err(format!("weights of shape {:?}", b.shape)),
    };
    let trans_b = gemm && int_attribute(node, "transB", 0) != 0;
    let (k, n) = if trans_b {
        (b_cols, b_rows)
    } else {
        (b_rows, b_cols)
    };
    if k == 0 || n == 0 {
        return Err(format!("weights of shape {:?}", b.shape));
    }
    let alpha = if gemm {
        float_attribute(node, "alpha", 1.0)
    } else {
        1.0
    };
    let mut weights = vec![0.0f32; k * n];
    for row in 0..k {
        for col in 0..n {
            let value = if trans_b {
                b.data[col * k + row]
            } else {
                b.data[row * n + col]
            };
            weights[row * n + col] = alpha * value;
        }
    }
    Ok((k, n, weights))
}

fn four(shape: &[usize]) -> Result<[usize; 4], String> {
    match shape {
        &[a, b, c, d] => Ok([a, b, c, d]),
        _ => Err(format!(
            "an input of shape {shape:?} (expected N × C × H × W)"
        )),
    }
}

/// ONNX Reshape's target: 0 keeps the input's dimension, −1 takes what is left.
fn reshape(input: &[usize], wanted: &[i64]) -> Result<Vec<usize>, String> {
    let total = element_count(input)?;
    let mut shape = Vec::with_capacity(wanted.len());
    let mut infer = None;
    for (i, &d) in wanted.iter().enumerate() {
        match d {
            0 => shape.push(*input.get(i).ok_or("Reshape's 0 past the input's rank")?),
            -1 if infer.is_none() => {
                infer = Some(i);
                shape.push(1);
            }
            d if d > 0 => shape.push(d as usize),
            d => return Err(format!("Reshape dimension {d}")),
        }
    }
    let known = element_count(&shape)?;
    if let Some(i) = infer {
        if known == 0 || !total.is_multiple_of(known) {
            return Err(format!("cannot reshape {input:?} to {wanted:?}"));
        }
        shape[i] = total / known;
    } else if known != total {
        return Err(format!(
            "cannot reshape {input:?} ({total} elements) to {wanted:?}"
        ));
    }
    Ok(shape)
}

impl Network {
    /// Compiles an ONNX model for inputs of `input_shape` (N = 1).
    pub fn from_onnx(bytes: &[u8], input_shape: &[usize]) -> Result<Self, String> {
        let model = onnx::decode_model(bytes)?;
        let graph = model.graph.ok_or("the model has no graph")?;
        let mut compiler = Compiler {
            names: HashMap::new(),
            ints: HashMap::new(),
            constants: Vec::new(),
            steps: Vec::new(),
            slots: 1,
        };
        for tensor in &graph.initializer {
            match tensor.data()? {
                TensorData::Float(data) => {
                    compiler.add_constant(&tensor.name, Tensor::new(tensor.shape()?, data))
                }
                TensorData::Int(data) => {
                    compiler.ints.insert(tensor.name.clone(), data);
                }
            }
        }
        let inputs: Vec<&str> = graph
            .input
            .iter()
            .map(|i| i.name.as_str())
            .filter(|name| {
                !compiler.names.contains_key(*name) && !compiler.ints.contains_key(*name)
            })
            .collect();
        let [input_name] = inputs[..] else {
            return Err(format!(
                "{} graph inputs; the engine takes one",
                inputs.len()
            ));
        };
        compiler.names.insert(
            input_name.to_string(),
            Known {
                value: Value::Slot(INPUT_SLOT),
                shape: input_shape.to_vec(),
            },
        );
        for node in &graph.node {
            compiler
                .node(node)
                .map_err(|reason| format!("node {:?} ({}): {reason}", node.name, node.op_type))?;
        }
        let [output] = &graph.output[..] else {
            return Err(format!(
                "{} graph outputs; the engine takes one",
                graph.output.len()
            ));
        };
        let output = compiler.known(&output.name)?;
        Ok(Self {
            input_shape: input_shape.to_vec(),
            output: output.value,
            output_shape: output.shape,
            constants: compiler.constants,
            steps: compiler.steps,
            slots: compiler.slots,
        })
    }

    pub fn input_shape(&self) -> &[usize] {
        &self.input_shape
    }

    pub fn output_shape(&self) -> &[usize] {
        &self.output_shape
    }

    /// Runs the network on one input of [`Network::input_shape`].
    pub fn run(&self, input: &[f32]) -> Result<Vec<f32>, String> {
        let expected: usize = self.input_shape.iter().product();
        if input.len() != expected {
            return Err(format!(
                "{} input values, the network takes {:?}",
                input.len(),
                self.input_shape
            ));
        }
        let mut slots: Vec<Option<Tensor>> = vec![None; self.slots];
        slots[INPUT_SLOT] = Some(Tensor::new(self.input_shape.clone(), input.to_vec()));
        for step in &self.steps {
            let tensor = run_step(step, &self.constants, &slots)?;
            slots[step.output] = Some(tensor);
        }
        let output = match self.output {
            Value::Constant(index) => &self.constants[index],
            Value::Slot(slot) => slots[slot].as_ref().ok_or("the output was never made")?,
        };
        Ok(output.data.clone())
    }
}

fn read<'a>(
    value: Value,
    constants: &'a [Tensor],
    slots: &'a [Option<Tensor>],
) -> Result<&'a Tensor, String> {
    match value {
        Value::Constant(index) => Ok(&constants[index]),
        Value::Slot(slot) => slots[slot]
            .as_ref()
            .ok_or_else(|| "a value read before it is made".into()),
    }
}

/// One step's output.
fn run_step(step: &Step, constants: &[Tensor], slots: &[Option<Tensor>]) -> Result<Tensor, String> {
    let shape = step.shape.clone();
    let x = read(step.input, constants, slots)?;
    Ok(match &step.op {
        Op::Binary {
            kind,
            a,
            b,
            a_index,
            b_index,
            same_shape,
        } => {
            let (a, b) = (read(*a, constants, slots)?, read(*b, constants, slots)?);
            let data = if *same_shape {
                a.data
                    .iter()
                    .zip(&b.data)
                    .map(|(x, y)| kind.apply(*x, *y))
                    .collect()
            } else {
                a_index
                    .iter()
                    .zip(b_index)
                    .map(|(&i, &j)| kind.apply(a.data[i as usize], b.data[j as usize]))
                    .collect()
            };
            Tensor::new(shape, data)
        }
        Op::Conv(conv) => Tensor::new(shape, convolve(conv, &x.data)),
        Op::Pool(pool) => Tensor::new(shape, pool_2d(pool, &x.data)),
        Op::GlobalAveragePool { channels, pixels } => {
            let data = (0..*channels)
                .map(|c| x.data[c * pixels..(c + 1) * pixels].iter().sum::<f32>() / *pixels as f32)
                .collect();
            Tensor::new(shape, data)
        }
        // A comparison, not `f32::max` (whose NaN rule keeps it from vectorising): the same
        // value for every input, NaN included (0).
        Op::Relu => Tensor::new(
            shape,
            x.data
                .iter()
                .map(|&v| if v > 0.0 { v } else { 0.0 })
                .collect(),
        ),
        Op::LeakyRelu(alpha) => Tensor::new(
            shape,
            x.data
                .iter()
                .map(|&v| if v < 0.0 { alpha * v } else { v })
                .collect(),
        ),
        Op::ChannelAffine {
            scale,
            shift,
            pixels,
        } => {
            let mut data = x.data.clone();
            for (index, value) in data.iter_mut().enumerate() {
                let c = (index / (*pixels).max(1)) % scale.len();
                *value = *value * scale[c] + shift[c];
            }
            Tensor::new(shape, data)
        }
        Op::Dense {
            m,
            k,
            n,
            weights,
            bias,
        } => {
            let mut data = vec![0.0f32; m * n];
            for (row, out) in data.chunks_exact_mut(*n).enumerate() {
                if let Some(bias) = bias {
                    out.copy_from_slice(bias);
                }
                for (i, w) in weights.chunks_exact(*n).enumerate().take(*k) {
                    axpy(out, x.data[row * k + i], w);
                }
            }
            Tensor::new(shape, data)
        }
        Op::Reshape => Tensor::new(shape, x.data.clone()),
        Op::Softmax { width } => {
            let mut data = x.data.clone();
            for row in data.chunks_exact_mut(*width) {
                let max = row.iter().copied().fold(f32::NEG_INFINITY, f32::max);
                let mut sum = 0.0;
                for v in row.iter_mut() {
                    *v = (*v - max).exp();
                    sum += *v;
                }
                for v in row.iter_mut() {
                    *v /= sum;
                }
            }
            Tensor::new(shape, data)
        }
    })
}

/// Output channels computed together (one 512-bit or two 256-bit registers).
const CHANNEL_BLOCK: usize = 16;
/// Output pixels computed together by the portable kernel: independent accumulators, which
/// hide the adds' latency and share each weight load.
const PIXEL_BLOCK: usize = 4;

/// A convolution, NCHW in and out, computed channels-last: for a block of output pixels and
/// output channels, the accumulators stay in registers over the whole kernel. On x86-64 with
/// AVX-512 or AVX2 and FMA, the kernels of [`fma`] (fused multiply-adds, explicit vectors);
/// elsewhere the portable one.
fn convolve(conv: &Conv, input: &[f32]) -> Vec<f32> {
    convolve_with(Kernel::best(), conv, input)
}

/// Which loop computes a convolution.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Kernel {
    /// Plain Rust, vectorised by the compiler for the widest vectors the CPU has.
    Portable,
    /// 8 pixels × 16 channels in eight 512-bit accumulators.
    #[cfg(target_arch = "x86_64")]
    Avx512,
    /// 4 pixels × 16 channels in eight 256-bit accumulators.
    #[cfg(target_arch = "x86_64")]
    Avx2Fma,
}

impl Kernel {
    /// Every kernel this build has, the fastest first.
    const ALL: &[Kernel] = &[
        #[cfg(target_arch = "x86_64")]
        Kernel::Avx512,
        #[cfg(target_arch = "x86_64")]
        Kernel::Avx2Fma,
        Kernel::Portable,
    ];

    /// Whether this CPU has the instructions the kernel is compiled for.
    fn runs_here(self) -> bool {
        match self {
            Kernel::Portable => true,
            #[cfg(target_arch = "x86_64")]
            Kernel::Avx512 => std::arch::is_x86_feature_detected!("avx512f"),
            #[cfg(target_arch = "x86_64")]
            Kernel::Avx2Fma => {
                std::arch::is_x86_feature_detected!("avx2")
                    && std::arch::is_x86_feature_detected!("fma")
            }
        }
    }

    fn best() -> Self {
        Kernel::ALL
            .iter()
            .copied()
            .find(|kernel| kernel.runs_here())
            .unwrap_or(Kernel::Portable)
    }
}

/// The input channels-last (`[y][x][c_in]`), with its zero padding, and its padded width.
fn pad_channels_last(conv: &Conv, input: &[f32]) -> (Vec<f32>, usize) {
    let Conv {
        c_in,
        in_h,
        in_w,
        pads: [top, left, bottom, right],
        ..
    } = *conv;
    let (padded_h, padded_w) = (in_h + top + bottom, in_w + left + right);
    let mut padded = vec![0.0f32; padded_h * padded_w * c_in];
    for c in 0..c_in {
        for y in 0..in_h {
            let row = &input[(c * in_h + y) * in_w..][..in_w];
            for (x, &v) in row.iter().enumerate() {
                padded[((y + top) * padded_w + x + left) * c_in + c] = v;
            }
        }
    }
    (padded, padded_w)
}

fn convolve_with(kernel: Kernel, conv: &Conv, input: &[f32]) -> Vec<f32> {
    let (padded, padded_w) = pad_channels_last(conv, input);
    let mut out = vec![0.0f32; conv.c_out * conv.out_h * conv.out_w];
    // A kernel this CPU cannot run is never run: the portable one stands in.
    let kernel = if kernel.runs_here() {
        kernel
    } else {
        Kernel::Portable
    };
    match kernel {
        Kernel::Portable => convolve_portable(conv, &padded, padded_w, &mut out),
        // SAFETY: the CPU has the features these are compiled for (`runs_here`, just above).
        #[cfg(target_arch = "x86_64")]
        Kernel::Avx512 => unsafe { fma::convolve_avx512(conv, &padded, padded_w, &mut out) },
        #[cfg(target_arch = "x86_64")]
        Kernel::Avx2Fma => unsafe { fma::convolve_avx2(conv, &padded, padded_w, &mut out) },
    }
    out
}

#[multiversion::multiversion(targets(
    "x86_64+avx512f+avx512vl+avx2+fma",
    "x86_64+avx2+fma",
    "aarch64+neon"
))]
fn convolve_portable(conv: &Conv, padded: &[f32], padded_w: usize, out: &mut [f32]) {
    let Conv {
        c_in,
        c_out,
        kernel: [kh, kw],
        stride: [sy, sx],
        dilation: [dy, dx],
        out_h,
        out_w,
        ref weights,
        ref bias,
        ..
    } = *conv;
    let blocks = c_out.div_ceil(CHANNEL_BLOCK);
    let c_out_padded = blocks * CHANNEL_BLOCK;
    for oy in 0..out_h {
        for ox0 in (0..out_w).step_by(PIXEL_BLOCK) {
            let pixels = (out_w - ox0).min(PIXEL_BLOCK);
            // The block's pixels (the last valid one repeated past the row's end).
            let columns: [usize; PIXEL_BLOCK] =
                std::array::from_fn(|p| (ox0 + p.min(pixels - 1)) * sx);
            for block in 0..blocks {
                let co0 = block * CHANNEL_BLOCK;
                let mut acc = [[0.0f32; CHANNEL_BLOCK]; PIXEL_BLOCK];
                for row in &mut acc {
                    row.copy_from_slice(&bias[co0..co0 + CHANNEL_BLOCK]);
                }
                for ky in 0..kh {
                    let y = oy * sy + ky * dy;
                    for kx in 0..kw {
                        let taps =
                            &weights[(ky * kw + kx) * c_in * c_out_padded..][..c_in * c_out_padded];
                        // Each pixel's input channels, as slices of exactly c_in, indexed by
                        // a channel below c_in (so the loop below needs no bounds checks).
                        let pixel = |p: usize| {
                            let start = (y * padded_w + columns[p] + kx * dx) * c_in;
                            &padded[start..start + c_in]
                        };
                        let inputs = [pixel(0), pixel(1), pixel(2), pixel(3)];
                        for ci in 0..c_in {
                            let w: &[f32; CHANNEL_BLOCK] =
                                match taps[ci * c_out_padded + co0..][..CHANNEL_BLOCK].try_into() {
                                    Ok(w) => w,
                                    Err(_) => unreachable!("a block is CHANNEL_BLOCK wide"),
                                };
                            for p in 0..PIXEL_BLOCK {
                                let v = inputs[p][ci];
                                for l in 0..CHANNEL_BLOCK {
                                    acc[p][l] += v * w[l];
                                }
                            }
                        }
                    }
                }
                store_block(conv, &acc[..pixels], co0, oy * out_w + ox0, out);
            }
        }
    }
}

/// A block's accumulators (one row of CHANNEL_BLOCK channels per pixel, pixels side by side
/// from `first_pixel` in the output plane) into the NCHW output.
fn store_block(
    conv: &Conv,
    acc: &[[f32; CHANNEL_BLOCK]],
    co0: usize,
    first_pixel: usize,
    out: &mut [f32],
) {
    let plane = conv.out_h * conv.out_w;
    for (p, row) in acc.iter().enumerate() {
        for (l, &v) in row.iter().enumerate().take(conv.c_out - co0) {
            out[(co0 + l) * plane + first_pixel + p] = v;
        }
    }
}

fn pool_2d(pool: &Pool, input: &[f32]) -> Vec<f32> {
    let Pool {
        kind,
        channels,
        in_h,
        in_w,
        kernel: [kh, kw],
        stride: [sy, sx],
        pads,
        out_h,
        out_w,
    } = *pool;
    if pads == [0; 4] && kind == PoolKind::Max {
        return max_pool_unpadded(pool, input);
    }
    let [top, left, _, _] = pads;
    let mut out = Vec::with_capacity(channels * out_h * out_w);
    for c in 0..channels {
        let plane = &input[c * in_h * in_w..][..in_h * in_w];
        for oy in 0..out_h {
            for ox in 0..out_w {
                let (mut best, mut sum, mut count) = (f32::NEG_INFINITY, 0.0f32, 0usize);
                for ky in 0..kh {
                    let Some(y) = (oy * sy + ky).checked_sub(top).filter(|&y| y < in_h) else {
                        continue;
                    };
                    for kx in 0..kw {
                        let Some(x) = (ox * sx + kx).checked_sub(left).filter(|&x| x < in_w) else {
                            continue;
                        };
                        let v = plane[y * in_w + x];
                        best = best.max(v);
                        sum += v;
                        count += 1;
                    }
                }
                out.push(match kind {
                    PoolKind::Max => best,
                    PoolKind::Average => sum / count.max(1) as f32,
                });
            }
        }
    }
    out
}

/// Max pooling whose every window lies inside the input (no padding; `ceil_mode` is refused).
/// For each output row, the maximum of the window's input rows, column by column, is one pass
/// that vectorises; then each output takes the maximum of its window's columns, with no output
/// waiting on another's comparisons. A plain comparison, where `f32::max`'s NaN rule costs
/// several instructions: the engine's inputs are finite (features are checked before they run).
fn max_pool_unpadded(pool: &Pool, input: &[f32]) -> Vec<f32> {
    let Pool {
        channels,
        in_h,
        in_w,
        kernel: [kh, kw],
        stride: [sy, sx],
        out_h,
        out_w,
        ..
    } = *pool;
    let larger = |best: f32, v: f32| if v > best { v } else { best };
    let mut out = Vec::with_capacity(channels * out_h * out_w);
    let mut columns = vec![0.0f32; in_w];
    for c in 0..channels {
        let plane = &input[c * in_h * in_w..][..in_h * in_w];
        for oy in 0..out_h {
            let first_row = oy * sy;
            columns.copy_from_slice(&plane[first_row * in_w..][..in_w]);
            for ky in 1..kh {
                let row = &plane[(first_row + ky) * in_w..][..in_w];
                for (best, &v) in columns.iter_mut().zip(row) {
                    *best = larger(*best, v);
                }
            }
            if kw == 2 && sx == 2 {
                // The usual 2 × 2 pool: neighbouring pairs, a loop that vectorises.
                out.extend(
                    columns
                        .chunks_exact(2)
                        .take(out_w)
                        .map(|pair| larger(pair[0], pair[1])),
                );
            } else {
                out.extend((0..out_w).map(|ox| {
                    columns[ox * sx..][..kw]
                        .iter()
                        .fold(f32::NEG_INFINITY, |best, &v| larger(best, v))
                }));
            }
        }
    }
    out
}

#[cfg(test)]
mod kernel_tests;
#[cfg(all(test, feature = "tract"))]
mod tests;
