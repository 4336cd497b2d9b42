//! IPC against the conditions of the reservoir (paper Supplementary Material 2, Figs. S1–S3;
//! the main text: "The nonlinearity and memory of the physical reservoir can be tuned by
//! tuning the input magnitude A and input interval τ in Eq. 1"):
//!
//! - S1: the input interval τ (the controller);
//! - S2: the input magnitude A of Eq. 1, u_n = A ζ_n + B with B = 0.3 MPa (the controller);
//! - S3: the equilibrium length l₀ of the muscle (the body). The twin's l₀ is where the
//!   Schulte force's strain is zero and the wall is thickest (spec 1.3, 1.7); the outer
//!   diameter of paper Eq. 12 moves with it (a line in l − l₀ with the paper's slope, so the
//!   wall at l₀ is the 108 mm muscle's), and the spring's rest length l_n stays, so a longer
//!   l₀ moves the muscle's working point at 100 N to the compression side of the resistance
//!   peak. Needs the in-process twin (its parameters).
//!
//! S4 (temperature) is not made: the twin has no stated temperature dependence (its slow
//! resistance drift, `resistance_drift_sigma_ohm`, stands for temperature among other
//! causes, but has no temperature in it).
//!
//! Input ζ_n i.i.d. U[−1, 1] as for Table 1 (spec 3), 100 N, 1000 washout steps and
//! [`SAMPLES`] for the IPC (fewer than Table 1's 49,000 to keep the 16 conditions short; the
//! surrogate threshold adapts to T), degree ≤ 5. Every sensor alone (s_{n+1,0}) and all 20
//! multiplexed variables, as in Table 1.

use serde_json::json;

use super::ipc_table::{capacities, record_sets, IpcRecording, MAX_DEGREE, SETS, WASH};
use super::output::{fmt, Comparison};
use super::plot::{self, Panel, Series};
use super::{Context, ExperimentError, Outcome, Staging};
use pamrc_core::ipc::IpcReport;
use pamrc_core::pam::PamTwin;
use pamrc_core::reservoir::Signal;
use pamrc_core::rig::{Rig, RigReset};

/// Steps used for each IPC after the washout.
pub const SAMPLES: usize = 20_000;
/// S1: input intervals τ, s (the paper's 0.1 s and the logistic tasks' 0.2 s among them).
pub const TAUS_S: [f64; 6] = [0.02, 0.05, 0.1, 0.2, 0.3, 0.5];
/// S2: input magnitudes A, MPa, with B = 0.3 MPa (the paper's 0.2 the largest inside
/// [0.1, 0.5] MPa).
pub const AMPLITUDES_MPA: [f64; 5] = [0.025, 0.05, 0.1, 0.15, 0.2];
/// S3: equilibrium lengths l₀, mm (the paper's muscle 108 mm).
pub const EQUILIBRIUM_LENGTHS_MM: [f64; 5] = [100.0, 104.0, 108.0, 112.0, 116.0];
/// Bias B of Eq. 1, MPa [P].
pub const BIAS_MPA: f64 = 0.3;
/// Load, N [A: Table 1's].
pub const LOAD_N: f64 = 100.0;

/// One condition of the reservoir.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Condition {
    /// τ, s.
    pub tau_s: f64,
    /// A, MPa.
    pub amplitude_mpa: f64,
    /// l₀, mm (`None`: the rig's own).
    pub equilibrium_length_mm: Option<f64>,
}

impl Condition {
    const BASE: Condition = Condition {
        tau_s: 0.1,
        amplitude_mpa: 0.2,
        equilibrium_length_mm: None,
    };
}

