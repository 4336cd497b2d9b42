//! Rig pools and bookings (issue 27) against real `pamrc serve` processes: a pool's items
//! run two at a time on its two rigs, first in first out; pools that cannot hold are refused
//! at start; a booking bars other principals (sessions, grants, queue items), warns and ends
//! a session in its way, makes an item that would overrun it wait, is in the iCalendar feed
//! (parsed by Python's `icalendar`) and survives a restart; bad bookings are refused with
//! what to fix.

use std::path::Path;
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};

use pamrc_client::{phase, proto, signal, Client, Error, SessionOptions};
use tokio_stream::StreamExt;
use tonic::Code;

use super::util::{add_key, http, keyed, local, rt, run, ServerProcess};

/// Deadline of a queue draining, of a booking's start, of one awaited event.
const DRAIN: Duration = Duration::from_secs(300);
const EVENT: Duration = Duration::from_secs(90);

fn now_ms() -> i64 {
    SystemTime::now().duration_since(UNIX_EPOCH).unwrap().as_millis() as i64
}

/// A recorded protocol of one washout phase of `steps` steps.
fn washout(steps: u64, label: &str) -> proto::Protocol {
    proto::Protocol {
        session: Some(SessionOptions::new(&[]).reset(1, 0.1, 100.0).record(true).request),
        phases: vec![phase::label(
            phase::washout(signal::sine(0.2, 0.3, 1.2), steps),
            "washout",
        )],
        label: label.to_string(),
        description: String::new(),
    }
}

fn code_and_message(e: &Error) -> (Option<Code>, String) {
    (e.code(), e.to_string())
}

/// Polls item `id` until it has finished.
async fn finished(client: &Client, id: &str) -> proto::QueueItem {
    let start = Instant::now();
    loop {
        let item = client.queue().get(id).await.unwrap();
        if pamrc_client::queue::is_finished(item.state) {
            return item;
        }
        assert!(
            start.elapsed() < DRAIN,
            "{id} did not finish within {DRAIN:?}: {item:?}"
        );
        tokio::time::sleep(Duration::from_millis(200)).await;
    }
}

