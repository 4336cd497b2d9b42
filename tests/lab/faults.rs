//! Link faults on the rigs' links (5 % loss, 20 ms ± 5 ms on what the rig hosts send, by
//! `tc netem` or its user-space equivalent, see [`crate::netem`]): a lockstep session still
//! takes bit for bit the steps of the same session on a twin in process, only slower; a
//! realtime rig reports late steps, and they are the ones the session saw.
//!
//! The lockstep check is a session of [`LOCKSTEP_STEPS`] steps, every one streamed with its
//! state and raw samples and compared by digest, not a whole experiment: each lockstep step
//! waits for the delayed link (a 9,300-step experiment over it took 5-8 minutes of waiting).
//! That a whole experiment across the lab's hosts equals the in-process run is
//! `secure::the_lab_profile_runs_experiments_across_hosts_and_denies_strangers`, over clean
//! links; both go through the same `RemoteRig`, whose lockstep exactness the faults test.

use std::collections::BTreeSet;
use std::time::Duration;

use serde_json::json;

use crate::netem::Faults;
use crate::netns::{HostSpec, Lab};
use crate::setup::{self, ConfigDir, ROUTER, SERVER};

/// Steps of the realtime session (τ = 0.1 s: about 20 s).
const REALTIME_STEPS: u64 = 200;
/// Steps of the lockstep session over the faulty link (each at least the link's 20 ms).
const LOCKSTEP_STEPS: u64 = 1500;

fn seqs(v: &serde_json::Value) -> Vec<u64> {
    v.as_array().unwrap().iter().map(|s| s.as_u64().unwrap()).collect()
}

#[test]
fn lossy_slow_links_keep_lockstep_exact_and_realtime_honest() {
    crate::lab_or_skip!();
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

    // Lockstep: the same steps as in process, however slow and lossy the link. The same
    // session (rigs reset to seed 7, the same open-loop phase) on rig-a through the lab's
    // server, and on the in-process twin of a single-user server on the client host.
    let local_data = tempfile::tempdir().unwrap();
    let (_local, local_addr) = setup::start_local_server(&lab, "client", local_data.path());
    let session = |server: &str, rig: &str, no_key: bool| {
        json!({"kind": "session-run", "server": server, "rigs": [rig], "steps": LOCKSTEP_STEPS,
               "reset_seed": 7, "no_key": no_key, "delete": true})
    };
    let remote = setup::run_probe(
        &lab,
        &config,
        "client",
        session(SERVER, "rig-a", false),
        Duration::from_secs(600),
    );
    let local = setup::run_probe(
        &lab,
        &config,
        "client",
        session(&local_addr, "sim-0", true),
        Duration::from_secs(300),
    );
    for (what, run) in [("over the faulty link", &remote), ("in process", &local)] {
        assert_eq!(run["steps"], LOCKSTEP_STEPS, "{what}: {run}");
        assert_eq!(run["skipped"], 0, "{what}: {run}");
        assert_eq!(run["finished"]["error"], "", "{what}: {run}");
    }
    let (frames, dropped) = lab.relay_counts();
    eprintln!(
        "{LOCKSTEP_STEPS} lockstep steps over the faulty link in {} s (in process: {} s); user-space relay: {frames} frames, {dropped} dropped",
        remote["elapsed_s"], local["elapsed_s"]
    );
    assert_eq!(
        remote["digest"], local["digest"],
        "the lockstep steps over the faulty link differ from the same steps in process"
    );
    assert_eq!(
        remote["seqs"], local["seqs"],
        "the rigs' step numbers (from the reset on) are the same"
    );

    // Realtime: a dashboard records every sample rig-b publishes, with its late flag.
    let task = json!({"kind": "observer", "endpoint": ROUTER, "rig": "rig-b", "drain": true});
    let mut task = task;
    for (k, v) in config.tls("observer", "dashboard").as_object().unwrap() {
        task[k] = v.clone();
    }
    let mut watcher = setup::start_probe(&lab, &config, "client", task);
    let run = setup::run_probe(
        &lab,
        &config,
        "client",
        json!({"kind": "session-run", "server": SERVER, "rigs": ["rig-b"], "steps": REALTIME_STEPS, "delete": true}),
        Duration::from_secs(300),
    );
    assert_eq!(run["steps"], REALTIME_STEPS, "{run}");
    assert_eq!(run["skipped"], 0, "{run}");
    // The session deleted, its lease released: from then on the rig counts no late steps.
    // The watcher reports once it has that release and every sample before it (bounded),
    // instead of a sleep; then the rig stops and prints its counters.
    assert_eq!(run["deleted"], true, "{run}");
    let seen = setup::finish_probe(&mut watcher, Duration::from_secs(60));
    assert_eq!(
        seen["drained"],
        true,
        "the watcher never got the lease release and the samples before it: {}",
        json!({
            "newest_seq": seen["newest_seq"], "released_next_seq": seen["released_next_seq"]
        })
    );
    let counters = setup::stop_rig(&mut rig_b);
    assert_eq!(
        counters["late_steps"], seen["released_late_steps"],
        "the rig counted late steps after the session released its lease"
    );
    let session_seqs = seqs(&run["seqs"]);
    let session_flagged: BTreeSet<u64> = seqs(&run["late_seqs"]).into_iter().collect();
    let rig_late: BTreeSet<u64> = seqs(&seen["late_seqs"]).into_iter().collect();
    let (first, last) = (session_seqs[0], *session_seqs.last().unwrap());
    assert!(
        session_seqs.windows(2).all(|w| w[0] < w[1]),
        "the session's steps go forward on the rig's clock: {session_seqs:?}"
    );
    // A realtime rig does not wait: when the samples of step n reach the session late (a
    // lost segment is resent after TCP's retransmission timeout), the rig has already taken
    // steps n+1.. without a command, holding the pressure, and the session's next command is
    // for the first step that has not started. Those steps are gaps in the seqs the session
    // saw; the rig counts them late (leased, no fresh command), as it does the steps whose
    // command came too late, which reach the session flagged.
    let span: BTreeSet<u64> = (first..=last).collect();
    let stepped: BTreeSet<u64> = session_seqs.iter().copied().collect();
    let passed_over: BTreeSet<u64> = span.difference(&stepped).copied().collect();
    let session_late: BTreeSet<u64> = session_flagged.union(&passed_over).copied().collect();
    let rig_late_in_session: BTreeSet<u64> = rig_late.range(first..=last).copied().collect();
    eprintln!(
        "realtime over the faulty link: {} session steps over rig steps {first}..={last}; {} flagged late, {} passed over; the rig flagged {} late in that span and {} in all (counter {})",
        session_seqs.len(),
        session_flagged.len(),
        passed_over.len(),
        rig_late_in_session.len(),
        rig_late.len(),
        counters["late_steps"]
    );
    assert!(
        !session_late.is_empty(),
        "20 ms of delay in a 20 ms command window makes steps late"
    );
    // What the session saw (flagged or passed over) is what the rig reported, step for step
    // (a sample lost between rig and session would be a gap the rig did not flag) ...
    assert_eq!(
        session_late, rig_late_in_session,
        "late steps: the session's (flagged {session_flagged:?}, passed over {passed_over:?}) vs the rig's"
    );
    // ... and the rig's counter is the sum of the steps it flagged late.
    assert_eq!(
        counters["late_steps"].as_u64().unwrap(),
        rig_late.len() as u64,
        "{counters}"
    );
}
