//! Telemetry fan-out: a `pamrc serve --sim 10 --sim-mode realtime` process (ten twins on
//! their own clocks at τ = 0.1 s, held at their last pressure) streamed to 100 concurrent
//! gRPC subscribers of `Rigs.StreamSamples` (all ten rigs each) for a given time. Reports,
//! per subscriber, the samples received and skipped, and the server's CPU time and peak
//! memory (from /proc).
//!
//! ```sh
//! cargo build --release && cargo run --release --example server_fanout -- [--seconds 60] [--subscribers 100]
//! ```
#![allow(clippy::unwrap_used, clippy::expect_used, missing_docs)]

// Only its `help` here.
#[allow(dead_code)]
mod common;

use std::io::{BufRead, BufReader};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use pamrc_client::Client;
use tokio_stream::StreamExt;

fn arg(name: &str, default: u64) -> u64 {
    std::env::args()
        .skip_while(|a| a != name)
        .nth(1)
        .map_or(default, |s| s.parse().unwrap())
}

/// (utime + stime) clock ticks and VmHWM kB of process `pid`.
fn proc_stats(pid: u32) -> (u64, u64) {
    let stat = std::fs::read_to_string(format!("/proc/{pid}/stat")).unwrap_or_default();
    let fields: Vec<&str> = stat.rsplit(')').next().unwrap_or("").split_whitespace().collect();
    let ticks = fields.get(11).and_then(|s| s.parse::<u64>().ok()).unwrap_or(0)
        + fields.get(12).and_then(|s| s.parse::<u64>().ok()).unwrap_or(0);
    let status = std::fs::read_to_string(format!("/proc/{pid}/status")).unwrap_or_default();
    let hwm = status
        .lines()
        .find(|l| l.starts_with("VmHWM:"))
        .and_then(|l| l.split_whitespace().nth(1))
        .and_then(|s| s.parse().ok())
        .unwrap_or(0);
    (ticks, hwm)
}

#[tokio::main(flavor = "multi_thread", worker_threads = 2)]
async fn main() {
    if common::help("usage: cargo build --release && cargo run --release --example server_fanout -- [--seconds 60] [--subscribers 100]\n\nWhat it measures and how: the header of examples/server_fanout.rs (and benches/README.md).") {
        return;
    }
    let seconds = arg("--seconds", 60);
    let subscribers = arg("--subscribers", 100) as usize;
    let dir = std::env::var("CARGO_TARGET_DIR").unwrap_or_else(|_| "target".into());
    let data = tempfile::tempdir().unwrap();
    let mut child = Command::new(format!("{dir}/release/pamrc"))
        .args([
            "serve",
            "--grpc",
            "127.0.0.1:0",
            "--sim",
            "10",
            "--sim-mode",
            "realtime",
            "--data-dir",
        ])
        .arg(data.path())
        .stdout(Stdio::piped())
        .spawn()
        .expect("pamrc serve (build with cargo build --release first)");
    let pid = child.id();
    let mut line = String::new();
    BufReader::new(child.stdout.take().unwrap())
        .read_line(&mut line)
        .unwrap();
    let url = format!("http://{}", line.split_whitespace().nth(4).unwrap());
    let (ticks0, _) = proc_stats(pid);
    let t0 = Instant::now();
    let mut tasks = Vec::new();
    for i in 0..subscribers {
        let url = url.clone();
        tasks.push(tokio::spawn(async move {
            let client = Client::connect(&url, &format!("watcher-{i}")).await.unwrap();
            let mut stream = client.stream_samples(&[]).await.unwrap();
            let end = Instant::now() + Duration::from_secs(seconds);
            let (mut got, mut skipped, mut gaps) = (0u64, 0u64, 0u64);
            let mut last: std::collections::HashMap<String, u64> = Default::default();
            while let Ok(Some(item)) = tokio::time::timeout_at(end.into(), stream.next()).await {
                let m = item.unwrap();
                got += 1;
                skipped += m.skipped;
                let seq = m.samples.as_ref().map_or(0, |s| s.seq);
                if let Some(prev) = last.insert(m.rig_id.clone(), seq) {
                    if seq != prev + 1 {
                        gaps += 1;
                    }
                }
            }
            (got, skipped, gaps)
        }));
    }
    let mut results = Vec::new();
    for t in tasks {
        results.push(t.await.unwrap());
    }
    let wall = t0.elapsed().as_secs_f64();
    let (ticks1, hwm_kb) = proc_stats(pid);
    let _ = child.kill();
    let _ = child.wait();
    let tick_hz = 100.0; // Linux USER_HZ
    let cpu_s = (ticks1 - ticks0) as f64 / tick_hz;
    let got: Vec<u64> = results.iter().map(|r| r.0).collect();
    let skipped: u64 = results.iter().map(|r| r.1).sum();
    let gaps: u64 = results.iter().map(|r| r.2).sum();
    println!(
        "{subscribers} subscribers x 10 realtime rigs for {seconds} s: samples per subscriber min {} max {} (10 rigs x 10 Hz x {seconds} s = {}); skipped {skipped}, seq gaps {gaps}; server CPU {cpu_s:.1} s over {wall:.1} s ({:.0}% of one core), peak RSS {:.0} MiB",
        got.iter().min().unwrap(),
        got.iter().max().unwrap(),
        10 * 10 * seconds,
        100.0 * cpu_s / wall,
        hwm_kb as f64 / 1024.0
    );
}
