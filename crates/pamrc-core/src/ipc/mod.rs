//! Information processing capacity (IPC; Dambre et al. 2012, Kubota, Takahashi and
//! Nakajima 2021; spec section 3): how much of each orthonormal function of the past input
//! a linear readout of the states reproduces.
//!
//! Given states x_n (T × N, rows = time) driven by a scalar input u_n:
//!
//! 1. the input is mapped to ζ_n with the law the polynomials are orthonormal under:
//!    `Uniform{low, high}` → ζ = (2u − low − high)/(high − low) ∈ [−1, 1] with normalised
//!    Legendre P̃_d = √(2d+1)·P_d (Eq. 23); `Gaussian{mean, std}` → ζ = (u − mean)/std ~ N(0, 1)
//!    with normalised Hermite He_d/√(d!);
//! 2. every product basis {(d_i, k_i)} with total degree d ≤ `max_degree` and delays
//!    k_i ≤ `max_delays[d]` (0 = the current input u_n) is enumerated ([`basis`]); its
//!    target is z_n = Π_i P̃_{d_i}(ζ_{n−k_i}) (Eq. 24);
//! 3. its capacity is C\[z\] = ‖Qᵀ(z − z̄)‖²/‖z − z̄‖² (Eq. 25), Q the orthonormal basis of the
//!    centred states (`capacity.rs`: one SVD, then targets batched into tiles projected by
//!    one matmul each);
//! 4. a finite-sample threshold removes the bias r/T of independent targets: surrogates
//!    (Eq. 27) or χ² (Eq. 26) (`threshold.rs`);
//! 5. the total C_tot = Σ C ≤ r (Eq. 7, equality under fading memory with a complete
//!    enumeration) is split by degree and by maximum delay.
//!
//! **Rows used.** After the `washout` rows, the first K rows are dropped too, K the largest
//! maximum delay of any degree ≤ `max_degree`, so that every target of every basis is
//! defined on the same T' = T − washout − K rows n = washout + K, …, T − 1, all of whose
//! delayed inputs ζ_{n−k} lie after the washout. The states' centring, SVD and rank use
//! exactly these rows.
//!
//! **Architecture invariant:** `ipc` is pure numerics: no networks, no files.

pub mod basis;
mod capacity;
mod threshold;

pub use basis::{Basis, PolynomialFamily};

use std::collections::BTreeMap;
use std::time::Instant;

use faer::MatRef;
use serde::{Deserialize, Serialize};
use thiserror::Error;

use crate::cancel::Cancel;
use basis::{bases_for_pattern, count_for_pattern, partitions, PolynomialTable};
use capacity::{Projector, TableTargets};

/// Default maximum total degree.
pub const DEFAULT_MAX_DEGREE: u32 = 3;
/// Default maximum delay per degree (spec 3 "Enumeration", issue 3): {1:30, 2:15, 3:10, 4:6, 5:5}.
pub const DEFAULT_MAX_DELAYS: [(u32, u32); 5] = [(1, 30), (2, 15), (3, 10), (4, 6), (5, 5)];
/// Kubota's number of surrogates per degree pattern (spec Eq. 27).
pub const DEFAULT_SURROGATES: usize = 200;
/// Kubota's factor on the largest surrogate capacity (spec Eq. 27).
pub const DEFAULT_SURROGATE_FACTOR: f64 = 1.2;
/// Dambre's χ² quantile (reference code capacities.py, p_threshold; spec Eq. 26).
pub const DEFAULT_CHI2_P: f64 = 0.999;
/// Dambre's factor κ for long data (orth_factor; spec Eq. 26).
pub const DEFAULT_CHI2_KAPPA: f64 = 2.0;
/// Largest number of bases one computation enumerates: past it the report alone would take
/// gigabytes; lower `max_degree` or the delays.
pub const MAX_BASES: u128 = 5_000_000;
/// Most surrogates per pattern: the surrogate maximum settles within a few thousand
/// permutations (Kubota uses 200), and each one is a full projection of T rows; beyond this
/// a request is a mistake, not a better threshold.
pub const MAX_SURROGATES: usize = 100_000;
/// Input values may lie outside the declared uniform range by this fraction of its width
/// (rounding of a rescaled input), no more.
pub const RANGE_TOLERANCE: f64 = 1e-9;

