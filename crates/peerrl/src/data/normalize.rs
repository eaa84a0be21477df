//! Per-component state standardisation, `(s - mean) / std`.
//!
//! TD3+BC standardises states with the dataset's mean and population standard deviation plus a
//! small constant (1e-3) and applies the same transform at evaluation time; the statistics are
//! therefore stored (serde) with a trained agent.

use serde::{Deserialize, Serialize};

/// Mean and (regularised) standard deviation of each observation component.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(try_from = "NormalizerFields")]
pub struct Normalizer {
    mean: Vec<f32>,
    std: Vec<f32>,
}

/// The serialised form, checked before it becomes a [`Normalizer`].
#[derive(Deserialize)]
struct NormalizerFields {
    mean: Vec<f32>,
    std: Vec<f32>,
}

impl TryFrom<NormalizerFields> for Normalizer {
    type Error = String;

    fn try_from(fields: NormalizerFields) -> Result<Self, Self::Error> {
        if fields.mean.len() != fields.std.len() {
            return Err(format!(
                "normalizer mean has {} components but std has {}",
                fields.mean.len(),
                fields.std.len()
            ));
        }
        if let Some(bad) = fields.mean.iter().find(|m| !m.is_finite()) {
            return Err(format!("normalizer mean holds {bad}, not a finite number"));
        }
        if let Some(bad) = fields.std.iter().find(|s| !(s.is_finite() && **s > 0.0)) {
            return Err(format!(
                "normalizer std holds {bad}, not a finite positive number"
            ));
        }
        Ok(Normalizer {
            mean: fields.mean,
            std: fields.std,
        })
    }
}

impl Normalizer {
    /// Statistics over the rows of `observations` (row-major, `dim` components per row): the
    /// mean and the population standard deviation plus `eps`, accumulated in `f64`.
    ///
    /// A component that never varies gets std `eps`; use `eps > 0` (TD3+BC: 1e-3) unless the
    /// data is known to vary in every component.
    ///
    /// # Panics
    /// If `dim == 0`, if `observations` is empty or not a whole number of rows, or if `eps` is
    /// negative or not finite.
    ///
    /// ```
    /// use peerrl::data::Normalizer;
    /// let normalizer = Normalizer::from_observations(&[1.0, 10.0, 3.0, 10.0], 2, 1e-3);
    /// assert_eq!(normalizer.mean(), &[2.0, 10.0]);
    /// assert_eq!(normalizer.std(), &[1.001, 1e-3]);
    /// ```
    pub fn from_observations(observations: &[f32], dim: usize, eps: f32) -> Normalizer {
        assert!(dim > 0, "observation dimension must be positive");
        assert!(
            !observations.is_empty() && observations.len().is_multiple_of(dim),
            "observations must hold a whole, non-zero number of rows of {dim} components"
        );
        assert!(
            eps.is_finite() && eps >= 0.0,
            "eps must be finite and non-negative"
        );
        let rows = (observations.len() / dim) as f64;
        let mut sum = vec![0.0f64; dim];
        for row in observations.chunks_exact(dim) {
            for (total, &value) in sum.iter_mut().zip(row) {
                *total += f64::from(value);
            }
        }
        let mean: Vec<f64> = sum.iter().map(|total| total / rows).collect();
        let mut squared = vec![0.0f64; dim];
        for row in observations.chunks_exact(dim) {
            for ((total, &value), &m) in squared.iter_mut().zip(row).zip(&mean) {
                let deviation = f64::from(value) - m;
                *total += deviation * deviation;
            }
        }
        Normalizer {
            mean: mean.iter().map(|&m| m as f32).collect(),
            std: squared
                .iter()
                .map(|&total| ((total / rows).sqrt() + f64::from(eps)) as f32)
                .collect(),
        }
    }

    /// The transform that leaves observations of `dim` components unchanged.
    pub fn identity(dim: usize) -> Normalizer {
        Normalizer {
            mean: vec![0.0; dim],
            std: vec![1.0; dim],
        }
    }

    /// Per-component mean.
    pub fn mean(&self) -> &[f32] {
        &self.mean
    }

    /// Per-component standard deviation, `eps` included.
    pub fn std(&self) -> &[f32] {
        &self.std
    }

    /// Number of components.
    pub fn dim(&self) -> usize {
        self.mean.len()
    }

