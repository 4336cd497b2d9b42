//! The acceptance checks of the twin issue, on the real binary in release mode with seed 7.

use super::util::{experiment, f64_at};

#[test]
fn bifurcation_open_splits_and_merges_near_the_paper() {
    let dir = tempfile::tempdir().unwrap();
    let r = experiment("bifurcation-open", dir.path());
    let split = f64_at(&r, &["split_load_n"]);
    let merge = f64_at(&r, &["merge_load_n"]);
    assert!((150.0..=170.0).contains(&split), "split at {split} N (paper 160)");
    assert!((210.0..=230.0).contains(&merge), "merge at {merge} N (paper 220)");
    assert_eq!(r["loads_n"].as_array().unwrap().len(), 31);
    // Provenance: the twin's parameters as run, in full.
    assert_eq!(f64_at(&r, &["params", "tau_s"]), 0.1);
    assert_eq!(r["params"]["valve"], "orifice", "{}", r["params"]);
    for f in [
        "bifurcation.png",
        "length_map.png",
        "timeseries.png",
        "length_resistance.png",
        "summary.md",
    ] {
        assert!(dir.path().join(f).exists(), "{f} missing");
    }
}

#[test]
fn length_emulation_keeps_the_papers_order() {
    let dir = tempfile::tempdir().unwrap();
    let r = experiment("length-emulation", dir.path());
    let n = |k: &str| f64_at(&r, &["nmse", k]);
    let (with, without, esn, phys) = (n("prc_with_load"), n("prc_without_load"), n("esn"), n("physical_model"));
    assert!(
        0.0 < with && with <= without && without < esn && esn < phys && phys < 1.0,
        "{with} {without} {esn} {phys}"
    );
    let sweep = &r["train_size_sweep"];
    let sizes: Vec<u64> = sweep["n_train"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_u64().unwrap())
        .collect();
    assert_eq!(sizes.first(), Some(&100));
    assert_eq!(sizes.last(), Some(&10_000));
    assert!(sizes.windows(2).all(|w| w[0] < w[1]));
    let prc: Vec<f64> = sweep["prc"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_f64().unwrap())
        .collect();
    let big: Vec<f64> = sweep["esn600"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_f64().unwrap())
        .collect();
    assert!(
        prc[0] <= 2.0 * prc[prc.len() - 1],
        "PRC at 100: {} vs 10000: {}",
        prc[0],
        prc[prc.len() - 1]
    );
    assert!(
        big[0] >= 2.0 * big[big.len() - 1],
        "ESN-600 at 100: {} vs 10000: {}",
        big[0],
        big[big.len() - 1]
    );
}

#[test]
fn embed_sine_holds_its_period_and_returns() {
    let dir = tempfile::tempdir().unwrap();
    let r = experiment("embed-sine", dir.path());
    let period = f64_at(&r, &["closed_loop", "dominant_period_s"]);
    assert!((period - 1.2).abs() <= 0.06, "closed-loop period {period} s");
    for variant in ["zero", "random"] {
        let p = f64_at(&r, &["robustness", variant, "dominant_period_s"]);
        assert!((p - 1.2).abs() <= 0.06, "{variant}: period {p} s");
        assert!(
            r["robustness"][variant]["steps_to_return"].is_u64(),
            "{variant} never returned: {}",
            r["robustness"][variant]
        );
    }
}

#[test]
fn embed_logistic_is_aperiodic_on_the_map() {
    let dir = tempfile::tempdir().unwrap();
    let r = experiment("embed-logistic", dir.path());
    let nrmse = f64_at(&r, &["closed_loop", "return_map_nrmse"]);
    let distinct = f64_at(&r, &["closed_loop", "distinct_values"]);
    assert!(distinct >= 100.0, "{distinct} distinct values");
    assert!(nrmse <= 0.15, "return-map NRMSE {nrmse}");
}

#[test]
fn ipc_table_meets_the_paper_bounds() {
    let dir = tempfile::tempdir().unwrap();
    let r = experiment("ipc-table", dir.path());
    let total = |set: &str| f64_at(&r, &["table", set, "total"]);
    assert!(total("pressure") >= 0.98, "pressure {}", total("pressure"));
    assert!(total("load") <= 0.02, "load {}", total("load"));
    for set in ["length", "resistance"] {
        assert!((0.90..=1.0).contains(&total(set)), "{set} {}", total(set));
    }
    assert!(total("all") >= 6.0, "all {}", total("all"));
    for name in [
        "P1(u_n)",
        "P1(u_n-1)",
        "P1(u_n-2)",
        "P2(u_n)",
        "P1(u_n)P1(u_n-1)",
        "P2(u_n)P1(u_n-1)",
    ] {
        assert!(r["table"]["all"][name].is_f64(), "{name} missing");
    }
    let summary = std::fs::read_to_string(dir.path().join("summary.md")).unwrap();
    assert!(summary.contains("9.861"), "summary.md shows the paper's Table 1");
}