/// The input-law check: over the rows used, the sample means of P̃₁ … P̃₄ of ζ and of
/// P̃₁(ζ_n)·P̃₁(ζ_{n−1}) are 0 under an i.i.d. input of the declared law, each with standard
/// error 1/√T; any of them off by more than this many standard errors (plus
/// [`INPUT_LAW_SLACK`]) means the input is not what was declared.
pub const INPUT_LAW_TOLERANCE: f64 = 6.0;
/// Absolute slack of the input-law check.
pub const INPUT_LAW_SLACK: f64 = 0.02;

/// Parses a maximum-delay map `DEGREE:DELAY,...`, e.g. `1:30,2:15,3:10,4:6,5:5`.
pub fn parse_max_delays(s: &str) -> Result<BTreeMap<u32, u32>, String> {
    let mut map = BTreeMap::new();
    for item in s.split(',').map(str::trim).filter(|t| !t.is_empty()) {
        let (d, k) = item
            .split_once(':')
            .ok_or_else(|| format!("'{item}' is not DEGREE:DELAY (e.g. 1:30,2:15)"))?;
        let d: u32 = d
            .trim()
            .parse()
            .map_err(|_| format!("degree '{d}' is not a whole number"))?;
        let k: u32 = k
            .trim()
            .parse()
            .map_err(|_| format!("delay '{k}' is not a whole number"))?;
        if map.insert(d, k).is_some() {
            return Err(format!("degree {d} is given twice"));
        }
    }
    if map.is_empty() {
        return Err("no DEGREE:DELAY pairs (e.g. 1:30,2:15,3:10)".into());
    }
    Ok(map)
}

/// The law of the input, which fixes the orthonormal polynomials and the map u → ζ.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum InputDistribution {
    /// i.i.d. uniform on [low, high]; ζ = (2u − low − high)/(high − low), Legendre.
    Uniform {
        /// Lower end of the input's range.
        low: f64,
        /// Upper end of the input's range.
        high: f64,
    },
    /// i.i.d. Gaussian; ζ = (u − mean)/std, Hermite.
    Gaussian {
        /// Mean of the input.
        mean: f64,
        /// Standard deviation of the input (> 0).
        std: f64,
    },
}

impl InputDistribution {
    /// The polynomial family orthonormal under the standardised law.
    pub fn family(&self) -> PolynomialFamily {
        match self {
            InputDistribution::Uniform { .. } => PolynomialFamily::Legendre,
            InputDistribution::Gaussian { .. } => PolynomialFamily::Hermite,
        }
    }

    /// ζ for one input value u.
    pub fn zeta(&self, u: f64) -> f64 {
        match *self {
            InputDistribution::Uniform { low, high } => (2.0 * u - low - high) / (high - low),
            InputDistribution::Gaussian { mean, std } => (u - mean) / std,
        }
    }
}

/// How capacities of finite data are thresholded.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(tag = "method", rename_all = "snake_case")]
pub enum ThresholdRule {
    /// Kubota's surrogates (Eq. 27): θ_pattern = factor·max C over `surrogates` permutations.
    Surrogate {
        /// Permutations of the input per degree pattern (N_s).
        surrogates: usize,
        /// Factor on the largest surrogate capacity (1.2).
        factor: f64,
    },
    /// Dambre's χ² rule (Eq. 26): θ = κ·F⁻¹_{χ²_r}(p)/T.
    #[serde(rename = "chi2")]
    ChiSquared {
        /// Quantile p of χ²_r (0.999).
        p: f64,
        /// Factor κ (2 for long data, up to 10 for short).
        kappa: f64,
    },
    /// No threshold: raw capacities, biased by about r/T each.
    None,
}

