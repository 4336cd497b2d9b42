//! The stream additions a dashboard needs, against a real server process: WatchSessions,
//! the server's time on steps and samples, StreamSteps from a recorded step (replayed, then
//! live, without a gap or a duplicate), and max_rate_hz.

use std::time::{Duration, SystemTime, UNIX_EPOCH};

use pamrc_client::{phase, proto, signal, Client, SessionOptions, StepsOptions};
use tonic::Code;

use super::util::{next, rt, ServerProcess};

fn now_ns() -> u64 {
    SystemTime::now().duration_since(UNIX_EPOCH).unwrap().as_nanos() as u64
}

#[test]
fn watch_sessions_reports_creation_phases_mode_switches_and_deletion() {
    let server = ServerProcess::start(&["--sim", "2"]);
    rt().block_on(async {
        let client = Client::connect(&server.url(), "watcher").await.unwrap();
        let earlier = client.create_session(SessionOptions::new(&["sim-1"])).await.unwrap();
        let mut changes = client.watch_sessions().await.unwrap();
        let first = next(&mut changes).await;
        assert_eq!(first.kind, proto::SessionChangeKind::Present as i32);
        assert_eq!(first.session.unwrap().session_id, earlier.id());

        let s = client
            .create_session(SessionOptions::new(&["sim-0"]).reset(3, 0.1, 100.0))
            .await
            .unwrap();
        let sine = signal::sine(0.2, 0.3, 1.2);
        s.run(
            vec![
                phase::label(phase::collect(sine, 500), "collect"),
                phase::label(phase::train(), "train"),
                phase::label(phase::closed(300), "closed"),
            ],
            true,
        )
        .await
        .unwrap();
        let id = s.id().to_string();
        s.delete().await.unwrap();
        earlier.delete().await.unwrap();

        use proto::SessionChangeKind as K;
        let mut seen = Vec::new();
        loop {
            let c = next(&mut changes).await;
            let info = c.session.clone().unwrap();
            if info.session_id != id {
                continue;
            }
            let kind = K::try_from(c.kind).unwrap();
            assert!(c.server_time_unix_ns > 0 && c.server_time_unix_ns <= now_ns());
            match kind {
                K::PhaseStarted => assert!(!info.phase.is_empty(), "a started phase has its label"),
                K::PhaseEnded => {
                    let r = c.result.clone().expect("a phase end carries its result");
                    if r.label == "train" {
                        assert!(info.last_train.is_some(), "the fit is in the session's info");
                    }
                }
                K::ModeSwitched => assert!(info.closed_loop),
                _ => {}
            }
            seen.push(kind);
            if kind == K::Deleted {
                break;
            }
        }
        assert_eq!(
            seen,
            vec![
                K::Created,
                K::PhaseStarted,
                K::PhaseEnded,
                K::PhaseStarted,
                K::PhaseEnded,
                K::PhaseStarted,
                K::ModeSwitched,
                K::PhaseEnded,
                K::Deleted,
            ]
        );
    });
}

#[test]
fn steps_from_a_recorded_step_are_replayed_then_live_without_gap_or_duplicate() {
    let server = ServerProcess::start(&["--sim", "1"]);
    rt().block_on(async {
        let client = Client::connect(&server.url(), "replayer").await.unwrap();
        let s = client
            .create_session(SessionOptions::new(&["sim-0"]).record(true).reset(5, 0.1, 100.0))
            .await
            .unwrap();
        // What a live observer saw of the first 3000 steps.
        let mut live = s.steps(true).await.unwrap();
        s.run(vec![phase::washout(signal::uniform(0.0, 0.5, 9), 3000)], true)
            .await
            .unwrap();
        let mut seen = Vec::new();
        while seen.len() < 3000 {
            let e = next(&mut live).await;
            assert_eq!(e.skipped, 0, "a fast observer of a short run misses nothing");
            assert!(!e.replayed && e.server_time_unix_ns > 0);
            seen.push(e);
        }
        drop(live);

        // From step 1000: the recording first, then live steps of a run that goes on.
        let mut from = s
            .steps_with(StepsOptions {
                include_state: true,
                from_step: Some(1000),
                ..StepsOptions::default()
            })
            .await
            .unwrap();
        s.run(vec![phase::washout(signal::uniform(0.0, 0.5, 10), 40_000)], false)
            .await
            .unwrap();
        let mut n = 1000;
        let (mut replayed, mut live_count) = (0u64, 0u64);
        let mut became_live_at = None;
        let mut replayed_again = 0u64;
        while n < 30_000 {
            let e = next(&mut from).await;
            assert_eq!(e.n, n, "no gap, no duplicate");
            assert_eq!(e.skipped + e.decimated, 0, "nothing is skipped");
            if let Some(was) = seen.get(n as usize) {
                // A replayed step equals what was streamed live (the state rebuilt from
                // the recorded sensors included).
                assert!(e.replayed);
                assert_eq!((&e.u_mpa, &e.load_n, &e.state), (&was.u_mpa, &was.load_n, &was.state));
            }
            if e.replayed {
                replayed += 1;
                if became_live_at.is_some() {
                    replayed_again += 1;
                }
            } else {
                assert!(e.server_time_unix_ns > 0);
                live_count += 1;
                became_live_at.get_or_insert(n);
            }
            n += 1;
            // A pause: the reader falls further behind than the live buffers hold and is
            // caught up from the recording, still without a gap.
            if n == 10_000 {
                tokio::time::sleep(Duration::from_secs(4)).await;
            }
        }
        println!(
            "from step 1000: {replayed} replayed ({replayed_again} after the pause), {live_count} live, the first at step {became_live_at:?}"
        );
        assert!(replayed >= 2000, "steps 1000..3000 come from the recording");
        // Where the replay meets the live steps depends on how far the session ran before
        // the first read of the recording (on a loaded machine, past step 10,000 at times);
        // that it does, without a gap, is the property.
        assert!(became_live_at.is_some(), "the replay meets the live steps");
        s.stop().await.unwrap();
        s.delete().await.unwrap();
    });
}

