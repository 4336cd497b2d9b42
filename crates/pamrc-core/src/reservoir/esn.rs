//! Echo state network baseline (paper Eq. 14-15, spec 5):
//! x_t = tanh(A_cp W x_{t−1} + A_in W_in u_t), ŷ_t = W_outᵀ[x_t; 1].
//! W_ij ~ U[−1, 1] rescaled to spectral radius 1, W_in ~ U[−1, 1], A_in = 1.
//!
//! [`Esn::run_batch`] runs several couplings A_cp at once as the columns of one state matrix,
//! so the grid search of spec 5 costs one matrix product per step instead of one matrix-vector
//! product per grid point.

use faer::linalg::matmul::matmul;
use faer::{Accum, Mat, MatRef, Par};
use rand::Rng;

use super::ReservoirError;
use crate::pam::noise;

/// A_cp grid of spec 5: 0, 0.1, …, 1.2.
pub fn coupling_grid() -> Vec<f64> {
    (0..=12).map(|i| i as f64 / 10.0).collect()
}

/// A_in of spec 5.
pub const INPUT_SCALE: f64 = 1.0;

/// An ESN's fixed random weights.
#[derive(Debug, Clone)]
pub struct Esn {
    nodes: usize,
    /// N x N, spectral radius 1.
    w: Mat<f64>,
    /// N input weights.
    w_in: Vec<f64>,
}

impl Esn {
    /// Draws an N-node ESN from the stream `esn/<nodes>` of `seed`.
    pub fn new(nodes: usize, seed: u64) -> Result<Self, ReservoirError> {
        if nodes == 0 {
            return Err(ReservoirError::InvalidFeatures("an ESN needs at least one node".into()));
        }
        let mut rng = noise::stream(seed, &format!("esn/{nodes}"));
        let mut w = Mat::from_fn(nodes, nodes, |_, _| rng.random_range(-1.0..=1.0));
        let w_in = (0..nodes).map(|_| rng.random_range(-1.0..=1.0)).collect();
        let radius = w
            .eigenvalues()
            .map_err(|e| ReservoirError::Training(format!("ESN eigenvalues failed: {e:?}")))?
            .iter()
            .map(|z| z.norm())
            .fold(0.0, f64::max);
        if radius > 0.0 {
            w *= faer::Scale(1.0 / radius);
        }
        Ok(Self { nodes, w, w_in })
    }

    /// N.
    pub fn nodes(&self) -> usize {
        self.nodes
    }

    /// Runs the ESN from x = 0 over `inputs` for every coupling in `couplings` at once; calls
    /// `each(t, states)` after step t with the N x G state matrix (column g: coupling g).
    pub fn run_batch(&self, inputs: &[f64], couplings: &[f64], mut each: impl FnMut(usize, MatRef<'_, f64>)) {
        let n = self.nodes;
        let g = couplings.len();
        let mut x = Mat::<f64>::zeros(n, g);
        let mut y = Mat::<f64>::zeros(n, g);
        for (t, &u) in inputs.iter().enumerate() {
            matmul(y.as_mut(), Accum::Replace, self.w.as_ref(), x.as_ref(), 1.0, Par::Seq);
            for (col, &a_cp) in couplings.iter().enumerate() {
                for i in 0..n {
                    x[(i, col)] = (a_cp * y[(i, col)] + INPUT_SCALE * self.w_in[i] * u).tanh();
                }
            }
            each(t, x.as_ref());
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn spectral_radius_is_one() {
        let esn = Esn::new(30, 1).unwrap();
        let r = esn
            .w
            .eigenvalues()
            .unwrap()
            .iter()
            .map(|z| z.norm())
            .fold(0.0, f64::max);
        assert!((r - 1.0).abs() < 1e-9, "{r}");
    }

    #[test]
    fn batch_columns_equal_single_runs() {
        let esn = Esn::new(8, 2).unwrap();
        let inputs: Vec<f64> = (0..50).map(|i| (i as f64 * 0.3).sin() * 0.25 + 0.25).collect();
        let mut batch = Vec::new();
        esn.run_batch(&inputs, &[0.2, 0.9], |_, s| {
            batch.push(s.col(1).iter().copied().collect::<Vec<_>>())
        });
        let mut single = Vec::new();
        esn.run_batch(&inputs, &[0.9], |_, s| {
            single.push(s.col(0).iter().copied().collect::<Vec<_>>())
        });
        assert_eq!(batch, single);
        // Zero coupling: the state is a static map of the current input.
        let mut first = Vec::new();
        esn.run_batch(&inputs, &[0.0], |t, s| {
            if t == 10 {
                first = s.col(0).iter().copied().collect()
            }
        });
        for (x, w) in first.iter().zip(&esn.w_in) {
            assert!((x - (w * inputs[10]).tanh()).abs() < 1e-15);
        }
    }
}
