//! The twin's fidelity figures (issue 17) over several seeds: Table 1's IPC totals, Fig. 2D's
//! split and merge, and the closed-loop switching loads of Fig. 7 (A, C, D) and the period's
//! rise for B, each beside the paper's value with the seeds' median and range. Robustness
//! matters more than one lucky seed, so `pamrc experiment all` reruns the experiments behind
//! these figures at the other seeds of [`DEFAULT_SEEDS`] and reports them in `summary.md`.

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
    /// The paper's value.
    pub paper: f64,
    /// The target, in words.
    pub target: &'static str,
    /// Whether the target is met by a value.
    pub met: fn(f64) -> bool,
}

fn within(x: f64, paper: f64, tol: f64) -> bool {
    (x - paper).abs() <= tol
}

/// Every figure of issue 17, in the order of its table.
pub const FIGURES: [Figure; 10] = [
    Figure {
        key: "ipc_all",
        label: "IPC, all 20 variables",
        experiment: "ipc-table",
        path: &["table", "all", "total"],
        paper: 9.861,
        target: "≥ 9.0",
        met: |x| x >= 9.0,
    },
    Figure {
        key: "ipc_pressure",
        label: "IPC, pressure",
        experiment: "ipc-table",
        path: &["table", "pressure", "total"],
        paper: 0.993,
        target: "±0.03",
        met: |x| within(x, 0.993, 0.03),
    },
    Figure {
        key: "ipc_length",
        label: "IPC, length",
        experiment: "ipc-table",
        path: &["table", "length", "total"],
        paper: 0.975,
        target: "±0.03",
        met: |x| within(x, 0.975, 0.03),
    },
    Figure {
        key: "ipc_resistance",
        label: "IPC, resistance",
        experiment: "ipc-table",
        path: &["table", "resistance", "total"],
        paper: 0.943,
        target: "±0.03",
        met: |x| within(x, 0.943, 0.03),
    },
    Figure {
        key: "ipc_load",
        label: "IPC, load",
        experiment: "ipc-table",
        path: &["table", "load", "total"],
        paper: 0.0037,
        target: "±0.03",
        met: |x| within(x, 0.0037, 0.03),
    },
    Figure {
        key: "open_split_n",
        label: "Fig. 2D: minima split (N)",
        experiment: "bifurcation-open",
        path: &["split_load_n"],
        paper: 160.0,
        target: "holds (existing check)",
        met: |x| within(x, 160.0, 15.0),
    },
    Figure {
        key: "open_merge_n",
        label: "Fig. 2D: minima merge (N)",
        experiment: "bifurcation-open",
        path: &["merge_load_n"],
        paper: 220.0,
        target: "holds (existing check)",
        met: |x| within(x, 220.0, 15.0),
    },
    Figure {
        key: "a_switch_n",
        label: "A: limit cycle collapses (N)",
        experiment: "bifurcation-closed-a",
        path: &["switch_load_n"],
        paper: 200.0,
        target: "±15 N",
        met: |x| within(x, 200.0, 15.0),
    },
    Figure {
        key: "c_switch_n",
        label: "C: chaos → period 2 (N)",
        experiment: "bifurcation-closed-c",
        path: &["switch_load_n"],
        paper: 170.0,
        target: "±15 N",
        met: |x| within(x, 170.0, 15.0),
    },
    Figure {
        key: "d_switch_n",
        label: "D: period 4 → chaos (N)",
        experiment: "bifurcation-closed-d",
        path: &["switch_load_n"],
        paper: 200.0,
        target: "±15 N",
        met: |x| within(x, 200.0, 15.0),
    },
];

/// B's figures: the period rises monotonically with the load (a yes/no per seed) and the
/// linear R² of period against load.
pub const B_MONOTONIC_PATH: [&str; 2] = ["interpolation", "monotonic"];
/// See [`B_MONOTONIC_PATH`].
pub const B_R2_PATH: [&str; 2] = ["interpolation", "period_vs_load_linear_r2"];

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
    } else {
        format!("{x:.3}")
    }
}

