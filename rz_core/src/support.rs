//! The categorical value/reward support of MuZero: the invertible transform
//! h(x) = sign(x)(sqrt(|x|+1) − 1) + εx (ε = 0.001), its inverse, and the two-hot projection of
//! a scalar onto the integer support {−R, …, R} in transformed space.

use serde::{Deserialize, Serialize};

/// ε of the MuZero transform.
pub const TRANSFORM_EPS: f64 = 0.001;

/// h(x) = sign(x)(sqrt(|x|+1) − 1) + εx.
pub fn transform(x: f64) -> f64 {
    x.signum() * ((x.abs() + 1.0).sqrt() - 1.0) + TRANSFORM_EPS * x
}

/// The exact inverse of [`transform`] (closed form of the quadratic in sqrt(|x|+1)).
pub fn inverse_transform(y: f64) -> f64 {
    let e = TRANSFORM_EPS;
    let a = ((1.0 + 4.0 * e * (y.abs() + 1.0 + e)).sqrt() - 1.0) / (2.0 * e);
    y.signum() * (a * a - 1.0)
}

/// A symmetric integer support {−range, …, range} of `2·range + 1` bins over transformed values.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct Support {
    /// Largest |h(x)| represented; values beyond it are clamped.
    pub range: u32,
}

impl Support {
    /// Number of bins.
    pub fn bins(self) -> usize {
        2 * self.range as usize + 1
    }

    /// Writes the two-hot encoding of scalar `x` into `out` (length [`Self::bins`]).
    pub fn encode_into(self, x: f64, out: &mut [f32]) {
        out.fill(0.0);
        let r = f64::from(self.range);
        let y = transform(x).clamp(-r, r);
        let lo = y.floor();
        let frac = y - lo;
        let idx = (lo + r) as usize;
        out[idx] = (1.0 - frac) as f32;
        if frac > 0.0 {
            out[idx + 1] = frac as f32;
        }
    }

    /// The scalar a probability vector over the bins represents: h⁻¹(Σ p_i · i).
    pub fn decode(self, probs: &[f32]) -> f64 {
        let r = f64::from(self.range);
        let y: f64 = probs
            .iter()
            .enumerate()
            .map(|(i, &p)| f64::from(p) * (i as f64 - r))
            .sum();
        inverse_transform(y)
    }

    /// The bin centres in transformed space (−R, …, R), for expectations on tensors.
    pub fn centres(self) -> Vec<f32> {
        let r = self.range as i64;
        (-r..=r).map(|v| v as f32).collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn transform_round_trips() {
        for &x in &[
            -5000.0, -333.3, -1.0, -1e-6, 0.0, 1e-6, 0.5, 1.0, 17.0, 499.0, 8000.0,
        ] {
            let back = inverse_transform(transform(x));
            assert!((back - x).abs() <= 1e-9 * x.abs().max(1.0), "{x} -> {back}");
        }
    }

    #[test]
    fn transform_matches_hand_values() {
        // h(3) = sqrt(4) - 1 + 0.003 = 1.003; h(-8) = -(3 - 1) - 0.008.
        assert!((transform(3.0) - 1.003).abs() < 1e-12);
        assert!((transform(-8.0) + 2.008).abs() < 1e-12);
    }

    #[test]
    fn two_hot_encodes_and_decodes() {
        let s = Support { range: 10 };
        let mut v = vec![0.0; s.bins()];
        for &x in &[-50.0, -3.2, 0.0, 0.7, 12.0, 99.0] {
            s.encode_into(x, &mut v);
            assert!((v.iter().sum::<f32>() - 1.0).abs() < 1e-6);
            let back = s.decode(&v);
            assert!((back - x).abs() < 1e-3 * x.abs().max(1.0), "{x} -> {back}");
        }
        // h(3) = 1.003: bins at +1 (index 11) and +2 (index 12).
        s.encode_into(3.0, &mut v);
        assert!((v[11] - 0.997).abs() < 1e-6 && (v[12] - 0.003).abs() < 1e-6);
    }

    #[test]
    fn encode_clamps_beyond_the_support() {
        let s = Support { range: 2 };
        let mut v = vec![0.0; s.bins()];
        s.encode_into(1e9, &mut v);
        assert_eq!(v, vec![0.0, 0.0, 0.0, 0.0, 1.0]);
    }
}
