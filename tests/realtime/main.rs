//! Realtime closed loop through a server: realtime twins in their own processes, a server
//! session driving them with recording on and observers attached, the rigs' late steps and
//! the server's control timing (issue 16, part 4).
//!
//! A test binary of its own: cargo runs test binaries one after another, so no other test
//! competes with the rigs' clocks and the session thread for the cores during its 60 s. In
//! `tests/it`, among 52 tests on 2 cores, it saw a late step (1 of 1,200; latency p99.9
//! 9.9 ms) — the contention the benchmark's notes describe, not a defect of the loop.

#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::time::{Duration, Instant};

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

/// A child process killed (and reaped) when dropped.
struct Child(std::process::Child);

impl Drop for Child {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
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
fn two_realtime_rigs_in_their_own_processes_run_60_s_without_a_late_step() {
    let ep = free_endpoint();
    // Real-time priority for the session thread and the rigs' clocks (and the rigs' memory
    // locked), as a lab runs a realtime loop; without the right (not root) they log that and
    // run as normal threads.
    let server = ServerProcess::start(&["--zenoh-listen", &ep, "--session-rt-priority", RT_PRIORITY]);
    // Each twin in its own process: their clocks are apart, only the wall clock's grid of
    // τ = 0.1 s (the default) makes them step together.
    let rigs: Vec<Child> = ["rt-a", "rt-b"]
        .iter()
        .map(|id| {
            Child(
                pamrc()
                    .args(["rig", "sim", "--connect", &ep, "--id", id, "--mode", "realtime"])
                    .args(["--rt-priority", RT_PRIORITY])
                    .stdin(std::process::Stdio::null())
                    .stdout(std::process::Stdio::null())
                    .spawn()
                    .unwrap(),
            )
        })
        .collect();
    let rt = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()
        .unwrap();
    rt.block_on(async {
        let client = Client::connect(&server.url(), "realtime").await.unwrap();
        let deadline = Instant::now() + APPEAR;
        loop {
            let online = client.rigs().await.unwrap();
            let up = ["rt-a", "rt-b"]
                .iter()
                .all(|id| online.iter().any(|r| r.online && r.info.as_ref().is_some_and(|i| i.id == *id)));
            if up {
                break;
            }
            assert!(Instant::now() < deadline, "the realtime rigs did not appear");
            tokio::time::sleep(Duration::from_millis(100)).await;
        }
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
        println!(
            "2 realtime rigs, τ = 0.1 s, {steps} steps in {elapsed_s:.1} s: control latency p50 {:.3} ms, p99 {:.3} ms, p99.9 {:.3} ms, max {:.3} ms; step-start spread p50 {:.3} ms, p99 {:.3} ms, max {:.3} ms; late steps {}",
            c.latency_p50_s * 1e3,
            c.latency_p99_s * 1e3,
            c.latency_p999_s * 1e3,
            c.latency_max_s * 1e3,
            c.start_spread_p50_s * 1e3,
            c.start_spread_p99_s * 1e3,
            c.start_spread_max_s * 1e3,
            c.late_steps,
        );
        // Every step but the first has its latency measured (the first has no step before).
        assert_eq!(c.steps, steps - 1);
        for o in observers {
            let (seen, late, spread_max_ns) = o.await.unwrap();
            assert_eq!(seen, steps, "an observer saw every step (or was told it skipped)");
            assert_eq!(late, 0, "an observer saw samples the rigs flagged late");
            println!("observer: {seen} steps, max step-start spread {:.3} ms", spread_max_ns as f64 * 1e-6);
        }
        // The rigs flag a step late when its command missed the boundary.
        assert_eq!(c.late_steps, 0, "steps the rigs flagged late");
        s.delete().await.unwrap();
    });
    drop(rigs);
}
