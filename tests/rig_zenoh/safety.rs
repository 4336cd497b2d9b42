//! Safety in the rig, seen over the wire: clamping, rejection of non-finite values,
//! unleased commands, exclusive leases, lease expiry.

use std::time::{Duration, Instant};

use pamrc_core::pam::PamTwin;
use pamrc_proto::{self as proto, v1};
use pamrc_rig::topics::RigTopics;
use pamrc_rig::{RemoteOptions, RemoteRig, Rig, RigError, StepCommand};
use prost::Message;
use zenoh::handlers::FifoChannelHandler;
use zenoh::pubsub::Subscriber;
use zenoh::sample::Sample;
use zenoh::Wait;

use crate::util::{bits, endpoint, free_port, listening_controller, pamrc, rig_sim, wait_alive, ChildGuard};

/// A hang guard on each awaited status or reply.
const WAIT: Duration = Duration::from_secs(20);
/// The short leases of the expiry tests: long enough that a loaded machine renews in time
/// (a renewal is one query away), short enough that waiting out an expiry costs little.
const LEASE_TTL_MS: u32 = 1500;

fn status_subscriber(session: &zenoh::Session, t: &RigTopics) -> Subscriber<FifoChannelHandler<Sample>> {
    session.declare_subscriber(t.status()).wait().unwrap()
}

/// The next status with `event`, skipping others (heartbeats); panics after `WAIT`.
fn next_event(sub: &Subscriber<FifoChannelHandler<Sample>>, event: v1::RigEvent) -> v1::RigStatus {
    let deadline = Instant::now() + WAIT;
    loop {
        let left = deadline.saturating_duration_since(Instant::now());
        let sample = sub
            .recv_timeout(left)
            .unwrap()
            .unwrap_or_else(|| panic!("no {event:?} status within {WAIT:?}"));
        let st: v1::RigStatus = proto::decode("RigStatus", &sample.payload().to_bytes()).unwrap();
        if st.event == event as i32 {
            return st;
        }
    }
}

fn put_command(session: &zenoh::Session, t: &RigTopics, cmd: &v1::Command) {
    session.put(t.command(), cmd.encode_to_vec()).wait().unwrap();
}

fn lease_query(session: &zenoh::Session, t: &RigTopics, req: &v1::LeaseRequest) -> v1::LeaseReply {
    let replies = session
        .get(t.lease())
        .payload(req.encode_to_vec())
        .timeout(WAIT)
        .wait()
        .unwrap();
    let reply = replies.recv_timeout(WAIT).unwrap().expect("lease reply");
    proto::decode("LeaseReply", &reply.result().unwrap().payload().to_bytes()).unwrap()
}

#[test]
fn out_of_range_and_non_finite_commands_are_clamped_or_rejected_and_flagged() {
    let (session, ep) = listening_controller();
    let _rig = rig_sim(&ep, &["--id", "safe-0", "--seed", "3"]);
    wait_alive(&session, &["safe-0"]);
    let t = RigTopics::new("pamrc", "safe-0").unwrap();
    let status = status_subscriber(&session, &t);
    let mut remote = RemoteRig::connect(&session, "safe-0", &RemoteOptions::default()).unwrap();
    let mut local = PamTwin::with_defaults(3);

    // Clamped to the limits, flagged, and counted.
    for u in [5.0, -2.0, 0.61] {
        let s = remote.step(&StepCommand::pressure(u)).unwrap();
        let want = local.step(&StepCommand::pressure(u)).unwrap();
        assert!(s.flags.clamped, "{u} MPa must be clamped");
        assert_eq!(s.applied_pressure_mpa, want.applied_pressure_mpa);
        assert_eq!(bits(&s.values), bits(&want.values));
    }

    // An out-of-range load is rejected by the rig (the controller does not pre-check it).
    let err = remote
        .step(&StepCommand {
            pressure_mpa: 0.3,
            load_n: Some(-10.0),
        })
        .unwrap_err();
    assert!(matches!(err, RigError::Rejected { .. }), "{err}");
    let st = next_event(&status, v1::RigEvent::CommandRejected);
    assert!(st.detail.contains("load"), "{}", st.detail);

    // Non-finite pressures sent raw under the valid lease reach the rig and are rejected.
    for (i, bad) in [f64::NAN, f64::INFINITY, f64::NEG_INFINITY].into_iter().enumerate() {
        let cmd = v1::Command {
            seq: 3,
            pressure_mpa: bad,
            load_n: None,
            lease_id: remote.lease_id(),
        };
        put_command(&session, &t, &cmd);
        let st = next_event(&status, v1::RigEvent::CommandRejected);
        assert_eq!(st.event_seq, 3);
        assert!(st.detail.contains("finite"), "{}", st.detail);
        assert_eq!(st.counters.unwrap().rejected, 2 + i as u64);
        assert_eq!(st.next_seq, 3, "a rejected command takes no step");
    }
    // The controller has seen the raw rejections too (they were sent under its lease, so
    // they concern it) before it tries seq 3 itself.
    let deadline = Instant::now() + WAIT;
    while remote.last_status().and_then(|s| s.counters).map_or(0, |c| c.rejected) < 4 {
        assert!(Instant::now() < deadline, "the controller never saw the rejections");
        #[allow(clippy::disallowed_methods, reason = "bounded poll of a status snapshot")]
        std::thread::sleep(Duration::from_millis(5));
    }
    // The controller-side check refuses NaN before it leaves.
    assert!(remote.step(&StepCommand::pressure(f64::NAN)).is_err());
    // Nothing rejected took a step: the next step equals the twin's fourth step.
    let a = remote.step(&StepCommand::pressure(0.25)).unwrap();
    let b = local.step(&StepCommand::pressure(0.25)).unwrap();
    assert_eq!(a.seq, 3);
    assert!(!a.flags.clamped);
    assert_eq!(bits(&a.values), bits(&b.values));
}

