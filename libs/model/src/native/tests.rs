//! The native engine against tract (an independent ONNX engine) on networks made here with
//! every operator and attribute the engine takes, with random weights.

use prost::Message;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use super::onnx::{AttributeProto, NodeProto, TensorProto, FLOAT, INT64};
use super::Network;
use crate::{
    inference::{ort_run, ort_session},
    Backend,
};

/// A model with an opset import (which the engine ignores but tract needs).
#[derive(Clone, PartialEq, prost::Message)]
struct FullModel {
    #[prost(int64, tag = "1")]
    ir_version: i64,
    #[prost(message, repeated, tag = "8")]
    opset_import: Vec<OpsetId>,
    #[prost(message, optional, tag = "7")]
    graph: Option<FullGraph>,
}

#[derive(Clone, PartialEq, prost::Message)]
struct OpsetId {
    #[prost(string, tag = "1")]
    domain: String,
    #[prost(int64, tag = "2")]
    version: i64,
}

/// A graph whose inputs and outputs carry their types (tract wants them).
#[derive(Clone, PartialEq, prost::Message)]
struct FullGraph {
    #[prost(message, repeated, tag = "1")]
    node: Vec<NodeProto>,
    #[prost(string, tag = "2")]
    name: String,
    #[prost(message, repeated, tag = "5")]
    initializer: Vec<TensorProto>,
    #[prost(message, repeated, tag = "11")]
    input: Vec<TypedValue>,
    #[prost(message, repeated, tag = "12")]
    output: Vec<TypedValue>,
}

#[derive(Clone, PartialEq, prost::Message)]
struct TypedValue {
    #[prost(string, tag = "1")]
    name: String,
    #[prost(message, optional, tag = "2")]
    r#type: Option<TypeProto>,
}

#[derive(Clone, PartialEq, prost::Message)]
struct TypeProto {
    #[prost(message, optional, tag = "1")]
    tensor_type: Option<TensorTypeProto>,
}

#[derive(Clone, PartialEq, prost::Message)]
struct TensorTypeProto {
    #[prost(int32, tag = "1")]
    elem_type: i32,
    #[prost(message, optional, tag = "2")]
    shape: Option<ShapeProto>,
}

#[derive(Clone, PartialEq, prost::Message)]
struct ShapeProto {
    #[prost(message, repeated, tag = "1")]
    dim: Vec<Dimension>,
}

#[derive(Clone, PartialEq, prost::Message)]
struct Dimension {
    #[prost(int64, tag = "1")]
    dim_value: i64,
}

struct Builder {
    rng: ChaCha8Rng,
    nodes: Vec<NodeProto>,
    initializers: Vec<TensorProto>,
    count: usize,
}

fn ints(name: &str, values: &[i64]) -> AttributeProto {
    AttributeProto {
        name: name.into(),
        ints: values.to_vec(),
        r#type: 7,
        ..Default::default()
    }
}

fn int(name: &str, value: i64) -> AttributeProto {
    AttributeProto {
        name: name.into(),
        i: value,
        r#type: 2,
        ..Default::default()
    }
}

fn float(name: &str, value: f32) -> AttributeProto {
    AttributeProto {
        name: name.into(),
        f: value,
        r#type: 1,
        ..Default::default()
    }
}

impl Builder {
    fn new(seed: u64) -> Self {
        Self {
            rng: ChaCha8Rng::seed_from_u64(seed),
            nodes: Vec::new(),
            initializers: Vec::new(),
            count: 0,
        }
    }

    fn name(&mut self, stem: &str) -> String {
        self.count += 1;
        format!("{stem}_{}", self.count)
    }

    fn weights(&mut self, dims: &[i64], scale: f32) -> String {
        let name = self.name("w");
        let count: i64 = dims.iter().product();
        let raw: Vec<u8> = (0..count)
            .flat_map(|_| (self.rng.gen_range(-1.0f32..1.0) * scale).to_le_bytes())
            .collect();
        self.initializers.push(TensorProto {
            dims: dims.to_vec(),
            data_type: FLOAT,
            name: name.clone(),
            raw_data: raw,
            ..Default::default()
        });
        name
    }

    fn shape(&mut self, values: &[i64]) -> String {
        let name = self.name("shape");
        self.initializers.push(TensorProto {
            dims: vec![values.len() as i64],
            data_type: INT64,
            name: name.clone(),
            int64_data: values.to_vec(),
            ..Default::default()
        });
        name
    }

