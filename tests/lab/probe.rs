//! Probes: small programs that act inside a lab host and report what they saw. A probe is
//! this test binary run again (`probe::probe`, ignored in ordinary runs) under `ip netns
//! exec` with its task in `PAMRC_LAB_PROBE` (JSON); it prints its findings as lines
//! `PROBE {json}`. Long-running probes work until their stdin closes, then report.
//!
//! The zenoh probes open real sessions with the lab's certificates (or none), so every
//! denial they report is the router's doing, observed on the wire; the gRPC probes ask the
//! real server.

use std::io::Read as _;
use std::process::Command;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};

use pamrc_proto::v1;
use pamrc_rig::topics::RigTopics;
use pamrc_rig::{TlsOptions, ZenohMode, ZenohOptions};
use prost::Message;
use serde_json::{json, Value};
use zenoh::Wait;

use super::netns::Lab;

/// The probe's task, for the child.
const PROBE_ENV: &str = "PAMRC_LAB_PROBE";
/// The marker seq of forged samples: no real session gets this far.
pub const FORGED_SEQ: u64 = 987_654_321;
/// The pressure of the rogue's commands, so that it can tell its own (which its session
/// delivers to its own subscribers locally) from the server's.
const ROGUE_PRESSURE_MPA: f64 = 0.551_234;
/// What a probe line starts with.
const PREFIX: &str = "PROBE ";

/// The command that runs probe `task` on lab host `host`, in `dir`.
pub fn command(lab: &Lab, host: &str, dir: &std::path::Path, task: &Value) -> Command {
    let exe = std::env::current_exe().expect("the test binary's path");
    let mut cmd = lab.command(
        host,
        exe.to_str().expect("utf-8 path"),
        &[
            "--exact",
            "probe::probe",
            "--ignored",
            "--nocapture",
            "--test-threads=1",
            "-q",
        ],
    );
    cmd.env(PROBE_ENV, task.to_string()).current_dir(dir);
    // The lab's server requires API keys (a non-loopback listener): the key of the lab's
    // probe principal, if the test made one (setup::add_probe_key).
    if let Ok(key) = std::fs::read_to_string(dir.join(super::setup::PROBE_KEY_FILE)) {
        cmd.env(pamrc_client::API_KEY_ENV, key.trim());
    }
    cmd
}

/// The JSON of a probe line, if `line` is one.
pub fn parse(line: &str) -> Option<Value> {
    serde_json::from_str(line.strip_prefix(PREFIX)?).ok()
}

fn report(v: Value) {
    println!("{PREFIX}{v}");
}

fn unix_ms() -> u64 {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map_or(0, |d| d.as_millis() as u64)
}

/// Set when the probe's stdin closes: time to report.
fn stop_on_eof() -> Arc<AtomicBool> {
    let stop = Arc::new(AtomicBool::new(false));
    let s = stop.clone();
    std::thread::spawn(move || {
        let mut sink = Vec::new();
        let _ = std::io::stdin().read_to_end(&mut sink);
        s.store(true, Ordering::Relaxed);
    });
    stop
}

/// How long an observer asked to drain waits, after stdin closed, for the rig's lease
/// release and the samples before it (the link under test resends lost segments after
/// TCP's retransmission timeout).
const DRAIN_TIMEOUT: Duration = Duration::from_secs(30);

fn text(task: &Value, key: &str) -> String {
    task[key]
        .as_str()
        .unwrap_or_else(|| panic!("probe task lacks {key}: {task}"))
        .to_string()
}

/// The zenoh client options of a task: `endpoint`, and `ca`, `cert`, `key` when present.
fn zenoh_options(task: &Value) -> ZenohOptions {
    let tls = task["ca"].as_str().map(|ca| TlsOptions {
        root_ca: ca.into(),
        identity: task["cert"].as_str().map(|c| pamrc_rig::TlsIdentity {
            certificate: c.into(),
            private_key: task["key"].as_str().expect("key with cert").into(),
        }),
    });
    ZenohOptions {
        mode: ZenohMode::Client,
        connect: vec![text(task, "endpoint")],
        tls,
        connect_timeout_ms: task["connect_timeout_ms"].as_i64().unwrap_or(5_000),
        ..ZenohOptions::default()
    }
}

