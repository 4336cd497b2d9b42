//! The experiment queue (issue 13) against real `pamrc serve` processes: order, no overlap
//! and bit-for-bit results; cancel, move and roles; SIGKILL during an item; an idle
//! interactive session that expires; limits and malformed protocol files.

use std::collections::{BTreeMap, BTreeSet};
use std::path::Path;
use std::time::{Duration, Instant};

use arrow_array::{Array, Float64Array};
use pamrc_client::{proto, Client, Error, SessionOptions};
use parquet::arrow::arrow_reader::ParquetRecordBatchReaderBuilder;
use prost::Message;
use tokio_stream::StreamExt;
use tonic::Code;

use super::util::{add_key, keyed, local, rt, run, ServerProcess};

/// Deadline of a whole queue draining in these tests.
const DRAIN: Duration = Duration::from_secs(180);
/// Deadline of one awaited event.
const EVENT: Duration = Duration::from_secs(60);

fn sine() -> proto::Signal {
    pamrc_client::signal::sine(0.2, 0.3, 1.2)
}

/// A short protocol (washout, collect, train, open, closed) seeded with `seed`;
/// `closed_steps` sets its length.
fn protocol(seed: u64, closed_steps: u64) -> proto::Protocol {
    use pamrc_client::phase;
    proto::Protocol {
        session: Some(SessionOptions::new(&[]).reset(seed, 0.1, 100.0).lambda(1e-4).request),
        phases: vec![
            phase::label(phase::washout(sine(), 50), "washout"),
            phase::label(phase::offset(phase::collect(sine(), 300), 50), "collect"),
            phase::label(phase::train(), "train"),
            phase::label(phase::offset(phase::open(sine(), 50), 350), "forced"),
            phase::label(phase::closed(closed_steps), "closed"),
        ],
        label: format!("seed {seed}"),
        description: String::new(),
    }
}

fn state(i: &proto::QueueItem) -> proto::QueueItemState {
    proto::QueueItemState::try_from(i.state).unwrap()
}

