//! Running observation statistics (parallel Welford) and the frozen affine map they give:
//! the agent's observation normaliser (saved in every checkpoint that uses one, applied
//! inside the representation network so search, learner, adversaries and the node see the
//! same input) and the adversaries' input and reward scaling.

use serde::{Deserialize, Serialize};

use crate::error::CoreError;

/// Running mean and variance per dimension (parallel Welford), used for the agent's
/// observation normaliser, the adversary's input and its reward scale. Saved with each.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct RunningNorm {
    /// Samples seen (starts at a tiny positive count, as in SB3's VecNormalize).
    pub count: f64,
    /// Mean per dimension.
    pub mean: Vec<f64>,
    /// Variance per dimension.
    pub var: Vec<f64>,
}

/// Normalised values are clipped to ±this.
pub const NORM_CLIP: f32 = 10.0;

impl RunningNorm {
    /// A fresh normaliser of width `dim` (mean 0, variance 1).
    pub fn new(dim: usize) -> Self {
        Self {
            count: 1e-4,
            mean: vec![0.0; dim],
            var: vec![1.0; dim],
        }
    }

    /// Width.
    pub fn dim(&self) -> usize {
        self.mean.len()
    }

    /// Folds a batch (`rows × dim`, row-major) into the statistics.
    pub fn update(&mut self, batch: &[f32]) {
        let d = self.dim();
        if d == 0 || batch.len() < d {
            return;
        }
        let n = (batch.len() / d) as f64;
        for j in 0..d {
            let col = batch.chunks_exact(d).map(|r| f64::from(r[j]));
            let m = col.clone().sum::<f64>() / n;
            let v = col.map(|x| (x - m).powi(2)).sum::<f64>() / n;
            let delta = m - self.mean[j];
            let tot = self.count + n;
            let new_mean = self.mean[j] + delta * n / tot;
            let m2 = self.var[j] * self.count + v * n + delta * delta * self.count * n / tot;
            self.mean[j] = new_mean;
            self.var[j] = m2 / tot;
        }
        self.count += n;
    }

    /// Writes the normalised, clipped rows of `x` into `out` (same length).
    pub fn normalize_into(&self, x: &[f32], out: &mut Vec<f32>) {
        let d = self.dim();
        out.clear();
        for (i, &v) in x.iter().enumerate() {
            let j = i % d;
            let z = (f64::from(v) - self.mean[j]) / (self.var[j] + 1e-8).sqrt();
            out.push((z as f32).clamp(-NORM_CLIP, NORM_CLIP));
        }
    }

    /// The normalised, clipped rows of `x`.
    pub fn normalize(&self, x: &[f32]) -> Vec<f32> {
        let mut out = Vec::with_capacity(x.len());
        self.normalize_into(x, &mut out);
        out
    }

    /// Checks the stored state (width and finiteness), e.g. after loading it from a file.
    pub fn validate(&self, dim: usize) -> Result<(), CoreError> {
        if self.mean.len() != dim || self.var.len() != dim {
            return Err(CoreError::DimensionMismatch {
                what: "normaliser statistics",
                expected: dim,
                got: self.mean.len().min(self.var.len()),
            });
        }
        let bad = self
            .mean
            .iter()
            .chain(&self.var)
            .chain(std::iter::once(&self.count))
            .enumerate()
            .find(|(_, v)| !v.is_finite());
        if let Some((index, &value)) = bad {
            return Err(CoreError::NonFinite {
                what: "normaliser statistics",
                index,
                value,
            });
        }
        if self.var.iter().any(|&v| v < 0.0) || self.count <= 0.0 {
            return Err(CoreError::InvalidConfig {
                field: "normaliser statistics",
                value: format!("count {}", self.count),
                reason: "variances must be >= 0 and the count > 0",
            });
        }
        Ok(())
    }
}

impl RunningNorm {
    /// The frozen map of the current statistics: z = clip((x − mean) / sqrt(var + 1e-8)).
    pub fn frozen(&self) -> ObsScale {
        ObsScale {
            mean: self.mean.iter().map(|&m| m as f32).collect(),
            inv_std: self
                .var
                .iter()
                .map(|&v| (1.0 / (v + 1e-8).sqrt()) as f32)
                .collect(),
            clip: NORM_CLIP,
        }
    }

    /// Per-dimension standard deviation sqrt(var + 1e-8) (the unit of an ε given in `std`).
    pub fn std(&self) -> Vec<f64> {
        self.var.iter().map(|&v| (v + 1e-8).sqrt()).collect()
    }

    /// The mean and standard deviation an ε in std units is measured with (σ ≥ 1e-4 > 0 by
    /// construction; call [`RunningNorm::validate`] on loaded statistics first).
    pub fn std_scale(&self) -> crate::perturb::StdScale {
        crate::perturb::StdScale {
            mean: self.mean.iter().map(|&m| m as f32).collect(),
            std: self.std().into_iter().map(|s| s as f32).collect(),
        }
    }
}

/// A frozen observation normaliser: z_j = clip((x_j − mean_j) · inv_std_j, ±clip), applied by
/// the representation network to every observation it reads (see
/// [`crate::net::MuZeroNet::set_obs_scale`]).
#[derive(Clone, Debug, PartialEq)]
pub struct ObsScale {
    /// Mean per dimension.
    pub mean: Vec<f32>,
    /// 1 / std per dimension.
    pub inv_std: Vec<f32>,
    /// Normalised values are clipped to ±this.
    pub clip: f32,
}

impl ObsScale {
    /// Width.
    pub fn dim(&self) -> usize {
        self.mean.len()
    }

    /// The normalised row of `x` (host side; the network applies the same map to tensors).
    pub fn apply(&self, x: &[f32]) -> Vec<f32> {
        x.iter()
            .enumerate()
            .map(|(i, &v)| {
                let j = i % self.mean.len();
                ((v - self.mean[j]) * self.inv_std[j]).clamp(-self.clip, self.clip)
            })
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_frozen_map_standardises_what_the_statistics_saw() {
        let mut n = RunningNorm::new(2);
        let rows: Vec<f32> = (0..1000)
            .flat_map(|i| [1000.0 + (i % 10) as f32, -3.0 + 0.01 * (i % 7) as f32])
            .collect();
        n.update(&rows[..1000]);
        n.update(&rows[1000..]);
        let z = n.frozen().apply(&rows);
        for j in 0..2 {
            let col: Vec<f32> = z.iter().skip(j).step_by(2).copied().collect();
            let mean = col.iter().sum::<f32>() / col.len() as f32;
            let var = col.iter().map(|x| (x - mean).powi(2)).sum::<f32>() / col.len() as f32;
            // Within 5 %: the prior pseudo-count (1e-4 at mean 0, as SB3) weighs in through the
            // squared distance to a mean of 1,004.5.
            assert!(
                mean.abs() < 1e-3 && (var - 1.0).abs() < 5e-2,
                "dim {j}: {mean} {var}"
            );
        }
        assert_eq!(n.frozen().apply(&[1e9, -1e9]), vec![NORM_CLIP, -NORM_CLIP]);
    }
}
