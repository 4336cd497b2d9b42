//! Attractor embedding (paper Fig. 6, spec 2 and 4): teacher forcing on a target (limit
//! cycle, logistic map, Rössler), 1000 more teacher-forced steps, then the loop is closed
//! (Eq. 6) for 2000 steps. For the limit cycle also the robustness runs of Fig. 6D-E: the
//! 1000 steps before closing the loop are zeros or uniform noise instead of the target.

use serde_json::{json, Value};

use super::output::{fmt, Comparison};
use super::plot::{self, Panel, Series};
use super::protocol::{self, ClosedLoopSettings};
use super::{Context, ExperimentError, Outcome, Staging};
use pamrc_core::pam::noise;
use pamrc_core::reservoir::metrics::{delay_coordinates, distinct_values, welch, Spectrum};
use pamrc_core::reservoir::{Drive, ReservoirLoop, Signal, SignalSeries, Trained};
use pamrc_core::rig::Rig;
use rand::Rng;

/// Which attractor.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Target {
    /// Limit cycle, Eq. 2 with T = 1.2 s, τ = 0.1 s.
    Sine,
    /// Logistic map a = 3.7, τ = 0.2 s.
    Logistic,
    /// Rössler y₁ sampled every 0.5, τ = 0.1 s.
    Rossler,
}

/// Logistic parameter of the chaotic target [P].
pub const LOGISTIC_A: f64 = 3.7;
/// Closed-loop steps analysed for the return map and the distinct values.
pub const LAST_STEPS: usize = 500;
/// Tolerance of the return to the trained attractor, as a fraction of its output range.
pub const RETURN_TOLERANCE: f64 = 0.1;
/// Steps the output must stay within tolerance to count as returned.
pub const RETURN_HOLD: usize = 24;

impl Target {
    /// Name used in file and run names.
    pub fn name(self) -> &'static str {
        match self {
            Target::Sine => "sine",
            Target::Logistic => "logistic",
            Target::Rossler => "rossler",
        }
    }

    /// τ, s [P].
    pub fn tau_s(self) -> f64 {
        match self {
            Target::Logistic => 0.2,
            Target::Sine | Target::Rossler => 0.1,
        }
    }

    /// The target signal mapped to the pressure range [0.1, 0.5] MPa [P].
    pub fn signal(self) -> Signal {
        match self {
            Target::Sine => Signal::paper_sine(),
            Target::Logistic => Signal::Logistic {
                a: LOGISTIC_A,
                y0: 0.3,
                low_mpa: 0.1,
                high_mpa: 0.5,
            },
            Target::Rossler => Signal::Rossler {
                a: 0.2,
                b: 0.2,
                c: 5.7,
                sample_interval: 0.5,
                low_mpa: 0.1,
                high_mpa: 0.5,
            },
        }
    }

    /// Delay Δ of the attractor plots [A].
    pub fn delay(self) -> usize {
        match self {
            Target::Logistic => 1,
            Target::Sine | Target::Rossler => 3,
        }
    }
}

/// A trained closed-loop run: the forced and closed-loop outputs.
pub struct EmbedRun {
    /// The target series (pressure and raw).
    pub series: SignalSeries,
    /// Training result.
    pub trained: Trained,
    /// ŷ over the teacher-forced prediction block.
    pub forced_y_hat: Vec<f64>,
    /// ŷ_n over the closed loop.
    pub closed_y_hat: Vec<f64>,
    /// u_n over the closed loop, MPa.
    pub closed_u: Vec<f64>,
}

/// Drives `steps` closed-loop steps from `lp`'s current output; returns (ŷ_n, u_n).
pub fn closed_loop(
    lp: &mut ReservoirLoop,
    rig: &mut dyn Rig,
    steps: usize,
    ctx: &Context<'_>,
    mut load: impl FnMut(usize) -> Option<f64>,
) -> Result<(Vec<f64>, Vec<f64>), ExperimentError> {
    let mut y = Vec::with_capacity(steps);
    let mut u = Vec::with_capacity(steps);
    protocol::drive(
        lp,
        rig,
        steps,
        ctx.progress,
        |_| Drive::Closed,
        &mut load,
        |_, rec, _| {
            y.push(rec.y_hat.unwrap_or(f64::NAN));
            u.push(rec.u_mpa);
            Ok(())
        },
    )?;
    Ok((y, u))
}

