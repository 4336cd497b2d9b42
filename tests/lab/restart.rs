//! The router killed in the middle of a session: the session fails with "rig … lost" and its
//! streams end with a status (how soon, the design's 2 s, is printed: a figure of the
//! machine's load, not an assertion); the router restarted, the rigs reappear on the server
//! and a new session runs on them, no other process restarted.

use std::time::{Duration, SystemTime, UNIX_EPOCH};

use serde_json::json;

use crate::netns::{HostSpec, Lab};
use crate::probe;
use crate::setup::{self, ConfigDir, SERVER};

/// The sensors both rigs have: rig-b is the Python template agent, which has no
/// `resistance` (a session asking for it is refused, rightly).
const SENSORS: [&str; 2] = ["pressure", "length"];

fn unix_ms() -> u64 {
    SystemTime::now().duration_since(UNIX_EPOCH).unwrap().as_millis() as u64
}

#[test]
fn a_router_restart_fails_the_session_then_the_rigs_come_back() {
    crate::lab_or_skip!();
    let lab = Lab::new(["router", "server", "rig-a", "rig-b", "client"].map(HostSpec::from)).expect("lab");
    let config = ConfigDir::new();
    let data = tempfile::tempdir().unwrap();
    let mut router = setup::start_router(&lab, &config);
    let mut rig_a = setup::start_rig_sim(&lab, &config, "rig-a", "rig-a", &[]);
    let mut rig_b = setup::start_rig_agent(&lab, &config, "rig-b", "rig-b", &["--mode", "lockstep"]);
    let mut server = setup::start_server(&lab, &config, data.path());
    for rig in ["rig-a", "rig-b"] {
        let s = setup::rig_state(&lab, &config, rig, true, 30.0);
        assert_eq!(s["reached"], true, "{rig} never appeared: {s}");
    }
    let pids = [server.pid(), rig_a.pid(), rig_b.pid()];

    let session = setup::start_probe(
        &lab,
        &config,
        "client",
        json!({"kind": "session-until-lost", "server": SERVER, "rigs": ["rig-a", "rig-b"], "sensors": SENSORS}),
    );
    let line = session.expect_line(setup::START, |_, l| {
        probe::parse(l).is_some_and(|v| v["streaming"] == true || v.get("run_protocol_error").is_some())
    });
    let first = probe::parse(&line).unwrap();
    assert!(
        first.get("run_protocol_error").is_none(),
        "the session did not start on rigs the server lists online: {first}"
    );
    router.kill();
    let killed_ms = unix_ms();
    let line = session.expect_line(Duration::from_secs(30), |_, l| {
        probe::parse(l).is_some_and(|v| v.get("end").is_some())
    });
    let report = probe::parse(&line).unwrap();
    eprintln!("after the router's SIGKILL: {report}");
    let end = &report["end"];
    assert!(
        end.get("code").is_some(),
        "the protocol stream must end with a gRPC status, not {end}"
    );
    let stream_end = report["stream_end_ms"].as_u64().unwrap();
    let failed = &report["failed"];
    let error = failed["error"]
        .as_str()
        .unwrap_or_else(|| panic!("the session never became FAILED: {report}"));
    assert!(
        error.contains("rig rig-a lost") || error.contains("rig rig-b lost"),
        "FAILED with {error:?}"
    );
    let failed_at = failed["at_ms"].as_u64().unwrap();
    eprintln!(
        "the router's SIGKILL: the stream ended {} ms and FAILED was seen {} ms after it",
        stream_end.saturating_sub(killed_ms),
        failed_at.saturating_sub(killed_ms)
    );

    assert_eq!(
        report["deleted"], true,
        "the failed session could not be deleted: {report}"
    );

    // The router comes back; nothing else is restarted.
    let _router = setup::start_router(&lab, &config);
    for rig in ["rig-a", "rig-b"] {
        let s = setup::rig_state(&lab, &config, rig, true, 30.0);
        assert_eq!(s["reached"], true, "{rig} did not come back: {s}");
    }
    let run = setup::run_probe(
        &lab,
        &config,
        "client",
        json!({"kind": "session-run", "server": SERVER, "rigs": ["rig-a", "rig-b"], "steps": 300, "sensors": SENSORS}),
        Duration::from_secs(120),
    );
    assert_eq!(run["steps"], 300, "a new session after the restart: {run}");
    assert_eq!(run["finished"]["error"], "", "{run}");
    for p in [&mut server, &mut rig_a, &mut rig_b] {
        assert!(p.running(), "a process other than the router stopped\n{}", p.tail());
    }
    assert_eq!(pids, [server.pid(), rig_a.pid(), rig_b.pid()]);
}
