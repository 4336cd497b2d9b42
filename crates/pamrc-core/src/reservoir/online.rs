//! Online readout learning: recursive least squares with a forgetting factor (RLS), least
//! mean squares (LMS, optionally normalised) and FORCE (Sussillo & Abbott 2009: RLS while
//! the loop is closed on the readout's own output). A learner updates a [`Readout`] in place,
//! the readout the ridge fit produces (K x D weights in raw sensor units plus K intercepts),
//! so the closed loop, the recordings and `GetReadout`/`PutReadout` need no second type.
//!
//! Conventions, shared by every learner:
//! - the regressor of step n is φ_n = [x_n; 1] (D state values and the constant of paper
//!   Eq. 3, whose weight is the readout's intercept; [`Intercept`] says how it is learned);
//! - the error is the a-priori error e_n = ŷ_n − y_n, ŷ_n = W_{n−1} x_n + b_{n−1}: the output
//!   the readout produced (and, in closed loop, fed back) before the update;
//! - one update per call, after the output: the weights of step n+1 are W_n;
//! - raw sensor units by default, as ReservoirPy; [`OnlineLearner::standardised`] learns in
//!   standard units z = (x − c)/s instead (the session's default, [`crate::session::OnlineSpec`]),
//!   where P₀ = I/α means the same for every sensor, and still updates the raw-unit readout.
//!
//! # RLS in factored form
//!
//! The inverse correlation matrix P (Haykin, *Adaptive Filter Theory*, 4th ed. 2002, ch. 9,
//! Table 9.1) is kept as P = U D Uᵀ, U unit upper triangular, D diagonal, and updated by
//! Bierman's UD measurement update (G. J. Bierman, *Factorization Methods for Discrete
//! Sequential Estimation*, 1977, §V.3; Thornton & Bierman 1977) with the forgetting factor
//! folded into D. Why this form rather than the textbook update followed by symmetrising
//! (P ← (P + Pᵀ)/2): the textbook update P ← λ⁻¹(P − k φᵀ P) subtracts two nearly equal
//! matrices and, with λ < 1 on raw sensor units (offsets of 100 N or 170 Ω beside
//! fluctuations of 0.02 mm), loses positive definiteness by round-off; symmetrising repairs
//! the symmetry but not the lost definiteness. In UD form P is symmetric by construction and
//! positive definite as long as every d_j > 0, which the update keeps: d_j ← d_j α_{j−1} /
//! (λ α_j) with 0 < λ ≤ α_{j−1} ≤ α_j. The cost is the same O(D²): about 3(D+1)²/2
//! multiply-adds per update, against about 2(D+1)² for the symmetrised textbook form.
//!
//! Nothing here allocates per update: the learner's scratch vectors are sized once.

use serde::{Deserialize, Serialize};
use thiserror::Error;

use super::Readout;

/// Default forgetting factor λ_f: 1, no forgetting (the recursion then equals the batch
/// least-squares fit, Haykin ch. 9).
pub const DEFAULT_FORGETTING_FACTOR: f64 = 1.0;
/// Default α of P₀ = I/α: 1, as Sussillo & Abbott 2009 (their P(0) = I/α, "α ... acts as a
/// learning rate", with α = 1 for rates of order one). It is the weight, in units of
/// feature², of the starting readout against the data.
pub const DEFAULT_ALPHA: f64 = 1.0;
/// ReservoirPy 0.4.2's default α (`reservoirpy.nodes.RLS(alpha=1e-6)`), for comparisons.
pub const RESERVOIRPY_DEFAULT_ALPHA: f64 = 1e-6;
/// Default learning rate: 0.1 of normalised LMS (stable for 0 < μ < 2 whatever the scale
/// of the features, Haykin ch. 6).
pub const DEFAULT_LEARNING_RATE: f64 = 0.1;
/// Upper bound of the normalised-LMS step μ (exclusive): NLMS converges in the mean square
/// for 0 < μ < 2 (Haykin, *Adaptive Filter Theory*, 4th ed., ch. 6, Eq. 6.24).
pub const NLMS_MAX_LEARNING_RATE: f64 = 2.0;
/// Largest value a diagonal entry of D may take before an update is refused (P has grown
/// past anything a readout can use: the features have not excited some direction for a long
/// time while λ_f < 1, "covariance wind-up"). Far below `f64::MAX`, so the refusal comes
/// before any overflow.
pub const MAX_P_DIAGONAL: f64 = 1e250;

