//! `online-drift` (issue 26): why a drifting muscle wants a readout that keeps learning.
//!
//! The limit-cycle embedding of Fig. 6 (spec 2: washout 1,000 steps, collect 4,000, 1,000
//! teacher-forced; the sine of Eq. 2, T = 1.2 s, τ = 0.1 s, all four sensors, 100 N) is
//! closed for [`CLOSED_STEPS`] steps, one hour of the twin's time, while the twin ages
//! ([`AGEING`]: the stiffness A of paper Eq. 18 +30 % an hour, the reference resistance
//! +17.2 Ω an hour, 10 % of R_ref; an assumption of this experiment, not of the paper). The
//! twin's clock starts at its reset, so it has aged 10 minutes when the loop closes.
//!
//! Four runs, each from the same seed:
//! - **ridge, no ageing**: the control; what the embedding does on a muscle that does not
//!   change;
//! - **ridge**: trained once (spec 2) and never updated;
//! - **RLS**: in the last [`RECALIBRATE_STEPS`] of every [`RECALIBRATE_EVERY_STEPS`] but the
//!   hour's last (minutes 9-10, 19-20, ..., 49-50) the loop opens and RLS
//!   ([`RLS_FORGETTING`]) refits the readout teacher forced, resuming its P: the periodic
//!   recalibration a lab would schedule;
//! - **FORCE** (Sussillo & Abbott 2009): the RLS rule at every closed-loop step
//!   ([`FORCE_FORGETTING`]), the error the readout's output against the sine's continuation.
//!
//! Each minute of the closed hour ([`WINDOW_STEPS`]) is measured: the NMSE of ŷ_n against
//! the target p*_{n+1} (paper Eq. 8; a free-running cycle whose phase slips scores badly on
//! it even when its shape is right), the same NMSE at the best shift of the target within
//! one period (the cycle's shape), and the period of ŷ (mean crossings).

use serde_json::{json, Value};

use super::arm::teacher_force;
use super::output::{fmt, Comparison};
use super::plot::{self, Panel, Series};
use super::protocol::ClosedLoopSettings;
use super::{Context, ExperimentError, Outcome, Staging};
use pamrc_core::pam::{Ageing, PamTwin};
use pamrc_core::reservoir::metrics::nmse;
use pamrc_core::reservoir::online::{Intercept, Learner, RlsParams};
use pamrc_core::reservoir::Signal;
use pamrc_core::rig::Rig;
use pamrc_core::session::{Engine, OnlineSpec, PhaseKind, PhaseSpec};

/// τ of the limit cycle, s [P].
pub const TAU_S: f64 = 0.1;
/// Load during the run, N [P] (Fig. 6).
pub const LOAD_N: f64 = 100.0;
/// Closed-loop steps: one hour at τ = 0.1 s (issue 26).
pub const CLOSED_STEPS: u64 = 36_000;
/// Steps of one measured window: a minute.
pub const WINDOW_STEPS: usize = 600;
/// The twin's ageing [A] (issue 26 asks for a stated drift of stiffness and resistance):
/// A +5 % an hour, R_ref +2.87 Ω an hour (1.67 % of paper-v2's 172 Ω). Chosen so that the
/// ridge still holds the cycle when the loop closes (10 minutes of ageing) and has lost its
/// shape by the end of the hour; at 30 %/h it had lost it before the loop closed.
pub const AGEING: Ageing = Ageing {
    stiffness_per_h: 0.05,
    resistance_ref_ohm_per_h: 2.87,
};
/// RLS recalibration: the loop opens once in every this many steps (10 minutes) ...
pub const RECALIBRATE_EVERY_STEPS: u64 = 6_000;
/// ... for this many steps (one minute), teacher forced.
pub const RECALIBRATE_STEPS: u64 = 600;
/// λ_f of the RLS recalibration: a memory of about 1,000 steps, more than one window.
pub const RLS_FORGETTING: f64 = 0.999;
/// λ_f of FORCE: none (1). With forgetting (0.9995, 0.99995) it lost the cycle sooner.
pub const FORCE_FORGETTING: f64 = 1.0;
/// α of P₀ = I/α (standard units, where one step adds about 1 to each diagonal value of the
/// data's Gram) of both learners: they start from the trained readout and weigh it as about
/// this many steps of data. Measured at 1, 100, 10⁴, 10⁵, 10⁶: 10⁴ kept RLS's recalibrated
/// shape best; FORCE lost the cycle at each (the note of issue 26 has the table).
pub const PRIOR_STEPS: f64 = 1e4;

/// The readouts compared.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Learning {
    /// Ridge trained once, on a twin that does not age (the control).
    RidgeNoAgeing,
    /// Ridge trained once.
    Ridge,
    /// Periodic teacher-forced RLS recalibration.
    Rls,
    /// FORCE at every closed-loop step.
    Force,
}

