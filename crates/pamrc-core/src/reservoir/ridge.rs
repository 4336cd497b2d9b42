//! Ridge readout (paper Eq. 4-5): W_out = (XᵀX + λI)⁻¹XᵀY on z-scored features.
//!
//! The data are never stored: [`Gram`] accumulates the augmented Gram matrix of
//! [x − s, 1, y − t] step by step (s, t: the first row, a shift that keeps the sums well
//! conditioned), in chunks of about [`CHUNK_BYTES`] folded in by a rank-k update with faer.
//! Memory is O((D + K)²) whatever the number of steps. From the Gram matrix follow the
//! training means and standard deviations (z-scoring, spec 2), the standardised normal
//! equations, and the validation error of any weights, so λ is chosen on a validation block
//! without a second pass.
//!
//! The "+1" bias of paper Eq. 3 is the readout's intercept; it is not penalised.
//!
//! **λ and the number of rows.** On z-scored features the diagonal of XᵀX is N (the rows
//! fitted), so an absolute λ ([`Lambda::Fixed`]) means less and less as N grows: λ = 1e-4 on
//! 4,000 rows is λ/N = 2.5e-8, no regularisation at all. [`Lambda::PerRow`] and
//! [`Lambda::ValidatePerRow`] give λ per row: Eq. 5 is solved with λ = λ'·N, i.e. it penalises
//! the weights against the *mean* squared error (XᵀX/N + λ'I), so λ' means the same for any
//! training length (issue 25). The absolute forms keep their meaning (the server's `Train`,
//! `paper-v1` results).

use faer::linalg::matmul::{
    self,
    triangular::{self, BlockStructure},
};
use faer::linalg::solvers::Solve;
use faer::{Accum, Mat, MatRef, Par, Side};
use serde::{Deserialize, Serialize};

use super::ReservoirError;

/// Bytes of pending rows gathered before one rank-k update of the Gram matrix: large enough
/// to amortise the update for narrow designs, small enough for wide ones (600-node ESNs).
pub const CHUNK_BYTES: usize = 512 * 1024;
/// Bounds on the rows per update.
const CHUNK_ROWS_RANGE: (usize, usize) = (32, 4096);
/// Widest design (features + bias + outputs) updated panel by panel rather than by faer's
/// triangular product.
const PANEL_MAX_WIDTH: usize = 64;
/// Columns per panel: the width of faer's f64 register tile.
const PANEL_COLS: usize = 8;

fn chunk_rows(width: usize) -> usize {
    (CHUNK_BYTES / (8 * width.max(1))).clamp(CHUNK_ROWS_RANGE.0, CHUNK_ROWS_RANGE.1)
}
/// Default ridge parameter (spec 2).
pub const DEFAULT_LAMBDA: f64 = 1e-4;
/// λ candidates for validation (spec 2): 10⁻⁸ … 10⁰.
pub const LAMBDA_GRID: [f64; 9] = [1e-8, 1e-7, 1e-6, 1e-5, 1e-4, 1e-3, 1e-2, 1e-1, 1e0];
/// Fraction of a training block held out to choose λ (spec 2: the last 10%).
pub const VALIDATION_FRACTION: f64 = 0.1;
/// λ' per row (λ = λ'·N): the decade grid of the closed-loop experiments, 10⁻⁸ … 10⁰
/// (issue 25). 10⁻⁸ is the old absolute default 1e-4 on ~10⁴ rows; 10⁰ weighs the penalty
/// like the whole mean squared error of a unit-variance feature.
pub const LAMBDA_PER_ROW_GRID: [f64; 9] = [1e-8, 1e-7, 1e-6, 1e-5, 1e-4, 1e-3, 1e-2, 1e-1, 1e0];

/// How λ is set.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Lambda {
    /// This value.
    Fixed(f64),
    /// The candidate with the lowest NMSE on the validation block; then refit on all data.
    Validate(Vec<f64>),
    /// λ' per row: Eq. 5 with λ = λ'·N, N the rows fitted (see the module doc).
    PerRow(f64),
    /// [`Lambda::Validate`] over per-row candidates: each fitted on the fit block with
    /// λ'·N_fit, the best refitted on all rows with λ'·N.
    ValidatePerRow(Vec<f64>),
}