/// Drives the IPC input at `c` and records the five state sets.
fn record(ctx: &Context<'_>, run: &str, c: Condition) -> Result<IpcRecording, ExperimentError> {
    let n = WASH + SAMPLES;
    let signal = Signal::Uniform {
        low_mpa: BIAS_MPA - c.amplitude_mpa,
        high_mpa: BIAS_MPA + c.amplitude_mpa,
    };
    let series = signal.generate(n + 1, c.tau_s, ctx.seed)?;
    let reset = RigReset {
        seed: ctx.run_seed(run),
        tau_s: Some(c.tau_s),
        load_n: Some(LOAD_N),
    };
    let mut rig: Box<dyn Rig + '_> = match c.equilibrium_length_mm {
        None => ctx.rigs.open(&reset)?,
        Some(l0) => {
            let mut params = ctx
                .rigs
                .params()
                .ok_or_else(|| {
                    ExperimentError::Invalid(
                        "IPC against the equilibrium length changes the twin's parameters: it needs the in-process twin (--rig sim)".into(),
                    )
                })?
                .clone();
            // The same tube at its own equilibrium: the outer diameter of paper Eq. 12 as a
            // line in l − l₀ (its slope kept, its value at l₀ the 108 mm muscle's), so the
            // wall at l₀ is as thick as the paper's.
            params.outer_diameter_intercept_mm += params.outer_diameter_slope * (params.equilibrium_length_mm - l0);
            params.equilibrium_length_mm = l0;
            params.tau_s = c.tau_s;
            params.initial_load_n = LOAD_N;
            Box::new(PamTwin::new("sim", params, reset.seed)?)
        }
    };
    record_sets(ctx, rig.as_mut(), &series, n)
}

/// One sweep of Figs. S1–S3.
struct Sweep {
    key: &'static str,
    figure: &'static str,
    label: &'static str,
    values: Vec<f64>,
    at: fn(f64) -> Condition,
}

fn sweeps(twin: bool) -> Vec<Sweep> {
    let mut v = vec![
        Sweep {
            key: "tau_s",
            figure: "S1",
            label: "input interval τ (s)",
            values: TAUS_S.to_vec(),
            at: |t| Condition {
                tau_s: t,
                ..Condition::BASE
            },
        },
        Sweep {
            key: "amplitude_mpa",
            figure: "S2",
            label: "input magnitude A (MPa)",
            values: AMPLITUDES_MPA.to_vec(),
            at: |a| Condition {
                amplitude_mpa: a,
                ..Condition::BASE
            },
        },
    ];
    if twin {
        v.push(Sweep {
            key: "equilibrium_length_mm",
            figure: "S3",
            label: "equilibrium length l0 (mm)",
            values: EQUILIBRIUM_LENGTHS_MM.to_vec(),
            at: |l| Condition {
                equilibrium_length_mm: Some(l),
                ..Condition::BASE
            },
        });
    }
    v
}

/// Memory (degree 1) and nonlinear (degree ≥ 2) parts of a report.
fn parts(r: &IpcReport) -> (f64, f64) {
    let linear = r.by_degree.get(&1).copied().unwrap_or(0.0);
    (linear, r.total - linear)
}

