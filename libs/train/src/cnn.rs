//! The paper's CNN (Section IV-3) in burn: four convolutions of 16, 32, 64 and 128 filters
//! (3×3, 3×3, 3×3, 2×2), ReLU after each, global average pooling and a dense layer over the
//! classes. The figure that gives the rest of the paper's network is lost, so two choices are
//! ours, both written in the model card: 2×2 max pooling after the first three convolutions
//! (about 65× fewer multiply-adds; the classic MFCC-CNN layout) and a fixed per-coefficient
//! standardisation at the input, taken from the training set and stored in the model as
//! constants, so the ONNX file takes raw MFCC.
//!
//! The model outputs logits: softmax does not export to ONNX from burn 0.22, so it is applied
//! after inference ([`tapmap_model::inference::softmax`]).

use burn::{
    module::{Module, Param},
    nn::{
        conv::{Conv2d, Conv2dConfig},
        pool::{AdaptiveAvgPool2d, AdaptiveAvgPool2dConfig, MaxPool2d, MaxPool2dConfig},
        Linear, LinearConfig, Relu,
    },
    tensor::{Device, Tensor, TensorData},
};

/// Per-coefficient mean and standard deviation of the training features.
#[derive(Debug, Clone, PartialEq)]
pub struct Standardisation {
    pub mean: Vec<f32>,
    pub std: Vec<f32>,
}

impl Standardisation {
    /// From feature matrices of `n_mfcc × frames`, row-major by coefficient.
    pub fn fit(features: &[&[f32]], n_mfcc: usize, frames: usize) -> Self {
        let mut sum = vec![0.0f64; n_mfcc];
        let mut sum_sq = vec![0.0f64; n_mfcc];
        let mut count = 0.0f64;
        for values in features {
            for c in 0..n_mfcc {
                for &v in &values[c * frames..(c + 1) * frames] {
                    sum[c] += v as f64;
                    sum_sq[c] += (v as f64) * (v as f64);
                }
            }
            count += frames as f64;
        }
        let count = count.max(1.0);
        let mean: Vec<f32> = sum.iter().map(|s| (s / count) as f32).collect();
        let std = sum_sq
            .iter()
            .zip(&sum)
            .map(|(sq, s)| {
                let m = s / count;
                ((sq / count - m * m).max(0.0).sqrt() as f32).max(1e-3)
            })
            .collect();
        Self { mean, std }
    }
}

#[derive(Module, Debug)]
pub struct TapCnn {
    /// `[1, 1, n_mfcc, 1]`: subtracted from the input (not trained).
    mean: Param<Tensor<4>>,
    /// `[1, 1, n_mfcc, 1]`: 1 / std, multiplied in (not trained).
    inv_std: Param<Tensor<4>>,
    conv1: Conv2d,
    conv2: Conv2d,
    conv3: Conv2d,
    conv4: Conv2d,
    pool: MaxPool2d,
    relu: Relu,
    global_pool: AdaptiveAvgPool2d,
    dense: Linear,
}

impl TapCnn {
    pub fn new(n_classes: usize, standardisation: &Standardisation, device: &Device) -> Self {
        let n_mfcc = standardisation.mean.len();
        let constant = |values: Vec<f32>| {
            Param::from_tensor(Tensor::<4>::from_data(
                TensorData::new(values, [1, 1, n_mfcc, 1]),
                device,
            ))
            .set_require_grad(false)
        };
        let conv = |c_in: usize, c_out: usize, k: usize| {
            Conv2dConfig::new([c_in, c_out], [k, k]).init(device)
        };
        Self {
            mean: constant(standardisation.mean.clone()),
            inv_std: constant(standardisation.std.iter().map(|s| 1.0 / s).collect()),
            conv1: conv(1, 16, 3),
            conv2: conv(16, 32, 3),
            conv3: conv(32, 64, 3),
            conv4: conv(64, 128, 2),
            pool: MaxPool2dConfig::new([2, 2]).init(),
            relu: Relu::new(),
            global_pool: AdaptiveAvgPool2dConfig::new([1, 1]).init(),
            dense: LinearConfig::new(128, n_classes).init(device),
        }
    }

    /// `[batch, 1, n_mfcc, frames]` MFCC → `[batch, classes]` logits.
    pub fn forward(&self, input: Tensor<4>) -> Tensor<2> {
        let x = (input - self.mean.val()) * self.inv_std.val();
        let x = self.pool.forward(self.relu.forward(self.conv1.forward(x)));
        let x = self.pool.forward(self.relu.forward(self.conv2.forward(x)));
        let x = self.pool.forward(self.relu.forward(self.conv3.forward(x)));
        let x = self.relu.forward(self.conv4.forward(x));
        let x = self.global_pool.forward(x);
        let [batch, channels, _, _] = x.dims();
        self.dense.forward(x.reshape([batch, channels]))
    }
}

