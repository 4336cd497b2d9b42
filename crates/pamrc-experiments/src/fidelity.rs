//! The twin's fidelity figures (issue 17) and the closed-loop targets (issue 25) over several
//! seeds: Table 1's IPC totals, Fig. 2D's split and merge, and the switches of Fig. 7 read as
//! the paper reads them (A's abrupt change and the state after it, B's frequency
//! interpolation, C's first period 2, D's first chaos with its Lyapunov exponent and return
//! map, the down-sweep), each beside the paper's value with every seed's value, the median
//! and range, and the seeds that meet the target. Robustness matters more than one lucky
//! seed, so `pamrc experiment all` reruns the experiments behind these figures at the other
//! seeds of [`DEFAULT_SEEDS`] and reports them in `summary.md`.

use std::collections::BTreeMap;

use serde_json::{json, Value};

/// Seeds the figures are reported over (the 7–11).
pub const DEFAULT_SEEDS: [u64; 5] = [7, 8, 9, 10, 11];

/// The experiments the figures come from.
pub const EXPERIMENTS: [&str; 6] = [
    "ipc-table",
    "bifurcation-open",
    "bifurcation-closed-a",
    "bifurcation-closed-b",
    "bifurcation-closed-c",
    "bifurcation-closed-d",
];

/// What a figure's value is and how its target is judged.
#[derive(Debug, Clone, Copy)]
pub enum Target {
    /// A number and whether it meets the target.
    Number(fn(f64) -> bool),
    /// A number reported beside the paper, no target.
    Reported,
    /// A yes/no that must be yes.
    Yes,
    /// A yes/no reported.
    YesNo,
    /// A word (e.g. the state after A's switch).
    Text,
}

/// One figure: where it is read from and what the paper found.
#[derive(Debug, Clone, Copy)]
pub struct Figure {
    /// Short name (the key in `results.json`'s `fidelity`).
    pub key: &'static str,
    /// The row's label.
    pub label: &'static str,
    /// The experiment whose `results.json` holds it.
    pub experiment: &'static str,
    /// The JSON path in that document.
    pub path: &'static [&'static str],
    /// The paper's value, in words.
    pub paper: &'static str,
    /// The target, in words.
    pub target: &'static str,
    /// How it is judged.
    pub judge: Target,
}

fn within(x: f64, paper: f64, tol: f64) -> bool {
    (x - paper).abs() <= tol
}