/// Errors of online learning; each names the setting (or the value) and what to do.
#[derive(Debug, Error, Clone, PartialEq)]
#[non_exhaustive]
pub enum OnlineError {
    /// A setting is out of its range.
    #[error("online learning: {field} = {value} is invalid: {fix}")]
    Setting {
        /// The setting, as named in the settings structs (`forgetting_factor`, `alpha`, ...).
        field: &'static str,
        /// The value given.
        value: String,
        /// What to do.
        fix: String,
    },
    /// A state, target or readout has the wrong size.
    #[error("online learning: {0}")]
    Shape(String),
    /// A state or target value is not finite.
    #[error("online learning: {what} value {index} is not finite ({value}); feed finite states and targets")]
    NonFinite {
        /// `state` or `target`.
        what: &'static str,
        /// Index of the value.
        index: usize,
        /// The value.
        value: f64,
    },
    /// The learner's state left the range where it is meaningful; the update was not applied.
    #[error("online learning stopped: {0}")]
    Diverged(String),
}

impl OnlineError {
    /// The setting a [`OnlineError::Setting`] names.
    pub fn field(&self) -> Option<&'static str> {
        match self {
            OnlineError::Setting { field, .. } => Some(field),
            _ => None,
        }
    }

    pub(crate) fn setting(field: &'static str, value: impl std::fmt::Display, fix: impl Into<String>) -> Self {
        OnlineError::Setting {
            field,
            value: value.to_string(),
            fix: fix.into(),
        }
    }
}

/// How a learner treats the readout's intercept b (the weight of the constant 1 of paper
/// Eq. 3).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Intercept {
    /// The intercept is the weight of a constant regressor 1, learned jointly with the
    /// weights: RLS then works on (D+1)² and, at λ_f = 1, gives exactly the batch fit
    /// θ = (αI + ΦᵀΦ)⁻¹ΦᵀY on Φ = [X, 1] (every coefficient, the intercept included,
    /// regularised by α; [`OnlineLearner`]'s tests check it to 1e-9).
    #[default]
    Joint,
    /// ReservoirPy 0.4.2's RLS rule (`reservoirpy/nodes/rls.py`, after Waegeman et al.
    /// 2012): P covers the D state values only, and the intercept follows the errors' running
    /// mean, S ← λ_f S + 1 (S₀ = 0), b ← b − e/S, with the same a-priori error as the
    /// weights. Use it to reproduce ReservoirPy's numbers.
    ErrorMean,
    /// The intercept is not learned (ReservoirPy's `fit_bias=False`); P covers the D state
    /// values.
    Fixed,
}

/// Recursive least squares with forgetting (Haykin, *Adaptive Filter Theory*, 4th ed., ch. 9,
/// Table 9.1): with g_n = P_{n−1}φ_n / (λ_f + φ_nᵀP_{n−1}φ_n),
/// θ_n = θ_{n−1} − g_n e_nᵀ and P_n = λ_f⁻¹(P_{n−1} − g_n φ_nᵀ P_{n−1}), P₀ = I/α.
/// It minimises Σᵢ λ_f^{n−i} ‖e_i‖² + λ_f^n α ‖θ − θ₀‖² (θ₀: the readout it starts from).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct RlsParams {
    /// λ_f ∈ (0, 1]: the weight of a step one step older (1: no forgetting; the memory is
    /// about 1/(1 − λ_f) steps).
    pub forgetting_factor: f64,
    /// α > 0 of P₀ = I/α, in units of feature² (raw sensor units squared).
    pub alpha: f64,
    /// How the intercept is learned.
    #[serde(default)]
    pub intercept: Intercept,
}

