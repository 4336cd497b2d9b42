//! End-to-end tests of `pamrc serve`: a real server process with embedded simulated rigs on
//! a loopback zenoh session, driven through the gRPC API by the Rust client.

use std::time::{Duration, Instant};

use pamrc_client::{phase, proto, signal, Client, SessionOptions};
use tokio_stream::StreamExt;
use tonic::Code;

use super::util::{experiment, next, rt, run, ServerProcess, ITEM};

/// A session with a trained limit-cycle readout.
async fn trained_session(client: &Client, rigs: &[&str]) -> pamrc_client::Session {
    let s = client
        .create_session(SessionOptions::new(rigs).reset(11, 0.1, 100.0))
        .await
        .unwrap();
    let sine = signal::sine(0.2, 0.3, 1.2);
    s.run(
        vec![
            phase::washout(sine.clone(), 300),
            phase::offset(phase::collect(sine, 1500), 300),
        ],
        true,
    )
    .await
    .unwrap();
    s.train().await.unwrap();
    s
}

#[test]
fn experiment_a_through_a_server_process_matches_in_process() {
    let server = ServerProcess::start(&["--sim", "1"]);
    let remote = tempfile::tempdir().unwrap();
    let local = tempfile::tempdir().unwrap();
    let out = run(&[
        "experiment",
        "bifurcation-closed-a",
        "--server",
        &server.url(),
        "--out",
        remote.path().to_str().unwrap(),
        "--seed",
        "7",
    ]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let a: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(remote.path().join("results.json")).unwrap()).unwrap();
    let b = experiment("bifurcation-closed-a", local.path());
    for key in [
        "loads_n",
        "branches",
        "regime",
        "dominant_period_s",
        "switch_load_n",
        "trained_regime",
    ] {
        assert_eq!(
            a[key], b[key],
            "{key} differs between the server-side and the in-process run"
        );
    }
    assert!(remote.path().join("recording.parquet").exists());
    // Analysis.Bifurcation of the server's recording classifies each load window with the
    // experiments' classifier: the same regimes and the same switching load.
    let diagram = rt().block_on(async {
        let client = Client::connect(&server.url(), "analyst").await.unwrap();
        let recordings = client.recordings().await.unwrap();
        assert_eq!(recordings.len(), 1, "the experiment recorded one session");
        client
            .bifurcation(proto::BifurcationRequest {
                recording_id: recordings[0].recording_id.clone(),
                kind: proto::BifurcationKind::Extrema as i32,
                discard_steps: pamrc_experiments::bifurcation_closed::DISCARD as u64,
                ..Default::default()
            })
            .await
            .unwrap()
    });
    let regimes: Vec<String> = diagram.loads.iter().map(|l| l.regime.clone()).collect();
    let loads: Vec<f64> = diagram.loads.iter().map(|l| l.load_n).collect();
    assert_eq!(
        serde_json::json!(loads),
        a["loads_n"],
        "one window per load of the sweep"
    );
    let expected: Vec<String> = a["regime"]
        .as_array()
        .unwrap()
        .iter()
        .map(|r| r.as_str().unwrap().to_string())
        .collect();
    assert_eq!(regimes, expected, "the server's regime of each window");
    assert_eq!(serde_json::json!(diagram.switch_load_n), a["switch_load_n"]);
    assert_eq!(diagram.switch_rule, "first_change", "the default rule");
    assert!(diagram
        .loads
        .iter()
        .all(|l| l.amplitude_mpa >= 0.0 && l.spectral_concentration <= 1.0 + 1e-12));
    // Read by experiment A's own rule (the paper's reading of Fig. 7A), the server finds the
    // experiment's switch: the same functions on the same windows.
    let (by_rule, unknown) = rt().block_on(async {
        let client = Client::connect(&server.url(), "analyst").await.unwrap();
        let id = client.recordings().await.unwrap()[0].recording_id.clone();
        let request = |rule: &str| proto::BifurcationRequest {
            recording_id: id.clone(),
            kind: proto::BifurcationKind::Extrema as i32,
            discard_steps: pamrc_experiments::bifurcation_closed::DISCARD as u64,
            switch_rule: rule.into(),
            ..Default::default()
        };
        let by_rule = client.bifurcation(request(a["rule"].as_str().unwrap())).await.unwrap();
        let unknown = client.bifurcation(request("first_collapse")).await.unwrap_err();
        (by_rule, unknown)
    });
    assert_eq!(by_rule.switch_rule, "abrupt_change");
    assert_eq!(
        serde_json::json!(by_rule.switch_load_n),
        a["paper_switch_load_n"],
        "{}",
        by_rule.switch_reason
    );
    let detail: serde_json::Value = serde_json::from_str(&by_rule.switch_detail_json).unwrap();
    assert!(detail["abrupt_change"].is_object(), "the rule's whole result: {detail}");
    assert_eq!(unknown.code(), Some(Code::InvalidArgument), "{unknown}");
    assert!(
        unknown.to_string().contains("use one of first_change, abrupt_change, frequency_interpolation, first_period_two, chaos_after_period_four"),
        "{unknown}"
    );
}