#[test]
fn max_rate_hz_decimates_steps_and_samples_and_counts_what_it_leaves_out() {
    let server = ServerProcess::start(&["--sim", "1"]);
    rt().block_on(async {
        let client = Client::connect(&server.url(), "slowly").await.unwrap();
        let s = client
            .create_session(SessionOptions::new(&["sim-0"]).reset(5, 0.1, 100.0))
            .await
            .unwrap();
        // Before the streams open: the server passes their first events after this.
        let opened = std::time::Instant::now();
        let mut steps = s
            .steps_with(StepsOptions {
                max_rate_hz: Some(10.0),
                ..StepsOptions::default()
            })
            .await
            .unwrap();
        let mut samples = client.stream_samples_at(&["sim-0"], Some(10.0)).await.unwrap();
        s.run(vec![phase::washout(signal::uniform(0.0, 0.5, 9), 200_000)], false)
            .await
            .unwrap();
        let events = 20u64;
        let (mut accounted, mut decimated, mut first, mut last, mut time) = (0u64, 0u64, None, 0u64, 0u64);
        for _ in 0..events {
            let e = next(&mut steps).await;
            assert!(
                e.server_time_unix_ns >= time,
                "server times go forward: {} after {time}",
                e.server_time_unix_ns
            );
            time = e.server_time_unix_ns;
            if first.is_none() {
                first = Some(e.n);
            } else {
                accounted += 1 + e.decimated + e.skipped;
                decimated += e.decimated;
            }
            last = e.n;
        }
        let first = first.unwrap();
        assert_eq!(
            accounted,
            last - first,
            "every step between the first and the last is accounted for"
        );
        assert!(decimated > 0, "steps were left out and counted");
        // At most one event per 100 ms: the server passed the 20 events at least 19 × 100 ms
        // apart, all after the streams opened (a lower bound, which load can only lengthen).
        let took = opened.elapsed();
        assert!(
            took >= Duration::from_millis(100) * (events as u32 - 1),
            "{events} events at 10 Hz in {took:?}"
        );
        println!("{events} events at 10 Hz in {took:?}: steps {first}..={last}, {decimated} decimated");
        let a = next(&mut samples).await;
        let b = next(&mut samples).await;
        assert!(b.decimated > 0 && b.server_time_unix_ns >= a.server_time_unix_ns);
        s.stop().await.unwrap();

        // Bad requests.
        let err = |r: Result<_, pamrc_client::Error>| match r {
            Err(pamrc_client::Error::Status(st)) => st,
            other => panic!("expected an error status, got {other:?}"),
        };
        let st = err(s
            .steps_with(StepsOptions {
                max_rate_hz: Some(-1.0),
                ..StepsOptions::default()
            })
            .await
            .map(|_| ()));
        assert_eq!(st.code(), Code::InvalidArgument);
        assert!(st.message().contains("max_rate_hz"), "{}", st.message());
        let st = err(s
            .steps_with(StepsOptions {
                from_step: Some(0),
                ..StepsOptions::default()
            })
            .await
            .map(|_| ()));
        assert_eq!(st.code(), Code::FailedPrecondition);
        assert!(st.message().contains("record"), "{}", st.message());
        s.delete().await.unwrap();
    });
}
