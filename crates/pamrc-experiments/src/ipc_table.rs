//! Information processing capacity of the twin's sensors (paper Table 1 and Fig. 4, spec 3).
//!
//! Input ζ_n i.i.d. U[−1, 1], u_n = 0.2 ζ_n + 0.3 MPa, τ = 0.1 s; 1000 washout steps and
//! 49,000 for the IPC [A]. Single sensors use the value at the end of step n, s_{n+1,0}
//! (spec 1.1); "all" is the 20 multiplexed variables x_n of step n.

use faer::Mat;
use serde_json::{json, Value};

use super::output::{fmt, Comparison};
use super::plot::{self, Bars};
use super::protocol::{self, ALL_SENSORS};
use super::{Context, ExperimentError, Outcome, Staging};
use pamrc_core::ipc::{self, InputDistribution, IpcParams, IpcReport};
use pamrc_core::reservoir::{Drive, Multiplexer, ReservoirLoop, Signal, SignalSeries, PAPER_CLAMP_MPA};
use pamrc_core::rig::Rig;

/// Washout steps [A].
pub const WASH: usize = 1000;
/// Steps used for the IPC [A].
pub const SAMPLES: usize = 49_000;
/// Largest total degree of the enumeration (spec 7: degree ≤ 5).
pub const MAX_DEGREE: u32 = 5;
/// The state sets of Table 1, in column order.
pub const SETS: [&str; 5] = ["pressure", "length", "resistance", "load", "all"];

/// Table 1's named components: (name, basis as (degree, delay) factors).
pub const NAMED: [(&str, &[(u32, u32)]); 6] = [
    ("P1(u_n)", &[(1, 0)]),
    ("P1(u_n-1)", &[(1, 1)]),
    ("P1(u_n-2)", &[(1, 2)]),
    ("P2(u_n)", &[(2, 0)]),
    ("P1(u_n)P1(u_n-1)", &[(1, 0), (1, 1)]),
    ("P2(u_n)P1(u_n-1)", &[(2, 0), (1, 1)]),
];

/// Paper Table 1: (IPC, then the named components) per set.
pub const PAPER: [(&str, [f64; 7]); 5] = [
    ("pressure", [0.993, 0.873, 0.089, 0.000, 0.007, 0.006, 0.036]),
    ("length", [0.975, 0.369, 0.527, 0.026, 0.002, 0.012, 0.009]),
    ("resistance", [0.943, 0.509, 0.223, 0.013, 0.054, 0.095, 0.018]),
    ("load", [0.0037, 0.0037, 0.0, 0.0, 0.0, 0.0, 0.0]),
    ("all", [9.861, 0.957, 0.996, 0.769, 0.555, 0.340, 0.373]),
];

