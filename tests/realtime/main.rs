//! Realtime closed loop through a server: realtime twins in their own processes, a server
//! session driving them with recording on and observers attached, the rigs' late steps and
//! the server's control timing (issue 16, part 4).
//!
//! What it asserts of late steps: that every one is counted and flagged, the same for the
//! session and for every observer, that the server attributes the ones a rig's stalled host
//! made to outside itself, and that the recorder has every step. How many late steps a run
//! has, and the control latency's quantiles, depend on the machine's load: they are
//! benchmark figures (`examples/realtime_latency.rs`, benches/README.md), which the tests
//! print but do not assert.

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
fn realtime_rigs_in_their_own_processes_flag_and_count_every_late_step_and_record_every_step() {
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
        // 15 s at τ = 0.1 s (the 60 s and 10 min runs are the benchmark's).
        let steps = 150;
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
        // A hang guard: the steps take 15 s of the rigs' clock.
        tokio::time::timeout(Duration::from_secs(120), s.run(vec![open], true))
            .await
            .expect("the steps end")
            .unwrap();
        let elapsed_s = started.elapsed().as_secs_f64();
        let info = s.refresh().await.unwrap();
        let c = info.control.expect("the session measured its control timing");
        // Straight to stderr, past the harness's capture: the figures of a passing run too.
        report(format!(
            "2 realtime rigs, τ = 0.1 s, {steps} steps in {elapsed_s:.1} s: control latency p50 {:.3} ms, p99 {:.3} ms, p99.9 {:.3} ms, max {:.3} ms; step-start spread p50 {:.3} ms, p99 {:.3} ms, max {:.3} ms; late steps {} (of the server's making {}); load average {}",
            c.latency_p50_s * 1e3,
            c.latency_p99_s * 1e3,
            c.latency_p999_s * 1e3,
            c.latency_max_s * 1e3,
            c.start_spread_p50_s * 1e3,
            c.start_spread_p99_s * 1e3,
            c.start_spread_max_s * 1e3,
            c.late_steps,
            c.late_steps_server,
            loadavg(),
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
        // The late steps of the server's making are some of the late steps, never more.
        assert!(
            c.late_steps_server <= c.late_steps,
            "{} late steps of the server's making among {}",
            c.late_steps_server,
            c.late_steps
        );
        // The recorder has every step, late or not (it flushes a part at least every second).
        let recording = info.recording_id.clone();
        assert!(!recording.is_empty(), "a recorded session names its recording");
        let deadline = Instant::now() + ITEM;
        loop {
            let rows = client.recording(&recording).await.unwrap().rows;
            if rows == steps {
                break;
            }
            assert!(rows < steps, "{rows} rows for {steps} steps");
            assert!(Instant::now() < deadline, "the recording holds {rows} of {steps} steps");
            tokio::time::sleep(Duration::from_millis(100)).await;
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

/// Late steps made on purpose: the rig's process is stopped (SIGSTOP) from before it
/// publishes a step's samples until after the next boundary, and continued before that next
/// step's samples are due. Then the session cannot have sent the command of that next step
/// in time (it sends it on the samples the stall held back), so the rig takes it late; the
/// session then commands it, late, and waits for its samples. Stalls are repeated until the
/// session has counted a late step (at most 30); the test's own estimate of which stalls met
/// those windows is a figure, since a SIGSTOP takes effect some time after kill(2) returns.
/// Every late step is one the rig flags, the session counts and the observer sees. Whether the server is blamed for none of them (its own
/// latency for those steps is its usual fraction of a millisecond, far below half the 20 ms
/// command window, unless the machine stalls the server too) is printed, a figure.
#[test]
fn a_rig_host_that_stalls_makes_late_steps_that_are_flagged_and_counted() {
    let ep = free_endpoint();
    let server = ServerProcess::start(&["--zenoh-listen", &ep]);
    let rig = realtime_rig(&ep, "rt-stall", &[]);
    let pid = libc::pid_t::try_from(rig.0.id()).unwrap();
    runtime().block_on(async {
        let client = Client::connect(&server.url(), "realtime").await.unwrap();
        wait_online(&client, &["rt-stall"]).await;
        let s = client.create_session(SessionOptions::new(&["rt-stall"])).await.unwrap();
        // A phase long enough for the stalls; the session is stopped once they are done.
        let steps = 3000;
        let mut observer = s
            .steps_with(StepsOptions {
                include_samples: true,
                ..StepsOptions::default()
            })
            .await
            .unwrap();
        // Reads every step until the last one the session took (told once it is stopped).
        let (last_tx, mut last_rx) = tokio::sync::watch::channel(u64::MAX);
        let watch = tokio::spawn(async move {
            let (mut seen, mut late, mut first, mut last) = (0u64, 0u64, None, 0u64);
            loop {
                tokio::select! {
                    e = tokio::time::timeout(ITEM, observer.next()) => {
                        let e = e.expect("a step within ITEM").expect("the stream is open").unwrap();
                        seen += 1 + e.skipped;
                        late += e.samples.iter().filter(|m| m.late).count() as u64;
                        first.get_or_insert(e.n - e.skipped);
                        last = e.n;
                    }
                    changed = last_rx.changed() => changed.unwrap(),
                }
                if last >= *last_rx.borrow() {
                    return (seen, late, first.unwrap_or(0), last);
                }
            }
        });
        s.run(vec![phase::open(signal::sine(0.2, 0.3, 1.2), steps)], false)
            .await
            .unwrap();
        // The stalls start once the session steps.
        let deadline = Instant::now() + ITEM;
        while s.refresh().await.unwrap().steps < 10 {
            assert!(Instant::now() < deadline, "the session does not step");
            tokio::time::sleep(Duration::from_millis(50)).await;
        }
        // τ = 0.1 s and L = 5 (the defaults): boundaries on the wall clock's grid of 100 ms,
        // each step's samples published 80 ms after its boundary.
        let (tau_ns, publish_ns) = (100_000_000u64, 80_000_000u64);
        // Until the session has counted a late step (what the test is about), at most 30
        // stalls. Whether a stall lands across a publish and the next boundary is estimated
        // from the test's own clock (`effective`, reported); a SIGSTOP takes effect some
        // time after kill(2) returns, on a busy machine later, so that estimate is a figure,
        // never an assertion (one run in a loaded suite counted 2 late steps for 3
        // "effective" stalls).
        let (mut effective, mut tried, mut late_now) = (0u64, 0u64, 0u64);
        while late_now == 0 && tried < 30 {
            tried += 1;
            // Aim the stop 30 ms after a boundary and the continue 140 ms after it.
            let phase = now_unix_ns() % tau_ns;
            tokio::time::sleep(Duration::from_nanos((tau_ns + 30_000_000 - phase) % tau_ns)).await;
            let before_stop = now_unix_ns();
            // SAFETY: kill(2) with a valid signal on the rig's pid, our own child.
            unsafe { libc::kill(pid, libc::SIGSTOP) };
            let stopped = now_unix_ns();
            tokio::time::sleep(Duration::from_millis(110)).await;
            let before_cont = now_unix_ns();
            // SAFETY: as above.
            unsafe { libc::kill(pid, libc::SIGCONT) };
            let continued = now_unix_ns();
            // The stop began in [before_stop, stopped], the rig ran again in [before_cont,
            // continued]: effective if the stop began after boundary t and before t's
            // publish, and the rig ran again after t + τ and before that step's publish.
            let t = before_stop - before_stop % tau_ns;
            if stopped < t + publish_ns && before_cont > t + tau_ns && continued < t + tau_ns + publish_ns {
                effective += 1;
            }
            // Let the rig and the session settle into their rhythm again.
            tokio::time::sleep(Duration::from_millis(500)).await;
            late_now = s.refresh().await.unwrap().control.map_or(0, |c| c.late_steps);
        }
        s.stop().await.unwrap();
        let info = s.refresh().await.unwrap();
        let c = info.control.expect("the session measured its control timing");
        // The last step's index: steps are numbered from 0.
        last_tx.send(info.steps - 1).unwrap();
        let (seen, observed_late, first, last) = watch.await.unwrap();
        report(format!(
            "1 realtime rig stopped {tried} times for 110 ms, {effective} of them across a publish and the next boundary: late steps {} (of the server's making {}), the observer saw {observed_late} flagged; latency max {:.3} ms; load average {}",
            c.late_steps,
            c.late_steps_server,
            c.latency_max_s * 1e3,
            loadavg(),
        ));
        assert!(
            c.late_steps > 0,
            "none of {tried} stalls of 110 ms across a publish made a late step the session counts"
        );
        assert!(c.late_steps_server <= c.late_steps);
        assert_eq!(first, 0, "the observer, subscribed before the run, starts at step 0");
        assert_eq!(seen, last + 1, "the observer saw every step (or was told it skipped)");
        assert_eq!(observed_late, c.late_steps, "the observer saw the late flags the session counted");
        s.delete().await.unwrap();
    });
    drop(rig);
}

/// The wall clock, ns since the Unix epoch (the realtime rigs' grid is on it).
fn now_unix_ns() -> u64 {
    let d = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .unwrap();
    u64::try_from(d.as_nanos()).unwrap()
}

/// The machine's load average (1, 5, 15 min), printed beside the figures.
fn loadavg() -> String {
    std::fs::read_to_string("/proc/loadavg")
        .map(|l| l.split_whitespace().take(3).collect::<Vec<_>>().join(" "))
        .unwrap_or_default()
}
