//! The capacity of many targets at once (spec Eq. 25):
//!
//! C[z] = 1 − min_w ⟨(z_n − wᵀx̃_n − b)²⟩ / ⟨(z_n − z̄)²⟩ = ‖Qᵀ(z − z̄)‖² / ‖z − z̄‖²,
//!
//! Q ∈ ℝ^{T×r} the left singular vectors of the centred (optionally standardised) states
//! that belong to the r singular values kept by Kubota's rank rule
//! σ_i² > σ₁²·N·ε_mach (N the number of state variables, ε_mach the f64 epsilon).
//!
//! Q is computed once, by faer's thin SVD (Householder QR first for a tall matrix, so
//! XᵀX is never formed). The targets are then built column by column into a tile of
//! [`ROW_TILE`] rows × up to [`BLOCK_COLS`] targets, straight from the precomputed
//! polynomial values (a delay is a slice offset), and projected with one faer matmul per
//! tile, accumulating Qᵀz for the whole block; Σz and Σz² are summed while the tile is hot.
//! Blocks run in parallel (rayon). Since the columns of Q are orthogonal to the constant
//! vector up to rounding, Qᵀ(z − z̄) = Qᵀz − z̄·Qᵀ1 is formed with the stored Qᵀ1, and
//! ‖z − z̄‖² = Σz² − (Σz)²/T.

use faer::linalg::matmul::matmul;
use faer::{Accum, Mat, MatRef, Par};
use rayon::prelude::*;

use super::basis::PolynomialTable;
use super::IpcError;

/// Rows of one target tile. 1024 rows × 64 targets of f64 is 512 KiB, which stays in the
/// L2 cache with the matching 1024 × r slice of Qᵀ while it is projected.
pub const ROW_TILE: usize = 1024;
/// Targets projected together by one matmul per row tile.
pub const BLOCK_COLS: usize = 64;

/// A denominator ‖z − z̄‖² below this fraction of Σz² means a constant target: its
/// capacity is 0 (it carries no information).
const CONSTANT_TARGET_REL: f64 = 1e-12;

/// One target z_n = Π P̃_{d_i}(ζ_{n−k_i}) over the projector's rows: its factors
/// (degree, delay) and the table of P̃ values they read.
#[derive(Debug, Clone, Copy)]
pub struct Target<'a> {
    /// Polynomial values of the (possibly permuted) input series.
    pub table: &'a PolynomialTable,
    /// (degree, delay) factors; every delay must be at most `origin`.
    pub factors: &'a [(u32, u32)],
    /// Index in `table` of the input sample at the projector's first row (delay 0).
    pub origin: usize,
}

/// The orthonormal basis Q of the state space, computed once.
#[derive(Debug, Clone)]
pub struct Projector {
    /// Qᵀ, r × T (column-major, so the Qᵀ slice of a row tile is contiguous).
    qt: Mat<f64>,
    /// Qᵀ1: the r column sums of Q (zero up to rounding).
    q_sum: Vec<f64>,
    singular_values: Vec<f64>,
}

impl Projector {
    /// The centred (and, if `standardize`, unit-variance) states' left singular vectors
    /// kept by the rank rule σ_i² > σ₁²·N·ε_mach. `states` is T × N, rows = time, finite.
    pub fn new(states: MatRef<'_, f64>, standardize: bool) -> Result<Self, IpcError> {
        let (t, n) = states.shape();
        let tf = t as f64;
        let mut x = Mat::<f64>::zeros(t, n);
        for j in 0..n {
            let col = states.col(j);
            let mean = col.iter().sum::<f64>() / tf;
            let scale = if standardize {
                let var = col.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / tf;
                let sd = var.sqrt();
                // A constant column stays zero after centring; leave it unscaled.
                if sd > f64::EPSILON * (1.0 + mean.abs()) {
                    1.0 / sd
                } else {
                    1.0
                }
            } else {
                1.0
            };
            let dst = x.col_as_slice_mut(j);
            for (d, v) in dst.iter_mut().zip(col.iter()) {
                *d = (v - mean) * scale;
            }
        }
        let svd = x.thin_svd().map_err(|e| IpcError::Svd(format!("{e:?}")))?;
        let s: Vec<f64> = svd.S().column_vector().iter().copied().collect();
        let rank = rank_by_kubota_rule(&s, n);
        let u = svd.U();
        let qt = Mat::from_fn(rank, t, |i, row| u[(row, i)]);
        let q_sum = (0..rank).map(|i| u.col(i).iter().sum()).collect();
        Ok(Self {
            qt,
            q_sum,
            singular_values: s,
        })
    }

