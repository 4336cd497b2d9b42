//! Link faults on the rigs' links (5 % loss, 20 ms ± 5 ms on what the rig hosts send, by
//! `tc netem` or its user-space equivalent, see [`crate::netem`]): a lockstep experiment
//! still gives bit-identical results, only slower; a realtime rig reports late steps, and
//! they are the ones the session saw.

use std::collections::BTreeSet;
use std::time::Duration;

use serde_json::json;

use crate::netem::Faults;
use crate::netns::{HostSpec, Lab};
use crate::setup::{self, ConfigDir, ROUTER, SERVER};

/// Steps of the realtime session (τ = 0.1 s: about 20 s).
const REALTIME_STEPS: u64 = 200;

fn seqs(v: &serde_json::Value) -> Vec<u64> {
    v.as_array().unwrap().iter().map(|s| s.as_u64().unwrap()).collect()
}

#[test]
fn lossy_slow_links_keep_lockstep_exact_and_realtime_honest() {
    crate::lab_or_skip!();
    let _serial = crate::serial();
    let faulty = |name| HostSpec {
        name,
        faults: Some(Faults::LAB),
    };
    let lab = Lab::new([
        HostSpec::from("router"),
        HostSpec::from("server"),
        faulty("rig-a"),
        faulty("rig-b"),
        HostSpec::from("client"),
    ])
    .expect("lab");
    let config = ConfigDir::new();
    let data = tempfile::tempdir().unwrap();
    let _router = setup::start_router(&lab, &config);
    let _rig_a = setup::start_rig_sim(&lab, &config, "rig-a", "rig-a", &[]);
    let mut rig_b = setup::start_rig_sim(&lab, &config, "rig-b", "rig-b", &["--mode", "realtime"]);
    let _server = setup::start_server(&lab, &config, data.path());
    for rig in ["rig-a", "rig-b"] {
        let s = setup::rig_state(&lab, &config, rig, true, 60.0);
        assert_eq!(s["reached"], true, "{rig} never appeared: {s}");
    }

    // Lockstep: the same results.json as in process, however slow the link.
    let out = tempfile::tempdir().unwrap();
    let url = format!("http://{SERVER}");
    let (remote, took) = setup::experiment(
        &lab,
        "client",
        "bifurcation-open",
        &out.path().join("server"),
        &["--server", &url, "--server-rig", "rig-a"],
    );
    let local = setup::in_process("bifurcation-open", &out.path().join("local"));
    setup::assert_same_results(&remote, &local);
    let (frames, dropped) = lab.relay_counts();
    eprintln!(
        "bifurcation-open over the faulty link: {took:?} (in process: {} s); user-space relay: {frames} frames, {dropped} dropped",
        local["elapsed_s"]
    );

    // Realtime: a dashboard records every sample rig-b publishes, with its late flag.
    let task = json!({"kind": "observer", "endpoint": ROUTER, "rig": "rig-b"});
    let mut task = task;
    for (k, v) in config.tls("observer", "dashboard").as_object().unwrap() {
        task[k] = v.clone();
    }
    let mut watcher = setup::start_probe(&lab, &config, "client", task);
    let run = setup::run_probe(
        &lab,
        &config,
        "client",
        json!({"kind": "session-run", "server": SERVER, "rigs": ["rig-b"], "steps": REALTIME_STEPS}),
        Duration::from_secs(300),
    );
    assert_eq!(run["steps"], REALTIME_STEPS, "{run}");
    assert_eq!(run["skipped"], 0, "{run}");
    // Let the last samples arrive, then stop watching and stop the rig.
    std::thread::sleep(Duration::from_secs(1));
    let seen = setup::finish_probe(&mut watcher, Duration::from_secs(30));
    let counters = setup::stop_rig(&mut rig_b);

    let session_seqs = seqs(&run["seqs"]);
    let session_late: BTreeSet<u64> = seqs(&run["late_seqs"]).into_iter().collect();
    let rig_late: BTreeSet<u64> = seqs(&seen["late_seqs"]).into_iter().collect();
    let (first, last) = (session_seqs[0], *session_seqs.last().unwrap());
    let rig_late_in_session: BTreeSet<u64> = rig_late.range(first..=last).copied().collect();
    eprintln!(
        "realtime over the faulty link: {} of {} session steps late; the rig flagged {} late in that span and {} in all (counter {})",
        session_late.len(),
        session_seqs.len(),
        rig_late_in_session.len(),
        rig_late.len(),
        counters["late_steps"]
    );
    assert!(
        !session_late.is_empty(),
        "20 ms of delay in a 20 ms command window makes steps late"
    );
    // What the session saw is what the rig reported, step for step ...
    assert_eq!(session_late, rig_late_in_session, "late steps: session vs rig");
    assert_eq!(
        session_seqs,
        (first..=last).collect::<Vec<_>>(),
        "the session saw every step of its span"
    );
    // ... and the rig's counter is the sum of the steps it flagged late.
    assert_eq!(
        counters["late_steps"].as_u64().unwrap(),
        rig_late.len() as u64,
        "{counters}"
    );
}
