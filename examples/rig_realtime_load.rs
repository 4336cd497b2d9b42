//! Realtime closed loop at scale: one `pamrc rig sim --count N --mode realtime` process and
//! this controller process, driving every rig in closed loop for a while and counting late
//! commands. Used for the "Rig protocol" section of `benches/README.md`.
//!
//! ```sh
//! cargo build --release && cargo run --release --example rig_realtime_load -- --rigs 100 --duration-s 600
//! ```
//!
//! Each controller thread owns a group of rigs; per step it waits for each rig's samples
//! of step n, computes u_{n+1} from them (a saturated linear map of the last length
//! reading) and sends it. Late commands are counted from the samples' `late` flag (after
//! a warm-up of 3 steps per rig) and, over the whole run, by the rig process itself.
#![allow(clippy::unwrap_used, clippy::expect_used)]

// Only its `help` here.
#[allow(dead_code)]
mod common;

use std::process::{Command, Stdio};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

use pamrc_rig::{RemoteOptions, RemoteRig, RigError, RigWatcher, StepCommand, ZenohOptions};

const WARMUP_STEPS: u64 = 3;

fn arg<T: std::str::FromStr>(args: &[String], name: &str, default: T) -> T {
    args.iter()
        .position(|a| a == name)
        .and_then(|i| args.get(i + 1))
        .map_or(default, |s| s.parse().ok().expect(name))
}

/// utime + stime of a process, s (Linux /proc).
fn cpu_s(pid: &str) -> f64 {
    let stat = std::fs::read_to_string(format!("/proc/{pid}/stat")).unwrap_or_default();
    let fields: Vec<&str> = stat.rsplit(')').next().unwrap_or("").split_whitespace().collect();
    let ticks: f64 = fields
        .get(11..13)
        .map_or(0.0, |f| f.iter().filter_map(|v| v.parse::<f64>().ok()).sum());
    ticks / 100.0
}

#[derive(Default, Debug, Clone)]
struct GroupStats {
    steps: u64,
    late: u64,
    errors: u64,
    /// Rigs that vanished from the network (no longer driven).
    lost: u64,
    /// Distinct moments (s since start, rounded to 10 ms) at which this group saw late steps.
    late_moments: std::collections::BTreeMap<u64, u64>,
}

fn drive(mut rigs: Vec<RemoteRig>, stop: Arc<AtomicBool>, tau_s: f64, started: Instant) -> GroupStats {
    let mut stats = GroupStats::default();
    let mut seqs: Vec<u64> = rigs
        .iter_mut()
        .map(|r| r.submit(&StepCommand::pressure(0.3)).unwrap())
        .collect();
    let mut taken = vec![0u64; rigs.len()];
    let timeout = Duration::from_secs_f64(2.0 * tau_s + 1.0);
    let mut alive = vec![true; rigs.len()];
    while !stop.load(Ordering::Relaxed) && alive.contains(&true) {
        for (i, rig) in rigs.iter_mut().enumerate() {
            if !alive[i] {
                continue;
            }
            let s = match rig.wait_samples(seqs[i], timeout) {
                Ok(s) => s,
                Err(e @ RigError::Lost(_)) => {
                    // Gone for good: stop driving it (it would fail again at once).
                    stats.lost += 1;
                    alive[i] = false;
                    eprintln!("{e}");
                    continue;
                }
                Err(e) => {
                    stats.errors += 1;
                    eprintln!("{e}");
                    seqs[i] = rig.submit(&StepCommand::pressure(0.3)).unwrap_or(seqs[i]);
                    continue;
                }
            };
            taken[i] += 1;
            // Count from the warm-up to the stop: the last round overlaps the other threads'
            // tear-down (lease releases).
            if taken[i] > WARMUP_STEPS && !stop.load(Ordering::Relaxed) {
                stats.steps += 1;
                if s.flags.late {
                    stats.late += 1;
                    let at = (started.elapsed().as_secs_f64() * 100.0) as u64;
                    *stats.late_moments.entry(at).or_default() += 1;
                }
            }
            let length_mm = s.get(s.subsamples() - 1, 1);
            let u = (0.3 + 0.02 * (length_mm - 101.0)).clamp(0.0, 0.6);
            seqs[i] = rig.submit(&StepCommand::pressure(u)).unwrap();
        }
    }
    drop(rigs);
    stats
}

