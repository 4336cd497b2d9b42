//! `pamrc serve --config deploy/serve.toml` starts with the documented sample: in its own
//! host, from the lab's configuration directory, it reaches the router over mutual TLS
//! with the certificate the sample names, and logs JSON lines; a flag overrides a key.

use serde_json::json;

use crate::netns::{HostSpec, Lab};
use crate::proc::{Proc, Stream};
use crate::setup::{self, ConfigDir};

#[test]
fn serve_starts_from_the_documented_sample() {
    crate::lab_or_skip!();
    let lab = Lab::new(["router", "server", "rig-a", "client"].map(HostSpec::from)).expect("lab");
    let config = ConfigDir::new();
    let data = tempfile::tempdir().unwrap();
    let _router = setup::start_router(&lab, &config);
    let _rig = setup::start_rig_sim(&lab, &config, "rig-a", "rig-a", &[]);
    // Exactly the sample: the file from deploy/, only the data directory on the command
    // line (the sample's /var/lib/pamrc is the service's; a flag overrides its key).
    let sample = setup::repo().join("deploy/serve.toml");
    // The sample listens on 0.0.0.0: the server requires API keys (deploy/README.md, the
    // first user key), so the lab's first key is made as the README says.
    setup::add_probe_key(&config, data.path());
    let data_dir = data.path().to_str().unwrap();
    let mut cmd = lab.command(
        "server",
        setup::pamrc(),
        &["serve", "--config", sample.to_str().unwrap(), "--data-dir", data_dir],
    );
    cmd.current_dir(config.path()).env("PAMRC_LOG", "info");
    let server = Proc::spawn("pamrc serve --config deploy/serve.toml", cmd);
    // Ready, on the sample's gRPC address, and its log line of the rig (JSON, as the
    // sample's log-format says); either may come first (the rig may be found before the
    // listener is up), and lines are read once, so both are waited for together.
    let (mut ready, mut log) = (None, None);
    while ready.is_none() || log.is_none() {
        let line = server.expect_line(setup::START, |s, l| {
            (s == Stream::Out && l.starts_with("pamrc serve listening on"))
                || (s == Stream::Err && l.contains("rig appeared"))
        });
        if line.starts_with("pamrc serve listening on") {
            ready = Some(line);
        } else {
            log = Some(line);
        }
    }
    let (ready, log) = (ready.unwrap_or_default(), log.unwrap_or_default());
    assert!(ready.contains("0.0.0.0:50051"), "{ready}");
    // It sees the rig through the router: zenoh client, TLS, the server's certificate.
    let s = setup::rig_state(&lab, &config, "rig-a", true, 30.0);
    assert_eq!(s["reached"], true, "the sample's server never saw rig-a: {s}");
    let v: serde_json::Value = serde_json::from_str(&log).unwrap_or_else(|e| panic!("not a JSON log line: {log}: {e}"));
    assert_eq!(v["level"], "INFO", "{v}");
    assert_eq!(v["rig"], "rig-a", "{v}");
    assert!(v["timestamp"].is_string() && v["message"].is_string(), "{v}");
    // The data directory is the flag's, not the sample's.
    let run = setup::run_probe(
        &lab,
        &config,
        "client",
        json!({"kind": "session-run", "server": setup::SERVER, "rigs": ["rig-a"], "steps": 20}),
        std::time::Duration::from_secs(60),
    );
    assert_eq!(run["steps"], 20, "{run}");
    assert!(
        data.path().read_dir().unwrap().next().is_some(),
        "nothing under --data-dir"
    );
}