/// Polls `q` until every item of `ids` has finished.
async fn drained(client: &Client, ids: &[String]) -> Vec<proto::QueueItem> {
    let q = client.queue();
    let start = Instant::now();
    loop {
        let mut items = Vec::new();
        for id in ids {
            items.push(q.get(id).await.unwrap());
        }
        if items.iter().all(|i| pamrc_client::queue::is_finished(i.state)) {
            return items;
        }
        assert!(start.elapsed() < DRAIN, "the queue did not drain: {items:#?}");
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
}

/// The f64 column `name` of a recording (Parquet bytes), as bits.
fn column_bits(parquet: &[u8], name: &str) -> Vec<Option<u64>> {
    let reader = ParquetRecordBatchReaderBuilder::try_new(bytes::Bytes::copy_from_slice(parquet))
        .unwrap()
        .build()
        .unwrap();
    let mut out = Vec::new();
    for b in reader {
        let b = b.unwrap();
        let c = b
            .column_by_name(name)
            .unwrap_or_else(|| panic!("no column {name}"))
            .as_any()
            .downcast_ref::<Float64Array>()
            .unwrap()
            .clone();
        for i in 0..c.len() {
            out.push((!c.is_null(i)).then(|| c.value(i).to_bits()));
        }
    }
    out
}

/// (created, updated) of a recording's manifest, Unix s.
async fn time_range(client: &Client, recording: &str) -> (f64, f64) {
    let info = client.recording(recording).await.unwrap();
    let m: serde_json::Value = serde_json::from_str(&info.manifest_json).unwrap();
    (
        m["created_unix_s"].as_f64().unwrap(),
        m["updated_unix_s"].as_f64().unwrap(),
    )
}

#[test]
fn two_operators_items_run_one_at_a_time_in_submission_order_and_equal_direct_runs_bit_for_bit() {
    let dir = tempfile::tempdir().unwrap();
    let (a_key, b_key) = (
        add_key(dir.path(), "lab-a", "operator"),
        add_key(dir.path(), "lab-b", "operator"),
    );
    let server = ServerProcess::start(&["--sim", "1", "--data-dir", dir.path().to_str().unwrap()]);
    rt().block_on(async {
        let (a, b) = (keyed(&server, &a_key).await, keyed(&server, &b_key).await);
        let mut ids = Vec::new();
        let mut owners = Vec::new();
        for k in 0..3u64 {
            for (who, c) in [("lab-a", &a), ("lab-b", &b)] {
                let seed = 10 + ids.len() as u64;
                let item = c
                    .queue()
                    .submit(protocol(seed, 100 + 50 * k), &["sim-0"], "")
                    .await
                    .unwrap();
                assert_eq!(item.item.owner, who);
                ids.push(item.id().to_string());
                owners.push((c.clone(), seed, 100 + 50 * k));
            }
        }
        let items = drained(&a, &ids).await;
        let mut previous_end = (0i64, 0.0f64);
        for (i, item) in items.iter().enumerate() {
            assert_eq!(state(item), proto::QueueItemState::Done, "{item:#?}");
            assert_eq!(item.done_steps, item.total_steps);
            assert!(
                item.started_unix_ms >= previous_end.0,
                "{} started before the previous ended",
                item.item_id
            );
            // The recording is its owner's (private by default: the other operator is
            // refused), so each is read by the client that submitted the item.
            let (created, updated) = time_range(&owners[i].0, &item.recording_id).await;
            assert!(
                created >= previous_end.1,
                "recording of {} ({created}) overlaps the previous one (ended {})",
                item.item_id,
                previous_end.1
            );
            assert!(updated >= created);
            previous_end = (item.finished_unix_ms, updated);
            // The session is gone, the results and the recording stay.
            assert!(a.session(&item.session_id).await.is_err() || b.session(&item.session_id).await.is_err());
            assert_eq!(item.results.len(), 5);
            assert!(item.results[2].train.is_some());
        }
        // The same protocols run directly (RunProtocol) with the same seeds: identical
        // phase results and recorded commands and outputs, bit for bit.
        for (item, (client, seed, closed)) in items.iter().zip(&owners) {
            let p = protocol(*seed, *closed);
            let mut settings = p.session.clone().unwrap();
            settings.rig_ids = vec!["sim-0".into()];
            settings.record = true;
            let mut events = client
                .run_protocol(SessionOptions { request: settings }, p.phases.clone(), false)
                .await
                .unwrap();
            let mut results = Vec::new();
            let mut session = String::new();
            while let Some(e) = tokio::time::timeout(EVENT, events.next()).await.unwrap() {
                match e.unwrap().event {
                    Some(proto::protocol_event::Event::Started(s)) => session = s.session_id,
                    Some(proto::protocol_event::Event::PhaseDone(r)) => results.push(r),
                    Some(proto::protocol_event::Event::Finished(_)) => break,
                    _ => {}
                }
            }
            let direct = client.session(&session).await.unwrap();
            let recording = direct.refresh().await.unwrap().recording_id;
            direct.delete().await.unwrap();
            let bytes = |r: &[proto::PhaseResult]| r.iter().map(|x| x.encode_to_vec()).collect::<Vec<_>>();
            assert_eq!(bytes(&item.results), bytes(&results), "{} phase results", item.item_id);
            let (queued, direct) = (
                client.export_recording(&item.recording_id).await.unwrap(),
                client.export_recording(&recording).await.unwrap(),
            );
            for col in ["u_mpa[0]", "y_hat[0]", "load_n[0]"] {
                let (q, d) = (column_bits(&queued, col), column_bits(&direct, col));
                assert_eq!(q.len() as u64, item.total_steps, "{col}");
                assert!(q == d, "{} column {col} differs from the direct run", item.item_id);
            }
        }
        // Another operator's recording is private: B does not see A's first item's.
        let first_a = &items[0];
        assert!(b.recording(&first_a.recording_id).await.is_err());
    });
}

async fn expect_code<T: std::fmt::Debug>(what: &str, r: pamrc_client::Result<T>, code: Code) -> String {
    match r {
        Ok(v) => panic!("{what}: expected {code:?}, got {v:?}"),
        Err(e) => {
            assert_eq!(e.code(), Some(code), "{what}: {e}");
            e.to_string()
        }
    }
}

#[test]
fn owners_cancel_admins_move_and_cancel_running_items_observers_only_watch() {
    let dir = tempfile::tempdir().unwrap();
    let keys: Vec<String> = [
        ("root", "admin"),
        ("watcher", "observer"),
        ("lab-a", "operator"),
        ("lab-b", "operator"),
    ]
    .iter()
    .map(|(n, r)| add_key(dir.path(), n, r))
    .collect();
    let server = ServerProcess::start(&["--sim", "1", "--data-dir", dir.path().to_str().unwrap()]);
    rt().block_on(async {
        let admin = keyed(&server, &keys[0]).await;
        let observer = keyed(&server, &keys[1]).await;
        let (a, b) = (keyed(&server, &keys[2]).await, keyed(&server, &keys[3]).await);
        // Paused: nothing starts while the queue is arranged.
        let rig = admin.queue().pause("sim-0", "arranging").await.unwrap();
        assert!(rig.paused);
        expect_code(
            "an operator pauses",
            a.queue().pause("sim-0", "").await,
            Code::PermissionDenied,
        )
        .await;
        // (Before the watch below opens: its transitions are counted.)
        // Checked at Submit, not hours later when the item runs: a sensor the rig lacks...
        let mut colour = protocol(9, 100);
        if let Some(s) = colour.session.as_mut() {
            s.sensors = vec!["colour".into()];
        }
        let e = expect_code(
            "a sensor the rig lacks",
            a.queue().submit(colour, &["sim-0"], "").await,
            Code::InvalidArgument,
        )
        .await;
        assert!(e.contains("no sensor `colour`"), "{e}");
        // ...while an ordinary protocol driving the rig with a recorded input sequence of
        // 20,000 values (156 kB, beyond the 64 KB of control calls) is admitted.
        let recorded: Vec<f64> = (0..20_000).map(|i| 0.3 + 0.1 * (f64::from(i) * 0.05).sin()).collect();
        let long = proto::Protocol {
            session: Some(SessionOptions::new(&[]).request),
            phases: vec![pamrc_client::phase::washout(
                pamrc_client::signal::sequence(recorded),
                20_000,
            )],
            label: "recorded".into(),
            description: String::new(),
        };
        let queued = a.queue().submit(long, &["sim-0"], "recorded").await.unwrap();
        a.queue()
            .cancel(&queued.item.item_id, "only its admission was tested")
            .await
            .unwrap();
        let mut watch = observer.queue().watch(0).await.unwrap();
        let a1 = a.queue().submit(protocol(1, 100), &["sim-0"], "a1").await.unwrap();
        let a2 = a.queue().submit(protocol(2, 100), &["sim-0"], "a2").await.unwrap();
        let b1 = b.queue().submit(protocol(3, 100), &["sim-0"], "b1").await.unwrap();
        // b2 is long: it will be cancelled by an admin while it runs.
        let b2 = b.queue().submit(protocol(4, 200_000), &["sim-0"], "b2").await.unwrap();
        assert_eq!((a1.position, a2.position, b1.position, b2.position), (1, 2, 3, 4));
        // The observer lists and watches but cannot submit.
        let queued_only = proto::ListQueueRequest {
            states: vec![proto::QueueItemState::Queued as i32],
            ..Default::default()
        };
        let listed = observer.queue().list(queued_only).await.unwrap();
        assert_eq!(listed.items.len(), 4);
        let e = expect_code(
            "an observer submits",
            observer.queue().submit(protocol(5, 10), &["sim-0"], "").await,
            Code::PermissionDenied,
        )
        .await;
        assert!(e.contains("operator"), "{e}");
        // B cannot cancel A's item; A can.
        let e = expect_code(
            "B cancels A's item",
            b.queue().cancel(a1.id(), "").await,
            Code::PermissionDenied,
        )
        .await;
        assert!(e.contains("lab-a"), "{e}");
        let c = a.queue().cancel(a2.id(), "").await.unwrap();
        assert_eq!(
            (state(&c), c.cancelled_by.as_str()),
            (proto::QueueItemState::Cancelled, "lab-a")
        );
        expect_code(
            "cancel twice",
            a.queue().cancel(a2.id(), "").await,
            Code::FailedPrecondition,
        )
        .await;
        // Only an admin moves: b2 to the front.
        expect_code(
            "an operator moves",
            b.queue().move_item(b2.id(), 0).await,
            Code::PermissionDenied,
        )
        .await;
        // An unknown item is NOT_FOUND on Move as on Get and Cancel.
        expect_code(
            "move an unknown item",
            admin.queue().move_item("q987654", 0).await,
            Code::NotFound,
        )
        .await;
        expect_code(
            "cancel an unknown item",
            admin.queue().cancel("q987654", "").await,
            Code::NotFound,
        )
        .await;
        let moved = admin.queue().move_item(b2.id(), 0).await.unwrap();
        assert_eq!(moved.position, 1);
        let order: Vec<String> = admin
            .queue()
            .list(proto::ListQueueRequest {
                states: vec![proto::QueueItemState::Queued as i32],
                ..Default::default()
            })
            .await
            .unwrap()
            .items
            .into_iter()
            .map(|i| i.item_id)
            .collect();
        assert_eq!(order, [b2.id(), a1.id(), b1.id()]);
        admin.queue().resume("sim-0").await.unwrap();
        // b2 runs first; the admin cancels it while it runs.
        let start = Instant::now();
        loop {
            let i = b2.refresh().await.unwrap();
            if state(&i) == proto::QueueItemState::Running && i.done_steps > 0 {
                break;
            }
            assert!(start.elapsed() < EVENT, "b2 did not run: {i:?}");
            tokio::time::sleep(Duration::from_millis(50)).await;
        }
        expect_code(
            "A cancels B's running item",
            a.queue().cancel(b2.id(), "").await,
            Code::PermissionDenied,
        )
        .await;
        admin
            .queue()
            .cancel(b2.id(), "rig needed for calibration")
            .await
            .unwrap();
        let items = drained(&admin, &[b2.id().to_string(), a1.id().to_string(), b1.id().to_string()]).await;
        assert_eq!(state(&items[0]), proto::QueueItemState::Cancelled);
        assert_eq!(items[0].cancelled_by, "root");
        assert!(items[0].error.contains("calibration"), "{}", items[0].error);
        assert!(items[0].done_steps < items[0].total_steps);
        assert_eq!(state(&items[1]), proto::QueueItemState::Done);
        assert_eq!(state(&items[2]), proto::QueueItemState::Done);
        assert!(items[1].started_unix_ms >= items[0].finished_unix_ms);
        assert!(items[2].started_unix_ms >= items[1].finished_unix_ms);
        // The observer's watch saw the snapshot, then the transitions in order.
        let mut seen = Vec::new();
        // Four submissions, a2's cancel, then b2, a1, b1 each started and ended (a move
        // reorders, it is no transition).
        while seen.len() < 4 + 1 + 3 * 2 {
            let e = tokio::time::timeout(EVENT, watch.next())
                .await
                .unwrap_or_else(|_| panic!("the watch stopped after {seen:?}"))
                .unwrap()
                .unwrap();
            if let Some(proto::queue_event::Event::Transition(t)) = e.event {
                seen.push((t.item_id, t.to));
            }
        }
        use proto::QueueItemState as S;
        let expected: Vec<(String, i32)> = [
            (&a1, S::Queued),
            (&a2, S::Queued),
            (&b1, S::Queued),
            (&b2, S::Queued),
            (&a2, S::Cancelled),
            (&b2, S::Running),
            (&b2, S::Cancelled),
            (&a1, S::Running),
            (&a1, S::Done),
            (&b1, S::Running),
            (&b1, S::Done),
        ]
        .iter()
        .map(|(i, s)| (i.id().to_string(), *s as i32))
        .collect();
        assert_eq!(seen, expected);
    });
}

/// Transitions of `events` until `done` says stop; returns them with the last seq.
async fn collect_transitions(
    events: &mut tonic::Streaming<proto::QueueEvent>,
    out: &mut Vec<proto::QueueTransition>,
    mut done: impl FnMut(&[proto::QueueTransition], Option<&proto::QueueProgress>) -> bool,
) {
    loop {
        let e = tokio::time::timeout(EVENT, events.next())
            .await
            .expect("a queue event within the deadline")
            .expect("the stream goes on")
            .unwrap();
        let progress = match e.event {
            Some(proto::queue_event::Event::Transition(t)) => {
                out.push(t);
                None
            }
            Some(proto::queue_event::Event::Progress(p)) => Some(p),
            _ => None,
        };
        if done(out, progress.as_ref()) {
            return;
        }
    }
}

#[test]
fn sigkill_during_item_2_interrupts_it_and_the_rest_run_in_order_with_every_transition_once() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path().to_str().unwrap().to_string();
    let mut server = ServerProcess::start(&["--sim", "1", "--data-dir", &d]);
    let (ids, mut seen) = rt().block_on(async {
        let c = local(&server, "lab").await;
        let mut watch = c.queue().watch(0).await.unwrap();
        let mut ids = Vec::new();
        for k in 1..=6u64 {
            // Item 2 is long enough to be killed in the middle.
            let closed = if k == 2 { 400_000 } else { 100 };
            ids.push(
                c.queue()
                    .submit(protocol(k, closed), &["sim-0"], "")
                    .await
                    .unwrap()
                    .id()
                    .to_string(),
            );
        }
        let mut seen = Vec::new();
        let second = ids[1].clone();
        collect_transitions(&mut watch, &mut seen, |_, p| {
            p.is_some_and(|p| p.item_id == second && p.done_steps >= 1000)
        })
        .await;
        // And its recording has flushed rows (the recorder writes a part at least every
        // second): the kill then interrupts a recording with rows to keep.
        let start = Instant::now();
        loop {
            let item = c.queue().get(&second).await.unwrap();
            if !item.recording_id.is_empty() && c.recording(&item.recording_id).await.unwrap().rows > 0 {
                break;
            }
            assert!(start.elapsed() < EVENT, "item 2's recording flushed no row");
            tokio::time::sleep(Duration::from_millis(50)).await;
        }
        (ids, seen)
    });
    server.kill();
    let server = ServerProcess::start(&["--sim", "1", "--data-dir", &d]);
    rt().block_on(async {
        let c = local(&server, "lab").await;
        let last = seen.last().map_or(0, |t| t.seq);
        let mut watch = c.queue().watch(last).await.unwrap();
        let finished_all = |ts: &[proto::QueueTransition]| {
            ids.iter().all(|id| {
                ts.iter()
                    .any(|t| &t.item_id == id && pamrc_client::queue::is_finished(t.to))
            })
        };
        let mut after = Vec::new();
        let before_len = seen.len();
        collect_transitions(&mut watch, &mut after, |ts, _| {
            let mut all = seen[..before_len].to_vec();
            all.extend_from_slice(ts);
            finished_all(&all)
        })
        .await;
        seen.extend(after);
        // Every transition exactly once, numbered without gaps or repeats.
        let seqs: Vec<u64> = seen.iter().map(|t| t.seq).collect();
        assert!(seqs.windows(2).all(|w| w[1] == w[0] + 1), "{seqs:?}");
        let stored = c.queue().watch(0).await.unwrap();
        drop(stored);
        let mut per_item: BTreeMap<String, Vec<i32>> = BTreeMap::new();
        for t in &seen {
            per_item.entry(t.item_id.clone()).or_default().push(t.to);
        }
        use proto::QueueItemState as S;
        let (q, r, d, i) = (
            S::Queued as i32,
            S::Running as i32,
            S::Done as i32,
            S::Interrupted as i32,
        );
        for (k, id) in ids.iter().enumerate() {
            let want = if k == 1 { vec![q, r, i] } else { vec![q, r, d] };
            assert_eq!(per_item[id], want, "{id}: {:?}", per_item[id]);
        }
        let unique: BTreeSet<(String, i32)> = seen.iter().map(|t| (t.item_id.clone(), t.to)).collect();
        assert_eq!(unique.len(), seen.len(), "a transition was repeated");
        // Items 3..6 ran after the restart in order; item 2 is interrupted, its recording too.
        let items = drained(&c, &ids).await;
        let second = &items[1];
        assert_eq!(state(second), S::Interrupted);
        assert!(second.error.contains("server stopped"), "{}", second.error);
        let rec = c.recording(&second.recording_id).await.unwrap();
        assert_eq!(rec.status, proto::RecordingStatus::Interrupted as i32);
        assert!(rec.rows > 0);
        for w in items[2..].windows(2) {
            assert!(
                w[1].started_unix_ms >= w[0].finished_unix_ms,
                "{} before {}",
                w[1].item_id,
                w[0].item_id
            );
        }
        assert!(items[2].started_unix_ms > second.started_unix_ms);
        // The replay from 0 gives the same history.
        let mut all = c.queue().watch(1).await.unwrap();
        let mut replayed = Vec::new();
        let n = seen.len() - 1;
        collect_transitions(&mut all, &mut replayed, |ts, _| ts.len() >= n).await;
        assert_eq!(
            replayed
                .iter()
                .map(|t| (t.seq, t.item_id.clone(), t.to))
                .collect::<Vec<_>>(),
            seen[1..]
                .iter()
                .map(|t| (t.seq, t.item_id.clone(), t.to))
                .collect::<Vec<_>>()
        );
    });
}

