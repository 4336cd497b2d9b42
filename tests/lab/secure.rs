//! The lab profile across hosts: router, server, two rig agents (the twin and the Python
//! template), a client and a rogue, each its own host. The experiment through the server
//! from the client equals the in-process run while the rogue attacks; each denial of the
//! access control is observed, next to a control showing that the same act gets through
//! where it is allowed.

use std::time::Duration;

use serde_json::{json, Value};

use crate::netns::{HostSpec, Lab};
use crate::setup::{self, ConfigDir, ROUTER, SERVER};

fn connect(lab: &Lab, config: &ConfigDir, fields: Value) -> Value {
    let mut task = json!({"kind": "connect", "endpoint": ROUTER, "connect_timeout_ms": 3000});
    for (k, v) in fields.as_object().expect("fields") {
        task[k] = v.clone();
    }
    setup::run_probe(lab, config, "rogue", task, Duration::from_secs(60))
}

fn with(mut task: Value, tls: Value) -> Value {
    for (k, v) in tls.as_object().expect("tls fields") {
        task[k] = v.clone();
    }
    task
}

#[test]
fn the_lab_profile_runs_experiments_across_hosts_and_denies_strangers() {
    crate::lab_or_skip!();
    let lab = Lab::new(["router", "server", "rig-a", "rig-b", "client", "rogue"].map(HostSpec::from)).expect("lab");
    let config = ConfigDir::new();
    let data = tempfile::tempdir().unwrap();
    let router = setup::start_router(&lab, &config);
    let mut rig_a = setup::start_rig_sim(&lab, &config, "rig-a", "rig-a", &[]);
    let mut rig_b = setup::start_rig_agent(&lab, &config, "rig-b", "rig-b", &["--mode", "lockstep"]);
    let mut server = setup::start_server(&lab, &config, data.path());
    for rig in ["rig-a", "rig-b"] {
        let s = setup::rig_state(&lab, &config, rig, true, 30.0);
        assert_eq!(s["reached"], true, "{rig} never appeared on the server: {s}");
    }

    // Without a valid certificate nobody connects: no certificate, plain TCP, a
    // certificate from another CA. The control: a dashboard's certificate connects.
    let none = connect(&lab, &config, json!({"ca": "pki/ca.crt"}));
    assert_eq!(none["opened"], false, "no client certificate: {none}");
    // ...and is told why, not only that nothing answered.
    let why = none["error"].as_str().unwrap_or_default();
    assert!(
        why.contains("no certificate of its own") && why.contains("--zenoh-tls-cert"),
        "no client certificate: {why}"
    );
    let tcp = connect(&lab, &config, json!({"endpoint": "tcp/router.lab:7447"}));
    assert_eq!(tcp["opened"], false, "plain TCP: {tcp}");
    let foreign = connect(
        &lab,
        &config,
        json!({"ca": "pki/ca.crt", "cert": "foreign-pki/rig/rig-a.crt", "key": "foreign-pki/rig/rig-a.key"}),
    );
    assert_eq!(foreign["opened"], false, "a certificate of another CA: {foreign}");
    let dash = connect(&lab, &config, config.tls("observer", "dashboard"));
    assert_eq!(dash["opened"], true, "the dashboard's own certificate: {dash}");
    assert_eq!(
        dash["rigs"],
        json!(["rig-a", "rig-b"]),
        "a dashboard sees the rigs: {dash}"
    );

    // The attackers, for the whole run: the rogue holds rig-b's valid certificate; the
    // dashboard tries to act too.
    let rogue_task = json!({"kind": "rogue", "endpoint": ROUTER, "target": "rig-a", "own": "rig-b"});
    let mut rogue = setup::start_probe(&lab, &config, "rogue", with(rogue_task, config.tls("rig", "rig-b")));
    let dash_task = json!({"kind": "observer", "endpoint": ROUTER, "rig": "rig-a", "attack": true});
    let mut watcher = setup::start_probe(
        &lab,
        &config,
        "client",
        with(dash_task, config.tls("observer", "dashboard")),
    );
    // What the server relays of rig-a and rig-b.
    let mut relayed_a = setup::start_probe(
        &lab,
        &config,
        "client",
        json!({"kind": "server-samples", "server": SERVER, "rig": "rig-a"}),
    );
    let mut relayed_b = setup::start_probe(
        &lab,
        &config,
        "client",
        json!({"kind": "server-samples", "server": SERVER, "rig": "rig-b"}),
    );

    // The experiment through the server, from the fifth host, equals the in-process run.
    let out = tempfile::tempdir().unwrap();
    let server_url = format!("http://{SERVER}");
    let (remote, took) = setup::experiment(
        &lab,
        "client",
        "bifurcation-open",
        &out.path().join("server"),
        &[
            "--server",
            &server_url,
            "--server-rig",
            "rig-a",
            "--api-key",
            &setup::probe_key(&config),
        ],
    );
    let local = setup::in_process("bifurcation-open", &out.path().join("local"));
    setup::assert_same_results(&remote, &local);
    eprintln!("bifurcation-open through the server across the lab: {took:?}");

    // The CLI's `--rig zenoh:` over TLS, as a controller with a server certificate.
    let pki = |f: &str| config.path().join("pki").join(f).to_str().unwrap().to_string();
    let (ca, cert, key) = (
        pki("ca.crt"),
        pki("server/lab-server.crt"),
        pki("server/lab-server.key"),
    );
    let (direct, _) = setup::experiment(
        &lab,
        "client",
        "bifurcation-open",
        &out.path().join("direct"),
        &[
            "--rig",
            "zenoh:rig-a",
            "--zenoh-mode",
            "client",
            "--connect",
            ROUTER,
            "--zenoh-tls-ca",
            &ca,
            "--zenoh-tls-cert",
            &cert,
            "--zenoh-tls-key",
            &key,
        ],
    );
    setup::assert_same_results(&direct, &local);

    // Controls with the server's certificate: a command without a valid lease reaches
    // rig-a (which counts it unleased), and a lease request gets an answer.
    let control = setup::run_probe(
        &lab,
        &config,
        "rogue",
        with(
            json!({"kind": "control", "endpoint": ROUTER, "target": "rig-a"}),
            config.tls("server", "lab-server"),
        ),
        Duration::from_secs(60),
    );
    assert_eq!(
        control["lease_replies"], 1,
        "the server's lease request is answered: {control}"
    );

    let rogue = setup::finish_probe(&mut rogue, Duration::from_secs(30));
    let watcher = setup::finish_probe(&mut watcher, Duration::from_secs(30));
    let relayed_a = setup::finish_probe(&mut relayed_a, Duration::from_secs(30));
    let relayed_b = setup::finish_probe(&mut relayed_b, Duration::from_secs(30));
    eprintln!("rogue: {rogue}\ndashboard: samples {} commands {} lease replies {}\nrelayed rig-a {relayed_a}, rig-b {relayed_b}",
        watcher["samples"], watcher["commands_sent"], watcher["lease_replies"]);

    // (a) The rogue cannot command rig-a, nor even hear its commands.
    assert!(rogue["commands_sent"].as_u64().unwrap() > 100, "{rogue}");
    assert_eq!(
        rogue["commands_sniffed"], 0,
        "rig-a's commands reached the rogue: {rogue}"
    );
    assert_eq!(
        rogue["samples_sniffed"], 0,
        "a rig certificate may not read another rig: {rogue}"
    );
    // (b) Its forged rig-a samples never reach the server, while its forged samples of
    // its own rig do (the path is open; the rule tells the rigs apart).
    assert!(
        relayed_a["samples"].as_u64().unwrap() > 1000,
        "the server relayed rig-a's run: {relayed_a}"
    );
    assert_eq!(
        relayed_a["forged"], 0,
        "forged rig-a samples reached the server: {relayed_a}"
    );
    assert!(
        relayed_b["forged"].as_u64().unwrap() > 0,
        "control: the rogue's own samples reach the server: {relayed_b}"
    );
    // (c) Its lease requests for rig-a (acquire and renew) get no answer at all.
    assert!(rogue["lease_queries"].as_u64().unwrap() > 10, "{rogue}");
    assert_eq!(
        rogue["lease_replies"], 0,
        "rig-a answered the rogue's lease requests: {rogue}"
    );
    // The dashboard watches, and only watches.
    assert!(watcher["samples"].as_u64().unwrap() > 1000, "{watcher}");
    assert!(watcher["commands_sent"].as_u64().unwrap() > 100, "{watcher}");
    assert_eq!(watcher["lease_replies"], 0, "a dashboard got a lease answer: {watcher}");

    // rig-a's own account: every step it took was the server's (the dashboard saw them
    // all), one unleased command (the control's), none rejected.
    let counters = setup::stop_rig(&mut rig_a);
    assert_eq!(
        counters["unleased"], 1,
        "commands without the lease that reached rig-a: {counters}"
    );
    assert_eq!(counters["rejected"], 0, "{counters}");
    assert_eq!(
        counters["steps"], watcher["samples"],
        "rig-a's steps vs the samples it published: {counters}"
    );
    assert_eq!(
        counters["steps"].as_u64().unwrap(),
        2 * 9300,
        "two runs of bifurcation-open, 31 loads x 300 steps each: {counters}"
    );

    // (b') Liveliness: with rig-a gone, a rig agent calling itself rig-a under rig-b's
    // certificate never makes rig-a appear ...
    let gone = setup::rig_state(&lab, &config, "rig-a", false, 10.0);
    assert_eq!(gone["reached"], true, "rig-a still listed after it stopped: {gone}");
    let rogue_cert = [
        "--zenoh-tls-cert",
        "pki/rig/rig-b.crt",
        "--zenoh-tls-key",
        "pki/rig/rig-b.key",
    ];
    let mut fake_a = rogue_rig(&lab, &config, "rig-a", &rogue_cert);
    let never = setup::rig_state(&lab, &config, "rig-a", true, 5.0);
    assert_eq!(never["reached"], false, "the server saw the impostor rig-a: {never}");
    // ... while the same agent under its own id appears (the control).
    rig_b.terminate(Duration::from_secs(20));
    let gone_b = setup::rig_state(&lab, &config, "rig-b", false, 10.0);
    assert_eq!(gone_b["reached"], true, "{gone_b}");
    let mut own_b = rogue_rig(&lab, &config, "rig-b", &rogue_cert);
    let back = setup::rig_state(&lab, &config, "rig-b", true, 30.0);
    assert_eq!(
        back["reached"], true,
        "control: rig-b's certificate serves rig-b: {back}"
    );
    fake_a.terminate(Duration::from_secs(10));
    own_b.terminate(Duration::from_secs(10));
    assert!(server.running(), "the server ran throughout\n{}", server.tail());
    // The router denied the rogue's declarations without an error of its own in the log
    // (zenoh's bookkeeping of the undeclarations it never accepted logged five ERRORs per
    // denied node; src/cli/logging.rs).
    let log = router.tail();
    assert!(
        !log.lines()
            .any(|l| l.contains("\"level\":\"ERROR\"") || l.contains(" ERROR ")),
        "the router logged errors for the denied nodes:\n{log}"
    );
}