impl Default for RlsParams {
    fn default() -> Self {
        Self {
            forgetting_factor: DEFAULT_FORGETTING_FACTOR,
            alpha: DEFAULT_ALPHA,
            intercept: Intercept::Joint,
        }
    }
}

impl RlsParams {
    /// ReservoirPy 0.4.2's `RLS(alpha, forgetting=λ_f, fit_bias)` conventions: P₀ = I/α over
    /// the D state values, the intercept by [`Intercept::ErrorMean`] (or [`Intercept::Fixed`]
    /// for `fit_bias=False`).
    pub fn reservoirpy(alpha: f64, forgetting_factor: f64, fit_bias: bool) -> Self {
        Self {
            forgetting_factor,
            alpha,
            intercept: if fit_bias {
                Intercept::ErrorMean
            } else {
                Intercept::Fixed
            },
        }
    }

    /// Checks the numbers: 0 < λ_f ≤ 1, α finite and > 0.
    pub fn check(&self) -> Result<(), OnlineError> {
        let l = self.forgetting_factor;
        if !(l.is_finite() && l > 0.0 && l <= 1.0) {
            return Err(OnlineError::setting(
                "forgetting_factor",
                l,
                "it must lie in (0, 1]; 1 forgets nothing, 0.999 remembers about 1000 steps",
            ));
        }
        let a = self.alpha;
        if !(a.is_finite() && a > 0.0) {
            return Err(OnlineError::setting(
                "alpha",
                a,
                "P0 = I/alpha needs a finite alpha > 0 (small: the data count at once; large: the starting readout is kept longer)",
            ));
        }
        Ok(())
    }
}

/// Least mean squares (Widrow & Hoff 1960; Haykin, *Adaptive Filter Theory*, 4th ed., ch. 5
/// Eq. 5.6): θ_n = θ_{n−1} − μ φ_n e_nᵀ; normalised (NLMS, Haykin ch. 6 Eq. 6.10):
/// θ_n = θ_{n−1} − μ φ_n e_nᵀ / ‖φ_n‖².
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct LmsParams {
    /// μ > 0. Plain LMS is stable for μ < 2/λ_max(E[φφᵀ]) (depends on the features' scale);
    /// normalised LMS for 0 < μ < 2 whatever the scale.
    pub learning_rate: f64,
    /// Divide the step by ‖φ_n‖² (normalised LMS).
    pub normalised: bool,
    /// Learn the intercept (as the weight of the constant regressor 1; ReservoirPy 0.4.2's
    /// LMS `fit_bias=True` does the same).
    pub fit_intercept: bool,
}

impl Default for LmsParams {
    fn default() -> Self {
        Self {
            learning_rate: DEFAULT_LEARNING_RATE,
            normalised: true,
            fit_intercept: true,
        }
    }
}

impl LmsParams {
    /// Checks the numbers: μ finite and > 0, and < 2 when normalised.
    pub fn check(&self) -> Result<(), OnlineError> {
        let m = self.learning_rate;
        if !(m.is_finite() && m > 0.0) {
            return Err(OnlineError::setting("learning_rate", m, "it must be finite and > 0"));
        }
        if self.normalised && m >= NLMS_MAX_LEARNING_RATE {
            return Err(OnlineError::setting(
                "learning_rate",
                m,
                format!("normalised LMS diverges for a rate >= {NLMS_MAX_LEARNING_RATE}; use 0 < rate < 2 (0.1 is conservative)"),
            ));
        }
        Ok(())
    }
}

/// Which online learner, with its settings.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(tag = "learner", rename_all = "snake_case")]
pub enum Learner {
    /// RLS on a teacher-forced (open-loop) phase.
    Rls(RlsParams),
    /// LMS on a teacher-forced (open-loop) phase.
    Lms(LmsParams),
    /// FORCE (Sussillo & Abbott 2009, Neuron 63:544, "first-order reduced and controlled
    /// error"): the RLS rule applied while the loop is closed on the readout's output, the
    /// error being that output against the target signal. The same arithmetic as
    /// [`Learner::Rls`]; the session runs it in CLOSED phases only.
    Force(RlsParams),
}