impl ThresholdRule {
    /// Kubota's defaults: 200 surrogates, factor 1.2.
    pub const fn surrogate() -> Self {
        ThresholdRule::Surrogate {
            surrogates: DEFAULT_SURROGATES,
            factor: DEFAULT_SURROGATE_FACTOR,
        }
    }

    /// Dambre's defaults: p = 0.999, κ = 2.
    pub const fn chi_squared() -> Self {
        ThresholdRule::ChiSquared {
            p: DEFAULT_CHI2_P,
            kappa: DEFAULT_CHI2_KAPPA,
        }
    }
}

/// Parameters of an IPC computation.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct IpcParams {
    /// Largest total degree d (≥ 1).
    pub max_degree: u32,
    /// Largest delay k_max(d) for each degree d = 1..=max_degree (0 = current input only).
    pub max_delays: BTreeMap<u32, u32>,
    /// Finite-sample threshold.
    pub threshold: ThresholdRule,
    /// The input's law.
    pub distribution: InputDistribution,
    /// Leading rows (states and input) discarded before anything else; the K rows after
    /// them (K the largest maximum delay) are dropped too, so that every target is defined
    /// on the same rows (module docs, "Rows used").
    pub washout: usize,
    /// Scale every state variable to unit variance before the SVD (changes only which
    /// singular values the rank rule keeps, not the span).
    pub standardize: bool,
    /// Master seed of the surrogates' streams.
    pub seed: u64,
    /// Refuse an input whose law does not match [`Self::distribution`] or that is not
    /// independent from step to step (see [`INPUT_LAW_TOLERANCE`]): the bases are then not
    /// orthonormal and the capacities mean nothing (they can add up past the rank).
    pub check_input: bool,
}

impl Default for IpcParams {
    fn default() -> Self {
        Self {
            max_degree: DEFAULT_MAX_DEGREE,
            max_delays: DEFAULT_MAX_DELAYS.into_iter().collect(),
            threshold: ThresholdRule::surrogate(),
            distribution: InputDistribution::Uniform { low: -1.0, high: 1.0 },
            washout: 0,
            standardize: false,
            seed: 0,
            check_input: true,
        }
    }
}

impl IpcParams {
    /// Validates every value once; [`compute`] calls it.
    pub fn check(&self) -> Result<(), IpcError> {
        let bad = |m: String| Err(IpcError::InvalidParams(m));
        if self.max_degree == 0 {
            return bad("max_degree is 0; it must be at least 1 (degree 1 is the linear memory)".into());
        }
        if self.max_delays.contains_key(&0) {
            return bad("max_delays has an entry for degree 0; degrees start at 1".into());
        }
        for degree in 1..=self.max_degree {
            if !self.max_delays.contains_key(&degree) {
                return Err(IpcError::MissingDelay {
                    degree,
                    max_degree: self.max_degree,
                });
            }
        }
        match self.threshold {
            ThresholdRule::Surrogate { surrogates, factor } => {
                if surrogates == 0 {
                    return bad("surrogate threshold with 0 surrogates; use at least 1 (200 is usual)".into());
                }
                if surrogates > MAX_SURROGATES {
                    return bad(format!(
                        "{surrogates} surrogates is more than the {MAX_SURROGATES} allowed (200 is usual)"
                    ));
                }
                if !(factor.is_finite() && factor > 0.0) {
                    return bad(format!(
                        "surrogate factor {factor} must be finite and > 0 (1.2 is usual)"
                    ));
                }
            }
            ThresholdRule::ChiSquared { p, kappa } => {
                if !(p > 0.0 && p < 1.0) {
                    return bad(format!("chi2 quantile p = {p} must lie in (0, 1) (0.999 is usual)"));
                }
                if !(kappa.is_finite() && kappa > 0.0) {
                    return bad(format!(
                        "chi2 factor kappa = {kappa} must be finite and > 0 (2 is usual)"
                    ));
                }
            }
            ThresholdRule::None => {}
        }
        match self.distribution {
            InputDistribution::Uniform { low, high } => {
                if !(low.is_finite() && high.is_finite() && low < high) {
                    return bad(format!(
                        "uniform input range [{low}, {high}] must be finite with low < high"
                    ));
                }
            }
            InputDistribution::Gaussian { mean, std } => {
                if !(mean.is_finite() && std.is_finite() && std > 0.0) {
                    return bad(format!(
                        "gaussian input needs a finite mean and std > 0, got mean {mean}, std {std}"
                    ));
                }
            }
        }
        let count = self.basis_count();
        if count > MAX_BASES {
            return Err(IpcError::TooManyBases {
                count,
                limit: MAX_BASES,
            });
        }
        Ok(())
    }

