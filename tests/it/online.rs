//! Online readout learning through a real server process (issue 26): a session learns its
//! readout with RLS while teacher forced, goes on learning with FORCE while the loop is
//! closed on that readout, and its versioned readout is read back and restored; settings
//! the server cannot run are refused with INVALID_ARGUMENT naming the field.

use pamrc_client::{phase, proto, signal, Client, SessionOptions};
use tokio_stream::StreamExt;
use tonic::Code;

use super::util::{rt, ServerProcess};

/// The weights of a readout document (`readout.weights` of its JSON).
fn weights(doc: &proto::ReadoutDocument) -> Vec<f64> {
    let v: serde_json::Value = serde_json::from_str(&doc.json).expect("the document is JSON");
    v["readout"]["weights"]
        .as_array()
        .expect("readout.weights")
        .iter()
        .map(|w| w.as_f64().expect("a weight"))
        .collect()
}

#[test]
fn a_session_learns_online_in_closed_loop_and_its_versioned_readout_is_read_back_and_restored() {
    let server = ServerProcess::start(&["--sim", "1", "--readout-snapshot-every-steps", "100"]);
    rt().block_on(async {
        let client = Client::connect(&server.url(), "online-test").await.unwrap();
        let s = client
            .create_session(SessionOptions::new(&["sim-0"]).reset(11, 0.1, 100.0).record(true))
            .await
            .unwrap();
        // The limit cycle of Fig. 6 (a 1.2 s sine): 300 steps of washout, then 1,500 steps
        // teacher forced while RLS learns from zero weights (no COLLECT, no TRAIN).
        let sine = signal::sine(0.2, 0.3, 1.2);
        let learned = s
            .run(
                vec![
                    phase::washout(sine.clone(), 300),
                    phase::online(
                        phase::offset(phase::open(sine.clone(), 1500), 300),
                        phase::rls(1.0, 1.0),
                    ),
                ],
                true,
            )
            .await
            .unwrap();
        let open = &learned.results[1];
        assert_eq!(open.online_updates, 1500, "{open:?}");
        // Versions: the zero readout the phase starts from is 1, each update one more.
        assert_eq!(open.readout_version, 1501, "{open:?}");
        let nmse_open = open.nmse.expect("an OPEN phase with a target has an NMSE");
        assert!(nmse_open < 0.05, "RLS teacher forced: a-priori NMSE {nmse_open}");
        let doc = s.readout().await.unwrap();
        assert_eq!((doc.version, doc.step), (1501, 1800), "{:?}", doc.kept_versions);
        // A snapshot after the first update (step 301), then one every 100 steps, and the
        // phase's end.
        assert_eq!(doc.kept_versions.first(), Some(&2), "{:?}", doc.kept_versions);
        assert_eq!(doc.kept_versions.last(), Some(&1501), "{:?}", doc.kept_versions);
        assert!(
            doc.kept_versions.windows(2).all(|w| w[0] < w[1]),
            "{:?}",
            doc.kept_versions
        );
        let first = s.readout_version(Some(2)).await.unwrap();
        assert_eq!((first.version, first.step), (2, 301));
        assert_ne!(weights(&first), weights(&doc), "one update is not 1,500");

        // FORCE: the loop closed on the readout, the sine's continuation as the target,
        // resuming the RLS learner (its P). Steps stream with their readout version.
        let mut events = s
            .run_protocol(
                vec![phase::online(
                    phase::offset(phase::closed_with(sine.clone(), 600), 1800),
                    proto::OnlineLearning {
                        resume: true,
                        ..phase::force(1.0, 1.0)
                    },
                )],
                true,
            )
            .await
            .unwrap();
        let (mut steps, mut last_version, mut closed_result) = (0u64, 0u64, None);
        while let Some(ev) = tokio::time::timeout(std::time::Duration::from_secs(120), events.next())
            .await
            .expect("the protocol streams within 120 s")
        {
            match ev.unwrap().event {
                Some(proto::protocol_event::Event::Step(e)) => {
                    assert!(e.closed, "step {} ran open", e.n);
                    assert!(e.readout_version > last_version, "versions must grow: {e:?}");
                    let change = e.weight_change_norm.expect("every step of the phase updates");
                    assert!(change.is_finite(), "{e:?}");
                    last_version = e.readout_version;
                    steps += 1;
                }
                Some(proto::protocol_event::Event::PhaseDone(r)) => closed_result = Some(r),
                _ => {}
            }
        }
        let closed = closed_result.expect("the phase's result");
        assert!(steps > 0, "no step event arrived");
        assert_eq!(
            (closed.online_updates, closed.readout_version),
            (600, 2101),
            "{closed:?}"
        );
        let nmse_closed = closed.nmse.expect("a CLOSED phase that learns online has an NMSE");
        // Against the sine's continuation in phase; measured 0.185 (the loop holds the
        // cycle, its phase wanders a little). A loop that lost the cycle scores near 1 or
        // more, one that diverged is not finite.
        assert!(nmse_closed < 0.5, "FORCE in closed loop: a-priori NMSE {nmse_closed}");

        // A version no longer kept: NOT_FOUND, naming what is kept.
        let kept = s.readout().await.unwrap().kept_versions;
        let gone = (1..*kept.last().unwrap()).find(|v| !kept.contains(v)).unwrap();
        let e = s.readout_version(Some(gone)).await.unwrap_err();
        assert_eq!(e.code(), Some(Code::NotFound), "{e:?}");
        assert!(e.to_string().contains("kept_versions"), "{e}");

        // Restoring the snapshot after the first update: its weights, as a new version.
        let restored = s.put_readout(&first.json).await.unwrap();
        assert_eq!(restored.version, 2102);
        assert_eq!(weights(&s.readout().await.unwrap()), weights(&first));

        // The recording keeps the weight trajectory: every snapshot the session kept.
        let id = s.refresh().await.unwrap().recording_id;
        s.delete().await.unwrap();
        let info = client.recording(&id).await.unwrap();
        let manifest: serde_json::Value = serde_json::from_str(&info.manifest_json).unwrap();
        let parts = manifest["readout_parts"].as_array().expect("readout_parts");
        assert!(!parts.is_empty(), "{manifest}");
        // At least the RLS phase's 15 (steps 301, 401, ..., 1701 and its end), FORCE's six
        // (1900, ..., 2400) and the put one.
        let rows = manifest["readout_rows"].as_u64().expect("readout_rows");
        assert!(rows > 15 + 6, "{rows} snapshots in {manifest}");
    });
}