/// Teacher forcing, training, forced prediction, closed loop (spec 2, steps 1-4).
pub fn train_and_close(
    ctx: &Context<'_>,
    rig: &mut dyn Rig,
    target: Target,
    settings: &ClosedLoopSettings,
    load_n: f64,
) -> Result<(ReservoirLoop, EmbedRun), ExperimentError> {
    let total = settings.wash + settings.train + settings.forced + settings.closed + 1;
    let series = target.signal().generate(total, target.tau_s(), ctx.seed)?;
    let mut lp = settings.new_loop(rig)?;
    let trained =
        protocol::teacher_force_and_train(&mut lp, rig, &series.pressure_mpa, settings, Some(load_n), ctx.progress)?;
    let offset = settings.wash + settings.train;
    let mut forced_y_hat = Vec::with_capacity(settings.forced);
    protocol::drive(
        &mut lp,
        rig,
        settings.forced,
        ctx.progress,
        |i| Drive::Open(series.pressure_mpa[offset + i]),
        |_| None,
        |_, rec, _| {
            forced_y_hat.push(rec.y_hat.unwrap_or(f64::NAN));
            Ok(())
        },
    )?;
    let (closed_y_hat, closed_u) = closed_loop(&mut lp, rig, settings.closed, ctx, |_| None)?;
    Ok((
        lp,
        EmbedRun {
            series,
            trained,
            forced_y_hat,
            closed_y_hat,
            closed_u,
        },
    ))
}

fn spectrum_json(s: &Spectrum) -> Value {
    json!({ "dominant_period_s": s.dominant_period_s(), "frequency_hz": s.frequency_hz, "power": s.power })
}

/// First closed-loop step after which the delay-embedded output stays within `tol` of the
/// reference attractor for [`RETURN_HOLD`] steps.
pub fn steps_to_return(output: &[f64], reference: &[f64], delay: usize, tol: f64) -> Option<usize> {
    let refs = delay_coordinates(reference, delay);
    let pts = delay_coordinates(output, delay);
    let near: Vec<bool> = pts
        .iter()
        .map(|&(a, b)| {
            refs.iter()
                .any(|&(ra, rb)| (a - ra).powi(2) + (b - rb).powi(2) <= tol * tol)
        })
        .collect();
    (0..near.len().saturating_sub(RETURN_HOLD)).find(|&i| near[i..i + RETURN_HOLD].iter().all(|&b| b))
}

/// Return-map error of the logistic embedding: outputs mapped back to y; RMS of
/// y_{n+1} − a y_n (1 − y_n) over the standard deviation of y_{n+1}.
pub fn return_map_nrmse(y: &[f64], a: f64) -> f64 {
    let pairs: Vec<(f64, f64)> = y.windows(2).map(|w| (w[1], a * w[0] * (1.0 - w[0]))).collect();
    let n = pairs.len() as f64;
    let rms = (pairs.iter().map(|(y1, f)| (y1 - f).powi(2)).sum::<f64>() / n).sqrt();
    let mean = pairs.iter().map(|p| p.0).sum::<f64>() / n;
    let sd = (pairs.iter().map(|p| (p.0 - mean).powi(2)).sum::<f64>() / n).sqrt();
    rms / sd
}

