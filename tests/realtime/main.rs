//! Realtime closed loop through a server: realtime twins in their own processes, a server
//! session driving them with recording on and observers attached, the rigs' late steps and
//! the server's control timing (issue 16, part 4).
//!
//! What it asserts of late steps: none of the server's making (`ControlTiming.late_steps_server`:
//! the server answered every step within half the command window τ/L = 20 ms), and at most a
//! rare few lost outside it. A virtual machine stalls its threads now and then, real-time
//! priority or not: in CI (2 vCPUs) one run saw 2 late steps of 1,200 with the server's
//! latency max 0.9 ms — a rig's clock or the network had stalled for more than the 20 ms
//! window. Such steps are counted, attributed and printed (the rigs' warnings, on stderr, say
//! which thread stalled and by how much); they fail the test only beyond [`OUTSIDE_MAX`].
//!
//! A test binary of its own: cargo runs test binaries one after another, so no other test
//! competes with the rigs' clocks and the session thread for the cores during its 60 s. In
//! `tests/it`, among 52 tests on 2 cores, it saw a late step (1 of 1,200; latency p99.9
//! 9.9 ms) — the contention the benchmark's notes describe, not a defect of the loop.

#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::sync::{Mutex, PoisonError};
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};

use pamrc_client::{phase, signal, Client, SessionOptions, StepsOptions};
use tokio_stream::StreamExt;

#[path = "../it/util.rs"]
#[allow(dead_code)]
mod util;

use util::{pamrc, ServerProcess};

/// Deadline of one awaited stream item.
const ITEM: Duration = Duration::from_secs(30);
/// SCHED_FIFO priority of the session thread and of the rigs' clock threads.
const RT_PRIORITY: &str = "50";
/// How long the rigs take to appear on the server.
const APPEAR: Duration = Duration::from_secs(30);
/// Late rig-steps lost outside the server (stalled host, network) that the test tolerates:
/// 1 % of the 1,200 rig-steps. More is no longer a rare stall but a loop that misses.
const OUTSIDE_MAX: u64 = 12;

/// The tests of this binary run one at a time: each needs the cores to itself.
static ALONE: Mutex<()> = Mutex::new(());

/// A child process killed (and reaped) when dropped.
struct Child(std::process::Child);

