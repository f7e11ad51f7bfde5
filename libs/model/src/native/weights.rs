//! The learned values of a sequential CNN read back out of its ONNX file, layer by layer, so a
//! trainer can start from a model (fine-tuning) rather than from random weights.

use std::collections::HashMap;

use super::onnx::{self, TensorData};
use super::{dense_matrix, float_attribute, Tensor};

/// One convolution's filters `[out, in, kh, kw]` and biases `[out]`.
#[derive(Debug, Clone, PartialEq)]
pub struct ConvWeights {
    pub shape: [usize; 4],
    pub weight: Vec<f32>,
    pub bias: Option<Vec<f32>>,
}

/// A dense layer as `y = x W + b`, `W` row-major `[inputs, outputs]`.
#[derive(Debug, Clone, PartialEq)]
pub struct DenseWeights {
    pub inputs: usize,
    pub outputs: usize,
    pub weight: Vec<f32>,
    pub bias: Option<Vec<f32>>,
}

/// The layers of a sequential CNN in graph order: the input's constant shift and scale (the
/// standardisation `(x - shift) * scale`, when the graph starts with one), every convolution,
/// and every dense layer.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct SequentialWeights {
    pub input_shift: Option<Vec<f32>>,
    pub input_scale: Option<Vec<f32>>,
    pub convs: Vec<ConvWeights>,
    pub dense: Vec<DenseWeights>,
}

/// Reads the weights of `bytes` (an ONNX model). Constants are the graph's initializers and
/// its `Constant` nodes; a `Sub` or `Mul` by a constant before the first convolution is the
/// input standardisation, an `Add` of a constant right after a `MatMul` is its bias.
pub fn sequential_weights(bytes: &[u8]) -> Result<SequentialWeights, String> {
    let model = onnx::decode_model(bytes)?;
    let graph = model.graph.ok_or("the model has no graph")?;
    let mut constants: HashMap<String, Tensor> = HashMap::new();
    for tensor in &graph.initializer {
        if let TensorData::Float(data) = tensor.data()? {
            constants.insert(tensor.name.clone(), Tensor::new(tensor.shape()?, data));
        }
    }
    let mut weights = SequentialWeights::default();
    // The output name of the last MatMul without a bias yet.
    let mut open_matmul: Option<String> = None;
    for node in &graph.node {
        let input = |i: usize| node.input.get(i).map(String::as_str).unwrap_or("");
        let constant_input =
            || (0..node.input.len().min(2)).find_map(|i| constants.get(input(i)).cloned());
        match node.op_type.as_str() {
            "Constant" => {
                let tensor = node
                    .attribute
                    .iter()
                    .find(|a| a.name == "value")
                    .and_then(|a| a.t.as_ref());
                if let (Some(tensor), Some(name)) = (tensor, node.output.first()) {
                    if let TensorData::Float(data) = tensor.data()? {
                        constants.insert(name.clone(), Tensor::new(tensor.shape()?, data));
                    }
                }
            }
            // A constant reshaped is the same values (the exporter reshapes biases so).
            "Reshape" | "Flatten" | "Identity" | "Unsqueeze" | "Squeeze" => {
                if let (Some(t), Some(name)) =
                    (constants.get(input(0)).cloned(), node.output.first())
                {
                    let len = t.data.len();
                    constants.insert(name.clone(), Tensor::new(vec![len], t.data));
                }
            }
            "Sub" | "Mul" | "Div" if weights.convs.is_empty() && weights.dense.is_empty() => {
                if let Some(t) = constant_input() {
                    match node.op_type.as_str() {
                        "Sub" => weights.input_shift = Some(t.data),
                        "Mul" => weights.input_scale = Some(t.data),
                        _ => weights.input_scale = Some(t.data.iter().map(|v| 1.0 / v).collect()),
                    }
                }
            }
            "Conv" => {
                let weight = constants
                    .get(input(1))
                    .ok_or_else(|| format!("Conv {:?}: weights are not a constant", node.name))?;
                let shape: [usize; 4] = weight.shape[..]
                    .try_into()
                    .map_err(|_| format!("Conv weights of shape {:?}", weight.shape))?;
                let bias = match input(2) {
                    "" => None,
                    name => Some(
                        constants
                            .get(name)
                            .ok_or_else(|| format!("Conv {:?}: bias is not a constant", node.name))?
                            .data
                            .clone(),
                    ),
                };
                weights.convs.push(ConvWeights {
                    shape,
                    weight: weight.data.clone(),
                    bias,
                });
            }
            "MatMul" | "Gemm" => {
                let b = constants
                    .get(input(1))
                    .ok_or_else(|| format!("{:?}: weights are not a constant", node.name))?;
                let gemm = node.op_type == "Gemm";
                let (inputs, outputs, weight) = dense_matrix(node, b)?;
                let beta = float_attribute(node, "beta", 1.0);
                let bias = match (gemm, input(2)) {
                    (true, name) if !name.is_empty() => {
                        let c = constants
                            .get(name)
                            .ok_or_else(|| format!("Gemm {:?}: C is not a constant", node.name))?;
                        Some(c.data.iter().map(|v| v * beta).collect())
                    }
                    _ => None,
                };
                open_matmul = if bias.is_none() {
                    node.output.first().cloned()
                } else {
                    None
                };
                weights.dense.push(DenseWeights {
                    inputs,
                    outputs,
                    weight,
                    bias,
                });
            }
            "Add" if open_matmul.is_some() => {
                let follows = node.input.iter().any(|i| Some(i) == open_matmul.as_ref());
                if let (true, Some(t), Some(dense)) =
                    (follows, constant_input(), weights.dense.last_mut())
                {
                    if t.data.len() == dense.outputs {
                        dense.bias = Some(t.data);
                    }
                }
                open_matmul = None;
            }
            _ => {}
        }
    }
    if weights.convs.is_empty() && weights.dense.is_empty() {
        return Err("the graph has no convolution or dense layer".into());
    }
    Ok(weights)
}
