//! Soak test of `pamrc serve` (issue 12): a bounded run of the server under a steady mixed
//! load, reporting whether anything grows or breaks.
//!
//! - 20 simulated rigs: 10 lockstep twins embedded in the server (`sim-0..9`) and 10
//!   realtime twins in a `pamrc rig sim` process on their own clocks (`rt-0..9`, τ = 0.1 s).
//! - 5 clients create a recorded session, run washout + collect + train + closed loop
//!   (lockstep, ~4,000 steps) or a short realtime protocol (~60 steps), check that the
//!   recording has exactly one row per step, and delete the session, in a loop.
//! - 30 observers connect, follow a live session's steps, a rig's samples or the rig list
//!   for 1-5 s, disconnect, and again.
//! - A prober steps the reserved rig `sim-9` directly (`Rigs.StepRig`) every 20 ms: the
//!   p99 of that round trip per minute is the step latency reported.
//!
//! Samples the server's RSS, open files and threads every 10 s; reports them at the start,
//! after the warm-up and at the end (growth after warm-up), the panics in its log, the
//! recordings whose rows differ from their steps, and the p99 per minute.
//!
//! ```sh
//! cargo build --release && cargo run --release --example soak -- --minutes 30 [--warmup 5]
//! ```
#![allow(clippy::unwrap_used, clippy::expect_used, missing_docs)]

// Only its `help` here.
#[allow(dead_code)]
mod common;

use std::io::{BufRead, BufReader};
use std::process::{Child, Command, Stdio};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use pamrc_client::{phase, signal, Client, SessionOptions};
use tokio_stream::StreamExt;

fn arg(name: &str, default: f64) -> f64 {
    std::env::args()
        .skip_while(|a| a != name)
        .nth(1)
        .map_or(default, |s| s.parse().unwrap())
}

/// RSS (kB), open files and threads of process `pid`.
fn proc_sample(pid: u32) -> (u64, usize, u64) {
    let status = std::fs::read_to_string(format!("/proc/{pid}/status")).unwrap_or_default();
    let field = |name: &str| {
        status
            .lines()
            .find(|l| l.starts_with(name))
            .and_then(|l| l.split_whitespace().nth(1))
            .and_then(|s| s.parse().ok())
            .unwrap_or(0)
    };
    let fds = std::fs::read_dir(format!("/proc/{pid}/fd")).map_or(0, |d| d.count());
    (field("VmRSS:"), fds, field("Threads:"))
}

struct Killed(Child);

impl Drop for Killed {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port()
}

#[derive(Default)]
struct Counters {
    sessions: AtomicU64,
    steps: AtomicU64,
    mismatched: AtomicU64,
    errors: AtomicU64,
    observer_rounds: AtomicU64,
    events_seen: AtomicU64,
}

fn p99(v: &mut [f64]) -> f64 {
    if v.is_empty() {
        return f64::NAN;
    }
    v.sort_by(f64::total_cmp);
    v[((v.len() as f64 * 0.99).ceil() as usize)
        .saturating_sub(1)
        .min(v.len() - 1)]
}

/// One worker's loop: a session on its lockstep rig, then one on its realtime rig.
async fn worker(url: String, i: usize, end: Instant, c: Arc<Counters>, log: Arc<Mutex<Vec<String>>>) {
    let client = Client::connect(&url, &format!("worker-{i}"))
        .await
        .unwrap()
        .with_timeouts(Duration::from_secs(30), Duration::from_secs(600));
    let mut round = 0u64;
    while Instant::now() < end {
        let realtime = round % 4 == 3;
        let rig = if realtime {
            format!("rt-{i}")
        } else {
            format!("sim-{i}")
        };
        let mut opts = SessionOptions::new(&[rig.as_str()]).record(true);
        if !realtime {
            opts = opts.reset(round, 0.1, 100.0);
        }
        let result = async {
            let s = client.create_session(opts).await?;
            let sine = signal::sine(0.2, 0.3, 1.2);
            let phases = if realtime {
                vec![phase::washout(sine, 60)]
            } else {
                vec![
                    phase::washout(sine.clone(), 300),
                    phase::offset(phase::collect(sine, 1500), 300),
                    phase::train(),
                    phase::closed(2000),
                ]
            };
            let ran = async {
                s.run(phases, true).await?;
                s.refresh().await
            }
            .await;
            // A failed session is deleted too, so that its rig is free for the next round.
            let deleted = s.delete().await;
            let info = ran?;
            deleted?;
            let rec = client.recording(&info.recording_id).await?;
            pamrc_client::Result::Ok((info.steps, rec.rows))
        }
        .await;
        match result {
            Ok((steps, rows)) => {
                c.sessions.fetch_add(1, Ordering::Relaxed);
                c.steps.fetch_add(steps, Ordering::Relaxed);
                if rows != steps {
                    c.mismatched.fetch_add(1, Ordering::Relaxed);
                    log.lock()
                        .unwrap()
                        .push(format!("worker {i}: {rows} rows for {steps} steps"));
                }
            }
            Err(e) => {
                c.errors.fetch_add(1, Ordering::Relaxed);
                log.lock().unwrap().push(format!("worker {i} ({rig}): {e}"));
                tokio::time::sleep(Duration::from_secs(1)).await;
            }
        }
        round += 1;
    }
}

