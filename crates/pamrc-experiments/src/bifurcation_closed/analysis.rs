//! Reading a closed-loop sweep window by window and by the rules, and the results,
//! `summary.md` rows and figure of a protocol (shared by the in-process run and runs through a
//! server).

use serde::Serialize;
use serde_json::json;

use super::{target_attractors, ClosedOptions, Protocol, DISCARD, MAP_LAST, WINDOW};
use crate::lambda_rule::LambdaChoice;
use crate::output::{fmt, Comparison};
use crate::plot::{self, Panel, Series};
use crate::protocol::SensorSet;
use crate::{ExperimentError, Outcome, Staging};
use pamrc_core::reservoir::lyapunov::{self, Lyapunov, ReturnMap, RosensteinParams};
use pamrc_core::reservoir::metrics::{delay_coordinates, local_extrema, welch};
use pamrc_core::reservoir::regime::{self, Attractor, Regime};
use pamrc_core::reservoir::switch::{self, SwitchDetail, SwitchReading, SwitchRule};

/// What the readout was trained with, for `results.json`.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct TrainingRecord {
    /// The absolute λ of Eq. 5 used.
    pub lambda: f64,
    /// λ' per row, when λ was set per row.
    pub lambda_per_row: Option<f64>,
    /// Rows trained on.
    pub n_train: u64,
    /// The sensors of the state.
    pub sensors: SensorSet,
    /// How λ was set: `rule`, `per_row` or `absolute`.
    pub lambda_setting: &'static str,
    /// The rule's choice, when the rule set it.
    pub lambda_choice: Option<LambdaChoice>,
}

/// Results, summary and figure from the closed-loop commands `u` of the up-sweep alone,
/// trained with the absolute λ `lambda` on all four sensors (`pamrc demo`'s run through a
/// server).
pub fn analyse(st: &Staging, p: Protocol, u: &[f64], lambda: f64, n_train: u64) -> Result<Outcome, ExperimentError> {
    let training = TrainingRecord {
        lambda,
        lambda_per_row: None,
        n_train,
        sensors: SensorSet::All,
        lambda_setting: "absolute",
        lambda_choice: None,
    };
    analyse_with(st, p, u, None, &training, &ClosedOptions::legacy())
}

/// One sweep read window by window and by the rules.
#[derive(Debug, Clone, Serialize)]
pub struct SweepReading {
    /// Loads in the order run, N.
    pub loads_n: Vec<f64>,
    /// Each window's attractor.
    pub attractors: Vec<Attractor>,
    /// Each window's regime.
    pub regime: Vec<Regime>,
    /// Branches: local extrema (sines) or the last [`MAP_LAST`] values (maps).
    pub branches: Vec<Vec<f64>>,
    /// Dominant spectral period of each window (sines), s.
    pub dominant_period_s: Vec<Option<f64>>,
    /// λ₁ per step of each window (maps; Rosenstein, [`RosensteinParams::MAP`]).
    pub lyapunov_per_step: Vec<Option<f64>>,
    /// The generic switch ([`regime::first_change`]) in ascending load order.
    pub first_change: SwitchReading,
    /// The protocol's own rule in ascending load order.
    pub paper_switch: SwitchReading,
}

/// Reads the windows of `u` at `loads` (in the order run). The rules read the windows in
/// ascending load order (a down-sweep backwards), so up and down give comparable loads.
pub fn read(p: Protocol, loads: &[f64], u: &[f64], trained_amplitude: f64) -> SweepReading {
    let tau = p.tau_s();
    let mut attractors = Vec::with_capacity(loads.len());
    let mut branches = Vec::with_capacity(loads.len());
    let mut periods = Vec::with_capacity(loads.len());
    let mut lyap = Vec::with_capacity(loads.len());
    for w in 0..loads.len() {
        let kept = &u[w * WINDOW + DISCARD..(w + 1) * WINDOW];
        attractors.push(regime::classify(kept, tau));
        if p.is_map() {
            branches.push(kept[kept.len() - MAP_LAST..].to_vec());
            periods.push(None);
            lyap.push(
                lyapunov::rosenstein(kept, &RosensteinParams::MAP)
                    .ok()
                    .map(|l| l.per_step),
            );
        } else {
            let (mx, mn) = local_extrema(kept);
            branches.push(mx.into_iter().chain(mn).collect::<Vec<f64>>());
            periods.push(welch(kept, tau).dominant_period_s());
            lyap.push(None);
        }
    }
    let ascending = loads.len() < 2 || loads[1] >= loads[0];
    let (l_asc, a_asc): (Vec<f64>, Vec<Attractor>) = if ascending {
        (loads.to_vec(), attractors.clone())
    } else {
        (
            loads.iter().rev().copied().collect(),
            attractors.iter().rev().cloned().collect(),
        )
    };
    SweepReading {
        loads_n: loads.to_vec(),
        regime: attractors.iter().map(|a| a.regime).collect(),
        first_change: switch::read(SwitchRule::FirstChange, &l_asc, &a_asc, None),
        paper_switch: switch::read(p.rule(), &l_asc, &a_asc, Some(trained_amplitude)),
        attractors,
        branches,
        dominant_period_s: periods,
        lyapunov_per_step: lyap,
    }
}

