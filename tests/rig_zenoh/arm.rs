//! The arm over zenoh (`pamrc rig sim --arm antagonistic`) equals the in-process arm bit for
//! bit: both muscles commanded before either is waited for, as a session does.

use pamrc_core::pam::arm::{antagonistic, ArmParams, ArmRig};
use pamrc_core::reservoir::Lambda;
use pamrc_core::session::{Engine, EngineConfig, PhaseKind, PhaseSpec};
use pamrc_rig::{RemoteOptions, RemoteRig, Rig, RigReset, StepCommand, StepSamples, StepStart};

use crate::util::{bits, listening_controller, pamrc, rig_sim, wait_alive};

/// Commands of step n for the flexor and the extensor: antagonistic swings that cross the
/// pressure limits, and a load change on one muscle now and then.
fn commands(n: usize) -> [StepCommand; 2] {
    let s = ((n as f64) * 0.41).sin();
    [
        StepCommand {
            pressure_mpa: 0.3 + 0.4 * s,
            load_n: (n % 53 == 20).then_some((n % 5) as f64 * 15.0),
        },
        StepCommand::pressure(0.3 - 0.4 * s),
    ]
}

fn step_pair(rigs: [&mut dyn Rig; 2], c: &[StepCommand; 2]) -> [StepSamples; 2] {
    let [f, e] = rigs;
    let sf = f.begin_step(&c[0]).unwrap();
    let se = e.begin_step(&c[1]).unwrap();
    let finish = |r: &mut dyn Rig, s: StepStart| match s {
        StepStart::Done(s) => s,
        StepStart::Pending => r.finish_step().unwrap(),
    };
    [finish(f, sf), finish(e, se)]
}

fn same(a: &StepSamples, b: &StepSamples, what: &str) {
    assert_eq!(a.seq, b.seq, "seq, {what}");
    assert_eq!(a.t_s.to_bits(), b.t_s.to_bits(), "t_s, {what}");
    assert_eq!(
        a.applied_pressure_mpa.to_bits(),
        b.applied_pressure_mpa.to_bits(),
        "u, {what}"
    );
    assert_eq!(a.load_n.to_bits(), b.load_n.to_bits(), "load, {what}");
    assert_eq!(a.flags, b.flags, "flags, {what}");
    assert_eq!(bits(&a.values), bits(&b.values), "samples, {what}");
    let (ja, jb) = (a.joint.as_ref().expect("joint"), b.joint.as_ref().expect("joint"));
    assert_eq!(bits(&ja.angle_rad), bits(&jb.angle_rad), "angle, {what}");
    assert_eq!(
        bits(&ja.velocity_rad_per_s),
        bits(&jb.velocity_rad_per_s),
        "velocity, {what}"
    );
}

fn compare(remote: &mut [RemoteRig; 2], local: &mut [ArmRig; 2], steps: usize, offset: usize) -> usize {
    let mut clamped = 0;
    for n in 0..steps {
        let c = commands(n + offset);
        let [rf, re] = remote;
        let a = step_pair([rf, re], &c);
        let [lf, le] = local;
        let b = step_pair([lf, le], &c);
        same(&a[0], &b[0], &format!("flexor, step {n}"));
        same(&a[1], &b[1], &format!("extensor, step {n}"));
        assert_eq!(a[0].joint, a[1].joint, "both muscles carry the same joint");
        clamped += usize::from(a[0].flags.clamped);
    }
    clamped
}

#[test]
fn lockstep_arm_over_zenoh_is_bit_identical_to_the_in_process_arm() {
    let (session, ep) = listening_controller();
    let _rig = rig_sim(&ep, &["--arm", "antagonistic", "--id", "arm-1", "--seed", "42"]);
    wait_alive(&session, &["arm-1/flexor", "arm-1/extensor"]);
    let options = RemoteOptions::default();
    let mut remote = [
        RemoteRig::connect(&session, "arm-1/flexor", &options).unwrap(),
        RemoteRig::connect(&session, "arm-1/extensor", &options).unwrap(),
    ];
    let mut local = antagonistic("arm-1", ArmParams::default(), 42).unwrap();
    assert_eq!(remote[0].info(), local[0].info());
    assert_eq!(remote[1].info(), local[1].info());
    let clamped = compare(&mut remote, &mut local, 300, 0);
    assert!(clamped > 0, "the sequence exercises clamping");
    // A reset through either muscle restarts the whole arm, over zenoh as in process.
    let reset = RigReset {
        seed: 1042,
        tau_s: None,
        load_n: Some(30.0),
    };
    remote[1].reset(&reset).unwrap();
    local[1].reset(&reset).unwrap();
    remote[0].reset(&RigReset::seed(1042)).unwrap();
    local[0].reset(&RigReset::seed(1042)).unwrap();
    compare(&mut remote, &mut local, 120, 7);

    // A session engine over the remote muscles equals one over the in-process arm.
    let config = EngineConfig {
        sensors: ["pressure", "length", "load", "resistance"].map(String::from).to_vec(),
        clamp_mpa: [0.0, 0.5],
        lambda: Lambda::Fixed(1e-4),
        per_rig: Vec::new(),
    };
    let infos = [remote[0].info().clone(), remote[1].info().clone()];
    let mut er = Engine::new(&infos, config.clone()).unwrap();
    let mut el = Engine::new(&infos, config).unwrap();
    let drive: Vec<f64> = (0..200).map(|n| 0.3 + 0.2 * (n as f64 * 0.5).sin()).collect();
    let mirror: Vec<f64> = drive.iter().map(|v| 0.6 - v).collect();
    let phase = PhaseSpec {
        signals: vec![drive, mirror],
        ..PhaseSpec::new(PhaseKind::Open, 150, "open")
    };
    er.begin_phase(&phase).unwrap();
    el.begin_phase(&phase).unwrap();
    for i in 0..phase.steps {
        let [rf, re] = &mut remote;
        let a = er.step(&mut [rf, re], &phase, i).unwrap();
        let [lf, le] = &mut local;
        let b = el.step(&mut [lf, le], &phase, i).unwrap();
        assert_eq!(bits(&a.state), bits(&b.state), "state at step {i}");
    }
}

#[test]
fn a_realtime_arm_is_refused_with_what_to_do() {
    let out = pamrc(&[
        "rig",
        "sim",
        "--arm",
        "antagonistic",
        "--mode",
        "realtime",
        "--duration-s",
        "1",
    ])
    .output()
    .unwrap();
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("lockstep only"), "{err}");
}
