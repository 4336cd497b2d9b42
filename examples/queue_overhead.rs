//! What the experiment queue costs (issue 13's benchmark), against real `pamrc serve
//! --sim 1` processes:
//!
//! 1. **Queue overhead**: the time from one item's last step to the next item's first step
//!    (the runner deletes the session, finishing its recording, the scheduler commits the
//!    transitions and creates and resets the next session). Measured on the rig's sample
//!    stream (`Rigs.StreamSamples`, arrival time of every step's samples at this client):
//!    the gap at each item boundary minus the median step-to-step time inside the items.
//!    Target ≤ 50 ms.
//! 2. **Submit and List latency with 10,000 finished items** in the state store (written
//!    through the store's own functions before the server starts, each with the phase
//!    results of a real item): `List` of the last 100 (target ≤ 10 ms) and `Submit` of a
//!    small protocol to a paused rig, p50 / p99 over many calls.
//!
//! ```sh
//! cargo build --release && cargo run --release --example queue_overhead -- [--items 20] [--steps 300] [--finished 10000]
//! ```
#![allow(clippy::unwrap_used, clippy::expect_used, missing_docs)]

use std::path::Path;
use std::time::{Duration, Instant};

use pamrc_client::{phase, proto, signal, Client, ClientConfig, SessionOptions};
use pamrc_server::{ItemChange, ItemState, NewItem, StateStore as Store};
use prost::Message;
use tokio_stream::StreamExt;

mod common;
use common::Guard;

/// `pamrc serve --sim 1` on `data` with `extra`; its URL.
fn serve(data: &Path, extra: &[&str]) -> (Guard, String) {
    let (guard, addr) = common::serve(data, &[&["--sim", "1"], extra].concat());
    (guard, format!("http://{addr}"))
}

fn arg(name: &str, default: usize) -> usize {
    let args: Vec<String> = std::env::args().collect();
    args.iter()
        .position(|a| a == name)
        .and_then(|i| args.get(i + 1))
        .map_or(default, |v| v.parse().expect("a number"))
}

/// A protocol of `steps` open-loop steps (washout of a sine), reset to `seed`.
fn protocol(seed: u64, steps: u64) -> proto::Protocol {
    proto::Protocol {
        session: Some(SessionOptions::new(&[]).reset(seed, 0.1, 100.0).request),
        phases: vec![phase::washout(signal::sine(0.2, 0.3, 1.2), steps)],
        label: format!("bench {seed}"),
        description: String::new(),
    }
}

/// Quantile `p` of a sorted series (NaN for an empty one: nothing was measured).
fn percentile(sorted: &[f64], p: f64) -> f64 {
    if sorted.is_empty() {
        return f64::NAN;
    }
    let i = ((sorted.len() as f64 - 1.0) * p).round() as usize;
    sorted[i.min(sorted.len() - 1)]
}

fn ms(d: Duration) -> f64 {
    d.as_secs_f64() * 1e3
}

async fn overhead(items: usize, steps: u64) {
    let dir = tempfile::tempdir().unwrap();
    let (_server, url) = serve(dir.path(), &[]);
    let client = Client::connect_with(ClientConfig::new(&url).without_env())
        .await
        .unwrap();
    let mut samples = client.stream_samples(&["sim-0"]).await.unwrap();
    let q = client.queue();
    q.pause("sim-0", "bench: queue everything first").await.unwrap();
    let mut ids = Vec::new();
    for k in 0..items {
        ids.push(
            q.submit(protocol(k as u64, steps), &["sim-0"], "")
                .await
                .unwrap()
                .id()
                .to_string(),
        );
    }
    q.resume("sim-0").await.unwrap();
    let total = items * steps as usize;
    let mut arrivals: Vec<Instant> = Vec::with_capacity(total);
    let mut skipped = 0u64;
    // Every step has its arrival time (a skipped sample's is the next one's).
    while arrivals.len() < total {
        let s = tokio::time::timeout(Duration::from_secs(60), samples.next())
            .await
            .expect("a sample within 60 s")
            .unwrap()
            .unwrap();
        skipped += s.skipped;
        let now = Instant::now();
        for _ in 0..s.skipped {
            // Skipped samples (a slow reader) keep the count right; their times are unknown.
            arrivals.push(now);
        }
        arrivals.push(now);
    }
    // The last item's samples are in before its session is deleted: wait for each to end.
    for id in &ids {
        let i = q.item(id).await.unwrap().wait(Duration::from_secs(60)).await.unwrap();
        assert_eq!(i.state, proto::QueueItemState::Done as i32, "{i:?}");
    }
    let s = steps as usize;
    let mut inside: Vec<f64> = Vec::new();
    let mut gaps: Vec<f64> = Vec::new();
    for k in 0..items {
        for j in 1..s {
            inside.push(ms(arrivals[k * s + j] - arrivals[k * s + j - 1]));
        }
        if k > 0 {
            gaps.push(ms(arrivals[k * s] - arrivals[k * s - 1]));
        }
    }
    inside.sort_by(f64::total_cmp);
    let step = percentile(&inside, 0.5);
    let mut over: Vec<f64> = gaps.iter().map(|g| g - step).collect();
    over.sort_by(f64::total_cmp);
    println!("queue overhead, {items} items of {steps} steps on sim-0 (skipped samples: {skipped}):");
    println!("  step-to-step inside an item: p50 {step:.3} ms");
    println!(
        "  end of an item -> first step of the next, minus one step: p50 {:.1} ms, p90 {:.1} ms, max {:.1} ms (target <= 50 ms)",
        percentile(&over, 0.5),
        percentile(&over, 0.9),
        percentile(&over, 1.0)
    );
}

