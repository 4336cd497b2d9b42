//! The lab as `deploy/` describes it: a configuration directory like `/etc/pamrc` (the lab
//! profile, `serve.toml`, `pki/` made by `pamrc certs`), and the processes started with the
//! very command lines of the systemd units in `deploy/systemd/` (their `ExecStart`, with
//! `%i`, `${PAMRC_ROUTER}` and the install paths filled in), each in its own namespace.

use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::Duration;

use serde_json::{json, Value};

use super::netns::Lab;
use super::probe;
use super::proc::{Proc, Stream};

/// How long a process may take to come up on a loaded machine.
pub const START: Duration = Duration::from_secs(60);
/// The router's endpoint, as the units and serve.toml name it.
pub const ROUTER: &str = "tls/router.lab:7447";
/// The server's gRPC address from inside the lab (serve.toml listens on 0.0.0.0:50051).
pub const SERVER: &str = "server.lab:50051";

/// The repository root.
pub fn repo() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

/// The `pamrc` binary under test.
pub fn pamrc() -> &'static str {
    env!("CARGO_BIN_EXE_pamrc")
}

/// Runs `pamrc args` in `dir` (on the machine itself: certificate and key work needs no
/// network); its standard output.
fn pamrc_in(dir: &Path, args: &[&str]) -> String {
    let out = Command::new(pamrc())
        .args(args)
        .current_dir(dir)
        .output()
        .expect("pamrc runs");
    assert!(
        out.status.success(),
        "pamrc {args:?} failed:\n{}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8_lossy(&out.stdout).into_owned()
}

/// File of the configuration directory holding the probes' API key (principal lab-probe).
pub const PROBE_KEY_FILE: &str = "lab-probe.key";

/// Creates the admin key of principal `lab-probe` in the server's data directory `data`
/// (`pamrc keys add`, as deploy/README.md's first user key) and leaves it in `config` for
/// the probes: the sample's server listens on 0.0.0.0 and so requires keys.
pub fn add_probe_key(config: &ConfigDir, data: &Path) {
    let data = data.to_str().expect("utf-8 path");
    let key = pamrc_in(
        config.path(),
        &["keys", "add", "lab-probe", "--role", "admin", "--data-dir", data],
    );
    std::fs::write(config.path().join(PROBE_KEY_FILE), key.trim()).expect("write the probe key");
}

/// The probes' API key that [`add_probe_key`] left in `config`.
pub fn probe_key(config: &ConfigDir) -> String {
    std::fs::read_to_string(config.path().join(PROBE_KEY_FILE))
        .expect("the probe key (setup::add_probe_key runs before the server starts)")
        .trim()
        .to_string()
}

/// The lab's configuration directory: `deploy/`'s files and a PKI with the names of the
/// lab profile (router lab-router for router.lab, server lab-server, rigs rig-a and rig-b,
/// observer dashboard) and an arm `arm-1`, the profile's access control written for them,
/// plus a foreign CA with a rig-a certificate of its own.
pub struct ConfigDir {
    /// The directory (like /etc/pamrc).
    pub dir: tempfile::TempDir,
}

impl ConfigDir {
    /// Creates it.
    pub fn new() -> Self {
        let dir = tempfile::tempdir().expect("temp dir");
        let p = dir.path();
        for f in ["zenoh-lab-secure-router.json5", "serve.toml"] {
            std::fs::copy(repo().join("deploy").join(f), p.join(f)).expect("copy deploy file");
        }
        pamrc_in(p, &["certs", "init", "pki"]);
        pamrc_in(
            p,
            &[
                "certs",
                "issue",
                "pki",
                "lab-router",
                "--role",
                "router",
                "--san",
                "router.lab",
            ],
        );
        pamrc_in(p, &["certs", "issue", "pki", "lab-server", "--role", "server"]);
        for rig in ["rig-a", "rig-b"] {
            pamrc_in(p, &["certs", "issue", "pki", rig, "--role", "rig"]);
        }
        pamrc_in(p, &["certs", "issue", "pki", "dashboard", "--role", "observer"]);
        // An arm served by one process under one certificate (its muscles arm-1/flexor and
        // arm-1/extensor), and the profile's access control written for every certificate
        // above, as deploy/README.md step 3 does (`pamrc certs acl pki --write`).
        pamrc_in(p, &["certs", "issue", "pki", "arm-1", "--role", "rig"]);
        pamrc_in(p, &["certs", "acl", "pki", "--write", "zenoh-lab-secure-router.json5"]);
        // Someone else's CA, with a certificate that claims to be rig-a.
        pamrc_in(p, &["certs", "init", "foreign-pki"]);
        pamrc_in(p, &["certs", "issue", "foreign-pki", "rig-a", "--role", "rig"]);
        Self { dir }
    }

    /// Its path.
    pub fn path(&self) -> &Path {
        self.dir.path()
    }

    /// The TLS fields of a probe task with `role`/`name`'s certificate.
    pub fn tls(&self, role: &str, name: &str) -> Value {
        json!({
            "ca": "pki/ca.crt",
            "cert": format!("pki/{role}/{name}.crt"),
            "key": format!("pki/{role}/{name}.key"),
        })
    }
}

/// The `ExecStart` of unit `deploy/systemd/UNIT` for `instance`, as argv: continuation
/// lines joined, `%i` and `${PAMRC_ROUTER}` substituted, and the install paths replaced by
/// the binary under test and the `python3` of PATH (the test's virtual environment).
pub fn unit_command(unit: &str, instance: &str) -> Vec<String> {
    let text = std::fs::read_to_string(repo().join("deploy/systemd").join(unit)).expect("unit file");
    let joined = text.replace("\\\n", " ");
    let line = joined
        .lines()
        .find_map(|l| l.strip_prefix("ExecStart="))
        .unwrap_or_else(|| panic!("{unit} has no ExecStart"));
    let router = joined
        .lines()
        .find_map(|l| l.strip_prefix("Environment=PAMRC_ROUTER="))
        .unwrap_or(ROUTER)
        .to_string();
    line.split_whitespace()
        .map(|w| {
            w.replace("%i", instance)
                .replace("${PAMRC_ROUTER}", &router)
                .replace("/usr/local/bin/pamrc", pamrc())
                .replace("/opt/pamrc/venv/bin/python", "python3")
        })
        .collect()
}

/// Starts unit `unit` (instance `instance`) on lab host `host`, in the configuration
/// directory (the units' WorkingDirectory=/etc/pamrc), with `extra` arguments appended.
pub fn start_unit(lab: &Lab, config: &ConfigDir, host: &str, unit: &str, instance: &str, extra: &[&str]) -> Proc {
    let argv = unit_command(unit, instance);
    let mut args: Vec<&str> = argv[1..].iter().map(String::as_str).collect();
    args.extend_from_slice(extra);
    let mut cmd = lab.command(host, &argv[0], &args);
    cmd.current_dir(config.path());
    Proc::spawn(&format!("{unit} {instance} on {host}"), cmd)
}

/// The router of the lab profile, up and listening.
pub fn start_router(lab: &Lab, config: &ConfigDir) -> Proc {
    let p = start_unit(lab, config, "router", "pamrc-router.service", "", &[]);
    p.expect_line(START, |s, l| s == Stream::Err && l.contains("running as zenoh router"));
    p
}

/// The server of `serve.toml` (the deploy sample, as is; only its data directory moved
/// into `data`), ready.
pub fn start_server(lab: &Lab, config: &ConfigDir, data: &Path) -> Proc {
    add_probe_key(config, data);
    let data = data.to_str().expect("utf-8 path").to_string();
    let p = start_unit(lab, config, "server", "pamrc-serve.service", "", &["--data-dir", &data]);
    p.expect_line(START, |s, l| {
        s == Stream::Out && l.starts_with("pamrc serve listening on")
    });
    p
}

/// A single-user `pamrc serve --sim 1` on lab host `host`, listening on its loopback (no
/// network between it and a client on the same host), data in `data`: its gRPC address.
/// The reference a lab run is compared with: its twin `sim-0` is the same model as the lab's
/// rigs, in process.
pub fn start_local_server(lab: &Lab, host: &str, data: &Path) -> (Proc, String) {
    let data = data.to_str().expect("utf-8 path");
    let cmd = lab.command(
        host,
        pamrc(),
        &["serve", "--grpc", "127.0.0.1:0", "--sim", "1", "--data-dir", data],
    );
    let p = Proc::spawn(&format!("pamrc serve --sim 1 on {host}"), cmd);
    let line = p.expect_line(START, |s, l| {
        s == Stream::Out && l.starts_with("pamrc serve listening on")
    });
    let addr = line
        .strip_prefix("pamrc serve listening on ")
        .and_then(|rest| rest.split_whitespace().next())
        .unwrap_or_else(|| panic!("unexpected first line: {line}"))
        .to_string();
    (p, addr)
}

/// Simulated rig `id` (pamrc-rig-sim@ID), with `extra` arguments.
pub fn start_rig_sim(lab: &Lab, config: &ConfigDir, host: &str, id: &str, extra: &[&str]) -> Proc {
    let p = start_unit(lab, config, host, "pamrc-rig-sim@.service", id, extra);
    p.expect_line(START, |s, l| s == Stream::Err && l.contains("pamrc rig sim: serving"));
    p
}

/// The Python hardware agent `id` (pamrc-rig-agent@ID, fake plant), with `extra` arguments.
pub fn start_rig_agent(lab: &Lab, config: &ConfigDir, host: &str, id: &str, extra: &[&str]) -> Proc {
    let p = start_unit(lab, config, host, "pamrc-rig-agent@.service", id, extra);
    p.expect_line(START, |s, l| s == Stream::Err && l.contains("pamrc.rig_agent: serving"));
    p
}

/// Starts probe `task` on `host`; for long-running probes, waits for its "ready".
pub fn start_probe(lab: &Lab, config: &ConfigDir, host: &str, task: Value) -> Proc {
    let name = format!("probe {} on {host}", task["kind"]);
    let long = matches!(task["kind"].as_str(), Some("rogue" | "observer" | "server-samples"));
    let p = Proc::spawn(&name, probe::command(lab, host, config.path(), &task));
    if long {
        p.expect_line(START, |_, l| probe::parse(l).is_some_and(|v| v["ready"] == true));
    }
    p
}

/// Runs probe `task` on `host` to its report (at most `timeout`).
pub fn run_probe(lab: &Lab, config: &ConfigDir, host: &str, task: Value, timeout: Duration) -> Value {
    let mut p = start_probe(lab, config, host, task);
    let line = p.expect_line(timeout, |_, l| probe::parse(l).is_some());
    p.wait_exit(Duration::from_secs(20));
    probe::parse(&line).expect("probe JSON")
}

/// Ends a long-running probe (closes its stdin) and returns its report.
pub fn finish_probe(p: &mut Proc, timeout: Duration) -> Value {
    p.close_stdin();
    let line = p.expect_line(timeout, |_, l| {
        probe::parse(l).is_some_and(|v| v.get("ready").is_none())
    });
    p.wait_exit(Duration::from_secs(20));
    probe::parse(&line).expect("probe JSON")
}

/// Waits until the server lists `rig` online (or, `online` false, not online), at most
/// `timeout_s`; the probe's report.
pub fn rig_state(lab: &Lab, config: &ConfigDir, rig: &str, online: bool, timeout_s: f64) -> Value {
    run_probe(
        lab,
        config,
        "client",
        json!({"kind": "rig-state", "server": SERVER, "rig": rig, "online": online, "timeout_s": timeout_s}),
        Duration::from_secs_f64(timeout_s + 60.0),
    )
}

/// The counters a `pamrc rig sim` prints when it stops (SIGTERM).
pub fn stop_rig(p: &mut Proc) -> Value {
    let (ok, out) = p.terminate(Duration::from_secs(20));
    assert!(ok, "the rig did not stop cleanly\n{}", p.tail());
    let last = out.last().unwrap_or_else(|| panic!("no summary\n{}", p.tail()));
    serde_json::from_str(last).unwrap_or_else(|e| panic!("summary {last}: {e}"))
}

/// `results.json` of `pamrc experiment NAME` on lab host `host` with `args` into `out`,
/// with the wall time it took.
pub fn experiment(lab: &Lab, host: &str, name: &str, out: &Path, args: &[&str]) -> (Value, Duration) {
    let out_s = out.to_str().expect("utf-8");
    let mut all = vec!["experiment", name, "--out", out_s];
    all.extend_from_slice(args);
    let started = std::time::Instant::now();
    let output = lab
        .command(host, pamrc(), &all)
        .output()
        .expect("pamrc experiment runs");
    assert!(
        output.status.success(),
        "pamrc experiment {name} {args:?} on {host} failed:\n{}",
        String::from_utf8_lossy(&output.stderr)
    );
    let text = std::fs::read_to_string(out.join("results.json")).expect("results.json");
    (serde_json::from_str(&text).expect("results JSON"), started.elapsed())
}

/// `results.json` of the same experiment in process (no network).
pub fn in_process(name: &str, out: &Path) -> Value {
    let output = Command::new(pamrc())
        .args(["experiment", name, "--out", out.to_str().expect("utf-8")])
        .output()
        .expect("pamrc experiment runs");
    assert!(output.status.success(), "{}", String::from_utf8_lossy(&output.stderr));
    serde_json::from_str(&std::fs::read_to_string(out.join("results.json")).expect("results.json")).expect("JSON")
}

/// Keys of `results.json` that name where and how long a run was, not what it found: the
/// wall time, the rig's label, and the in-process twin's parameters and their named set (a
/// remote rig has its own, which the client does not know).
pub const CIRCUMSTANCES: [&str; 4] = ["elapsed_s", "rig", "params", "params_set"];

/// Asserts that two `results.json` are equal but for [`CIRCUMSTANCES`] (every number bit
/// for bit, as JSON keeps them).
pub fn assert_same_results(remote: &Value, local: &Value) {
    let strip = |v: &Value| {
        let mut v = v.clone();
        if let Some(o) = v.as_object_mut() {
            for k in CIRCUMSTANCES {
                o.remove(k);
            }
        }
        v
    };
    let (a, b) = (strip(remote), strip(local));
    assert!(
        a.as_object().is_some_and(|o| o.len() > 3),
        "results.json has the findings: {a}"
    );
    if a != b {
        for (k, v) in a.as_object().into_iter().flatten() {
            assert_eq!(Some(v), b.get(k), "results.json differs at {k}");
        }
        panic!("results.json differs: {a} vs {b}");
    }
}