fn main() {
    if common::help("usage: cargo build --release && cargo run --release --example rig_realtime_load -- --rigs 100 --duration-s 600\n\nWhat it measures and how: the header of examples/rig_realtime_load.rs (and benches/README.md).") {
        return;
    }
    let args: Vec<String> = std::env::args().collect();
    let n: usize = arg(&args, "--rigs", 100);
    let duration_s: f64 = arg(&args, "--duration-s", 60.0);
    let threads: usize = arg(&args, "--threads", 2);
    let tau_s: f64 = arg(&args, "--tau-s", 0.1);
    let default_pamrc = std::env::current_exe()
        .unwrap()
        .parent()
        .unwrap()
        .parent()
        .unwrap()
        .join("pamrc");
    let pamrc: String = arg(&args, "--pamrc", default_pamrc.display().to_string());

    let params = std::env::temp_dir().join(format!("rig_realtime_load_{}.json", std::process::id()));
    std::fs::write(&params, format!("{{\"tau_s\": {tau_s}}}")).unwrap();
    let port = std::net::TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port();
    let ep = format!("tcp/127.0.0.1:{port}");
    let count = n.to_string();
    let params_arg = params.display().to_string();
    let child = Command::new(&pamrc)
        .args([
            "rig", "sim", "--id", "load", "--count", &count, "--mode", "realtime", "--listen", &ep,
        ])
        .args(["--params", &params_arg])
        .stdout(Stdio::piped())
        .spawn()
        .expect("start pamrc rig sim (build it first: cargo build --release)");
    let child_pid = child.id().to_string();
    let session = ZenohOptions::connect(&ep).open().unwrap();
    let ids: Vec<String> = (0..n).map(|i| format!("load-{i}")).collect();
    let watcher = RigWatcher::new(&session, "pamrc").unwrap();
    let missing = watcher.wait_for(&ids, Duration::from_secs(120));
    assert!(missing.is_empty(), "{} rigs never appeared", missing.len());
    let t_connect = Instant::now();
    let mut groups: Vec<Vec<RemoteRig>> = (0..threads).map(|_| Vec::new()).collect();
    for (i, id) in ids.iter().enumerate() {
        groups[i % threads].push(RemoteRig::connect(&session, id, &RemoteOptions::default()).unwrap());
    }
    eprintln!("{n} rigs leased in {:.1} s", t_connect.elapsed().as_secs_f64());

    let stop = Arc::new(AtomicBool::new(false));
    let cpu0 = (cpu_s("self"), cpu_s(&child_pid));
    let started = Instant::now();
    let handles: Vec<_> = groups
        .into_iter()
        .map(|g| {
            let stop = stop.clone();
            std::thread::spawn(move || drive(g, stop, tau_s, started))
        })
        .collect();
    let deadline = started + Duration::from_secs_f64(duration_s);
    while Instant::now() < deadline {
        let (tx, rx) = std::sync::mpsc::channel::<()>();
        let _ = rx.recv_timeout(
            deadline
                .saturating_duration_since(Instant::now())
                .min(Duration::from_secs(60)),
        );
        drop(tx);
        eprintln!("{:.0} s", started.elapsed().as_secs_f64());
    }
    stop.store(true, Ordering::Relaxed);
    let elapsed = started.elapsed().as_secs_f64();
    let cpu1 = (cpu_s("self"), cpu_s(&child_pid));
    let mut total = GroupStats::default();
    for (g, h) in handles.into_iter().enumerate() {
        let s = h.join().unwrap();
        total.steps += s.steps;
        total.late += s.late;
        total.errors += s.errors;
        total.lost += s.lost;
        if !s.late_moments.is_empty() {
            let shown: Vec<String> = s
                .late_moments
                .iter()
                .take(10)
                .map(|(t, k)| format!("{k} at {:.2} s", *t as f64 / 100.0))
                .collect();
            println!(
                "controller thread {g}: late steps in {} distinct 10 ms slots: {}",
                s.late_moments.len(),
                shown.join(", ")
            );
        }
    }
    let _ = Command::new("kill").args(["-TERM", &child_pid]).status();
    let out = child.wait_with_output().unwrap();
    let _ = std::fs::remove_file(&params);
    let summary = String::from_utf8_lossy(&out.stdout).trim().to_string();
    println!(
        "rigs {n}, tau {tau_s} s, {elapsed:.0} s, controller threads {threads}: {} closed-loop steps observed \
         ({:.0} steps/s), late {} after warm-up, errors {}, rigs lost {}",
        total.steps,
        total.steps as f64 / elapsed,
        total.late,
        total.errors,
        total.lost,
    );
    println!(
        "cpu: controller {:.0}% of one core, rig process {:.0}%",
        (cpu1.0 - cpu0.0) / elapsed * 100.0,
        (cpu1.1 - cpu0.1) / elapsed * 100.0
    );
    println!("rig process counters (whole run, incl. lease set-up): {summary}");
}