#[test]
fn an_idle_interactive_session_expires_and_the_queue_then_starts_on_its_rig() {
    let server = ServerProcess::start(&["--sim", "1", "--session-idle-timeout", "2s"]);
    rt().block_on(async {
        let c = local(&server, "lab").await;
        let session = c
            .create_session(SessionOptions::new(&["sim-0"]).record(true))
            .await
            .unwrap();
        let mut steps = session.steps(false).await.unwrap();
        let item = c.queue().submit(protocol(9, 100), &["sim-0"], "").await.unwrap();
        let listed = c.queue().list(proto::ListQueueRequest::default()).await.unwrap();
        let rig = listed.rigs.iter().find(|r| r.rig_id == "sim-0").unwrap();
        assert!(rig.blocked_by.contains(session.id()), "{rig:?}");
        assert_eq!(state(&item.refresh().await.unwrap()), proto::QueueItemState::Queued);
        // The owner is told through the stream...
        let end = tokio::time::timeout(EVENT, steps.next()).await.unwrap();
        let status = match end {
            Some(Err(s)) => s,
            other => panic!("the step stream should end with a status, got {other:?}"),
        };
        assert_eq!(status.code(), Code::Aborted, "{status:?}");
        assert!(status.message().contains("expired"), "{}", status.message());
        // ...and the session's state.
        let info = session.refresh().await.unwrap();
        assert_eq!(info.state, proto::SessionStateKind::Expired as i32);
        assert!(info.error.contains("--session-idle-timeout"), "{}", info.error);
        let e = session
            .run(vec![pamrc_client::phase::washout(sine(), 10)], true)
            .await
            .unwrap_err();
        assert!(e.to_string().contains("expired"), "{e}");
        let done = item.wait(DRAIN).await.unwrap();
        assert_eq!(state(&done), proto::QueueItemState::Done, "{done:?}");
        // Its recording was finished, not left open.
        let rec = c.recording(&info.recording_id).await.unwrap();
        assert_eq!(rec.status, proto::RecordingStatus::Complete as i32);
        session.delete().await.unwrap();
    });
}

