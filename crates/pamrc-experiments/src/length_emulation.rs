//! Length-sensor emulation (paper Fig. 5, spec 4): i.i.d. U[0, 0.5] MPa input at τ = 0.1 s and
//! 100 N; the target is the length reading at t_n + 4δ, emulated from the multiplexed
//! pressure and resistance (10 variables), plus the load cell (15 variables). Baselines:
//! the physical model of Eq. 18 and ESNs. Sizes 1000 / 40,000 / 9000 [P].

use rayon::prelude::*;
use serde_json::json;

use super::baselines::{evaluate_esn, fit_stored, EsnEvaluation, Selection, Split};
use super::output::{fmt, Comparison};
use super::plot::{self, Panel, Series};
use super::protocol;
use super::{Context, ExperimentError, Outcome, Staging};
use pamrc_core::reservoir::esn::coupling_grid;
use pamrc_core::reservoir::metrics::nmse;
use pamrc_core::reservoir::physical::{match_training_mean, PhysicalModel};
use pamrc_core::reservoir::{Drive, Multiplexer, ReservoirLoop, Signal, PAPER_CLAMP_MPA};

/// Settings of the experiment.
#[derive(Debug, Clone, PartialEq)]
pub struct Settings {
    /// Block sizes [P].
    pub split: Split,
    /// Load, N [A].
    pub load_n: f64,
    /// τ, s [A].
    pub tau_s: f64,
    /// Input: U[0, 0.5] MPa [P].
    pub signal: Signal,
    /// ESN size of the headline comparison (matched to the 15-variable PRC) [P].
    pub esn_nodes: usize,
    /// Weight seeds averaged for small ESNs [A].
    pub esn_seeds: usize,
    /// Fig. 5B node counts [P].
    pub nodes_sweep: Vec<usize>,
    /// Fig. 5C training sizes [P].
    pub train_sizes: Vec<usize>,
    /// ESN of Fig. 5C [P].
    pub big_esn_nodes: usize,
}

impl Default for Settings {
    fn default() -> Self {
        Self {
            split: Split {
                wash: 1000,
                train: 40_000,
                eval: 9000,
            },
            load_n: 100.0,
            tau_s: 0.1,
            signal: Signal::Uniform {
                low_mpa: 0.0,
                high_mpa: 0.5,
            },
            esn_nodes: 15,
            esn_seeds: 5,
            nodes_sweep: vec![5, 10, 15, 20, 50, 100, 200, 400, 600],
            train_sizes: vec![100, 200, 500, 1000, 2000, 5000, 10_000],
            big_esn_nodes: 600,
        }
    }
}

/// Seeds and selection used for an N-node ESN: the grid on the full data and 5 seeds while
/// cheap, a shorter selection run and fewer seeds for large N (compute bound).
fn esn_plan(nodes: usize, seeds: usize) -> (usize, Selection) {
    let short = Selection::Short(Split {
        wash: 1000,
        train: 4000,
        eval: 0,
    });
    match nodes {
        0..=20 => (seeds, Selection::Full),
        21..=100 => (2, short),
        _ => (1, short),
    }
}