impl Learning {
    /// Every run, in table order.
    pub const ALL: [Learning; 4] = [Learning::RidgeNoAgeing, Learning::Ridge, Learning::Rls, Learning::Force];

    /// Its name in `results.json` and the figure.
    pub fn name(self) -> &'static str {
        match self {
            Learning::RidgeNoAgeing => "ridge, no ageing",
            Learning::Ridge => "ridge",
            Learning::Rls => "RLS",
            Learning::Force => "FORCE",
        }
    }
}

/// One minute of the closed hour.
#[derive(Debug, Clone, serde::Serialize)]
pub struct Window {
    /// Start of the window, minutes since the loop closed.
    pub start_min: f64,
    /// NMSE of ŷ_n against p*_{n+1} (paper Eq. 8).
    pub nmse: f64,
    /// The same at the best shift of the target within one period (the cycle's shape).
    pub nmse_shape: f64,
    /// Period of ŷ, s (mean crossings; None: fewer than two).
    pub period_s: Option<f64>,
    /// Whether the loop was open (teacher forced, an RLS recalibration) in this window.
    pub open: bool,
}

/// One run's hour.
#[derive(Debug, Clone, serde::Serialize)]
pub struct Run {
    /// [`Learning::name`].
    pub learning: &'static str,
    /// Every minute.
    pub windows: Vec<Window>,
    /// Online updates made in the hour.
    pub updates: u64,
    /// The readout version at the end.
    pub readout_version: u64,
}

/// Period of `y`, s: the mean interval between its upward crossings of its mean.
fn period_s(y: &[f64], tau_s: f64) -> Option<f64> {
    let mean = y.iter().sum::<f64>() / y.len().max(1) as f64;
    let ups: Vec<usize> = (1..y.len()).filter(|&i| y[i - 1] < mean && y[i] >= mean).collect();
    match (ups.first(), ups.last()) {
        (Some(a), Some(b)) if ups.len() >= 2 => Some((b - a) as f64 / (ups.len() - 1) as f64 * tau_s),
        _ => None,
    }
}

/// NMSE of `y` against `t` at the best shift of `t` by up to `max_shift` steps either way.
fn nmse_shape(y: &[f64], t: &[f64], max_shift: usize) -> f64 {
    let n = y.len().min(t.len());
    (0..=max_shift)
        .flat_map(|s| [(s, 0), (0, s)])
        .filter(|(a, b)| n > a.max(b) + 2)
        .map(|(a, b)| nmse(&y[a..n - b], &t[b..n - a]))
        .fold(f64::INFINITY, f64::min)
}

/// The closed hour of one run, as PhaseSpecs: FORCE one CLOSED phase that learns; RLS
/// closed stretches with a teacher-forced minute after each; the ridges one CLOSED phase.
fn hour(learning: Learning, signal: &[f64], offset: usize) -> Vec<PhaseSpec> {
    let rls = |forgetting_factor: f64| RlsParams {
        forgetting_factor,
        alpha: PRIOR_STEPS,
        intercept: Intercept::Joint,
    };
    let phase = |kind, steps: u64, at: u64, label: &str| PhaseSpec {
        signals: vec![signal.to_vec()],
        offset: offset + at as usize,
        ..PhaseSpec::new(kind, steps, label)
    };
    match learning {
        Learning::RidgeNoAgeing | Learning::Ridge => vec![phase(PhaseKind::Closed, CLOSED_STEPS, 0, "closed")],
        Learning::Force => vec![phase(PhaseKind::Closed, CLOSED_STEPS, 0, "force")
            .with_online(OnlineSpec::new(Learner::Force(rls(FORCE_FORGETTING))))],
        Learning::Rls => {
            // The last minute of every 10 but the hour's last: minutes 9-10, ..., 49-50.
            let mut phases = Vec::new();
            let mut at = 0;
            while CLOSED_STEPS - at > RECALIBRATE_EVERY_STEPS {
                let closed = RECALIBRATE_EVERY_STEPS - RECALIBRATE_STEPS;
                phases.push(phase(PhaseKind::Closed, closed, at, "closed"));
                let spec = OnlineSpec::new(Learner::Rls(rls(RLS_FORGETTING)));
                let spec = if at == 0 { spec } else { spec.resumed() };
                phases.push(phase(PhaseKind::Open, RECALIBRATE_STEPS, at + closed, "recalibrate").with_online(spec));
                at += RECALIBRATE_EVERY_STEPS;
            }
            phases.push(phase(PhaseKind::Closed, CLOSED_STEPS - at, at, "closed"));
            phases
        }
    }
}