#[test]
fn two_rig_session_trains_one_readout_and_drives_both() {
    let server = ServerProcess::start(&["--sim", "2"]);
    rt().block_on(async {
        let client = Client::connect(&server.url(), "two-rigs").await.unwrap();
        let s = client
            .create_session(SessionOptions::new(&["sim-0", "sim-1"]).reset(5, 0.1, 100.0))
            .await
            .unwrap();
        assert_eq!((s.info.state_dim, s.info.outputs), (40, 2));
        let collect = proto::Phase {
            signals: vec![signal::sine(0.2, 0.3, 1.2), signal::sine(0.2, 0.3, 2.4)],
            ..phase::collect(signal::sine(0.2, 0.3, 1.2), 2000)
        };
        s.run(vec![collect], true).await.unwrap();
        let fit = s.train().await.unwrap();
        assert_eq!(fit.train_nmse.len(), 2, "one output per muscle");
        assert!(fit.train_nmse.iter().all(|e| *e < 0.05), "{:?}", fit.train_nmse);
        let mut steps = s.steps(false).await.unwrap();
        s.run(vec![phase::closed(400)], false).await.unwrap();
        let mut u0 = Vec::new();
        let mut u1 = Vec::new();
        while u0.len() < 400 {
            let e = next(&mut steps).await;
            assert_eq!(e.u_mpa.len(), 2);
            assert!(e.closed);
            u0.push(e.u_mpa[0]);
            u1.push(e.u_mpa[1]);
        }
        let swing = |u: &[f64]| {
            u.iter().copied().fold(f64::NEG_INFINITY, f64::max) - u.iter().copied().fold(f64::INFINITY, f64::min)
        };
        assert!(
            swing(&u0) > 0.15 && swing(&u1) > 0.15,
            "both muscles oscillate: {} {}",
            swing(&u0),
            swing(&u1)
        );
        s.delete().await.unwrap();
    });
}