/// Runs the experiment.
pub fn run(ctx: &Context<'_>, st: &Staging) -> Result<Outcome, ExperimentError> {
    let s = Settings::default();
    let split = s.split;
    let n_total = split.total();
    let input = s.signal.generate(n_total, s.tau_s, ctx.seed)?;

    // 1. Drive the muscle, store the 20 multiplexed variables and the target.
    let mut rig = ctx.rig("length-emulation", s.tau_s, s.load_n)?;
    let all = ["pressure", "resistance", "load", "length"];
    let mux = Multiplexer::new(rig.info(), &all)?;
    let l = mux.subsamples;
    let m = all.len();
    let dim_all = mux.dim();
    let mut lp = ReservoirLoop::new(mux, PAPER_CLAMP_MPA)?;
    let mut states = Vec::with_capacity(n_total * dim_all);
    let mut targets = Vec::with_capacity(n_total);
    let mut pressures: Vec<Vec<f64>> = Vec::with_capacity(n_total);
    ctx.progress.start("length-emulation: muscle", n_total as u64);
    protocol::drive(
        &mut lp,
        rig.as_mut(),
        n_total,
        ctx.progress,
        |i| Drive::Open(input.pressure_mpa[i]),
        |_| None,
        |_, _, x| {
            states.extend_from_slice(x);
            // Target: the length reading at t_n + (L−1)δ, the last multiplexed instant [A].
            targets.push(x[(l - 1) * m + 3]);
            pressures.push((0..l).map(|k| x[k * m]).collect());
            Ok(())
        },
    )?;
    ctx.progress.finish();
    drop(rig);

    // Column sets: sub-sample major, sensor j of sub-sample k at k·m + j.
    let cols_of =
        |sensors: &[usize]| -> Vec<usize> { (0..l).flat_map(|k| sensors.iter().map(move |&j| k * m + j)).collect() };
    let without_load = cols_of(&[0, 1]);
    let with_load = cols_of(&[0, 1, 2]);

    ctx.progress.start("length-emulation: readouts and baselines", 4);
    let (prc_without, _) = fit_stored(&states, dim_all, &without_load, &targets, split, &[])?;
    let (prc_with_scores, prc_pred) = fit_stored(&states, dim_all, &with_load, &targets, split, &s.train_sizes)?;
    let prc_without = prc_without.eval_nmse;
    let prc_with = prc_with_scores.eval_nmse;
    let prc_by_size = prc_with_scores.eval_nmse_by_train_size;
    ctx.progress.advance(1);

    // 2. Physical model of Eq. 18 driven by the measured pressures, bias on the training block.
    let model = PhysicalModel::paper();
    let mut phys = model.lengths_mm(&pressures[..n_total], s.load_n, l - 1);
    match_training_mean(&mut phys, &targets, split.wash..split.wash + split.train);
    let eval = split.wash + split.train..n_total;
    let physical_nmse = nmse(&phys[eval.clone()], &targets[eval.clone()]);
    ctx.progress.advance(1);

    // 3. ESNs on the command pressure.
    let u = &input.pressure_mpa;
    let grid = coupling_grid();
    let mut sweep_nodes = s.nodes_sweep.clone();
    if !sweep_nodes.contains(&s.esn_nodes) {
        sweep_nodes.push(s.esn_nodes);
    }
    // Largest first so the two cores share the long runs.
    sweep_nodes.sort_unstable_by(|a, b| b.cmp(a));
    let sweep: Vec<EsnEvaluation> = sweep_nodes
        .par_iter()
        .map(|&n| {
            let (seeds, selection) = esn_plan(n, s.esn_seeds);
            let sizes: &[usize] = if n == s.big_esn_nodes { &s.train_sizes } else { &[] };
            evaluate_esn(u, &targets, split, n, ctx.seed, seeds, selection, &grid, sizes)
        })
        .collect::<Result<_, _>>()?;
    ctx.progress.advance(2);
    ctx.progress.finish();
    let find = |n: usize| sweep.iter().find(|e| e.nodes == n);
    let esn = find(s.esn_nodes).ok_or_else(|| ExperimentError::Invalid("ESN sweep lost its headline size".into()))?;
    let big = find(s.big_esn_nodes);
    let mut sweep_sorted: Vec<&EsnEvaluation> = sweep.iter().filter(|e| s.nodes_sweep.contains(&e.nodes)).collect();
    sweep_sorted.sort_by_key(|e| e.nodes);

    figures(
        st,
        &s,
        &input.pressure_mpa,
        &states,
        dim_all,
        &targets,
        &prc_pred,
        &phys,
        &sweep_sorted,
        prc_with,
        prc_without,
        &prc_by_size,
        big,
    )?;

    let esn600 = big.map(|b| b.eval_nmse_by_train_size.clone()).unwrap_or_default();
    let results = json!({
        "nmse": {
            "physical_model": physical_nmse,
            "esn": esn.eval_nmse,
            "prc_without_load": prc_without,
            "prc_with_load": prc_with,
        },
        "esn_nodes_sweep": {
            "nodes": sweep_sorted.iter().map(|e| e.nodes).collect::<Vec<_>>(),
            "nmse": sweep_sorted.iter().map(|e| e.eval_nmse).collect::<Vec<_>>(),
            "coupling": sweep_sorted.iter().map(|e| e.coupling).collect::<Vec<_>>(),
            "seeds": sweep_sorted.iter().map(|e| e.seeds).collect::<Vec<_>>(),
            "details": sweep_sorted,
        },
        "train_size_sweep": {
            "n_train": s.train_sizes,
            "prc": prc_by_size,
            "esn600": esn600,
        },
        "esn": esn,
        "settings": {
            "split": split,
            "load_n": s.load_n,
            "tau_s": s.tau_s,
            "signal": s.signal,
            "prc_sensors_without_load": ["pressure", "resistance"],
            "prc_sensors_with_load": ["pressure", "resistance", "load"],
            "target": "length reading at t_n + (L-1) tau/L",
            "lambda": "validated on the last 10% of each training block over 1e-8..1e0",
        },
    });
    let ordered = 0.0 < prc_with
        && prc_with <= prc_without
        && prc_without < esn.eval_nmse
        && esn.eval_nmse < physical_nmse
        && physical_nmse < 1.0;
    let ratio_prc = prc_by_size.first().zip(prc_by_size.last()).map(|(a, b)| a / b);
    let ratio_esn = esn600.first().zip(esn600.last()).map(|(a, b)| a / b);
    let summary = vec![
        Comparison::new("NMSE physical model", fmt(Some(physical_nmse), 4), "0.0893", ""),
        Comparison::new("NMSE ESN-15", fmt(Some(esn.eval_nmse), 4), "0.0436", ""),
        Comparison::new("NMSE PRC (p, R)", fmt(Some(prc_without), 4), "0.0302", ""),
        Comparison::new("NMSE PRC (p, R, F)", fmt(Some(prc_with), 4), "0.0294", ""),
        Comparison::new(
            "paper's ordering PRC+F <= PRC < ESN < physical < 1",
            if ordered { "holds" } else { "violated" },
            "holds",
            "acceptance",
        ),
        Comparison::new(
            "PRC NMSE at 100 / at 10000 samples",
            fmt(ratio_prc, 2),
            "≈ 1 (flat)",
            "accept <= 2",
        ),
        Comparison::new(
            "ESN-600 NMSE at 100 / at 10000 samples",
            fmt(ratio_esn, 2),
            "> 1 (degrades)",
            "accept >= 2",
        ),
    ];
    Ok(Outcome {
        results,
        summary,
        notes: String::new(),
    })
}