fn run_one(ctx: &Context<'_>, learning: Learning) -> Result<Run, ExperimentError> {
    let mut params = ctx
        .rigs
        .params()
        .ok_or_else(|| {
            ExperimentError::Invalid(
                "online-drift ages the in-process twin (its ageing is a setting of the twin): run it without --rig/--server".into(),
            )
        })?
        .clone();
    params.tau_s = TAU_S;
    params.initial_load_n = LOAD_N;
    let twin = PamTwin::new("sim", params, ctx.run_seed("online-drift"))?;
    let mut twin = match learning {
        Learning::RidgeNoAgeing => twin,
        _ => twin.with_ageing(AGEING)?,
    };
    let settings = ClosedLoopSettings::default();
    let lead = settings.wash + settings.train + settings.forced;
    let signal = Signal::paper_sine()
        .generate(
            lead + CLOSED_STEPS as usize + 1,
            TAU_S,
            ctx.run_seed("online-drift/signal"),
        )?
        .pressure_mpa;
    let forced = teacher_force(&mut [&mut twin as &mut dyn Rig], vec![signal.clone()], &settings, ctx)?;
    let mut engine: Engine = forced.engine;
    let (mut y, mut t, mut open) = (Vec::new(), Vec::new(), Vec::new());
    let mut updates = 0;
    for phase in hour(learning, &signal, lead) {
        engine.begin_phase(&phase)?;
        for i in 0..phase.steps {
            let o = engine.step(&mut [&mut twin as &mut dyn Rig], &phase, i)?;
            y.push(o.y_hat.first().copied().unwrap_or(f64::NAN));
            t.push(o.target.first().copied().unwrap_or(f64::NAN));
            open.push(!o.closed);
            updates += u64::from(o.online.is_some());
            if (i + 1) % 1000 == 0 {
                ctx.progress.advance(1000);
            }
        }
    }
    let period_steps = (1.2 / TAU_S).round() as usize;
    let windows = (0..y.len() / WINDOW_STEPS)
        .map(|w| {
            let r = w * WINDOW_STEPS..(w + 1) * WINDOW_STEPS;
            Window {
                start_min: (w * WINDOW_STEPS) as f64 * TAU_S / 60.0,
                nmse: nmse(&y[r.clone()], &t[r.clone()]),
                nmse_shape: nmse_shape(&y[r.clone()], &t[r.clone()], period_steps),
                period_s: period_s(&y[r.clone()], TAU_S),
                open: open[r].iter().any(|&o| o),
            }
        })
        .collect();
    Ok(Run {
        learning: learning.name(),
        windows,
        updates,
        readout_version: engine.readout_version(),
    })
}

/// The window that starts at `minute` (or the last).
fn at_minute(run: &Run, minute: f64) -> Option<&Window> {
    run.windows
        .iter()
        .find(|w| (w.start_min - minute).abs() < 1e-9)
        .or_else(|| run.windows.last())
}