/// One observer's loop: connect, follow something for 1-5 s, disconnect.
async fn observer(url: String, i: usize, end: Instant, c: Arc<Counters>) {
    let mut round = 0u64;
    while Instant::now() < end {
        let Ok(client) = Client::connect(&url, &format!("observer-{i}")).await else {
            tokio::time::sleep(Duration::from_secs(1)).await;
            continue;
        };
        let hold = Duration::from_millis(1000 + (i as u64 * 397 + round * 911) % 4000);
        let until = Instant::now() + hold;
        let kind = (i + round as usize) % 3;
        let mut seen = 0u64;
        match kind {
            0 => {
                if let Ok(list) = client.sessions().await {
                    if let Some(info) = list.get((i + round as usize) % list.len().max(1)) {
                        if let Ok(s) = client.session(&info.session_id).await {
                            if let Ok(mut st) = s.steps(false).await {
                                while let Ok(Some(Ok(_))) = tokio::time::timeout_at(until.into(), st.next()).await {
                                    seen += 1;
                                }
                            }
                        }
                    }
                }
            }
            1 => {
                let rig = format!("{}-{}", if i % 2 == 0 { "sim" } else { "rt" }, i % 10);
                if let Ok(mut st) = client.stream_samples(&[rig.as_str()]).await {
                    while let Ok(Some(Ok(_))) = tokio::time::timeout_at(until.into(), st.next()).await {
                        seen += 1;
                    }
                }
            }
            _ => {
                if let Ok(mut st) = client.watch_rigs().await {
                    while let Ok(Some(Ok(_))) = tokio::time::timeout_at(until.into(), st.next()).await {
                        seen += 1;
                    }
                }
            }
        }
        tokio::time::sleep_until(until.into()).await;
        c.observer_rounds.fetch_add(1, Ordering::Relaxed);
        c.events_seen.fetch_add(seen, Ordering::Relaxed);
        round += 1;
    }
}

