//! Lockstep round trip of the rig protocol between two processes on loopback, measured in
//! the same run as a bare zenoh ping-pong with the same payload sizes between the same two
//! processes. Starts both sides itself (it re-runs its own binary as the rig process).
//!
//! ```sh
//! cargo run --release --example rig_roundtrip -- [--steps 20000]
//! ```
//!
//! Rows: `bare` (ping = a `Command`'s size, pong = a `StepSamples`' size, echoed in the
//! subscriber callback), `rig, fixed samples` (`RemoteRig` -> `RigAgent` over a rig that
//! returns precomputed samples: the protocol alone), `rig, twin` (the same over the
//! digital twin, which integrates ~39 µs per step).
#![allow(clippy::unwrap_used, clippy::expect_used)]

// Only its `help` here.
#[allow(dead_code)]
mod common;

use std::io::Read;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use pamrc_core::pam::PamTwin;
use pamrc_rig::wire::{command_to_proto, samples_to_proto};
use pamrc_rig::{AgentOptions, RemoteOptions, RemoteRig, Rig, RigAgent, RigError, RigInfo, RigReset, RigWatcher};
use pamrc_rig::{StepCommand, StepSamples, ZenohOptions};
use prost::Message;
use zenoh::qos::{CongestionControl, Priority};
use zenoh::Wait;

const PING: &str = "bench/ping";
const PONG: &str = "bench/pong";

/// A rig that answers every step with the same precomputed samples.
struct FixedRig {
    info: RigInfo,
    samples: StepSamples,
    seq: u64,
}

impl Rig for FixedRig {
    fn info(&self) -> &RigInfo {
        &self.info
    }
    fn step(&mut self, command: &StepCommand) -> Result<StepSamples, RigError> {
        let mut s = self.samples.clone();
        s.seq = self.seq;
        s.applied_pressure_mpa = command.pressure_mpa;
        self.seq += 1;
        Ok(s)
    }
    fn reset(&mut self, _: &RigReset) -> Result<(), RigError> {
        self.seq = 0;
        Ok(())
    }
}

fn twin_samples() -> (PamTwin, StepSamples) {
    let twin = PamTwin::new("bench-twin", pamrc_core::pam::PamParams::default(), 1).unwrap();
    let s = twin.clone().step(&StepCommand::pressure(0.35)).unwrap();
    (twin, s)
}

fn serve(listen: &str) {
    let session = ZenohOptions::listen(listen).open().unwrap();
    let (twin, samples) = twin_samples();
    let fixed = FixedRig {
        info: RigInfo {
            id: "bench-fixed".into(),
            ..twin.info().clone()
        },
        samples,
        seq: 0,
    };
    let pong = session
        .declare_publisher(PONG)
        .congestion_control(CongestionControl::Block)
        .priority(Priority::DataHigh)
        .wait()
        .unwrap();
    let (_, s) = twin_samples();
    let reply = samples_to_proto(&s).encode_to_vec();
    let _ping = session
        .declare_subscriber(PING)
        .callback(move |_| pong.put(reply.clone()).wait().unwrap())
        .wait()
        .unwrap();
    let _agent = RigAgent::serve(
        &session,
        vec![Box::new(twin), Box::new(fixed)],
        &AgentOptions::default(),
    )
    .unwrap();
    // Serve until the parent closes our stdin (or dies).
    let _ = std::io::stdin().read_to_end(&mut Vec::new());
}

struct Stats {
    name: &'static str,
    rtt_us: Vec<f64>,
    wall_s: f64,
}

impl Stats {
    fn new(name: &'static str, mut rtt_us: Vec<f64>, wall_s: f64) -> Self {
        rtt_us.sort_by(f64::total_cmp);
        Self { name, rtt_us, wall_s }
    }
    fn pct(&self, p: f64) -> f64 {
        self.rtt_us[((self.rtt_us.len() - 1) as f64 * p).round() as usize]
    }
    fn rate(&self) -> f64 {
        self.rtt_us.len() as f64 / self.wall_s
    }
}

fn timed(steps: usize, mut f: impl FnMut()) -> (Vec<f64>, f64) {
    for _ in 0..steps / 10 {
        f();
    }
    let mut rtt = Vec::with_capacity(steps);
    let start = Instant::now();
    for _ in 0..steps {
        let t = Instant::now();
        f();
        rtt.push(t.elapsed().as_secs_f64() * 1e6);
    }
    (rtt, start.elapsed().as_secs_f64())
}

fn bare(session: &zenoh::Session, steps: usize) -> Stats {
    let ping = session
        .declare_publisher(PING)
        .congestion_control(CongestionControl::Block)
        .priority(Priority::DataHigh)
        .wait()
        .unwrap();
    let pong = session.declare_subscriber(PONG).wait().unwrap();
    let payload = command_to_proto(123_456, 0x1234_5678_9abc_def0, &StepCommand::pressure(0.35)).encode_to_vec();
    // Let the subscriber's declaration reach the other side.
    let deadline = Instant::now() + Duration::from_secs(5);
    loop {
        ping.put(payload.clone()).wait().unwrap();
        if pong.recv_timeout(Duration::from_millis(100)).unwrap().is_some() || Instant::now() > deadline {
            break;
        }
    }
    while pong.try_recv().unwrap().is_some() {}
    let (rtt, wall) = timed(steps, || {
        ping.put(payload.clone()).wait().unwrap();
        pong.recv_timeout(Duration::from_secs(2)).unwrap().expect("pong");
    });
    Stats::new("bare zenoh ping-pong, FIFO handler", rtt, wall)
}

