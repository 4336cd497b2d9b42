//! Sensitivities of a fit: the loss and each of its parts with every fitted parameter moved
//! by ±[`RELATIVE_STEP`] of its value (±[`UNIT_STEP`] of its range when the value is 0),
//! evaluated in parallel. A parameter the loss barely feels is poorly identified by the
//! data, whatever value the fit gave it.
//!
//! At a minimum the slope (the elasticity) is about zero whatever the parameter, so what
//! says how well the data pin a parameter is the curvature: [`Sensitivity::curvature`]
//! (second difference in ln θ) and, from it, [`Sensitivity::band_1pct`], how far θ may
//! move before the loss rises by [`BAND_RISE`] (a quadratic through the three losses).

use std::collections::BTreeMap;

use rayon::prelude::*;

use pamrc_core::pam::PamParams;

use super::objective::{Evaluation, Objective};
use super::space::FitSpace;
use super::CalibrateError;

/// Relative step of a sensitivity.
pub const RELATIVE_STEP: f64 = 0.05;
/// Step, as a share of the range, for a parameter at 0.
pub const UNIT_STEP: f64 = 0.02;
/// A ±5% move that changes the loss by less than this share of it marks the parameter as
/// poorly identified.
pub const FLAT: f64 = 0.01;
/// The loss rise that defines [`Sensitivity::band_1pct`]: 1 % of the loss at the fit.
pub const BAND_RISE: f64 = 0.01;

/// One parameter's sensitivities.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct Sensitivity {
    /// Parameter.
    pub name: &'static str,
    /// Its fitted value.
    pub value: f64,
    /// The values evaluated below and above.
    pub values: [f64; 2],
    /// The loss there.
    pub loss: [f64; 2],
    /// d loss / d ln θ, relative to the loss (or per unit of range for a parameter at 0):
    /// the three-point slope through L₋, L₀, L₊ at their offsets in ln θ.
    pub elasticity: f64,
    /// d² loss / d(ln θ)², relative to the loss (or per unit of range squared for a parameter
    /// at 0): the three-point second difference through L₋, L₀, L₊; 0 at a bound.
    pub curvature: f64,
    /// How far θ may move (a fraction of θ, e.g. 0.03 = ±3 %; of the range for a parameter
    /// at 0) before the loss rises by [`BAND_RISE`] of itself: √(2·[`BAND_RISE`]/curvature).
    /// `None` where the curvature is not positive (not at a minimum, or flat to rounding).
    pub band_1pct: Option<f64>,
    /// The loss rises on both sides: the fit is at a minimum along this parameter.
    pub minimum: bool,
    /// max(|L± − L₀|)/L₀ < [`FLAT`].
    pub flat: bool,
    /// The same elasticity of each part of the loss.
    pub parts: BTreeMap<String, f64>,
}