#[tokio::main(flavor = "multi_thread", worker_threads = 2)]
async fn main() {
    if common::help("usage: cargo build --release && cargo run --release --example soak -- --minutes 30 [--warmup 5]\n\nWhat it measures and how: the header of examples/soak.rs (and benches/README.md).") {
        return;
    }
    let minutes = arg("--minutes", 30.0);
    let warmup_min = arg("--warmup", 5.0).min(minutes / 2.0);
    let dir = std::env::var("CARGO_TARGET_DIR").unwrap_or_else(|_| "target".into());
    let bin = format!("{dir}/release/pamrc");
    let data = tempfile::tempdir().unwrap();
    let log_path = data.path().join("server.log");
    let endpoint = format!("tcp/127.0.0.1:{}", free_port());
    let _rigs = Killed(
        Command::new(&bin)
            .args([
                "rig", "sim", "--id", "rt", "--count", "10", "--mode", "realtime", "--listen", &endpoint,
            ])
            .stdout(Stdio::null())
            .spawn()
            .expect("pamrc rig sim (build with cargo build --release first)"),
    );
    let mut server = Command::new(&bin)
        .args([
            "serve",
            "--grpc",
            "127.0.0.1:0",
            "--sim",
            "10",
            "--zenoh-connect",
            &endpoint,
            "--data-dir",
        ])
        .arg(data.path().join("data"))
        .stdout(Stdio::piped())
        .stderr(std::fs::File::create(&log_path).unwrap())
        .spawn()
        .expect("pamrc serve");
    let pid = server.id();
    let mut line = String::new();
    BufReader::new(server.stdout.take().unwrap())
        .read_line(&mut line)
        .unwrap();
    let server = Killed(server);
    let url = format!("http://{}", line.split_whitespace().nth(4).unwrap());
    let probe = Client::connect(&url, "prober").await.unwrap();
    let wait_start = Instant::now();
    while probe.rigs().await.unwrap().iter().filter(|r| r.online).count() < 20 {
        assert!(wait_start.elapsed() < Duration::from_secs(60), "20 rigs appear");
        tokio::time::sleep(Duration::from_millis(200)).await;
    }
    let t0 = Instant::now();
    let end = t0 + Duration::from_secs_f64(minutes * 60.0);
    let start = proc_sample(pid);
    let counters = Arc::new(Counters::default());
    let log = Arc::new(Mutex::new(Vec::new()));
    let mut tasks = Vec::new();
    for i in 0..5 {
        tasks.push(tokio::spawn(worker(url.clone(), i, end, counters.clone(), log.clone())));
    }
    for i in 0..30 {
        tasks.push(tokio::spawn(observer(url.clone(), i, end, counters.clone())));
    }
    // The prober, and the samples of the process, on this task.
    let mut latencies: Vec<Vec<f64>> = Vec::new();
    let mut samples: Vec<(f64, (u64, usize, u64))> = vec![(0.0, start)];
    let mut warm = None;
    let mut next_sample = Instant::now() + Duration::from_secs(10);
    let mut probe_errors = 0u64;
    while Instant::now() < end {
        let minute = (t0.elapsed().as_secs() / 60) as usize;
        if latencies.len() <= minute {
            latencies.resize_with(minute + 1, Vec::new);
        }
        let s = Instant::now();
        match probe.step_rig("sim-9", 0.3, None).await {
            Ok(_) => latencies[minute].push(s.elapsed().as_secs_f64() * 1e3),
            Err(_) => probe_errors += 1,
        }
        if Instant::now() >= next_sample {
            let at = t0.elapsed().as_secs_f64() / 60.0;
            let sample = proc_sample(pid);
            samples.push((at, sample));
            if warm.is_none() && at >= warmup_min {
                warm = Some(sample);
            }
            next_sample += Duration::from_secs(10);
        }
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
    for t in tasks {
        let _ = tokio::time::timeout(Duration::from_secs(120), t).await;
    }
    let last = proc_sample(pid);
    let warm = warm.unwrap_or(last);
    drop(server);
    let log_text = std::fs::read_to_string(&log_path).unwrap_or_default();
    let panics = log_text.matches("panicked").count();
    let growth = |a: f64, b: f64| if a > 0.0 { (b - a) / a * 100.0 } else { 0.0 };
    println!("# soak: {minutes} min, warm-up {warmup_min} min");
    println!("| | RSS MB | open files | threads |");
    println!("|---|---|---|---|");
    for (name, (rss, fds, th)) in [("start", start), ("after warm-up", warm), ("end", last)] {
        println!("| {name} | {:.1} | {fds} | {th} |", rss as f64 / 1024.0);
    }
    println!(
        "| growth after warm-up | {:+.1} % | {:+.1} % | {:+.1} % |",
        growth(warm.0 as f64, last.0 as f64),
        growth(warm.1 as f64, last.1 as f64),
        growth(warm.2 as f64, last.2 as f64)
    );
    let c = &counters;
    println!(
        "sessions {} ({} steps), recordings with rows != steps: {}, worker errors: {}, observer rounds {} ({} events), probe errors {probe_errors}, panics in the server log: {panics}",
        c.sessions.load(Ordering::Relaxed),
        c.steps.load(Ordering::Relaxed),
        c.mismatched.load(Ordering::Relaxed),
        c.errors.load(Ordering::Relaxed),
        c.observer_rounds.load(Ordering::Relaxed),
        c.events_seen.load(Ordering::Relaxed),
    );
    println!("p99 StepRig round trip per minute, ms:");
    let per_minute: Vec<String> = latencies
        .iter_mut()
        .enumerate()
        .map(|(m, v)| format!("{m}:{:.2} (n={})", p99(v), v.len()))
        .collect();
    println!("{}", per_minute.join(", "));
    println!("RSS (MB) every 10 s:");
    let rss: Vec<String> = samples
        .iter()
        .map(|(at, s)| format!("{at:.1}m:{:.0}", s.0 as f64 / 1024.0))
        .collect();
    println!("{}", rss.join(" "));
    for l in log.lock().unwrap().iter().take(20) {
        println!("  {l}");
    }
}