/// Runs `ipc-conditions`.
pub fn run(ctx: &Context<'_>, st: &Staging) -> Result<Outcome, ExperimentError> {
    let twin = ctx.rigs.params().is_some();
    let sweeps = sweeps(twin);
    let items: Vec<(usize, f64)> = sweeps
        .iter()
        .enumerate()
        .flat_map(|(i, s)| s.values.iter().map(move |&v| (i, v)))
        .collect();
    ctx.progress
        .start("ipc-conditions", (items.len() * (WASH + SAMPLES + 1)) as u64);
    let reports: Vec<Vec<(&'static str, IpcReport)>> = ctx.map_runs(&items, |&(i, v)| {
        let s = &sweeps[i];
        let rec = record(ctx, &format!("ipc-conditions/{}/{v}", s.key), (s.at)(v))?;
        capacities(&rec, ctx.seed)
    })?;
    ctx.progress.finish();

    let mut doc = serde_json::Map::new();
    let mut summary = Vec::new();
    let mut panels = Vec::new();
    for (si, s) in sweeps.iter().enumerate() {
        let rows: Vec<&Vec<(&'static str, IpcReport)>> = items
            .iter()
            .zip(&reports)
            .filter(|((i, _), _)| *i == si)
            .map(|(_, r)| r)
            .collect();
        let get = |row: &Vec<(&'static str, IpcReport)>, set: &str| {
            row.iter().find(|(n, _)| *n == set).map(|(_, r)| r.clone())
        };
        let mut by_set = serde_json::Map::new();
        for set in SETS {
            let reps: Vec<IpcReport> = rows.iter().filter_map(|r| get(r, set)).collect();
            by_set.insert(
                set.into(),
                json!({
                    "total": reps.iter().map(|r| r.total).collect::<Vec<_>>(),
                    "linear": reps.iter().map(|r| parts(r).0).collect::<Vec<_>>(),
                    "nonlinear": reps.iter().map(|r| parts(r).1).collect::<Vec<_>>(),
                    "by_degree": reps.iter().map(|r| r.by_degree.clone()).collect::<Vec<_>>(),
                    "by_delay": reps.iter().map(|r| r.by_delay.clone()).collect::<Vec<_>>(),
                    "rank": reps.iter().map(|r| r.rank).collect::<Vec<_>>(),
                }),
            );
        }
        doc.insert(
            s.key.into(),
            json!({ "figure": s.figure, "values": s.values, "sets": by_set }),
        );
        let all: Vec<IpcReport> = rows.iter().filter_map(|r| get(r, "all")).collect();
        let memory: Vec<f64> = all
            .iter()
            .map(|r| r.by_delay.iter().filter(|(d, _)| **d >= 1).map(|(_, c)| c).sum())
            .collect();
        summary.push(Comparison::new(
            &format!(
                "Fig. {}: IPC of all 20 variables (linear / nonlinear) at {} = {}",
                s.figure,
                s.label,
                s.values.iter().map(|v| format!("{v}")).collect::<Vec<_>>().join(", ")
            ),
            all.iter()
                .map(|r| {
                    let (l, n) = parts(r);
                    format!("{} ({}/{})", fmt(Some(r.total), 2), fmt(Some(l), 2), fmt(Some(n), 2))
                })
                .collect::<Vec<_>>()
                .join(", "),
            "not available (Supplementary Fig.)",
            &format!(
                "capacity at delays ≥ 1 (memory): {}",
                memory.iter().map(|m| format!("{m:.2}")).collect::<Vec<_>>().join(", ")
            ),
        ));
        let mut panel = Panel::new(
            &format!("Fig. {}: IPC against {}", s.figure, s.label),
            s.label,
            "capacity",
        );
        if s.key == "tau_s" {
            panel = panel.log_x();
        }
        let line = |f: &dyn Fn(&IpcReport) -> f64| -> Vec<(f64, f64)> {
            s.values.iter().copied().zip(all.iter().map(f)).collect()
        };
        panel = panel
            .with(Series::line("all 20: total", line(&|r| r.total), 0))
            .with(Series::line("all 20: degree 1", line(&|r| parts(r).0), 1))
            .with(Series::line("all 20: degree >= 2", line(&|r| parts(r).1), 2))
            .with(Series::line(
                "all 20: delay >= 1",
                line(&|r| r.by_delay.iter().filter(|(d, _)| **d >= 1).map(|(_, c)| c).sum()),
                3,
            ));
        panels.push(panel);
        let mut singles = Panel::new(&format!("Fig. {}: single sensors", s.figure), s.label, "capacity");
        if s.key == "tau_s" {
            singles = singles.log_x();
        }
        for (c, set) in SETS.iter().filter(|x| **x != "all").enumerate() {
            let reps: Vec<IpcReport> = rows.iter().filter_map(|r| get(r, set)).collect();
            singles = singles.with(Series::line(
                set,
                s.values.iter().copied().zip(reps.iter().map(|r| r.total)).collect(),
                c + 4,
            ));
        }
        panels.push(singles);
    }
    if !twin {
        summary.push(Comparison::new(
            "Fig. S3: IPC against the equilibrium length",
            "not run",
            "—",
            "needs the in-process twin (--rig sim): l₀ is a parameter of the muscle",
        ));
    }
    summary.push(Comparison::new(
        "Fig. S4: IPC against temperature",
        "not made",
        "—",
        "the twin has no stated temperature dependence",
    ));
    plot::render(&st.path("ipc_conditions.png"), &panels, 2, (640, 400))?;
    Ok(Outcome {
        results: json!({
            "sweeps": doc,
            "settings": {
                "wash": WASH, "samples": SAMPLES, "max_degree": MAX_DEGREE,
                "bias_mpa": BIAS_MPA, "load_n": LOAD_N,
                "base": { "tau_s": 0.1, "amplitude_mpa": 0.2, "equilibrium_length_mm": "the twin's" },
            },
        }),
        summary,
        notes: String::new(),
    })
}
