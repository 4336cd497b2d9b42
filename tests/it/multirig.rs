//! Per-rig control in multi-rig sessions (multi-PAM, issue 16 part 1): loads, clamp ranges
//! and sensors per rig, NMSE per output — through a real server process, driven by the Rust
//! client.

use pamrc_client::{phase, proto, signal, Client, SessionOptions, StepsOptions};
use tonic::Code;

use super::util::{next, rt, ServerProcess};

fn ramp(start_n: f64, stop_n: f64, step_n: f64, every_steps: u64) -> proto::LoadSchedule {
    proto::LoadSchedule {
        start_n,
        stop_n,
        step_n,
        every_steps,
    }
}

#[test]
fn set_load_on_one_rig_of_a_session_changes_that_rig_only() {
    // Regression: Rigs.SetLoad on the second rig of a two-rig session changed the load of
    // both (loads seen (100, 100) -> (200, 200)).
    let server = ServerProcess::start(&["--sim", "2"]);
    rt().block_on(async {
        let client = Client::connect(&server.url(), "per-rig").await.unwrap();
        let s = client
            .create_session(SessionOptions::new(&["sim-0", "sim-1"]).reset(5, 0.1, 100.0))
            .await
            .unwrap();
        let mut steps = s.steps(false).await.unwrap();
        let open = phase::at_load(phase::washout(signal::sine(0.2, 0.3, 1.2), 5000), 100.0);
        let first = s.run(vec![open], false).await.unwrap().first_step;
        let (mut rig_set, mut session_set) = (None, None);
        let mut events = Vec::new();
        while events.len() < 800 {
            let e = next(&mut steps).await;
            let k = e.n - first;
            if k == 100 && rig_set.is_none() {
                rig_set = Some(client.set_load("sim-1", 200.0).await.unwrap());
            }
            if k == 400 && session_set.is_none() {
                session_set = Some(s.set_rig_load("sim-0", 150.0).await.unwrap());
            }
            events.push(e);
        }
        s.stop().await.unwrap();
        let (r, q) = (rig_set.unwrap(), session_set.unwrap());
        for e in &events {
            let want = [
                if e.n >= q { 150.0 } else { 100.0 },
                if e.n >= r { 200.0 } else { 100.0 },
            ];
            assert_eq!(
                e.load_n, want,
                "step {}: loads (sim-1 set from {r} by Rigs.SetLoad, sim-0 from {q} by SetSessionLoad.rig_loads)",
                e.n
            );
        }
        s.delete().await.unwrap();
    });
}