impl Drop for Child {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

/// Writes a line of figures to stderr itself, which the test harness does not capture.
fn report(line: String) {
    use std::io::Write as _;
    let _ = writeln!(std::io::stderr(), "{line}");
}

fn free_endpoint() -> String {
    let port = std::net::TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port();
    format!("tcp/127.0.0.1:{port}")
}

#[test]
fn two_realtime_rigs_in_their_own_processes_run_60_s_without_a_late_step_of_the_servers_making() {
    let _alone = ALONE.lock().unwrap_or_else(PoisonError::into_inner);
    let ep = free_endpoint();
    // Real-time priority for the session thread and the rigs' clocks (and the rigs' memory
    // locked), as a lab runs a realtime loop; without the right (not root) they log that and
    // run as normal threads.
    let server = ServerProcess::start(&["--zenoh-listen", &ep, "--session-rt-priority", RT_PRIORITY]);
    // Each twin in its own process: their clocks are apart, only the wall clock's grid of
    // τ = 0.1 s (the default) makes them step together.
    let rigs: Vec<Child> = ["rt-a", "rt-b"]
        .iter()
        .map(|id| realtime_rig(&ep, id, &["--rt-priority", RT_PRIORITY]))
        .collect();
    runtime().block_on(async {
        let client = Client::connect(&server.url(), "realtime").await.unwrap();
        wait_online(&client, &["rt-a", "rt-b"]).await;
        let s = client
            .create_session(SessionOptions::new(&["rt-a", "rt-b"]).record(true))
            .await
            .unwrap();
        // 60 s at τ = 0.1 s.
        let steps = 600;
        let mut observers = Vec::new();
        for _ in 0..4 {
            // With the rigs' samples: their late flags and start times.
            let mut stream = s
                .steps_with(StepsOptions {
                    include_samples: true,
                    ..StepsOptions::default()
                })
                .await
                .unwrap();
            observers.push(tokio::spawn(async move {
                let (mut seen, mut late, mut spread_max_ns) = (0u64, 0u64, 0u64);
                while seen < steps {
                    let Ok(Some(Ok(e))) = tokio::time::timeout(ITEM, stream.next()).await else {
                        break;
                    };
                    seen += 1 + e.skipped;
                    late += e.samples.iter().filter(|m| m.late).count() as u64;
                    let starts: Vec<u64> = e.samples.iter().map(|m| m.start_unix_ns).collect();
                    assert!(starts.iter().all(|t| *t > 0), "realtime samples carry their start time");
                    let (lo, hi) = (starts.iter().min().unwrap(), starts.iter().max().unwrap());
                    spread_max_ns = spread_max_ns.max(hi - lo);
                }
                (seen, late, spread_max_ns)
            }));
        }
        let sines = vec![signal::sine(0.2, 0.3, 1.2), signal::sine(0.2, 0.3, 2.4)];
        let open = pamrc_client::proto::Phase {
            signals: sines,
            ..phase::open(signal::sine(0.2, 0.3, 1.2), steps)
        };
        let started = Instant::now();
        tokio::time::timeout(Duration::from_secs(120), s.run(vec![open], true))
            .await
            .expect("60 s of steps end within 120 s")
            .unwrap();
        let elapsed_s = started.elapsed().as_secs_f64();
        let info = s.refresh().await.unwrap();
        let c = info.control.expect("the session measured its control timing");
        // Straight to stderr, past the harness's capture: CI's log shows the figures of a
        // passing run too.
        report(format!(
            "2 realtime rigs, τ = 0.1 s, {steps} steps in {elapsed_s:.1} s: control latency p50 {:.3} ms, p99 {:.3} ms, p99.9 {:.3} ms, max {:.3} ms; step-start spread p50 {:.3} ms, p99 {:.3} ms, max {:.3} ms; late steps {} (of the server's making {})",
            c.latency_p50_s * 1e3,
            c.latency_p99_s * 1e3,
            c.latency_p999_s * 1e3,
            c.latency_max_s * 1e3,
            c.start_spread_p50_s * 1e3,
            c.start_spread_p99_s * 1e3,
            c.start_spread_max_s * 1e3,
            c.late_steps,
            c.late_steps_server,
        ));
        // Every step but the first has its latency measured (the first has no step before).
        assert_eq!(c.steps, steps - 1);
        for o in observers {
            let (seen, late, spread_max_ns) = o.await.unwrap();
            assert_eq!(seen, steps, "an observer saw every step (or was told it skipped)");
            assert_eq!(late, c.late_steps, "an observer saw the late flags the session counted");
            report(format!(
                "observer: {seen} steps, max step-start spread {:.3} ms",
                spread_max_ns as f64 * 1e-6
            ));
        }
        // The rigs flag a step late when its command missed the boundary: never because the
        // server was slow, and rarely for any other reason.
        assert_eq!(c.late_steps_server, 0, "late steps of the server's making");
        assert!(
            c.late_steps <= OUTSIDE_MAX,
            "{} late steps lost outside the server (more than {OUTSIDE_MAX}): the rigs' warnings above say which thread stalled",
            c.late_steps
        );
        if c.late_steps > 0 {
            report(format!(
                "{} late steps lost outside the server (a stalled host or the network; see the rigs' warnings above)",
                c.late_steps
            ));
        }
        s.delete().await.unwrap();
    });
    drop(rigs);
}

/// `pamrc rig sim` serving one realtime twin `id` on `ep`, in a process of its own.
fn realtime_rig(ep: &str, id: &str, extra: &[&str]) -> Child {
    Child(
        pamrc()
            .args(["rig", "sim", "--connect", ep, "--id", id, "--mode", "realtime"])
            .args(extra)
            .stdin(std::process::Stdio::null())
            .stdout(std::process::Stdio::null())
            .spawn()
            .unwrap(),
    )
}

/// The client's runtime: two workers, as a small client machine has.
fn runtime() -> tokio::runtime::Runtime {
    tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()
        .unwrap()
}

/// Waits until the rigs `ids` are online on the server.
async fn wait_online(client: &Client, ids: &[&str]) {
    let deadline = Instant::now() + APPEAR;
    loop {
        let online = client.rigs().await.unwrap();
        let up = ids.iter().all(|id| {
            online
                .iter()
                .any(|r| r.online && r.info.as_ref().is_some_and(|i| i.id == *id))
        });
        if up {
            return;
        }
        assert!(Instant::now() < deadline, "the realtime rigs did not appear");
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
}

/// The attribution the first test relies on, checked with a stall made on purpose: the rig's
/// process is stopped (SIGSTOP) across the moment it publishes a step's samples, for longer
/// than the command window, three times. Each stall costs a late step, and none of them is
/// counted as the server's.
#[test]
fn a_rig_host_that_stalls_makes_late_steps_not_of_the_servers_making() {
    let _alone = ALONE.lock().unwrap_or_else(PoisonError::into_inner);
    let ep = free_endpoint();
    let server = ServerProcess::start(&["--zenoh-listen", &ep]);
    let rig = realtime_rig(&ep, "rt-stall", &[]);
    let pid = libc::pid_t::try_from(rig.0.id()).unwrap();
    runtime().block_on(async {
        let client = Client::connect(&server.url(), "realtime").await.unwrap();
        wait_online(&client, &["rt-stall"]).await;
        let s = client.create_session(SessionOptions::new(&["rt-stall"])).await.unwrap();
        // τ = 0.1 s, L = 5: a step's samples go out 80 ms after its boundary (on the wall
        // clock's grid of 100 ms), and the command window is 20 ms. A stall from 70 ms to
        // 115 ms into a step publishes its samples 35 ms late, after the next boundary.
        let stalls = 3;
        let staller = tokio::spawn(async move {
            tokio::time::sleep(Duration::from_secs(3)).await;
            for _ in 0..stalls {
                let phase_ns = SystemTime::now().duration_since(UNIX_EPOCH).unwrap().as_nanos() % 100_000_000;
                let to_70_ms = (170_000_000 - phase_ns) % 100_000_000;
                tokio::time::sleep(Duration::from_nanos(u64::try_from(to_70_ms).unwrap())).await;
                // SAFETY: kill(2) with a valid signal on the rig's pid, our own child.
                unsafe { libc::kill(pid, libc::SIGSTOP) };
                tokio::time::sleep(Duration::from_millis(45)).await;
                // SAFETY: as above.
                unsafe { libc::kill(pid, libc::SIGCONT) };
                tokio::time::sleep(Duration::from_secs(1)).await;
            }
        });
        let steps = 100;
        tokio::time::timeout(
            Duration::from_secs(60),
            s.run(vec![phase::open(signal::sine(0.2, 0.3, 1.2), steps)], true),
        )
        .await
        .expect("10 s of steps end within 60 s")
        .unwrap();
        staller.await.unwrap();
        let c = s.refresh().await.unwrap().control.expect("the session measured its control timing");
        report(format!(
            "1 realtime rig stopped {stalls} times for 45 ms across a publish: late steps {} (of the server's making {}), latency max {:.3} ms",
            c.late_steps,
            c.late_steps_server,
            c.latency_max_s * 1e3
        ));
        assert!(
            c.late_steps >= stalls,
            "each stall across a publish makes the next step late"
        );
        assert_eq!(c.late_steps_server, 0, "no late step of the stalls is the server's");
        s.delete().await.unwrap();
    });
    drop(rig);
}
