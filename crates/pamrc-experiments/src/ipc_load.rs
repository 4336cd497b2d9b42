//! IPC against the load (paper Fig. 4): loads 50 … 250 N every 25 N, per sensor the
//! decomposition of the capacity by degree and by delay.

use serde_json::json;

use super::ipc_table::{capacities, record, MAX_DEGREE, SAMPLES, WASH};
use super::output::{fmt, Comparison};
use super::plot::{self, Bars};
use super::{Context, ExperimentError, Outcome, Staging};
use pamrc_core::ipc::IpcReport;

/// Loads of Fig. 4, N.
pub fn loads() -> Vec<f64> {
    (0..9).map(|i| 50.0 + 25.0 * i as f64).collect()
}

/// Sensors decomposed (Fig. 4 shows the single sensors).
pub const SENSORS: [&str; 4] = ["pressure", "length", "resistance", "load"];
/// Delays shown separately; larger ones are summed into the last bar segment.
const DELAYS_SHOWN: u32 = 4;

/// Runs `ipc-load`.
pub fn run(ctx: &Context<'_>, st: &Staging) -> Result<Outcome, ExperimentError> {
    let loads = loads();
    ctx.progress
        .start("ipc-load", (loads.len() * (WASH + SAMPLES + 1)) as u64);
    let per_load: Vec<Vec<(&'static str, IpcReport)>> = ctx.map_runs(&loads, |&f| {
        let rec = record(ctx, &format!("ipc-load/{f:.0}"), f)?;
        capacities(&rec, ctx.seed)
    })?;
    ctx.progress.finish();
    let get = |li: usize, sensor: &str| per_load[li].iter().find(|(n, _)| *n == sensor).map(|(_, r)| r);

    let mut by_sensor = serde_json::Map::new();
    for sensor in SENSORS.iter().chain(std::iter::once(&"all")) {
        let reports: Vec<&IpcReport> = (0..loads.len()).filter_map(|i| get(i, sensor)).collect();
        by_sensor.insert(
            (*sensor).into(),
            json!({
                "total": reports.iter().map(|r| r.total).collect::<Vec<_>>(),
                "by_degree": reports.iter().map(|r| &r.by_degree).collect::<Vec<_>>(),
                "by_delay": reports.iter().map(|r| &r.by_delay).collect::<Vec<_>>(),
            }),
        );
    }

    let cats: Vec<String> = loads.iter().map(|f| format!("{f:.0}")).collect();
    let mut panels = Vec::new();
    for sensor in SENSORS {
        let reports: Vec<&IpcReport> = (0..loads.len()).filter_map(|i| get(i, sensor)).collect();
        panels.push(Bars {
            title: format!("{sensor}: by degree"),
            x_label: "load (N)".into(),
            y_label: "capacity".into(),
            categories: cats.clone(),
            stacks: (1..=MAX_DEGREE)
                .map(|d| {
                    (
                        format!("degree {d}"),
                        reports
                            .iter()
                            .map(|r| r.by_degree.get(&d).copied().unwrap_or(0.0))
                            .collect(),
                    )
                })
                .collect(),
        });
        panels.push(Bars {
            title: format!("{sensor}: by delay"),
            x_label: "load (N)".into(),
            y_label: "capacity".into(),
            categories: cats.clone(),
            stacks: (0..=DELAYS_SHOWN)
                .map(|k| {
                    let label = if k == DELAYS_SHOWN {
                        format!("delay >= {k}")
                    } else {
                        format!("delay {k}")
                    };
                    let v = reports
                        .iter()
                        .map(|r| {
                            r.by_delay
                                .iter()
                                .filter(|(d, _)| if k == DELAYS_SHOWN { **d >= k } else { **d == k })
                                .map(|(_, c)| c)
                                .sum::<f64>()
                        })
                        .collect();
                    (label, v)
                })
                .collect(),
        });
    }
    plot::stacked_bars(&st.path("ipc_load.png"), &panels, 2, (620, 380))?;

    // Paper's qualitative observations (Fig. 4).
    let share2 =
        |li: usize| get(li, "resistance").map(|r| r.by_degree.get(&2).copied().unwrap_or(0.0) / r.total.max(1e-12));
    let delay0 = |li: usize| get(li, "length").map(|r| r.by_delay.get(&0).copied().unwrap_or(0.0));
    let idx = |f: f64| loads.iter().position(|x| (x - f).abs() < 1e-9).unwrap_or(0);
    let summary = vec![
        Comparison::new(
            "pressure IPC at 50 / 150 / 250 N",
            format!(
                "{} / {} / {}",
                fmt(get(idx(50.0), "pressure").map(|r| r.total), 3),
                fmt(get(idx(150.0), "pressure").map(|r| r.total), 3),
                fmt(get(idx(250.0), "pressure").map(|r| r.total), 3)
            ),
            "independent of load",
            "",
        ),
        Comparison::new(
            "length delay-0 capacity at 50 / 150 / 250 N",
            format!(
                "{} / {} / {}",
                fmt(delay0(idx(50.0)), 3),
                fmt(delay0(idx(150.0)), 3),
                fmt(delay0(idx(250.0)), 3)
            ),
            "rises with load",
            "",
        ),
        Comparison::new(
            "resistance degree-2 share at 100 / 175 / 200 / 250 N",
            format!(
                "{} / {} / {} / {}",
                fmt(share2(idx(100.0)), 3),
                fmt(share2(idx(175.0)), 3),
                fmt(share2(idx(200.0)), 3),
                fmt(share2(idx(250.0)), 3)
            ),
            "degree 2 dominant at 175–200 N",
            "",
        ),
    ];
    let results = json!({
        "loads_n": loads,
        "sensors": by_sensor,
        "settings": { "wash": WASH, "samples": SAMPLES, "max_degree": MAX_DEGREE, "tau_s": 0.1 },
    });
    Ok(Outcome {
        results,
        summary,
        notes: String::new(),
    })
}
