//! TLS versus plain TCP on the rig network, over the lab's hosts (network namespaces, as in
//! `tests/lab`): a router, a server, a lockstep twin and a client, each its own host.
//! Three variants in one run, alternating round by round:
//!
//! - `tcp`: the plain router (`deploy/zenoh-lab-router.json5`), TCP links, no access control;
//! - `tls`: the lab profile with its access control switched off: mutual TLS only;
//! - `tls+acl`: the lab profile as shipped (mutual TLS and access control).
//!
//! Measured from the client host: the round trip of `Rigs.StepRig` through the server
//! (client → server gRPC, server → router → rig over zenoh and back), p50 and p99; and a
//! server-side session's steps per second (`RunProtocol`, one open-loop phase, progress
//! only). Needs root; prints SKIPPED otherwise.
//!
//! `cargo bench --bench lab_tls` (`PAMRC_BENCH_ROUNDS`, default 3).
#![allow(clippy::unwrap_used, clippy::expect_used, missing_docs, dead_code)]
#![allow(
    clippy::disallowed_methods,
    reason = "probes pace their traffic with short sleeps on plain threads"
)]

#[path = "../tests/lab/netem.rs"]
mod netem;
#[path = "../tests/lab/netns.rs"]
mod netns;
#[path = "../tests/lab/probe.rs"]
mod probe;
#[path = "../tests/lab/proc.rs"]
mod proc;
#[path = "../tests/lab/setup.rs"]
mod setup;

use std::time::Duration;

use serde_json::json;

use netns::{HostSpec, Lab};
use proc::{Proc, Stream};
use setup::{ConfigDir, SERVER};

/// StepRig round trips per variant and round, after the warm-up.
const RTT_STEPS: u64 = 2_000;
/// Round trips not counted (connections, leases, caches).
const WARMUP_STEPS: u64 = 200;
/// Steps of the session per variant and round.
const SESSION_STEPS: u64 = 5_000;

#[derive(Debug, Clone, Copy, PartialEq)]
enum Variant {
    Tcp,
    Tls,
    TlsAcl,
}

impl Variant {
    fn name(self) -> &'static str {
        match self {
            Variant::Tcp => "tcp",
            Variant::Tls => "tls",
            Variant::TlsAcl => "tls+acl",
        }
    }
}

fn start(lab: &Lab, config: &ConfigDir, host: &str, name: &str, args: &[&str], ready: &str, stream: Stream) -> Proc {
    let mut cmd = lab.command(host, setup::pamrc(), args);
    cmd.current_dir(config.path());
    let p = Proc::spawn(name, cmd);
    p.expect_line(setup::START, |s, l| s == stream && l.contains(ready));
    p
}