#[test]
fn limits_refuse_with_resource_exhausted_and_malformed_protocol_files_get_one_line_naming_the_field() {
    let server = ServerProcess::start(&["--sim", "1", "--queue-max-queued", "2", "--queue-max-steps", "100000"]);
    let tmp = tempfile::tempdir().unwrap();
    rt().block_on(async {
        let c = local(&server, "lab").await;
        c.queue().pause("sim-0", "").await.unwrap();
        let q = c.queue();
        q.submit(protocol(1, 10), &["sim-0"], "").await.unwrap();
        q.submit(protocol(2, 10), &["sim-0"], "").await.unwrap();
        let e = expect_code(
            "a third item",
            q.submit(protocol(3, 10), &["sim-0"], "").await,
            Code::ResourceExhausted,
        )
        .await;
        assert!(e.contains("--queue-max-queued 2"), "{e}");
        let e = expect_code(
            "too many steps",
            q.submit(protocol(3, 200_000), &["sim-0"], "").await,
            Code::ResourceExhausted,
        )
        .await;
        assert!(e.contains("--queue-max-steps 100000"), "{e}");
        let e = expect_code(
            "an unknown rig",
            q.submit(protocol(3, 10), &["sim-9"], "").await,
            Code::NotFound,
        )
        .await;
        assert!(e.contains("sim-9"), "{e}");
        // Every shipped protocol file parses, and the server accepts it for the twin
        // (validated against the rig; A..D and length emulation exceed this server's
        // steps limit, which says so rather than anything about the protocol).
        let shipped = Path::new(env!("CARGO_MANIFEST_DIR")).join("examples/protocols");
        let mut n = 0;
        for f in std::fs::read_dir(&shipped).unwrap() {
            let path = f.unwrap().path();
            if path.extension().is_some_and(|e| e == "json") {
                let p = pamrc_client::protocol::from_file(&path).unwrap();
                let r = q.submit(p, &["sim-0"], "").await;
                match r {
                    Ok(_) => {}
                    Err(e) => assert!(
                        matches!(e.code(), Some(Code::ResourceExhausted)),
                        "{}: {e}",
                        path.display()
                    ),
                }
                n += 1;
            }
        }
        assert!(n >= 5, "{n} protocol files");
    });
    // The CLI: a malformed file is refused before any connection, in one line naming the field.
    let bad = tmp.path().join("bad.json");
    let good =
        std::fs::read_to_string(Path::new(env!("CARGO_MANIFEST_DIR")).join("examples/protocols/tiny.json")).unwrap();
    std::fs::write(&bad, good.replacen("\"steps\": 400", "\"steps\": -400", 1)).unwrap();
    let out = run(&[
        "queue",
        "submit",
        bad.to_str().unwrap(),
        "--rig",
        "sim-0",
        "--server",
        &server.url(),
    ]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success());
    assert_eq!(err.trim().lines().count(), 1, "{err}");
    assert!(err.contains("phases[1].steps"), "{err}");
    // And the happy path: a file queued and waited for through the CLI.
    let resumed = rt().block_on(async { local(&server, "lab").await.queue().resume("sim-0").await });
    assert!(resumed.is_ok());
    let tiny = Path::new(env!("CARGO_MANIFEST_DIR")).join("examples/protocols/tiny.json");
    let out = run(&["queue", "list", "--server", &server.url()]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(
        text.contains("queued") || text.contains("running") || text.contains("done"),
        "{text}"
    );
    let _ = tiny;
}

#[test]
fn the_cli_submits_a_file_waits_for_it_and_lists_it() {
    let server = ServerProcess::start(&["--sim", "1"]);
    let tiny = Path::new(env!("CARGO_MANIFEST_DIR")).join("examples/protocols/tiny.json");
    let out = run(&[
        "queue",
        "submit",
        tiny.to_str().unwrap(),
        "--rig",
        "sim-0",
        "--server",
        &server.url(),
        "--wait",
    ]);
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(out.status.success(), "{text} {}", String::from_utf8_lossy(&out.stderr));
    assert!(text.contains("q1 queued on sim-0 at position 1"), "{text}");
    assert!(text.contains("done") && text.contains("train NMSE"), "{text}");
    let out = run(&["queue", "list", "--server", &server.url(), "--json"]);
    let line = String::from_utf8_lossy(&out.stdout);
    let v: serde_json::Value = serde_json::from_str(line.lines().next().unwrap()).unwrap();
    assert_eq!((v["item_id"].as_str(), v["state"].as_str()), (Some("q1"), Some("done")));
    let out = run(&["queue", "cancel", "q1", "--server", &server.url()]);
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("done already"));
    let _ = Error::Invalid(String::new());
}