/// Runs the experiment for `target`.
pub fn run(ctx: &Context<'_>, st: &Staging, target: Target) -> Result<Outcome, ExperimentError> {
    let settings = ClosedLoopSettings::default();
    let load_n = 100.0;
    let tau = target.tau_s();
    let run_name = format!("embed-{}", target.name());
    let total_steps = settings.wash + settings.train + settings.forced + settings.closed;
    let runs = if target == Target::Sine { 3 } else { 1 };
    ctx.progress.start(&run_name, (total_steps * runs) as u64);
    let mut rig = ctx.rig(&run_name, tau, load_n)?;
    let (_, run) = train_and_close(ctx, rig.as_mut(), target, &settings, load_n)?;
    drop(rig);

    let closed_start = settings.wash + settings.train + settings.forced;
    let target_closed = &run.series.pressure_mpa[closed_start..closed_start + settings.closed];
    // One-step error under teacher forcing: ŷ_n against p*_{n+1}.
    let forced_start = settings.wash + settings.train;
    let forced_nmse = pamrc_core::reservoir::metrics::nmse(
        &run.forced_y_hat,
        &run.series.pressure_mpa[forced_start + 1..forced_start + 1 + settings.forced],
    );
    let target_spec = welch(target_closed, tau);
    let out_spec = welch(&run.closed_y_hat, tau);
    let mut closed = json!({
        "dominant_period_s": out_spec.dominant_period_s(),
        "spectrum": spectrum_json(&out_spec),
    });
    let mut summary = vec![
        Comparison::new(
            "target dominant period (s)",
            fmt(target_spec.dominant_period_s(), 3),
            "—",
            "",
        ),
        Comparison::new(
            "closed-loop dominant period (s)",
            fmt(out_spec.dominant_period_s(), 3),
            "—",
            "",
        ),
    ];

    let last = &run.closed_y_hat[run.closed_y_hat.len().saturating_sub(LAST_STEPS)..];
    if target == Target::Logistic {
        let y: Vec<f64> = last.iter().map(|&p| run.series.raw_from_pressure(p)).collect();
        let nrmse = return_map_nrmse(&y, LOGISTIC_A);
        let distinct = distinct_values(&y, 1e-3);
        closed["return_map_nrmse"] = json!(nrmse);
        closed["distinct_values"] = json!(distinct);
        summary.push(Comparison::new(
            "return-map NRMSE, last 500 steps",
            fmt(Some(nrmse), 3),
            "attractor captured",
            "accept <= 0.15",
        ));
        summary.push(Comparison::new(
            "distinct values (1e-3), last 500 steps",
            distinct.to_string(),
            "aperiodic",
            "accept >= 100",
        ));
    }

    let mut robustness = json!(null);
    let mut robust_traces = Vec::new();
    if target == Target::Sine {
        let reference = &run.closed_y_hat[run.closed_y_hat.len() / 2..];
        let (lo, hi) = reference
            .iter()
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), &v| (a.min(v), b.max(v)));
        let tol = RETURN_TOLERANCE * (hi - lo);
        let mut obj = serde_json::Map::new();
        for variant in ["zero", "random"] {
            let (y_hat, pre) = robustness_run(ctx, &run, &settings, variant, load_n)?;
            let spec = welch(&y_hat, tau);
            let back = steps_to_return(&y_hat, reference, target.delay(), tol);
            summary.push(Comparison::new(
                &format!("robustness ({variant} input): period (s) / steps to return"),
                format!(
                    "{} / {}",
                    fmt(spec.dominant_period_s(), 3),
                    back.map_or("never".into(), |b| b.to_string())
                ),
                "returns quickly",
                "accept: period within 0.06 s of 1.2 s, returns",
            ));
            obj.insert(
                variant.into(),
                json!({ "dominant_period_s": spec.dominant_period_s(), "steps_to_return": back, "tolerance_mpa": tol }),
            );
            robust_traces.push((variant, pre, y_hat));
        }
        robustness = Value::Object(obj);
    }
    ctx.progress.finish();

    figures(st, target, &run, &settings, &target_spec, &out_spec, &robust_traces)?;

    let results = json!({
        "target": {
            "dominant_period_s": target_spec.dominant_period_s(),
            "spectrum": spectrum_json(&target_spec),
        },
        "closed_loop": closed,
        "robustness": robustness,
        "training": {
            "forced_one_step_nmse": forced_nmse,
            "lambda": run.trained.readout.lambda,
            "n_train": run.trained.readout.n_train,
            "readout": run.trained.readout,
        },
        "settings": {
            "signal": target.signal(),
            "tau_s": tau,
            "load_n": load_n,
            "sensors": settings.sensors,
            "wash": settings.wash, "train": settings.train, "forced": settings.forced, "closed": settings.closed,
            "clamp_mpa": settings.clamp_mpa,
        },
    });
    Ok(Outcome {
        results,
        summary,
        notes: String::new(),
    })
}