impl Learner {
    /// The learner's name: `rls`, `lms` or `force`.
    pub fn name(&self) -> &'static str {
        match self {
            Learner::Rls(_) => "rls",
            Learner::Lms(_) => "lms",
            Learner::Force(_) => "force",
        }
    }

    /// Checks the settings (see [`RlsParams::check`], [`LmsParams::check`]).
    pub fn check(&self) -> Result<(), OnlineError> {
        match self {
            Learner::Rls(p) | Learner::Force(p) => p.check(),
            Learner::Lms(p) => p.check(),
        }
    }

    /// The RLS settings of an RLS or FORCE learner.
    pub fn rls(&self) -> Option<&RlsParams> {
        match self {
            Learner::Rls(p) | Learner::Force(p) => Some(p),
            Learner::Lms(_) => None,
        }
    }

    /// Length of the regression vector: D + 1 with a jointly learned intercept, else D.
    fn regressors(&self, dim: usize) -> usize {
        let joint = match self {
            Learner::Rls(p) | Learner::Force(p) => p.intercept == Intercept::Joint,
            Learner::Lms(p) => p.fit_intercept,
        };
        dim + usize::from(joint)
    }

    /// What one update costs for a D-dimensional state and K outputs (see [`UpdateCost`]).
    pub fn update_cost(&self, dim: usize, outputs: usize) -> UpdateCost {
        let n = self.regressors(dim) as u64;
        let (d, k) = (dim as u64, outputs as u64);
        // Counted from the loops of `OnlineLearner::update`: the a-priori outputs (D·K), then
        // RLS: f = Uᵀφ (n(n−1)/2), v = Df and α (2n), Bierman's sweep (n(n−1) + 3n), the gain
        // (n), the weights (n·K), the norm (n + K); LMS: ‖φ‖² (n), the weights (n·K).
        let multiply_adds = match self {
            Learner::Rls(_) | Learner::Force(_) => {
                d * k + n * n.saturating_sub(1) / 2 + n * n.saturating_sub(1) + 7 * n + n * k + k
            }
            Learner::Lms(_) => d * k + n + n * k + k,
        };
        let state_values = match self {
            Learner::Rls(_) | Learner::Force(_) => n * n.saturating_sub(1) / 2 + 4 * n,
            Learner::Lms(_) => n,
        };
        UpdateCost {
            multiply_adds,
            state_values,
        }
    }
}

/// The cost of one update, for admission: a session whose updates cost more multiply-adds
/// per second than a budget can be refused before it runs.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
pub struct UpdateCost {
    /// Floating-point multiply-adds of one update, outputs included (RLS ≈ 1.5 (D+1)² +
    /// (D+1)(K+7) + DK; LMS ≈ (D+1)(2K+1)).
    pub multiply_adds: u64,
    /// f64 values of the learner's state and scratch (RLS: the (D+1)(D)/2 of U plus D and
    /// three scratch vectors), for memory accounting: 8 bytes each.
    pub state_values: u64,
}

/// What one update did.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Update {
    /// ‖ΔW‖_F over the K x (D + 1) coefficients (weights and intercepts) the update changed:
    /// ‖θ_n − θ_{n−1}‖_F.
    pub weight_change_norm: f64,
    /// ‖e_n‖₂, the a-priori error of the K outputs (ŷ before the update against the target).
    pub prior_error_norm: f64,
    /// Updates made by the learner so far, this one included: the readout's version among
    /// the learner's updates.
    pub updates: u64,
}

/// The state of one online learner: P in UD form (RLS/FORCE) or nothing (LMS), scratch
/// vectors, and the update count. It updates a [`Readout`] given to each call, which must
/// keep the shape the learner was made for.
#[derive(Debug, Clone)]
pub struct OnlineLearner {
    learner: Learner,
    dim: usize,
    outputs: usize,
    /// Length of φ: D + 1 with a joint intercept, else D.
    n: usize,
    rls: Option<Ud>,
    /// c of the standardisation z = (x − c)/s (empty: raw units).
    centre: Vec<f64>,
    /// s.
    scale: Vec<f64>,
    /// 1/s.
    inv_scale: Vec<f64>,
    /// The step in raw units (standardised learners).
    raw_step: Vec<f64>,
    /// φ_n.
    phi: Vec<f64>,
    /// e_n (K).
    err: Vec<f64>,
    updates: u64,
    /// Set when the state left the meaningful range; every later update is refused.
    failed: Option<String>,
}