impl Lambda {
    /// Validation over [`LAMBDA_GRID`].
    pub fn grid() -> Self {
        Lambda::Validate(LAMBDA_GRID.to_vec())
    }

    /// Validation over [`LAMBDA_PER_ROW_GRID`].
    pub fn per_row_grid() -> Self {
        Lambda::ValidatePerRow(LAMBDA_PER_ROW_GRID.to_vec())
    }

    /// λ' per row of a per-row setting: the value of [`Lambda::PerRow`], none otherwise.
    pub fn per_row(&self) -> Option<f64> {
        match self {
            Lambda::PerRow(l) => Some(*l),
            _ => None,
        }
    }
}

/// The absolute λ of Eq. 5 for λ' per row on `rows` rows: λ'·N. The one product every path
/// uses (in-process training and the λ a server's `Train` is sent), so both give the same bits.
pub fn lambda_from_per_row(per_row: f64, rows: u64) -> f64 {
    per_row * rows as f64
}

/// Streaming augmented Gram matrix of [x − s, 1, y − t].
#[derive(Debug, Clone)]
pub struct Gram {
    dim: usize,
    outputs: usize,
    shift_x: Vec<f64>,
    shift_y: Vec<f64>,
    shifted: bool,
    /// Lower triangle of the (D+1+K)² Gram matrix.
    gram: Mat<f64>,
    /// Pending rows, each a contiguous run of D+1+K values (a column-major (D+1+K) x rows
    /// matrix).
    chunk: Vec<f64>,
    rows_in_chunk: usize,
    count: u64,
}

impl Gram {
    /// An empty accumulator for `dim` features and `outputs` targets.
    pub fn new(dim: usize, outputs: usize) -> Self {
        let p = dim + 1 + outputs;
        Self {
            dim,
            outputs,
            shift_x: vec![0.0; dim],
            shift_y: vec![0.0; outputs],
            shifted: false,
            gram: Mat::zeros(p, p),
            chunk: vec![0.0; p * chunk_rows(p)],
            rows_in_chunk: 0,
            count: 0,
        }
    }

    /// An empty accumulator that uses the same shift as `other` (so their sums can be added).
    pub fn like(other: &Gram) -> Self {
        let mut g = Self::new(other.dim, other.outputs);
        g.shift_x.clone_from(&other.shift_x);
        g.shift_y.clone_from(&other.shift_y);
        g.shifted = other.shifted;
        g
    }

    /// Number of rows so far.
    pub fn count(&self) -> u64 {
        self.count
    }

    /// Feature dimension D.
    pub fn dim(&self) -> usize {
        self.dim
    }

    /// Adds one row x (D values) with targets y (K values).
    #[inline]
    pub fn push(&mut self, x: &[f64], y: &[f64]) {
        debug_assert_eq!(x.len(), self.dim);
        debug_assert_eq!(y.len(), self.outputs);
        if !self.shifted {
            self.shift_x.copy_from_slice(x);
            self.shift_y.copy_from_slice(y);
            self.shifted = true;
        }
        // Row r of the data is the contiguous column r of the pending matrix.
        let d = self.dim;
        let p = self.width();
        let start = self.rows_in_chunk * p;
        let col = &mut self.chunk[start..start + p];
        for ((dst, &v), &s) in col[..d].iter_mut().zip(x).zip(&self.shift_x) {
            *dst = v - s;
        }
        col[d] = 1.0;
        for ((dst, &v), &s) in col[d + 1..].iter_mut().zip(y).zip(&self.shift_y) {
            *dst = v - s;
        }
        self.rows_in_chunk += 1;
        self.count += 1;
        if start + p == self.chunk.len() {
            self.flush();
        }
    }

    /// Values per pending row: D features, the bias 1, K outputs.
    fn width(&self) -> usize {
        self.dim + 1 + self.outputs
    }

