//! Validated conversions from the API's protobuf messages to domain types, at the edge:
//! a missing or bad field becomes `INVALID_ARGUMENT` with a message saying what to fix.

use pamrc_core::reservoir::online::{Intercept, Learner, LmsParams, RlsParams};
use pamrc_core::reservoir::ridge::{Lambda, DEFAULT_LAMBDA};
use pamrc_core::reservoir::Signal;
use pamrc_core::session::{LoadSchedule, OnlineSpec, PhaseKind, PhaseSpec, RigLimits, TargetSpec};
use pamrc_proto::v1;
use pamrc_rig::RigInfo;

use crate::base::error::{ApiError, ApiResult};

fn bad(m: impl Into<String>) -> ApiError {
    ApiError::InvalidArgument(m.into())
}

/// Largest number of steps one phase may ask for (a day at τ = 0.1 s).
pub const MAX_PHASE_STEPS: u64 = 864_000;
/// Largest explicit sequence, values.
pub const MAX_SEQUENCE: usize = 2_000_000;

/// A proto signal as a domain signal.
pub fn signal(s: &v1::Signal) -> ApiResult<Signal> {
    use v1::signal::Kind;
    let kind = s
        .kind
        .as_ref()
        .ok_or_else(|| bad("signal: set one of sine, uniform, logistic, rossler, narma2, sequence, constant"))?;
    let sig = match kind {
        Kind::Sine(x) => Signal::Sine {
            amplitude_mpa: x.amplitude_mpa,
            offset_mpa: x.offset_mpa,
            period_s: x.period_s,
        },
        Kind::Uniform(x) => Signal::Uniform {
            low_mpa: x.low_mpa,
            high_mpa: x.high_mpa,
        },
        Kind::Logistic(x) => Signal::Logistic {
            a: x.a,
            y0: x.y0,
            low_mpa: x.low_mpa,
            high_mpa: x.high_mpa,
        },
        Kind::Rossler(x) => Signal::Rossler {
            a: x.a,
            b: x.b,
            c: x.c,
            sample_interval: x.sample_interval,
            low_mpa: x.low_mpa,
            high_mpa: x.high_mpa,
        },
        Kind::Narma2(x) => Signal::Narma2 {
            low_mpa: x.low_mpa,
            high_mpa: x.high_mpa,
        },
        Kind::Sequence(x) => {
            if x.values_mpa.len() > MAX_SEQUENCE {
                return Err(bad(format!(
                    "signal sequence has {} values; at most {MAX_SEQUENCE}",
                    x.values_mpa.len()
                )));
            }
            Signal::Sequence {
                values_mpa: x.values_mpa.clone(),
            }
        }
        Kind::Constant(x) => Signal::Constant {
            pressure_mpa: x.pressure_mpa,
        },
    };
    sig.check()?;
    Ok(sig)
}

/// A proto load schedule, checked against the limits.
pub fn load_schedule(s: &v1::LoadSchedule, limits_n: [f64; 2]) -> ApiResult<LoadSchedule> {
    let ls = LoadSchedule {
        start_n: s.start_n,
        stop_n: if s.every_steps == 0 { s.start_n } else { s.stop_n },
        step_n: s.step_n,
        every_steps: s.every_steps,
    };
    ls.check(limits_n)?;
    Ok(ls)
}

/// Load schedules of single rigs (by id) as one entry per rig of `rigs` (state order;
/// `None`: not named), each checked against its rig's load limits; empty when none is named.
pub fn rig_loads(loads: &[v1::RigLoad], rigs: &[RigInfo]) -> ApiResult<Vec<Option<LoadSchedule>>> {
    if loads.is_empty() {
        return Ok(Vec::new());
    }
    let mut out = vec![None; rigs.len()];
    for l in loads {
        let k = rigs.iter().position(|r| r.id == l.rig_id).ok_or_else(|| {
            bad(format!(
                "rig_loads names rig `{}`, which is not in the session; name one of {:?}",
                crate::base::limits::clip(&l.rig_id),
                rigs.iter().map(|r| r.id.as_str()).collect::<Vec<_>>()
            ))
        })?;
        let schedule = l
            .schedule
            .as_ref()
            .ok_or_else(|| bad(format!("rig_loads of rig `{}` has no schedule: give one", l.rig_id)))?;
        if out[k].is_some() {
            return Err(bad(format!(
                "rig_loads names rig `{}` twice; give one schedule per rig",
                l.rig_id
            )));
        }
        out[k] =
            Some(load_schedule(schedule, rigs[k].load_limits_n).map_err(|e| bad(format!("rig `{}`: {e}", l.rig_id)))?);
    }
    Ok(out)
}