#[allow(clippy::too_many_arguments)]
fn figures(
    st: &Staging,
    s: &Settings,
    u: &[f64],
    states: &[f64],
    dim_all: usize,
    targets: &[f64],
    prc_pred: &[f64],
    phys: &[f64],
    sweep: &[&EsnEvaluation],
    prc_with: f64,
    prc_without: f64,
    prc_by_size: &[f64],
    big: Option<&EsnEvaluation>,
) -> Result<(), ExperimentError> {
    let split = s.split;
    let start = split.wash + split.train;
    let show = 100.min(split.eval);
    let t = |i: usize| i as f64 * s.tau_s;
    let series = |f: &dyn Fn(usize) -> f64| -> Vec<(f64, f64)> { (0..show).map(|i| (t(i), f(start + i))).collect() };
    // Fig. 5A: input, reservoir variables (sub-sample 0), target and outputs.
    let panels = vec![
        Panel::new("input (command pressure)", "t (s)", "u (MPa)").with(Series::line("", series(&|n| u[n]), 0)),
        Panel::new("pressure reading", "t (s)", "MPa").with(Series::line("", series(&|n| states[n * dim_all]), 1)),
        Panel::new("resistance reading", "t (s)", "ohm").with(Series::line(
            "",
            series(&|n| states[n * dim_all + 1]),
            2,
        )),
        Panel::new("load reading", "t (s)", "N").with(Series::line("", series(&|n| states[n * dim_all + 2]), 3)),
        Panel::new("length: target and emulations", "t (s)", "length (mm)")
            .with(Series::line("target", series(&|n| targets[n]), 6))
            .with(Series::line(
                "PRC (p, R, F)",
                (0..show).map(|i| (t(i), prc_pred[i])).collect(),
                1,
            ))
            .with(Series::line("physical model", series(&|n| phys[n]), 0)),
    ];
    plot::render(&st.path("timeseries.png"), &panels, 1, (1000, 230))?;

    // Fig. 5B: NMSE vs ESN nodes, PRC as reference lines.
    let nodes: Vec<f64> = sweep.iter().map(|e| e.nodes as f64).collect();
    let (lo, hi) = (
        nodes.first().copied().unwrap_or(1.0),
        nodes.last().copied().unwrap_or(600.0),
    );
    let panel = Panel::new("NMSE vs ESN size (Fig. 5B)", "ESN nodes", "NMSE")
        .log_x()
        .log_y()
        .with(Series::line(
            "ESN",
            sweep.iter().map(|e| (e.nodes as f64, e.eval_nmse)).collect(),
            0,
        ))
        .with(Series::points(
            "",
            sweep.iter().map(|e| (e.nodes as f64, e.eval_nmse)).collect(),
            0,
            3,
        ))
        .with(Series::line("PRC (p, R, F)", vec![(lo, prc_with), (hi, prc_with)], 1))
        .with(Series::line(
            "PRC (p, R)",
            vec![(lo, prc_without), (hi, prc_without)],
            2,
        ));
    plot::render(&st.path("esn_nodes.png"), &[panel], 1, (900, 600))?;

    // Fig. 5C: NMSE vs training size.
    let sizes: Vec<f64> = s.train_sizes.iter().map(|&n| n as f64).collect();
    let mut panel = Panel::new("NMSE vs training size (Fig. 5C)", "training samples", "NMSE")
        .log_x()
        .log_y()
        .with(Series::line(
            "PRC (p, R, F)",
            sizes.iter().copied().zip(prc_by_size.iter().copied()).collect(),
            1,
        ));
    if let Some(b) = big {
        panel = panel.with(Series::line(
            &format!("ESN-{}", b.nodes),
            sizes
                .iter()
                .copied()
                .zip(b.eval_nmse_by_train_size.iter().copied())
                .collect(),
            0,
        ));
    }
    plot::render(&st.path("train_size.png"), &[panel], 1, (900, 600))?;
    Ok(())
}