#[test]
fn a_slow_observer_does_not_stall_the_controller() {
    use std::sync::atomic::{AtomicBool, Ordering};
    use std::sync::Arc;
    let server = ServerProcess::start(&["--sim", "1"]);
    rt().block_on(async {
        let controller = Client::connect(&server.url(), "controller").await.unwrap();
        let s = trained_session(&controller, &["sim-0"]).await;
        let observer = Client::connect(&server.url(), "observer").await.unwrap();
        let steps: u64 = 40_000;

        // Baseline: the closed loop with nobody watching.
        let t0 = Instant::now();
        s.run(vec![phase::closed(4000)], true).await.unwrap();
        let alone = 4000.0 / t0.elapsed().as_secs_f64();

        let done = Arc::new(AtomicBool::new(false));
        let mut fast = observer.session(s.id()).await.unwrap().steps(false).await.unwrap();
        let mut slow = observer.session(s.id()).await.unwrap().steps(false).await.unwrap();
        let fast_task = tokio::spawn(async move {
            let (mut seen, mut skipped) = (0u64, 0u64);
            while seen + skipped < steps {
                let e = next(&mut fast).await;
                skipped += e.skipped;
                seen += 1;
            }
            (seen, skipped)
        });
        let flag = done.clone();
        let slow_task = tokio::spawn(async move {
            // 100 ms per event while the controller runs, then drain.
            let (mut seen, mut skipped, mut seen_while_running) = (0u64, 0u64, 0u64);
            while seen + skipped < steps {
                let e = next(&mut slow).await;
                skipped += e.skipped;
                seen += 1;
                if !flag.load(Ordering::SeqCst) {
                    seen_while_running = seen;
                    tokio::time::sleep(Duration::from_millis(100)).await;
                }
            }
            (seen, skipped, seen_while_running)
        });
        let t1 = Instant::now();
        s.run(vec![phase::closed(steps)], true).await.unwrap();
        let with_observers = steps as f64 / t1.elapsed().as_secs_f64();
        done.store(true, Ordering::SeqCst);
        let (fast_seen, fast_skipped) = fast_task.await.unwrap();
        let (slow_seen, slow_skipped, slow_while_running) = slow_task.await.unwrap();
        println!(
            "controller: {alone:.0} steps/s alone, {with_observers:.0} steps/s with a fast and a slow observer; \
             fast saw {fast_seen} (skipped {fast_skipped}); slow saw {slow_while_running} while the loop ran, \
             {slow_seen} in all, skipped {slow_skipped}"
        );
        // The controller ran all its steps while the slow observer (100 ms per event) had read
        // only a handful: it was not waited for. It was told how many it missed, and every
        // step is accounted for on both observers.
        assert!(
            slow_while_running < steps / 10,
            "the slow observer read {slow_while_running} during the run"
        );
        assert!(slow_skipped > 0, "the slow observer fell behind and was told so");
        assert_eq!(fast_seen + fast_skipped, steps);
        assert_eq!(slow_seen + slow_skipped, steps);
        s.delete().await.unwrap();
    });
}

#[test]
fn mode_and_load_switch_at_the_next_step_boundary() {
    let server = ServerProcess::start(&["--sim", "1"]);
    rt().block_on(async {
        let client = Client::connect(&server.url(), "switcher").await.unwrap();
        let s = trained_session(&client, &["sim-0"]).await;
        let mut steps = s.steps(false).await.unwrap();
        let open = phase::at_load(
            phase::offset(phase::open(signal::sine(0.2, 0.3, 1.2), 4000), 1800),
            100.0,
        );
        let first = s.run(vec![open], false).await.unwrap().first_step;
        let mut events = Vec::new();
        let mut switched = None;
        let mut loaded = None;
        let mut reopened = None;
        while events.len() < 1200 {
            let e = next(&mut steps).await;
            let k = e.n - first;
            if k == 200 && switched.is_none() {
                switched = Some(s.set_mode(true).await.unwrap());
            }
            if k == 500 && loaded.is_none() {
                loaded = Some(s.set_load(150.0).await.unwrap());
            }
            if k == 800 && reopened.is_none() {
                reopened = Some(s.set_mode(false).await.unwrap());
            }
            events.push(e);
        }
        s.stop().await.unwrap();
        let (c, l, o) = (switched.unwrap(), loaded.unwrap(), reopened.unwrap());
        for e in &events {
            let closed_expected = e.n >= c && e.n < o;
            assert_eq!(
                e.closed, closed_expected,
                "step {}: closed = {} (switched at {c}, reopened at {o})",
                e.n, e.closed
            );
            let load_expected = if e.n >= l { 150.0 } else { 100.0 };
            assert_eq!(e.load_n[0], load_expected, "step {}: load (changed from {l})", e.n);
        }
        s.delete().await.unwrap();
    });
}