#[test]
fn a_pool_runs_its_items_two_at_a_time_first_in_first_out_and_bad_pools_are_refused_at_start() {
    // Refused at start: a rig that is not equivalent (an arm's muscle beside a lone
    // twin), and a rig that never appears.
    for (args, says) in [
        (
            vec!["--sim", "1", "--sim-arm", "1", "--pool", "bad=sim-0,arm-0/flexor"],
            "is not equivalent to sim-0",
        ),
        (
            vec!["--sim", "1", "--pool", "p=sim-0,nosuch", "--pool-wait-s", "1"],
            "nosuch not seen",
        ),
    ] {
        let dir = tempfile::tempdir().unwrap();
        let mut all = vec![
            "serve",
            "--grpc",
            "127.0.0.1:0",
            "--data-dir",
            dir.path().to_str().unwrap(),
        ];
        all.extend(args.iter().copied());
        let out = run(&all);
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(!out.status.success(), "{args:?} started");
        assert!(err.contains(says), "{args:?}: {err}");
    }

    let server = ServerProcess::start(&["--sim", "2", "--pool", "std=sim-0,sim-1"]);
    rt().block_on(async {
        let ops = local(&server, "ops").await;
        let pools = ops.pools().await.unwrap();
        assert_eq!(pools.len(), 1, "{pools:?}");
        assert_eq!(pools[0].name, "std");
        assert_eq!(pools[0].free, 2);
        assert!(pools[0].members.iter().all(|m| m.online && m.compatible), "{pools:?}");
        // Both rigs paused while six items of three principals are queued, then resumed:
        // the first two start together, one on each rig.
        ops.queue().pause("sim-0", "loading").await.unwrap();
        ops.queue().pause("sim-1", "loading").await.unwrap();
        let mut ids = Vec::new();
        for k in 0..6 {
            let who = ["ana", "ben", "cai"][k % 3];
            let c = local(&server, who).await;
            let item = c
                .queue()
                .submit(washout(20_000, &format!("{who} {k}")), &["pool:std"], "")
                .await
                .unwrap();
            assert_eq!(item.item.requested_rig_ids, ["pool:std"]);
            ids.push(item.item.item_id.clone());
        }
        ops.queue().resume("sim-0").await.unwrap();
        ops.queue().resume("sim-1").await.unwrap();
        let mut done = Vec::new();
        for id in &ids {
            done.push(finished(&ops, id).await);
        }
        for (k, item) in done.iter().enumerate() {
            assert_eq!(item.state, proto::QueueItemState::Done as i32, "{item:?}");
            assert_eq!(item.requested_rig_ids, ["pool:std"], "{item:?}");
            assert_eq!(item.rig_ids.len(), 1, "{item:?}");
            let rig = &item.rig_ids[0];
            assert!(rig == "sim-0" || rig == "sim-1", "{item:?}");
            // The recording says which rig ran it.
            let rec = ops.recording(&item.recording_id).await.unwrap();
            assert!(
                rec.manifest_json.contains(&format!("\"{rig}\"")),
                "{k}: {}",
                rec.manifest_json
            );
        }
        // First in, first out on the pool: started in submission order.
        for w in done.windows(2) {
            assert!(
                w[0].started_unix_ms <= w[1].started_unix_ms,
                "{:?} then {:?}",
                w[0],
                w[1]
            );
        }
        // Each rig one item at a time, and the two rigs at once: the first two overlap.
        for rig in ["sim-0", "sim-1"] {
            let mut on: Vec<&proto::QueueItem> = done.iter().filter(|i| i.rig_ids[0] == rig).collect();
            assert!(!on.is_empty(), "{rig} ran nothing");
            on.sort_by_key(|i| i.started_unix_ms);
            for w in on.windows(2) {
                assert!(
                    w[0].finished_unix_ms <= w[1].started_unix_ms,
                    "{rig}: {:?} overlaps {:?}",
                    w[0],
                    w[1]
                );
            }
        }
        assert_ne!(done[0].rig_ids, done[1].rig_ids);
        assert!(
            done[1].started_unix_ms < done[0].finished_unix_ms,
            "{:?} {:?}",
            done[0],
            done[1]
        );
        // A session may ask for the pool too, and gets a free member; with both taken the
        // third is told the pool has none free.
        let a = ops.create_session(SessionOptions::new(&["pool:std"])).await.unwrap();
        let b = ops.create_session(SessionOptions::new(&["pool:std"])).await.unwrap();
        let mut got = vec![
            a.refresh().await.unwrap().rig_ids[0].clone(),
            b.refresh().await.unwrap().rig_ids[0].clone(),
        ];
        got.sort();
        assert_eq!(got, ["sim-0", "sim-1"]);
        let e = ops
            .create_session(SessionOptions::new(&["pool:std"]))
            .await
            .unwrap_err();
        let (code, msg) = code_and_message(&e);
        assert_eq!(code, Some(Code::Unavailable), "{msg}");
        assert!(msg.contains("no rig of pool `std` is free"), "{msg}");
        // Too many rigs of a pool for one item, and an unknown pool.
        let e = ops
            .queue()
            .submit(washout(100, "x"), &["pool:std", "pool:std", "pool:std"], "")
            .await
            .unwrap_err();
        assert!(e.to_string().contains("which has 2 to give"), "{e}");
        let e = ops
            .queue()
            .submit(washout(100, "x"), &["pool:nope"], "")
            .await
            .unwrap_err();
        assert_eq!(e.code(), Some(Code::NotFound), "{e}");
        assert!(e.to_string().contains("the pools are std"), "{e}");
    });
}