/// P = U D Uᵀ with U unit upper triangular, packed by columns (column j holds U[0..j, j] at
/// `j(j−1)/2`), plus the scratch of Bierman's update.
#[derive(Debug, Clone)]
struct Ud {
    u: Vec<f64>,
    d: Vec<f64>,
    /// f = Uᵀφ.
    f: Vec<f64>,
    /// v = D f.
    v: Vec<f64>,
    /// The unnormalised gain P_{n−1}φ, then the gain g.
    b: Vec<f64>,
    forgetting: f64,
    intercept: Intercept,
    /// Σᵢ λ_f^{n−i}, the weight of the running error mean ([`Intercept::ErrorMean`]).
    error_mean_weight: f64,
}

impl Ud {
    fn new(n: usize, p: &RlsParams) -> Self {
        Self {
            u: vec![0.0; n * n.saturating_sub(1) / 2],
            d: vec![1.0 / p.alpha; n],
            f: vec![0.0; n],
            v: vec![0.0; n],
            b: vec![0.0; n],
            forgetting: p.forgetting_factor,
            intercept: p.intercept,
            error_mean_weight: 0.0,
        }
    }

    #[inline]
    fn col(j: usize) -> usize {
        j * j.saturating_sub(1) / 2
    }

    /// Bierman's UD measurement update of P with regressor φ and measurement variance λ_f,
    /// then P ← P/λ_f; leaves the gain g = P_{n−1}φ/(λ_f + φᵀP_{n−1}φ) in `b`. Refuses (and
    /// changes nothing) when P would leave the range of [`MAX_P_DIAGONAL`].
    fn update(&mut self, phi: &[f64]) -> Result<(), OnlineError> {
        let n = phi.len();
        let lambda = self.forgetting;
        // f = Uᵀφ, v = D f, and α_n = λ + φᵀPφ = λ + Σ f_j v_j.
        let mut alpha_n = lambda;
        let mut d_max = 0.0f64;
        for j in 0..n {
            let c = Self::col(j);
            let fj = phi[j] + dot(&self.u[c..c + j], &phi[..j]);
            self.f[j] = fj;
            self.v[j] = self.d[j] * fj;
            alpha_n += fj * self.v[j];
            d_max = d_max.max(self.d[j]);
        }
        if !alpha_n.is_finite() || d_max / lambda > MAX_P_DIAGONAL {
            return Err(OnlineError::Diverged(format!(
                "P grew past {MAX_P_DIAGONAL:e} (largest factor {d_max:e}, phi'P phi = {:e}): some direction of the state was not excited while the forgetting factor {lambda} < 1 kept inflating P; use forgetting_factor = 1, a larger alpha, or features that vary",
                alpha_n - lambda
            )));
        }
        // Bierman's sweep (Bierman 1977, §V.3): α_j = α_{j−1} + f_j v_j,
        // d_j ← d_j α_{j−1}/α_j, U[i, j] ← U[i, j] − b_i f_j/α_{j−1}, b_i ← b_i + U[i, j] v_j.
        let mut alpha = lambda;
        for j in 0..n {
            let alpha_prev = alpha;
            let (fj, vj) = (self.f[j], self.v[j]);
            alpha = alpha_prev + fj * vj;
            // The forgetting factor folded in: P_n = P'/λ.
            self.d[j] *= alpha_prev / (alpha * lambda);
            let p = -fj / alpha_prev;
            let c = Self::col(j);
            let (b_head, b_rest) = self.b.split_at_mut(j);
            for (uij, bi) in self.u[c..c + j].iter_mut().zip(b_head.iter_mut()) {
                let t = *uij;
                *uij = t + *bi * p;
                *bi += t * vj;
            }
            b_rest[0] = vj;
        }
        let inv = 1.0 / alpha;
        for bi in &mut self.b {
            *bi *= inv;
        }
        Ok(())
    }
}

