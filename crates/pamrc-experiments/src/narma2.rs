//! NARMA2 (supplement S3, spec Eq. 29): y_{n+1} = 0.4 y_n + 0.4 y_n y_{n−1} + 0.6 s_n³ + 0.1
//! with s_n i.i.d. U[0, 0.5] applied directly as the command pressure [A]. PRC on all four
//! sensors (20 variables) against an ESN of the same size; sizes 1000 / 40,000 / 9000 [A].

use serde_json::json;

use super::baselines::{evaluate_esn, fit_stored, Selection, Split};
use super::output::{fmt, Comparison};
use super::plot::{self, Panel, Series};
use super::protocol::{self, ALL_SENSORS};
use super::{Context, ExperimentError, Outcome, Staging};
use pamrc_core::reservoir::esn::coupling_grid;
use pamrc_core::reservoir::signals::narma2_target;
use pamrc_core::reservoir::{Drive, Multiplexer, ReservoirLoop, Signal, PAPER_CLAMP_MPA};

/// Block sizes [A].
pub const SPLIT: Split = Split {
    wash: 1000,
    train: 40_000,
    eval: 9000,
};
/// ESN weight seeds averaged.
const ESN_SEEDS: usize = 5;

/// Runs the experiment.
pub fn run(ctx: &Context<'_>, st: &Staging) -> Result<Outcome, ExperimentError> {
    let (tau_s, load_n) = (0.1, 100.0);
    let n_total = SPLIT.total();
    let signal = Signal::Narma2 {
        low_mpa: 0.0,
        high_mpa: 0.5,
    };
    let input = signal.generate(n_total, tau_s, ctx.seed)?;
    let targets = narma2_target(&input.pressure_mpa);

    let mut rig = ctx.rig("narma2", tau_s, load_n)?;
    let mux = Multiplexer::new(rig.info(), &ALL_SENSORS)?;
    let dim = mux.dim();
    let mut lp = ReservoirLoop::new(mux, PAPER_CLAMP_MPA)?;
    let mut states = Vec::with_capacity(n_total * dim);
    ctx.progress.start("narma2: muscle", n_total as u64);
    protocol::drive(
        &mut lp,
        rig.as_mut(),
        n_total,
        ctx.progress,
        |i| Drive::Open(input.pressure_mpa[i]),
        |_| None,
        |_, _, x| {
            states.extend_from_slice(x);
            Ok(())
        },
    )?;
    ctx.progress.finish();
    drop(rig);

    let cols: Vec<usize> = (0..dim).collect();
    let (prc, prc_pred) = fit_stored(&states, dim, &cols, &targets, SPLIT, &[])?;
    let esn = evaluate_esn(
        &input.pressure_mpa,
        &targets,
        SPLIT,
        dim,
        ctx.seed,
        ESN_SEEDS,
        Selection::Full,
        &coupling_grid(),
        &[],
    )?;

    let start = SPLIT.wash + SPLIT.train;
    let show = 200.min(SPLIT.eval);
    let t = |i: usize| i as f64 * tau_s;
    plot::render(
        &st.path("timeseries.png"),
        &[
            Panel::new("NARMA2: target and PRC output (evaluation block)", "t (s)", "y")
                .with(Series::line(
                    "target",
                    (0..show).map(|i| (t(i), targets[start + i])).collect(),
                    6,
                ))
                .with(Series::line(
                    "PRC (20 variables)",
                    (0..show).map(|i| (t(i), prc_pred[i])).collect(),
                    1,
                )),
        ],
        1,
        (1000, 400),
    )?;

    let results = json!({
        "nmse": { "prc": prc.eval_nmse, "esn": esn.eval_nmse },
        "prc": prc,
        "esn": esn,
        "settings": {
            "split": SPLIT,
            "tau_s": tau_s,
            "load_n": load_n,
            "signal": signal,
            "prc_sensors": ALL_SENSORS,
            "esn_nodes": dim,
        },
    });
    let summary = vec![
        Comparison::new(
            "NMSE PRC (20 variables)",
            fmt(Some(prc.eval_nmse), 4),
            "Table S2 (not available)",
            "",
        ),
        Comparison::new(
            &format!("NMSE ESN-{dim}"),
            fmt(Some(esn.eval_nmse), 4),
            "Table S2 (not available)",
            "",
        ),
    ];
    Ok(Outcome {
        results,
        summary,
        notes: String::new(),
    })
}
