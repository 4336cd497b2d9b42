//! Physical-model baseline of the length emulation (paper Eq. 16-18, spec 5): the mechanics
//! of spec Eq. 2-4 with the paper's (A, B, C, D) and the **nominal** Schulte force
//! (η_F = 1, D₀ = 9 mm), driven by the measured pressure samples held over each δ and a
//! constant load, without noise. A bias then matches the training means (paper).

use crate::pam::model::with_fma;
use crate::pam::{Muscle, PamParams};

/// The nominal muscle of Eq. 18.
#[derive(Debug, Clone)]
pub struct PhysicalModel {
    muscle: Muscle,
    dt_s: f64,
    substeps_per_subsample: usize,
}

impl PhysicalModel {
    /// The paper's model: [`Self::nominal`] of the spec's values (`paper-v1`). A baseline,
    /// so it does not follow the twin's calibration: whichever set the twin runs, this model
    /// is the same.
    pub fn paper() -> Self {
        Self::nominal(&crate::pam::sets::paper_v1())
    }

    /// Eq. 18 with the paper's (A, B, C, D) and geometry taken from `params`, η_F = 1.
    pub fn nominal(params: &PamParams) -> Self {
        let nominal = PamParams {
            force_efficiency: 1.0,
            inner_diameter_mm: 9.0,
            stiffness_a_per_s2: 6353.0,
            damping_b_per_s: 80.05,
            coulomb_c_m_per_s2: 10.0,
            inverse_mass_d_per_kg: 0.635,
            ..params.clone()
        };
        Self {
            muscle: Muscle::new(&nominal),
            dt_s: nominal.dt_s,
            substeps_per_subsample: nominal.substeps_per_subsample(),
        }
    }

    /// Predicted length (mm, before the bias) at sub-sample `at_subsample` of every step.
    /// `pressure_mpa[n]` holds the L measured pressures of step n; each is held over its δ.
    pub fn lengths_mm(&self, pressure_mpa: &[Vec<f64>], load_n: f64, at_subsample: usize) -> Vec<f64> {
        let first = pressure_mpa.first().and_then(|s| s.first()).copied().unwrap_or(0.0);
        let mut x = self.muscle.static_displacement_m(first.max(0.0), load_n);
        let mut v = 0.0;
        let mut out = Vec::with_capacity(pressure_mpa.len());
        with_fma(
            #[inline(always)]
            || {
                for step in pressure_mpa {
                    for (k, &p) in step.iter().enumerate() {
                        if k == at_subsample {
                            out.push(self.muscle.length_mm(x));
                        }
                        for _ in 0..self.substeps_per_subsample {
                            (x, v) = self.muscle.rk4_substep(x, v, p, load_n, self.dt_s);
                        }
                    }
                }
            },
        );
        out
    }
}

/// Adds the bias that makes the mean of `prediction[train]` equal the mean of `target[train]`.
pub fn match_training_mean(prediction: &mut [f64], target: &[f64], train: std::ops::Range<usize>) {
    let n = train.len() as f64;
    let bias = (target[train.clone()].iter().sum::<f64>() - prediction[train].iter().sum::<f64>()) / n;
    for p in prediction.iter_mut() {
        *p += bias;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn constant_pressure_stays_at_equilibrium() {
        let model = PhysicalModel::paper();
        let steps = vec![vec![0.3; 5]; 10];
        let l = model.lengths_mm(&steps, 100.0, 4);
        let m = Muscle::new(&PamParams {
            force_efficiency: 1.0,
            ..crate::pam::sets::paper_v1()
        });
        let expected = m.length_mm(m.static_displacement_m(0.3, 100.0));
        assert!(l.iter().all(|v| (v - expected).abs() < 1e-9));
    }

    #[test]
    fn bias_matches_training_mean() {
        let mut p = vec![1.0, 2.0, 3.0, 10.0];
        match_training_mean(&mut p, &[2.0, 3.0, 4.0, 0.0], 0..3);
        assert_eq!(p, vec![2.0, 3.0, 4.0, 11.0]);
    }
}