/// Every figure of issues 17 and 25, in the order of the table: Table 1, Fig. 2D, then the
/// closed-loop targets of issue 25 (each switch by the paper's reading of its experiment,
/// [`pamrc_core::reservoir::switch`]), then what is reported beside them.
pub const FIGURES: [Figure; 27] = [
    Figure {
        key: "ipc_all",
        label: "IPC, all 20 variables",
        experiment: "ipc-table",
        path: &["table", "all", "total"],
        paper: "9.861",
        target: "≥ 9.0",
        judge: Target::Number(|x| x >= 9.0),
    },
    Figure {
        key: "ipc_pressure",
        label: "IPC, pressure",
        experiment: "ipc-table",
        path: &["table", "pressure", "total"],
        paper: "0.993",
        target: "±0.03",
        judge: Target::Number(|x| within(x, 0.993, 0.03)),
    },
    Figure {
        key: "ipc_length",
        label: "IPC, length",
        experiment: "ipc-table",
        path: &["table", "length", "total"],
        paper: "0.975",
        target: "±0.03",
        judge: Target::Number(|x| within(x, 0.975, 0.03)),
    },
    Figure {
        key: "ipc_resistance",
        label: "IPC, resistance",
        experiment: "ipc-table",
        path: &["table", "resistance", "total"],
        paper: "0.943",
        target: "±0.03",
        judge: Target::Number(|x| within(x, 0.943, 0.03)),
    },
    Figure {
        key: "ipc_load",
        label: "IPC, load",
        experiment: "ipc-table",
        path: &["table", "load", "total"],
        paper: "0.0037",
        target: "±0.03",
        judge: Target::Number(|x| within(x, 0.0037, 0.03)),
    },
    Figure {
        key: "open_split_n",
        label: "Fig. 2D: minima split (N)",
        experiment: "bifurcation-open",
        path: &["split_load_n"],
        paper: "160",
        target: "±15 N",
        judge: Target::Number(|x| within(x, 160.0, 15.0)),
    },
    Figure {
        key: "open_merge_n",
        label: "Fig. 2D: minima merge (N)",
        experiment: "bifurcation-open",
        path: &["merge_load_n"],
        paper: "220",
        target: "±15 N",
        judge: Target::Number(|x| within(x, 220.0, 15.0)),
    },
    Figure {
        key: "a_switch_n",
        label: "A: first abrupt change between neighbouring loads (N)",
        experiment: "bifurcation-closed-a",
        path: &["paper_switch_load_n"],
        paper: "200",
        target: "±15 N",
        judge: Target::Number(|x| within(x, 200.0, 15.0)),
    },
    Figure {
        key: "a_after",
        label: "A: state after the switch",
        experiment: "bifurcation-closed-a",
        path: &["readings", "after_state"],
        paper: "nearly static",
        target: "reported",
        judge: Target::Text,
    },
    Figure {
        key: "a_drift_period",
        label: "A: period drift before the switch (%)",
        experiment: "bifurcation-closed-a",
        path: &["readings", "drift", "period_change"],
        paper: "continuous change",
        target: "reported",
        judge: Target::Reported,
    },
    Figure {
        key: "a_drift_amplitude",
        label: "A: amplitude drift before the switch (%)",
        experiment: "bifurcation-closed-a",
        path: &["readings", "drift", "amplitude_change"],
        paper: "continuous change",
        target: "reported",
        judge: Target::Reported,
    },
    Figure {
        key: "b_r2",
        label: "B: R² of frequency vs load (sustained windows)",
        experiment: "bifurcation-closed-b",
        path: &["interpolation", "frequency_r2"],
        paper: "≈ 1 (linear)",
        target: "≥ 0.9",
        judge: Target::Number(|x| x >= 0.9),
    },
    Figure {
        key: "b_monotonic",
        label: "B: frequency monotone in the load",
        experiment: "bifurcation-closed-b",
        path: &["interpolation", "monotonic"],
        paper: "yes",
        target: "yes",
        judge: Target::Yes,
    },
    Figure {
        key: "b_sustained_250",
        label: "B: 250 N cycle sustained (≥ 50 % of trained)",
        experiment: "bifurcation-closed-b",
        path: &["interpolation", "sustained_at_last_load"],
        paper: "yes",
        target: "yes",
        judge: Target::Yes,
    },
    Figure {
        key: "c_switch_n",
        label: "C: first period-2 window (N)",
        experiment: "bifurcation-closed-c",
        path: &["paper_switch_load_n"],
        paper: "170",
        target: "±15 N",
        judge: Target::Number(|x| within(x, 170.0, 15.0)),
    },
    Figure {
        key: "c_intermittent",
        label: "C: period 2 intermittent",
        experiment: "bifurcation-closed-c",
        path: &["readings", "intermittent"],
        paper: "yes",
        target: "reported",
        judge: Target::YesNo,
    },
    Figure {
        key: "d_switch_n",
        label: "D: first chaotic window after period 4 (N)",
        experiment: "bifurcation-closed-d",
        path: &["paper_switch_load_n"],
        paper: "200",
        target: "±15 N",
        judge: Target::Number(|x| within(x, 200.0, 15.0)),
    },
    Figure {
        key: "d_lyapunov",
        label: "D: largest Lyapunov exponent there (per step)",
        experiment: "bifurcation-closed-d",
        path: &["readings", "chaos", "lyapunov", "per_step"],
        paper: "chaos",
        target: "> 0",
        judge: Target::Number(|x| x > 0.0),
    },
    Figure {
        key: "d_cubic",
        label: "D: return map cubic-like",
        experiment: "bifurcation-closed-d",
        path: &["readings", "chaos", "return_map", "cubic_like"],
        paper: "yes",
        target: "reported",
        judge: Target::YesNo,
    },
    Figure {
        key: "d_near_fixed_point",
        label: "D: share of points near the unstable fixed point (uniform 0.10)",
        experiment: "bifurcation-closed-d",
        path: &["readings", "chaos", "return_map", "near_fixed_point_share"],
        paper: "a hole",
        target: "reported",
        judge: Target::Reported,
    },
    Figure {
        key: "a_down_n",
        label: "A: switch on the down-sweep (N)",
        experiment: "bifurcation-closed-a",
        path: &["down_sweep", "paper_switch_load_n"],
        paper: "—",
        target: "reported",
        judge: Target::Reported,
    },
    Figure {
        key: "c_down_n",
        label: "C: switch on the down-sweep (N)",
        experiment: "bifurcation-closed-c",
        path: &["down_sweep", "paper_switch_load_n"],
        paper: "—",
        target: "reported",
        judge: Target::Reported,
    },
    Figure {
        key: "d_down_n",
        label: "D: switch on the down-sweep (N)",
        experiment: "bifurcation-closed-d",
        path: &["down_sweep", "paper_switch_load_n"],
        paper: "—",
        target: "reported",
        judge: Target::Reported,
    },
    Figure {
        key: "a_lambda",
        label: "A: λ' per row by the rule",
        experiment: "bifurcation-closed-a",
        path: &["training", "lambda_per_row"],
        paper: "not stated",
        target: "reported",
        judge: Target::Reported,
    },
    Figure {
        key: "b_lambda",
        label: "B: λ' per row by the rule",
        experiment: "bifurcation-closed-b",
        path: &["training", "lambda_per_row"],
        paper: "not stated",
        target: "reported",
        judge: Target::Reported,
    },
    Figure {
        key: "c_lambda",
        label: "C: λ' per row by the rule",
        experiment: "bifurcation-closed-c",
        path: &["training", "lambda_per_row"],
        paper: "not stated",
        target: "reported",
        judge: Target::Reported,
    },
    Figure {
        key: "d_lambda",
        label: "D: λ' per row by the rule",
        experiment: "bifurcation-closed-d",
        path: &["training", "lambda_per_row"],
        paper: "not stated",
        target: "reported",
        judge: Target::Reported,
    },
];