#[test]
fn online_settings_the_server_cannot_run_are_invalid_arguments_naming_the_field() {
    let server = ServerProcess::start(&["--sim", "1", "--max-online-work-per-s", "1000"]);
    rt().block_on(async {
        let client = Client::connect(&server.url(), "online-test").await.unwrap();
        let s = client.create_session(SessionOptions::new(&["sim-0"])).await.unwrap();
        let sine = signal::sine(0.2, 0.3, 1.2);
        s.run(vec![phase::washout(sine.clone(), 50)], true).await.unwrap();
        let open = |online: proto::OnlineLearning| phase::online(phase::open(sine.clone(), 100), online);
        let cases = [
            ("forgetting factor 0", open(phase::rls(0.0, 1.0)), "forgetting_factor"),
            (
                "forgetting factor above 1",
                open(phase::rls(1.5, 1.0)),
                "forgetting_factor",
            ),
            ("alpha 0", open(phase::rls(1.0, 0.0)), "alpha"),
            ("normalised LMS rate 2", open(phase::lms(2.0)), "learning_rate"),
            (
                "every 0 steps",
                open(proto::OnlineLearning {
                    every_steps: Some(0),
                    ..phase::lms(0.1)
                }),
                "every_steps",
            ),
            ("FORCE in an open phase", open(phase::force(1.0, 1.0)), "learner"),
            ("no learner", open(proto::OnlineLearning::default()), "online.learner"),
            // D = 20 at tau = 0.1 s: RLS every step costs ~1e4 multiply-adds per second
            // against the bound of 1000 this server was given.
            (
                "RLS too costly for the update rate",
                open(phase::rls(1.0, 1.0)),
                "online.every_steps",
            ),
        ];
        for (what, p, field) in cases {
            let e = s.run(vec![p], true).await.unwrap_err();
            assert_eq!(e.code(), Some(Code::InvalidArgument), "{what}: {e:?}");
            assert!(e.to_string().contains(field), "{what}: {e}");
        }
        // Nothing of it ran, nor left a readout behind.
        let info = s.refresh().await.unwrap();
        assert_eq!((info.steps, info.has_readout), (50, false), "{info:?}");
    });
}