#[test]
fn sigkill_during_a_recording_keeps_every_flushed_row() {
    let data = tempfile::tempdir().unwrap();
    let data_dir = data.path().to_str().unwrap().to_string();
    let mut server = ServerProcess::start(&["--sim", "1", "--data-dir", &data_dir]);
    let (recording, rows_before) = rt().block_on(async {
        let client = Client::connect(&server.url(), "recorder").await.unwrap();
        let s = client
            .create_session(SessionOptions::new(&["sim-0"]).record(true))
            .await
            .unwrap();
        s.run(vec![phase::washout(signal::uniform(0.0, 0.5, 3), 500_000)], false)
            .await
            .unwrap();
        let id = s.refresh().await.unwrap().recording_id;
        let deadline = Instant::now() + Duration::from_secs(30);
        loop {
            let info = client.recording(&id).await.unwrap();
            if info.rows >= 2000 || Instant::now() > deadline {
                return (id, info.rows);
            }
            tokio::time::sleep(Duration::from_millis(200)).await;
        }
    });
    assert!(rows_before > 0, "rows were flushed before the kill");
    server.kill();
    let server = ServerProcess::start(&["--sim", "1", "--data-dir", &data_dir]);
    rt().block_on(async {
        let client = Client::connect(&server.url(), "reader").await.unwrap();
        let info = client.recording(&recording).await.unwrap();
        assert_eq!(
            info.status,
            proto::RecordingStatus::Interrupted as i32,
            "the manifest marks the run interrupted"
        );
        assert!(
            info.rows >= rows_before,
            "{} rows after restart, {rows_before} before the kill",
            info.rows
        );
        let bytes = client.export_recording(&recording).await.unwrap();
        assert_eq!(&bytes[..4], b"PAR1");
    });
    // Every flushed part reads back with the Parquet reader, row for row.
    let dir = std::path::Path::new(&data_dir)
        .join("recordings")
        .join(&recording)
        .join("parts");
    let mut rows = 0usize;
    for entry in std::fs::read_dir(&dir).unwrap() {
        let p = entry.unwrap().path();
        if p.extension().is_some_and(|e| e == "parquet") {
            let f = std::fs::File::open(&p).unwrap();
            let reader = parquet::arrow::arrow_reader::ParquetRecordBatchReaderBuilder::try_new(f)
                .unwrap()
                .build()
                .unwrap();
            rows += reader.map(|b| b.unwrap().num_rows()).sum::<usize>();
        }
    }
    assert!(rows as u64 >= rows_before);
    // And with pyarrow, the way users read it.
    let py = std::process::Command::new("python3")
        .args([
            "-c",
            "import sys, pyarrow.dataset as ds; print(ds.dataset(sys.argv[1], format='parquet').count_rows())",
            dir.to_str().unwrap(),
        ])
        .output();
    match py {
        Ok(o) if o.status.success() => {
            let n: usize = String::from_utf8_lossy(&o.stdout).trim().parse().unwrap();
            assert_eq!(n, rows, "pyarrow reads every flushed row");
        }
        Ok(o) => panic!(
            "pyarrow could not read the recording: {}",
            String::from_utf8_lossy(&o.stderr)
        ),
        Err(e) => panic!("python3 is needed to check the recording with pyarrow: {e}"),
    }
}