/// Ridge settings: a validated grid, or a fixed λ (0 = the spec default 1e-4).
pub fn ridge(r: Option<&v1::RidgeSettings>) -> ApiResult<Lambda> {
    let Some(r) = r else {
        return Ok(Lambda::Fixed(DEFAULT_LAMBDA));
    };
    if !r.lambda_grid.is_empty() {
        if let Some(l) = r.lambda_grid.iter().find(|l| !(l.is_finite() && **l >= 0.0)) {
            return Err(bad(format!(
                "ridge lambda_grid values must be finite and >= 0, got {l}"
            )));
        }
        return Ok(Lambda::Validate(r.lambda_grid.clone()));
    }
    if !(r.lambda.is_finite() && r.lambda >= 0.0) {
        return Err(bad(format!("ridge lambda must be finite and >= 0, got {}", r.lambda)));
    }
    Ok(Lambda::Fixed(if r.lambda == 0.0 { DEFAULT_LAMBDA } else { r.lambda }))
}

/// A phase's online learning as an [`OnlineSpec`]: unset optionals take the core's
/// defaults; the numbers are checked with the phase ([`PhaseSpec::check`]), each error
/// naming its field (`online.forgetting_factor`, ...).
pub fn online(o: &v1::OnlineLearning, label: &str) -> ApiResult<OnlineSpec> {
    let rls = || -> ApiResult<RlsParams> {
        let d = RlsParams::default();
        let intercept = match v1::OnlineIntercept::try_from(o.intercept) {
            Ok(v1::OnlineIntercept::Unspecified | v1::OnlineIntercept::Joint) => Intercept::Joint,
            Ok(v1::OnlineIntercept::ErrorMean) => Intercept::ErrorMean,
            Ok(v1::OnlineIntercept::Fixed) => Intercept::Fixed,
            Err(_) => {
                return Err(bad(format!(
                    "phase {label}: online.intercept {} is unknown: use JOINT, ERROR_MEAN or FIXED",
                    o.intercept
                )))
            }
        };
        Ok(RlsParams {
            forgetting_factor: o.forgetting_factor.unwrap_or(d.forgetting_factor),
            alpha: o.alpha.unwrap_or(d.alpha),
            intercept,
        })
    };
    let learner = match v1::OnlineLearnerKind::try_from(o.learner) {
        Ok(v1::OnlineLearnerKind::Rls) => Learner::Rls(rls()?),
        Ok(v1::OnlineLearnerKind::Force) => Learner::Force(rls()?),
        Ok(v1::OnlineLearnerKind::Lms) => {
            let d = LmsParams::default();
            Learner::Lms(LmsParams {
                learning_rate: o.learning_rate.unwrap_or(d.learning_rate),
                normalised: o.normalised.unwrap_or(d.normalised),
                fit_intercept: o.fit_intercept.unwrap_or(d.fit_intercept),
            })
        }
        _ => {
            return Err(bad(format!(
                "phase {label}: online.learner: set RLS or LMS (an OPEN phase) or FORCE (a CLOSED phase)"
            )))
        }
    };
    Ok(OnlineSpec {
        learner,
        every_steps: o.every_steps.unwrap_or(1),
        start_step: o.start_step,
        stop_step: o.stop_step,
        resume: o.resume,
        standardise: o.standardise.unwrap_or(true),
    })
}