    /// Standardises every row of the row-major `rows` in place.
    ///
    /// # Panics
    /// If `rows.len()` is not a multiple of [`Normalizer::dim`].
    pub fn normalize_in_place(&self, rows: &mut [f32]) {
        assert!(
            rows.len().is_multiple_of(self.dim()),
            "rows must be a whole number of {}-component observations",
            self.dim()
        );
        for row in rows.chunks_exact_mut(self.dim()) {
            for ((value, &m), &s) in row.iter_mut().zip(&self.mean).zip(&self.std) {
                *value = (*value - m) / s;
            }
        }
    }

    /// Writes the standardised `row` into `out`.
    ///
    /// # Panics
    /// If `row` or `out` does not have [`Normalizer::dim`] components.
    pub fn normalize(&self, row: &[f32], out: &mut [f32]) {
        assert_eq!(row.len(), self.dim(), "row has the wrong dimension");
        assert_eq!(out.len(), self.dim(), "output has the wrong dimension");
        for (((o, &value), &m), &s) in out.iter_mut().zip(row).zip(&self.mean).zip(&self.std) {
            *o = (value - m) / s;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn normalizer_matches_mean_and_std_plus_eps() {
        // Column 0: 1, 2, 3, 6 (mean 3, population variance 3.5); column 1 constant.
        let observations = [1.0, -4.0, 2.0, -4.0, 3.0, -4.0, 6.0, -4.0];
        let normalizer = Normalizer::from_observations(&observations, 2, 1e-3);
        assert_eq!(normalizer.dim(), 2);
        assert_eq!(normalizer.mean(), &[3.0, -4.0]);
        let expected_std = [(3.5f64.sqrt() + 1e-3) as f32, 1e-3];
        for (got, want) in normalizer.std().iter().zip(expected_std) {
            assert!(
                (got - want).abs() <= 1e-7 * want.abs().max(1.0),
                "{got} vs {want}"
            );
        }
        let mut out = [0.0; 2];
        normalizer.normalize(&[6.0, -4.0], &mut out);
        assert!((out[0] - 3.0 / expected_std[0]).abs() < 1e-6);
        assert_eq!(out[1], 0.0);
    }

    #[test]
    fn normalizer_statistics_are_accurate_for_large_offsets() {
        // An f32 running sum reaches 1e7, where its spacing is 1, and would round away the
        // +-0.5 spread; the f64 sums keep it exactly.
        let observations: Vec<f32> = (0..1000)
            .map(|i| 10_000.0 + if i % 2 == 0 { 0.5 } else { -0.5 })
            .collect();
        let normalizer = Normalizer::from_observations(&observations, 1, 0.0);
        assert_eq!(normalizer.mean(), &[10_000.0]);
        assert_eq!(normalizer.std(), &[0.5]);
    }

    #[test]
    fn normalize_in_place_agrees_with_normalize() {
        let observations = [0.0, 10.0, 4.0, 30.0, 8.0, 20.0];
        let normalizer = Normalizer::from_observations(&observations, 2, 1e-3);
        let mut rows = observations;
        normalizer.normalize_in_place(&mut rows);
        for (row, normalized) in observations.chunks(2).zip(rows.chunks(2)) {
            let mut out = [0.0; 2];
            normalizer.normalize(row, &mut out);
            assert_eq!(out, normalized);
        }
    }

    #[test]
    fn identity_leaves_rows_unchanged() {
        let mut rows = [1.5, -2.0, 3.25];
        Normalizer::identity(3).normalize_in_place(&mut rows);
        assert_eq!(rows, [1.5, -2.0, 3.25]);
    }

    #[test]
    fn normalizer_survives_serde_and_rejects_inconsistent_fields() {
        let normalizer = Normalizer::from_observations(&[1.0, 2.0, 4.0, 8.0], 2, 1e-3);
        let json = serde_json::to_string(&normalizer).unwrap();
        assert_eq!(
            serde_json::from_str::<Normalizer>(&json).unwrap(),
            normalizer
        );
        let error = serde_json::from_str::<Normalizer>(r#"{"mean":[0.0,1.0],"std":[1.0]}"#)
            .unwrap_err()
            .to_string();
        assert!(
            error.contains("mean has 2 components but std has 1"),
            "{error}"
        );
        assert!(serde_json::from_str::<Normalizer>(r#"{"mean":[0.0],"std":[0.0]}"#).is_err());
    }
}