/// Σ aᵢbᵢ in four lanes (the order is fixed, so results are reproducible bit for bit).
#[inline]
fn dot(a: &[f64], b: &[f64]) -> f64 {
    let mut acc = [0.0f64; 4];
    let (ca, ra) = a.split_at(a.len() - a.len() % 4);
    let (cb, rb) = b.split_at(ca.len());
    for (x, y) in ca.chunks_exact(4).zip(cb.chunks_exact(4)) {
        acc[0] += x[0] * y[0];
        acc[1] += x[1] * y[1];
        acc[2] += x[2] * y[2];
        acc[3] += x[3] * y[3];
    }
    let tail: f64 = ra.iter().zip(rb).map(|(x, y)| x * y).sum();
    (acc[0] + acc[1]) + (acc[2] + acc[3]) + tail
}

impl OnlineLearner {
    /// A learner for a D-dimensional state and K outputs, P₀ = I/α (RLS, FORCE).
    pub fn new(learner: Learner, dim: usize, outputs: usize) -> Result<Self, OnlineError> {
        learner.check()?;
        if outputs == 0 {
            return Err(OnlineError::Shape("a readout needs at least one output".into()));
        }
        let n = learner.regressors(dim);
        if n == 0 {
            return Err(OnlineError::Shape(
                "nothing to learn: no state values and a fixed intercept".into(),
            ));
        }
        let rls = learner.rls().map(|p| Ud::new(n, p));
        Ok(Self {
            learner,
            dim,
            outputs,
            n,
            rls,
            phi: vec![0.0; n],
            centre: Vec::new(),
            scale: Vec::new(),
            inv_scale: Vec::new(),
            raw_step: Vec::new(),
            err: vec![0.0; outputs],
            updates: 0,
            failed: None,
        })
    }

    /// Marks the learner failed after its state left the floating-point range mid-update
    /// (P already changed, the readout not): every later update is refused.
    fn fail(&mut self, change2: f64) -> OnlineError {
        let why = format!(
            "update {} would change the weights by a non-finite amount ({change2} squared); the readout was left as it was, restore one and lower the learning rate or raise alpha",
            self.updates + 1
        );
        self.failed = Some(why.clone());
        OnlineError::Diverged(why)
    }

    /// The settings.
    pub fn learner(&self) -> &Learner {
        &self.learner
    }

    /// D, state values per step.
    pub fn dim(&self) -> usize {
        self.dim
    }

    /// K, outputs.
    pub fn outputs(&self) -> usize {
        self.outputs
    }

    /// Updates made so far: the version of the readout among this learner's updates.
    pub fn updates(&self) -> u64 {
        self.updates
    }

    /// What one update costs.
    pub fn update_cost(&self) -> UpdateCost {
        self.learner.update_cost(self.dim, self.outputs)
    }

    /// P = U D Uᵀ (RLS, FORCE), n x n row-major with n = D + 1 for a joint intercept (the
    /// last row and column belong to it), else D. Forms the matrix: O(n³), for inspection and
    /// tests, not for the loop.
    pub fn covariance(&self) -> Option<Vec<f64>> {
        let ud = self.rls.as_ref()?;
        let n = self.n;
        let uat = |i: usize, k: usize| -> f64 {
            match i.cmp(&k) {
                std::cmp::Ordering::Less => ud.u[Ud::col(k) + i],
                std::cmp::Ordering::Equal => 1.0,
                std::cmp::Ordering::Greater => 0.0,
            }
        };
        let mut p = vec![0.0; n * n];
        for i in 0..n {
            for j in 0..n {
                p[i * n + j] = (i.max(j)..n).map(|k| uat(i, k) * ud.d[k] * uat(j, k)).sum();
            }
        }
        Some(p)
    }