    /// Folds the pending rows into the Gram matrix: G += CCᵀ with C the transposed chunk
    /// (lower triangle).
    fn flush(&mut self) {
        if self.rows_in_chunk == 0 {
            return;
        }
        let p = self.width();
        let cols = MatRef::from_column_major_slice(&self.chunk[..p * self.rows_in_chunk], p, self.rows_in_chunk);
        if p <= PANEL_MAX_WIDTH {
            // Narrow designs: a generic triangular update computes whole 24 x 8 register
            // tiles and so about twice the lower triangle. Panels of PANEL_COLS columns,
            // each from its diagonal down, keep the work near the triangle.
            for j0 in (0..p).step_by(PANEL_COLS) {
                let w = PANEL_COLS.min(p - j0);
                matmul::matmul(
                    self.gram.as_mut().submatrix_mut(j0, j0, p - j0, w),
                    Accum::Add,
                    cols.subrows(j0, p - j0),
                    cols.subrows(j0, w).transpose(),
                    1.0,
                    Par::Seq,
                );
            }
        } else {
            triangular::matmul(
                self.gram.as_mut(),
                BlockStructure::TriangularLower,
                Accum::Add,
                cols,
                BlockStructure::Rectangular,
                cols.transpose(),
                BlockStructure::Rectangular,
                1.0,
                Par::Seq,
            );
        }
        self.rows_in_chunk = 0;
    }

    /// NMSE (paper Eq. 8) of `readout` on the rows summarised here, per output.
    pub fn nmse(&mut self, readout: &Readout) -> Result<Vec<f64>, ReservoirError> {
        if readout.dim != self.dim || readout.outputs != self.outputs {
            return Err(ReservoirError::InvalidReadout(format!(
                "readout is {} x {} but the data are {} x {}",
                readout.dim, readout.outputs, self.dim, self.outputs
            )));
        }
        let g = self.symmetric();
        let (d, k) = (self.dim, self.outputs);
        // ŷ − y = wᵀ(x − s) + (b + wᵀs − t) − (y − t): weights and intercept in the shifted frame.
        let w = Mat::from_fn(d, k, |j, c| readout.weights[c * d + j]);
        let c = (0..k)
            .map(|c| readout.bias[c] + (0..d).map(|j| w[(j, c)] * self.shift_x[j]).sum::<f64>() - self.shift_y[c])
            .collect();
        let sol = ShiftedSolution { w, c };
        Ok((0..k).map(|out| nmse_one(&g, d, out, &sol)).collect())
    }

    /// The full symmetric Gram matrix (pending rows folded in).
    fn symmetric(&mut self) -> Mat<f64> {
        self.flush();
        let p = self.gram.nrows();
        Mat::from_fn(p, p, |i, j| if i >= j { self.gram[(i, j)] } else { self.gram[(j, i)] })
    }
}

/// Weights in the shifted frame: ŷ = wᵀ(x − s) + c + t.
struct ShiftedSolution {
    /// D x K.
    w: Mat<f64>,
    /// K intercepts.
    c: Vec<f64>,
}

/// Solves the z-scored ridge problem (Eq. 5) from a symmetric Gram matrix.
fn solve(g: &Mat<f64>, dim: usize, outputs: usize, lambda: f64) -> Result<ShiftedSolution, ReservoirError> {
    let n = g[(dim, dim)];
    if n < 1.0 {
        return Err(ReservoirError::Training("no training rows".into()));
    }
    let mx: Vec<f64> = (0..dim).map(|j| g[(j, dim)] / n).collect();
    let my: Vec<f64> = (0..outputs).map(|c| g[(dim + 1 + c, dim)] / n).collect();
    // Centred scatter and standard deviations (population, training statistics).
    let scale: Vec<f64> = (0..dim)
        .map(|j| {
            let var = (g[(j, j)] - n * mx[j] * mx[j]).max(0.0) / n;
            let sd = var.sqrt();
            // A constant column carries nothing; keep it unscaled so its weight stays 0.
            if sd > 1e-12 * (1.0 + mx[j].abs()) {
                sd
            } else {
                1.0
            }
        })
        .collect();
    let a = Mat::from_fn(dim, dim, |i, j| {
        let cij = g[(i, j)] - n * mx[i] * mx[j];
        cij / (scale[i] * scale[j]) + if i == j { lambda } else { 0.0 }
    });
    let b = Mat::from_fn(dim, outputs, |j, c| {
        (g[(dim + 1 + c, j)] - n * mx[j] * my[c]) / scale[j]
    });
    let beta = if dim == 0 {
        Mat::zeros(0, outputs)
    } else {
        let llt = a.llt(Side::Lower).map_err(|_| {
            ReservoirError::Training(format!(
                "the normal equations are singular at lambda = {lambda}; use lambda > 0 or fewer collinear features"
            ))
        })?;
        llt.solve(&b)
    };
    let w = Mat::from_fn(dim, outputs, |j, c| beta[(j, c)] / scale[j]);
    let c = (0..outputs)
        .map(|k| my[k] - (0..dim).map(|j| w[(j, k)] * mx[j]).sum::<f64>())
        .collect();
    if w.col_iter().any(|col| col.iter().any(|v| !v.is_finite())) {
        return Err(ReservoirError::Training(format!(
            "non-finite weights at lambda = {lambda}"
        )));
    }
    Ok(ShiftedSolution { w, c })
}

