//! Realtime: the rig's own clock at τ, late commands, the watchdog seen on `status`.

use std::time::{Duration, Instant};

use pamrc_proto::{self as proto, v1};
use pamrc_rig::topics::RigTopics;
use pamrc_rig::{RemoteOptions, RemoteRig, Rig, StepCommand};
use zenoh::Wait;

use crate::util::{listening_controller, rig_sim, wait_alive};

/// τ = 50 ms (L = 5, 100 substeps per sub-sample) keeps the tests short.
fn fast_params() -> tempfile::NamedTempFile {
    let f = tempfile::NamedTempFile::new().unwrap();
    std::fs::write(f.path(), r#"{"tau_s": 0.05}"#).unwrap();
    f
}

#[test]
fn realtime_closed_loop_keeps_the_clock_without_late_commands() {
    // The default τ = 0.1 s: the controller has τ/L = 20 ms to answer each step.
    let (session, ep) = listening_controller();
    let _rig = rig_sim(&ep, &["--id", "rt-0", "--mode", "realtime"]);
    wait_alive(&session, &["rt-0"]);
    let mut remote = RemoteRig::connect(&session, "rt-0", &RemoteOptions::default()).unwrap();
    assert_eq!(remote.info().tau_s, 0.1);
    // Closed loop: the next pressure is a function of the last samples.
    let mut u = 0.3;
    let started = Instant::now();
    let mut first_seq = None;
    let mut late = 0;
    let steps = 30;
    for n in 0..steps {
        let s = remote.step(&StepCommand::pressure(u)).unwrap();
        first_seq.get_or_insert(s.seq);
        // The first command races the rig's clock; every later one has τ/L to spare.
        if n > 0 && s.flags.late {
            late += 1;
        }
        let length = s.get(s.subsamples() - 1, 1);
        u = (0.3 + 0.01 * (length - 100.0)).clamp(0.0, 0.6);
    }
    let elapsed = started.elapsed().as_secs_f64();
    // On a shared 2-core machine a scheduling stall longer than the 20 ms window happens now
    // and then (see benches/README.md; other tests start processes in parallel): allow a
    // few such steps, not a loop that cannot keep up (which would be late every step).
    assert!(late <= steps / 4, "{late} late steps of {steps} in closed loop");
    // The rig, not the controller, sets the pace: 30 steps take about 30 τ.
    assert!((2.5..5.0).contains(&elapsed), "30 steps at τ = 0.1 s took {elapsed} s");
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
        let left = (stall_until + Duration::from_secs(2)).saturating_duration_since(Instant::now());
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
    let s = remote.wait_samples(st.event_seq, Duration::from_secs(1)).unwrap();
    assert_eq!(s.applied_pressure_mpa, 0.05);
    assert!(s.flags.late);
    // Resuming clears it.
    let mut cleared = false;
    for _ in 0..5 {
        let s = remote.step(&StepCommand::pressure(0.4)).unwrap();
        if !s.flags.late && s.applied_pressure_mpa == 0.4 {
            cleared = true;
            break;
        }
    }
    assert!(cleared, "the rig did not follow commands again");
    let deadline = Instant::now() + Duration::from_secs(2);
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