/// Fig. 6D-E: the trained muscle, re-driven through washout and training (same seed, so the
/// same state), then 1000 steps of zeros or noise instead of the target, then closed loop.
/// Returns (closed-loop ŷ, the 1000 open-loop commands).
fn robustness_run(
    ctx: &Context<'_>,
    run: &EmbedRun,
    settings: &ClosedLoopSettings,
    variant: &str,
    load_n: f64,
) -> Result<(Vec<f64>, Vec<f64>), ExperimentError> {
    let target = Target::Sine;
    let mut rig = ctx.rig(&format!("embed-{}", target.name()), target.tau_s(), load_n)?;
    let mut lp = settings.new_loop(rig.as_ref())?;
    lp.set_readout(run.trained.readout.clone())?;
    let p = &run.series.pressure_mpa;
    let n_train = settings.wash + settings.train;
    protocol::drive(
        &mut lp,
        rig.as_mut(),
        n_train,
        ctx.progress,
        |i| Drive::Open(p[i]),
        |_| None,
        |_, _, _| Ok(()),
    )?;
    let mut rng = noise::stream(ctx.seed, "input/robustness");
    let pre: Vec<f64> = (0..settings.forced)
        .map(|_| {
            if variant == "zero" {
                0.0
            } else {
                rng.random_range(0.0..=0.5)
            }
        })
        .collect();
    protocol::drive(
        &mut lp,
        rig.as_mut(),
        settings.forced,
        ctx.progress,
        |i| Drive::Open(pre[i]),
        |_| None,
        |_, _, _| Ok(()),
    )?;
    let (y, _) = closed_loop(&mut lp, rig.as_mut(), settings.closed, ctx, |_| None)?;
    Ok((y, pre))
}