/// NMSE (Eq. 8) of output `k` of `sol` on the rows summarised by `g`:
/// SSE = yᵀy − 2θᵀXᵀy + θᵀXᵀXθ with θ = [w; c] in the shifted frame.
fn nmse_one(g: &Mat<f64>, dim: usize, k: usize, sol: &ShiftedSolution) -> f64 {
    let n = g[(dim, dim)];
    let yk = dim + 1 + k;
    let theta: Vec<f64> = (0..dim)
        .map(|j| sol.w[(j, k)])
        .chain(std::iter::once(sol.c[k]))
        .collect();
    let mut quad = 0.0;
    let mut cross = 0.0;
    for (i, ti) in theta.iter().enumerate() {
        cross += ti * g[(yk, i)];
        let row: f64 = theta.iter().enumerate().map(|(j, tj)| g[(i, j)] * tj).sum();
        quad += ti * row;
    }
    let sse = (g[(yk, yk)] - 2.0 * cross + quad).max(0.0);
    let mean = g[(yk, dim)] / n;
    let var = g[(yk, yk)] / n - mean * mean;
    if var > 0.0 {
        sse / n / var
    } else {
        f64::INFINITY
    }
}

/// Mean over outputs of the NMSE (Eq. 8) of `sol` on the rows summarised by `g`.
fn nmse_on(g: &Mat<f64>, dim: usize, outputs: usize, sol: &ShiftedSolution) -> f64 {
    (0..outputs).map(|k| nmse_one(g, dim, k, sol)).sum::<f64>() / outputs as f64
}

/// Training data for a readout: a fit block and an optional validation block.
#[derive(Debug, Clone)]
pub struct RidgeData {
    fit: Gram,
    validation: Option<Gram>,
}

/// A trained readout plus what training measured.
#[derive(Debug, Clone)]
pub struct Trained {
    /// The readout (its `lambda` is the absolute λ of Eq. 5 it was solved with).
    pub readout: Readout,
    /// NMSE on the validation block at the chosen λ (before the refit), if validated.
    pub validation_nmse: Option<f64>,
    /// λ' per row, when λ was given per row ([`Lambda::PerRow`], [`Lambda::ValidatePerRow`]).
    pub lambda_per_row: Option<f64>,
}

impl RidgeData {
    /// Empty data for `dim` features and `outputs` targets.
    pub fn new(dim: usize, outputs: usize) -> Self {
        Self {
            fit: Gram::new(dim, outputs),
            validation: None,
        }
    }

    /// Adds a fit row.
    pub fn push(&mut self, x: &[f64], y: &[f64]) {
        self.fit.push(x, y);
    }

    /// Adds a validation row.
    pub fn push_validation(&mut self, x: &[f64], y: &[f64]) {
        if self.validation.is_none() {
            self.validation = Some(Gram::like(&self.fit));
        }
        if let Some(v) = self.validation.as_mut() {
            v.push(x, y);
        }
    }

    /// Adds row `index` of a block of `total` rows: the last [`VALIDATION_FRACTION`] go to
    /// validation.
    pub fn push_split(&mut self, index: usize, total: usize, x: &[f64], y: &[f64]) {
        let n_fit = total - ((total as f64 * VALIDATION_FRACTION).round() as usize).min(total.saturating_sub(1));
        if index < n_fit {
            self.push(x, y);
        } else {
            self.push_validation(x, y);
        }
    }

    /// Rows so far (fit + validation).
    pub fn count(&self) -> u64 {
        self.fit.count() + self.validation.as_ref().map_or(0, Gram::count)
    }

