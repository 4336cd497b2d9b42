//! The capacity of many targets at once (spec Eq. 25):
//!
//! C\[z\] = 1 − min_w ⟨(z_n − wᵀx̃_n − b)²⟩ / ⟨(z_n − z̄)²⟩ = ‖Qᵀ(z − z̄)‖² / ‖z − z̄‖²,
//!
//! Q ∈ ℝ^{T×r} the left singular vectors of the centred (optionally standardised) states
//! that belong to the r singular values kept by Kubota's rank rule
//! σ_i² > σ₁²·N·ε_mach (N the number of state variables, ε_mach the f64 epsilon).
//!
//! Q is computed once, by faer's thin SVD (Householder QR first for a tall matrix, so
//! XᵀX is never formed). The targets of a block of up to [`BLOCK_COLS`] bases are then
//! written, [`ROW_TILE`] rows at a time, into one tile matrix by a [`TileSource`] (for
//! the bases: products of slices of the precomputed polynomial values, a delay being a slice
//! offset), and each tile is projected with one faer matmul QᵀZ (r × block), accumulated
//! over the tiles; Σz and Σz² are summed in the same pass that writes z. Tiling the rows
//! keeps the tile (512 KiB) in cache instead of streaming a T × B block through memory.
//! Blocks run in parallel (rayon). Since the columns of Q are orthogonal to the constant
//! vector up to rounding, Qᵀ(z − z̄) = Qᵀz − z̄·Qᵀ1 is formed with the stored Qᵀ1, and
//! ‖z − z̄‖² = Σz² − (Σz)²/T.

use faer::diag::Diag;
use faer::dyn_stack::{MemBuffer, MemStack};
use faer::linalg::matmul::matmul;
use faer::linalg::svd::{self, ComputeSvdVectors};
use faer::{Accum, Mat, MatRef, Par};
use rayon::prelude::*;

use super::basis::PolynomialTable;
use super::IpcError;
use crate::cancel::Cancel;

/// Rows of one target tile. 1024 rows × 64 targets of f64 is 512 KiB, which stays in the
/// L2 cache with the matching 1024 × r slice of Qᵀ while it is projected.
pub const ROW_TILE: usize = 1024;
/// Targets projected together by one matmul per row tile.
pub const BLOCK_COLS: usize = 64;

/// A denominator ‖z − z̄‖² below this fraction of Σz² means a constant target: its
/// capacity is 0 (it carries no information).
const CONSTANT_TARGET_REL: f64 = 1e-12;

/// Writes targets over row tiles for [`Projector::project`].
pub trait TileSource {
    /// Number of targets.
    fn targets(&self) -> usize;
    /// Called before the targets of the rows t0..t0+len are written, once per row tile
    /// and block of targets.
    fn prepare(&mut self, _t0: usize, _len: usize) {}
    /// Writes target `c` over the projector's rows t0..t0+col.len() into `col`, and returns
    /// (Σz, Σz²) over those rows.
    fn fill(&self, c: usize, t0: usize, col: &mut [f64]) -> (f64, f64);
}

/// Bases read from one polynomial table: target c is Π P̃_{d_i}(ζ_{n−k_i}) for the factors
/// `factors[c]`, row 0 of the projector being index `origin` of the table.
#[derive(Debug, Clone, Copy)]
pub struct TableTargets<'a> {
    /// Polynomial values of the input series.
    pub table: &'a PolynomialTable,
    /// Index in `table` of the input sample at the projector's first row (delay 0); every
    /// delay must be at most `origin`.
    pub origin: usize,
    /// (degree, delay) factors of each target.
    pub factors: &'a [&'a [(u32, u32)]],
}

impl TileSource for TableTargets<'_> {
    fn targets(&self) -> usize {
        self.factors.len()
    }

    #[inline]
    fn fill(&self, c: usize, t0: usize, col: &mut [f64]) -> (f64, f64) {
        let len = col.len();
        let start = self.origin + t0;
        fill_product(
            col,
            self.factors[c]
                .iter()
                .map(|&(d, k)| &self.table.degree(d)[start - k as usize..start - k as usize + len]),
        )
    }
}