    fn node(&mut self, op: &str, inputs: &[&str], attributes: Vec<AttributeProto>) -> String {
        let output = self.name(op);
        self.nodes.push(NodeProto {
            input: inputs.iter().map(|s| s.to_string()).collect(),
            output: vec![output.clone()],
            name: output.clone(),
            op_type: op.into(),
            attribute: attributes,
            domain: String::new(),
        });
        output
    }

    /// The front of the varied networks: `input` less a per-row mean, times a per-channel
    /// `scale`, a padded and strided Conv to `channels`, leaky ReLU and batch norm.
    fn normalised_conv(
        &mut self,
        shape: &[usize; 4],
        scale: f32,
        channels: i64,
        strides: &[i64],
    ) -> String {
        let (c_in, rows) = (shape[1] as i64, shape[2] as i64);
        let mean = self.weights(&[1, 1, rows, 1], 3.0);
        let x = self.node("Sub", &["input", &mean], vec![]);
        let scale = self.weights(&[1, c_in, 1, 1], scale);
        let x = self.node("Mul", &[&x, &scale], vec![]);
        let w = self.weights(&[channels, c_in, 3, 3], 0.5);
        let bias = self.weights(&[channels], 0.1);
        let x = self.node(
            "Conv",
            &[&x, &w, &bias],
            vec![ints("pads", &[1, 0, 2, 1]), ints("strides", strides)],
        );
        let x = self.node("LeakyRelu", &[&x], vec![float("alpha", 0.1)]);
        let gamma = self.weights(&[channels], 1.0);
        let beta = self.weights(&[channels], 0.5);
        let bn_mean = self.weights(&[channels], 0.5);
        // Variances must be positive.
        let var = self.name("bn_var");
        self.initializers.push(TensorProto {
            dims: vec![channels],
            data_type: FLOAT,
            name: var.clone(),
            raw_data: (0..channels)
                .flat_map(|i| (0.5f32 + i as f32).to_le_bytes())
                .collect(),
            ..Default::default()
        });
        self.node(
            "BatchNormalization",
            &[&x, &gamma, &beta, &bn_mean, &var],
            vec![float("epsilon", 1e-3)],
        )
    }

    fn model(self, input: &str, input_shape: &[usize], output: &str) -> Vec<u8> {
        let typed = |name: &str, dims: &[usize]| TypedValue {
            name: name.into(),
            r#type: Some(TypeProto {
                tensor_type: Some(TensorTypeProto {
                    elem_type: FLOAT,
                    shape: (!dims.is_empty()).then(|| ShapeProto {
                        dim: dims
                            .iter()
                            .map(|&d| Dimension {
                                dim_value: d as i64,
                            })
                            .collect(),
                    }),
                }),
            }),
        };
        FullModel {
            ir_version: 8,
            opset_import: vec![OpsetId {
                domain: String::new(),
                version: 13,
            }],
            graph: Some(FullGraph {
                node: self.nodes,
                name: "test".into(),
                initializer: self.initializers,
                input: vec![typed(input, input_shape)],
                output: vec![typed(output, &[])],
            }),
        }
        .encode_to_vec()
    }
}

/// Conv layers with padding, strides and dilations, both pools, batch norm, leaky ReLU,
/// broadcasting arithmetic, Flatten, Gemm and Softmax.
fn varied_network(seed: u64) -> (Vec<u8>, Vec<usize>) {
    let mut b = Builder::new(seed);
    let shape = [1usize, 2, 20, 23];
    let x = b.normalised_conv(&shape, 1.0, 6, &[1, 2]);
    let x = b.node(
        "MaxPool",
        &[&x],
        vec![
            ints("kernel_shape", &[3, 2]),
            ints("strides", &[2, 1]),
            ints("pads", &[1, 1, 1, 0]),
        ],
    );
    let w2 = b.weights(&[5, 6, 2, 3], 0.4);
    let x = b.node("Conv", &[&x, &w2], vec![ints("dilations", &[2, 1])]);
    let x = b.node("Relu", &[&x], vec![]);
    let x = b.node(
        "AveragePool",
        &[&x],
        vec![
            ints("kernel_shape", &[2, 2]),
            ints("strides", &[2, 2]),
            ints("pads", &[0, 1, 1, 0]),
        ],
    );
    let x = b.node("Flatten", &[&x], vec![int("axis", 1)]);
    // Flatten's width depends on the shapes above; find it with the engine's own compiler.
    let width = {
        let probe = Builder {
            rng: ChaCha8Rng::seed_from_u64(0),
            nodes: b.nodes.clone(),
            initializers: b.initializers.clone(),
            count: b.count,
        };
        let network = Network::from_onnx(&probe.model("input", &shape, &x), &shape).unwrap();
        network.output_shape()[1] as i64
    };
    let wd = b.weights(&[4, width], 0.3);
    let bd = b.weights(&[4], 0.2);
    let x = b.node(
        "Gemm",
        &[&x, &wd, &bd],
        vec![int("transB", 1), float("alpha", 0.7)],
    );
    let extra = b.weights(&[1, 4], 0.2);
    let x = b.node("Add", &[&extra, &x], vec![]);
    let x = b.node("Softmax", &[&x], vec![int("axis", -1)]);
    (b.model("input", &shape, &x), shape.to_vec())
}

