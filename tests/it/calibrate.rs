//! `pamrc calibrate` end to end (issue 17): a real `pamrc serve` process whose simulated rig
//! is a twin with perturbed valve lags records a random staircase; the recording, exported
//! through the API as Parquet, is calibrated by the binary from the default parameters, and
//! the output directory holds the fitted parameters (nearer the rig's), the per-sensor NMSE
//! before and after, the figures and the sensitivities.

use std::time::Duration;

use pamrc_client::{phase, signal, Client, SessionOptions};
use pamrc_core::pam::PamParams;

use super::util::{run, ServerProcess};

/// The rig's valve lags, as factors of the defaults.
const FILL_FACTOR: f64 = 1.3;
const EXHAUST_FACTOR: f64 = 0.75;
/// Steps recorded.
const STEPS: u64 = 1200;

#[test]
fn calibrate_fits_a_recording_made_by_pamrc_serve() {
    let dir = tempfile::tempdir().unwrap();
    let defaults = PamParams::default();
    let mut rig = defaults.clone();
    rig.fill_tau_s *= FILL_FACTOR;
    rig.exhaust_tau_s *= EXHAUST_FACTOR;
    let rig_params = dir.path().join("rig.json");
    std::fs::write(&rig_params, serde_json::to_string(&rig).unwrap()).unwrap();
    let server = ServerProcess::start(&["--sim", "1", "--params", rig_params.to_str().unwrap()]);
    let runtime = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()
        .unwrap();
    let parquet = dir.path().join("rig.parquet");
    runtime.block_on(async {
        let client = Client::connect(&server.url(), "lab").await.unwrap();
        let s = client
            .create_session(SessionOptions::new(&["sim-0"]).reset(3, 0.1, 100.0).record(true))
            .await
            .unwrap();
        tokio::time::timeout(
            Duration::from_secs(120),
            s.run(vec![phase::washout(signal::uniform(0.1, 0.5, 4), STEPS)], true),
        )
        .await
        .expect("the phase ends in time")
        .unwrap();
        let id = s.refresh().await.unwrap().recording_id;
        s.delete().await.unwrap();
        let bytes = tokio::time::timeout(Duration::from_secs(60), client.export_recording(&id))
            .await
            .expect("the export in time")
            .unwrap();
        std::fs::write(&parquet, bytes).unwrap();
    });
    drop(server);

    let out = dir.path().join("fit");
    let o = run(&[
        "calibrate",
        "--recording",
        parquet.to_str().unwrap(),
        "--fit",
        "fill_tau_s,exhaust_tau_s",
        // The load cell reads the load's fluctuation and its noise (NMSE ≈ 1 whatever the
        // valve): the loss is over the sensors that see the valve.
        "--fit-sensors",
        "pressure,length,resistance",
        "--max-evaluations",
        "80",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(
        o.status.success(),
        "calibrate failed: {}",
        String::from_utf8_lossy(&o.stderr)
    );
    for f in [
        "params.json",
        "fit.json",
        "summary.md",
        "fit.png",
        "history.png",
        "sensitivity.png",
    ] {
        assert!(out.join(f).exists(), "{f} missing");
    }
    let fit: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(out.join("fit.json")).unwrap()).unwrap();
    let (start, fitted) = (
        fit["loss"]["start"].as_f64().unwrap(),
        fit["loss"]["fitted"].as_f64().unwrap(),
    );
    let summary = std::fs::read_to_string(out.join("summary.md")).unwrap();
    assert!(
        fitted < 0.2 * start,
        "the fit lowers the loss: {start} → {fitted}\n{summary}"
    );
    // Per-sensor NMSE before and after, for every sensor the rig recorded (the load cell's
    // too, though it is not fitted).
    for sensor in ["pressure", "length", "resistance"] {
        let part = &fit["parts"][format!("nmse.{sensor}")];
        let (a, b) = (part["start"].as_f64().unwrap(), part["fitted"].as_f64().unwrap());
        assert!(b < 0.5 * a, "{sensor}: NMSE {a} → {b}\n{summary}");
    }
    assert!(fit["parts"]["nmse.load"]["fitted"].as_f64().is_some(), "{summary}");
    assert_eq!(fit["sensitivities"].as_array().unwrap().len(), 2);
    // The fitted parameters load as --params and sit near the rig's.
    let fitted_params = PamParams::load(out.join("params.json").to_str().unwrap()).unwrap();
    for (name, want) in [("fill_tau_s", rig.fill_tau_s), ("exhaust_tau_s", rig.exhaust_tau_s)] {
        let got = fitted_params.get(name).unwrap();
        let start = defaults.get(name).unwrap();
        assert!(
            (got / want - 1.0).abs() < 0.1,
            "{name}: fitted {got}, rig {want}, start {start}\n{summary}"
        );
    }
    // Bad input gets a clear error, not a panic.
    let o = run(&[
        "calibrate",
        "--recording",
        parquet.to_str().unwrap(),
        "--fit",
        "tau",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(!o.status.success());
    assert!(
        String::from_utf8_lossy(&o.stderr).contains("not a numeric"),
        "{}",
        String::from_utf8_lossy(&o.stderr)
    );
}