#[test]
fn phases_sensors_clamps_and_nmse_are_per_rig() {
    let server = ServerProcess::start(&["--sim", "2"]);
    rt().block_on(async {
        let client = Client::connect(&server.url(), "per-rig").await.unwrap();
        let s = client
            .create_session(
                SessionOptions::new(&["sim-0", "sim-1"])
                    .reset(5, 0.1, 100.0)
                    .record(true)
                    .rig_sensors("sim-1", &["pressure", "length"])
                    .rig_clamp("sim-1", 0.15, 0.4),
            )
            .await
            .unwrap();
        // sim-0: 4 sensors x L = 5; sim-1: 2 sensors x 5.
        assert_eq!((s.info.state_dim, s.info.outputs), (30, 2));
        let settings: Vec<(&str, Vec<&str>, [f64; 2])> = s
            .info
            .rig_settings
            .iter()
            .map(|r| {
                (
                    r.rig_id.as_str(),
                    r.sensors.iter().map(String::as_str).collect(),
                    [r.clamp_min_mpa, r.clamp_max_mpa],
                )
            })
            .collect();
        assert_eq!(
            settings,
            vec![
                ("sim-0", vec!["pressure", "length", "load", "resistance"], [0.0, 0.5]),
                ("sim-1", vec!["pressure", "length"], [0.15, 0.4]),
            ]
        );

        // A collect phase at 100 N on sim-0 while sim-1 ramps 100 -> 140 N.
        let sines = vec![signal::sine(0.2, 0.3, 1.2), signal::sine(0.1, 0.27, 2.4)];
        let collect = phase::rig_load(
            phase::at_load(
                proto::Phase {
                    signals: sines.clone(),
                    ..phase::collect(sines[0].clone(), 1500)
                },
                100.0,
            ),
            "sim-1",
            ramp(100.0, 140.0, 20.0, 500),
        );
        let mut steps = s.steps(false).await.unwrap();
        let first = s.run(vec![collect], false).await.unwrap().first_step;
        for i in 0..1500 {
            let e = next(&mut steps).await;
            assert_eq!(e.n, first + i);
            let sim1 = [100.0, 120.0, 140.0][(i / 500) as usize];
            assert_eq!(e.load_n, [100.0, sim1], "collect step {i}");
        }
        drop(steps);
        let fit = s.train().await.unwrap();
        assert_eq!(fit.train_nmse.len(), 2);

        // OPEN: an NMSE per output, and their mean.
        let open = phase::offset(
            proto::Phase {
                signals: sines.clone(),
                ..phase::open(sines[0].clone(), 400)
            },
            1500,
        );
        let result = s.run(vec![open], true).await.unwrap().results.remove(0);
        assert_eq!(result.output_nmse.len(), 2, "{result:?}");
        let mean = (result.output_nmse[0] + result.output_nmse[1]) / 2.0;
        assert_eq!(result.nmse, Some(mean));
        assert!(
            result.output_nmse.iter().all(|v| v.is_finite() && *v < 0.5),
            "{result:?}"
        );

        // CLOSED: each rig's command within its own clamp range.
        let mut steps = s.steps(true).await.unwrap();
        let closed_from = s.run(vec![phase::closed(600)], false).await.unwrap().first_step;
        let mut live = Vec::new();
        for _ in 0..600 {
            let e = next(&mut steps).await;
            assert!((0.0..=0.5).contains(&e.u_mpa[0]), "sim-0 command {}", e.u_mpa[0]);
            assert!((0.15..=0.4).contains(&e.u_mpa[1]), "sim-1 command {}", e.u_mpa[1]);
            assert_eq!(e.state.len(), 30);
            live.push(e);
        }
        drop(steps);
        // The recording rebuilds x_n with each rig's own sensors: replayed = live.
        let mut replay = s
            .steps_with(StepsOptions {
                include_state: true,
                from_step: Some(closed_from),
                ..StepsOptions::default()
            })
            .await
            .unwrap();
        for want in live.iter().take(50) {
            let got = next(&mut replay).await;
            assert_eq!((got.n, &got.state, &got.load_n), (want.n, &want.state, &want.load_n));
        }
        drop(replay);

        // Bad input: a clear refusal, nothing changed.
        let unknown = phase::rig_load(phase::closed(10), "sim-9", ramp(100.0, 100.0, 0.0, 0));
        let e = s.run(vec![unknown], true).await.unwrap_err();
        assert_eq!(e.code(), Some(Code::InvalidArgument));
        assert!(
            e.to_string().contains("sim-9") && e.to_string().contains("not in the session"),
            "{e}"
        );
        let e = s
            .schedule_rig_loads(vec![("sim-1".into(), ramp(1e6, 1e6, 0.0, 0))])
            .await
            .unwrap_err();
        assert_eq!(e.code(), Some(Code::InvalidArgument));
        assert!(e.to_string().contains("load range"), "{e}");
        s.delete().await.unwrap();

        let e = client
            .create_session(SessionOptions::new(&["sim-0"]).rig_clamp("sim-1", 0.1, 0.4))
            .await
            .unwrap_err();
        assert_eq!(e.code(), Some(Code::InvalidArgument));
        assert!(e.to_string().contains("not one of the session's rig_ids"), "{e}");
        let e = client
            .create_session(SessionOptions::new(&["sim-0"]).rig_sensors("sim-0", &["torque"]))
            .await
            .unwrap_err();
        assert_eq!(e.code(), Some(Code::InvalidArgument));
        assert!(e.to_string().contains("torque"), "{e}");
    });
}