#[test]
fn the_arm_experiments_write_their_results_and_figures() {
    // Issue 16: each writes results.json and its figures. The checks are what the runs must
    // show to be meaningful at all (a moving joint, a spectrum per reservoir), not targets.
    let dir = tempfile::tempdir().unwrap();
    let lc = experiment("arm-limit-cycle", &dir.path().join("lc"));
    for f in ["timeseries.png", "attractor.png", "spectrum.png", "summary.md"] {
        assert!(dir.path().join("lc").join(f).exists(), "{f}");
    }
    assert!(
        f64_at(&lc, &["target", "angle_amplitude_rad"]) > 0.05,
        "the teacher-forced joint swings"
    );
    assert!(f64_at(&lc, &["closed_loop", "angle_amplitude_rad"]).is_finite());
    let ro = experiment("arm-rossler", &dir.path().join("ro"));
    for f in ["spectra.png", "attractors.png", "timeseries.png"] {
        assert!(dir.path().join("ro").join(f).exists(), "{f}");
    }
    let rows = ro["reservoirs"].as_array().unwrap();
    assert_eq!(
        rows.iter().map(|r| r["muscles"].as_u64().unwrap()).collect::<Vec<_>>(),
        vec![1, 2, 3, 2]
    );
    assert!(rows
        .iter()
        .all(|r| r["peaks"].as_array().is_some_and(|p| !p.is_empty())));
    let bi = experiment("arm-bifurcation", &dir.path().join("bi"));
    assert!(dir.path().join("bi").join("bifurcation.png").exists());
    assert_eq!(bi["windows"].as_array().unwrap().len(), 31);
}