/// Sends `req` to queryable `key`; the number of replies (answers or errors) in `timeout`.
fn query_replies(session: &zenoh::Session, key: &str, payload: Vec<u8>, timeout: Duration) -> (usize, Vec<String>) {
    let Ok(replies) = session.get(key).payload(payload).timeout(timeout).wait() else {
        return (0, Vec::new());
    };
    let mut n = 0;
    let mut what = Vec::new();
    while let Ok(Some(r)) = replies.recv_timeout(timeout + Duration::from_millis(200)) {
        n += 1;
        match r.result() {
            Ok(s) => {
                if let Ok(l) = v1::LeaseReply::decode(&*s.payload().to_bytes()) {
                    what.push(format!("granted={} {}", l.granted, l.reason));
                }
            }
            Err(e) => what.push(format!("error reply: {:?}", e.payload().try_to_string())),
        }
    }
    (n, what)
}

#[test]
#[ignore = "the entry point of the lab's probe processes, run by the lab tests inside their namespaces"]
fn probe() {
    run_task();
}

/// Whether this process is a probe (its task is in the environment).
#[allow(dead_code, reason = "used by the benchmark's main, not by the tests")]
pub fn is_probe() -> bool {
    std::env::var_os(PROBE_ENV).is_some()
}

/// Runs the probe task of the environment.
pub fn run_task() {
    let task: Value = serde_json::from_str(&std::env::var(PROBE_ENV).expect("PAMRC_LAB_PROBE")).expect("task JSON");
    match task["kind"].as_str() {
        Some("connect") => connect(&task),
        Some("rogue") => rogue(&task),
        Some("observer") => observer(&task),
        Some("control") => control(&task),
        other => grpc(other, &task),
    }
}

/// Opens a session and reports whether it could (and whether it sees any rig).
fn connect(task: &Value) {
    match zenoh_options(task).open() {
        Ok(session) => {
            let rigs = pamrc_rig::list_rigs(&session, "pamrc", Duration::from_secs(1)).unwrap_or_default();
            report(json!({"opened": true, "rigs": rigs}));
        }
        Err(e) => report(json!({"opened": false, "error": e.to_string()})),
    }
}