    /// The rank r: number of singular values kept.
    pub fn rank(&self) -> usize {
        self.qt.nrows()
    }

    /// Number of samples T.
    pub fn samples(&self) -> usize {
        self.qt.ncols()
    }

    /// All singular values of the centred states, non-increasing.
    pub fn singular_values(&self) -> &[f64] {
        &self.singular_values
    }

    /// The capacity of every target (Eq. 25), in order, blocks of [`BLOCK_COLS`] targets in
    /// parallel.
    pub fn capacities(&self, targets: &[Target<'_>]) -> Vec<f64> {
        let blocks: Vec<Vec<f64>> = targets
            .par_chunks(BLOCK_COLS)
            .map_init(
                || Workspace::new(self.rank()),
                |ws, block| {
                    let mut out = Vec::with_capacity(block.len());
                    self.capacities_into(block, ws, &mut out);
                    out
                },
            )
            .collect();
        blocks.concat()
    }

    /// Appends the capacities of `targets` to `out`, on this thread, reusing `ws`.
    pub fn capacities_into(&self, targets: &[Target<'_>], ws: &mut Workspace, out: &mut Vec<f64>) {
        for block in targets.chunks(BLOCK_COLS) {
            self.block(block, ws, out);
        }
    }

    fn block(&self, targets: &[Target<'_>], ws: &mut Workspace, out: &mut Vec<f64>) {
        let t = self.samples();
        let r = self.rank();
        let b = targets.len();
        debug_assert!(b <= BLOCK_COLS);
        if r == 0 {
            out.extend(std::iter::repeat_n(0.0, b));
            return;
        }
        ws.sum[..b].fill(0.0);
        ws.sumsq[..b].fill(0.0);
        let mut t0 = 0;
        while t0 < t {
            let len = ROW_TILE.min(t - t0);
            for (c, target) in targets.iter().enumerate() {
                let col = &mut ws.tile.col_as_slice_mut(c)[..len];
                fill_target(col, target, t0);
                let (s, s2) = sum_and_sum_sq(col);
                ws.sum[c] += s;
                ws.sumsq[c] += s2;
            }
            matmul(
                ws.acc.as_mut().subcols_mut(0, b),
                if t0 == 0 { Accum::Replace } else { Accum::Add },
                self.qt.as_ref().subcols(t0, len),
                ws.tile.as_ref().submatrix(0, 0, len, b),
                1.0,
                Par::Seq,
            );
            t0 += len;
        }
        let tf = t as f64;
        for c in 0..b {
            let mean = ws.sum[c] / tf;
            let den = ws.sumsq[c] - ws.sum[c] * mean;
            if den.is_nan() || den <= CONSTANT_TARGET_REL * ws.sumsq[c] {
                out.push(0.0);
                continue;
            }
            let acc = ws.acc.col(c);
            let num: f64 = acc
                .iter()
                .zip(&self.q_sum)
                .map(|(&a, &q)| {
                    let v = a - mean * q;
                    v * v
                })
                .sum();
            out.push(num / den);
        }
    }
}

/// Kubota's rule: r = #{σ_i² > σ₁²·N·ε_mach} for the non-increasing singular values `s`
/// of a matrix with N columns (spec 3, "Capacity").
pub fn rank_by_kubota_rule(s: &[f64], n: usize) -> usize {
    let Some(&s1) = s.first() else {
        return 0;
    };
    let cut = s1 * s1 * n as f64 * f64::EPSILON;
    s.iter().filter(|&&v| v * v > cut).count()
}

/// Reusable buffers of one worker.
#[derive(Debug)]
pub struct Workspace {
    tile: Mat<f64>,
    acc: Mat<f64>,
    sum: Vec<f64>,
    sumsq: Vec<f64>,
}

impl Workspace {
    /// Buffers for a projector of rank `rank`.
    pub fn new(rank: usize) -> Self {
        Self {
            tile: Mat::zeros(ROW_TILE, BLOCK_COLS),
            acc: Mat::zeros(rank, BLOCK_COLS),
            sum: vec![0.0; BLOCK_COLS],
            sumsq: vec![0.0; BLOCK_COLS],
        }
    }
}

/// Writes z over rows t0..t0+len of the target: the product of its factors' slices.
#[inline]
fn fill_target(col: &mut [f64], target: &Target<'_>, t0: usize) {
    let len = col.len();
    let at = |d: u32, k: u32| {
        let start = target.origin + t0 - k as usize;
        &target.table.degree(d)[start..start + len]
    };
    let Some((&(d0, k0), rest)) = target.factors.split_first() else {
        col.fill(1.0);
        return;
    };
    col.copy_from_slice(at(d0, k0));
    for &(d, k) in rest {
        for (z, &p) in col.iter_mut().zip(at(d, k)) {
            *z *= p;
        }
    }
}

/// (Σx, Σx²) with eight independent partial sums, so the loop vectorises.
#[inline]
fn sum_and_sum_sq(x: &[f64]) -> (f64, f64) {
    let mut s = [0.0; 8];
    let mut s2 = [0.0; 8];
    let chunks = x.chunks_exact(8);
    let tail = chunks.remainder();
    for c in chunks {
        for i in 0..8 {
            s[i] += c[i];
            s2[i] += c[i] * c[i];
        }
    }
    let mut sum: f64 = s.iter().sum();
    let mut sum_sq: f64 = s2.iter().sum();
    for &v in tail {
        sum += v;
        sum_sq += v * v;
    }
    (sum, sum_sq)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::ipc::basis::PolynomialFamily;

    #[test]
    fn kubota_rank_rule_counts_by_hand() {
        // σ₁² N ε with σ₁ = 1, N = 3: cut ≈ 6.7e-16; 1e-8² = 1e-16 is below it.
        assert_eq!(rank_by_kubota_rule(&[1.0, 0.5, 1e-8], 3), 2);
        assert_eq!(rank_by_kubota_rule(&[1.0, 0.5, 1e-7], 3), 3);
        assert_eq!(rank_by_kubota_rule(&[0.0, 0.0], 2), 0);
        assert_eq!(rank_by_kubota_rule(&[], 0), 0);
    }

    #[test]
    fn sums_match_naive() {
        let x: Vec<f64> = (0..37).map(|i| (i as f64 * 0.37).sin()).collect();
        let (s, s2) = sum_and_sum_sq(&x);
        assert!((s - x.iter().sum::<f64>()).abs() < 1e-12);
        assert!((s2 - x.iter().map(|v| v * v).sum::<f64>()).abs() < 1e-12);
    }

    /// A target spanning several row tiles and a partial last tile: capacity of a state
    /// that is exactly P̃₁(ζ_{n−1}) + P̃₂(ζ_n)P̃₁(ζ_{n−2}) in its two columns.
    #[test]
    fn multi_tile_exact_fit() {
        use rand::Rng;
        let mut rng = crate::pam::noise::stream(5, "ipc/test/tiles");
        let t = 2 * ROW_TILE + 77;
        let origin = 2;
        let zeta: Vec<f64> = (0..t + origin).map(|_| rng.random_range(-1.0..1.0)).collect();
        let table = PolynomialTable::new(PolynomialFamily::Legendre, &zeta, 2);
        let p1 = table.degree(1);
        let p2 = table.degree(2);
        let states = Mat::from_fn(t, 2, |n, j| {
            let s = n + origin;
            if j == 0 {
                p1[s - 1]
            } else {
                p2[s] * p1[s - 2] + 0.5
            }
        });
        let proj = Projector::new(states.as_ref(), false).unwrap();
        assert_eq!(proj.rank(), 2);
        let f_a = [(1, 1)];
        let f_b = [(2, 0), (1, 2)];
        let f_c = [(1, 0)];
        let targets: Vec<Target<'_>> = [&f_a[..], &f_b[..], &f_c[..]]
            .iter()
            .map(|f| Target {
                table: &table,
                factors: f,
                origin,
            })
            .collect();
        let c = proj.capacities(&targets);
        assert!((c[0] - 1.0).abs() < 1e-12, "{c:?}");
        assert!((c[1] - 1.0).abs() < 1e-12, "{c:?}");
        assert!(c[2] < 0.01, "{c:?}");
    }
}