    /// Trains the readout. With [`Lambda::Validate`] (or [`Lambda::ValidatePerRow`]), each
    /// candidate is fitted on the fit block and scored on the validation block; the best is
    /// refitted on both.
    pub fn train(&mut self, lambda: &Lambda) -> Result<Trained, ReservoirError> {
        let dim = self.fit.dim;
        let outputs = self.fit.outputs;
        let g_fit = self.fit.symmetric();
        let g_val = self.validation.as_mut().map(Gram::symmetric);
        let g_all = match &g_val {
            Some(v) => &g_fit + v,
            None => g_fit.clone(),
        };
        let rows_all = self.count();
        let rows_fit = self.fit.count();
        let check = |l: f64| {
            if l.is_finite() && l >= 0.0 {
                Ok(l)
            } else {
                Err(ReservoirError::Training(format!(
                    "lambda must be finite and >= 0, got {l}"
                )))
            }
        };
        let validate = |candidates: &[f64], per_row: bool| -> Result<(f64, f64), ReservoirError> {
            let g_val = g_val.as_ref().ok_or_else(|| {
                ReservoirError::Training("choosing lambda needs a validation block; none was collected".into())
            })?;
            if candidates.is_empty() || candidates.iter().any(|l| !(l.is_finite() && *l >= 0.0)) {
                return Err(ReservoirError::Training(
                    "lambda candidates must be a non-empty list of finite values >= 0".into(),
                ));
            }
            let mut best: Option<(f64, f64)> = None;
            for &l in candidates {
                let abs = if per_row { lambda_from_per_row(l, rows_fit) } else { l };
                let Ok(sol) = solve(&g_fit, dim, outputs, abs) else {
                    continue;
                };
                let e = nmse_on(g_val, dim, outputs, &sol);
                if e.is_finite() && best.is_none_or(|(_, be)| e < be) {
                    best = Some((l, e));
                }
            }
            best.ok_or_else(|| ReservoirError::Training("no lambda candidate gave a finite validation error".into()))
        };
        let (chosen, validation_nmse, lambda_per_row) = match lambda {
            Lambda::Fixed(l) => (check(*l)?, None, None),
            Lambda::PerRow(l) => (lambda_from_per_row(check(*l)?, rows_all), None, Some(*l)),
            Lambda::Validate(candidates) => {
                let (l, e) = validate(candidates, false)?;
                (l, Some(e), None)
            }
            Lambda::ValidatePerRow(candidates) => {
                let (l, e) = validate(candidates, true)?;
                (lambda_from_per_row(l, rows_all), Some(e), Some(l))
            }
        };
        let sol = solve(&g_all, dim, outputs, chosen)?;
        let fx = &self.fit.shift_x;
        let fy = &self.fit.shift_y;
        let weights = (0..outputs)
            .flat_map(|k| (0..dim).map(move |j| (j, k)))
            .map(|(j, k)| sol.w[(j, k)])
            .collect();
        let bias = (0..outputs)
            .map(|k| sol.c[k] + fy[k] - (0..dim).map(|j| sol.w[(j, k)] * fx[j]).sum::<f64>())
            .collect();
        Ok(Trained {
            readout: Readout {
                dim,
                outputs,
                weights,
                bias,
                lambda: chosen,
                n_train: self.count(),
            },
            validation_nmse,
            lambda_per_row,
        })
    }
}

impl RidgeData {
    /// The validation NMSE (Eq. 8, mean over outputs) of each λ' per row: fitted on the fit
    /// block with λ'·N_fit, scored on the validation block; `None` where the fit fails or no
    /// validation block was collected. What [`Lambda::ValidatePerRow`] compares.
    pub fn validation_nmse_per_row(&mut self, per_row: &[f64]) -> Vec<Option<f64>> {
        let dim = self.fit.dim;
        let outputs = self.fit.outputs;
        let rows_fit = self.fit.count();
        let g_fit = self.fit.symmetric();
        let Some(g_val) = self.validation.as_mut().map(Gram::symmetric) else {
            return vec![None; per_row.len()];
        };
        per_row
            .iter()
            .map(|&l| {
                solve(&g_fit, dim, outputs, lambda_from_per_row(l, rows_fit))
                    .ok()
                    .map(|sol| nmse_on(&g_val, dim, outputs, &sol))
                    .filter(|e| e.is_finite())
            })
            .collect()
    }
}