/// The figures of each seed's results (seed → experiment → `results.json`): the
/// `fidelity` document for `results.json` and the markdown table for `summary.md`.
pub fn report(per_seed: &BTreeMap<u64, BTreeMap<String, Value>>) -> (Value, String) {
    let seeds: Vec<u64> = per_seed.keys().copied().collect();
    let mut doc = serde_json::Map::new();
    let mut md = format!(
        "## Fidelity figures over seeds {} (issue 17)\n\n\
         Each figure at every seed; median and range over the seeds. A switching load is the \
         first load whose attractor differs from the trained load's \
         (`pamrc_core::reservoir::regime`); \"none\" means no change up to 250 N.\n\n\
         | figure | paper | target | {} | median (range) | met at |\n|---|---|---|{}---|---|\n",
        seeds.iter().map(u64::to_string).collect::<Vec<_>>().join(", "),
        seeds
            .iter()
            .map(|s| format!("seed {s}"))
            .collect::<Vec<_>>()
            .join(" | "),
        "---|".repeat(seeds.len())
    );
    for f in &FIGURES {
        let values: Vec<Option<f64>> = per_seed
            .values()
            .map(|runs| runs.get(f.experiment).and_then(|v| at(v, f.path).as_f64()))
            .collect();
        let finite: Vec<f64> = values.iter().flatten().copied().collect();
        let stats = median_range(&finite);
        let met = finite.iter().filter(|x| (f.met)(**x)).count();
        md.push_str(&format!(
            "| {} | {} | {} | {} | {} | {met}/{} |\n",
            f.label,
            fmt(f.paper),
            f.target,
            values
                .iter()
                .map(|v| v.map_or("none".to_string(), fmt))
                .collect::<Vec<_>>()
                .join(" | "),
            stats.map_or("—".to_string(), |(m, lo, hi)| format!(
                "{} ({}–{})",
                fmt(m),
                fmt(lo),
                fmt(hi)
            )),
            seeds.len()
        ));
        doc.insert(
            f.key.to_string(),
            json!({
                "paper": f.paper,
                "target": f.target,
                "values": values,
                "median": stats.map(|s| s.0),
                "min": stats.map(|s| s.1),
                "max": stats.map(|s| s.2),
                "met": met,
            }),
        );
    }
    let mono: Vec<Option<bool>> = per_seed
        .values()
        .map(|runs| {
            runs.get("bifurcation-closed-b")
                .and_then(|v| at(v, &B_MONOTONIC_PATH).as_bool())
        })
        .collect();
    let r2: Vec<Option<f64>> = per_seed
        .values()
        .map(|runs| {
            runs.get("bifurcation-closed-b")
                .and_then(|v| at(v, &B_R2_PATH).as_f64())
        })
        .collect();
    let yes = mono.iter().filter(|m| **m == Some(true)).count();
    md.push_str(&format!(
        "| B: period rises monotonically 100–250 N | yes (1.2 → 2.4 s) | monotonic | {} | {yes}/{} seeds | {yes}/{} |\n",
        mono.iter()
            .map(|m| match m {
                Some(true) => "yes",
                Some(false) => "no",
                None => "n/a",
            })
            .collect::<Vec<_>>()
            .join(" | "),
        seeds.len(),
        seeds.len()
    ));
    let r2_finite: Vec<f64> = r2.iter().flatten().copied().collect();
    let r2_stats = median_range(&r2_finite);
    md.push_str(&format!(
        "| B: linear R² of period vs load | ≈ 1 | reported | {} | {} | — |\n\n",
        r2.iter()
            .map(|v| v.map_or("n/a".to_string(), fmt))
            .collect::<Vec<_>>()
            .join(" | "),
        r2_stats.map_or("—".to_string(), |(m, lo, hi)| format!(
            "{} ({}–{})",
            fmt(m),
            fmt(lo),
            fmt(hi)
        )),
    ));
    doc.insert(
        "b_monotonic".into(),
        json!({ "paper": "yes", "values": mono, "met": yes }),
    );
    doc.insert(
        "b_linear_r2".into(),
        json!({ "paper": 1.0, "values": r2, "median": r2_stats.map(|s| s.0), "min": r2_stats.map(|s| s.1), "max": r2_stats.map(|s| s.2) }),
    );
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
            m.insert("bifurcation-closed-a".to_string(), json!({ "switch_load_n": a }));
            m.insert(
                "bifurcation-closed-b".to_string(),
                json!({ "interpolation": { "monotonic": mono, "period_vs_load_linear_r2": 0.5 } }),
            );
            m.insert("bifurcation-closed-c".to_string(), json!({ "switch_load_n": null }));
            m
        };
        let mut per_seed = BTreeMap::new();
        per_seed.insert(7, run(205.0, 9.2, true));
        per_seed.insert(8, run(240.0, 8.5, false));
        per_seed.insert(9, run(190.0, 9.5, true));
        let (doc, md) = report(&per_seed);
        assert_eq!(doc["a_switch_n"]["median"], json!(205.0));
        assert_eq!(doc["a_switch_n"]["met"], json!(2));
        assert_eq!(doc["ipc_all"]["met"], json!(2));
        assert_eq!(doc["c_switch_n"]["values"], json!([null, null, null]));
        assert_eq!(doc["b_monotonic"]["met"], json!(2));
        assert!(
            md.contains("| A: limit cycle collapses (N) | 200 | ±15 N | 205 | 240 | 190 | 205 (190–240) | 2/3 |"),
            "{md}"
        );
        assert!(md.contains("none | none | none"), "{md}");
    }
}
