//! The Python hardware template (`clients/python`, module `pamrc.rig_agent`, fake plant) is
//! discovered, leased and driven by the Rust controller. Skipped, with a message, only when
//! python3 or the package is missing on this machine; `tests/run-all.sh` installs it first.

use std::process::Command;
use std::time::Duration;

use pamrc_rig::{RemoteOptions, RemoteRig, Rig, RigKind, StepCommand, TimingMode};

use crate::util::{listening_controller, wait_alive, ChildGuard};

fn python() -> Option<String> {
    let python = std::env::var("PYTHON").unwrap_or_else(|_| "python3".to_string());
    let probe = Command::new(&python)
        .args(["-c", "import pamrc.rig_agent, zenoh, google.protobuf"])
        .output();
    match probe {
        Ok(out) if out.status.success() => Some(python),
        Ok(out) => {
            eprintln!(
                "SKIPPED: the Python package is not installed ({}); run `python3 -m pip install -e 'clients/python[test]'`",
                String::from_utf8_lossy(&out.stderr).lines().last().unwrap_or("import failed")
            );
            None
        }
        Err(e) => {
            eprintln!("SKIPPED: {python} not found ({e})");
            None
        }
    }
}

fn agent(python: &str, ep: &str, id: &str, mode: &str) -> ChildGuard {
    let mut cmd = Command::new(python);
    cmd.args([
        "-m",
        "pamrc.rig_agent",
        "--id",
        id,
        "--connect",
        ep,
        "--mode",
        mode,
        "--tau-s",
        "0.05",
    ]);
    ChildGuard::spawn("python rig agent", cmd)
}

/// Drives `steps` steps. Lockstep: every seq in order. Realtime: seqs increase; a
/// controller stalled past a step boundary skips ahead (at most `max_gaps` times).
/// Drives `steps` steps and checks each one; `lockstep` rigs take every step in order, a
/// realtime rig may pass over steps whose command a loaded machine sent late (the gaps,
/// printed; how often is a benchmark figure, not a property).
fn drive(remote: &mut RemoteRig, steps: u64, lockstep: bool) {
    let info = remote.info().clone();
    let [u_min, u_max] = info.pressure_limits_mpa;
    let m = info.sensors.len();
    let p = info.sensor_index("pressure").expect("a pressure channel");
    let mut last: Option<u64> = None;
    let mut gaps = 0;
    for n in 0..steps {
        let u = 0.1 + 0.5 * ((n as f64) * 0.3).sin().abs() + if n == 7 { 2.0 } else { 0.0 };
        let s = remote
            .step(&StepCommand::pressure(u))
            .unwrap_or_else(|e| panic!("step {n}: {e}"));
        if let Some(prev) = last {
            assert!(s.seq > prev, "step {n}: seq {} after {prev}", s.seq);
            if s.seq != prev + 1 {
                gaps += 1;
            }
        }
        last = Some(s.seq);
        assert_eq!(s.sensors, m);
        assert_eq!(s.subsamples(), info.subsamples);
        assert!(s.values.iter().all(|v| v.is_finite()), "step {n}: {:?}", s.values);
        if !s.flags.late {
            assert_eq!(s.applied_pressure_mpa, u.clamp(u_min, u_max), "step {n}");
            assert_eq!(s.flags.clamped, !(u_min..=u_max).contains(&u), "step {n}");
        }
        // The fake plant's pressure lags toward the command within the step.
        let first_p = s.get(0, p);
        let last_p = s.get(s.subsamples() - 1, p);
        let target = s.applied_pressure_mpa;
        assert!(
            (last_p - target).abs() <= (first_p - target).abs() + 0.02,
            "step {n}: {first_p} -> {last_p} toward {target}"
        );
    }
    if lockstep {
        assert_eq!(gaps, 0, "a lockstep rig skipped steps");
    } else {
        eprintln!("realtime Python agent: {gaps} gaps in {steps} steps");
    }
}

#[test]
fn python_template_agent_lockstep_is_discovered_leased_and_driven() {
    let Some(python) = python() else { return };
    let (session, ep) = listening_controller();
    let _agent = agent(&python, &ep, "py-lock-0", "lockstep");
    wait_alive(&session, &["py-lock-0"]);
    let mut remote = RemoteRig::connect(&session, "py-lock-0", &RemoteOptions::default()).unwrap();
    assert_eq!(remote.info().kind, RigKind::Hardware);
    assert_eq!(remote.info().timing, TimingMode::Lockstep);
    drive(&mut remote, 100, true);
    // A hardware template refuses resets by default.
    let err = remote.reset(&pamrc_rig::RigReset::seed(1)).unwrap_err();
    assert!(err.to_string().contains("does not support"), "{err}");
}

#[test]
fn python_template_agent_realtime_runs_100_steps_on_its_clock() {
    let Some(python) = python() else { return };
    let (session, ep) = listening_controller();
    let _agent = agent(&python, &ep, "py-rt-0", "realtime");
    wait_alive(&session, &["py-rt-0"]);
    let mut remote = RemoteRig::connect(
        &session,
        "py-rt-0",
        &RemoteOptions {
            // A hang guard: each step's samples come within τ of its command.
            step_timeout: Some(Duration::from_secs(20)),
            ..RemoteOptions::default()
        },
    )
    .unwrap();
    assert_eq!(remote.info().timing, TimingMode::Realtime);
    drive(&mut remote, 100, false);
}