/// The same ping-pong, received the way `RemoteRig` receives samples: a callback that
/// hands the payload to the waiting thread through a mutex and condition variable.
fn bare_callback(session: &zenoh::Session, steps: usize) -> Stats {
    use std::sync::{Arc, Condvar, Mutex};
    let ping = session
        .declare_publisher(PING)
        .congestion_control(CongestionControl::Block)
        .priority(Priority::DataHigh)
        .wait()
        .unwrap();
    let slot = Arc::new((Mutex::new(Vec::<Vec<u8>>::new()), Condvar::new()));
    let s = slot.clone();
    let _pong = session
        .declare_subscriber(PONG)
        .callback(move |sample| {
            s.0.lock().unwrap().push(sample.payload().to_bytes().into_owned());
            s.1.notify_all();
        })
        .wait()
        .unwrap();
    let payload = command_to_proto(123_456, 0x1234_5678_9abc_def0, &StepCommand::pressure(0.35)).encode_to_vec();
    let wait_one = |timeout: Duration| {
        let deadline = Instant::now() + timeout;
        let mut q = slot.0.lock().unwrap();
        while q.is_empty() {
            let left = deadline.saturating_duration_since(Instant::now());
            if left.is_zero() {
                return false;
            }
            q = slot.1.wait_timeout(q, left).unwrap().0;
        }
        q.clear();
        true
    };
    let deadline = Instant::now() + Duration::from_secs(5);
    loop {
        ping.put(payload.clone()).wait().unwrap();
        if wait_one(Duration::from_millis(100)) || Instant::now() > deadline {
            break;
        }
    }
    let (rtt, wall) = timed(steps, || {
        ping.put(payload.clone()).wait().unwrap();
        assert!(wait_one(Duration::from_secs(2)), "pong");
    });
    Stats::new("bare zenoh ping-pong, callback + condvar", rtt, wall)
}

fn rig(session: &zenoh::Session, id: &str, name: &'static str, steps: usize) -> Stats {
    let mut remote = RemoteRig::connect(session, id, &RemoteOptions::default()).unwrap();
    let mut n = 0u64;
    let (rtt, wall) = timed(steps, || {
        n += 1;
        let u = 0.3 + 0.2 * ((n % 12) as f64 / 12.0 * std::f64::consts::TAU).sin();
        remote.step(&StepCommand::pressure(u)).unwrap();
    });
    Stats::new(name, rtt, wall)
}

fn main() {
    if common::help("usage: cargo run --release --example rig_roundtrip -- [--steps 20000]\n\nWhat it measures and how: the header of examples/rig_roundtrip.rs (and benches/README.md).") {
        return;
    }
    let args: Vec<String> = std::env::args().collect();
    if args.get(1).map(String::as_str) == Some("serve") {
        return serve(&args[2]);
    }
    let steps: usize = args
        .iter()
        .position(|a| a == "--steps")
        .and_then(|i| args.get(i + 1))
        .map_or(20_000, |s| s.parse().expect("--steps N"));
    let port = std::net::TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port();
    let ep = format!("tcp/127.0.0.1:{port}");
    let mut child = Command::new(std::env::current_exe().unwrap())
        .args(["serve", &ep])
        .stdin(Stdio::piped())
        .spawn()
        .unwrap();
    let session = ZenohOptions::connect(&ep).open().unwrap();
    let watcher = RigWatcher::new(&session, "pamrc").unwrap();
    let missing = watcher.wait_for(&["bench-twin".into(), "bench-fixed".into()], Duration::from_secs(20));
    assert!(missing.is_empty(), "rigs never appeared: {missing:?}");

    let (mut twin, s) = twin_samples();
    let sizes = (
        command_to_proto(123_456, 1, &StepCommand::pressure(0.35)).encoded_len(),
        samples_to_proto(&s).encoded_len(),
    );
    let (twin_us, _) = timed(steps, || {
        twin.step(&StepCommand::pressure(0.35)).unwrap();
    });
    let twin_step = Stats::new("twin step, in process", twin_us, 1.0);

    let rows = [
        bare(&session, steps),
        bare_callback(&session, steps),
        rig(&session, "bench-fixed", "rig protocol, fixed samples", steps),
        rig(&session, "bench-twin", "rig protocol, twin", steps),
        bare_callback(&session, steps),
        bare(&session, steps),
    ];
    drop(child.stdin.take());
    let _ = child.kill();
    let _ = child.wait();

    println!(
        "payloads: command {} B, samples {} B; {steps} round trips per row",
        sizes.0, sizes.1
    );
    println!("twin step in process: p50 {:.1} µs", twin_step.pct(0.5));
    // The baseline is the faster bare variant (mean of its two runs, before and after).
    let fifo = (rows[0].pct(0.5) + rows[5].pct(0.5)) / 2.0;
    let callback = (rows[1].pct(0.5) + rows[4].pct(0.5)) / 2.0;
    let base = fifo.min(callback);
    println!("baseline: bare p50 {base:.1} µs (FIFO handler {fifo:.1}, callback + condvar {callback:.1})");
    println!("| path | p50 µs | p99 µs | steps/s | p50 / bare p50 |");
    println!("|---|---|---|---|---|");
    for r in &rows {
        println!(
            "| {} | {:.1} | {:.1} | {:.0} | {:.2} |",
            r.name,
            r.pct(0.5),
            r.pct(0.99),
            r.rate(),
            r.pct(0.5) / base
        );
    }
    println!(
        "protocol overhead over bare (p50): fixed samples {:+.1} µs, twin {:+.1} µs ({:+.1} µs without the twin's step)",
        rows[2].pct(0.5) - base,
        rows[3].pct(0.5) - base,
        rows[3].pct(0.5) - base - twin_step.pct(0.5)
    );
}