    /// k_max(degree), 0 if the map has no entry.
    fn delay(&self, degree: u32) -> u32 {
        self.max_delays.get(&degree).copied().unwrap_or(0)
    }

    /// K: the largest maximum delay of the degrees 1..=max_degree.
    pub fn overall_max_delay(&self) -> u32 {
        (1..=self.max_degree).map(|d| self.delay(d)).max().unwrap_or(0)
    }

    /// The number of degree patterns (partitions of each degree into at most k_max(d) + 1
    /// parts): the surrogate threshold projects `surrogates` targets per pattern.
    pub fn pattern_count(&self) -> u128 {
        (1..=self.max_degree)
            .map(|d| partitions(d, self.delay(d) as usize + 1).len() as u128)
            .fold(0u128, u128::saturating_add)
    }

    /// The cost of [`compute`] on `rows` × `cols` states, in multiply-adds (up to a small
    /// constant): the thin SVD T·N² plus the projection of every target, T·N per basis and
    /// per surrogate target (`surrogates` × patterns). What a server bounds before it
    /// starts the work.
    pub fn work(&self, rows: usize, cols: usize) -> u128 {
        let (t, n) = (rows as u128, cols as u128);
        let surrogate_targets = match self.threshold {
            ThresholdRule::Surrogate { surrogates, .. } => (surrogates as u128).saturating_mul(self.pattern_count()),
            _ => 0,
        };
        let targets = self.basis_count().saturating_add(surrogate_targets).saturating_add(n);
        t.saturating_mul(n).saturating_mul(targets)
    }

    /// The number of bases these parameters enumerate (by the counting formula).
    pub fn basis_count(&self) -> u128 {
        (1..=self.max_degree)
            .flat_map(|d| {
                let k = self.delay(d);
                partitions(d, k as usize + 1)
                    .into_iter()
                    .map(move |p| count_for_pattern(&p, k))
            })
            .fold(0u128, u128::saturating_add)
    }
}