#[test]
fn commands_without_the_lease_change_nothing() {
    // The rig listens: the holder and the intruder each connect to it in their own session.
    let rig_ep = endpoint(free_port());
    let _rig = ChildGuard::spawn(
        "pamrc rig sim",
        pamrc(&["rig", "sim", "--id", "lease-0", "--seed", "11", "--listen", &rig_ep]),
    );
    let session = pamrc_rig::ZenohOptions::connect(&rig_ep).open().unwrap();
    wait_alive(&session, &["lease-0"]);
    let t = RigTopics::new("pamrc", "lease-0").unwrap();
    let status = status_subscriber(&session, &t);
    let mut remote = RemoteRig::connect(&session, "lease-0", &RemoteOptions::default()).unwrap();
    let mut local = PamTwin::with_defaults(11);
    for n in 0..10 {
        let c = StepCommand::pressure(0.2 + 0.02 * n as f64);
        assert_eq!(
            bits(&remote.step(&c).unwrap().values),
            bits(&local.step(&c).unwrap().values)
        );
    }
    // An intruder on another session sends commands for the next step with wrong leases.
    let intruder = pamrc_rig::ZenohOptions::connect(&rig_ep).open().unwrap();
    let samples = intruder.declare_subscriber(t.samples()).wait().unwrap();
    for lease_id in [0, 1, remote.lease_id() ^ 0x5a5a] {
        put_command(
            &intruder,
            &t,
            &v1::Command {
                seq: 10,
                pressure_mpa: 0.6,
                load_n: Some(300.0),
                lease_id,
            },
        );
    }
    // They only show up as counted, ignored commands.
    let mut unleased = 0;
    for _ in 0..3 {
        unleased = next_event(&status, v1::RigEvent::CommandUnleased)
            .counters
            .unwrap()
            .unleased;
    }
    assert_eq!(unleased, 3);
    assert!(
        samples.recv_timeout(Duration::from_millis(300)).unwrap().is_none(),
        "no step was taken"
    );
    // The holder's next step is exactly the twin's: the rig's state did not change.
    for n in 10..20 {
        let c = StepCommand::pressure(0.2 + 0.02 * n as f64);
        let a = remote.step(&c).unwrap();
        let b = local.step(&c).unwrap();
        assert_eq!(a.load_n, 100.0);
        assert_eq!(bits(&a.values), bits(&b.values), "step {n}");
    }
}

