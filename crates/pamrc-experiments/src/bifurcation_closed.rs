//! Bifurcation embedding in closed loop (paper Fig. 7, spec 4): train at one or two loads,
//! close the loop at 100 N, then raise the load by 5 N every 2000 steps up to 250 N; in each
//! window discard 1000 steps and classify the rest.
//!
//! - A: sine T = 1.2 s trained at 100 N.
//! - B: sines T = 1.2 s at 100 N and T = 2.4 s at 250 N, one readout on both blocks.
//! - C: logistic map a = 3.7 at 100 N (τ = 0.2 s).
//! - D: logistic map a = 3.55 at 100 N (τ = 0.2 s).

use serde_json::json;

use super::bifurcation_open::loads;
use super::embed::closed_loop;
use super::output::{fmt, Comparison};
use super::plot::{self, Panel, Series};
use super::protocol::{self, ClosedLoopSettings, ForcedBlock};
use super::{Context, ExperimentError, Outcome, Staging};
use pamrc_core::reservoir::metrics::{delay_coordinates, local_extrema, welch};
use pamrc_core::reservoir::regime::{self, Attractor, Regime};
use pamrc_core::reservoir::{Drive, RidgeData, Signal};

/// Steps per load window [P].
pub const WINDOW: usize = 2000;
/// Steps discarded at the start of each window [A].
pub const DISCARD: usize = 1000;
/// Steps of a window shown in the map bifurcation diagram [P].
pub const MAP_LAST: usize = 500;

/// Which protocol of Fig. 7.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Protocol {
    /// Sine at 100 N.
    A,
    /// Sines at 100 N and 250 N.
    B,
    /// Logistic a = 3.7.
    C,
    /// Logistic a = 3.55.
    D,
}

impl Protocol {
    /// Experiment name.
    pub fn name(self) -> &'static str {
        match self {
            Protocol::A => "bifurcation-closed-a",
            Protocol::B => "bifurcation-closed-b",
            Protocol::C => "bifurcation-closed-c",
            Protocol::D => "bifurcation-closed-d",
        }
    }

    /// Logistic (map) task.
    pub fn is_map(self) -> bool {
        matches!(self, Protocol::C | Protocol::D)
    }

    /// τ, s.
    pub fn tau_s(self) -> f64 {
        if self.is_map() {
            0.2
        } else {
            0.1
        }
    }

    /// Training blocks in order (signal, load); the last one is at the closing load and is
    /// continued by the forced steps.
    pub fn blocks(self) -> Vec<(Signal, f64)> {
        let sine = |period_s| Signal::Sine {
            amplitude_mpa: 0.2,
            offset_mpa: 0.3,
            period_s,
        };
        let logistic = |a| Signal::Logistic {
            a,
            y0: 0.3,
            low_mpa: 0.1,
            high_mpa: 0.5,
        };
        match self {
            Protocol::A => vec![(sine(1.2), 100.0)],
            Protocol::B => vec![(sine(2.4), 250.0), (sine(1.2), 100.0)],
            Protocol::C => vec![(logistic(3.7), 100.0)],
            Protocol::D => vec![(logistic(3.55), 100.0)],
        }
    }

    /// The paper's switching load, N.
    fn paper_switch(self) -> &'static str {
        match self {
            Protocol::A => "200 (limit cycle collapses)",
            Protocol::B => "none (frequency interpolates)",
            Protocol::C => "170 (chaos → period 2)",
            Protocol::D => "200 (period 4 → chaos)",
        }
    }
}