/// Errors of an IPC computation; each message says what to fix.
#[derive(Debug, Error, Clone, PartialEq)]
#[non_exhaustive]
pub enum IpcError {
    /// States and input differ in length.
    #[error("the states have {states} rows but the input has {input} samples; give one input sample per state row")]
    LengthMismatch {
        /// Rows of the state matrix.
        states: usize,
        /// Samples of the input.
        input: usize,
    },
    /// No samples at all.
    #[error("the states and the input are empty; give at least a few hundred samples")]
    NoSamples,
    /// The state matrix has no columns.
    #[error("the states have no variables (0 columns); give a T x N matrix with N >= 1")]
    NoStateVariables,
    /// A state value is NaN or infinite.
    #[error(
        "the states have a non-finite value ({value}) at row {row}, column {column}; remove or repair that sample"
    )]
    NonFiniteState {
        /// Row (time index, 0-based).
        row: usize,
        /// Column (state variable, 0-based).
        column: usize,
        /// The value found.
        value: f64,
    },
    /// An input value is NaN or infinite.
    #[error("the input has a non-finite value ({value}) at sample {index}; remove or repair that sample")]
    NonFiniteInput {
        /// Sample index (0-based).
        index: usize,
        /// The value found.
        value: f64,
    },
    /// The input does not follow the declared law, or is not independent from step to step.
    #[error("the input is not an i.i.d. sample of the declared {declared}: {what} is {value:.3} where such an input gives 0 ± {tolerance:.3}. IPC needs an i.i.d. input of the declared law (declare its real range or distribution; a sine or a closed loop's u_n will not do); `pamrc ipc --no-input-check` skips this check")]
    InputLawMismatch {
        /// The declared law, e.g. `uniform on [-1, 1]`.
        declared: String,
        /// Which statistic failed, e.g. `mean of P̃₁(ζ)`.
        what: String,
        /// Its value.
        value: f64,
        /// The allowed deviation.
        tolerance: f64,
    },
    /// An input value lies outside the declared uniform range.
    #[error("input value {value} at sample {index} lies outside the declared uniform range [{low}, {high}]; declare the input's real range")]
    InputOutOfRange {
        /// Sample index (0-based).
        index: usize,
        /// The value found.
        value: f64,
        /// Declared lower end.
        low: f64,
        /// Declared upper end.
        high: f64,
    },
    /// The washout leaves no data.
    #[error("washout {washout} must be smaller than the number of samples {samples}")]
    WashoutTooLong {
        /// Requested washout.
        washout: usize,
        /// Samples given.
        samples: usize,
    },
    /// Not more samples than state variables.
    #[error(
        "{variables} state variables but only {samples} samples after washout; IPC needs more samples than variables"
    )]
    MoreVariablesThanSamples {
        /// State variables N.
        variables: usize,
        /// Samples after washout.
        samples: usize,
    },
    /// The maximum delay leaves too few rows.
    #[error("after washout, {samples} samples remain and the first {max_delay} (the maximum delay) are dropped too, leaving {left}, which must exceed the {variables} state variables; lower the maximum delays or give more samples")]
    TooFewSamples {
        /// Samples after washout.
        samples: usize,
        /// The maximum delay K.
        max_delay: u32,
        /// Rows left.
        left: usize,
        /// State variables N.
        variables: usize,
    },
    /// A degree has no maximum delay.
    #[error("max_delays has no entry for degree {degree}; give a maximum delay for every degree 1..={max_degree} (e.g. 1:30,2:15,3:10)")]
    MissingDelay {
        /// The degree without an entry.
        degree: u32,
        /// The requested maximum degree.
        max_degree: u32,
    },
    /// Too many bases.
    #[error(
        "these degrees and delays give {count} bases, more than the limit {limit}; lower max_degree or the delays"
    )]
    TooManyBases {
        /// Bases the parameters would enumerate.
        count: u128,
        /// [`MAX_BASES`].
        limit: u128,
    },
    /// Any other invalid parameter.
    #[error("invalid IPC parameters: {0}")]
    InvalidParams(String),
    /// The SVD did not converge.
    #[error("the SVD of the states did not converge ({0}); check the states for extreme values")]
    Svd(String),
    /// The computation was cancelled (its caller left or the process is stopping).
    #[error("the IPC computation was cancelled")]
    Cancelled,
}

/// One basis and its capacity (after the threshold: 0 if dropped).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Component {
    /// The basis, `[[degree, delay], ...]`.
    pub basis: Basis,
    /// Its capacity C ∈ [0, 1].
    pub capacity: f64,
}

/// Threshold of one degree pattern (surrogate rule).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PatternThreshold {
    /// Degrees of the factors, non-increasing (a partition of the total degree).
    pub pattern: Vec<u32>,
    /// The largest surrogate capacity.
    pub max_surrogate: f64,
    /// θ = factor · max_surrogate; capacities of this pattern are kept if C > θ.
    pub theta: f64,
}