/// A model to start training from: its layers read out of its ONNX file, and its classes.
#[derive(Debug, Clone)]
pub struct InitModel {
    /// Names the model in the new model's metadata (its id).
    pub id: String,
    pub classes: Vec<String>,
    pub weights: tapmap_model::native::weights::SequentialWeights,
}

impl InitModel {
    /// The standardisation the model was trained with (its input constants).
    pub fn standardisation(&self, n_mfcc: usize) -> Result<Standardisation, String> {
        let shift = self
            .weights
            .input_shift
            .clone()
            .ok_or("the model has no input standardisation (not a tapmap CNN)")?;
        let scale = self
            .weights
            .input_scale
            .clone()
            .ok_or("the model has no input standardisation (not a tapmap CNN)")?;
        if shift.len() != n_mfcc || scale.len() != n_mfcc {
            return Err(format!(
                "its standardisation has {} coefficients, the features {n_mfcc}",
                shift.len()
            ));
        }
        Ok(Standardisation {
            mean: shift,
            std: scale.iter().map(|s| 1.0 / s).collect(),
        })
    }
}

impl TapCnn {
    /// The network of `init` with its convolutions as trained; the dense layer keeps the rows
    /// of the classes both models have (by name) and starts fresh for the new ones.
    pub fn from_init(
        init: &InitModel,
        classes: &[String],
        n_mfcc: usize,
        device: &Device,
    ) -> Result<Self, String> {
        let standardisation = init.standardisation(n_mfcc)?;
        let mut model = Self::new(classes.len(), &standardisation, device);
        let convs = [
            &mut model.conv1,
            &mut model.conv2,
            &mut model.conv3,
            &mut model.conv4,
        ];
        if init.weights.convs.len() != convs.len() {
            return Err(format!(
                "{} convolutions, the paper's CNN has {}",
                init.weights.convs.len(),
                convs.len()
            ));
        }
        for (k, (conv, weights)) in convs.into_iter().zip(&init.weights.convs).enumerate() {
            let shape = conv.weight.val().dims();
            if shape != weights.shape {
                return Err(format!(
                    "convolution {} is {:?}, the paper's CNN has {shape:?}",
                    k + 1,
                    weights.shape
                ));
            }
            conv.weight = Param::from_tensor(Tensor::<4>::from_data(
                TensorData::new(weights.weight.clone(), shape),
                device,
            ));
            if let (Some(bias), Some(values)) = (conv.bias.as_mut(), &weights.bias) {
                *bias = Param::from_tensor(Tensor::<1>::from_data(
                    TensorData::new(values.clone(), [values.len()]),
                    device,
                ));
            }
        }
        let [dense] = &init.weights.dense[..] else {
            return Err(format!(
                "{} dense layers, the paper's CNN has one",
                init.weights.dense.len()
            ));
        };
        if dense.inputs != 128 || dense.outputs != init.classes.len() {
            return Err(format!(
                "a dense layer of {} × {} for {} classes",
                dense.inputs,
                dense.outputs,
                init.classes.len()
            ));
        }
        // Columns of the dense weights (one per class): the init model's where the class is
        // one it knows, the fresh initialisation's otherwise.
        let fresh_weight: Vec<f32> = model
            .dense
            .weight
            .val()
            .into_data()
            .try_to_vec::<f32>()
            .map_err(|e| format!("{e:?}"))?;
        let fresh_bias: Vec<f32> = match &model.dense.bias {
            Some(b) => b
                .val()
                .into_data()
                .try_to_vec::<f32>()
                .map_err(|e| format!("{e:?}"))?,
            None => vec![0.0; classes.len()],
        };
        let n = classes.len();
        let mut weight = fresh_weight;
        let mut bias = fresh_bias;
        for (new, class) in classes.iter().enumerate() {
            if let Some(old) = init.classes.iter().position(|c| c == class) {
                for i in 0..dense.inputs {
                    weight[i * n + new] = dense.weight[i * dense.outputs + old];
                }
                if let Some(old_bias) = &dense.bias {
                    bias[new] = old_bias[old];
                }
            }
        }
        model.dense.weight = Param::from_tensor(Tensor::<2>::from_data(
            TensorData::new(weight, [dense.inputs, n]),
            device,
        ));
        if let Some(b) = model.dense.bias.as_mut() {
            *b = Param::from_tensor(Tensor::<1>::from_data(TensorData::new(bias, [n]), device));
        }
        Ok(model)
    }

    /// The input standardisation's fill value per coefficient (the training mean).
    pub fn input_mean(&self) -> Vec<f32> {
        self.mean
            .val()
            .into_data()
            .try_to_vec::<f32>()
            .unwrap_or_default()
    }
}