/// States recorded under the IPC input at one load: the five sets and the input ζ.
pub struct IpcRecording {
    /// ζ_n for the used rows.
    pub input: Vec<f64>,
    /// (set name, T x N states).
    pub sets: Vec<(&'static str, Mat<f64>)>,
}

/// Drives the IPC input at `load_n` and records the five state sets (run `run`).
pub fn record(ctx: &Context<'_>, run: &str, load_n: f64) -> Result<IpcRecording, ExperimentError> {
    record_samples(ctx, run, load_n, SAMPLES)
}

/// [`record`] with `samples` rows for the IPC after the washout (Table 1 uses [`SAMPLES`]).
pub fn record_samples(
    ctx: &Context<'_>,
    run: &str,
    load_n: f64,
    samples: usize,
) -> Result<IpcRecording, ExperimentError> {
    let tau_s = 0.1;
    let n = WASH + samples;
    let signal = Signal::Uniform {
        low_mpa: 0.1,
        high_mpa: 0.5,
    };
    // One step more: the single-sensor value of step n is sample 0 of step n + 1.
    let series = signal.generate(n + 1, tau_s, ctx.seed)?;
    let mut rig = ctx.rig(run, tau_s, load_n)?;
    record_sets(ctx, rig.as_mut(), &series, n)
}

/// Drives `rig` open loop with the first `n + 1` pressures of `series` and records the five
/// state sets of Table 1 (the 20 variables, and each sensor's value at one step later: the
/// single-sensor value of step n is sample 0 of step n + 1) with the input ζ of the rows.
pub fn record_sets(
    ctx: &Context<'_>,
    rig: &mut dyn Rig,
    series: &SignalSeries,
    n: usize,
) -> Result<IpcRecording, ExperimentError> {
    let mux = Multiplexer::new(rig.info(), &ALL_SENSORS)?;
    let dim = mux.dim();
    let m = ALL_SENSORS.len();
    let mut lp = ReservoirLoop::new(mux, PAPER_CLAMP_MPA)?;
    let mut all = Mat::<f64>::zeros(n, dim);
    let mut single = Mat::<f64>::zeros(n, m);
    protocol::drive(
        &mut lp,
        rig,
        n + 1,
        ctx.progress,
        |i| Drive::Open(series.pressure_mpa[i]),
        |_| None,
        |i, _, x| {
            if i < n {
                for (j, &v) in x.iter().enumerate() {
                    all[(i, j)] = v;
                }
            }
            if i >= 1 {
                for j in 0..m {
                    single[(i - 1, j)] = x[j];
                }
            }
            Ok(())
        },
    )?;
    let mut sets = Vec::with_capacity(SETS.len());
    for name in SETS {
        if name == "all" {
            sets.push((name, all.clone()));
        } else {
            let col = ALL_SENSORS
                .iter()
                .position(|s| *s == name)
                .ok_or_else(|| ExperimentError::Invalid(format!("no sensor {name}")))?;
            sets.push((name, Mat::from_fn(n, 1, |i, _| single[(i, col)])));
        }
    }
    Ok(IpcRecording {
        input: series.raw[..n].to_vec(),
        sets,
    })
}

/// IPC parameters of the paper experiments: ζ on [−1, 1], degree ≤ 5, default delays,
/// surrogate threshold, washout of the recording.
pub fn params(seed: u64) -> IpcParams {
    IpcParams {
        max_degree: MAX_DEGREE,
        distribution: InputDistribution::Uniform { low: -1.0, high: 1.0 },
        washout: WASH,
        seed,
        ..IpcParams::default()
    }
}

/// IPC of every set of a recording.
pub fn capacities(rec: &IpcRecording, seed: u64) -> Result<Vec<(&'static str, IpcReport)>, ExperimentError> {
    let p = params(seed);
    rec.sets
        .iter()
        .map(|(name, states)| {
            ipc::compute(states.as_ref(), &rec.input, &p)
                .map(|r| (*name, r))
                .map_err(|e| ExperimentError::Invalid(format!("IPC of {name}: {e}")))
        })
        .collect()
}

/// Table 1's row of a report: the total and the named components, in [`PAPER`]'s order.
pub fn table_row(report: &IpcReport) -> [f64; 7] {
    let mut out = [report.total, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0];
    for (slot, (_, basis)) in out.iter_mut().skip(1).zip(NAMED) {
        *slot = report.capacity(basis);
    }
    out
}

/// Table 1's row of a report.
fn row(report: &IpcReport) -> Value {
    let mut obj = serde_json::Map::new();
    obj.insert("total".into(), json!(report.total));
    for (name, basis) in NAMED {
        obj.insert(name.into(), json!(report.capacity(basis)));
    }
    obj.insert("rank".into(), json!(report.rank));
    obj.insert("by_degree".into(), json!(report.by_degree));
    obj.insert("by_delay".into(), json!(report.by_delay));
    Value::Object(obj)
}

/// Runs `ipc-table`.
pub fn run(ctx: &Context<'_>, st: &Staging) -> Result<Outcome, ExperimentError> {
    ctx.progress.start("ipc-table", (WASH + SAMPLES + 1) as u64);
    let rec = record(ctx, "ipc-table", 100.0)?;
    ctx.progress.finish();
    let reports = capacities(&rec, ctx.seed)?;
    let mut table = serde_json::Map::new();
    for (name, r) in &reports {
        table.insert((*name).into(), row(r));
    }
    // Figure: the decomposition by degree of each set (the "all" bar on its own scale).
    let degrees: Vec<u32> = (1..=MAX_DEGREE).collect();
    let bars = |names: &[&str], title: &str| Bars {
        title: title.into(),
        x_label: "state".into(),
        y_label: "capacity".into(),
        categories: names.iter().map(|s| s.to_string()).collect(),
        stacks: degrees
            .iter()
            .map(|d| {
                let v = names
                    .iter()
                    .map(|n| {
                        reports
                            .iter()
                            .find(|(m, _)| m == n)
                            .map_or(0.0, |(_, r)| r.by_degree.get(d).copied().unwrap_or(0.0))
                    })
                    .collect();
                (format!("degree {d}"), v)
            })
            .collect(),
    };
    plot::stacked_bars(
        &st.path("ipc_by_degree.png"),
        &[
            bars(
                &["pressure", "length", "resistance", "load"],
                "single sensors (value at the end of the step)",
            ),
            bars(&["all"], "all 20 multiplexed variables"),
        ],
        2,
        (600, 480),
    )?;

    let mut summary = Vec::new();
    let mut md = String::from("| component | ");
    md.push_str(
        &SETS
            .iter()
            .map(|s| format!("{s} (measured / paper)"))
            .collect::<Vec<_>>()
            .join(" | "),
    );
    md.push_str(" |\n|---|");
    md.push_str(&"---|".repeat(SETS.len()));
    md.push('\n');
    let names: Vec<&str> = std::iter::once("IPC").chain(NAMED.iter().map(|(n, _)| *n)).collect();
    for (j, name) in names.iter().enumerate() {
        md.push_str(&format!("| {name} |"));
        for (set, paper) in PAPER {
            let measured = table[set][if j == 0 { "total" } else { name }].as_f64();
            md.push_str(&format!(" {} / {} |", fmt(measured, 3), paper[j]));
        }
        md.push('\n');
    }
    for (set, paper) in PAPER {
        let measured = table[set]["total"].as_f64();
        let note = match set {
            "pressure" => "accept >= 0.98",
            "load" => "accept <= 0.02",
            "length" | "resistance" => "accept in [0.90, 1.0]",
            _ => "accept >= 6 (fidelity target 9.861)",
        };
        summary.push(Comparison::new(
            &format!("IPC total, {set}"),
            fmt(measured, 4),
            &format!("{}", paper[0]),
            note,
        ));
    }
    let results = json!({
        "table": table,
        "table_markdown": md,
        "settings": {
            "input": "zeta i.i.d. U[-1, 1], u = 0.2 zeta + 0.3 MPa",
            "load_n": 100.0,
            "tau_s": 0.1,
            "wash": WASH,
            "samples": SAMPLES,
            "single_sensor_value": "s_{n+1,0}, the reading at the end of step n",
            "ipc": params(ctx.seed),
        },
    });
    let notes = format!("Table 1, measured / paper:\n\n{md}\n");
    Ok(Outcome {
        results,
        summary,
        notes,
    })
}