/// The orthonormal basis Q of the state space, computed once.
#[derive(Debug, Clone)]
pub struct Projector {
    /// Q, T × r: the leading r left singular vectors.
    q: Mat<f64>,
    /// Qᵀ1: the r column sums of Q (zero up to rounding).
    q_sum: Vec<f64>,
    singular_values: Vec<f64>,
    /// Polled before every block of targets: once set, the remaining capacities are 0 and
    /// the caller reports the computation cancelled.
    cancel: Cancel,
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
        // Thin U only (no V), into a buffer we keep.
        let size = t.min(n);
        let mut q = Mat::<f64>::zeros(t, size);
        let mut sigma = Diag::<f64>::zeros(size);
        let par = Par::Seq;
        let scratch = svd::svd_scratch::<f64>(
            t,
            n,
            ComputeSvdVectors::Thin,
            ComputeSvdVectors::No,
            par,
            Default::default(),
        );
        svd::svd(
            x.as_ref(),
            sigma.as_mut(),
            Some(q.as_mut()),
            None,
            par,
            MemStack::new(&mut MemBuffer::new(scratch)),
            Default::default(),
        )
        .map_err(|e| IpcError::Svd(format!("{e:?}")))?;
        drop(x);
        let s: Vec<f64> = sigma.column_vector().iter().copied().collect();
        let rank = rank_by_kubota_rule(&s, n);
        q.truncate(t, rank);
        let q_sum = (0..rank).map(|i| q.col(i).iter().sum()).collect();
        Ok(Self {
            q,
            q_sum,
            singular_values: s,
            cancel: Cancel::never(),
        })
    }

    /// The rank r: number of singular values kept.
    pub fn rank(&self) -> usize {
        self.q.ncols()
    }

    /// Number of samples T.
    pub fn samples(&self) -> usize {
        self.q.nrows()
    }

    /// Polls `cancel` before every block of targets (see [`Projector::project`]).
    pub fn with_cancel(mut self, cancel: Cancel) -> Self {
        self.cancel = cancel;
        self
    }

    /// Whether the cancellation flag was set.
    pub fn is_cancelled(&self) -> bool {
        self.cancel.is_cancelled()
    }

    /// All singular values of the centred states, non-increasing.
    pub fn singular_values(&self) -> &[f64] {
        &self.singular_values
    }

    /// The capacity (Eq. 25) of every basis of `targets`, in order; blocks of
    /// [`BLOCK_COLS`] bases run in parallel.
    pub fn capacities(&self, targets: TableTargets<'_>) -> Vec<f64> {
        let blocks: Vec<Vec<f64>> = targets
            .factors
            .par_chunks(BLOCK_COLS)
            .map_init(
                || Workspace::new(self.rank()),
                |ws, factors| {
                    let mut out = Vec::with_capacity(factors.len());
                    self.project(&mut TableTargets { factors, ..targets }, ws, &mut out);
                    out
                },
            )
            .collect();
        blocks.concat()
    }

    /// Appends the capacity of every target of `source` to `out`, on this thread, in blocks
    /// of [`BLOCK_COLS`] targets, reusing `ws`.
    pub fn project(&self, source: &mut impl TileSource, ws: &mut Workspace, out: &mut Vec<f64>) {
        let n = source.targets();
        let t = self.samples();
        let r = self.rank();
        if r == 0 {
            out.extend(std::iter::repeat_n(0.0, n));
            return;
        }
        let tf = t as f64;
        for c0 in (0..n).step_by(BLOCK_COLS) {
            if self.cancel.is_cancelled() {
                out.extend(std::iter::repeat_n(0.0, n - c0));
                return;
            }
            let b = BLOCK_COLS.min(n - c0);
            ws.sum[..b].fill(0.0);
            ws.sumsq[..b].fill(0.0);
            let mut t0 = 0;
            while t0 < t {
                let len = ROW_TILE.min(t - t0);
                source.prepare(t0, len);
                for c in 0..b {
                    let col = &mut ws.tile.col_as_slice_mut(c)[..len];
                    let (s, s2) = source.fill(c0 + c, t0, col);
                    ws.sum[c] += s;
                    ws.sumsq[c] += s2;
                }
                matmul(
                    ws.acc.as_mut().subcols_mut(0, b),
                    if t0 == 0 { Accum::Replace } else { Accum::Add },
                    self.q.as_ref().subrows(t0, len).transpose(),
                    ws.tile.as_ref().submatrix(0, 0, len, b),
                    1.0,
                    Par::Seq,
                );
                t0 += len;
            }
            for c in 0..b {
                let mean = ws.sum[c] / tf;
                let den = ws.sumsq[c] - ws.sum[c] * mean;
                if den.is_nan() || den <= CONSTANT_TARGET_REL * ws.sumsq[c] {
                    out.push(0.0);
                    continue;
                }
                let num: f64 = ws
                    .acc
                    .col(c)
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

/// Most factors [`fill_product`] multiplies in one pass; more take extra passes.
const FUSED_FACTORS: usize = 6;
/// Rows per step of [`fill_product`]: two AVX-512 registers of f64.
const LANES: usize = 16;

/// Writes the elementwise product of the `factors` slices (each of `col.len()`) into `col`
/// and returns (Σz, Σz²).
#[inline]
pub fn fill_product<'s>(col: &mut [f64], factors: impl Iterator<Item = &'s [f64]>) -> (f64, f64) {
    let mut f: [&[f64]; FUSED_FACTORS] = [&[]; FUSED_FACTORS];
    let mut m = 0;
    let mut extra: Vec<&[f64]> = Vec::new();
    for s in factors {
        if m < FUSED_FACTORS {
            f[m] = s;
            m += 1;
        } else {
            extra.push(s);
        }
    }
    let sums = match m {
        0 => {
            col.fill(1.0);
            return (col.len() as f64, col.len() as f64);
        }
        1 => fused::<1>(col, &f),
        2 => fused::<2>(col, &f),
        3 => fused::<3>(col, &f),
        4 => fused::<4>(col, &f),
        5 => fused::<5>(col, &f),
        _ => fused::<6>(col, &f),
    };
    if extra.is_empty() {
        return sums;
    }
    for e in &extra {
        for (z, &p) in col.iter_mut().zip(e.iter()) {
            *z *= p;
        }
    }
    sum_and_sum_sq(col)
}

/// The product of the first M slices of `f` into `col` with (Σz, Σz²), in one pass of
/// LANES rows per step with lane-parallel partial sums, so that it vectorises.
#[inline(always)]
fn fused<const M: usize>(col: &mut [f64], f: &[&[f64]; FUSED_FACTORS]) -> (f64, f64) {
    let len = col.len();
    let f: [&[f64]; M] = std::array::from_fn(|j| &f[j][..len]);
    let mut s = [0.0; LANES];
    let mut s2 = [0.0; LANES];
    let mut out = col.chunks_exact_mut(LANES);
    let mut i = 0;
    for chunk in &mut out {
        let mut v: [f64; LANES] = std::array::from_fn(|l| f[0][i + l]);
        for fj in &f[1..] {
            let w: &[f64; LANES] = fj[i..i + LANES].try_into().unwrap_or(&[1.0; LANES]);
            for l in 0..LANES {
                v[l] *= w[l];
            }
        }
        chunk.copy_from_slice(&v);
        for l in 0..LANES {
            s[l] += v[l];
            s2[l] += v[l] * v[l];
        }
        i += LANES;
    }
    let mut sum: f64 = s.iter().sum();
    let mut sum_sq: f64 = s2.iter().sum();
    for (k, z) in out.into_remainder().iter_mut().enumerate() {
        let v: f64 = f.iter().map(|fj| fj[i + k]).product();
        *z = v;
        sum += v;
        sum_sq += v * v;
    }
    (sum, sum_sq)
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

    #[test]
    fn fill_product_matches_naive_for_any_factor_count() {
        let len = 37; // two full lanes of 16 and a tail of 5
        let slices: Vec<Vec<f64>> = (0..11)
            .map(|j| {
                (0..len)
                    .map(|i| 1.0 + ((i * 7 + j * 3) as f64 * 0.1).sin() * 0.5)
                    .collect()
            })
            .collect();
        for m in 0..=11 {
            let mut col = vec![0.0; len];
            let (s, s2) = fill_product(&mut col, slices[..m].iter().map(Vec::as_slice));
            for i in 0..len {
                let want: f64 = slices[..m].iter().map(|v| v[i]).product();
                assert!((col[i] - want).abs() < 1e-14, "m {m} row {i}");
            }
            assert!((s - col.iter().sum::<f64>()).abs() < 1e-12, "m {m}");
            assert!((s2 - col.iter().map(|v| v * v).sum::<f64>()).abs() < 1e-12, "m {m}");
        }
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
        let factors: [&[(u32, u32)]; 3] = [&[(1, 1)], &[(2, 0), (1, 2)], &[(1, 0)]];
        let c = proj.capacities(TableTargets {
            table: &table,
            origin,
            factors: &factors,
        });
        assert!((c[0] - 1.0).abs() < 1e-12, "{c:?}");
        assert!((c[1] - 1.0).abs() < 1e-12, "{c:?}");
        assert!(c[2] < 0.01, "{c:?}");
    }
}