#[test]
fn sigint_ends_streams_and_sessions_and_closes_the_recording() {
    let data = tempfile::tempdir().unwrap();
    let data_dir = data.path().to_str().unwrap().to_string();
    let mut server = ServerProcess::start(&["--sim", "1", "--data-dir", &data_dir]);
    let runtime = rt();
    let (client, recording, mut changes, mut samples) = runtime.block_on(async {
        let client = Client::connect(&server.url(), "recorder").await.unwrap();
        let s = client
            .create_session(SessionOptions::new(&["sim-0"]).record(true))
            .await
            .unwrap();
        // A phase far longer than the test, and two telemetry streams that never end by
        // themselves: none of them may hold the shutdown up.
        s.run(vec![phase::washout(signal::uniform(0.0, 0.5, 3), 800_000)], false)
            .await
            .unwrap();
        let mut changes = client.watch_rigs().await.unwrap();
        let mut samples = client.stream_samples(&["sim-0"]).await.unwrap();
        next(&mut changes).await;
        next(&mut samples).await;
        let id = s.refresh().await.unwrap().recording_id;
        (client, id, changes, samples)
    });
    // Keep reading both streams (as a live client does) while the server shuts down.
    let changes = runtime.spawn(async move { drain(&mut changes).await });
    let samples = runtime.spawn(async move { drain(&mut samples).await });
    let status = server.interrupt(Duration::from_secs(10));
    assert!(
        status.is_some_and(|s| s.success()),
        "pamrc serve exits cleanly within 10 s of SIGINT: {status:?}"
    );
    runtime.block_on(async {
        for (name, end) in [
            ("WatchRigs", changes.await.unwrap()),
            ("StreamSamples", samples.await.unwrap()),
        ] {
            let e = end.unwrap_or_else(|| panic!("{name} ended without telling why"));
            assert_eq!(e.code(), Code::Unavailable, "{name} ends with UNAVAILABLE: {e}");
            assert!(e.message().contains("shutting down"), "{name}: {}", e.message());
        }
    });
    drop(client);
    let server = ServerProcess::start(&["--sim", "1", "--data-dir", &data_dir]);
    runtime.block_on(async {
        let client = Client::connect(&server.url(), "reader").await.unwrap();
        let info = client.recording(&recording).await.unwrap();
        assert_eq!(
            info.status,
            proto::RecordingStatus::Complete as i32,
            "a recording stopped by SIGINT is closed, not interrupted"
        );
        assert!(info.rows > 0, "its rows were flushed");
    });
}

fn rossler(sample_interval: f64) -> proto::Signal {
    proto::Signal {
        kind: Some(proto::signal::Kind::Rossler(proto::RosslerSignal {
            a: 0.2,
            b: 0.2,
            c: 5.7,
            sample_interval,
            low_mpa: 0.1,
            high_mpa: 0.5,
        })),
        seed: 0,
    }
}

/// Reads a stream to its end (within [`ITEM`]); the error that ended it, if any.
async fn drain<T>(s: &mut tonic::Streaming<T>) -> Option<tonic::Status> {
    loop {
        match tokio::time::timeout(ITEM, s.next())
            .await
            .expect("the stream ends in time")
        {
            Some(Ok(_)) => {}
            Some(Err(e)) => return Some(e),
            None => return None,
        }
    }
}

