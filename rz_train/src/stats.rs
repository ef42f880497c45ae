//! Summary statistics of returns, shared by the training, evaluation and adversary drivers.

/// Mean and (population) standard deviation; both NaN for no values.
pub fn mean_std(v: &[f64]) -> (f64, f64) {
    if v.is_empty() {
        return (f64::NAN, f64::NAN);
    }
    let n = v.len() as f64;
    let mean = v.iter().sum::<f64>() / n;
    let var = v.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / n;
    (mean, var.sqrt())
}

/// The mean, or None for no values.
pub fn mean_of(v: &[f64]) -> Option<f64> {
    (!v.is_empty()).then(|| mean_std(v).0)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn mean_and_population_std() {
        let (m, s) = mean_std(&[1.0, 3.0]);
        assert_eq!((m, s), (2.0, 1.0));
        assert!(mean_std(&[]).0.is_nan());
        assert_eq!(mean_of(&[]), None);
        assert_eq!(mean_of(&[4.0]), Some(4.0));
    }
}