/// The shape of `tapmap train`'s network (as the shipped model), random weights, with
/// MatMul, Reshape of a constant and GlobalAveragePool.
fn paper_network(seed: u64) -> (Vec<u8>, Vec<usize>) {
    let mut b = Builder::new(seed);
    let shape = [1usize, 1, 40, 45];
    let mut x = "input".to_string();
    for (i, (c_in, c_out, k)) in [(1, 16, 3), (16, 32, 3), (32, 64, 3), (64, 128, 2)]
        .into_iter()
        .enumerate()
    {
        let w = b.weights(&[c_out, c_in, k, k], 1.0 / ((c_in * k * k) as f32).sqrt());
        let bias = b.weights(&[c_out], 0.1);
        x = b.node("Conv", &[&x, &w, &bias], vec![]);
        x = b.node("Relu", &[&x], vec![]);
        if i < 3 {
            x = b.node(
                "MaxPool",
                &[&x],
                vec![ints("kernel_shape", &[2, 2]), ints("strides", &[2, 2])],
            );
        }
    }
    let x = b.node("GlobalAveragePool", &[&x], vec![]);
    let flat = b.shape(&[1, -1]);
    let x = b.node("Reshape", &[&x, &flat], vec![]);
    let w = b.weights(&[128, 8], 0.3);
    let x = b.node("MatMul", &[&x, &w], vec![]);
    let bias = b.weights(&[8], 0.1);
    let bias_shape = b.shape(&[1, 8]);
    let bias = b.node("Reshape", &[&bias, &bias_shape], vec![]);
    let x = b.node("Add", &[&x, &bias], vec![]);
    (b.model("input", &shape, &x), shape.to_vec())
}

fn assert_close(ours: &[f32], reference: &[f32], what: &str) {
    assert_eq!(ours.len(), reference.len(), "{what}: output length");
    let scale = reference.iter().fold(1.0f32, |m, v| m.max(v.abs()));
    for (i, (a, b)) in ours.iter().zip(reference).enumerate() {
        assert!(
            (a - b).abs() <= 1e-5 * scale,
            "{what}: output {i}: native {a}, tract {b}"
        );
    }
}

#[test]
fn the_native_engine_matches_tract() {
    let mut rng = ChaCha8Rng::seed_from_u64(99);
    let shipped = (
        include_bytes!("../../../../models/tapmap-default.onnx").to_vec(),
        vec![1, 1, 40, 45],
    );
    let networks = [
        ("shipped model", shipped),
        ("paper network 1", paper_network(1)),
        ("paper network 2", paper_network(2)),
        ("varied network 1", varied_network(3)),
        ("varied network 2", varied_network(4)),
    ];
    for (what, (bytes, shape)) in networks {
        let network = Network::from_onnx(&bytes, &shape).unwrap_or_else(|e| panic!("{what}: {e}"));
        let mut session = ort_session(&bytes, &Backend::Tract).unwrap();
        let len: usize = shape.iter().product();
        for trial in 0..4 {
            // MFCC-like magnitudes: hundreds in the first coefficient, tens elsewhere.
            let input: Vec<f32> = (0..len)
                .map(|i| rng.gen_range(-30.0f32..30.0) * if i < 45 { 10.0 } else { 1.0 })
                .collect();
            let ours = network.run(&input).unwrap();
            let reference = ort_run(&mut session, &shape, &input).unwrap();
            assert_close(&ours, &reference, &format!("{what}, input {trial}"));
        }
    }
}

