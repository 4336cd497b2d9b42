//! Online learning on a realtime rig (issue 26, deliverable 3): does a readout that learns at
//! every step cost the closed loop its deadlines? Two `pamrc rig sim --mode realtime`
//! processes (τ = 0.1 s), one `pamrc serve`, two sessions side by side in the same minutes:
//! each trains the limit cycle of Fig. 6 (washout 300, collect 1,500, train), then closes the
//! loop for `--minutes` (default 10); one of them learns with FORCE at every closed-loop step
//! (RLS on D = 20, λ_f = 0.9995), the other does not. Prints what the server measured for
//! each (SessionInfo.control): control latency p50 / p99 / max, the steps the rigs flagged
//! late (and of those the server's), and the online updates made.
//!
//! ```sh
//! cargo build --release && cargo run --release --example online_realtime -- [--minutes 10]
//! ```
#![allow(clippy::unwrap_used, clippy::expect_used, missing_docs)]

use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use pamrc_client::{phase, proto, signal, Client, SessionOptions};

mod common;
use common::{arg, binary, free_endpoint, Guard};

const TAU_S: f64 = 0.1;

/// Trains session `s` and runs `steps` closed-loop steps, learning with FORCE if `online`.
async fn closed_loop(s: pamrc_client::Session, steps: u64, online: bool) -> (proto::ControlTiming, proto::PhaseResult) {
    let sine = signal::sine(0.2, 0.3, 1.2);
    s.run(
        vec![
            phase::washout(sine.clone(), 300),
            phase::offset(phase::collect(sine.clone(), 1500), 300),
            phase::train(),
        ],
        true,
    )
    .await
    .unwrap();
    let closed = phase::offset(phase::closed_with(sine, steps), 1800);
    let closed = if online {
        phase::online(closed, phase::force(0.9995, 100.0))
    } else {
        closed
    };
    let r = s.run(vec![closed], true).await.unwrap();
    let c = s.refresh().await.unwrap().control.expect("control timing measured");
    s.delete().await.unwrap();
    (c, r.results.into_iter().next().expect("the phase's result"))
}

#[tokio::main]
async fn main() {
    if common::help("usage: cargo build --release && cargo run --release --example online_realtime -- [--minutes 10]\n\nWhat it measures and how: the header of examples/online_realtime.rs (and benches/README.md).") {
        return;
    }
    let args: Vec<String> = std::env::args().collect();
    let minutes: f64 = arg(&args, "--minutes").map_or(10.0, |m| m.parse().expect("--minutes"));
    let ep = free_endpoint();
    let data = tempfile::tempdir().unwrap();
    let (_server, addr) = common::serve(data.path(), &["--zenoh-listen", ep.as_str()]);
    let params = tempfile::NamedTempFile::new().unwrap();
    std::fs::write(params.path(), format!(r#"{{"tau_s": {TAU_S}}}"#)).unwrap();
    let ids = ["rt-off", "rt-force"];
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
                .stdin(Stdio::null())
                .stdout(Stdio::null())
                .spawn()
                .unwrap();
            Guard(child)
        })
        .collect();
    let phase_s = minutes * 60.0 + 180.0;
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
                .any(|r| r.online && r.info.as_ref().is_some_and(|i| i.id == *id))
        });
        if up {
            break;
        }
        assert!(Instant::now() < deadline, "the rigs did not appear");
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
    let steps = (minutes * 60.0 / TAU_S).round() as u64;
    let load = std::fs::read_to_string("/proc/loadavg").unwrap_or_default();
    println!(
        "{minutes} min closed loop per session, tau = {TAU_S} s, both at once; load average before: {}",
        load.trim()
    );
    let off = client.create_session(SessionOptions::new(&["rt-off"])).await.unwrap();
    let on = client.create_session(SessionOptions::new(&["rt-force"])).await.unwrap();
    let (a, b) = tokio::join!(closed_loop(off, steps, false), closed_loop(on, steps, true));
    let load = std::fs::read_to_string("/proc/loadavg").unwrap_or_default();
    println!("load average after: {}", load.trim());
    println!("| online learning | closed-loop steps | updates | latency p50 ms | p99 ms | max ms | late steps (server's) | a-priori NMSE |");
    println!("|---|---|---|---|---|---|---|---|");
    for (name, (c, r)) in [("off", a), ("FORCE every step", b)] {
        println!(
            "| {name} | {} | {} | {:.3} | {:.3} | {:.3} | {} ({}) | {} |",
            r.steps,
            r.online_updates,
            c.latency_p50_s * 1e3,
            c.latency_p99_s * 1e3,
            c.latency_max_s * 1e3,
            c.late_steps,
            c.late_steps_server,
            r.nmse.map_or("n/a".into(), |v| format!("{v:.4}")),
        );
    }
}