/// A proto phase as a [`PhaseSpec`] for a session on `rigs`: its signals generated over
/// `offset + steps + 1` values (τ of the first rig; random signals from their seed).
pub fn phase(p: &v1::Phase, index: usize, rigs: &[RigInfo]) -> ApiResult<(PhaseSpec, Option<Lambda>)> {
    let kind = match v1::PhaseKind::try_from(p.kind) {
        Ok(v1::PhaseKind::Washout) => PhaseKind::Washout,
        Ok(v1::PhaseKind::Collect) => PhaseKind::Collect,
        Ok(v1::PhaseKind::Train) => PhaseKind::Train,
        Ok(v1::PhaseKind::Open) => PhaseKind::Open,
        Ok(v1::PhaseKind::Closed) => PhaseKind::Closed,
        _ => {
            return Err(bad(format!(
                "phase {index}: set kind to WASHOUT, COLLECT, TRAIN, OPEN or CLOSED"
            )))
        }
    };
    let label = if p.label.is_empty() {
        format!("{index}:{}", format!("{kind:?}").to_lowercase())
    } else {
        p.label.clone()
    };
    if kind != PhaseKind::Train && (p.steps == 0 || p.steps > MAX_PHASE_STEPS) {
        return Err(bad(format!(
            "phase {label}: steps must be within 1..={MAX_PHASE_STEPS}, got {}",
            p.steps
        )));
    }
    let tau_s = rigs.first().map_or(0.1, |r| r.tau_s);
    let offset =
        usize::try_from(p.signal_offset).map_err(|_| bad(format!("phase {label}: signal_offset too large")))?;
    let len = offset + p.steps as usize + 1;
    let mut signals = Vec::with_capacity(p.signals.len());
    for (k, s) in p.signals.iter().enumerate() {
        let sig = signal(s).map_err(|e| bad(format!("phase {label}, signal {k}: {e}")))?;
        let values = match &sig {
            Signal::Sequence { values_mpa } => values_mpa.clone(),
            other => other.generate(len, tau_s, s.seed)?.pressure_mpa,
        };
        signals.push(values);
    }
    let limits = RigLimits::of(rigs);
    let load = p
        .load
        .as_ref()
        .map(|l| load_schedule(l, limits.load_n))
        .transpose()
        .map_err(|e| bad(format!("phase {label}: {e}")))?;
    let rig_loads = rig_loads(&p.rig_loads, rigs).map_err(|e| bad(format!("phase {label}: {e}")))?;
    let target = match p.target.as_ref().map(|t| v1::TargetKind::try_from(t.kind)) {
        None | Some(Ok(v1::TargetKind::Unspecified | v1::TargetKind::NextInput)) => TargetSpec::NextInput,
        Some(Ok(v1::TargetKind::Sensor)) => {
            let t = p.target.as_ref().ok_or_else(|| bad("target missing"))?;
            let first = rigs.first().ok_or_else(|| bad("no rigs"))?;
            let column = first.sensor_index(&t.sensor).ok_or_else(|| {
                bad(format!(
                    "phase {label}: target sensor `{}` is not a sensor of rig {}",
                    t.sensor, first.id
                ))
            })?;
            if rigs.iter().any(|r| r.sensor_index(&t.sensor) != Some(column)) {
                return Err(bad(format!(
                    "phase {label}: the rigs order their sensors differently; sensor targets need the same layout"
                )));
            }
            if t.subsample as usize >= first.subsamples {
                return Err(bad(format!(
                    "phase {label}: target subsample {} is out of 0..{}",
                    t.subsample, first.subsamples
                )));
            }
            TargetSpec::Sensor {
                column,
                subsample: t.subsample as usize,
            }
        }
        Some(Err(_)) => return Err(bad(format!("phase {label}: unknown target kind"))),
    };
    let lambda = match (&p.ridge, kind) {
        (Some(r), PhaseKind::Train) => Some(ridge(Some(r))?),
        _ => None,
    };
    let online_spec = p.online.as_ref().map(|o| online(o, &label)).transpose()?;
    let spec = PhaseSpec {
        kind,
        steps: if kind == PhaseKind::Train { 0 } else { p.steps },
        signals,
        offset,
        load,
        rig_loads,
        target,
        label,
        new_training_set: p.new_training_set,
        online: online_spec,
    };
    spec.check(&RigLimits::each(rigs))?;
    Ok((spec, lambda))
}

#[cfg(test)]
mod tests {
    use super::*;
    use pamrc_core::pam::PamTwin;
    use pamrc_rig::Rig;

    fn sine() -> v1::Signal {
        v1::Signal {
            kind: Some(v1::signal::Kind::Sine(v1::SineSignal {
                amplitude_mpa: 0.2,
                offset_mpa: 0.3,
                period_s: 1.2,
            })),
            seed: 0,
        }
    }

    #[test]
    fn phases_convert_and_are_validated() {
        let info = PamTwin::with_defaults(0).info().clone();
        let ok = v1::Phase {
            kind: v1::PhaseKind::Collect as i32,
            steps: 10,
            signals: vec![sine()],
            ..Default::default()
        };
        let (p, _) = phase(&ok, 0, std::slice::from_ref(&info)).unwrap();
        assert_eq!(p.signals[0].len(), 11);
        let cases = [
            (
                v1::Phase {
                    kind: 0,
                    steps: 10,
                    ..ok.clone()
                },
                "kind",
            ),
            (v1::Phase { steps: 0, ..ok.clone() }, "steps"),
            (
                v1::Phase {
                    signals: vec![],
                    ..ok.clone()
                },
                "needs a signal",
            ),
            (
                v1::Phase {
                    signals: vec![v1::Signal::default()],
                    ..ok.clone()
                },
                "set one of",
            ),
            (
                v1::Phase {
                    load: Some(v1::LoadSchedule {
                        start_n: 1e9,
                        ..Default::default()
                    }),
                    ..ok.clone()
                },
                "outside the rigs' load range",
            ),
            (
                v1::Phase {
                    target: Some(v1::Target {
                        kind: v1::TargetKind::Sensor as i32,
                        sensor: "colour".into(),
                        subsample: 0,
                    }),
                    ..ok.clone()
                },
                "not a sensor",
            ),
        ];
        for (p, needle) in cases {
            let e = phase(&p, 0, std::slice::from_ref(&info)).unwrap_err().to_string();
            assert!(e.contains(needle), "{e} should mention {needle}");
        }
        assert!(ridge(Some(&v1::RidgeSettings {
            lambda: f64::NAN,
            lambda_grid: vec![]
        }))
        .is_err());
        assert_eq!(ridge(None).unwrap(), Lambda::Fixed(1e-4));
    }
}
