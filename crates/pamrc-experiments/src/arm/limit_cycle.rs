//! `arm-limit-cycle`: a joint-angle limit cycle embedded into the arm with both muscles in
//! closed loop (K = 2 outputs, each clamped by paper Eq. 6).
//!
//! Teacher forcing (spec 2): the flexor is driven by the paper's sine p*_n = 0.3 + 0.2
//! sin(2πτn/T), T = 1.2 s, the extensor by its mirror 0.6 − p*_n, so the joint swings with
//! period T; output k learns rig k's next command. After 1000 forced steps the loop is
//! closed. The angle's dominant period and amplitude in closed loop are compared with the
//! teacher-forced motion (the target); then a push — an extra load on the flexor for a few
//! steps — and the steps until the angle is back on its attractor.

use serde_json::{json, Value};

use super::{amplitude, angles, mirrored, new_arm, run_phase, teacher_force, Record};
use crate::output::{fmt, Comparison};
use crate::plot::{self, Panel, Series};
use crate::protocol::ClosedLoopSettings;
use crate::{Context, ExperimentError, Outcome, Staging};
use pamrc_core::pam::arm::ArmMuscle;
use pamrc_core::reservoir::metrics::{delay_coordinates, welch, Spectrum};
use pamrc_core::reservoir::Signal;
use pamrc_core::rig::Rig;
use pamrc_core::session::{PhaseKind, PhaseSpec};

/// Extra load on the flexor during the push, N [A]: about half the tendons' pretension.
pub const PUSH_N: f64 = 50.0;
/// Length of the push, steps (0.5 s at τ = 0.1 s) [A].
pub const PUSH_STEPS: u64 = 5;
/// Closed-loop step at which the push starts [A].
pub const PUSH_AT: u64 = 1000;
/// Closed-loop steps before the push analysed as the embedded cycle.
pub const WINDOW: usize = 500;
/// Return tolerance as a fraction of the embedded cycle's angle range (as `embed-sine`).
pub const RETURN_TOLERANCE: f64 = 0.1;
/// Delay of the delay-coordinate return test and figure, steps (spec 4, sine).
pub const DELAY: usize = 3;
/// Drive range of the teacher forcing, MPa [P: the attractor tasks' input range].
pub const DRIVE_MPA: [f64; 2] = [0.1, 0.5];

/// Everything the limit-cycle run measured; `arm-bifurcation` continues from its loop.
pub struct LimitCycleRun {
    /// The teacher-forced prediction block.
    pub forced: Vec<Record>,
    /// The closed loop (push included).
    pub closed: Vec<Record>,
    /// Training NMSE per output.
    pub train_nmse: Vec<f64>,
}

/// The joint angle at the first sub-sample of every step, rad.
fn per_step(records: &[Record]) -> Vec<f64> {
    records.iter().filter_map(|r| r.angle_rad.first().copied()).collect()
}

fn spectrum_summary(s: &Spectrum) -> Value {
    json!({ "dominant_period_s": s.dominant_period_s() })
}