/// Sensitivities of `objective` around `params` for the parameters of `space`.
pub fn sensitivities(
    objective: &dyn Objective,
    params: &PamParams,
    at: &Evaluation,
    space: &FitSpace,
) -> Result<Vec<Sensitivity>, CalibrateError> {
    let infos = space.infos();
    let probes: Vec<(usize, f64, f64)> = infos
        .iter()
        .enumerate()
        .map(|(i, info)| {
            let x = params.get(info.name)?;
            let (lo, hi) = if x != 0.0 {
                (x * (1.0 - RELATIVE_STEP), x * (1.0 + RELATIVE_STEP))
            } else {
                (
                    x - UNIT_STEP * (info.upper - info.lower),
                    x + UNIT_STEP * (info.upper - info.lower),
                )
            };
            let (lo, hi) = (lo.min(hi).max(info.lower), hi.max(lo).min(info.upper));
            Ok((i, lo, hi))
        })
        .collect::<Result<_, CalibrateError>>()?;
    let jobs: Vec<(usize, f64)> = probes.iter().flat_map(|&(i, lo, hi)| [(i, lo), (i, hi)]).collect();
    let evals: Vec<Evaluation> = jobs
        .par_iter()
        .map(|&(i, x)| {
            let mut p = params.clone();
            p.set(infos[i].name, x)?;
            p.check()?;
            objective.evaluate(&p)
        })
        .collect::<Result<_, CalibrateError>>()?;
    let l0 = at.loss;
    Ok(probes
        .iter()
        .enumerate()
        .map(|(j, &(i, lo, hi))| {
            let (m, p) = (&evals[2 * j], &evals[2 * j + 1]);
            let x = params.get(infos[i].name).unwrap_or(f64::NAN);
            // The probes' offsets below and above, in ln θ (or in units of the range for a
            // parameter at 0); unequal where a bound clipped a step, and −5 %/+5 % are
            // unequal in ln θ (0.0513 / 0.0488), so both differences take the offsets as they
            // are (three-point formulas on a non-uniform grid).
            let (h1, h2) = if x > 0.0 && lo > 0.0 {
                ((x / lo).ln(), (hi / x).ln())
            } else {
                let range = infos[i].upper - infos[i].lower;
                ((x - lo) / range, (hi - x) / range)
            };
            // f'(0) ≈ [h₁²(f₊ − f₀) − h₂²(f₋ − f₀)] / (h₁h₂(h₁ + h₂)), relative to `base`;
            // one-sided where a bound leaves one offset at 0.
            let slope = |lo_v: f64, v0: f64, hi_v: f64, base: f64| {
                if base.abs() == 0.0 || h1 + h2 <= 0.0 {
                    0.0
                } else if h1 > 0.0 && h2 > 0.0 {
                    (h1 * h1 * (hi_v - v0) - h2 * h2 * (lo_v - v0)) / (h1 * h2 * (h1 + h2)) / base.abs()
                } else {
                    (hi_v - lo_v) / (h1 + h2) / base.abs()
                }
            };
            // f''(0) ≈ 2[(f₊ − f₀)/h₂ + (f₋ − f₀)/h₁] / (h₁ + h₂), relative to the loss.
            let curvature = if l0.abs() > 0.0 && h1 > 0.0 && h2 > 0.0 {
                2.0 * ((p.loss - l0) / h2 + (m.loss - l0) / h1) / (h1 + h2) / l0.abs()
            } else {
                0.0
            };
            let parts = at
                .parts
                .iter()
                .map(|(k, &v0)| {
                    let a = m.parts.get(k).copied().unwrap_or(f64::NAN);
                    let b = p.parts.get(k).copied().unwrap_or(f64::NAN);
                    (k.clone(), slope(a, v0, b, v0))
                })
                .collect();
            Sensitivity {
                name: infos[i].name,
                value: x,
                values: [lo, hi],
                loss: [m.loss, p.loss],
                elasticity: slope(m.loss, l0, p.loss, l0),
                curvature,
                band_1pct: (curvature > 0.0).then(|| (2.0 * BAND_RISE / curvature).sqrt()),
                minimum: m.loss >= l0 && p.loss >= l0,
                flat: (m.loss - l0).abs().max((p.loss - l0).abs()) < FLAT * l0.abs(),
                parts,
            }
        })
        .collect())
}

#[cfg(test)]
mod tests {
    use super::*;

    /// loss = 1 + c·(ln(θ/θ*) − a₀)², minimum 1 at ln(θ/θ*) = a₀; at θ* its slope in ln θ
    /// is −2c·a₀ and its second derivative 2c.
    struct Bowl {
        c: f64,
        a0: f64,
    }

    impl Objective for Bowl {
        fn evaluate(&self, p: &PamParams) -> Result<Evaluation, CalibrateError> {
            let a = (p.fill_tau_s / 0.03).ln() - self.a0;
            Ok(Evaluation {
                loss: 1.0 + self.c * a * a,
                parts: BTreeMap::new(),
            })
        }
        fn describe(&self) -> String {
            "bowl".into()
        }
    }

    fn at_theta_star(c: f64, a0: f64) -> Sensitivity {
        let space = FitSpace::new(&["fill_tau_s"]).unwrap();
        let p = PamParams {
            fill_tau_s: 0.03,
            ..PamParams::default()
        };
        let bowl = Bowl { c, a0 };
        let at = bowl.evaluate(&p).unwrap();
        sensitivities(&bowl, &p, &at, &space).unwrap().remove(0)
    }

    #[test]
    fn the_curvature_and_the_one_percent_band_measure_a_bowl() {
        // Sharp: the loss rises 1 % at ±sqrt(0.01/c) in ln θ.
        let s = at_theta_star(50.0, 0.0);
        assert!(s.minimum && !s.flat, "{s:?}");
        assert!(s.elasticity.abs() < 1e-9, "the slope is 0 at a minimum: {s:?}");
        assert!((s.curvature / 100.0 - 1.0).abs() < 1e-6, "{s:?}");
        let band = s.band_1pct.unwrap();
        assert!((band / (0.01f64 / 50.0).sqrt() - 1.0).abs() < 1e-6, "{band}");
        // Shallow: flagged flat, a wide band.
        let s = at_theta_star(0.5, 0.0);
        assert!(s.minimum && s.flat, "{s:?}");
        assert!(s.band_1pct.unwrap() > 0.1, "{s:?}");
        // Off the minimum: the slope, relative to the loss there, and the same curvature.
        let s = at_theta_star(50.0, 0.01);
        let l0 = 1.0 + 50.0 * 0.01 * 0.01;
        assert!((s.elasticity - (-2.0 * 50.0 * 0.01) / l0).abs() < 1e-6, "{s:?}");
        assert!((s.curvature - 100.0 / l0).abs() < 1e-6, "{s:?}");
    }
}