/// Parses an iCalendar text with Python's `icalendar` (the package's test extra) and
/// returns one line per event: `UID DTSTART DTEND` (UTC, Unix seconds).
fn parse_ics(text: &str) -> Vec<String> {
    use std::io::Write;
    let script = [
        "import sys, icalendar",
        "cal = icalendar.Calendar.from_ical(sys.stdin.buffer.read())",
        "for e in cal.walk('VEVENT'):",
        "    print(str(e['UID']), int(e.decoded('DTSTART').timestamp()), int(e.decoded('DTEND').timestamp()))",
    ]
    .join("\n");
    let mut child = std::process::Command::new("python3")
        .args(["-c", &script])
        .stdin(std::process::Stdio::piped())
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .expect("python3 runs (tests/run-all.sh puts the package's virtual environment first on PATH)");
    child.stdin.take().unwrap().write_all(text.as_bytes()).unwrap();
    let out = child.wait_with_output().unwrap();
    assert!(
        out.status.success(),
        "Python's icalendar could not parse the feed (pip install -e 'clients/python[test]' installs it): {}\n{text}",
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8(out.stdout)
        .unwrap()
        .lines()
        .map(str::to_string)
        .collect()
}

#[test]
fn a_booking_bars_others_warns_and_ends_their_session_makes_long_items_wait_and_survives_a_restart() {
    let dir = tempfile::tempdir().unwrap();
    let data = dir.path().to_str().unwrap().to_string();
    let alice = add_key(dir.path(), "alice", "operator");
    let bob = add_key(dir.path(), "bob", "operator");
    let ops = add_key(dir.path(), "ops", "admin");
    let args = [
        "--sim",
        "2",
        "--data-dir",
        data.as_str(),
        "--booking-warn-s",
        "60",
        "--http",
        "127.0.0.1:0",
    ];
    let mut server = ServerProcess::start(&args);
    let booked = rt().block_on(async {
        let (a, b, admin) = (
            keyed(&server, &alice).await,
            keyed(&server, &bob).await,
            keyed(&server, &ops).await,
        );
        // Alice works on sim-0 when Bob books it from 30 s from now.
        let session = a.create_session(SessionOptions::new(&["sim-0"])).await.unwrap();
        let mut steps = session.steps(false).await.unwrap();
        session
            .run(vec![phase::washout(signal::sine(0.2, 0.3, 1.2), 800_000)], false)
            .await
            .unwrap();
        let start = now_ms() + 30_000;
        let b1 = b
            .bookings()
            .add("sim-0", start, start + 3_600_000, "class")
            .await
            .unwrap();
        assert_eq!(b1.state, proto::BookingState::Approved as i32, "{b1:?}");
        assert_eq!(
            (b1.booking_id.as_str(), b1.rig_ids.clone()),
            ("b1", vec!["sim-0".to_string()])
        );
        // Warned on her stream (the booking is within --booking-warn-s), then ended at its
        // start with a status naming it.
        let deadline = Instant::now() + EVENT + Duration::from_secs(30);
        let mut warned = false;
        let end = loop {
            assert!(
                Instant::now() < deadline,
                "the session was not ended at the booking's start"
            );
            match tokio::time::timeout(EVENT, steps.next())
                .await
                .expect("a step or the end")
            {
                Some(Ok(e)) => {
                    if !e.notice.is_empty() {
                        assert!(e.notice.contains("booking b1 of `bob`"), "{}", e.notice);
                        warned = true;
                    }
                }
                Some(Err(status)) => break status,
                None => panic!("the stream ended without a status"),
            }
        };
        assert!(warned, "no step carried the warning before the end");
        assert_eq!(end.code(), Code::Aborted, "{end:?}");
        assert!(
            end.message().contains("ended at the start of booking b1 of `bob`"),
            "{}",
            end.message()
        );
        assert!(now_ms() >= start, "ended before the booking began");
        // During the booking: Alice's session, grant and step on sim-0 are refused, naming it;
        // Bob's and the admin's are not.
        let e = a.create_session(SessionOptions::new(&["sim-0"])).await.unwrap_err();
        assert_eq!(e.code(), Some(Code::FailedPrecondition), "{e}");
        assert!(e.to_string().contains("booking b1 of `bob`"), "{e}");
        let e = a.acquire("sim-0", 5_000).await.unwrap_err();
        assert!(e.to_string().contains("booking b1"), "{e}");
        // Her queue item waits; Bob's, submitted after it, runs.
        let hers = a.queue().submit(washout(500, "hers"), &["sim-0"], "").await.unwrap();
        let his = b.queue().submit(washout(500, "his"), &["sim-0"], "").await.unwrap();
        let his = finished(&b, &his.item.item_id).await;
        assert_eq!(his.state, proto::QueueItemState::Done as i32, "{his:?}");
        let hers_now = a.queue().get(&hers.item.item_id).await.unwrap();
        assert_eq!(hers_now.state, proto::QueueItemState::Queued as i32, "{hers_now:?}");
        // An item that would run into a booking of sim-1 (a minute from now) waits while
        // sim-1 is free: a million lockstep steps take minutes on any machine.
        let s1 = now_ms() + 60_000;
        let b2 = admin
            .bookings()
            .add("sim-1", s1, s1 + 600_000, "maintenance")
            .await
            .unwrap();
        let mut long = washout(500_000, "long");
        long.phases.push(long.phases[0].clone());
        let long = a.queue().submit(long, &["sim-1"], "").await.unwrap();
        tokio::time::sleep(Duration::from_secs(3)).await;
        let long_now = a.queue().get(&long.item.item_id).await.unwrap();
        assert_eq!(long_now.state, proto::QueueItemState::Queued as i32, "{long_now:?}");
        let sim1 = a
            .rigs()
            .await
            .unwrap()
            .into_iter()
            .find(|r| r.info.as_ref().unwrap().id == "sim-1")
            .unwrap();
        assert!(sim1.session_id.is_empty() && sim1.holder.is_empty(), "{sim1:?}");
        for id in [&hers.item.item_id, &long.item.item_id] {
            a.queue().cancel(id, "").await.unwrap();
        }
        // The feed: both bookings, parsed by a calendar library, with their windows.
        let web = server.dashboard().unwrap();
        let (status, response) = http(
            &web,
            "GET",
            "/api/bookings.ics",
            &[("Authorization", &format!("Bearer {alice}"))],
            "",
        );
        assert_eq!(status, 200, "{response}");
        let events = parse_ics(super::util::body_of(&response));
        let line = |b: &proto::Booking| {
            format!(
                "{}@pamrc {} {}",
                b.booking_id,
                b.start_unix_ms / 1000,
                b.end_unix_ms / 1000
            )
        };
        assert!(events.contains(&line(&b1)) && events.contains(&line(&b2)), "{events:?}");
        let (status, _) = http(&web, "GET", "/api/bookings.ics", &[], "");
        assert_eq!(status, 401);
        // The audit trail names who booked.
        let audit = admin
            .audit(proto::ListAuditRequest {
                method: "AddBooking".into(),
                ..Default::default()
            })
            .await
            .unwrap();
        assert!(
            audit
                .iter()
                .any(|e| e.principal == "bob" && e.targets.contains(&"b1".to_string())),
            "{audit:?}"
        );
        b.bookings()
            .list(proto::ListBookingsRequest::default())
            .await
            .unwrap()
            .bookings
    });
    // A restart keeps the bookings.
    server
        .interrupt(Duration::from_secs(30))
        .expect("the server stops on SIGINT");
    let server = ServerProcess::start(&args);
    rt().block_on(async {
        let b = keyed(&server, &bob).await;
        let after = b
            .bookings()
            .list(proto::ListBookingsRequest::default())
            .await
            .unwrap()
            .bookings;
        assert_eq!(after, booked);
    });
}

#[test]
fn bad_bookings_are_refused_with_what_to_fix() {
    let server = ServerProcess::start(&[
        "--sim",
        "2",
        "--pool",
        "std=sim-0,sim-1",
        "--booking-max-hours-per-week",
        "4",
        "--booking-horizon-days",
        "14",
        "--booking-approval",
        "admin",
    ]);
    rt().block_on(async {
        let c = local(&server, "ana").await;
        let hour = 3_600_000;
        // Two weeks from now, on a Monday at 10:00 UTC: inside the horizon, one week.
        let day = 86_400_000;
        let days = now_ms().div_euclid(day) + 7;
        let monday = (days - (days + 3).rem_euclid(7)) * day + 10 * hour;
        let first = c
            .bookings()
            .add("pool:std", monday, monday + 2 * hour, "class")
            .await
            .unwrap();
        // Single-user mode: the caller holds the admin role (it may decide), but without a
        // key it is no admin over others' things: its booking waits for a decision.
        assert_eq!(first.state, proto::BookingState::Pending as i32, "{first:?}");
        assert_eq!(first.rig_ids, ["sim-0", "sim-1"]);
        let first = c.bookings().decide(&first.booking_id, true, "").await.unwrap();
        assert_eq!(first.state, proto::BookingState::Approved as i32, "{first:?}");
        let cases: Vec<(&str, i64, i64, Code, &str)> = vec![
            (
                "sim-1",
                monday + hour,
                monday + 3 * hour,
                Code::FailedPrecondition,
                "overlaps",
            ),
            (
                "sim-0",
                now_ms() - day,
                now_ms() - day + hour,
                Code::InvalidArgument,
                "in the past",
            ),
            (
                "sim-0",
                now_ms() + 20 * day,
                now_ms() + 20 * day + hour,
                Code::InvalidArgument,
                "beyond the server's horizon of 14 days",
            ),
            (
                "sim-0",
                monday + 5 * hour,
                monday + 4 * hour,
                Code::InvalidArgument,
                "ends",
            ),
            (
                "nosuch",
                monday + 5 * hour,
                monday + 6 * hour,
                Code::NotFound,
                "no rig `nosuch`",
            ),
            (
                "pool:nope",
                monday + 5 * hour,
                monday + 6 * hour,
                Code::NotFound,
                "no pool `nope`",
            ),
            (
                "",
                monday + 5 * hour,
                monday + 6 * hour,
                Code::InvalidArgument,
                "target is empty",
            ),
        ];
        for (target, from, to, code, says) in cases {
            let e = c.bookings().add(target, from, to, "").await.unwrap_err();
            let (got, msg) = code_and_message(&e);
            assert_eq!(got, Some(code), "{target}: {msg}");
            assert!(msg.contains(says), "{target}: {msg}");
        }
        let e = c.bookings().cancel("x9", "").await.unwrap_err();
        assert!(e.to_string().contains("like b3"), "{e}");
        let e = c.bookings().decide(&first.booking_id, true, "").await.unwrap_err();
        assert!(e.to_string().contains("not pending"), "{e}");
        let cancelled = c.bookings().cancel(&first.booking_id, "moved").await.unwrap();
        assert_eq!(cancelled.state, proto::BookingState::Cancelled as i32);
    });
}

#[test]
fn an_operator_s_bookings_are_pending_under_admin_approval_and_bound_by_the_weekly_hours() {
    let dir = tempfile::tempdir().unwrap();
    let data = dir.path().to_str().unwrap().to_string();
    let alice = add_key(dir.path(), "alice", "operator");
    let ops = add_key(dir.path(), "ops", "admin");
    let server = ServerProcess::start(&[
        "--sim",
        "1",
        "--data-dir",
        data.as_str(),
        "--booking-max-hours-per-week",
        "3",
        "--booking-approval",
        "admin",
    ]);
    rt().block_on(async {
        let (a, admin) = (keyed(&server, &alice).await, keyed(&server, &ops).await);
        let hour = 3_600_000;
        let day = 86_400_000;
        let days = now_ms().div_euclid(day) + 7;
        let monday = (days - (days + 3).rem_euclid(7)) * day + 8 * hour;
        let p = a.bookings().add("sim-0", monday, monday + 2 * hour, "").await.unwrap();
        assert_eq!(p.state, proto::BookingState::Pending as i32, "{p:?}");
        // A pending booking holds its window.
        let e = a
            .bookings()
            .add("sim-0", monday + hour, monday + 2 * hour, "")
            .await
            .unwrap_err();
        assert!(e.to_string().contains("(pending) overlaps"), "{e}");
        // 2 h held + 2 h asked > 3 h in that week.
        let e = a
            .bookings()
            .add("sim-0", monday + 3 * hour, monday + 5 * hour, "")
            .await
            .unwrap_err();
        assert_eq!(e.code(), Some(Code::ResourceExhausted), "{e}");
        assert!(e.to_string().contains("--booking-max-hours-per-week"), "{e}");
        // An operator may not decide; an admin approves, and rejects only with a reason.
        let e = a.bookings().decide(&p.booking_id, true, "").await.unwrap_err();
        assert_eq!(e.code(), Some(Code::PermissionDenied), "{e}");
        let q = a
            .bookings()
            .add("sim-0", monday + 4 * hour, monday + 5 * hour, "")
            .await
            .unwrap();
        let e = admin.bookings().decide(&q.booking_id, false, " ").await.unwrap_err();
        assert!(e.to_string().contains("say why"), "{e}");
        let approved = admin.bookings().decide(&p.booking_id, true, "").await.unwrap();
        assert_eq!(
            (approved.state, approved.decided_by.as_str()),
            (proto::BookingState::Approved as i32, "ops")
        );
        let rejected = admin
            .bookings()
            .decide(&q.booking_id, false, "lab closed")
            .await
            .unwrap();
        assert_eq!(rejected.state, proto::BookingState::Rejected as i32);
        // Another's booking is cancelled only by an admin, with a reason.
        let e = admin.bookings().cancel(&p.booking_id, "").await.unwrap_err();
        assert!(e.to_string().contains("say why you cancel it"), "{e}");
        let listed = a
            .bookings()
            .list(proto::ListBookingsRequest {
                include_closed: true,
                ..Default::default()
            })
            .await
            .unwrap();
        assert_eq!(listed.bookings.len(), 2, "{listed:?}");
        assert_eq!(listed.rules.unwrap().approval, "admin");
    });
}

/// The words of a shell command line: spaces split, double quotes group.
fn words(line: &str) -> Vec<String> {
    let (mut out, mut cur, mut quoted) = (Vec::new(), String::new(), false);
    for c in line.chars() {
        match c {
            '"' => quoted = !quoted,
            ' ' if !quoted => {
                if !cur.is_empty() {
                    out.push(std::mem::take(&mut cur));
                }
            }
            c => cur.push(c),
        }
    }
    if !cur.is_empty() {
        out.push(cur);
    }
    out
}

#[test]
fn deploy_readme_s_class_booking_runs_as_written() {
    // The section's `$ pamrc book ...` commands, run in order against a server of the doc's
    // settings (twins for the lab's rigs), each printing what the doc shows. The teacher's
    // key runs the first block, the admin's the second (the doc's prose). The doc's date is
    // moved to a week from today, so that the booking stays ahead of the clock.
    let doc = std::fs::read_to_string(Path::new(env!("CARGO_MANIFEST_DIR")).join("deploy/README.md")).unwrap();
    let start = doc.find("## Book a rig for a class").expect("the section");
    let section = &doc[start..];
    let section = &section[..section[3..].find("\n## ").map_or(section.len(), |i| i + 3)];
    let mut blocks: Vec<Vec<(String, Vec<String>)>> = Vec::new();
    let mut in_sh = false;
    for line in section.lines() {
        if line.starts_with("```sh") {
            in_sh = true;
            blocks.push(Vec::new());
        } else if line.starts_with("```") {
            in_sh = false;
        } else if in_sh {
            let block = blocks.last_mut().unwrap();
            if let Some(cmd) = line.strip_prefix("$ ") {
                block.push((cmd.to_string(), Vec::new()));
            } else if let Some(last) = block.last_mut() {
                last.1.push(line.to_string());
            }
        }
    }
    let book: Vec<&Vec<(String, Vec<String>)>> = blocks
        .iter()
        .filter(|b| b.iter().any(|(c, _)| c.starts_with("pamrc book")))
        .collect();
    assert_eq!(book.len(), 2, "the teacher's and the admin's blocks: {blocks:?}");
    let dir = tempfile::tempdir().unwrap();
    let teacher = add_key(dir.path(), "teacher", "operator");
    let ops = add_key(dir.path(), "ops", "admin");
    let data = dir.path().to_str().unwrap().to_string();
    let server = ServerProcess::start(&[
        "--sim",
        "2",
        "--data-dir",
        &data,
        "--pool",
        "pam-std=sim-0,sim-1",
        "--booking-approval",
        "admin",
    ]);
    let day = 86_400_000;
    let then = UNIX_EPOCH + Duration::from_millis((now_ms() + 7 * day) as u64);
    let date = humantime::format_rfc3339_seconds(then).to_string()[..10].to_string();
    let local = |s: &str| {
        s.replace("2027-01-05", &date)
            .replace("rig-a", "sim-0")
            .replace("rig-b", "sim-1")
            .replace("https://server.lab:50051", &server.url())
    };
    let mut ran = 0;
    for (block, key) in book.iter().zip([&teacher, &ops]) {
        for (cmd, expected) in block.iter() {
            let argv = words(&local(cmd));
            assert_eq!(argv[0], "pamrc", "{cmd}");
            let out = super::util::pamrc()
                .args(&argv[1..])
                .env("PAMRC_API_KEY", key)
                .env_remove("PAMRC_CA_CERT")
                .output()
                .unwrap();
            let expected = local(&expected.join("\n"));
            let got = if expected.starts_with("error:") {
                String::from_utf8_lossy(&out.stderr).trim().to_string()
            } else {
                assert!(out.status.success(), "{cmd}: {}", String::from_utf8_lossy(&out.stderr));
                String::from_utf8_lossy(&out.stdout).trim().to_string()
            };
            assert_eq!(got, expected.trim(), "deploy/README.md's `{cmd}` printed otherwise");
            ran += 1;
        }
    }
    assert_eq!(ran, 4, "the doc's booking commands");
}