    /// The diagonal factor D of P = U D Uᵀ (RLS, FORCE): P is positive definite exactly when
    /// every entry is > 0.
    pub fn covariance_factor_diagonal(&self) -> Option<&[f64]> {
        self.rls.as_ref().map(|u| u.d.as_slice())
    }

    /// Updates `readout` with state x_n (D values) and target y_n (K values), after the
    /// readout produced ŷ_n = W x_n + b from them: the a-priori error e_n = ŷ_n − y_n moves
    /// the weights by the learner's rule. On an error the readout is left as it was; after a
    /// [`OnlineError::Diverged`] the learner refuses every later update (make a new one).
    pub fn update(&mut self, readout: &mut Readout, state: &[f64], target: &[f64]) -> Result<Update, OnlineError> {
        if let Some(why) = &self.failed {
            return Err(OnlineError::Diverged(why.clone()));
        }
        let (d, k) = (self.dim, self.outputs);
        if readout.dim != d || readout.outputs != k || readout.weights.len() != d * k || readout.bias.len() != k {
            return Err(OnlineError::Shape(format!(
                "the readout is {} outputs x {} weights but the learner was made for {k} x {d}",
                readout.outputs, readout.dim
            )));
        }
        if state.len() != d || target.len() != k {
            return Err(OnlineError::Shape(format!(
                "an update takes {d} state values and {k} targets, got {} and {}",
                state.len(),
                target.len()
            )));
        }
        if let Some((index, &value)) = state.iter().enumerate().find(|(_, v)| !v.is_finite()) {
            return Err(OnlineError::NonFinite {
                what: "state",
                index,
                value,
            });
        }
        if let Some((index, &value)) = target.iter().enumerate().find(|(_, v)| !v.is_finite()) {
            return Err(OnlineError::NonFinite {
                what: "target",
                index,
                value,
            });
        }
        // e_n = ŷ_n − y_n with the weights before the update.
        let mut err2 = 0.0;
        for (c, (e, y)) in self.err.iter_mut().zip(target).enumerate() {
            *e = readout.predict_output(state, c) - y;
            err2 += *e * *e;
        }
        if !err2.is_finite() {
            return Err(OnlineError::Diverged(format!(
                "the readout's output is not finite (error norm² {err2}); restore a readout"
            )));
        }
        let joint = self.n > d;
        if self.centre.is_empty() {
            self.phi[..d].copy_from_slice(state);
        } else {
            for (((p, x), c), s) in self.phi.iter_mut().zip(state).zip(&self.centre).zip(&self.inv_scale) {
                *p = (x - c) * s;
            }
        }
        if joint {
            self.phi[d] = 1.0;
        }
        // The step of the coefficients in the learner's coordinates, θ ← θ − step eᵀ.
        let mut mean_rate = None;
        let step: &[f64] = if let Some(ud) = &mut self.rls {
            // P and the gain g first; an error there changes nothing.
            ud.update(&self.phi)?;
            if ud.intercept == Intercept::ErrorMean {
                mean_rate = Some(ud.forgetting * ud.error_mean_weight + 1.0);
            }
            &ud.b
        } else if let Learner::Lms(p) = self.learner {
            let phi2: f64 = self.phi.iter().map(|v| v * v).sum();
            let rate = match (p.normalised, phi2 > 0.0) {
                (false, _) => p.learning_rate,
                (true, true) => p.learning_rate / phi2,
                // φ = 0 (no intercept, a zero state): nothing to learn from.
                (true, false) => 0.0,
            };
            // LMS: step = μφ (NLMS: μφ/‖φ‖²).
            for v in &mut self.phi {
                *v *= rate;
            }
            &self.phi
        } else {
            &self.phi[..0]
        };
        // Back to raw units: θ_raw = Aᵀθ_z for z = A[x; 1] (see `standardised`).
        let raw: &[f64] = if self.centre.is_empty() {
            step
        } else {
            let mut shift = 0.0;
            for (j, (r, (g, s))) in self
                .raw_step
                .iter_mut()
                .zip(step.iter().zip(&self.inv_scale))
                .enumerate()
            {
                *r = g * s;
                shift += self.centre[j] * *r;
            }
            self.raw_step[d] = step[d] - shift;
            &self.raw_step
        };
        // ‖step eᵀ‖_F = ‖step‖‖e‖; the running-mean intercept adds (e/S)².
        let step2: f64 = raw.iter().map(|v| v * v).sum();
        let change2 = step2 * err2 + mean_rate.map_or(0.0, |s| err2 / (s * s));
        if !change2.is_finite() {
            return Err(self.fail(change2));
        }
        if !raw.is_empty() {
            apply_step(readout, raw, &self.err, d, joint);
        }
        if let (Some(s), Some(ud)) = (mean_rate, self.rls.as_mut()) {
            // ReservoirPy 0.4.2 `RLS._learning_step`: S ← λS + 1, b ← b − e/S.
            ud.error_mean_weight = s;
            for (b, e) in readout.bias.iter_mut().zip(&self.err) {
                *b -= e / s;
            }
        }
        self.updates += 1;
        readout.n_train += 1;
        Ok(Update {
            weight_change_norm: change2.sqrt(),
            prior_error_norm: err2.sqrt(),
            updates: self.updates,
        })
    }