/// Runs protocol `p`.
pub fn run(ctx: &Context<'_>, st: &Staging, p: Protocol) -> Result<Outcome, ExperimentError> {
    let settings = ClosedLoopSettings::default();
    let tau = p.tau_s();
    let blocks = p.blocks();
    let sweep = loads(100.0, 250.0, 5.0);
    let total = blocks.len() * (settings.wash + settings.train) + settings.forced + sweep.len() * WINDOW;
    ctx.progress.start(p.name(), total as u64);

    let mut rig = ctx.rig(p.name(), tau, blocks[0].1)?;
    let mut lp = settings.new_loop(rig.as_ref())?;
    let mut data = RidgeData::new(lp.multiplexer().dim(), 1);
    let mut last_series = None;
    for (signal, load) in &blocks {
        let series = signal.generate(settings.wash + settings.train + settings.forced + 1, tau, ctx.seed)?;
        let block = ForcedBlock {
            wash: settings.wash,
            train: settings.train,
            load_n: Some(*load),
        };
        protocol::collect_teacher_forced(
            &mut lp,
            rig.as_mut(),
            &series.pressure_mpa,
            block,
            &mut data,
            ctx.progress,
        )?;
        last_series = Some(series);
    }
    let trained = data.train(&settings.lambda)?;
    lp.set_readout(trained.readout.clone())?;
    let series = last_series.ok_or_else(|| ExperimentError::Invalid("no training block".into()))?;
    let offset = settings.wash + settings.train;
    protocol::drive(
        &mut lp,
        rig.as_mut(),
        settings.forced,
        ctx.progress,
        |i| Drive::Open(series.pressure_mpa[offset + i]),
        |_| None,
        |_, _, _| Ok(()),
    )?;
    let (_, u) = closed_loop(&mut lp, rig.as_mut(), sweep.len() * WINDOW, ctx, |i| {
        (i % WINDOW == 0).then(|| sweep[i / WINDOW])
    })?;
    drop(rig);
    ctx.progress.finish();
    analyse(st, p, &u, trained.readout.lambda, trained.readout.n_train)
}

/// The load sweep of every protocol: 100 → 250 N by 5 N.
pub fn sweep() -> Vec<f64> {
    loads(100.0, 250.0, 5.0)
}