/// The chaos of a window: λ₁ and the return map (experiment D's switch window).
#[derive(Debug, Clone, Serialize)]
pub struct ChaosEvidence {
    /// The window's load, N.
    pub load_n: f64,
    /// Rosenstein's λ₁ of the window.
    pub lyapunov: Option<Lyapunov>,
    /// λ₁ per second.
    pub lyapunov_per_s: Option<f64>,
    /// λ₁ > 0.
    pub positive: bool,
    /// Its return map.
    pub return_map: Option<ReturnMap>,
}

fn chaos_evidence(p: Protocol, u: &[f64], w: usize, load_n: f64) -> ChaosEvidence {
    let kept = &u[w * WINDOW + DISCARD..(w + 1) * WINDOW];
    let l = lyapunov::rosenstein(kept, &RosensteinParams::MAP).ok();
    ChaosEvidence {
        load_n,
        lyapunov_per_s: l.as_ref().map(|l| l.per_second(p.tau_s())),
        positive: l.as_ref().is_some_and(|l| l.per_step > 0.0),
        lyapunov: l,
        return_map: lyapunov::return_map(kept),
    }
}

/// Results, summary and figure of the closed-loop commands `up` (and `down`) of protocol
/// `p`; shared by the in-process run and runs through a server.
pub fn analyse_with(
    st: &Staging,
    p: Protocol,
    up: &[f64],
    down: Option<&[f64]>,
    training: &TrainingRecord,
    opts: &ClosedOptions,
) -> Result<Outcome, ExperimentError> {
    let settings = opts.settings();
    let tau = p.tau_s();
    let blocks = p.blocks();
    let sweep = opts.sweep_n.clone();
    let need = sweep.len() * WINDOW;
    if up.len() < need || down.is_some_and(|d| d.len() < need) {
        return Err(ExperimentError::Invalid(format!(
            "the sweep needs {need} closed-loop steps per direction, got {} up and {} down",
            up.len(),
            down.map_or(0, <[f64]>::len)
        )));
    }
    // The seed does not change a target's attractor beyond noise-free generation: the
    // signals are deterministic (sine, logistic from y0).
    let targets = target_attractors(p, 0)?;
    let trained_amplitude = targets.iter().map(|t| t.1.amplitude_mpa).sum::<f64>() / targets.len() as f64;
    let upr = read(p, &sweep, up, trained_amplitude);
    let down_loads: Vec<f64> = sweep.iter().rev().copied().collect();
    let downr = down.map(|d| read(p, &down_loads, d, trained_amplitude));
    let trained_regime = upr.regime[0];
    let change = regime::first_change(&upr.attractors);
    let switch = change.map(|(i, _)| sweep[i]);
    let switch_reason = upr.first_change.reason.clone();
    let label_switch = upr.regime.iter().position(|r| *r != trained_regime).map(|i| sweep[i]);

    let chaos = match (&upr.paper_switch.detail, upr.paper_switch.index) {
        (SwitchDetail::ChaosAfterPeriodFour(_), Some(i)) => Some(chaos_evidence(p, up, i, sweep[i])),
        _ => None,
    };
    figures(st, p, &upr, downr.as_ref(), up, tau, chaos.as_ref())?;

    let mut summary = vec![
        Comparison::new(
            "attractor at the trained load (100 N)",
            upr.attractors[0].describe(),
            "as trained",
            &targets
                .iter()
                .map(|(f, a)| format!("target at {f:.0} N: {}", a.describe()))
                .collect::<Vec<_>>()
                .join("; "),
        ),
        Comparison::new(
            &format!("switch by the paper's reading `{}` (N), up-sweep", p.rule()),
            fmt(upr.paper_switch.load_n, 0),
            p.paper_switch(),
            &if p == Protocol::BothSides {
                upr.paper_switch.reason.clone()
            } else {
                format!("fidelity target ±15 N; {}", upr.paper_switch.reason)
            },
        ),
    ];
    if let Some(d) = &downr {
        summary.push(Comparison::new(
            &format!("switch by `{}` on the down-sweep 250 → 100 N (N)", p.rule()),
            fmt(d.paper_switch.load_n, 0),
            "— (not in the paper)",
            &format!("read in ascending load; {}", d.paper_switch.reason),
        ));
    }
    summary.push(Comparison::new(
        "first load whose attractor differs from the trained load's (N)",
        fmt(switch, 0),
        p.paper_switch(),
        &format!("generic rule `first_change`; {switch_reason}"),
    ));
    summary.push(Comparison::new(
        "first load with another regime label (N)",
        fmt(label_switch, 0),
        p.paper_switch(),
        "label only (static / periodic:K / chaotic)",
    ));
    summary.push(Comparison::new(
        "readout: sensors, λ' per row (λ)",
        format!(
            "{}, {} ({:e})",
            training.sensors.name(),
            training.lambda_per_row.map_or("—".into(), |l| format!("{l:e}")),
            training.lambda
        ),
        "not stated",
        &match &training.lambda_choice {
            Some(c) => format!(
                "λ rule{}: {} of {} candidates hold the trained attractor{}",
                if c.held {
                    ""
                } else {
                    " (none held: best validation NMSE)"
                },
                c.candidates.iter().filter(|c| c.held).count(),
                c.candidates.len(),
                if c.held { "" } else { "; see results.json" }
            ),
            None => format!("set by hand ({})", training.lambda_setting),
        },
    ));
    let mut extra = json!(null);
    match &upr.paper_switch.detail {
        SwitchDetail::AbruptChange(a) => {
            if let Some(d) = &a.drift {
                summary.push(Comparison::new(
                    "drift before the switch: period / amplitude change",
                    format!(
                        "{:.0}–{:.0} N: period {}%, amplitude {}% (largest step {}% / {}%)",
                        d.from_n,
                        d.to_n,
                        fmt(d.period_change.map(|x| 100.0 * x), 1),
                        fmt(Some(100.0 * d.amplitude_change), 1),
                        fmt(d.max_step_period_change.map(|x| 100.0 * x), 1),
                        fmt(Some(100.0 * d.max_step_amplitude_change), 1)
                    ),
                    "amplitude and frequency change continuously to 200 N",
                    "",
                ));
            }
            summary.push(Comparison::new(
                "state after the switch",
                a.after_state.map_or("—".into(), |s| s.name().to_string()),
                "nearly static",
                &a.after.as_ref().map_or(String::new(), Attractor::describe),
            ));
            extra = json!({ "after_state": a.after_state.map(|s| s.name()), "drift": a.drift });
        }
        SwitchDetail::FrequencyInterpolation(b) => {
            let last_sustained = b.sustained.last().copied().unwrap_or(false);
            let last_amp = upr.attractors.last().map_or(0.0, |a| a.amplitude_mpa);
            let at = |f: f64| {
                sweep
                    .iter()
                    .position(|&x| (x - f).abs() < 1e-9)
                    .and_then(|i| upr.attractors[i].period_s)
            };
            summary.push(Comparison::new(
                "period at 100 / 175 / 250 N (s)",
                format!("{} / {} / {}", fmt(at(100.0), 2), fmt(at(175.0), 2), fmt(at(250.0), 2)),
                "1.2 / ≈1.6 (linear frequency) / 2.4",
                "",
            ));
            summary.push(Comparison::new(
                "R² of a linear fit of frequency vs load (sustained windows)",
                fmt(b.fit.map(|f| f.r2), 3),
                "≈ 1 (linear interpolation)",
                "target ≥ 0.9",
            ));
            summary.push(Comparison::new(
                "frequency monotone in the load",
                format!(
                    "{} ({} steps against the trend > {:.0} %; Spearman ρ {})",
                    if b.monotonic { "yes" } else { "no" },
                    b.reversals,
                    100.0 * switch::MONOTONE_SLACK,
                    fmt(b.spearman, 2)
                ),
                "yes (0.83 → 0.42 Hz)",
                "target",
            ));
            summary.push(Comparison::new(
                "windows without a sustained cycle (amplitude < half the trained)",
                format!(
                    "{} of {}{}",
                    b.unsustained_loads_n.len(),
                    b.sustained.len(),
                    if b.unsustained_loads_n.is_empty() {
                        String::new()
                    } else {
                        format!(
                            ": {} N",
                            b.unsustained_loads_n
                                .iter()
                                .map(|f| format!("{f:.0}"))
                                .collect::<Vec<_>>()
                                .join(", ")
                        )
                    }
                ),
                "none shown",
                "",
            ));
            summary.push(Comparison::new(
                "250 N cycle sustained in closed loop",
                format!(
                    "{} (±{:.3} MPa, {:.0} % of the trained ±{:.3})",
                    if last_sustained { "yes" } else { "no" },
                    last_amp,
                    100.0 * last_amp / trained_amplitude,
                    trained_amplitude
                ),
                "yes",
                "target: amplitude ≥ 50 % of trained",
            ));
            let pts: Vec<(f64, f64)> = sweep
                .iter()
                .zip(&upr.dominant_period_s)
                .filter_map(|(&f, p)| p.map(|p| (f, p)))
                .collect();
            extra = json!({
                "frequency_r2": b.fit.map(|f| f.r2),
                "frequency_slope_hz_per_n": b.fit.map(|f| f.slope),
                "monotonic": b.monotonic,
                "reversals": b.reversals,
                "spearman_rho": b.spearman,
                "frequency_hz": b.frequency_hz,
                "sustained": b.sustained,
                "unsustained_loads_n": b.unsustained_loads_n,
                "sustained_at_last_load": last_sustained,
                "last_amplitude_mpa": last_amp,
                "trained_amplitude_mpa": trained_amplitude,
                "period_vs_load_linear_r2": switch::line_fit(&pts).map(|f| f.r2),
            });
        }
        SwitchDetail::FirstPeriodTwo(c) => {
            summary.push(Comparison::new(
                "period 2: first window, clamp, intermittent",
                format!(
                    "{} N{}; {} run(s) of period-2 windows{}",
                    fmt(c.load_n, 0),
                    match c.first_rides_clamp {
                        Some(true) => " (rides the clamp: 0 ↔ 0.5 MPa)",
                        Some(false) => " (free)",
                        None => "",
                    },
                    c.runs,
                    if c.intermittent { ", intermittent" } else { "" }
                ),
                "170 N, intermittent",
                &format!(
                    "period-2 loads: {}",
                    c.loads_n
                        .iter()
                        .map(|f| format!("{f:.0}"))
                        .collect::<Vec<_>>()
                        .join(", ")
                ),
            ));
            extra = json!({ "intermittent": c.intermittent, "period_two_loads_n": c.loads_n, "first_rides_clamp": c.first_rides_clamp });
        }
        SwitchDetail::ChaosAfterPeriodFour(d) => {
            if let Some(ch) = &chaos {
                let rm = ch.return_map.as_ref();
                summary.push(Comparison::new(
                    "largest Lyapunov exponent at the switch (Rosenstein)",
                    format!(
                        "{} per step ({} s⁻¹)",
                        fmt(ch.lyapunov.as_ref().map(|l| l.per_step), 3),
                        fmt(ch.lyapunov_per_s, 2)
                    ),
                    "chaos (> 0)",
                    "target: positive",
                ));
                summary.push(Comparison::new(
                    "return map at the switch: cubic-like, R² parabola / cubic",
                    format!(
                        "{} ({} / {}; {} turning points)",
                        if rm.is_some_and(|r| r.cubic_like) { "yes" } else { "no" },
                        fmt(rm.map(|r| r.quadratic_r2), 3),
                        fmt(rm.map(|r| r.cubic_r2), 3),
                        rm.map_or(0, |r| r.turning_points_mpa.len())
                    ),
                    "similar to a cubic function",
                    "",
                ));
                summary.push(Comparison::new(
                    "points near the unstable fixed point (±5 % of the range)",
                    format!(
                        "{} at u* = {} MPa (slope {}; uniform would be {:.2}){}",
                        fmt(rm.and_then(|r| r.near_fixed_point_share), 3),
                        fmt(rm.and_then(|r| r.unstable_fixed_point_mpa), 3),
                        fmt(rm.and_then(|r| r.fixed_point_slope), 2),
                        rm.map_or(0.1, |r| r.uniform_share),
                        if rm.and_then(|r| r.hole) == Some(true) {
                            ": a hole"
                        } else {
                            ""
                        }
                    ),
                    "a hole at the fixed point",
                    "",
                ));
            } else {
                summary.push(Comparison::new(
                    "chaos after period 4",
                    "none",
                    "at 200 N",
                    &format!(
                        "regimes after period 4: {}",
                        d.regimes_before
                            .iter()
                            .map(|r| r.to_string())
                            .collect::<Vec<_>>()
                            .join(", ")
                    ),
                ));
            }
            extra = json!({ "chaos": chaos });
        }
        SwitchDetail::FirstChange(_) => {}
    }
    if p == Protocol::BothSides {
        // Fig. S6: both trained attractors from the same weights, at their loads.
        let at = |f: f64| sweep.iter().position(|x| (x - f).abs() < 1e-9);
        let (i100, i250) = (at(100.0), at(250.0));
        let lyap = |i: Option<usize>| i.and_then(|i| upr.lyapunov_per_step[i]);
        let describe = |i: Option<usize>| i.map_or("—".into(), |i| upr.attractors[i].describe());
        let chaotic_100 = i100.is_some_and(|i| upr.regime[i] == Regime::Chaotic) && lyap(i100).is_some_and(|l| l > 0.0);
        let periodic_250 = i250.is_some_and(|i| matches!(upr.regime[i], Regime::Periodic(_)));
        summary.push(Comparison::new(
            "closed loop at 100 N (trained: chaos, a = 3.7)",
            format!("{} (λ₁ {} per step)", describe(i100), fmt(lyap(i100), 3)),
            "chaos",
            "",
        ));
        summary.push(Comparison::new(
            "closed loop at 250 N (trained: period 4, a = 3.5), same weights",
            format!("{} (λ₁ {} per step)", describe(i250), fmt(lyap(i250), 3)),
            "periodic",
            "",
        ));
        extra = json!({
            "chaotic_at_100": chaotic_100,
            "periodic_at_250": periodic_250,
            "both": chaotic_100 && periodic_250,
        });
    }
    let hysteresis = downr
        .as_ref()
        .and_then(|d| upr.paper_switch.load_n.zip(d.paper_switch.load_n))
        .map(|(u, d)| u - d);
    let results = json!({
        "loads_n": sweep,
        "branches": upr.branches,
        "regime": upr.regime,
        "attractors": upr.attractors,
        "dominant_period_s": if p.is_map() { json!(null) } else { json!(upr.dominant_period_s) },
        "lyapunov_per_step": if p.is_map() { json!(upr.lyapunov_per_step) } else { json!(null) },
        "switch_load_n": switch,
        "switch_change": change.map(|(_, c)| c),
        "switch_reason": switch_reason,
        "label_switch_load_n": label_switch,
        "trained_regime": trained_regime,
        "rule": p.rule().name(),
        "rule_sentence": p.rule().paper_sentence(),
        "paper_switch": upr.paper_switch,
        "paper_switch_load_n": upr.paper_switch.load_n,
        "down_sweep": downr.as_ref().map(|d| json!({
            "loads_n": d.loads_n,
            "regime": d.regime,
            "attractors": d.attractors,
            "branches": d.branches,
            "dominant_period_s": if p.is_map() { json!(null) } else { json!(d.dominant_period_s) },
            "lyapunov_per_step": if p.is_map() { json!(d.lyapunov_per_step) } else { json!(null) },
            "switch_load_n": d.first_change.load_n,
            "paper_switch": d.paper_switch,
            "paper_switch_load_n": d.paper_switch.load_n,
        })),
        "hysteresis_n": hysteresis,
        "interpolation": if p == Protocol::B { extra.clone() } else { json!(null) },
        "readings": extra,
        "targets": targets.iter().map(|(f, a)| json!({ "load_n": f, "attractor": a })).collect::<Vec<_>>(),
        "training": training,
        "settings": {
            "blocks": blocks.iter().map(|(s, f)| json!({ "signal": s, "load_n": f })).collect::<Vec<_>>(),
            "tau_s": tau,
            "sensors": settings.sensors,
            "sensor_set": opts.sensors.name(),
            "wash": settings.wash, "train": settings.train, "forced": settings.forced,
            "window_steps": WINDOW, "discard_steps": DISCARD,
            "clamp_mpa": settings.clamp_mpa,
            "down_sweep": down.is_some(),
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
    p: Protocol,
    up: &SweepReading,
    down: Option<&SweepReading>,
    u: &[f64],
    tau: f64,
    chaos: Option<&ChaosEvidence>,
) -> Result<(), ExperimentError> {
    let pts = |r: &SweepReading| -> Vec<(f64, f64)> {
        r.loads_n
            .iter()
            .zip(&r.branches)
            .flat_map(|(&f, b)| b.iter().map(move |&v| (f, v)))
            .collect()
    };
    let what = if p.is_map() {
        "u_n, last 500 steps of each window"
    } else {
        "local extrema of u_n"
    };
    let mut diagram = Panel::new(
        &format!("{}: closed-loop bifurcation diagram ({what})", p.name()),
        "load F0 (N)",
        "u (MPa)",
    )
    .with(Series::points("up-sweep", pts(up), 0, 1));
    if let Some(d) = down {
        // Shifted by 1 N so both sweeps show.
        let shifted = pts(d).into_iter().map(|(f, v)| (f + 1.0, v)).collect();
        diagram = diagram.with(Series::points("down-sweep (+1 N)", shifted, 1, 1));
    }
    let mut panels = vec![diagram];
    if p.is_map() {
        let mut lyap = Panel::new("largest Lyapunov exponent (Rosenstein)", "load F0 (N)", "λ1 per step");
        for (r, c, label) in [(Some(up), 0, "up"), (down, 1, "down")] {
            if let Some(r) = r {
                lyap = lyap.with(Series::line(
                    label,
                    r.loads_n
                        .iter()
                        .zip(&r.lyapunov_per_step)
                        .filter_map(|(&f, l)| l.map(|l| (f, l)))
                        .collect(),
                    c,
                ));
            }
        }
        lyap = lyap.with(Series::line("0", vec![(100.0, 0.0), (250.0, 0.0)], 6));
        panels.push(lyap);
        let mut maps: Vec<(String, f64)> = [100.0, 175.0, 250.0]
            .iter()
            .map(|f| (format!("return map at {f:.0} N"), *f))
            .collect();
        if let Some(c) = chaos {
            maps.push((format!("return map at the switch, {:.0} N", c.load_n), c.load_n));
        }
        for (c, (title, f)) in maps.iter().enumerate() {
            if let Some(i) = up.loads_n.iter().position(|x| (x - f).abs() < 1e-9) {
                let kept = &u[i * WINDOW + DISCARD..(i + 1) * WINDOW];
                panels.push(
                    Panel::new(title, "u_n (MPa)", "u_n+1 (MPa)")
                        .with(Series::points("", delay_coordinates(kept, 1), c, 2))
                        .with(Series::line("u_n+1 = u_n", vec![(0.0, 0.0), (0.5, 0.5)], 6)),
                );
            }
        }
    } else {
        let mut period = Panel::new("period of the closed loop (classifier)", "load F0 (N)", "period (s)");
        for (r, c, label) in [(Some(up), 0, "up"), (down, 1, "down")] {
            if let Some(r) = r {
                period = period.with(Series::line(
                    label,
                    r.loads_n
                        .iter()
                        .zip(&r.attractors)
                        .filter_map(|(&f, a)| a.period_s.map(|p| (f, p)))
                        .collect(),
                    c,
                ));
            }
        }
        panels.push(period);
        let mut amp = Panel::new("amplitude of the closed loop", "load F0 (N)", "amplitude (MPa)");
        for (r, c, label) in [(Some(up), 0, "up"), (down, 1, "down")] {
            if let Some(r) = r {
                amp = amp.with(Series::line(
                    label,
                    r.loads_n
                        .iter()
                        .zip(&r.attractors)
                        .map(|(&f, a)| (f, a.amplitude_mpa))
                        .collect(),
                    c,
                ));
            }
        }
        panels.push(amp);
        let show = 300;
        panels.push(
            Panel::new("closed-loop command at 100 N (first 300 steps)", "t (s)", "u (MPa)").with(Series::line(
                "",
                u.iter()
                    .take(show)
                    .enumerate()
                    .map(|(i, &v)| (i as f64 * tau, v))
                    .collect(),
                2,
            )),
        );
    }
    plot::render(&st.path("bifurcation.png"), &panels, 2, (700, 420))?;
    Ok(())
}