fn at<'v>(v: &'v Value, path: &[&str]) -> &'v Value {
    path.iter().fold(v, |cur, k| &cur[*k])
}

/// Median and range of the finite values.
pub fn median_range(values: &[f64]) -> Option<(f64, f64, f64)> {
    let mut v: Vec<f64> = values.iter().copied().filter(|x| x.is_finite()).collect();
    if v.is_empty() {
        return None;
    }
    v.sort_by(f64::total_cmp);
    let n = v.len();
    let median = if n % 2 == 1 {
        v[n / 2]
    } else {
        0.5 * (v[n / 2 - 1] + v[n / 2])
    };
    Some((median, v[0], v[n - 1]))
}

fn fmt(x: f64) -> String {
    if x.abs() >= 10.0 {
        format!("{x:.0}")
    } else if x != 0.0 && x.abs() < 1e-3 {
        format!("{x:.0e}")
    } else {
        format!("{x:.3}")
    }
}

/// A cell of the table: the value at one seed, in words.
fn cell(f: &Figure, v: &Value) -> String {
    let pct = f.key.starts_with("a_drift");
    match (f.judge, v) {
        (_, Value::Null) => "none".to_string(),
        (Target::Yes | Target::YesNo, Value::Bool(b)) => (if *b { "yes" } else { "no" }).to_string(),
        (_, Value::String(s)) => s.clone(),
        (_, v) => v.as_f64().map_or_else(
            || v.to_string(),
            |x| if pct { format!("{:+.1}", 100.0 * x) } else { fmt(x) },
        ),
    }
}

fn met_at(f: &Figure, v: &Value) -> Option<bool> {
    match f.judge {
        Target::Number(ok) => Some(v.as_f64().is_some_and(ok)),
        Target::Yes => Some(v.as_bool() == Some(true)),
        Target::Reported | Target::YesNo | Target::Text => None,
    }
}

