//! Lockstep over zenoh equals the in-process twin bit for bit, directly and via a router.

use std::time::Duration;

use pamrc_core::pam::PamTwin;
use pamrc_rig::{RemoteOptions, RemoteRig, Rig, RigReset, StepCommand, ZenohMode, ZenohOptions};

use crate::util::{bits, endpoint, free_port, listening_controller, pamrc, rig_sim, wait_alive, ChildGuard};

/// A pressure sequence that crosses both limits and changes the load.
fn command(n: usize) -> StepCommand {
    let u = 0.3 + 0.4 * ((n as f64) * 0.37).sin();
    StepCommand {
        pressure_mpa: u,
        load_n: (n % 97 == 50).then_some(100.0 + (n % 7) as f64 * 20.0),
    }
}

/// Drives `remote` and an in-process twin with the same commands and compares every field.
fn compare(remote: &mut RemoteRig, local: &mut PamTwin, steps: usize, offset: usize) {
    for n in 0..steps {
        let c = command(n + offset);
        let a = remote.step(&c).unwrap_or_else(|e| panic!("remote step {n}: {e}"));
        let b = local.step(&c).unwrap();
        assert_eq!(a.seq, b.seq, "seq at step {n}");
        assert_eq!(a.t_s.to_bits(), b.t_s.to_bits(), "t_s at step {n}");
        assert_eq!(
            a.applied_pressure_mpa.to_bits(),
            b.applied_pressure_mpa.to_bits(),
            "u at step {n}"
        );
        assert_eq!(a.load_n.to_bits(), b.load_n.to_bits(), "load at step {n}");
        assert_eq!(a.flags, b.flags, "flags at step {n}");
        assert_eq!(a.sensors, b.sensors);
        assert_eq!(bits(&a.values), bits(&b.values), "samples at step {n}");
    }
}

fn run_comparison(session: &zenoh::Session, id: &str, seed: u64, steps: usize, after_reset: usize) {
    wait_alive(session, &[id]);
    let mut remote = RemoteRig::connect(session, id, &RemoteOptions::default()).unwrap();
    let mut local = PamTwin::new(id, pamrc_core::pam::PamParams::default(), seed).unwrap();
    assert_eq!(remote.info(), local.info(), "info over zenoh equals the twin's");
    compare(&mut remote, &mut local, steps, 0);
    let clamped = (0..steps)
        .filter(|&n| (0.0..=0.6).contains(&command(n).pressure_mpa))
        .count();
    assert!(clamped < steps, "the sequence exercises clamping");
    let reset = RigReset {
        seed: seed + 1000,
        tau_s: None,
        load_n: Some(150.0),
    };
    remote.reset(&reset).unwrap();
    local.reset(&reset).unwrap();
    compare(&mut remote, &mut local, after_reset, 7);
}

#[test]
fn lockstep_over_zenoh_is_bit_identical_to_the_in_process_twin() {
    let (session, ep) = listening_controller();
    let _rig = rig_sim(&ep, &["--id", "bits-0", "--seed", "42"]);
    run_comparison(&session, "bits-0", 42, 300, 120);
}

#[test]
fn lockstep_through_a_router_is_bit_identical() {
    let router_ep = endpoint(free_port());
    let _router = ChildGuard::spawn("pamrc router", pamrc(&["router", "--listen", &router_ep]));
    // The rig and the controller are zenoh clients of the router: everything goes through it.
    let _rig = ChildGuard::spawn(
        "pamrc rig sim",
        pamrc(&[
            "rig",
            "sim",
            "--id",
            "routed-0",
            "--seed",
            "9",
            "--connect",
            &router_ep,
            "--zenoh-mode",
            "client",
        ]),
    );
    let session = ZenohOptions {
        mode: ZenohMode::Client,
        ..ZenohOptions::connect(&router_ep)
    }
    .open()
    .expect("controller via router");
    run_comparison(&session, "routed-0", 9, 200, 60);
}

#[test]
fn count_serves_independent_twins_seeded_in_order() {
    let (session, ep) = listening_controller();
    let _rig = rig_sim(&ep, &["--id", "many", "--count", "3", "--seed", "5"]);
    wait_alive(&session, &["many-0", "many-1", "many-2"]);
    let ids = pamrc_rig::list_rigs(&session, "pamrc", Duration::from_secs(10)).unwrap();
    assert_eq!(ids, vec!["many-0", "many-1", "many-2"]);
    for (i, id) in ids.iter().enumerate() {
        let mut remote = RemoteRig::connect(&session, id, &RemoteOptions::default()).unwrap();
        let mut local = PamTwin::new(id, pamrc_core::pam::PamParams::default(), 5 + i as u64).unwrap();
        compare(&mut remote, &mut local, 20, 0);
    }
}
