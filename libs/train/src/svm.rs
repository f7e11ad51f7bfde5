//! The paper's SVM baseline: an RBF-kernel C-SVM (linfa-svm's SMO solver), one against the rest
//! per class, on the mean and standard deviation of each MFCC coefficient over the clip
//! (standardised with the training set's statistics). The class is the one whose machine gives
//! the largest decision value.

use linfa::{dataset::Dataset, traits::Fit};
use linfa_svm::Svm;
use ndarray::{Array1, Array2};
use tapmap_model::Features;

use crate::{dataset::FeatureSet, TrainError};

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SvmParams {
    /// Misclassification penalty.
    pub c: f64,
    /// RBF width: k(x, y) = exp(-|x - y|² / eps). `None`: the number of features (the usual
    /// `gamma = 1 / n_features` on standardised data).
    pub eps: Option<f64>,
}

impl Default for SvmParams {
    fn default() -> Self {
        Self { c: 10.0, eps: None }
    }
}

pub struct SvmClassifier {
    machines: Vec<Svm<f64, bool>>,
    mean: Array1<f64>,
    std: Array1<f64>,
}

/// Mean and standard deviation of each coefficient over the frames.
pub fn statistics(features: &Features) -> Vec<f64> {
    let mut out = Vec::with_capacity(2 * features.n_mfcc);
    for c in 0..features.n_mfcc {
        let row = &features.values[c * features.frames..(c + 1) * features.frames];
        let n = row.len().max(1) as f64;
        let mean = row.iter().map(|&v| v as f64).sum::<f64>() / n;
        let var = row.iter().map(|&v| (v as f64 - mean).powi(2)).sum::<f64>() / n;
        out.push(mean);
        out.push(var.sqrt());
    }
    out
}

impl SvmClassifier {
    pub fn fit(set: &FeatureSet, n_classes: usize, params: SvmParams) -> Result<Self, TrainError> {
        if set.features.is_empty() {
            return Err(TrainError::Data("no training examples for the SVM".into()));
        }
        let rows: Vec<Vec<f64>> = set.features.iter().map(statistics).collect();
        let width = rows[0].len();
        let mut records = Array2::<f64>::zeros((rows.len(), width));
        for (i, row) in rows.iter().enumerate() {
            records.row_mut(i).assign(&Array1::from(row.clone()));
        }
        let mean = records
            .mean_axis(ndarray::Axis(0))
            .unwrap_or_else(|| Array1::zeros(width));
        let std = records
            .std_axis(ndarray::Axis(0), 0.0)
            .mapv(|s| if s > 1e-9 { s } else { 1.0 });
        let records = (&records - &mean) / &std;
        let eps = params.eps.unwrap_or(width as f64);
        let mut machines = Vec::with_capacity(n_classes);
        for class in 0..n_classes {
            let targets = Array1::from_iter(set.labels.iter().map(|&l| l == class));
            let dataset = Dataset::new(records.clone(), targets);
            let machine = Svm::<f64, bool>::params()
                .pos_neg_weights(params.c, params.c)
                .gaussian_kernel(eps)
                .fit(&dataset)
                .map_err(|e| TrainError::Svm(format!("class {class}: {e}")))?;
            machines.push(machine);
        }
        Ok(Self {
            machines,
            mean,
            std,
        })
    }

    /// The index of the predicted class.
    pub fn predict(&self, features: &Features) -> usize {
        let x = (Array1::from(statistics(features)) - &self.mean) / &self.std;
        self.machines
            .iter()
            .enumerate()
            .map(|(class, machine)| (class, machine.weighted_sum(&x) - machine.rho))
            .fold((0, f64::NEG_INFINITY), |best, (class, score)| {
                if score > best.1 {
                    (class, score)
                } else {
                    best
                }
            })
            .0
    }
}