async fn latency(finished: usize, calls: usize) {
    let dir = tempfile::tempdir().unwrap();
    // Results of a real item, so the rows are the size a real item's are.
    let results = {
        let (_server, url) = serve(dir.path(), &[]);
        let client = Client::connect_with(ClientConfig::new(&url).without_env())
            .await
            .unwrap();
        let item = client.queue().submit(protocol(1, 200), &["sim-0"], "").await.unwrap();
        let done = item.wait(Duration::from_secs(60)).await.unwrap();
        pamrc_server::encode_results(&done.results)
    };
    let t0 = Instant::now();
    {
        let mut store = Store::open(dir.path()).unwrap();
        let bytes = protocol(7, 200).encode_to_vec();
        for k in 0..finished {
            let (row, _) = store
                .queue_insert(
                    &NewItem {
                        owner: format!("lab-{}", k % 4),
                        rigs: vec!["sim-0".into()],
                        label: format!("night run {k}"),
                        protocol: bytes.clone(),
                        total_steps: 200,
                    },
                    1,
                )
                .unwrap();
            store
                .queue_transition(
                    row.id,
                    &[ItemState::Queued],
                    ItemState::Running,
                    &ItemChange::default(),
                    "",
                    2,
                )
                .unwrap();
            let change = ItemChange {
                finished_unix_ms: Some(3),
                results: Some(results.clone()),
                ..ItemChange::default()
            };
            store
                .queue_transition(row.id, &[ItemState::Running], ItemState::Done, &change, "", 3)
                .unwrap();
        }
    }
    println!("wrote {finished} finished items in {:.1} s", t0.elapsed().as_secs_f64());
    let (_server, url) = serve(dir.path(), &["--queue-max-queued", "100000"]);
    let client = Client::connect_with(ClientConfig::new(&url).without_env())
        .await
        .unwrap();
    let q = client.queue();
    q.pause("sim-0", "bench").await.unwrap();
    let mut list = Vec::new();
    let mut submit = Vec::new();
    // Interleaved, so drift of the machine hits both alike.
    for k in 0..calls {
        let t = Instant::now();
        let last_100 = proto::ListQueueRequest {
            states: vec![proto::QueueItemState::Done as i32],
            limit: 100,
            ..Default::default()
        };
        let r = q.list(last_100).await.unwrap();
        list.push(ms(t.elapsed()));
        assert!(r.items.len() >= 100.min(finished));
        let t = Instant::now();
        q.submit(protocol(k as u64, 200), &["sim-0"], "").await.unwrap();
        submit.push(ms(t.elapsed()));
    }
    list.sort_by(f64::total_cmp);
    submit.sort_by(f64::total_cmp);
    println!("with {finished} finished items in the store, {calls} calls each, through gRPC on loopback:");
    println!(
        "  List (the last 100 done): p50 {:.2} ms, p99 {:.2} ms (target <= 10 ms)",
        percentile(&list, 0.5),
        percentile(&list, 0.99)
    );
    println!(
        "  Submit (200-step protocol, validated, committed): p50 {:.2} ms, p99 {:.2} ms",
        percentile(&submit, 0.5),
        percentile(&submit, 0.99)
    );
}

fn main() {
    if common::help("usage: cargo build --release && cargo run --release --example queue_overhead -- [--items 20] [--steps 300] [--finished 10000]\n\nWhat it measures and how: the header of examples/queue_overhead.rs (and benches/README.md).") {
        return;
    }
    let rt = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()
        .unwrap();
    rt.block_on(async {
        overhead(arg("--items", 20), arg("--steps", 300) as u64).await;
        latency(arg("--finished", 10_000), arg("--calls", 200)).await;
    });
}