/// Runs `pamrc experiment NAME --seed 7 --out DIR EXTRA...` and returns its results.json.
fn experiment_with(name: &str, dir: &std::path::Path, extra: &[&str]) -> serde_json::Value {
    let mut args = vec!["experiment", name, "--out", dir.to_str().unwrap(), "--seed", "7"];
    args.extend_from_slice(extra);
    let out = super::util::run(&args);
    assert!(
        out.status.success(),
        "{name} {extra:?} failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_str(&std::fs::read_to_string(dir.join("results.json")).unwrap()).unwrap()
}

fn strings(v: &serde_json::Value) -> Vec<String> {
    v.as_array()
        .unwrap()
        .iter()
        .map(|x| x.as_str().unwrap().to_string())
        .collect()
}

fn numbers(v: &serde_json::Value) -> Vec<f64> {
    v.as_array().unwrap().iter().map(|x| x.as_f64().unwrap()).collect()
}

/// Issue 25 on short runs (4 windows, two λ candidates): each protocol's switch is its own
/// rule's reading of the windows it wrote, the λ rule's choice is the one the rule says, the
/// down-sweep runs the loads backwards, and every setting is in results.json.
#[test]
fn the_closed_loop_switches_are_read_by_each_experiments_rule() {
    let dir = tempfile::tempdir().unwrap();
    let sweep = ["--sweep", "100:250:50", "--lambda-candidates", "1e-6,1e-2"];
    // A: the λ rule, the abrupt-change rule and its drift, the down-sweep.
    let a = experiment_with("bifurcation-closed-a", &dir.path().join("a"), &sweep);
    assert_eq!(a["rule"], "abrupt_change");
    assert_eq!(numbers(&a["loads_n"]), vec![100.0, 150.0, 200.0, 250.0]);
    assert_eq!(numbers(&a["down_sweep"]["loads_n"]), vec![250.0, 200.0, 150.0, 100.0]);
    assert_eq!(a["down_sweep"]["regime"].as_array().unwrap().len(), 4);
    let t = &a["training"];
    assert_eq!(t["lambda_setting"], "rule");
    assert_eq!(
        strings(&a["settings"]["sensors"]),
        ["pressure", "length", "load", "resistance"]
    );
    let cands = t["lambda_choice"]["candidates"].as_array().unwrap();
    assert_eq!(cands.len(), 2);
    let held: Vec<&serde_json::Value> = cands.iter().filter(|c| c["held"] == true).collect();
    let pool = if held.is_empty() { cands.iter().collect() } else { held };
    let best = pool
        .iter()
        .min_by(|x, y| {
            let s = |c: &serde_json::Value| c["validation_nmse"].as_f64().unwrap_or(f64::INFINITY);
            s(x).total_cmp(&s(y))
        })
        .unwrap();
    assert_eq!(t["lambda_per_row"], best["per_row"], "the rule's pick: {cands:?}");
    assert_eq!(
        t["lambda_choice"]["held"],
        serde_json::json!(!pool.is_empty() && best["held"] == true)
    );
    // λ = λ'·N on the 4000 training rows.
    assert_eq!(f64_at(t, &["lambda"]), f64_at(t, &["lambda_per_row"]) * 4000.0);
    for c in cands {
        assert_eq!(c["holds"].as_array().unwrap().len(), 1, "one trained load");
        assert_eq!(c["holds"][0]["load_n"], 100.0);
    }
    let ps = &a["paper_switch"];
    assert_eq!(ps["rule"], "abrupt_change");
    assert_eq!(ps["load_n"], a["paper_switch_load_n"]);
    let drift = &a["readings"]["drift"];
    assert_eq!(drift["from_n"], 100.0);
    match ps["load_n"].as_f64() {
        Some(f) => {
            assert!(f > 100.0 && f64_at(drift, &["to_n"]) == f - 50.0, "{ps}");
            assert!(a["readings"]["after_state"].is_string());
        }
        None => assert_eq!(drift["to_n"], 250.0),
    }
    assert!(dir.path().join("a").join("bifurcation.png").exists());
    let md = std::fs::read_to_string(dir.path().join("a").join("summary.md")).unwrap();
    assert!(
        md.contains("`abrupt_change`") && md.contains("readout: sensors"),
        "{md}"
    );

    // C, pressure and resistance alone, λ' by hand: the first period-2 window after the
    // trained one, recomputed from the regimes it wrote.
    let c = experiment_with(
        "bifurcation-closed-c",
        &dir.path().join("c"),
        &[
            "--sweep",
            "100:250:50",
            "--sensors",
            "pressure+resistance",
            "--lambda-per-row",
            "1e-3",
        ],
    );
    assert_eq!(strings(&c["settings"]["sensors"]), ["pressure", "resistance"]);
    assert_eq!(c["settings"]["sensor_set"], "pressure+resistance");
    assert_eq!(c["training"]["lambda_setting"], "per_row");
    assert_eq!(c["training"]["lambda_per_row"], 1e-3);
    assert!(c["training"]["lambda_choice"].is_null());
    let regimes = strings(&c["regime"]);
    let loads = numbers(&c["loads_n"]);
    let first_p2 = (1..regimes.len())
        .find(|&i| regimes[i] == "periodic:2")
        .map(|i| loads[i]);
    assert_eq!(c["paper_switch_load_n"].as_f64(), first_p2, "{regimes:?}");
    assert!(c["readings"]["intermittent"].is_boolean());
    assert_eq!(c["lyapunov_per_step"].as_array().unwrap().len(), 4);

    // D, λ absolute and no down-sweep: the first chaotic window after the first period-4 one,
    // and when there is one, its Lyapunov exponent and return map.
    let d = experiment_with(
        "bifurcation-closed-d",
        &dir.path().join("d"),
        &["--sweep", "100:250:50", "--lambda-abs", "1e-4", "--no-down-sweep"],
    );
    assert!(d["down_sweep"].is_null());
    assert_eq!(d["training"]["lambda"], 1e-4);
    assert!(d["training"]["lambda_per_row"].is_null());
    let regimes = strings(&d["regime"]);
    let loads = numbers(&d["loads_n"]);
    let expected = regimes
        .iter()
        .position(|r| r == "periodic:4")
        .and_then(|p| (p + 1..regimes.len()).find(|&i| regimes[i] == "chaotic"))
        .map(|i| loads[i]);
    assert_eq!(d["paper_switch_load_n"].as_f64(), expected, "{regimes:?}");
    let chaos = &d["readings"]["chaos"];
    if let Some(i) = expected.and_then(|f| loads.iter().position(|x| *x == f)) {
        assert_eq!(chaos["lyapunov"]["per_step"], d["lyapunov_per_step"][i]);
        assert!(chaos["return_map"]["cubic_r2"].is_f64());
    } else {
        assert!(chaos.is_null());
    }
}

#[test]
fn b_reads_frequency_and_the_sustained_cycles() {
    let dir = tempfile::tempdir().unwrap();
    let b = experiment_with(
        "bifurcation-closed-b",
        dir.path(),
        &["--sweep", "100:250:50", "--lambda-per-row", "1e-2", "--no-down-sweep"],
    );
    assert_eq!(b["rule"], "frequency_interpolation");
    // λ' on both blocks' 8000 rows.
    assert_eq!(f64_at(&b, &["training", "lambda"]), 1e-2 * 8000.0);
    let i = &b["interpolation"];
    let sustained: Vec<bool> = i["sustained"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_bool().unwrap())
        .collect();
    let amps: Vec<f64> = b["attractors"]
        .as_array()
        .unwrap()
        .iter()
        .map(|a| a["amplitude_mpa"].as_f64().unwrap())
        .collect();
    let trained = f64_at(i, &["trained_amplitude_mpa"]);
    for (k, (s, a)) in sustained.iter().zip(&amps).enumerate() {
        let static_ = b["regime"][k] == "static";
        assert_eq!(*s, !static_ && *a >= 0.5 * trained, "window {k}: {a} vs {trained}");
    }
    assert_eq!(i["sustained_at_last_load"], serde_json::json!(sustained[3]));
    let unsustained = numbers(&i["unsustained_loads_n"]);
    assert_eq!(unsustained.len(), sustained.iter().filter(|s| !**s).count());
    for (k, f) in i["frequency_hz"].as_array().unwrap().iter().enumerate() {
        if sustained[k] {
            let p = f64_at(&b["attractors"][k], &["period_s"]);
            assert!((f.as_f64().unwrap() - 1.0 / p).abs() < 1e-12);
        } else {
            assert!(f.is_null());
        }
    }
}

#[test]
fn the_sensitivity_grid_and_the_both_sides_embedding_write_their_rows() {
    let dir = tempfile::tempdir().unwrap();
    let s = experiment_with(
        "bifurcation-sensitivity",
        &dir.path().join("s"),
        &[
            "--sweep",
            "100:250:75",
            "--grid-seeds",
            "7",
            "--grid-sensors",
            "all,pressure+resistance",
            "--grid-lambdas",
            "1e-6,1e-2",
            "--grid-protocols",
            "A,D",
            "--lambda-candidates",
            "1e-6,1e-2",
        ],
    );
    let cells = s["cells"].as_array().unwrap();
    assert_eq!(cells.len(), 2 * 2 * 2, "protocols × sensor sets × λ'");
    assert_eq!(s["rule_picks"].as_array().unwrap().len(), 2 * 2);
    for c in cells {
        assert!(c["error"].is_null() || c["switch_load_n"].is_null());
        assert!([1e-6, 1e-2].contains(&c["lambda_per_row"].as_f64().unwrap()));
    }
    for p in s["rule_picks"].as_array().unwrap() {
        assert!([1e-6, 1e-2].contains(&p["lambda_per_row"].as_f64().unwrap()));
    }
    // The cell at a seed and λ' is the experiment's run at that seed and λ' (same muscle).
    let a = experiment_with(
        "bifurcation-closed-a",
        &dir.path().join("a"),
        &["--sweep", "100:250:75", "--lambda-per-row", "1e-2", "--no-down-sweep"],
    );
    let cell = cells
        .iter()
        .find(|c| c["protocol"] == "A" && c["sensors"] == "all" && c["lambda_per_row"] == 1e-2)
        .unwrap();
    assert_eq!(cell["switch_load_n"], a["paper_switch_load_n"]);
    assert_eq!(cell["first_change_load_n"], a["switch_load_n"]);
    assert!(dir.path().join("s").join("sensitivity.png").exists());
    let md = std::fs::read_to_string(dir.path().join("s").join("summary.md")).unwrap();
    assert!(md.contains("| sensors |") && md.contains("pressure+resistance"), "{md}");

    // Fig. S6: two trained loads, both checked by the λ rule.
    let b = experiment_with(
        "embed-both-sides",
        &dir.path().join("b"),
        &[
            "--sweep",
            "100:250:150",
            "--lambda-candidates",
            "1e-4,1e-2",
            "--no-down-sweep",
        ],
    );
    let c = &b["training"]["lambda_choice"]["candidates"][0];
    let loads: Vec<f64> = c["holds"]
        .as_array()
        .unwrap()
        .iter()
        .map(|h| h["load_n"].as_f64().unwrap())
        .collect();
    assert_eq!(loads, vec![250.0, 100.0]);
    assert_eq!(c["holds"][0]["target"]["regime"], "periodic:4");
    assert_eq!(c["holds"][1]["target"]["regime"], "chaotic");
    assert!(b["readings"]["both"].is_boolean());
}

#[test]
fn sensor_responses_describe_fig_1c() {
    let dir = tempfile::tempdir().unwrap();
    let r = experiment("sensor-responses", dir.path());
    let s = &r["sensors"];
    // The paper's words as checks: pressure follows the command, the load barely does,
    // length and resistance loop against it.
    assert!(f64_at(s, &["pressure", "correlation_with_command"]) > 0.9, "{s}");
    assert!(f64_at(s, &["load", "correlation_with_command"]).abs() < 0.5, "{s}");
    for name in ["length", "resistance"] {
        assert!(f64_at(s, &[name, "loop_area"]).abs() > 0.01, "{name}: {s}");
    }
    assert!(dir.path().join("sensor_responses.png").exists());
}