/// Results, summary and figure from the closed-loop commands `u` of the sweep (31 windows
/// of [`WINDOW`] steps); shared by the in-process run and runs through a server.
pub fn analyse(st: &Staging, p: Protocol, u: &[f64], lambda: f64, n_train: u64) -> Result<Outcome, ExperimentError> {
    let settings = ClosedLoopSettings::default();
    let tau = p.tau_s();
    let blocks = p.blocks();
    let sweep = sweep();
    if u.len() < sweep.len() * WINDOW {
        return Err(ExperimentError::Invalid(format!(
            "the sweep needs {} closed-loop steps, got {}",
            sweep.len() * WINDOW,
            u.len()
        )));
    }
    let mut branches = Vec::with_capacity(sweep.len());
    let mut attractors: Vec<Attractor> = Vec::with_capacity(sweep.len());
    let mut periods = Vec::with_capacity(sweep.len());
    for w in 0..sweep.len() {
        let kept = &u[w * WINDOW + DISCARD..(w + 1) * WINDOW];
        attractors.push(regime::classify(kept, tau));
        if p.is_map() {
            let last = &kept[kept.len() - MAP_LAST..];
            branches.push(last.to_vec());
            periods.push(None);
        } else {
            let (mx, mn) = local_extrema(kept);
            branches.push(mx.into_iter().chain(mn).collect::<Vec<f64>>());
            periods.push(welch(kept, tau).dominant_period_s());
        }
    }
    let regimes: Vec<Regime> = attractors.iter().map(|a| a.regime).collect();
    let trained_regime = regimes[0];
    // The switch (issue 17): the first load whose attractor differs from the trained load's
    // in kind, branches, period, amplitude or clamp riding; and, for comparison, the first
    // load whose label alone differs.
    let change = regime::first_change(&attractors);
    let switch = change.map(|(i, _)| sweep[i]);
    let switch_reason =
        change.map(|(i, c)| format!("{c}: {} → {}", attractors[0].describe(), attractors[i].describe()));
    let label_switch = regimes.iter().position(|r| *r != trained_regime).map(|i| sweep[i]);

    figures(st, p, &sweep, &branches, &periods, u, tau)?;

    let mut summary = vec![
        Comparison::new(
            "attractor at the trained load (100 N)",
            attractors[0].describe(),
            "as trained",
            "",
        ),
        Comparison::new(
            "first load whose attractor differs (N)",
            fmt(switch, 0),
            p.paper_switch(),
            &format!(
                "fidelity target ±15 N; {}",
                switch_reason.as_deref().unwrap_or("no change up to 250 N")
            ),
        ),
        Comparison::new(
            "first load with another regime label (N)",
            fmt(label_switch, 0),
            p.paper_switch(),
            "label only (static / periodic:K / chaotic)",
        ),
    ];
    let mut extra = json!(null);
    if p == Protocol::B {
        // Paper: the frequency interpolates linearly between the trained loads.
        let pts: Vec<(f64, f64)> = sweep
            .iter()
            .zip(&periods)
            .filter_map(|(&f, p)| p.map(|p| (f, p)))
            .collect();
        let r2 = linear_r2(&pts);
        let at = |f: f64| {
            sweep
                .iter()
                .position(|&x| (x - f).abs() < 1e-9)
                .and_then(|i| periods[i])
        };
        summary.push(Comparison::new(
            "dominant period at 100 / 175 / 250 N (s)",
            format!("{} / {} / {}", fmt(at(100.0), 2), fmt(at(175.0), 2), fmt(at(250.0), 2)),
            "1.2 / ≈1.8 / 2.4",
            "fidelity target",
        ));
        summary.push(Comparison::new(
            "R² of a linear fit of period vs load",
            fmt(r2, 3),
            "≈ 1 (linear interpolation)",
            "fidelity target",
        ));
        let mono = monotonicity(&pts);
        summary.push(Comparison::new(
            "period rises monotonically over 100–250 N",
            format!(
                "{} ({} drops > {:.0}% between neighbouring loads; Spearman ρ {})",
                if mono.monotonic { "yes" } else { "no" },
                mono.drops,
                100.0 * MONOTONE_SLACK,
                fmt(mono.spearman, 2)
            ),
            "yes (1.2 → 2.4 s)",
            "fidelity target",
        ));
        extra = json!({
            "period_vs_load_linear_r2": r2,
            "monotonic": mono.monotonic,
            "drops": mono.drops,
            "spearman_rho": mono.spearman,
        });
    }
    let results = json!({
        "loads_n": sweep,
        "branches": branches,
        "regime": regimes,
        "attractors": attractors,
        "dominant_period_s": if p.is_map() { json!(null) } else { json!(periods) },
        "switch_load_n": switch,
        "switch_change": change.map(|(_, c)| c),
        "switch_reason": switch_reason,
        "label_switch_load_n": label_switch,
        "trained_regime": trained_regime,
        "interpolation": extra,
        "training": { "lambda": lambda, "n_train": n_train },
        "settings": {
            "blocks": blocks.iter().map(|(s, f)| json!({ "signal": s, "load_n": f })).collect::<Vec<_>>(),
            "tau_s": tau,
            "sensors": settings.sensors,
            "wash": settings.wash, "train": settings.train, "forced": settings.forced,
            "window_steps": WINDOW, "discard_steps": DISCARD,
            "clamp_mpa": settings.clamp_mpa,
        },
    });
    Ok(Outcome {
        results,
        summary,
        notes: String::new(),
    })
}

/// A period may fall by this fraction between neighbouring loads and still count as
/// rising monotonically (the window-to-window scatter of the twin's closed-loop period).
pub const MONOTONE_SLACK: f64 = 0.05;

/// How monotonically the period rises with the load.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Monotonicity {
    /// No drop beyond [`MONOTONE_SLACK`] between neighbouring loads, and the last period
    /// above the first.
    pub monotonic: bool,
    /// Drops beyond the slack.
    pub drops: usize,
    /// Spearman rank correlation of period and load.
    pub spearman: Option<f64>,
}

/// [`Monotonicity`] of (load, period) points in load order.
pub fn monotonicity(pts: &[(f64, f64)]) -> Monotonicity {
    let drops = pts
        .windows(2)
        .filter(|w| w[1].1 < w[0].1 * (1.0 - MONOTONE_SLACK))
        .count();
    let rises = match (pts.first(), pts.last()) {
        (Some(a), Some(b)) => b.1 > a.1,
        _ => false,
    };
    let ranks = |v: Vec<f64>| -> Vec<f64> {
        let mut idx: Vec<usize> = (0..v.len()).collect();
        idx.sort_by(|&a, &b| v[a].total_cmp(&v[b]));
        let mut r = vec![0.0; v.len()];
        for (rank, &i) in idx.iter().enumerate() {
            r[i] = rank as f64;
        }
        r
    };
    let rx = ranks(pts.iter().map(|p| p.0).collect());
    let ry = ranks(pts.iter().map(|p| p.1).collect());
    let pairs: Vec<(f64, f64)> = rx.into_iter().zip(ry).collect();
    let spearman = linear_r2(&pairs).map(|r2| {
        let n = pairs.len() as f64;
        let (mx, my) = (
            pairs.iter().map(|p| p.0).sum::<f64>() / n,
            pairs.iter().map(|p| p.1).sum::<f64>() / n,
        );
        let sign = pairs.iter().map(|p| (p.0 - mx) * (p.1 - my)).sum::<f64>().signum();
        sign * r2.sqrt()
    });
    Monotonicity {
        monotonic: drops == 0 && rises && pts.len() >= 2,
        drops,
        spearman,
    }
}