/// A trained linear readout ŷ = Wᵀx + b (paper Eq. 4), in raw sensor units.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Readout {
    /// D, features per step.
    pub dim: usize,
    /// K, outputs.
    pub outputs: usize,
    /// K x D weights, row-major: `weights[k * D + j]`.
    pub weights: Vec<f64>,
    /// K intercepts (the bias row of W_out).
    pub bias: Vec<f64>,
    /// λ used.
    pub lambda: f64,
    /// Rows it was trained on.
    pub n_train: u64,
}

impl Readout {
    /// A readout from explicit weights (K x D row-major) and intercepts.
    pub fn from_weights(dim: usize, weights: Vec<f64>, bias: Vec<f64>) -> Result<Self, ReservoirError> {
        let outputs = bias.len();
        if outputs == 0 || weights.len() != dim * outputs {
            return Err(ReservoirError::InvalidReadout(format!(
                "{} weights and {} intercepts do not make a {dim}-feature readout",
                weights.len(),
                outputs
            )));
        }
        if weights.iter().chain(&bias).any(|w| !w.is_finite()) {
            return Err(ReservoirError::InvalidReadout("weights must be finite".into()));
        }
        Ok(Self {
            dim,
            outputs,
            weights,
            bias,
            lambda: 0.0,
            n_train: 0,
        })
    }

    /// Output k for state x.
    #[inline]
    pub fn predict_output(&self, x: &[f64], k: usize) -> f64 {
        let w = &self.weights[k * self.dim..(k + 1) * self.dim];
        w.iter().zip(x).map(|(a, b)| a * b).sum::<f64>() + self.bias[k]
    }

    /// Output 0 for state x.
    #[inline]
    pub fn predict(&self, x: &[f64]) -> f64 {
        self.predict_output(x, 0)
    }