/// `pamrc rig sim --id ID` on the rogue host with the certificate flags `cert`.
fn rogue_rig(lab: &Lab, config: &ConfigDir, id: &str, cert: &[&str]) -> crate::proc::Proc {
    let mut args = vec![
        "rig",
        "sim",
        "--id",
        id,
        "--zenoh-mode",
        "client",
        "--connect",
        ROUTER,
        "--zenoh-tls-ca",
        "pki/ca.crt",
    ];
    args.extend_from_slice(cert);
    let mut cmd = lab.command("rogue", setup::pamrc(), &args);
    cmd.current_dir(config.path());
    let p = crate::proc::Proc::spawn(&format!("rogue rig {id}"), cmd);
    p.expect_line(setup::START, |_, l| l.contains("pamrc rig sim: serving"));
    p
}

/// An arm's muscles are two rigs under one id (`arm-1/flexor`, `arm-1/extensor`), served by
/// one process under one certificate (`rig:arm-1`): the access control of that certificate
/// covers both, so an arm runs on the secure lab network.
#[test]
fn an_arm_runs_on_the_secure_lab_network_under_its_one_certificate() {
    crate::lab_or_skip!();
    let lab = Lab::new(["router", "server", "rig-a", "client"].map(HostSpec::from)).expect("lab");
    let config = ConfigDir::new();
    let data = tempfile::tempdir().unwrap();
    let _router = setup::start_router(&lab, &config);
    let _arm = setup::start_rig_sim(&lab, &config, "rig-a", "arm-1", &["--arm", "antagonistic"]);
    let _server = setup::start_server(&lab, &config, data.path());
    for rig in ["arm-1/flexor", "arm-1/extensor"] {
        let s = setup::rig_state(&lab, &config, rig, true, 30.0);
        assert_eq!(s["reached"], true, "{rig} never appeared on the server: {s}");
    }
    let run = setup::run_probe(
        &lab,
        &config,
        "client",
        json!({"kind": "session-run", "server": SERVER, "rigs": ["arm-1/flexor", "arm-1/extensor"], "steps": 200, "delete": true}),
        Duration::from_secs(300),
    );
    assert_eq!(run["steps"], 200, "a session on both muscles of the arm: {run}");
}