#[test]
fn bad_requests_get_the_right_code_and_message() {
    let server = ServerProcess::start(&["--sim", "2"]);
    rt().block_on(async {
        let a = Client::connect(&server.url(), "alice").await.unwrap();
        let b = Client::connect(&server.url(), "bob").await.unwrap();
        let s = a.create_session(SessionOptions::new(&["sim-0"])).await.unwrap();
        let nan = proto::Signal { kind: Some(proto::signal::Kind::Constant(proto::ConstantSignal { pressure_mpa: f64::NAN })), seed: 0 };
        let code = |r: pamrc_client::Result<()>| match r {
            Err(pamrc_client::Error::Status(st)) => (st.code(), st.message().to_string()),
            Err(e) => panic!("not a status: {e}"),
            Ok(()) => panic!("the request should have failed"),
        };
        let cases: Vec<(&str, (Code, String), Code, &str)> = vec![
            ("unknown rig", code(a.create_session(SessionOptions::new(&["nope"])).await.map(|_| ())), Code::NotFound, "no rig `nope`"),
            ("no rigs", code(a.create_session(SessionOptions::new(&[])).await.map(|_| ())), Code::InvalidArgument, "rig_ids is empty"),
            ("rig held by another", code(b.create_session(SessionOptions::new(&["sim-0"])).await.map(|_| ())), Code::PermissionDenied, "of client `alice`; it stays held until that session is deleted"),
            ("unknown sensor", code(a.create_session(SessionOptions::new(&["sim-1"]).sensors(&["colour"])).await.map(|_| ())), Code::InvalidArgument, "no sensor `colour`"),
            ("bad clamp", code(a.create_session(SessionOptions::new(&["sim-1"]).clamp(0.5, 0.1)).await.map(|_| ())), Code::InvalidArgument, "clamp range"),
            ("clamp beyond the rig", code(a.create_session(SessionOptions::new(&["sim-1"]).clamp(0.0, 5.0)).await.map(|_| ())), Code::InvalidArgument, "beyond the rig's pressure limits [0, 0.6]"),
            ("signal beyond the rig", code(s.run(vec![phase::washout(signal::constant(5.0), 10)], false).await.map(|_| ())), Code::InvalidArgument, "outside the rigs' pressure limits"),
            ("empty protocol", code(s.run(vec![], false).await.map(|_| ())), Code::InvalidArgument, "no phases"),
            ("non-finite signal", code(s.run(vec![phase::washout(nan, 10)], false).await.map(|_| ())), Code::InvalidArgument, "finite"),
            ("phase without signal", code(s.run(vec![proto::Phase { kind: proto::PhaseKind::Open as i32, steps: 5, ..Default::default() }], false).await.map(|_| ())), Code::InvalidArgument, "needs a signal"),
            ("zero steps", code(s.run(vec![phase::washout(signal::constant(0.3), 0)], false).await.map(|_| ())), Code::InvalidArgument, "steps must be"),
            ("load out of range", code(s.run(vec![phase::at_load(phase::washout(signal::constant(0.3), 5), 1e6)], false).await.map(|_| ())), Code::InvalidArgument, "load range"),
            ("closed without readout", code(s.run(vec![phase::closed(5)], true).await.map(|_| ())), Code::FailedPrecondition, "readout"),
            ("train without data", code(s.train().await.map(|_| ())), Code::FailedPrecondition, "training"),
            ("switch with nothing running", code(s.set_mode(true).await.map(|_| ())), Code::FailedPrecondition, "no phase is running"),
            ("readout before training", code(s.readout().await.map(|_| ())), Code::FailedPrecondition, "no readout"),
            ("readout of the wrong width", code(s.put_readout(r#"{"format":"pamrc.readout.v1","readout":{"dim":3,"outputs":1,"weights":[0,0,0],"bias":[0],"lambda":0,"n_train":0},"rigs":["sim-0"],"sensors":["pressure","length","load","resistance"],"subsamples":5,"clamp_mpa":[0,0.5]}"#).await.map(|_| ())), Code::InvalidArgument, "needs 1 x 20"),
            ("readout of another L", code(s.put_readout(r#"{"format":"pamrc.readout.v1","readout":{"dim":20,"outputs":1,"weights":[0,0,0,0,0,0,0,0,0,0,0,0,0,0,0,0,0,0,0,0],"bias":[0],"lambda":0,"n_train":0},"rigs":["sim-0"],"sensors":["pressure","length","load","resistance"],"subsamples":7,"clamp_mpa":[0,0.5]}"#).await.map(|_| ())), Code::InvalidArgument, "L = 7"),
            ("readout that is not JSON", code(s.put_readout("{").await.map(|_| ())), Code::InvalidArgument, "not valid JSON"),
            ("someone else's session", code(b.session(s.id()).await.unwrap().stop().await.map(|_| ())), Code::PermissionDenied, "belongs to alice"),
            ("unknown session", code(a.session("s999").await.map(|_| ())), Code::NotFound, "no session `s999`"),
            ("non-finite rig load", code(a.set_load("sim-1", f64::INFINITY).await.map(|_| ())), Code::InvalidArgument, "finite"),
            ("non-finite step", code(a.step_rig("sim-1", f64::NAN, None).await.map(|_| ())), Code::InvalidArgument, "finite"),
            ("step a rig in a session", code(a.step_rig("sim-0", 0.3, None).await.map(|_| ())), Code::FailedPrecondition, "used by session"),
            ("bad reset tau", code(a.reset_rig("sim-1", 1, Some(-0.1), None).await.map(|_| ())), Code::InvalidArgument, "tau_s"),
            ("bad grant ttl", code(a.acquire("sim-1", 5).await.map(|_| ())), Code::InvalidArgument, "ttl_ms"),
            (
                "IPC of a recording driven by a sine",
                code(a.ipc(proto::IpcRequest { source: Some(proto::ipc_request::Source::States(proto::Matrix { rows: 400, cols: 2, values: (0..800).map(|i| f64::from(i).sin()).collect() })), input: (0..400).map(|i| (f64::from(i) * 0.7).sin()).collect(), ..Default::default() }).await.map(|_| ())),
                Code::InvalidArgument,
                "not an i.i.d. sample of the declared uniform law",
            ),
            ("unknown recording", code(a.recording("r-none").await.map(|_| ())), Code::NotFound, "no recording"),
            ("recording id with a path", code(a.recording("../x").await.map(|_| ())), Code::InvalidArgument, "not a recording id"),
            (
                "IPC of a ragged matrix",
                code(a.ipc(proto::IpcRequest { source: Some(proto::ipc_request::Source::States(proto::Matrix { rows: 3, cols: 2, values: vec![0.0; 5] })), input: vec![0.0; 3], ..Default::default() }).await.map(|_| ())),
                Code::InvalidArgument,
                "do not make a 3 x 2 matrix",
            ),
            (
                "bifurcation without a kind",
                code(a.bifurcation(proto::BifurcationRequest { recording_id: "x".into(), ..Default::default() }).await.map(|_| ())),
                Code::NotFound,
                "no recording",
            ),
            // The cost limits (pamrc_server::limits), each named with its value and flag.
            ("phase too long", code(s.run(vec![phase::washout(signal::constant(0.3), 900_000)], false).await.map(|_| ())), Code::InvalidArgument, "steps = 900000 exceeds the limit max_phase_steps = 864000 (pamrc serve --max-phase-steps)"),
            ("request too long", code(s.run(vec![phase::washout(signal::constant(0.3), 800_000); 3], false).await.map(|_| ())), Code::InvalidArgument, "max_request_steps = 2000000"),
            ("too many phases", code(s.run(vec![phase::washout(signal::constant(0.3), 1); 300], false).await.map(|_| ())), Code::InvalidArgument, "max_phases = 256"),
            ("signal values", code(s.run(vec![phase::offset(phase::washout(signal::sine(0.2, 0.3, 1.2), 10), 5_000_000)], false).await.map(|_| ())), Code::InvalidArgument, "max_signal_values = 4000000"),
            ("Rössler interval", code(s.run(vec![phase::washout(rossler(1e12), 10)], false).await.map(|_| ())), Code::InvalidArgument, "max_rossler_sample_interval = 10"),
            ("Rössler work", code(s.run(vec![phase::washout(rossler(10.0), 800_000)], false).await.map(|_| ())), Code::InvalidArgument, "max_signal_work = 50000000"),
            ("offset overflow", code(s.run(vec![phase::offset(phase::washout(signal::sequence(vec![0.3; 10]), 5), u64::MAX)], false).await.map(|_| ())), Code::InvalidArgument, "overflows"),
            ("label too long", code(s.run(vec![phase::label(phase::washout(signal::constant(0.3), 5), &"l".repeat(300))], false).await.map(|_| ())), Code::InvalidArgument, "max_label_len = 256"),
            ("id too long", code(a.session(&"s".repeat(20_000)).await.map(|_| ())), Code::InvalidArgument, "max_id_len = 128"),
            ("too many rigs", code(a.create_session(SessionOptions::new(&["sim-1"; 17])).await.map(|_| ())), Code::InvalidArgument, "max_rigs_per_session = 16"),
            ("tau too long (reset)", code(a.reset_rig("sim-1", 1, Some(1e12), None).await.map(|_| ())), Code::InvalidArgument, "max_tau_s = 10"),
            ("tau too long (session)", code(a.create_session(SessionOptions::new(&["sim-1"]).reset(1, 100.0, 100.0)).await.map(|_| ())), Code::InvalidArgument, "max_tau_s = 10"),
            ("IPC surrogates", code(a.ipc(proto::IpcRequest { surrogates: u32::MAX, ..Default::default() }).await.map(|_| ())), Code::InvalidArgument, "max_ipc_surrogates = 10000"),
            ("IPC upload", code(a.ipc(proto::IpcRequest { source: Some(proto::ipc_request::Source::States(proto::Matrix { rows: 4_000_000, cols: 2, values: vec![] })), ..Default::default() }).await.map(|_| ())), Code::InvalidArgument, "max_upload_values = 4000000"),
            ("bifurcation values", code(a.bifurcation(proto::BifurcationRequest { recording_id: "x".into(), last_steps: 2_000_000, ..Default::default() }).await.map(|_| ())), Code::InvalidArgument, "max_analysis_values = 1000000"),
            ("mixed training targets", code(s.run(vec![phase::collect(signal::sine(0.2, 0.3, 1.2), 50), proto::Phase { target: Some(proto::Target { kind: proto::TargetKind::Sensor as i32, sensor: "length".into(), subsample: 0 }), ..phase::collect(signal::sine(0.2, 0.3, 1.2), 50) }], false).await.map(|_| ())), Code::FailedPrecondition, "new_training_set"),
            ("unknown recording to delete", code(a.delete_recording("r-none").await), Code::NotFound, "no recording"),
        ];
        for (what, (got, message), want, needle) in &cases {
            assert_eq!(got, want, "{what}: {message}");
            assert!(message.contains(needle), "{what}: `{message}` should mention `{needle}`");
        }
        // The server is still serving.
        assert_eq!(a.rigs().await.unwrap().len(), 2);
    });
}

#[test]
fn demo_runs_with_the_readme_command() {
    let dir = tempfile::tempdir().unwrap();
    // The dashboard on any free port (the demo's default is 127.0.0.1:8080).
    let out = run(&["demo", "--out", dir.path().to_str().unwrap(), "--http", "127.0.0.1:0"]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(stderr.contains("dashboard on http://127.0.0.1:"), "{stderr}");
    for f in ["results.json", "bifurcation.png", "summary.md", "recording.parquet"] {
        assert!(dir.path().join(f).exists(), "{f} missing");
    }
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(stdout.contains("experiment A through the server"), "{stdout}");
}

#[test]
fn a_session_on_an_embedded_arm_drives_both_muscles_on_one_clock() {
    // `pamrc serve --sim-arm 1`: the arm's muscles are the rigs arm-0/flexor and
    // arm-0/extensor; a two-rig session commands both before it waits, so the arm steps.
    let server = ServerProcess::start(&["--sim-arm", "1"]);
    rt().block_on(async {
        let client = Client::connect(&server.url(), "arm").await.unwrap();
        let rigs = client.rigs().await.unwrap();
        let ids: Vec<&str> = rigs
            .iter()
            .filter_map(|r| r.info.as_ref().map(|i| i.id.as_str()))
            .collect();
        assert!(
            ids.contains(&"arm-0/flexor") && ids.contains(&"arm-0/extensor"),
            "{ids:?}"
        );
        let s = client
            .create_session(SessionOptions::new(&["arm-0/flexor", "arm-0/extensor"]).reset(5, 0.1, 0.0))
            .await
            .unwrap();
        assert_eq!((s.info.state_dim, s.info.outputs), (40, 2));
        let collect = proto::Phase {
            signals: vec![signal::sine(0.2, 0.3, 1.2), signal::sine(0.1, 0.3, 2.4)],
            ..phase::collect(signal::sine(0.2, 0.3, 1.2), 1500)
        };
        s.run(vec![collect], true).await.unwrap();
        let fit = s.train().await.unwrap();
        assert_eq!(fit.train_nmse.len(), 2, "one output per muscle");
        let mut steps = s.steps(false).await.unwrap();
        s.run(vec![phase::closed(200)], false).await.unwrap();
        let mut n = 0;
        while n < 200 {
            let e = next(&mut steps).await;
            assert_eq!(e.u_mpa.len(), 2);
            n += 1;
        }
        s.delete().await.unwrap();
    });
}
