//! Realtime: the rig's own clock at τ, late commands, the watchdog seen on `status`.

use std::collections::BTreeSet;
use std::time::{Duration, Instant};

use pamrc_proto::{self as proto, v1};
use pamrc_rig::topics::RigTopics;
use pamrc_rig::{RemoteOptions, RemoteRig, Rig, StepCommand};
use zenoh::Wait;

use crate::util::{listening_controller, rig_sim, wait_alive};

/// Deadline of one awaited message (a hang guard).
const WAIT: Duration = Duration::from_secs(20);

/// τ = 50 ms (L = 5, 100 substeps per sub-sample) keeps the tests short.
fn fast_params() -> tempfile::NamedTempFile {
    let f = tempfile::NamedTempFile::new().unwrap();
    std::fs::write(f.path(), r#"{"tau_s": 0.05}"#).unwrap();
    f
}

#[test]
fn realtime_closed_loop_follows_the_rigs_clock_and_every_late_step_is_flagged_and_counted() {
    // The default τ = 0.1 s: the controller has τ/L = 20 ms to answer each step. How often a
    // loaded machine misses that window is a benchmark figure (benches/README.md,
    // `rig_realtime_load`); what the rig promises, and this checks, is that it keeps its own
    // clock and that every step it takes without a fresh command is flagged and counted.
    let (session, ep) = listening_controller();
    let _rig = rig_sim(&ep, &["--id", "rt-0", "--mode", "realtime"]);
    wait_alive(&session, &["rt-0"]);
    let t = RigTopics::new("pamrc", "rt-0").unwrap();
    // Everything the rig publishes, beside the controller: its samples and its status.
    let samples = session.declare_subscriber(t.samples()).wait().unwrap();
    let status = session.declare_subscriber(t.status()).wait().unwrap();
    // The subscription has reached the rig once a sample arrives (a realtime rig publishes
    // every step, leased or not): from the lease on, nothing it publishes is missed.
    samples
        .recv_timeout(WAIT)
        .unwrap()
        .unwrap_or_else(|| panic!("no sample of rt-0 within {WAIT:?}"));
    let mut remote = RemoteRig::connect(&session, "rt-0", &RemoteOptions::default()).unwrap();
    let tau = remote.info().tau_s;
    assert_eq!(tau, 0.1);
    // Closed loop: the next pressure is a function of the last samples. Once, the controller
    // stalls for 2.5 τ: the rig does not wait for it.
    let mut u = 0.3;
    let started = Instant::now();
    let (mut seen, mut flagged) = (Vec::new(), BTreeSet::new());
    let steps = 30;
    for n in 0..steps {
        if n == steps / 2 {
            #[allow(clippy::disallowed_methods, reason = "the controller's stall is the point")]
            std::thread::sleep(Duration::from_millis(250));
        }
        let s = remote.step(&StepCommand::pressure(u)).unwrap();
        seen.push(s.seq);
        if s.flags.late {
            flagged.insert(s.seq);
        }
        let length = s.get(s.subsamples() - 1, 1);
        u = (0.3 + 0.01 * (length - 100.0)).clamp(0.0, 0.6);
    }
    let elapsed = started.elapsed().as_secs_f64();
    let (first, last) = (seen[0], *seen.last().unwrap());
    // The rig sets the pace: its steps go forward on its clock, never faster than τ (a lower
    // bound only: a loaded machine makes the run longer, never shorter), and it did not wait
    // out the controller's stall (steps passed over without a command).
    assert!(seen.windows(2).all(|w| w[0] < w[1]), "{seen:?}");
    assert!(
        elapsed >= (last - first) as f64 * tau,
        "steps {first}..={last} at τ = {tau} s took only {elapsed} s"
    );
    let passed_over: BTreeSet<u64> = (first..=last).filter(|n| !seen.contains(n)).collect();
    assert!(
        !passed_over.is_empty(),
        "the rig waited for a stalled controller: {seen:?}"
    );
    // Release the lease, then collect every sample the rig published before it.
    let released_at = remote.lease_id();
    remote.release().unwrap();
    let released = loop {
        let sample = status
            .recv_timeout(WAIT)
            .unwrap()
            .unwrap_or_else(|| panic!("no LEASE_RELEASED of lease {released_at} within {WAIT:?}"));
        let st: v1::RigStatus = proto::decode("RigStatus", &sample.payload().to_bytes()).unwrap();
        if st.event == v1::RigEvent::LeaseReleased as i32 {
            break st;
        }
    };
    let mut published_late = BTreeSet::new();
    let mut newest = None;
    while newest.is_none_or(|n| n + 1 < released.next_seq) {
        let sample = samples
            .recv_timeout(WAIT)
            .unwrap()
            .unwrap_or_else(|| panic!("no sample before seq {} within {WAIT:?}", released.next_seq));
        let m: v1::StepSamples = proto::decode("StepSamples", &sample.payload().to_bytes()).unwrap();
        if m.seq < released.next_seq && m.late {
            published_late.insert(m.seq);
        }
        newest = Some(m.seq);
    }
    let late_counter = released.counters.unwrap().late_steps;
    println!(
        "realtime closed loop: steps {first}..={last} in {elapsed:.2} s; the controller saw {} flagged late, {} passed over; the rig flagged {} late while leased (counter {late_counter})",
        flagged.len(),
        passed_over.len(),
        published_late.len()
    );
    // What the controller saw late (flagged, or passed over while it stalled) the rig
    // published flagged late, and its counter is the number of steps it flagged.
    let controller_late: BTreeSet<u64> = flagged.union(&passed_over).copied().collect();
    assert!(
        controller_late.is_subset(&published_late),
        "late at the controller {controller_late:?}, flagged by the rig {published_late:?}"
    );
    assert_eq!(late_counter, published_late.len() as u64, "{published_late:?}");
}

#[test]
fn a_stalled_controller_trips_the_watchdog_to_the_safe_pressure() {
    let params = fast_params();
    let (session, ep) = listening_controller();
    let p = params.path().to_str().unwrap();
    let _rig = rig_sim(
        &ep,
        &[
            "--id",
            "wd-0",
            "--mode",
            "realtime",
            "--params",
            p,
            "--watchdog-steps",
            "3",
            "--safe-pressure-mpa",
            "0.05",
        ],
    );
    wait_alive(&session, &["wd-0"]);
    let t = RigTopics::new("pamrc", "wd-0").unwrap();
    let status = session.declare_subscriber(t.status()).wait().unwrap();
    let mut remote = RemoteRig::connect(&session, "wd-0", &RemoteOptions::default()).unwrap();
    assert_eq!(remote.descriptor().watchdog_steps, 3);
    assert_eq!(remote.descriptor().safe_pressure_mpa, 0.05);
    for _ in 0..10 {
        remote.step(&StepCommand::pressure(0.5)).unwrap();
    }
    // The rig may already have tripped once before it was leased (nobody commanded it).
    let trips_before = remote.last_status().and_then(|s| s.counters).unwrap().watchdog_trips;
    // Stall: no command for well over 3 steps.
    let stall_until = Instant::now() + Duration::from_millis(400);
    let mut tripped = None;
    while Instant::now() < stall_until || tripped.is_none() {
        let left = (stall_until + WAIT).saturating_duration_since(Instant::now());
        assert!(!left.is_zero(), "no watchdog trip on status");
        let Some(sample) = status.recv_timeout(left.min(Duration::from_millis(50))).unwrap() else {
            continue;
        };
        let st: v1::RigStatus = proto::decode("RigStatus", &sample.payload().to_bytes()).unwrap();
        if st.event == v1::RigEvent::WatchdogTripped as i32 {
            tripped = Some(st);
        }
    }
    let st = tripped.unwrap();
    assert!(st.watchdog_tripped);
    assert_eq!(st.pressure_mpa, 0.05);
    assert_eq!(st.counters.unwrap().watchdog_trips, trips_before + 1);
    assert!(st.detail.contains("safe pressure"), "{}", st.detail);
    // The samples taken while stalled show the safe pressure and the late flag.
    let s = remote.wait_samples(st.event_seq, WAIT).unwrap();
    assert_eq!(s.applied_pressure_mpa, 0.05);
    assert!(s.flags.late);
    // Resuming clears it (a step whose command a loaded machine sent late is flagged late
    // again; the next ones follow).
    let mut cleared = false;
    for _ in 0..100 {
        let s = remote.step(&StepCommand::pressure(0.4)).unwrap();
        if !s.flags.late && s.applied_pressure_mpa == 0.4 {
            cleared = true;
            break;
        }
    }
    assert!(cleared, "the rig did not follow commands again");
    let deadline = Instant::now() + WAIT;
    let mut seen = false;
    while let Some(sample) = status
        .recv_timeout(deadline.saturating_duration_since(Instant::now()))
        .unwrap()
    {
        let st: v1::RigStatus = proto::decode("RigStatus", &sample.payload().to_bytes()).unwrap();
        if st.event == v1::RigEvent::WatchdogCleared as i32 {
            seen = true;
            break;
        }
    }
    assert!(seen, "no WATCHDOG_CLEARED on status");
}