/// Runs the experiment.
pub fn run(ctx: &Context<'_>, st: &Staging) -> Result<Outcome, ExperimentError> {
    let settings = ClosedLoopSettings::default();
    let tau = super::arm_params(ctx)?.muscle.tau_s;
    let subsamples = super::arm_params(ctx)?.muscle.subsamples;
    let delta_s = tau / subsamples as f64;
    let closed_steps = PUSH_AT + settings.closed as u64;
    let total = settings.wash + settings.train + settings.forced + 1;
    ctx.progress.start("arm-limit-cycle", total as u64 + closed_steps);
    let sine = Signal::paper_sine().generate(total, tau, ctx.seed)?.pressure_mpa;
    let mirror = mirrored(&sine, DRIVE_MPA);
    let (arm, [mut flexor, mut extensor]) = new_arm(ctx, "arm-limit-cycle")?;
    let mut rigs: [&mut dyn Rig; 2] = [&mut flexor, &mut extensor];
    let mut forced = teacher_force(&mut rigs, vec![sine, mirror], &settings, ctx)?;
    let closed_phase = PhaseSpec::new(PhaseKind::Closed, closed_steps, "closed");
    let closed = run_phase(&mut forced.engine, &mut rigs, &closed_phase, ctx, |i| {
        if i == PUSH_AT {
            arm.with_arm(|a| a.set_extra_load_n(ArmMuscle::Flexor, PUSH_N));
        } else if i == PUSH_AT + PUSH_STEPS {
            arm.with_arm(|a| a.set_extra_load_n(ArmMuscle::Flexor, 0.0));
        }
    })?;
    ctx.progress.finish();
    let run = LimitCycleRun {
        forced: forced.forced,
        closed,
        train_nmse: forced.report.train_nmse,
    };

    // Target: the teacher-forced motion. Embedded: the closed loop's last WINDOW steps
    // before the push.
    let push = PUSH_AT as usize;
    let target_angle = angles(&run.forced);
    let cycle = &run.closed[push - WINDOW..push];
    let cycle_angle = angles(cycle);
    let target_spec = welch(&target_angle, delta_s);
    let cycle_spec = welch(&cycle_angle, delta_s);
    let target_amp = amplitude(&target_angle);
    let cycle_amp = amplitude(&cycle_angle);
    let u_spec: Vec<Option<f64>> = (0..2)
        .map(|k| {
            let u: Vec<f64> = cycle.iter().map(|r| r.u_mpa[k]).collect();
            welch(&u, tau).dominant_period_s()
        })
        .collect();
    // Return after the push, in delay coordinates of the per-step angle.
    let reference = per_step(cycle);
    let tol = RETURN_TOLERANCE * 2.0 * amplitude(&reference);
    let after_push = per_step(&run.closed[push + PUSH_STEPS as usize..]);
    let back = super::super::embed::steps_to_return(&after_push, &reference, DELAY, tol);
    let after_spec = welch(&angles(&run.closed[run.closed.len() - WINDOW..]), delta_s);
    let slack_steps = run.closed.iter().filter(|r| r.slack).count();

    figures(st, &run, tau, delta_s, &target_spec, &cycle_spec)?;

    let deg = |rad: f64| rad.to_degrees();
    let summary = vec![
        Comparison::new(
            "dominant period of θ: closed loop / target (s)",
            format!(
                "{} / {}",
                fmt(cycle_spec.dominant_period_s(), 3),
                fmt(target_spec.dominant_period_s(), 3)
            ),
            "—",
            "target: the teacher-forced motion (drive period 1.2 s)",
        ),
        Comparison::new(
            "amplitude of θ: closed loop / target (deg)",
            format!("{:.2} / {:.2}", deg(cycle_amp), deg(target_amp)),
            "—",
            "half the peak-to-peak swing",
        ),
        Comparison::new(
            "closed-loop command periods, flexor / extensor (s)",
            format!("{} / {}", fmt(u_spec[0], 3), fmt(u_spec[1], 3)),
            "—",
            "",
        ),
        Comparison::new(
            &format!("steps to return after a {PUSH_N} N push on the flexor for {PUSH_STEPS} steps"),
            back.map_or("never".into(), |b| b.to_string()),
            "—",
            &format!(
                "within {RETURN_TOLERANCE} of the cycle's range in delay coordinates (Δ = {DELAY}) for {} steps",
                super::super::embed::RETURN_HOLD
            ),
        ),
        Comparison::new(
            "dominant period of θ after the push (s)",
            fmt(after_spec.dominant_period_s(), 3),
            "—",
            "the last 500 steps",
        ),
    ];
    let results = json!({
        "target": {
            "angle_amplitude_rad": target_amp,
            "angle": spectrum_summary(&target_spec),
        },
        "closed_loop": {
            "angle_amplitude_rad": cycle_amp,
            "angle": spectrum_summary(&cycle_spec),
            "command_period_s": u_spec,
            "slack_steps": slack_steps,
            "after_push": {
                "steps_to_return": back,
                "tolerance_rad": tol,
                "angle": spectrum_summary(&after_spec),
                "angle_amplitude_rad": amplitude(&angles(&run.closed[run.closed.len() - WINDOW..])),
            },
        },
        "training": { "train_nmse": run.train_nmse },
        "settings": {
            "tau_s": tau,
            "sensors": settings.sensors,
            "wash": settings.wash, "train": settings.train, "forced": settings.forced,
            "closed_steps": closed_steps,
            "clamp_mpa": settings.clamp_mpa,
            "drive": "flexor: paper sine (0.3 ± 0.2 MPa, T = 1.2 s); extensor: 0.6 MPa − flexor",
            "push": { "muscle": "flexor", "extra_load_n": PUSH_N, "steps": PUSH_STEPS, "at_closed_step": PUSH_AT },
            "arm": super::arm_params(ctx)?,
        },
    });
    Ok(Outcome {
        results,
        summary,
        notes: String::new(),
    })
}