/// One variant on a fresh lab: the StepRig round trips (µs) and the session's steps/s.
fn run(variant: Variant) -> (Vec<f64>, f64) {
    let lab = Lab::new(["router", "server", "rig-a", "client"].map(HostSpec::from)).expect("lab");
    let config = ConfigDir::new();
    let data = tempfile::tempdir().unwrap();
    // Every variant's server listens on 0.0.0.0 and so requires API keys: the probes' key.
    setup::add_probe_key(&config, data.path());
    let data_dir = data.path().to_str().unwrap();
    let _procs: Vec<Proc> = match variant {
        Variant::Tcp => {
            let router_conf = setup::repo().join("deploy/zenoh-lab-router.json5");
            let tcp = "tcp/router.lab:7447";
            vec![
                start(
                    &lab,
                    &config,
                    "router",
                    "router",
                    &["router", "--zenoh-config", router_conf.to_str().unwrap()],
                    "running as zenoh router",
                    Stream::Err,
                ),
                start(
                    &lab,
                    &config,
                    "rig-a",
                    "rig",
                    &[
                        "rig",
                        "sim",
                        "--id",
                        "rig-a",
                        "--zenoh-mode",
                        "client",
                        "--connect",
                        tcp,
                    ],
                    "serving",
                    Stream::Err,
                ),
                start(
                    &lab,
                    &config,
                    "server",
                    "server",
                    &[
                        "serve",
                        "--grpc",
                        "0.0.0.0:50051",
                        "--data-dir",
                        data_dir,
                        "--zenoh-mode",
                        "client",
                        "--zenoh-connect",
                        tcp,
                    ],
                    "listening on",
                    Stream::Out,
                ),
            ]
        }
        Variant::Tls | Variant::TlsAcl => {
            let router = if variant == Variant::Tls {
                let profile = std::fs::read_to_string(config.path().join("zenoh-lab-secure-router.json5")).unwrap();
                let open = profile.replacen(
                    "access_control: {\n    enabled: true,",
                    "access_control: {\n    enabled: false,",
                    1,
                );
                assert_ne!(open, profile, "the profile's access_control block moved");
                std::fs::write(config.path().join("zenoh-lab-tls-only.json5"), open).unwrap();
                start(
                    &lab,
                    &config,
                    "router",
                    "router",
                    &["router", "--zenoh-config", "zenoh-lab-tls-only.json5"],
                    "running as zenoh router",
                    Stream::Err,
                )
            } else {
                setup::start_router(&lab, &config)
            };
            vec![
                router,
                setup::start_rig_sim(&lab, &config, "rig-a", "rig-a", &[]),
                setup::start_server(&lab, &config, data.path()),
            ]
        }
    };
    let s = setup::rig_state(&lab, &config, "rig-a", true, 60.0);
    assert_eq!(s["reached"], true, "{s}");
    let step = |n: u64| {
        setup::run_probe(
            &lab,
            &config,
            "client",
            json!({"kind": "step-rtt", "server": SERVER, "rig": "rig-a", "n": n}),
            Duration::from_secs(600),
        )
    };
    step(WARMUP_STEPS);
    let rtts: Vec<f64> = step(RTT_STEPS)["rtt_us"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_f64().unwrap())
        .collect();
    let session = setup::run_probe(
        &lab,
        &config,
        "client",
        json!({"kind": "session-run", "server": SERVER, "rigs": ["rig-a"], "steps": SESSION_STEPS, "stream": false}),
        Duration::from_secs(600),
    );
    assert_eq!(session["steps"], SESSION_STEPS, "{session}");
    let steps_per_s = SESSION_STEPS as f64 / session["elapsed_s"].as_f64().unwrap();
    (rtts, steps_per_s)
}

fn percentile(sorted: &[f64], p: f64) -> f64 {
    let i = ((sorted.len() as f64 - 1.0) * p).round() as usize;
    sorted[i.min(sorted.len() - 1)]
}

fn main() {
    if probe::is_probe() {
        probe::run_task();
        return;
    }
    if let Some(why) = netns::unavailable() {
        eprintln!("SKIPPED: {why}");
        return;
    }
    let rounds: usize = std::env::var("PAMRC_BENCH_ROUNDS")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(3);
    let variants = [Variant::Tcp, Variant::Tls, Variant::TlsAcl];
    let mut rtts: Vec<Vec<f64>> = vec![Vec::new(); variants.len()];
    let mut rates: Vec<Vec<f64>> = vec![Vec::new(); variants.len()];
    for round in 0..rounds {
        for (i, v) in variants.iter().enumerate() {
            let (r, rate) = run(*v);
            let mut sorted = r.clone();
            sorted.sort_by(f64::total_cmp);
            eprintln!(
                "round {round} {:>7}: StepRig p50 {:.0} µs p99 {:.0} µs; session {:.0} steps/s",
                v.name(),
                percentile(&sorted, 0.5),
                percentile(&sorted, 0.99),
                rate
            );
            rtts[i].extend(r);
            rates[i].push(rate);
        }
    }
    println!("| variant | StepRig p50 (µs) | StepRig p99 (µs) | session steps/s (median of {rounds}) | p50 vs tcp | steps/s vs tcp |");
    println!("|---|---|---|---|---|---|");
    let mut base = (0.0, 0.0);
    for (i, v) in variants.iter().enumerate() {
        let mut sorted = rtts[i].clone();
        sorted.sort_by(f64::total_cmp);
        let mut r = rates[i].clone();
        r.sort_by(f64::total_cmp);
        let (p50, p99, rate) = (percentile(&sorted, 0.5), percentile(&sorted, 0.99), percentile(&r, 0.5));
        if i == 0 {
            base = (p50, rate);
        }
        println!(
            "| {} | {p50:.0} | {p99:.0} | {rate:.0} | {:.2}x | {:.2}x |",
            v.name(),
            p50 / base.0,
            rate / base.1
        );
    }
}
