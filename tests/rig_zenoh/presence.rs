//! Presence: rigs appear and vanish through liveliness; a controller whose rig dies gets
//! `RigError::Lost`, not a timeout (the design's 2 s bound on noticing it is a benchmark
//! figure: the tests print what they saw, `rig_roundtrip` in benches/README.md measures it).

use std::time::{Duration, Instant};

use pamrc_rig::{RemoteOptions, RemoteRig, Rig, RigError, RigPresence, RigWatcher, StepCommand};

use crate::util::{listening_controller, rig_sim, wait_alive};

/// A hang guard on noticing a vanished rig (the design's bound is 2 s; a loaded machine
/// may take longer, which is a figure, not a failure).
const LOSS_GUARD: Duration = Duration::from_secs(30);

/// Remote options whose steps wait longer than any loss takes to notice: a step that ends
/// does so because the rig answered or was lost, never on its own deadline.
fn patient() -> RemoteOptions {
    RemoteOptions {
        step_timeout: Some(LOSS_GUARD),
        ..RemoteOptions::default()
    }
}

#[test]
fn killing_the_rig_mid_run_is_reported_as_lost() {
    let (session, ep) = listening_controller();
    let mut rig = rig_sim(&ep, &["--id", "doomed-0"]);
    wait_alive(&session, &["doomed-0"]);
    let watcher = RigWatcher::new(&session, "pamrc").unwrap();
    let mut remote = RemoteRig::connect(&session, "doomed-0", &patient()).unwrap();
    for _ in 0..50 {
        remote.step(&StepCommand::pressure(0.3)).unwrap();
    }
    rig.kill();
    let killed = Instant::now();
    let err = loop {
        match remote.step(&StepCommand::pressure(0.3)) {
            // A step already in flight may still have been answered.
            Ok(_) => assert!(killed.elapsed() < LOSS_GUARD, "steps answered after the kill"),
            Err(e) => break e,
        }
    };
    let noticed = killed.elapsed();
    assert_eq!(err, RigError::Lost("doomed-0".into()));
    assert_eq!(err.to_string(), "rig doomed-0 lost");
    // Every later call fails the same way, from what the handle knows: it sends nothing and
    // waits for nothing (a step that waited would end only at the 30 s step deadline).
    let again = Instant::now();
    assert!(matches!(
        remote.step(&StepCommand::pressure(0.3)),
        Err(RigError::Lost(_))
    ));
    assert!(again.elapsed() < LOSS_GUARD / 2, "{:?}", again.elapsed());
    // Watchers saw it go.
    let deadline = Instant::now() + LOSS_GUARD;
    let mut vanished = false;
    while let Some(ev) = watcher.recv_timeout(deadline.saturating_duration_since(Instant::now())) {
        if ev == RigPresence::Vanished("doomed-0".into()) {
            vanished = true;
            break;
        }
    }
    assert!(vanished, "the watcher did not report the rig vanishing");
    eprintln!("rig loss noticed {noticed:?} after SIGKILL");
}

#[test]
fn a_step_waiting_on_a_rig_that_dies_returns_lost() {
    // Realtime: the controller is blocked waiting for samples when the rig dies.
    let (session, ep) = listening_controller();
    let mut rig = rig_sim(&ep, &["--id", "doomed-1", "--mode", "realtime"]);
    wait_alive(&session, &["doomed-1"]);
    let mut remote = RemoteRig::connect(&session, "doomed-1", &patient()).unwrap();
    remote.step(&StepCommand::pressure(0.3)).unwrap();
    let seq = remote.submit(&StepCommand::pressure(0.3)).unwrap();
    rig.kill();
    let killed = Instant::now();
    // The wait ends because the rig is lost, not at its deadline (which would be a timeout).
    let err = remote.wait_samples(seq, LOSS_GUARD).unwrap_err();
    assert_eq!(err, RigError::Lost("doomed-1".into()));
    eprintln!("a waiting step returned Lost {:?} after SIGKILL", killed.elapsed());
}

#[test]
fn discovery_lists_rigs_and_watches_them_come_and_go() {
    let (session, ep) = listening_controller();
    let watcher = RigWatcher::new(&session, "pamrc").unwrap();
    let mut rigs = rig_sim(&ep, &["--id", "seen", "--count", "2"]);
    let ids = vec!["seen-0".to_string(), "seen-1".to_string()];
    assert!(watcher.wait_for(&ids, crate::util::APPEAR_TIMEOUT).is_empty());
    let listed = pamrc_rig::list_rigs(&session, "pamrc", Duration::from_secs(1)).unwrap();
    assert_eq!(listed, ids);
    let summary = rigs.terminate();
    assert!(summary.contains("\"rigs\":2"), "{summary}");
    let mut gone = Vec::new();
    let deadline = Instant::now() + LOSS_GUARD;
    while gone.len() < 2 {
        match watcher.recv_timeout(deadline.saturating_duration_since(Instant::now())) {
            Some(RigPresence::Vanished(id)) => gone.push(id),
            Some(RigPresence::Appeared(_)) => {}
            None => break,
        }
    }
    gone.sort();
    assert_eq!(gone, ids);
    assert!(pamrc_rig::list_rigs(&session, "pamrc", Duration::from_millis(300))
        .unwrap()
        .is_empty());
}

#[test]
fn connecting_to_a_rig_that_is_not_there_fails_and_says_so() {
    let (session, _ep) = listening_controller();
    let started = Instant::now();
    let err = RemoteRig::connect(&session, "nobody-0", &RemoteOptions::default()).unwrap_err();
    assert!(err.to_string().contains("no rig nobody-0 is alive"), "{err}");
    // It gives up after its query deadline (1 s), not never.
    assert!(started.elapsed() < LOSS_GUARD, "{:?}", started.elapsed());
    let _ = wait_alive;
}