#[allow(clippy::type_complexity)]
fn figures(
    st: &Staging,
    target: Target,
    run: &EmbedRun,
    settings: &ClosedLoopSettings,
    target_spec: &Spectrum,
    out_spec: &Spectrum,
    robust: &[(&str, Vec<f64>, Vec<f64>)],
) -> Result<(), ExperimentError> {
    let tau = target.tau_s();
    let closed_start = settings.wash + settings.train + settings.forced;
    let p = &run.series.pressure_mpa;
    // Time series across the switch: the last 200 forced steps and the first 400 closed.
    let before = 200.min(run.forced_y_hat.len());
    let after = 400.min(run.closed_y_hat.len());
    let t0 = closed_start - before;
    let tgt: Vec<(f64, f64)> = (t0..closed_start + after).map(|n| (n as f64 * tau, p[n])).collect();
    let mut out: Vec<(f64, f64)> = run.forced_y_hat[run.forced_y_hat.len() - before..]
        .iter()
        .enumerate()
        .map(|(i, &y)| ((t0 + i) as f64 * tau, y))
        .collect();
    out.extend(
        run.closed_y_hat[..after]
            .iter()
            .enumerate()
            .map(|(i, &y)| ((closed_start + i) as f64 * tau, y)),
    );
    // ŷ_n predicts p*_{n+1}; plot it at n + 1 so it overlays the target.
    let out: Vec<(f64, f64)> = out.into_iter().map(|(t, y)| (t + tau, y)).collect();
    let name = target.name();
    plot::render(
        &st.path("timeseries.png"),
        &[Panel::new(
            &format!(
                "{name}: target and output (loop closed at t = {:.0} s)",
                closed_start as f64 * tau
            ),
            "t (s)",
            "pressure (MPa)",
        )
        .with(Series::line("target", tgt, 6))
        .with(Series::line("PRC output", out, 1))],
        1,
        (1100, 380),
    )?;
    let d = target.delay();
    let tgt_closed = &p[closed_start..closed_start + settings.closed];
    let style = |v: Vec<(f64, f64)>, c| {
        if target == Target::Sine {
            Series::line("", v, c)
        } else {
            Series::points("", v, c, 2)
        }
    };
    plot::render(
        &st.path("attractor.png"),
        &[
            Panel::new(
                &format!("target attractor (delay {d})"),
                "u_n (MPa)",
                &format!("u_n+{d} (MPa)"),
            )
            .with(style(delay_coordinates(tgt_closed, d), 6)),
            Panel::new(
                &format!("closed-loop attractor (delay {d})"),
                "y_n (MPa)",
                &format!("y_n+{d} (MPa)"),
            )
            .with(style(delay_coordinates(&run.closed_y_hat, d), 1)),
        ],
        2,
        (550, 500),
    )?;
    let spec_pts = |s: &Spectrum| {
        s.frequency_hz
            .iter()
            .copied()
            .zip(s.power.iter().copied())
            .skip(1)
            .collect::<Vec<_>>()
    };
    plot::render(
        &st.path("spectra.png"),
        &[Panel::new(
            &format!("{name}: power spectra (Welch, 512-point Hann)"),
            "frequency (Hz)",
            "PSD (MPa^2/Hz)",
        )
        .log_y()
        .with(Series::line("target", spec_pts(target_spec), 6))
        .with(Series::line("closed loop", spec_pts(out_spec), 1))],
        1,
        (900, 500),
    )?;
    plot::render(
        &st.path("target_vs_output.png"),
        &[Panel::new(
            "closed loop: output vs the target at the same step",
            "target (MPa)",
            "output (MPa)",
        )
        .with(Series::points(
            "",
            tgt_closed
                .iter()
                .skip(1)
                .copied()
                .zip(run.closed_y_hat.iter().copied())
                .collect(),
            0,
            2,
        ))],
        1,
        (600, 600),
    )?;
    if !robust.is_empty() {
        let mut panels = Vec::new();
        for (variant, pre, y) in robust {
            let n_pre = pre.len();
            let forced: Vec<(f64, f64)> = pre
                .iter()
                .enumerate()
                .skip(n_pre.saturating_sub(100))
                .map(|(i, &u)| (i as f64 * tau, u))
                .collect();
            // The readout's raw output: the next command is this clamped (Eq. 6), so it may
            // leave the pressure range for a step while the loop recovers.
            let closed: Vec<(f64, f64)> = y
                .iter()
                .take(300)
                .enumerate()
                .map(|(i, &v)| ((n_pre + i + 1) as f64 * tau, v))
                .collect();
            panels.push(
                Panel::new(&format!("{variant} input, then closed loop"), "t (s)", "MPa")
                    .with(Series::line("forced input u_n", forced, 0))
                    .with(Series::line("readout output y_n (u_n+1 = y_n clamped)", closed, 1)),
            );
            panels.push(
                Panel::new(&format!("{variant}: closed-loop attractor"), "y_n (MPa)", "y_n+3 (MPa)")
                    .with(Series::line("", delay_coordinates(y, 3), 1)),
            );
        }
        plot::render(&st.path("robustness.png"), &panels, 2, (600, 400))?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn return_map_of_the_true_map_is_zero() {
        let mut y = vec![0.3];
        for _ in 0..600 {
            let v = *y.last().unwrap();
            y.push(LOGISTIC_A * v * (1.0 - v));
        }
        assert!(return_map_nrmse(&y[100..], LOGISTIC_A) < 1e-12);
        assert!(return_map_nrmse(&y[100..], 3.5) > 0.01);
    }

    #[test]
    fn returns_when_on_the_reference() {
        let reference: Vec<f64> = (0..200).map(|n| (n as f64 * 0.5).sin()).collect();
        let mut out = vec![0.0; 30];
        out.extend((0..100).map(|n| (n as f64 * 0.5 + 0.3).sin()));
        let back = steps_to_return(&out, &reference, 3, 0.1).unwrap();
        assert!((25..=31).contains(&back), "{back}");
        assert!(steps_to_return(&vec![5.0; 100], &reference, 3, 0.1).is_none());
    }
}