#[test]
fn two_controllers_cannot_hold_one_lease() {
    // The rig listens; both controllers connect to it.
    let rig_ep = endpoint(free_port());
    let _rig = ChildGuard::spawn(
        "pamrc rig sim",
        pamrc(&["rig", "sim", "--id", "excl-0", "--listen", &rig_ep]),
    );
    let session = pamrc_rig::ZenohOptions::connect(&rig_ep).open().unwrap();
    wait_alive(&session, &["excl-0"]);
    let a = RemoteRig::connect(&session, "excl-0", &RemoteOptions::default()).unwrap();
    // A second controller, in its own session, is refused while A holds the lease.
    let b_session = pamrc_rig::ZenohOptions::connect(&rig_ep).open().unwrap();
    let opts = RemoteOptions {
        holder: "controller-b".into(),
        ..RemoteOptions::default()
    };
    let err = RemoteRig::connect(&b_session, "excl-0", &opts).unwrap_err();
    match &err {
        RigError::Lease { reason, .. } => assert!(reason.contains("held by"), "{reason}"),
        e => panic!("expected a lease refusal, got {e}"),
    }
    // Once A releases, B gets it.
    a.release().unwrap();
    let mut b = RemoteRig::connect(&b_session, "excl-0", &opts).unwrap();
    assert!(b.step(&StepCommand::pressure(0.3)).is_ok());
}

#[test]
fn a_lease_expires_after_its_ttl_unless_renewed() {
    let (session, ep) = listening_controller();
    let _rig = rig_sim(&ep, &["--id", "ttl-0"]);
    wait_alive(&session, &["ttl-0"]);
    let t = RigTopics::new("pamrc", "ttl-0").unwrap();
    let status = status_subscriber(&session, &t);
    let acquire = |holder: &str| v1::LeaseRequest {
        action: v1::LeaseAction::Acquire as i32,
        holder: holder.into(),
        lease_id: 0,
        ttl_ms: LEASE_TTL_MS,
    };
    let first = lease_query(&session, &t, &acquire("raw-a"));
    assert!(first.granted, "{}", first.reason);
    assert_eq!(first.ttl_ms, LEASE_TTL_MS);
    let refused = lease_query(&session, &t, &acquire("raw-b"));
    assert!(!refused.granted);
    assert_eq!(refused.holder, "raw-a");
    // Renewed once, it outlives its first ttl...
    let renew = v1::LeaseRequest {
        action: v1::LeaseAction::Renew as i32,
        holder: "raw-a".into(),
        lease_id: first.lease_id,
        ttl_ms: LEASE_TTL_MS,
    };
    assert!(lease_query(&session, &t, &renew).granted);
    // ...then, left alone, it expires (reported on status) and another controller gets it.
    let st = next_event(&status, v1::RigEvent::LeaseExpired);
    assert_eq!(st.event_lease_id, first.lease_id);
    assert!(!lease_query(&session, &t, &renew).granted);
    let second = lease_query(&session, &t, &acquire("raw-b"));
    assert!(second.granted, "{}", second.reason);
    assert_ne!(second.lease_id, first.lease_id);
    // The old lease commands nothing.
    put_command(
        &session,
        &t,
        &v1::Command {
            seq: 0,
            pressure_mpa: 0.3,
            load_n: None,
            lease_id: first.lease_id,
        },
    );
    let st = next_event(&status, v1::RigEvent::CommandUnleased);
    assert_eq!(st.next_seq, 0);
}

#[test]
fn a_controller_whose_lease_was_lost_gets_a_lease_error() {
    let (session, ep) = listening_controller();
    let _rig = rig_sim(&ep, &["--id", "lost-lease-0"]);
    wait_alive(&session, &["lost-lease-0"]);
    let t = RigTopics::new("pamrc", "lost-lease-0").unwrap();
    let opts = RemoteOptions {
        lease_ttl_ms: LEASE_TTL_MS,
        ..RemoteOptions::default()
    };
    let mut remote = RemoteRig::connect(&session, "lost-lease-0", &opts).unwrap();
    assert!(remote.step(&StepCommand::pressure(0.3)).is_ok());
    // Someone releases it behind the controller's back (a lease id is all it takes).
    let release = v1::LeaseRequest {
        action: v1::LeaseAction::Release as i32,
        holder: String::new(),
        lease_id: remote.lease_id(),
        ttl_ms: 0,
    };
    assert!(lease_query(&session, &t, &release).granted);
    let started = Instant::now();
    let err = loop {
        match remote.step(&StepCommand::pressure(0.3)) {
            // A hang guard: the rig's unleased-command status tells the controller at once.
            Ok(_) => assert!(started.elapsed() < Duration::from_secs(30), "lease loss not noticed"),
            Err(e) => break e,
        }
    };
    assert!(matches!(err, RigError::Lease { .. }), "{err}");
}
