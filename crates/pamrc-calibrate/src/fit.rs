//! The fit: argmin's Nelder–Mead on the coordinates of [`FitSpace`], restarted around its
//! best point while that still improves, from one or several starts (in parallel), within a
//! budget of evaluations. Every evaluation is cached by its coordinates' bits, so a vertex
//! the method asks for twice costs once; the first simplex of each round is evaluated in
//! parallel (rayon) before the sequential method takes over.
//!
//! A parameter set the twin refuses, or whose evaluation fails, costs [`PENALTY`]: the
//! method steps away from it, and the report counts such evaluations.

use std::collections::HashMap;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::Mutex;

use argmin::core::{CostFunction, Executor};
use argmin::solver::neldermead::NelderMead;
use rand::Rng;
use rayon::prelude::*;

use pamrc_core::pam::{noise, PamParams};
use pamrc_experiments::Progress;

use super::objective::{Evaluation, Objective};
use super::space::{logit, sigmoid, FitSpace, EDGE};
use super::CalibrateError;

/// Loss of a parameter set the twin refuses or whose evaluation fails.
pub const PENALTY: f64 = 1e12;

/// Settings of a fit.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct FitSettings {
    /// Evaluations of the objective, over every start and restart.
    pub max_evaluations: usize,
    /// Edge of the first simplex, as a share of each parameter's (warped) range.
    pub initial_step: f64,
    /// A round ends when the standard deviation of its simplex's losses falls below this
    /// share of the best loss.
    pub tolerance: f64,
    /// Fresh simplexes around the best point after a round converged, while a round still
    /// lowers the loss by more than `tolerance`.
    pub restarts: usize,
    /// Independent starts run in parallel: the base parameters, and `starts − 1` points drawn
    /// around them (±[`START_SPREAD`] of each range).
    pub starts: usize,
    /// Seed of the extra starts.
    pub seed: u64,
}

/// Half-width of the region the extra starts are drawn from, as a share of each range.
pub const START_SPREAD: f64 = 0.15;

impl Default for FitSettings {
    fn default() -> Self {
        Self {
            max_evaluations: 400,
            initial_step: 0.1,
            tolerance: 1e-4,
            restarts: 3,
            starts: 1,
            seed: 1,
        }
    }
}

/// The result of a fit.
#[derive(Debug, Clone)]
pub struct FitOutcome {
    /// The fitted parameters (the base with the best point found).
    pub params: PamParams,
    /// Evaluation of the base parameters.
    pub start: Evaluation,
    /// Evaluation of the fitted parameters.
    pub best: Evaluation,
    /// Evaluations spent (cached repeats not counted).
    pub evaluations: usize,
    /// Evaluations that failed and cost [`PENALTY`].
    pub failed_evaluations: usize,
    /// The first failure's message, if any.
    pub first_failure: Option<String>,
    /// (evaluation, best loss so far) whenever the best improved.
    pub history: Vec<(usize, f64)>,
    /// Fitted parameters that ended within 1% of a bound.
    pub at_bounds: Vec<&'static str>,
}

struct Best {
    loss: f64,
    params: Option<PamParams>,
    evaluation: Option<Evaluation>,
}

/// State shared by every start of a fit.
struct Shared<'a> {
    space: &'a FitSpace,
    base: &'a PamParams,
    objective: &'a dyn Objective,
    progress: &'a dyn Progress,
    budget: usize,
    evaluations: AtomicUsize,
    failures: AtomicUsize,
    first_failure: Mutex<Option<String>>,
    cache: Mutex<HashMap<Vec<u64>, f64>>,
    best: Mutex<Best>,
    history: Mutex<Vec<(usize, f64)>>,
}

