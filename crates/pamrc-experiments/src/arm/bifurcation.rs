//! `arm-bifurcation`: the closed loop of `arm-limit-cycle` (trained without extra load)
//! under a sweep of the flexor's extra load: the bifurcation diagram of the joint angle, as
//! the paper's closed-loop sweeps (Fig. 7, spec 4) do for one muscle's command.
//!
//! After training and 1000 forced steps the loop is closed at 0 N; the flexor's extra load
//! then rises by [`LOAD_STEP_N`] every [`WINDOW_STEPS`] steps up to [`LOAD_MAX_N`]. In each
//! window the first half is discarded; the local maxima and minima of the joint angle in the
//! second half are the diagram's points, with the angle's dominant period.

use serde_json::json;

use super::limit_cycle::DRIVE_MPA;
use super::{amplitude, angles, mirrored, new_arm, run_phase, teacher_force};
use crate::output::{fmt, Comparison};
use crate::plot::{self, Panel, Series};
use crate::protocol::ClosedLoopSettings;
use crate::{Context, ExperimentError, Outcome, Staging};
use pamrc_core::pam::arm::ArmMuscle;
use pamrc_core::reservoir::metrics::{local_extrema, welch};
use pamrc_core::reservoir::Signal;
use pamrc_core::rig::Rig;
use pamrc_core::session::{PhaseKind, PhaseSpec};

/// Highest extra load of the sweep, N [A]: 1.5 × the tendons' pretension.
pub const LOAD_MAX_N: f64 = 150.0;
/// Load increment, N (the paper's 5 N).
pub const LOAD_STEP_N: f64 = 5.0;
/// Steps per load [A]: half of spec 4's 2000, so the sweep (31 loads) stays within a minute.
pub const WINDOW_STEPS: usize = 1000;
/// Steps discarded at the start of each window.
pub const DISCARD_STEPS: usize = 500;

/// Runs the experiment.
pub fn run(ctx: &Context<'_>, st: &Staging) -> Result<Outcome, ExperimentError> {
    let settings = ClosedLoopSettings::default();
    let arm_params = super::arm_params(ctx)?;
    let tau = arm_params.muscle.tau_s;
    let delta_s = tau / arm_params.muscle.subsamples as f64;
    let loads: Vec<f64> = (0..)
        .map(|i| i as f64 * LOAD_STEP_N)
        .take_while(|l| *l <= LOAD_MAX_N + 1e-9)
        .collect();
    let [lo, hi] = [arm_params.muscle.load_min_n, arm_params.muscle.load_max_n];
    if loads.iter().any(|l| *l < lo || *l > hi) {
        return Err(ExperimentError::Invalid(format!(
            "the sweep's loads 0..{LOAD_MAX_N} N lie outside the muscles' load limits [{lo}, {hi}] N; widen load_max_n"
        )));
    }
    let total = settings.wash + settings.train + settings.forced + 1;
    let sweep_steps = loads.len() * WINDOW_STEPS;
    ctx.progress.start("arm-bifurcation", (total + sweep_steps) as u64);
    let sine = Signal::paper_sine().generate(total, tau, ctx.seed)?.pressure_mpa;
    let mirror = mirrored(&sine, DRIVE_MPA);
    // Same run name as arm-limit-cycle: the same seed, so the same trained loop.
    let (arm, [mut flexor, mut extensor]) = new_arm(ctx, "arm-limit-cycle")?;
    let mut rigs: [&mut dyn Rig; 2] = [&mut flexor, &mut extensor];
    let mut forced = teacher_force(&mut rigs, vec![sine, mirror], &settings, ctx)?;
    let phase = PhaseSpec::new(PhaseKind::Closed, sweep_steps as u64, "sweep");
    let records = run_phase(&mut forced.engine, &mut rigs, &phase, ctx, |i| {
        let i = i as usize;
        if i % WINDOW_STEPS == 0 {
            let load = loads[i / WINDOW_STEPS];
            arm.with_arm(|a| a.set_extra_load_n(ArmMuscle::Flexor, load));
        }
    })?;
    ctx.progress.finish();

    let mut maxima_pts = Vec::new();
    let mut minima_pts = Vec::new();
    let mut period_pts = Vec::new();
    let mut rows = Vec::new();
    let mut summary = Vec::new();
    for (w, &load) in loads.iter().enumerate() {
        let window = &records[w * WINDOW_STEPS + DISCARD_STEPS..(w + 1) * WINDOW_STEPS];
        let theta = angles(window);
        let (maxima, minima) = local_extrema(&theta);
        let period = welch(&theta, delta_s).dominant_period_s();
        let amp = amplitude(&theta);
        let mean = theta.iter().sum::<f64>() / theta.len() as f64;
        for v in &maxima {
            maxima_pts.push((load, v.to_degrees()));
        }
        for v in &minima {
            minima_pts.push((load, v.to_degrees()));
        }
        if let Some(p) = period {
            period_pts.push((load, p));
        }
        let distinct_max = pamrc_core::reservoir::metrics::distinct_values(&maxima, 1e-3);
        if w % 6 == 0 || w + 1 == loads.len() {
            summary.push(Comparison::new(
                &format!("flexor load {load:.0} N: θ mean / amplitude (deg), period (s), distinct maxima"),
                format!(
                    "{:.2} / {:.2}, {}, {}",
                    mean.to_degrees(),
                    amp.to_degrees(),
                    fmt(period, 3),
                    distinct_max
                ),
                "—",
                "",
            ));
        }
        rows.push(json!({
            "extra_load_n": load,
            "angle_mean_rad": mean,
            "angle_amplitude_rad": amp,
            "dominant_period_s": period,
            "maxima_rad": maxima,
            "minima_rad": minima,
            "distinct_maxima_1e-3_rad": distinct_max,
            "slack_steps": window.iter().filter(|r| r.slack).count(),
        }));
    }
    plot::render(
        &st.path("bifurcation.png"),
        &[
            Panel::new(
                "joint angle: local maxima and minima vs the flexor's extra load",
                "extra load on the flexor (N)",
                "θ (deg)",
            )
            .with(Series::points("maxima", maxima_pts, 1, 2))
            .with(Series::points("minima", minima_pts, 3, 2)),
            Panel::new("dominant period of θ", "extra load on the flexor (N)", "period (s)")
                .with(Series::points("", period_pts, 1, 3)),
        ],
        1,
        (1000, 400),
    )?;
    let results = json!({
        "windows": rows,
        "training": { "train_nmse": forced.report.train_nmse },
        "settings": {
            "tau_s": tau,
            "loads_n": loads,
            "window_steps": WINDOW_STEPS,
            "discard_steps": DISCARD_STEPS,
            "sensors": settings.sensors,
            "wash": settings.wash, "train": settings.train, "forced": settings.forced,
            "clamp_mpa": settings.clamp_mpa,
            "trained_as": "arm-limit-cycle (same seed), without extra load",
            "arm": arm_params,
        },
    });
    Ok(Outcome {
        results,
        summary,
        notes: String::new(),
    })
}