/// The threshold applied, with its values.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "method", rename_all = "snake_case")]
pub enum ThresholdReport {
    /// Surrogates (Eq. 27).
    Surrogate {
        /// Permutations per pattern.
        surrogates: usize,
        /// Factor on the largest surrogate capacity.
        factor: f64,
        /// θ of every degree pattern.
        patterns: Vec<PatternThreshold>,
    },
    /// χ² (Eq. 26).
    #[serde(rename = "chi2")]
    ChiSquared {
        /// Quantile.
        p: f64,
        /// Factor κ.
        kappa: f64,
        /// θ = κ·F⁻¹_{χ²_r}(p)/T, the same for every basis.
        theta: f64,
    },
    /// No threshold.
    None,
}

/// The result of [`compute`]; serialises to the `results.json` of `pamrc ipc`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct IpcReport {
    /// C_tot = Σ C over every basis, after the threshold.
    pub total: f64,
    /// r, the rank of the centred states by Kubota's rule: the upper bound of `total`.
    pub rank: usize,
    /// Σ C over the bases of each total degree 1..=max_degree.
    pub by_degree: BTreeMap<u32, f64>,
    /// Σ C over the bases of each maximum delay 0..=K.
    pub by_delay: BTreeMap<u32, f64>,
    /// Every enumerated basis with its capacity, by degree, pattern, then delays.
    pub components: Vec<Component>,
    /// The threshold applied.
    pub threshold: ThresholdReport,
    /// Number of bases enumerated.
    pub n_bases: usize,
    /// Wall time of [`compute`], seconds.
    pub elapsed_s: f64,
}

impl IpcReport {
    /// The capacity of one basis, factors `(degree, delay)` in any order; 0 if the basis was
    /// not enumerated or was thresholded away. A linear search: O(n_bases).
    pub fn capacity(&self, basis: &[(u32, u32)]) -> f64 {
        let Some(b) = Basis::new(basis) else {
            return 0.0;
        };
        self.components
            .iter()
            .find(|c| c.basis == b)
            .map_or(0.0, |c| c.capacity)
    }
}

/// Computes the IPC of `states` (T × N, rows = time) driven by `input` (T samples):
/// every basis of [`IpcParams`], its capacity (Eq. 25) on the rows after washout and the
/// maximum delay (see the module docs), the threshold, and the totals.
///
/// Every sample, washout rows included, must be finite, and for a uniform input lie in
/// the declared range; the errors say which sample is not.
pub fn compute(states: MatRef<'_, f64>, input: &[f64], params: &IpcParams) -> Result<IpcReport, IpcError> {
    compute_cancellable(states, input, params, &Cancel::never())
}