impl Shared<'_> {
    fn exhausted(&self) -> bool {
        self.evaluations.load(Ordering::SeqCst) >= self.budget
    }

    /// The loss at coordinates `z`; `None` once the budget is spent.
    fn loss(&self, z: &[f64]) -> Option<f64> {
        let key: Vec<u64> = z.iter().map(|v| v.to_bits()).collect();
        if let Some(&c) = self.cache.lock().ok()?.get(&key) {
            return Some(c);
        }
        if self.evaluations.fetch_add(1, Ordering::SeqCst) >= self.budget {
            return None;
        }
        let result = self
            .space
            .params_at(self.base, z)
            .and_then(|p| self.objective.evaluate(&p).map(|e| (p, e)));
        let loss = match result {
            Ok((p, e)) if e.loss.is_finite() => {
                let loss = e.loss;
                if let Ok(mut best) = self.best.lock() {
                    if loss < best.loss {
                        best.loss = loss;
                        best.params = Some(p);
                        best.evaluation = Some(e);
                        if let Ok(mut h) = self.history.lock() {
                            h.push((self.evaluations.load(Ordering::SeqCst), loss));
                        }
                    }
                }
                loss
            }
            Ok((_, e)) => self.fail(format!("the loss is {}", e.loss)),
            Err(e) => self.fail(e.to_string()),
        };
        self.progress.advance(1);
        if let Ok(mut c) = self.cache.lock() {
            c.insert(key, loss);
        }
        Some(loss)
    }

    fn fail(&self, why: String) -> f64 {
        self.failures.fetch_add(1, Ordering::SeqCst);
        if let Ok(mut f) = self.first_failure.lock() {
            f.get_or_insert(why);
        }
        PENALTY
    }

    fn best_z(&self) -> Option<Vec<f64>> {
        let best = self.best.lock().ok()?;
        let p = best.params.as_ref()?;
        self.space.coordinates(p).ok()
    }

    fn best_loss(&self) -> f64 {
        self.best.lock().map_or(f64::INFINITY, |b| b.loss)
    }
}

/// argmin's view of the objective.
struct Problem<'s, 'a> {
    shared: &'s Shared<'a>,
}

/// The budget ran out during a round (not a failure: the fit keeps its best point).
#[derive(Debug, thiserror::Error)]
#[error("evaluation budget spent")]
struct BudgetSpent;

impl CostFunction for Problem<'_, '_> {
    type Param = Vec<f64>;
    type Output = f64;

    fn cost(&self, z: &Self::Param) -> Result<Self::Output, argmin::core::Error> {
        self.shared.loss(z).ok_or_else(|| BudgetSpent.into())
    }
}

/// The first simplex around `z`: `z` and, per coordinate, `z` moved by `step` of its range
/// (towards the middle when that side has no room).
fn simplex(z: &[f64], step: f64) -> Vec<Vec<f64>> {
    let mut out = vec![z.to_vec()];
    for i in 0..z.len() {
        let s = sigmoid(z[i]);
        let moved = if s + step <= 1.0 - EDGE { s + step } else { s - step };
        let mut v = z.to_vec();
        v[i] = logit(moved.clamp(EDGE, 1.0 - EDGE));
        out.push(v);
    }
    out
}

/// Nelder–Mead rounds from `start` until the budget is spent, a round no longer improves,
/// or the restarts are used up.
fn descend(shared: &Shared<'_>, start: Vec<f64>, settings: &FitSettings) -> Result<(), CalibrateError> {
    let mut z = start;
    let mut previous = f64::INFINITY;
    for _round in 0..=settings.restarts {
        if shared.exhausted() {
            break;
        }
        let vertices = simplex(&z, settings.initial_step);
        // The first simplex in parallel; the method then finds these in the cache.
        let losses: Vec<Option<f64>> = vertices.par_iter().map(|v| shared.loss(v)).collect();
        if losses.iter().any(Option::is_none) {
            break;
        }
        let scale = losses
            .iter()
            .flatten()
            .copied()
            .fold(f64::INFINITY, f64::min)
            .max(1e-300);
        let solver = NelderMead::new(vertices)
            .with_sd_tolerance(settings.tolerance * scale)
            .map_err(|e| CalibrateError::Optimiser(e.to_string()))?;
        let run = Executor::new(Problem { shared }, solver)
            .configure(|s| s.max_iters(shared.budget as u64))
            .run();
        if let Err(e) = run {
            if e.downcast_ref::<BudgetSpent>().is_none() {
                return Err(CalibrateError::Optimiser(e.to_string()));
            }
            break;
        }
        let best = shared.best_loss();
        if previous.is_finite() && previous - best <= settings.tolerance * best.abs() {
            break;
        }
        previous = best;
        match shared.best_z() {
            Some(b) => z = b,
            None => break,
        }
    }
    Ok(())
}