#[test]
fn graphs_the_engine_cannot_run_are_refused_naming_the_operator() {
    let mut b = Builder::new(5);
    let x = b.node("Tanh", &["input"], vec![]);
    let bytes = b.model("input", &[1, 1, 4, 4], &x);
    let error = Network::from_onnx(&bytes, &[1, 1, 4, 4]).unwrap_err();
    assert!(error.contains("Tanh"), "{error}");
    let mut b = Builder::new(6);
    let w = b.weights(&[2, 3, 3, 3], 1.0);
    let x = b.node("Conv", &["input", &w], vec![]);
    let bytes = b.model("input", &[1, 1, 8, 8], &x);
    let error = Network::from_onnx(&bytes, &[1, 1, 8, 8]).unwrap_err();
    assert!(error.contains("input channels"), "{error}");
    // Empty weights (a crafted file) are refused, not a panic.
    let mut b = Builder::new(8);
    let w = b.weights(&[0, 1, 3, 3], 1.0);
    let x = b.node("Conv", &["input", &w], vec![]);
    let bytes = b.model("input", &[1, 1, 8, 8], &x);
    assert!(Network::from_onnx(&bytes, &[1, 1, 8, 8]).is_err());
    assert!(Network::from_onnx(b"not a model", &[1]).is_err());
    assert!(Network::from_onnx(&[], &[1]).is_err());
    let (bytes, shape) = paper_network(7);
    let network = Network::from_onnx(&bytes, &shape).unwrap();
    assert!(network.run(&[0.0; 10]).is_err());
}

/// `metadata_props` alone: appended to a model's bytes, protobuf merges it into the model.
#[derive(Clone, PartialEq, prost::Message)]
struct MetadataOnly {
    #[prost(message, repeated, tag = "14")]
    metadata_props: Vec<super::onnx::StringStringEntryProto>,
}

/// A few-KB network on the classifier's input with most of the operators and attributes the
/// engine takes.
fn small_classifier_network(seed: u64) -> Vec<u8> {
    let mut b = Builder::new(seed);
    let shape = [1usize, 1, 40, 45];
    let x = b.normalised_conv(&shape, 0.1, 3, &[2, 2]);
    let x = b.node(
        "MaxPool",
        &[&x],
        vec![ints("kernel_shape", &[3, 2]), ints("strides", &[2, 1])],
    );
    let w2 = b.weights(&[4, 3, 2, 2], 0.4);
    let x = b.node("Conv", &[&x, &w2], vec![ints("dilations", &[2, 1])]);
    let x = b.node("Relu", &[&x], vec![]);
    let x = b.node(
        "AveragePool",
        &[&x],
        vec![ints("kernel_shape", &[2, 2]), ints("strides", &[2, 2])],
    );
    let x = b.node("GlobalAveragePool", &[&x], vec![]);
    let x = b.node("Flatten", &[&x], vec![int("axis", 1)]);
    let wd = b.weights(&[8, 4], 0.3);
    let bd = b.weights(&[8], 0.2);
    let x = b.node("Gemm", &[&x, &wd, &bd], vec![int("transB", 1)]);
    let x = b.node("Softmax", &[&x], vec![int("axis", -1)]);
    b.model("input", &shape, &x)
}

/// The `model_file` fuzz target's seeds beside the 230 KB shipped model: small networks on the
/// classifier's input, with the shipped model's metadata, so that libFuzzer reaches the
/// engine's compiler and the metadata reader many times faster. They must load and match
/// tract; `TAPMAP_MODEL_FUZZ_SEEDS=DIR cargo test -p tapmap-model --features tract small_`
/// writes them to DIR.
#[test]
fn small_classifier_networks_match_tract() {
    let shipped = include_bytes!("../../../../models/tapmap-default.onnx");
    let metadata = MetadataOnly::decode(&shipped[..]).unwrap().encode_to_vec();
    let shape = [1usize, 1, 40, 45];
    let mut rng = ChaCha8Rng::seed_from_u64(11);
    for seed in 0..3 {
        let mut bytes = small_classifier_network(seed);
        bytes.extend_from_slice(&metadata);
        assert!(bytes.len() < 8192, "{} bytes", bytes.len());
        crate::metadata::read_metadata(&bytes, "small.onnx").unwrap();
        let network = Network::from_onnx(&bytes, &shape).unwrap();
        let mut session = ort_session(&bytes, &Backend::Tract).unwrap();
        let input: Vec<f32> = (0..40 * 45)
            .map(|_| rng.gen_range(-30.0f32..30.0))
            .collect();
        let ours = network.run(&input).unwrap();
        let reference = ort_run(&mut session, &shape, &input).unwrap();
        assert_close(&ours, &reference, &format!("small network {seed}"));
        if let Some(dir) = std::env::var_os("TAPMAP_MODEL_FUZZ_SEEDS") {
            let path = std::path::Path::new(&dir).join(format!("small_network_{seed}.onnx"));
            std::fs::write(&path, &bytes).unwrap();
        }
    }
}