fn figures(
    st: &Staging,
    run: &LimitCycleRun,
    tau: f64,
    delta_s: f64,
    target_spec: &Spectrum,
    cycle_spec: &Spectrum,
) -> Result<(), ExperimentError> {
    let series = |records: &[Record], t0: f64| -> Vec<(f64, f64)> {
        angles(records)
            .into_iter()
            .enumerate()
            .map(|(i, a)| (t0 + i as f64 * delta_s, a.to_degrees()))
            .collect()
    };
    let forced_tail = &run.forced[run.forced.len() - 200..];
    let push = PUSH_AT as usize;
    let around = &run.closed[push - 200..(push + 400).min(run.closed.len())];
    plot::render(
        &st.path("timeseries.png"),
        &[
            Panel::new("joint angle: teacher forced (target)", "t (s)", "θ (deg)").with(Series::line(
                "target",
                series(forced_tail, 0.0),
                6,
            )),
            Panel::new(
                &format!("closed loop around the push ({PUSH_N} N on the flexor at t = 20 s)"),
                "t (s)",
                "θ (deg)",
            )
            .with(Series::line("closed loop", series(around, 0.0), 1)),
            Panel::new("closed-loop commands around the push", "t (s)", "u (MPa)")
                .with(Series::line(
                    "flexor",
                    around
                        .iter()
                        .enumerate()
                        .map(|(i, r)| (i as f64 * tau, r.u_mpa[0]))
                        .collect(),
                    1,
                ))
                .with(Series::line(
                    "extensor",
                    around
                        .iter()
                        .enumerate()
                        .map(|(i, r)| (i as f64 * tau, r.u_mpa[1]))
                        .collect(),
                    3,
                )),
        ],
        1,
        (1100, 320),
    )?;
    let deg = |v: Vec<f64>| v.into_iter().map(f64::to_degrees).collect::<Vec<_>>();
    let cycle = &run.closed[push - WINDOW..push];
    plot::render(
        &st.path("attractor.png"),
        &[
            Panel::new(&format!("target (delay {DELAY} steps)"), "θ_n (deg)", "θ_n+Δ (deg)").with(Series::line(
                "",
                delay_coordinates(&deg(per_step(&run.forced)), DELAY),
                6,
            )),
            Panel::new(
                &format!("closed loop before the push (delay {DELAY})"),
                "θ_n (deg)",
                "θ_n+Δ (deg)",
            )
            .with(Series::line("", delay_coordinates(&deg(per_step(cycle)), DELAY), 1)),
        ],
        2,
        (560, 480),
    )?;
    let spec = |s: &Spectrum| -> Vec<(f64, f64)> {
        s.frequency_hz
            .iter()
            .zip(&s.power)
            .skip(1)
            .filter(|(_, p)| **p > 0.0)
            .map(|(f, p)| (*f, *p))
            .collect()
    };
    plot::render(
        &st.path("spectrum.png"),
        &[Panel::new("power spectrum of θ", "f (Hz)", "PSD (rad²/Hz)")
            .with(Series::line("target", spec(target_spec), 6))
            .with(Series::line("closed loop", spec(cycle_spec), 1))
            .log_y()],
        1,
        (900, 420),
    )?;
    Ok(())
}