/// [`compute`], polling `cancel` between blocks of bases and of surrogates: once it is set
/// the computation ends with [`IpcError::Cancelled`] within one block (the SVD, done first,
/// is not interrupted; [`IpcParams::work`] bounds it).
pub fn compute_cancellable(
    states: MatRef<'_, f64>,
    input: &[f64],
    params: &IpcParams,
    cancel: &Cancel,
) -> Result<IpcReport, IpcError> {
    let started = Instant::now();
    params.check()?;
    let t = states.nrows();
    check_data(states, input, params)?;
    let k_max = params.overall_max_delay();
    let first_row = params.washout + k_max as usize;
    let rows = t - first_row;

    let zeta: Vec<f64> = input.iter().map(|&u| params.distribution.zeta(u)).collect();
    let family = params.distribution.family();
    let table = PolynomialTable::new(family, &zeta, params.max_degree);

    // Enumeration: patterns in order of degree, bases within each.
    let mut patterns: Vec<(Vec<u32>, Vec<Basis>)> = Vec::new();
    for d in 1..=params.max_degree {
        let k = params.delay(d);
        for p in partitions(d, k as usize + 1) {
            let bases = bases_for_pattern(&p, k);
            patterns.push((p, bases));
        }
    }

    let phase = Instant::now();
    if cancel.is_cancelled() {
        return Err(IpcError::Cancelled);
    }
    let projector = Projector::new(states.subrows(first_row, rows), params.standardize)?.with_cancel(cancel.clone());
    let rank = projector.rank();
    let sv = projector.singular_values();
    tracing::debug!(
        rows,
        rank,
        sigma_max = sv.first().copied().unwrap_or(0.0),
        sigma_min = sv.last().copied().unwrap_or(0.0),
        ms = ms(phase),
        "ipc: states centred, SVD, Q"
    );
    let phase = Instant::now();
    let factors: Vec<&[(u32, u32)]> = patterns
        .iter()
        .flat_map(|(_, bases)| bases.iter().map(Basis::factors))
        .collect();
    let raw = projector.capacities(TableTargets {
        table: &table,
        origin: first_row,
        factors: &factors,
    });
    drop(factors);
    tracing::debug!(bases = raw.len(), ms = ms(phase), "ipc: capacities of every basis");
    let phase = Instant::now();

    // θ for each pattern.
    let (thetas, threshold) = match params.threshold {
        ThresholdRule::None => (vec![f64::NEG_INFINITY; patterns.len()], ThresholdReport::None),
        ThresholdRule::ChiSquared { p, kappa } => {
            let theta = threshold::chi_squared_threshold(rank, rows, p, kappa);
            (
                vec![theta; patterns.len()],
                ThresholdReport::ChiSquared { p, kappa, theta },
            )
        }
        ThresholdRule::Surrogate { surrogates, factor } => {
            let reps: Vec<Vec<(u32, u32)>> = patterns
                .iter()
                .map(|(p, _)| p.iter().zip(0u32..).map(|(&d, k)| (d, k)).collect())
                .collect();
            let rep_refs: Vec<&[(u32, u32)]> = reps.iter().map(Vec::as_slice).collect();
            let maxima = threshold::surrogate_maxima(
                &projector,
                family,
                &zeta[params.washout..],
                params.max_degree,
                &rep_refs,
                k_max as usize,
                surrogates,
                params.seed,
            );
            let per: Vec<PatternThreshold> = patterns
                .iter()
                .zip(&maxima)
                .map(|((p, _), &m)| PatternThreshold {
                    pattern: p.clone(),
                    max_surrogate: m,
                    theta: factor * m,
                })
                .collect();
            (
                per.iter().map(|p| p.theta).collect(),
                ThresholdReport::Surrogate {
                    surrogates,
                    factor,
                    patterns: per,
                },
            )
        }
    };

    tracing::debug!(ms = ms(phase), "ipc: threshold");
    if projector.is_cancelled() {
        return Err(IpcError::Cancelled);
    }

    let mut by_degree: BTreeMap<u32, f64> = (1..=params.max_degree).map(|d| (d, 0.0)).collect();
    let mut by_delay: BTreeMap<u32, f64> = (0..=k_max).map(|k| (k, 0.0)).collect();
    let mut components = Vec::with_capacity(raw.len());
    let mut raw_iter = raw.into_iter();
    for ((_, bases), &theta) in patterns.into_iter().zip(&thetas) {
        for (basis, c) in bases.into_iter().zip(raw_iter.by_ref()) {
            let capacity = if c > theta { c } else { 0.0 };
            *by_degree.entry(basis.degree()).or_insert(0.0) += capacity;
            *by_delay.entry(basis.max_delay()).or_insert(0.0) += capacity;
            components.push(Component { basis, capacity });
        }
    }
    let total = components.iter().map(|c| c.capacity).sum();
    Ok(IpcReport {
        total,
        rank,
        by_degree,
        by_delay,
        n_bases: components.len(),
        components,
        threshold,
        elapsed_s: started.elapsed().as_secs_f64(),
    })
}

fn ms(since: Instant) -> f64 {
    since.elapsed().as_secs_f64() * 1e3
}