    /// Every output for state x.
    pub fn predict_all(&self, x: &[f64]) -> Vec<f64> {
        (0..self.outputs).map(|k| self.predict_output(x, k)).collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::pam::noise;
    use rand::Rng;

    #[test]
    fn hand_solved_single_feature() {
        // x = [1, 2, 3], y = [1, 3, 2]: mean x = 2, var x = 2/3, Cxx = 2, Cxy = 1.
        // z-scored: (3 + λ) β = 1/√(2/3); w = β/√(2/3) = 3/(2(3 + λ)); b = ȳ − w x̄.
        for lambda in [0.0, 1.0, 0.25] {
            let mut d = RidgeData::new(1, 1);
            for (x, y) in [(1.0, 1.0), (2.0, 3.0), (3.0, 2.0)] {
                d.push(&[x], &[y]);
            }
            let r = d.train(&Lambda::Fixed(lambda)).unwrap().readout;
            let w = 3.0 / (2.0 * (3.0 + lambda));
            assert!((r.weights[0] - w).abs() < 1e-12, "{lambda}: {} vs {w}", r.weights[0]);
            assert!((r.bias[0] - (2.0 - 2.0 * w)).abs() < 1e-12);
        }
    }

    #[test]
    fn matches_direct_normal_equations() {
        // One panel, several panels with a ragged last one, and faer's triangular product.
        for d in [6, 25, PANEL_MAX_WIDTH + 6] {
            matches_direct_normal_equations_at(d);
        }
    }

    fn matches_direct_normal_equations_at(d: usize) {
        // Independent path: nalgebra on the explicitly z-scored design, many chunks.
        let mut rng = noise::stream(11, "test/ridge");
        let n = 3000;
        let xs: Vec<Vec<f64>> = (0..n)
            .map(|_| (0..d).map(|j| 100.0 * j as f64 + rng.random::<f64>()).collect())
            .collect();
        let ys: Vec<f64> = xs
            .iter()
            .map(|x| x.iter().enumerate().map(|(j, v)| (j as f64 - 2.0) * v).sum::<f64>() + rng.random::<f64>())
            .collect();
        let lambda = 0.5;
        let mut data = RidgeData::new(d, 1);
        for (x, y) in xs.iter().zip(&ys) {
            data.push(x, &[*y]);
        }
        let r = data.train(&Lambda::Fixed(lambda)).unwrap().readout;

        let mean: Vec<f64> = (0..d)
            .map(|j| xs.iter().map(|x| x[j]).sum::<f64>() / n as f64)
            .collect();
        let sd: Vec<f64> = (0..d)
            .map(|j| (xs.iter().map(|x| (x[j] - mean[j]).powi(2)).sum::<f64>() / n as f64).sqrt())
            .collect();
        let ym = ys.iter().sum::<f64>() / n as f64;
        let z = nalgebra::DMatrix::from_fn(n, d, |i, j| (xs[i][j] - mean[j]) / sd[j]);
        let yc = nalgebra::DVector::from_iterator(n, ys.iter().map(|y| y - ym));
        let a = z.transpose() * &z + nalgebra::DMatrix::identity(d, d) * lambda;
        let beta = a.lu().solve(&(z.transpose() * yc)).unwrap();
        for j in 0..d {
            let w = beta[j] / sd[j];
            assert!(
                (r.weights[j] - w).abs() < 1e-10 * (1.0 + w.abs()),
                "d = {d}, {j}: {} vs {w}",
                r.weights[j]
            );
        }
        let b = ym - (0..d).map(|j| beta[j] / sd[j] * mean[j]).sum::<f64>();
        assert!((r.bias[0] - b).abs() < 1e-8, "{} vs {b}", r.bias[0]);
    }

    #[test]
    fn validation_picks_a_lambda_and_reports_nmse() {
        let mut rng = noise::stream(3, "test/ridge-val");
        let mut data = RidgeData::new(3, 1);
        for i in 0..2000 {
            let x: Vec<f64> = (0..3).map(|_| rng.random::<f64>()).collect();
            let y = 2.0 * x[0] - x[1] + 0.01 * rng.random::<f64>();
            data.push_split(i, 2000, &x, &[y]);
        }
        let t = data.train(&Lambda::grid()).unwrap();
        assert!(LAMBDA_GRID.contains(&t.readout.lambda));
        assert!(t.validation_nmse.unwrap() < 1e-3);
        assert!((t.readout.weights[0] - 2.0).abs() < 0.01);
        assert_eq!(t.readout.n_train, 2000);
    }

    #[test]
    fn gram_nmse_equals_direct_nmse() {
        let mut rng = noise::stream(5, "test/ridge-nmse");
        let mut data = RidgeData::new(2, 1);
        let rows: Vec<([f64; 2], f64)> = (0..700)
            .map(|_| {
                let x = [rng.random::<f64>() * 10.0 + 50.0, rng.random::<f64>()];
                (x, 0.5 * x[0] - 2.0 * x[1] + rng.random::<f64>())
            })
            .collect();
        for (x, y) in &rows[..500] {
            data.push(x, &[*y]);
        }
        let r = data.train(&Lambda::Fixed(1e-3)).unwrap().readout;
        let mut test = Gram::new(2, 1);
        for (x, y) in &rows[500..] {
            test.push(x, &[*y]);
        }
        let pred: Vec<f64> = rows[500..].iter().map(|(x, _)| r.predict(x)).collect();
        let target: Vec<f64> = rows[500..].iter().map(|(_, y)| *y).collect();
        let direct = crate::reservoir::metrics::nmse(&pred, &target);
        let via_gram = test.nmse(&r).unwrap()[0];
        assert!(
            (direct - via_gram).abs() < 1e-9 * (1.0 + direct),
            "{direct} vs {via_gram}"
        );
    }

    #[test]
    fn constant_column_gets_zero_weight() {
        let mut data = RidgeData::new(2, 1);
        for i in 0..50 {
            let x = i as f64;
            data.push(&[x, 5.0], &[3.0 * x + 1.0]);
        }
        let r = data.train(&Lambda::Fixed(1e-9)).unwrap().readout;
        assert!(r.weights[1].abs() < 1e-12);
        assert!((r.predict(&[10.0, 5.0]) - 31.0).abs() < 1e-6);
    }

    fn noisy_rows(n: usize, seed: u64) -> Vec<([f64; 3], f64)> {
        let mut rng = noise::stream(seed, "test/ridge-per-row");
        (0..n)
            .map(|_| {
                let x = [rng.random::<f64>(), 10.0 + rng.random::<f64>(), rng.random::<f64>()];
                let y = 2.0 * x[0] - x[1] + 0.5 * x[2] + 0.1 * rng.random::<f64>();
                (x, y)
            })
            .collect()
    }

    #[test]
    fn per_row_lambda_is_lambda_times_the_rows() {
        let rows = noisy_rows(500, 1);
        let mut a = RidgeData::new(3, 1);
        let mut b = RidgeData::new(3, 1);
        for (x, y) in &rows {
            a.push(x, &[*y]);
            b.push(x, &[*y]);
        }
        let per_row = a.train(&Lambda::PerRow(1e-2)).unwrap();
        let fixed = b.train(&Lambda::Fixed(1e-2 * 500.0)).unwrap();
        assert_eq!(per_row.readout, fixed.readout, "the same bits as the absolute λ'·N");
        assert_eq!(per_row.readout.lambda, 5.0);
        assert_eq!(per_row.lambda_per_row, Some(1e-2));
        assert_eq!(fixed.lambda_per_row, None);
    }

    #[test]
    fn per_row_lambda_means_the_same_for_any_number_of_rows() {
        // The same data twice: XᵀX and Xᵀy double, so λ = λ'·N doubles with them and the
        // weights are unchanged; an absolute λ is worth half as much on the doubled data.
        let rows = noisy_rows(300, 2);
        let fit = |times: usize, lambda: &Lambda| {
            let mut d = RidgeData::new(3, 1);
            for _ in 0..times {
                for (x, y) in &rows {
                    d.push(x, &[*y]);
                }
            }
            d.train(lambda).unwrap().readout
        };
        let (once, twice) = (fit(1, &Lambda::PerRow(0.1)), fit(2, &Lambda::PerRow(0.1)));
        for (a, b) in once.weights.iter().zip(&twice.weights) {
            assert!((a - b).abs() < 1e-12 * (1.0 + a.abs()), "{a} vs {b}");
        }
        let (once, twice) = (fit(1, &Lambda::Fixed(30.0)), fit(2, &Lambda::Fixed(30.0)));
        assert!(
            (once.weights[0] - twice.weights[0]).abs() > 1e-3,
            "an absolute λ's effect depends on N: {} vs {}",
            once.weights[0],
            twice.weights[0]
        );
    }

    #[test]
    fn validation_per_row_picks_from_its_grid_and_says_so() {
        let rows = noisy_rows(1000, 3);
        let mut d = RidgeData::new(3, 1);
        for (i, (x, y)) in rows.iter().enumerate() {
            d.push_split(i, rows.len(), x, &[*y]);
        }
        let scores = d.validation_nmse_per_row(&LAMBDA_PER_ROW_GRID);
        assert!(scores.iter().all(Option::is_some));
        let t = d.train(&Lambda::per_row_grid()).unwrap();
        let best = LAMBDA_PER_ROW_GRID
            .iter()
            .zip(&scores)
            .min_by(|a, b| a.1.unwrap().total_cmp(&b.1.unwrap()))
            .unwrap();
        assert_eq!(t.lambda_per_row, Some(*best.0));
        assert_eq!(t.validation_nmse, *best.1);
        assert_eq!(t.readout.lambda, best.0 * 1000.0);
        // Heavy regularisation loses the fit.
        assert!(scores[8].unwrap() > scores[0].unwrap());
        assert!(RidgeData::new(3, 1).validation_nmse_per_row(&[1e-3]) == vec![None]);
    }

    #[test]
    fn empty_and_bad_inputs_are_errors() {
        let mut data = RidgeData::new(2, 1);
        assert!(data.train(&Lambda::Fixed(1e-4)).is_err());
        data.push(&[1.0, 2.0], &[1.0]);
        assert!(data.train(&Lambda::grid()).is_err());
        assert!(data.train(&Lambda::Fixed(f64::NAN)).is_err());
        assert!(data.train(&Lambda::PerRow(-1.0)).is_err());
        assert!(data.train(&Lambda::ValidatePerRow(vec![])).is_err());
        assert!(Readout::from_weights(2, vec![1.0], vec![0.0]).is_err());
    }
}