/// Coefficient of determination of a least-squares line through `pts`.
fn linear_r2(pts: &[(f64, f64)]) -> Option<f64> {
    if pts.len() < 3 {
        return None;
    }
    let n = pts.len() as f64;
    let (mx, my) = (
        pts.iter().map(|p| p.0).sum::<f64>() / n,
        pts.iter().map(|p| p.1).sum::<f64>() / n,
    );
    let sxy: f64 = pts.iter().map(|p| (p.0 - mx) * (p.1 - my)).sum();
    let sxx: f64 = pts.iter().map(|p| (p.0 - mx).powi(2)).sum();
    let syy: f64 = pts.iter().map(|p| (p.1 - my).powi(2)).sum();
    (sxx > 0.0 && syy > 0.0).then(|| sxy * sxy / (sxx * syy))
}

fn figures(
    st: &Staging,
    p: Protocol,
    sweep: &[f64],
    branches: &[Vec<f64>],
    periods: &[Option<f64>],
    u: &[f64],
    tau: f64,
) -> Result<(), ExperimentError> {
    let pts: Vec<(f64, f64)> = sweep
        .iter()
        .zip(branches)
        .flat_map(|(&f, b)| b.iter().map(move |&v| (f, v)))
        .collect();
    let what = if p.is_map() {
        "u_n, last 500 steps of each window"
    } else {
        "local extrema of u_n"
    };
    let mut panels = vec![Panel::new(
        &format!("{}: closed-loop bifurcation diagram ({what})", p.name()),
        "load F0 (N)",
        "u (MPa)",
    )
    .with(Series::points("", pts, 0, 1))];
    if p.is_map() {
        for (c, f) in [100.0, 175.0, 250.0].iter().enumerate() {
            if let Some(i) = sweep.iter().position(|x| (x - f).abs() < 1e-9) {
                panels.push(
                    Panel::new(&format!("return map at {f:.0} N"), "u_n (MPa)", "u_n+1 (MPa)").with(Series::points(
                        "",
                        delay_coordinates(&branches[i], 1),
                        c,
                        2,
                    )),
                );
            }
        }
    } else {
        panels.push(
            Panel::new("dominant period of the closed loop", "load F0 (N)", "period (s)").with(Series::line(
                "",
                sweep
                    .iter()
                    .zip(periods)
                    .filter_map(|(&f, p)| p.map(|p| (f, p)))
                    .collect(),
                1,
            )),
        );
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
    plot::render(&st.path("bifurcation.png"), &panels, 1, (1100, 420))?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn monotonicity_allows_scatter_not_drops() {
        let rising: Vec<(f64, f64)> = (0..31)
            .map(|i| (100.0 + 5.0 * i as f64, 1.2 + 0.04 * i as f64))
            .collect();
        let m = monotonicity(&rising);
        assert!(m.monotonic && m.drops == 0);
        assert!((m.spearman.unwrap() - 1.0).abs() < 1e-12);
        let mut scatter = rising.clone();
        scatter[10].1 -= 0.03; // 2% below its neighbour: within the slack
        assert!(monotonicity(&scatter).monotonic);
        let mut jump = rising.clone();
        jump[20].1 = 1.0;
        let m = monotonicity(&jump);
        assert!(!m.monotonic && m.drops == 1);
        let flat: Vec<(f64, f64)> = (0..31).map(|i| (100.0 + 5.0 * i as f64, 1.2)).collect();
        assert!(!monotonicity(&flat).monotonic, "a flat period does not rise");
    }
}