/// The input-law check of [`INPUT_LAW_TOLERANCE`].
fn check_input_law(input: &[f64], distribution: &InputDistribution) -> Result<(), IpcError> {
    const DEGREES: usize = 4;
    let family = distribution.family();
    let t = input.len() as f64;
    let mut sums = [0.0; DEGREES + 1];
    let mut lag_sum = 0.0;
    let mut p = [0.0; DEGREES + 1];
    let mut previous_p1: Option<f64> = None;
    for &u in input {
        family.eval_all(distribution.zeta(u), &mut p);
        for (s, v) in sums.iter_mut().zip(&p) {
            *s += v;
        }
        if let Some(q) = previous_p1 {
            lag_sum += p[1] * q;
        }
        previous_p1 = Some(p[1]);
    }
    let tolerance = INPUT_LAW_TOLERANCE / t.sqrt() + INPUT_LAW_SLACK;
    let declared = match *distribution {
        InputDistribution::Uniform { low, high } => format!("uniform law on [{low}, {high}]"),
        InputDistribution::Gaussian { mean, std } => format!("Gaussian law N({mean}, {std}²)"),
    };
    let names = ["", "mean of P̃₁(ζ)", "mean of P̃₂(ζ)", "mean of P̃₃(ζ)", "mean of P̃₄(ζ)"];
    let mut checks: Vec<(String, f64)> = (1..=DEGREES).map(|d| (names[d].to_string(), sums[d] / t)).collect();
    checks.push((
        "mean of P̃₁(ζ_n)·P̃₁(ζ_{n−1}) (lag-1 correlation)".to_string(),
        lag_sum / (t - 1.0).max(1.0),
    ));
    for (what, value) in checks {
        if value.abs() > tolerance {
            return Err(IpcError::InputLawMismatch {
                declared,
                what,
                value,
                tolerance,
            });
        }
    }
    Ok(())
}

/// Lengths, finiteness, range and sizes, in the order a user fixes them.
fn check_data(states: MatRef<'_, f64>, input: &[f64], params: &IpcParams) -> Result<(), IpcError> {
    let (t, n) = states.shape();
    if t != input.len() {
        return Err(IpcError::LengthMismatch {
            states: t,
            input: input.len(),
        });
    }
    if t == 0 {
        return Err(IpcError::NoSamples);
    }
    if n == 0 {
        return Err(IpcError::NoStateVariables);
    }
    for column in 0..n {
        if let Some((row, &value)) = states.col(column).iter().enumerate().find(|(_, v)| !v.is_finite()) {
            return Err(IpcError::NonFiniteState { row, column, value });
        }
    }
    if let Some((index, &value)) = input.iter().enumerate().find(|(_, v)| !v.is_finite()) {
        return Err(IpcError::NonFiniteInput { index, value });
    }
    if let InputDistribution::Uniform { low, high } = params.distribution {
        let slack = RANGE_TOLERANCE * (high - low);
        if let Some((index, &value)) = input
            .iter()
            .enumerate()
            .find(|(_, &u)| u < low - slack || u > high + slack)
        {
            return Err(IpcError::InputOutOfRange {
                index,
                value,
                low,
                high,
            });
        }
    }
    if params.washout >= t {
        return Err(IpcError::WashoutTooLong {
            washout: params.washout,
            samples: t,
        });
    }
    if params.check_input {
        check_input_law(&input[params.washout..], &params.distribution)?;
    }
    let samples = t - params.washout;
    if n >= samples {
        return Err(IpcError::MoreVariablesThanSamples { variables: n, samples });
    }
    let max_delay = params.overall_max_delay();
    let left = samples.saturating_sub(max_delay as usize);
    if left <= n {
        return Err(IpcError::TooFewSamples {
            samples,
            max_delay,
            left,
            variables: n,
        });
    }
    Ok(())
}

#[cfg(test)]
mod tests;
