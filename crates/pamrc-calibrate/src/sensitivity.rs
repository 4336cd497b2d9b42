//! Sensitivities of a fit: the loss and each of its parts with every fitted parameter moved
//! by ±[`RELATIVE_STEP`] of its value (±[`UNIT_STEP`] of its range when the value is 0),
//! evaluated in parallel. A parameter the loss barely feels is poorly identified by the
//! data, whatever value the fit gave it.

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
    /// d loss / d ln θ, relative to the loss: (L₊ − L₋)/(ln θ₊ − ln θ₋)/L₀ (or per unit of
    /// range for a parameter at 0).
    pub elasticity: f64,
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
            let span = if x != 0.0 && lo > 0.0 {
                (hi / lo).ln()
            } else {
                (hi - lo) / (infos[i].upper - infos[i].lower)
            };
            let rel = |a: f64, b: f64, base: f64| {
                if base.abs() > 0.0 && span > 0.0 {
                    (b - a) / span / base.abs()
                } else {
                    0.0
                }
            };
            let parts = at
                .parts
                .iter()
                .map(|(k, &v0)| {
                    let a = m.parts.get(k).copied().unwrap_or(f64::NAN);
                    let b = p.parts.get(k).copied().unwrap_or(f64::NAN);
                    (k.clone(), rel(a, b, v0))
                })
                .collect();
            Sensitivity {
                name: infos[i].name,
                value: x,
                values: [lo, hi],
                loss: [m.loss, p.loss],
                elasticity: rel(m.loss, p.loss, l0),
                minimum: m.loss >= l0 && p.loss >= l0,
                flat: (m.loss - l0).abs().max((p.loss - l0).abs()) < FLAT * l0.abs(),
                parts,
            }
        })
        .collect())
}