/// The figures of each seed's results (seed → experiment → `results.json`): the
/// `fidelity` document for `results.json` and the markdown table for `summary.md`.
pub fn report(per_seed: &BTreeMap<u64, BTreeMap<String, Value>>) -> (Value, String) {
    let seeds: Vec<u64> = per_seed.keys().copied().collect();
    let mut doc = serde_json::Map::new();
    let mut md = format!(
        "## Fidelity figures and the targets over seeds {} (issues 17 and 25)\n\n\
         Each figure at every seed; median and range over the seeds; **met** counts the seeds \
         that meet the target. Each closed-loop switch is read by its experiment's rule \
         (`pamrc_core::reservoir::switch`, the paper's sentence quoted there and in each \
         experiment's section); \"none\" means no switch up to 250 N. The readout's λ comes \
         from the λ rule (`pamrc_experiments::lambda_rule`), the same for A–D.\n\n\
         | figure | paper | target | {} | median (range) | met |\n|---|---|---|{}---|---|\n",
        seeds.iter().map(u64::to_string).collect::<Vec<_>>().join(", "),
        seeds
            .iter()
            .map(|s| format!("seed {s}"))
            .collect::<Vec<_>>()
            .join(" | "),
        "---|".repeat(seeds.len())
    );
    for f in &FIGURES {
        let values: Vec<Value> = per_seed
            .values()
            .map(|runs| runs.get(f.experiment).map_or(Value::Null, |v| at(v, f.path).clone()))
            .collect();
        let numbers: Vec<f64> = values.iter().filter_map(Value::as_f64).collect();
        let stats = if matches!(f.judge, Target::Number(_) | Target::Reported) {
            median_range(&numbers)
        } else {
            None
        };
        let mets: Vec<Option<bool>> = values.iter().map(|v| met_at(f, v)).collect();
        let met = mets.iter().filter(|m| **m == Some(true)).count();
        let judged = mets.iter().any(Option::is_some);
        let pct = f.key.starts_with("a_drift");
        let show = |x: f64| if pct { format!("{:+.1}", 100.0 * x) } else { fmt(x) };
        let summary_cell = match (stats, f.judge) {
            (Some((m, lo, hi)), _) if lo == hi => show(m),
            (Some((m, lo, hi)), _) => format!("{} ({}–{})", show(m), show(lo), show(hi)),
            (None, Target::Yes | Target::YesNo) => format!(
                "{}/{} yes",
                values.iter().filter(|v| v.as_bool() == Some(true)).count(),
                seeds.len()
            ),
            _ => "—".to_string(),
        };
        md.push_str(&format!(
            "| {} | {} | {} | {} | {} | {} |\n",
            f.label,
            f.paper,
            f.target,
            values.iter().map(|v| cell(f, v)).collect::<Vec<_>>().join(" | "),
            summary_cell,
            if judged {
                format!("{met}/{}", seeds.len())
            } else {
                "—".to_string()
            }
        ));
        doc.insert(
            f.key.to_string(),
            json!({
                "label": f.label,
                "paper": f.paper,
                "target": f.target,
                "values": values,
                "met_per_seed": mets,
                "median": stats.map(|s| s.0),
                "min": stats.map(|s| s.1),
                "max": stats.map(|s| s.2),
                "met": if judged { json!(met) } else { json!(null) },
            }),
        );
    }
    md.push('\n');
    doc.insert("seeds".into(), json!(seeds));
    md.push_str(CALIBRATION_RECORD);
    (Value::Object(doc), md)
}

/// How the default set `paper-v2` was calibrated to the open-loop figures, and what each
/// change did (issue 17 asks for it beside the figures): measured once at seed 7 with
/// `pamrc experiment ipc-table / bifurcation-open / length-emulation / bifurcation-closed-*`
/// when the set was made, not rerun by `experiment all`. `pam::sets::paper_v2` has the
/// reasons per value.
pub const CALIBRATION_RECORD: &str = "\
### How paper-v2 was calibrated (recorded when it was made, seed 7; not rerun here)

Only open-loop figures (Table 1, Fig. 2D, length emulation) chose the values; the closed-loop \
switching loads are consequences. Each row is a change from paper-v1 with the resistance drift.