/// Fits the parameters of `space`, starting from `base`, to minimise `objective`.
pub fn fit(
    objective: &dyn Objective,
    base: &PamParams,
    space: &FitSpace,
    settings: &FitSettings,
    progress: &dyn Progress,
) -> Result<FitOutcome, CalibrateError> {
    let n = space.dim();
    let needed = (n + 1) * 2 * settings.starts.max(1);
    if settings.max_evaluations < needed {
        return Err(CalibrateError::Settings(format!(
            "{} evaluations cannot fit {n} parameters from {} start(s): give at least {needed}",
            settings.max_evaluations,
            settings.starts.max(1)
        )));
    }
    if !(settings.initial_step > 0.0 && settings.initial_step < 0.5) {
        return Err(CalibrateError::Settings(format!(
            "the initial step is a share of each range in (0, 0.5), got {}",
            settings.initial_step
        )));
    }
    base.check()?;
    let z0 = space.coordinates(base)?;
    progress.start("calibrate", settings.max_evaluations as u64);
    let start = objective.evaluate(base)?;
    let shared = Shared {
        space,
        base,
        objective,
        progress,
        budget: settings.max_evaluations,
        evaluations: AtomicUsize::new(0),
        failures: AtomicUsize::new(0),
        first_failure: Mutex::new(None),
        cache: Mutex::new(HashMap::new()),
        best: Mutex::new(Best {
            loss: start.loss,
            params: Some(base.clone()),
            evaluation: Some(start.clone()),
        }),
        history: Mutex::new(vec![(0, start.loss)]),
    };
    let mut starts = vec![z0.clone()];
    let mut rng = noise::stream(settings.seed, "calibrate/starts");
    let s0: Vec<f64> = z0.iter().map(|&z| sigmoid(z)).collect();
    for _ in 1..settings.starts.max(1) {
        starts.push(
            s0.iter()
                .map(|&s| logit((s + rng.random_range(-START_SPREAD..START_SPREAD)).clamp(EDGE, 1.0 - EDGE)))
                .collect(),
        );
    }
    let per_start = FitSettings {
        max_evaluations: settings.max_evaluations,
        ..settings.clone()
    };
    starts
        .into_par_iter()
        .map(|z| descend(&shared, z, &per_start))
        .collect::<Result<Vec<()>, CalibrateError>>()?;
    progress.finish();
    let best = shared
        .best
        .into_inner()
        .map_err(|_| CalibrateError::Optimiser("a fit thread panicked".into()))?;
    let params = best.params.unwrap_or_else(|| base.clone());
    let at_bounds = space.at_bounds(&params, 0.01);
    Ok(FitOutcome {
        best: best.evaluation.unwrap_or_else(|| start.clone()),
        start,
        params,
        evaluations: shared.evaluations.load(Ordering::SeqCst).min(settings.max_evaluations),
        failed_evaluations: shared.failures.load(Ordering::SeqCst),
        first_failure: shared.first_failure.into_inner().ok().flatten(),
        history: shared.history.into_inner().unwrap_or_default(),
        at_bounds,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use pamrc_experiments::NoProgress;
    use std::collections::BTreeMap;

    /// A quadratic bowl in two parameters, minimum at known values.
    struct Bowl;

    impl Objective for Bowl {
        fn evaluate(&self, p: &PamParams) -> Result<Evaluation, CalibrateError> {
            let a = (p.fill_tau_s / 0.07).ln();
            let b = (p.rest_length_mm - 101.0) / 5.0;
            Ok(Evaluation {
                loss: a * a + b * b + 0.3 * a * b,
                parts: BTreeMap::new(),
            })
        }
        fn describe(&self) -> String {
            "bowl".into()
        }
    }

    #[test]
    fn finds_the_minimum_of_a_bowl_within_budget() {
        let space = FitSpace::new(&["fill_tau_s", "rest_length_mm"]).unwrap();
        let settings = FitSettings {
            max_evaluations: 300,
            tolerance: 1e-10,
            ..FitSettings::default()
        };
        let out = fit(&Bowl, &PamParams::default(), &space, &settings, &NoProgress).unwrap();
        assert!(
            (out.params.fill_tau_s / 0.07 - 1.0).abs() < 1e-3,
            "{}",
            out.params.fill_tau_s
        );
        assert!(
            (out.params.rest_length_mm - 101.0).abs() < 1e-2,
            "{}",
            out.params.rest_length_mm
        );
        assert!(out.evaluations <= 300);
        assert!(out.best.loss < out.start.loss);
        assert!(out.history.windows(2).all(|w| w[1].1 < w[0].1));
        // Two starts in parallel share the budget and agree.
        let two = fit(
            &Bowl,
            &PamParams::default(),
            &space,
            &FitSettings { starts: 2, ..settings },
            &NoProgress,
        )
        .unwrap();
        assert!((two.params.fill_tau_s / 0.07 - 1.0).abs() < 1e-3);
    }

    #[test]
    fn too_small_a_budget_is_refused() {
        let space = FitSpace::new(&["fill_tau_s", "rest_length_mm"]).unwrap();
        let settings = FitSettings {
            max_evaluations: 3,
            ..FitSettings::default()
        };
        let e = fit(&Bowl, &PamParams::default(), &space, &settings, &NoProgress).unwrap_err();
        assert!(e.to_string().contains("at least 6"), "{e}");
    }
}