/// Runs the experiment (see the module's documentation).
pub fn run(ctx: &Context<'_>, st: &Staging) -> Result<Outcome, ExperimentError> {
    ctx.progress
        .start("online-drift", Learning::ALL.len() as u64 * CLOSED_STEPS);
    let runs = ctx.map_runs(&Learning::ALL, |&l| run_one(ctx, l))?;
    ctx.progress.finish();

    let series = |f: &dyn Fn(&Window) -> Option<f64>| -> Vec<Series> {
        runs.iter()
            .enumerate()
            .map(|(k, r)| {
                Series::line(
                    r.learning,
                    r.windows
                        .iter()
                        .filter(|w| !w.open)
                        .filter_map(|w| f(w).filter(|v| v.is_finite()).map(|v| (w.start_min, v)))
                        .collect(),
                    k,
                )
            })
            .collect()
    };
    let mut nmse_panel = Panel::new(
        "NMSE of the closed loop against the target cycle, each minute",
        "minutes since the loop closed",
        "NMSE",
    )
    .log_y();
    let mut shape_panel = Panel::new(
        "NMSE at the best phase shift (the cycle's shape)",
        "minutes since the loop closed",
        "NMSE",
    )
    .log_y();
    let mut period_panel = Panel::new("Period of the output", "minutes since the loop closed", "period (s)");
    for s in series(&|w| Some(w.nmse)) {
        nmse_panel = nmse_panel.with(s);
    }
    for s in series(&|w| Some(w.nmse_shape)) {
        shape_panel = shape_panel.with(s);
    }
    for s in series(&|w| w.period_s) {
        period_panel = period_panel.with(s);
    }
    plot::render(
        &st.path("online_drift.png"),
        &[nmse_panel, shape_panel, period_panel],
        1,
        (1000, 330),
    )?;

    let minutes = [0.0, 30.0, 59.0];
    let mut notes = String::from(
        "\n## NMSE against the target cycle at 0, 30 and 60 minutes of the closed loop\n\n\
         Each a one-minute window (the last is minute 59-60); in brackets the NMSE at the best shift \
         of the target within one period (the cycle's shape), then the period of the output.\n\n\
         | readout | 0 min | 30 min | 60 min | updates |\n|---|---|---|---|---|\n",
    );
    for r in &runs {
        let cell = |m: f64| match at_minute(r, m) {
            Some(w) => format!(
                "{} ({}), {} s",
                fmt(Some(w.nmse), 4),
                fmt(Some(w.nmse_shape), 4),
                fmt(w.period_s, 2)
            ),
            None => "n/a".into(),
        };
        notes.push_str(&format!(
            "| {} | {} | {} | {} | {} |\n",
            r.learning,
            cell(minutes[0]),
            cell(minutes[1]),
            cell(minutes[2]),
            r.updates
        ));
    }
    notes.push_str(&format!(
        "\nThe twin ages by {} per hour in its stiffness A (paper Eq. 18) and {} ohm per hour in its \
         reference resistance; RLS recalibrates for {} steps every {} steps (lambda_f = {}); FORCE updates \
         at every closed-loop step (lambda_f = {}). Minutes with an open-loop recalibration are left out of \
         the figure.\n",
        AGEING.stiffness_per_h,
        AGEING.resistance_ref_ohm_per_h,
        RECALIBRATE_STEPS,
        RECALIBRATE_EVERY_STEPS,
        RLS_FORGETTING,
        FORCE_FORGETTING
    ));
    let end = |name: &str| {
        runs.iter()
            .find(|r| r.learning == name)
            .and_then(|r| at_minute(r, minutes[2]))
            .map(|w| w.nmse)
    };
    let summary = vec![
        Comparison::new(
            "NMSE at 60 min, ridge trained once (ageing)",
            fmt(end("ridge"), 4),
            "not in the paper",
            "issue 26: degrades as the muscle ages",
        ),
        Comparison::new(
            "NMSE at 60 min, RLS recalibration",
            fmt(end("RLS"), 4),
            "not in the paper",
            "",
        ),
        Comparison::new("NMSE at 60 min, FORCE", fmt(end("FORCE"), 4), "not in the paper", ""),
        Comparison::new(
            "NMSE at 60 min, ridge without ageing (control)",
            fmt(end("ridge, no ageing"), 4),
            "not in the paper",
            "",
        ),
    ];
    let results: Value = json!({
        "runs": runs,
        "settings": {
            "tau_s": TAU_S,
            "load_n": LOAD_N,
            "closed_steps": CLOSED_STEPS,
            "window_steps": WINDOW_STEPS,
            "ageing": AGEING,
            "recalibrate_every_steps": RECALIBRATE_EVERY_STEPS,
            "recalibrate_steps": RECALIBRATE_STEPS,
            "rls_forgetting_factor": RLS_FORGETTING,
            "force_forgetting_factor": FORCE_FORGETTING,
            "prior_steps": PRIOR_STEPS,
            "signal": Signal::paper_sine(),
        },
    });
    Ok(Outcome {
        results,
        summary,
        notes,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_period_and_the_shape_error_of_a_shifted_sine() {
        let sine = |shift: usize| -> Vec<f64> {
            (0..600)
                .map(|i| (2.0 * std::f64::consts::PI * (i + shift) as f64 / 12.0).sin())
                .collect()
        };
        // Crossings are whole steps: the estimate is within a step over the crossings counted.
        let p = period_s(&sine(0), 0.1).unwrap();
        assert!((p - 1.2).abs() < 0.1 / 40.0, "{p}");
        let (a, b) = (sine(0), sine(3));
        assert!(nmse(&a, &b) > 0.5);
        assert!(nmse_shape(&a, &b, 12) < 1e-20);
        assert!(period_s(&[1.0; 10], 0.1).is_none());
    }

    #[test]
    fn the_rls_hour_alternates_closed_stretches_and_resumed_recalibrations() {
        let signal = vec![0.3; 50_000];
        let phases = hour(Learning::Rls, &signal, 6000);
        let total: u64 = phases.iter().map(|p| p.steps).sum();
        assert_eq!(total, CLOSED_STEPS);
        let opens: Vec<&PhaseSpec> = phases.iter().filter(|p| p.kind == PhaseKind::Open).collect();
        assert_eq!(opens.len(), 5);
        assert!(!opens[0].online.as_ref().unwrap().resume);
        assert!(opens[1..].iter().all(|p| p.online.as_ref().unwrap().resume));
        for p in &phases {
            p.check(&[pamrc_core::session::RigLimits {
                load_n: [0.0, 400.0],
                pressure_mpa: [0.0, 0.6],
            }])
            .unwrap();
        }
    }
}