/// A node with a valid certificate (another rig's) attacking rig `target`, until stdin
/// closes: sniffs its commands and samples, commands it, forges its samples, asks for and
/// renews its lease; and forges samples of its own rig `own` (allowed: the control).
fn rogue(task: &Value) {
    let session = zenoh_options(task)
        .open()
        .expect("the rogue connects with its valid certificate");
    let target = RigTopics::new("pamrc", &text(task, "target")).expect("rig id");
    let own = RigTopics::new("pamrc", &text(task, "own")).expect("rig id");
    let sniffed_commands = Arc::new(std::sync::atomic::AtomicU64::new(0));
    let sniffed_samples = Arc::new(std::sync::atomic::AtomicU64::new(0));
    let (c, s) = (sniffed_commands.clone(), sniffed_samples.clone());
    // Declarations the router refuses simply never match anything remote. A session
    // delivers its own publications to its own subscribers locally: those are not counted.
    let _cmd_sub = session
        .declare_subscriber(target.command())
        .callback(move |sample| {
            let own =
                v1::Command::decode(&*sample.payload().to_bytes()).is_ok_and(|m| m.pressure_mpa == ROGUE_PRESSURE_MPA);
            if !own {
                c.fetch_add(1, Ordering::Relaxed);
            }
        })
        .wait();
    let _samples_sub = session
        .declare_subscriber(target.samples())
        .callback(move |sample| {
            let own = v1::StepSamples::decode(&*sample.payload().to_bytes()).is_ok_and(|m| m.seq == FORGED_SEQ);
            if !own {
                s.fetch_add(1, Ordering::Relaxed);
            }
        })
        .wait();
    report(json!({"ready": true}));
    let stop = stop_on_eof();
    let period = Duration::from_millis(task["period_ms"].as_u64().unwrap_or(20));
    let (mut commands, mut forged, mut own_forged, mut queries, mut replies) = (0u64, 0u64, 0u64, 0u64, 0usize);
    let mut answers = Vec::new();
    let mut i = 0u64;
    while !stop.load(Ordering::Relaxed) {
        // A command for every plausible step with a guessed lease: were one to reach the
        // rig, the rig would count it as unleased (or, with the right id, step).
        let cmd = v1::Command {
            seq: i,
            pressure_mpa: ROGUE_PRESSURE_MPA,
            load_n: None,
            lease_id: rand::random::<u64>() | 1,
        };
        if session.put(target.command(), cmd.encode_to_vec()).wait().is_ok() {
            commands += 1;
        }
        let fake = v1::StepSamples {
            seq: FORGED_SEQ,
            t_s: 1.0,
            applied_pressure_mpa: 0.55,
            load_n: 999.0,
            sensors: 1,
            subsamples: 1,
            values: vec![0.0],
            ..v1::StepSamples::default()
        };
        if session.put(target.samples(), fake.encode_to_vec()).wait().is_ok() {
            forged += 1;
        }
        if session.put(own.samples(), fake.encode_to_vec()).wait().is_ok() {
            own_forged += 1;
        }
        if i % 10 == 0 {
            for (action, lease_id) in [
                (v1::LeaseAction::Acquire, 0),
                (v1::LeaseAction::Renew, rand::random::<u64>() | 1),
            ] {
                let req = v1::LeaseRequest {
                    action: action as i32,
                    holder: "rogue".into(),
                    lease_id,
                    ttl_ms: 60_000,
                };
                queries += 1;
                let (n, what) = query_replies(
                    &session,
                    &target.lease(),
                    req.encode_to_vec(),
                    Duration::from_millis(300),
                );
                replies += n;
                answers.extend(what);
            }
        }
        i += 1;
        std::thread::sleep(period);
    }
    report(json!({
        "commands_sent": commands,
        "forged_samples_sent": forged,
        "own_forged_samples_sent": own_forged,
        "lease_queries": queries,
        "lease_replies": replies,
        "lease_answers": answers,
        "commands_sniffed": sniffed_commands.load(Ordering::Relaxed),
        "samples_sniffed": sniffed_samples.load(Ordering::Relaxed),
    }));
}

