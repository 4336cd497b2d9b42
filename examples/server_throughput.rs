//! Lockstep throughput through the server, against the rig-level round trip of the rig
//! protocol (`examples/rig_roundtrip.rs`). Starts a `pamrc rig sim` process and a
//! `pamrc serve` process connected to it over zenoh on loopback, then measures from a client:
//!
//! - `StepRig`: client → server (gRPC) → zenoh → twin → back, one step per call;
//! - a server-side session: open-loop collect, then closed loop (the client only watches);
//!
//! and the same against a server with embedded rigs (`--sim 1`, zenoh inside one process).
//!
//! ```sh
//! cargo build --release && cargo run --release --example server_throughput -- [--steps 3000]
//! ```
#![allow(clippy::unwrap_used, clippy::expect_used, missing_docs)]

use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use pamrc_client::{phase, signal, Client, SessionOptions};

mod common;
use common::{binary, Guard};

fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port()
}

/// `pamrc serve ARGS` on a fresh data directory; its URL.
fn serve(args: &[&str]) -> (Guard, String) {
    let data = tempfile::tempdir().unwrap().keep();
    let (guard, addr) = common::serve(&data, args);
    (guard, format!("http://{addr}"))
}

fn pct(v: &mut [f64], q: f64) -> f64 {
    v.sort_by(f64::total_cmp);
    v[((v.len() - 1) as f64 * q).round() as usize]
}

async fn measure(label: &str, url: &str, rig: &str, steps: u64) {
    let client = Client::connect(url, "bench").await.unwrap();
    let deadline = Instant::now() + Duration::from_secs(20);
    while !client
        .rigs()
        .await
        .unwrap()
        .iter()
        .any(|r| r.online && r.info.as_ref().is_some_and(|i| i.id == rig))
    {
        assert!(Instant::now() < deadline, "rig {rig} did not appear");
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
    // 1. StepRig, one call per step.
    client.acquire(rig, 60_000).await.unwrap();
    for _ in 0..200 {
        client.step_rig(rig, 0.3, None).await.unwrap();
    }
    let mut lat = Vec::with_capacity(steps as usize);
    let t = Instant::now();
    for i in 0..steps {
        let s = Instant::now();
        client
            .step_rig(
                rig,
                0.3 + 0.1 * ((i % 12) as f64 / 12.0 * std::f64::consts::TAU).sin(),
                None,
            )
            .await
            .unwrap();
        lat.push(s.elapsed().as_secs_f64() * 1e6);
    }
    let rate = steps as f64 / t.elapsed().as_secs_f64();
    println!(
        "| {label} | StepRig (client in the loop) | {:.0} | {:.0} | {rate:.0} |",
        pct(&mut lat, 0.5),
        pct(&mut lat, 0.99)
    );
    client.release(rig).await.unwrap();

    // 2. A server-side session: open loop, then closed loop.
    let s = client
        .create_session(SessionOptions::new(&[rig]).reset(1, 0.1, 100.0))
        .await
        .unwrap();
    let sine = signal::sine(0.2, 0.3, 1.2);
    let t = Instant::now();
    s.run(vec![phase::collect(sine, steps)], true).await.unwrap();
    let open = steps as f64 / t.elapsed().as_secs_f64();
    println!("| {label} | session, open loop (collect) | | | {open:.0} |");
    s.train().await.unwrap();
    let t = Instant::now();
    s.run(vec![phase::closed(steps)], true).await.unwrap();
    let closed = steps as f64 / t.elapsed().as_secs_f64();
    println!("| {label} | session, closed loop | | | {closed:.0} |");
    s.delete().await.unwrap();
}

#[tokio::main]
async fn main() {
    if common::help("usage: cargo build --release && cargo run --release --example server_throughput -- [--steps 3000]\n\nWhat it measures and how: the header of examples/server_throughput.rs (and benches/README.md).") {
        return;
    }
    let steps: u64 = std::env::args()
        .skip_while(|a| a != "--steps")
        .nth(1)
        .map_or(3000, |s| s.parse().unwrap());
    println!("{steps} steps per row\n\n| setup | path | p50 µs | p99 µs | steps/s |\n|---|---|---|---|---|");
    // Rig in its own process, server connected over zenoh TCP on loopback.
    let port = free_port();
    let ep = format!("tcp/127.0.0.1:{port}");
    let _rig = Guard(
        Command::new(binary())
            .args(["rig", "sim", "--id", "bench-rig", "--listen", &ep])
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()
            .unwrap(),
    );
    let (_server, url) = serve(&["--zenoh-connect", &ep]);
    measure("rig process + server process", &url, "bench-rig", steps).await;
    drop(_server);
    // Embedded rig: zenoh inside the server process.
    let (_embedded, url) = serve(&["--sim", "1"]);
    measure("server with an embedded rig", &url, "sim-0", steps).await;
}