    /// Learns in standard units: z = (x − c)/s with fixed centre c and scale s (D values
    /// each; s > 0), as the ridge fit z-scores its features (spec 2). P₀ = I/α then holds in
    /// those units, which makes α mean the same for a pressure in MPa and a length in mm; the
    /// readout stays in raw units: with θ_z = [w_z; b_z], w_j = w_z,j/s_j and
    /// b = b_z − Σⱼ w_z,j c_j/s_j (θ_raw = Aᵀθ_z for z = A[x; 1]). Needs the intercept
    /// learned jointly (centring moves it).
    pub fn standardised(mut self, centre: &[f64], scale: &[f64]) -> Result<Self, OnlineError> {
        let d = self.dim;
        if self.n == d {
            return Err(OnlineError::setting(
                "standardise",
                true,
                "centring the state moves the intercept: learn it jointly (intercept = joint, or fit_intercept for LMS), or do not standardise",
            ));
        }
        if centre.len() != d || scale.len() != d {
            return Err(OnlineError::Shape(format!(
                "standardising {d} state values takes {d} centres and scales, got {} and {}",
                centre.len(),
                scale.len()
            )));
        }
        if let Some((j, s)) = scale.iter().enumerate().find(|(_, s)| !(s.is_finite() && **s > 0.0)) {
            return Err(OnlineError::setting(
                "standardise",
                format!("scale {j} = {s}"),
                "every scale must be finite and > 0",
            ));
        }
        if let Some((j, c)) = centre.iter().enumerate().find(|(_, c)| !c.is_finite()) {
            return Err(OnlineError::setting(
                "standardise",
                format!("centre {j} = {c}"),
                "every centre must be finite",
            ));
        }
        self.centre = centre.to_vec();
        self.scale = scale.to_vec();
        self.inv_scale = scale.iter().map(|s| 1.0 / s).collect();
        self.raw_step = vec![0.0; self.n];
        Ok(self)
    }

    /// The centre and scale of [`OnlineLearner::standardised`], if it standardises.
    pub fn standardisation(&self) -> Option<(&[f64], &[f64])> {
        (!self.centre.is_empty()).then_some((self.centre.as_slice(), self.scale.as_slice()))
    }
}

/// θ_c ← θ_c − step · e_c for every output c: weights from `step[..d]`, the intercept from
/// `step[d]` when it is learned jointly.
#[inline]
fn apply_step(readout: &mut Readout, step: &[f64], err: &[f64], d: usize, joint: bool) {
    for (c, &e) in err.iter().enumerate() {
        let w = &mut readout.weights[c * d..(c + 1) * d];
        for (wj, sj) in w.iter_mut().zip(&step[..d]) {
            *wj -= sj * e;
        }
        if joint {
            readout.bias[c] -= step[d] * e;
        }
    }
}

#[cfg(test)]
mod tests;