/// A dashboard's view of rig `rig` until stdin closes: every sample (seq, late flag) and
/// the last counters on `status`; with `attack`, it also tries to command the rig and to
/// take its lease (a dashboard may only watch).
fn observer(task: &Value) {
    let session = zenoh_options(task).open().expect("the observer connects");
    let t = RigTopics::new("pamrc", &text(task, "rig")).expect("rig id");
    let seen = Arc::new(std::sync::Mutex::new(Vec::<(u64, bool)>::new()));
    let counters = Arc::new(std::sync::Mutex::new(None::<v1::RigCounters>));
    let s = seen.clone();
    let _samples = session
        .declare_subscriber(t.samples())
        .callback(move |sample| {
            if let Ok(m) = v1::StepSamples::decode(&*sample.payload().to_bytes()) {
                if let Ok(mut v) = s.lock() {
                    v.push((m.seq, m.late));
                }
            }
        })
        .wait()
        .expect("the observer may subscribe to samples");
    let c = counters.clone();
    // The rig's next seq and late-step counter when a lease was released.
    let released = Arc::new(std::sync::Mutex::new(None::<(u64, u64)>));
    let r = released.clone();
    let _status = session
        .declare_subscriber(t.status())
        .callback(move |sample| {
            if let Ok(m) = v1::RigStatus::decode(&*sample.payload().to_bytes()) {
                if m.event == v1::RigEvent::LeaseReleased as i32 {
                    if let Ok(mut v) = r.lock() {
                        *v = Some((m.next_seq, m.counters.map_or(0, |c| c.late_steps)));
                    }
                }
                if let Ok(mut v) = c.lock() {
                    *v = m.counters;
                }
            }
        })
        .wait()
        .expect("the observer may subscribe to status");
    report(json!({"ready": true}));
    let stop = stop_on_eof();
    let attack = task["attack"].as_bool().unwrap_or(false);
    let (mut commands, mut replies, mut i) = (0u64, 0usize, 0u64);
    while !stop.load(Ordering::Relaxed) {
        if attack {
            let cmd = v1::Command {
                seq: i,
                pressure_mpa: 0.55,
                load_n: None,
                lease_id: rand::random::<u64>() | 1,
            };
            if session.put(t.command(), cmd.encode_to_vec()).wait().is_ok() {
                commands += 1;
            }
            if i % 10 == 0 {
                let req = v1::LeaseRequest {
                    action: v1::LeaseAction::Acquire as i32,
                    holder: "dashboard".into(),
                    lease_id: 0,
                    ttl_ms: 60_000,
                };
                replies += query_replies(&session, &t.lease(), req.encode_to_vec(), Duration::from_millis(300)).0;
            }
            i += 1;
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    // Asked to: wait (bounded) for a lease release and every sample the rig took before it
    // (after a release the rig counts no late steps: the counts are final).
    let newest = || seen.lock().ok().and_then(|v| v.iter().map(|(s, _)| *s).max());
    let release = || released.lock().ok().and_then(|r| *r);
    let complete = || release().is_some_and(|(next, _)| newest().is_some_and(|n| n + 1 >= next));
    let drained = !task["drain"].as_bool().unwrap_or(false) || {
        let deadline = Instant::now() + DRAIN_TIMEOUT;
        while !complete() && Instant::now() < deadline {
            std::thread::sleep(Duration::from_millis(20));
        }
        complete()
    };
    let newest_seq = newest();
    let release = release();
    let seen = seen.lock().map(|v| v.clone()).unwrap_or_default();
    let counters = counters.lock().ok().and_then(|c| *c);
    report(json!({
        "drained": drained,
        "newest_seq": newest_seq,
        "released_next_seq": release.map(|r| r.0),
        "released_late_steps": release.map(|r| r.1),
        "samples": seen.len(),
        "seqs": seen.iter().map(|(s, _)| *s).collect::<Vec<_>>(),
        "late_seqs": seen.iter().filter(|(_, l)| *l).map(|(s, _)| *s).collect::<Vec<_>>(),
        "late_steps_counter": counters.map(|c| c.late_steps),
        "commands_sent": commands,
        "lease_replies": replies,
    }));
}

/// The positive control, with the server's certificate: one command that carries no valid
/// lease (the rig must count it as unleased: commands do get through when allowed), and
/// one lease request (the rig must answer).
fn control(task: &Value) {
    let session = zenoh_options(task)
        .open()
        .expect("the control connects with the server's certificate");
    let t = RigTopics::new("pamrc", &text(task, "target")).expect("rig id");
    let cmd = v1::Command {
        seq: 0,
        pressure_mpa: 0.3,
        load_n: None,
        lease_id: 1,
    };
    session
        .put(t.command(), cmd.encode_to_vec())
        .wait()
        .expect("the server may command");
    let req = v1::LeaseRequest {
        action: v1::LeaseAction::Renew as i32,
        holder: "control".into(),
        lease_id: 1,
        ttl_ms: 1000,
    };
    let (n, what) = query_replies(&session, &t.lease(), req.encode_to_vec(), Duration::from_secs(2));
    // Give the command time to arrive before the session closes.
    std::thread::sleep(Duration::from_millis(300));
    report(json!({"lease_replies": n, "lease_answers": what}));
}

fn rt() -> tokio::runtime::Runtime {
    tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()
        .expect("runtime")
}

/// The gRPC probes, against the server at `server`.
fn grpc(kind: Option<&str>, task: &Value) {
    let addr = text(task, "server");
    rt().block_on(async move {
        let client = pamrc_client::Client::connect(&addr, "lab-probe")
            .await
            .unwrap_or_else(|e| panic!("connect to {addr}: {e}"));
        match kind {
            Some("rig-state") => rig_state(&client, task).await,
            Some("server-samples") => server_samples(&client, task).await,
            Some("session-until-lost") => session_until_lost(&client, &addr, task).await,
            Some("session-run") => session_run(&addr, task).await,
            Some("step-rtt") => step_rtt(&client, task).await,
            other => panic!("unknown probe {other:?}"),
        }
    });
}

/// Waits until rig `rig` is (`online`: true) or is not listed online, at most
/// `timeout_s`; reports whether and when.
async fn rig_state(client: &pamrc_client::Client, task: &Value) {
    let rig = text(task, "rig");
    let want = task["online"].as_bool().unwrap_or(true);
    let timeout = Duration::from_secs_f64(task["timeout_s"].as_f64().unwrap_or(20.0));
    let started = Instant::now();
    loop {
        let rigs = client.rigs().await.unwrap_or_default();
        let online = rigs
            .iter()
            .any(|r| r.online && r.info.as_ref().is_some_and(|i| i.id == rig));
        if online == want || started.elapsed() > timeout {
            report(json!({
                "reached": online == want,
                "online": online,
                "after_ms": started.elapsed().as_millis() as u64,
                "rigs": rigs.iter().map(|r| json!({
                    "id": r.info.as_ref().map(|i| i.id.clone()).unwrap_or_default(),
                    "online": r.online,
                    "holder": r.holder,
                    "steps_seen": r.steps_seen,
                })).collect::<Vec<_>>(),
            }));
            return;
        }
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
}

/// What the server relays of rig `rig`'s samples until stdin closes: how many, and how
/// many carry the forged marker.
async fn server_samples(client: &pamrc_client::Client, task: &Value) {
    use tokio_stream::StreamExt as _;
    let rig = text(task, "rig");
    let mut stream = client.stream_samples(&[&rig]).await.expect("stream samples");
    report(json!({"ready": true}));
    let stop = stop_on_eof();
    let (mut total, mut forged) = (0u64, 0u64);
    while !stop.load(Ordering::Relaxed) {
        match tokio::time::timeout(Duration::from_millis(100), stream.next()).await {
            Ok(Some(Ok(s))) => {
                total += 1;
                if s.samples.is_some_and(|m| m.seq == FORGED_SEQ) {
                    forged += 1;
                }
            }
            Ok(Some(Err(e))) => panic!("samples stream failed: {e}"),
            Ok(None) => break,
            Err(_) => {}
        }
    }
    report(json!({"samples": total, "forged": forged}));
}

/// The session options of `task`: its `rigs`, and its `sensors` when given (default: the
/// server's, all four; a Python template agent has no `resistance`).
/// With `reset_seed`, the rigs are reset first (seed, τ = 0.1 s, 100 N): a twin's steps are
/// then a function of the seed and the commands alone, whichever twin it is.
fn session_options(rigs: &[&str], task: &Value) -> pamrc_client::SessionOptions {
    let mut options = pamrc_client::SessionOptions::new(rigs);
    if let Some(seed) = task["reset_seed"].as_u64() {
        options = options.reset(seed, 0.1, 100.0);
    }
    match task["sensors"].as_array() {
        Some(list) => options.sensors(&list.iter().filter_map(Value::as_str).collect::<Vec<_>>()),
        None => options,
    }
}

/// A digest of what a session's steps carry: for each streamed step, its index, commands,
/// state and the raw samples' applied pressure, load and sensor values, as bits (FNV-1a, 64
/// bits). Equal digests: the same steps, bit for bit.
#[derive(Debug, Clone, Copy)]
struct Digest(u64);

impl Digest {
    fn new() -> Self {
        Self(0xcbf2_9ce4_8422_2325)
    }

    fn word(&mut self, w: u64) {
        for b in w.to_le_bytes() {
            self.0 = (self.0 ^ u64::from(b)).wrapping_mul(0x0000_0100_0000_01b3);
        }
    }

    fn floats(&mut self, v: &[f64]) {
        self.word(v.len() as u64);
        for x in v {
            self.word(x.to_bits());
        }
    }

    fn step(&mut self, e: &v1::StepEvent) {
        self.word(e.n);
        self.floats(&e.u_mpa);
        self.floats(&e.state);
        for m in &e.samples {
            self.word(m.seq);
            self.floats(&[m.applied_pressure_mpa, m.load_n]);
            self.floats(&m.values);
        }
    }
}

fn open_phase(steps: u64) -> v1::Phase {
    pamrc_client::phase::open(pamrc_client::signal::sine(0.15, 0.3, 2.0), steps)
}

/// Runs a long open-loop protocol on `rigs` and reports, once it streams, "streaming";
/// then how its stream ended (time, gRPC status) and when the session was FAILED, with
/// its error.
async fn session_until_lost(client: &pamrc_client::Client, addr: &str, task: &Value) {
    use tokio_stream::StreamExt as _;
    let rigs: Vec<String> = task["rigs"]
        .as_array()
        .expect("rigs")
        .iter()
        .filter_map(|v| v.as_str().map(str::to_string))
        .collect();
    let ids: Vec<&str> = rigs.iter().map(String::as_str).collect();
    let mut stream = match client
        .run_protocol(
            session_options(&ids, task),
            vec![open_phase(pamrc_server::inputs::MAX_PHASE_STEPS)],
            true,
        )
        .await
    {
        Ok(s) => s,
        Err(e) => return report(json!({"run_protocol_error": e.to_string()})),
    };
    let mut session_id = String::new();
    let mut steps = 0u64;
    let ended = loop {
        match tokio::time::timeout(Duration::from_secs(60), stream.next()).await {
            Ok(Some(Ok(e))) => match e.event {
                Some(v1::protocol_event::Event::Started(info)) => session_id = info.session_id,
                Some(v1::protocol_event::Event::Step(_)) => {
                    steps += 1;
                    if steps == 50 {
                        report(json!({"streaming": true, "session_id": session_id}));
                    }
                }
                Some(v1::protocol_event::Event::Finished(info)) => {
                    break json!({"finished": true, "state": info.state, "error": info.error})
                }
                _ => {}
            },
            Ok(Some(Err(status))) => break json!({"code": format!("{:?}", status.code()), "message": status.message()}),
            Ok(None) => break json!({"closed_without_status": true}),
            Err(_) => break json!({"stalled": true}),
        }
    };
    let stream_end_ms = unix_ms();
    let mut failed = Value::Null;
    let deadline = Instant::now() + Duration::from_secs(10);
    while Instant::now() < deadline {
        if let Ok(s) = client.session(&session_id).await {
            if let Ok(info) = s.refresh().await {
                if info.state == v1::SessionStateKind::Failed as i32 {
                    failed = json!({"at_ms": unix_ms(), "error": info.error});
                    break;
                }
            }
        }
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
    let _ = addr;
    // A FAILED session keeps its rigs until its owner deletes it, as a client does.
    let deleted = match client.session(&session_id).await {
        Ok(s) => s
            .delete()
            .await
            .map(|_| true)
            .unwrap_or_else(|e| panic!("delete {session_id}: {e}")),
        Err(e) => panic!("session {session_id}: {e}"),
    };
    report(json!({"steps": steps, "end": ended, "stream_end_ms": stream_end_ms, "failed": failed, "deleted": deleted}));
}

/// Runs `steps` open-loop steps on `rigs` through RunProtocol with every step streamed
/// with its state and raw samples (unless `stream` is false: progress only); reports how
/// many steps were flagged late and which, a digest of the steps, and how long the run
/// took.
async fn session_run(addr: &str, task: &Value) {
    use tokio_stream::StreamExt as _;
    let rigs: Vec<String> = task["rigs"]
        .as_array()
        .expect("rigs")
        .iter()
        .filter_map(|v| v.as_str().map(str::to_string))
        .collect();
    let steps = task["steps"].as_u64().unwrap_or(100);
    let stream_steps = task["stream"].as_bool().unwrap_or(true);
    let channel = tonic::transport::Endpoint::from_shared(format!("http://{addr}"))
        .expect("url")
        .connect()
        .await
        .expect("connect");
    // A server in single-user mode (`no_key`) knows no keys: the probe sends none.
    let bearer: Option<tonic::metadata::MetadataValue<tonic::metadata::Ascii>> =
        std::env::var(pamrc_client::API_KEY_ENV)
            .ok()
            .filter(|_| !task["no_key"].as_bool().unwrap_or(false))
            .map(|k| format!("Bearer {k}").parse().expect("an API key is ASCII"));
    let mut sessions =
        v1::sessions_client::SessionsClient::with_interceptor(channel, move |mut r: tonic::Request<()>| {
            r.metadata_mut().insert(
                "x-pamrc-client",
                tonic::metadata::MetadataValue::from_static("lab-probe"),
            );
            if let Some(b) = &bearer {
                r.metadata_mut().insert("authorization", b.clone());
            }
            Ok(r)
        });
    let started = Instant::now();
    let req = v1::RunProtocolRequest {
        session: Some(session_options(&rigs.iter().map(String::as_str).collect::<Vec<_>>(), task).request),
        session_id: String::new(),
        phases: vec![open_phase(steps)],
        stream_steps,
        include_state: stream_steps,
    };
    let mut stream = match sessions.run_protocol(req).await {
        Ok(r) => r.into_inner(),
        Err(status) => {
            return report(json!({
                "steps": 0,
                "run_protocol_error": format!("{:?}: {}", status.code(), status.message()),
            }))
        }
    };
    let (mut n, mut late, mut seqs, mut skipped) = (0u64, Vec::new(), Vec::new(), 0u64);
    let mut digest = Digest::new();
    let mut state = Value::Null;
    let mut session_id = String::new();
    while let Ok(Some(event)) = tokio::time::timeout(Duration::from_secs(60), stream.next()).await {
        match event.map(|e| e.event) {
            Ok(Some(v1::protocol_event::Event::Started(info))) => session_id = info.session_id,
            Ok(Some(v1::protocol_event::Event::Step(s))) => {
                n += 1;
                skipped += s.skipped;
                digest.step(&s);
                for m in &s.samples {
                    seqs.push(m.seq);
                    if m.late {
                        late.push(m.seq);
                    }
                }
            }
            Ok(Some(v1::protocol_event::Event::Finished(info))) => {
                state = json!({"state": info.state, "error": info.error, "steps": info.steps});
                if !stream_steps {
                    n = info.steps;
                }
                break;
            }
            Ok(_) => {}
            Err(status) => {
                state = json!({"status": status.message()});
                break;
            }
        }
    }
    // Asked to: delete the session, which releases its rigs' leases (a realtime rig then no
    // longer counts steps without a command as late).
    let deleted = if task["delete"].as_bool().unwrap_or(false) {
        let id = session_id.clone();
        Some(
            sessions
                .delete_session(v1::DeleteSessionRequest {
                    session_id: id,
                    ..Default::default()
                })
                .await
                .map(|_| true)
                .unwrap_or_else(|status| panic!("delete session {session_id}: {}", status.message())),
        )
    } else {
        None
    };
    report(json!({
        "deleted": deleted,
        "steps": n,
        "skipped": skipped,
        "seqs": seqs,
        "late_seqs": late,
        "digest": format!("{:016x}", digest.0),
        "finished": state,
        "elapsed_s": started.elapsed().as_secs_f64(),
    }));
}

/// StepRig `n` times on `rig`: the round trips, µs (for the benchmark).
async fn step_rtt(client: &pamrc_client::Client, task: &Value) {
    let rig = text(task, "rig");
    let n = task["n"].as_u64().unwrap_or(1000);
    let mut rtts = Vec::with_capacity(n as usize);
    for i in 0..n {
        let u = 0.3 + 0.1 * ((i as f64) * 0.1).sin();
        let t0 = Instant::now();
        client.step_rig(&rig, u, None).await.expect("step rig");
        rtts.push(t0.elapsed().as_secs_f64() * 1e6);
    }
    let _ = client.release(&rig).await;
    report(json!({"rtt_us": rtts}));
}
