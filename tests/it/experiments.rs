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