| change | IPC all | IPC R | IPC length | Fig. 2D (N) | note |
|---|---|---|---|---|---|
| none | 7.07 | 0.980 | 0.953 | 155 / 225 | A 170, C 175, D 195 N |
| every noise source off | 12.13 | 0.988 | 0.977 | — | the deficit is noise, not dynamics (P₂(u_n) 0.65) |
| one noise off: pressure / length / load cell / resistance / ξ / drift | 7.80 / 7.68 / 7.10 / 8.00 / 7.21 / 7.47 | ≈ 0.98 | 0.953 (ξ off: 0.976) | — | each sensor's noise costs 0.6–0.9 |
| noise 1 kPa, 10 µm, 0.1 Ω; σ_ξ 1 N | 8.20 | 0.984 | 0.971 | 155 / 225 | A 125, C 135, D 195 N |
| + slower valve τ± 0.05 / 0.2 s | 6.74 | 0.976 | 0.964 | 160 / 225 | a slower valve low-pass filters the command |
| + faster valve τ± 0.02 / 0.08 s | 8.86 | 0.990 | 0.978 | 150 / 225 | P₁(u_{n−2}) 0.56 → 0.65 |
| + wall compression k_p 0, slow gain γ_s 0.6 | 9.09 | 0.967 | 0.978 | 105 / 115 | the minima no longer split at l₀ |
| + k_p 0.02, l_n 96 mm, γ_s 0.6 | 9.00 | 0.971 | 0.977 | 160 / 220 | length emulation: PRC 0.0345 > ESN 0.033 (check fails) |
| same with γ_s 1.0 | 9.11 | 0.970 | 0.977 | 160 / 220 | PRC 0.044 > ESN; A 155, C 130, D 185 N |
| **paper-v2**: k_p 0.02, l_n 96 mm, γ_s 0.3, noise 0.5 kPa, 5 µm, 0.1 Ω | 9.185 | 0.971 | 0.977 | 160 / 225 | PRC 0.0155 < ESN 0.033; A 165, C 145, D 185 N |
| rate-limited valve law | — | — | — | — | logistic return-map NRMSE 0.207 > 0.15 (check fails) |

";

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn median_and_range_skip_missing_values() {
        assert_eq!(median_range(&[3.0, 1.0, 2.0]), Some((2.0, 1.0, 3.0)));
        assert_eq!(median_range(&[4.0, 1.0, f64::NAN, 2.0, 3.0]), Some((2.5, 1.0, 4.0)));
        assert_eq!(median_range(&[]), None);
    }

    #[test]
    fn the_table_reads_each_seed_and_counts_the_targets_met() {
        let run = |a: f64, ipc: f64, mono: bool| {
            let mut m = BTreeMap::new();
            m.insert("ipc-table".to_string(), json!({ "table": { "all": { "total": ipc } } }));
            m.insert(
                "bifurcation-closed-a".to_string(),
                json!({ "paper_switch_load_n": a, "readings": { "after_state": "rail oscillation" } }),
            );
            m.insert(
                "bifurcation-closed-b".to_string(),
                json!({ "interpolation": { "monotonic": mono, "frequency_r2": 0.95 } }),
            );
            m.insert(
                "bifurcation-closed-c".to_string(),
                json!({ "paper_switch_load_n": null }),
            );
            m
        };
        let mut per_seed = BTreeMap::new();
        per_seed.insert(7, run(205.0, 9.2, true));
        per_seed.insert(8, run(240.0, 8.5, false));
        per_seed.insert(9, run(190.0, 9.5, true));
        let (doc, md) = report(&per_seed);
        assert_eq!(doc["a_switch_n"]["median"], json!(205.0));
        assert_eq!(doc["a_switch_n"]["met"], json!(2));
        assert_eq!(doc["a_switch_n"]["met_per_seed"], json!([true, false, true]));
        assert_eq!(doc["ipc_all"]["met"], json!(2));
        assert_eq!(doc["c_switch_n"]["values"], json!([null, null, null]));
        assert_eq!(doc["b_monotonic"]["met"], json!(2));
        assert_eq!(doc["b_r2"]["met"], json!(3));
        assert_eq!(doc["a_after"]["met"], json!(null), "reported, not judged");
        assert!(
            md.contains("| A: first abrupt change between neighbouring loads (N) | 200 | ±15 N | 205 | 240 | 190 | 205 (190–240) | 2/3 |"),
            "{md}"
        );
        assert!(
            md.contains("| rail oscillation | rail oscillation | rail oscillation |"),
            "{md}"
        );
        assert!(
            md.contains("| B: frequency monotone in the load | yes | yes | yes | no | yes | 2/3 yes | 2/3 |"),
            "{md}"
        );
        assert!(md.contains("none | none | none"), "{md}");
    }
}
