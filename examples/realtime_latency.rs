//! Realtime control latency of the server (issue 16, part 4): for τ = 0.01 s and 0.1 s and
//! 1 and 4 rigs, each rig a `pamrc rig sim --mode realtime` process of its own, one
//! `pamrc serve` process drives them in a recorded session with 20 StreamSteps observers
//! attached, and prints what the server measured (SessionInfo.control): the control latency
//! (last sample of step n arrived → last command of step n+1 put) as p50 / p99 / p99.9 /
//! max, the steps the rigs flagged late, and the spread of the rigs' step start times.
//! `--rt-priority N` raises the session thread and the rigs' clock threads to SCHED_FIFO N
//! (and locks the rigs' memory).
//!
//! ```sh
//! cargo build --release && cargo run --release --example realtime_latency -- [--minutes 10] [--rt-priority 50] [--taus 0.01,0.1] [--rigs 1,4]
//! ```
#![allow(clippy::unwrap_used, clippy::expect_used, missing_docs)]

use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use pamrc_client::{phase, proto, signal, Client, SessionOptions};
use tokio_stream::StreamExt;

mod common;
use common::{arg, binary, free_endpoint, Guard};

/// StreamSteps observers per session (the issue's figure).
const OBSERVERS: usize = 20;

fn list<T: std::str::FromStr>(s: &str) -> Vec<T> {
    s.split(',')
        .map(|v| v.parse().ok().expect("a list of numbers"))
        .collect()
}

async fn measure(tau_s: f64, rigs: usize, minutes: f64, rt_priority: Option<&str>) {
    let ep = free_endpoint();
    let data = tempfile::tempdir().unwrap();
    let mut serve_args = vec!["--zenoh-listen", ep.as_str()];
    if let Some(p) = rt_priority {
        serve_args.extend(["--session-rt-priority", p]);
    }
    let (_server, addr) = common::serve(data.path(), &serve_args);
    let params = tempfile::NamedTempFile::new().unwrap();
    std::fs::write(params.path(), format!(r#"{{"tau_s": {tau_s}}}"#)).unwrap();
    let ids: Vec<String> = (0..rigs).map(|i| format!("rt-{i}")).collect();
    let _rigs: Vec<Guard> = ids
        .iter()
        .map(|id| {
            let child = Command::new(binary())
                .args([
                    "rig",
                    "sim",
                    "--connect",
                    &ep,
                    "--id",
                    id,
                    "--mode",
                    "realtime",
                    "--params",
                ])
                .arg(params.path())
                .args(rt_priority.map(|p| ["--rt-priority", p]).into_iter().flatten())
                .stdin(Stdio::null())
                .stdout(Stdio::null())
                .spawn()
                .unwrap();
            Guard(child)
        })
        .collect();
    // A waiting Run lasts the whole phase: its deadline is the phase's length and a margin.
    let phase_s = minutes * 60.0;
    let client = Client::connect(&format!("http://{addr}"), "bench")
        .await
        .unwrap()
        .with_timeouts(Duration::from_secs(30), Duration::from_secs_f64(phase_s * 1.5 + 60.0));
    let deadline = Instant::now() + Duration::from_secs(30);
    loop {
        let online = client.rigs().await.unwrap();
        let up = ids.iter().all(|id| {
            online
                .iter()
                .any(|r| r.online && r.info.as_ref().is_some_and(|i| &i.id == id))
        });
        if up {
            break;
        }
        assert!(Instant::now() < deadline, "the rigs did not appear");
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
    let refs: Vec<&str> = ids.iter().map(String::as_str).collect();
    let s = client
        .create_session(SessionOptions::new(&refs).record(true))
        .await
        .unwrap();
    let steps = (minutes * 60.0 / tau_s).round() as u64;
    let mut observers = Vec::new();
    for _ in 0..OBSERVERS {
        let mut stream = s.steps(false).await.unwrap();
        observers.push(tokio::spawn(async move {
            let mut seen = 0u64;
            while let Ok(Some(Ok(e))) = tokio::time::timeout(Duration::from_secs(5), stream.next()).await {
                seen += 1 + e.skipped;
                if seen >= steps {
                    break;
                }
            }
            seen
        }));
    }
    // Open loop with a sine per rig: the session's hot path is the closed loop's but for
    // the readout's dot product (D = 20 per rig, well under a microsecond).
    let open = proto::Phase {
        signals: (0..rigs)
            .map(|r| signal::sine(0.2, 0.3, 1.2 * (r + 1) as f64))
            .collect(),
        ..phase::open(signal::sine(0.2, 0.3, 1.2), steps)
    };
    s.run(vec![open], true).await.unwrap();
    let c = s.refresh().await.unwrap().control.expect("control timing measured");
    let mut seen_min = u64::MAX;
    for o in observers {
        seen_min = seen_min.min(o.await.unwrap());
    }
    let ms = |v: f64| v * 1e3;
    println!(
        "| {tau_s} | {rigs} | {steps} | {:.3} | {:.3} | {:.3} | {:.3} | {} ({}) | {:.3} | {:.3} | {:.3} | {} |",
        ms(c.latency_p50_s),
        ms(c.latency_p99_s),
        ms(c.latency_p999_s),
        ms(c.latency_max_s),
        c.late_steps,
        c.late_steps_server,
        ms(c.start_spread_p50_s),
        ms(c.start_spread_p99_s),
        ms(c.start_spread_max_s),
        seen_min,
    );
    s.delete().await.unwrap();
}

#[tokio::main]
async fn main() {
    if common::help("usage: cargo build --release && cargo run --release --example realtime_latency -- [--minutes 10] [--rt-priority 50] [--taus 0.01,0.1] [--rigs 1,4]\n\nWhat it measures and how: the header of examples/realtime_latency.rs (and benches/README.md).") {
        return;
    }
    let args: Vec<String> = std::env::args().collect();
    let minutes: f64 = arg(&args, "--minutes").map_or(10.0, |m| m.parse().expect("--minutes"));
    let taus: Vec<f64> = arg(&args, "--taus").map_or(vec![0.01, 0.1], |s| list(&s));
    let rigs: Vec<usize> = arg(&args, "--rigs").map_or(vec![1, 4], |s| list(&s));
    let rt_priority = arg(&args, "--rt-priority");
    println!(
        "{minutes} min per configuration, {OBSERVERS} observers, recording on, session thread and rig clocks {}",
        rt_priority.as_deref().map_or("normal".to_string(), |p| format!(
            "SCHED_FIFO {p} (rigs' memory locked)"
        ))
    );
    println!("| τ s | rigs | steps | latency p50 ms | p99 ms | p99.9 ms | max ms | late steps (server's) | start spread p50 ms | p99 ms | max ms | min steps an observer saw |");
    println!("|---|---|---|---|---|---|---|---|---|---|---|---|");
    for &tau_s in &taus {
        for &k in &rigs {
            measure(tau_s, k, minutes, rt_priority.as_deref()).await;
        }
    }
}
