//! `deploy/`'s server configuration and service files: `serve.toml` names every flag of
//! `pamrc serve`, `--config` reads keys under the flags and names what it refuses, and the
//! systemd units pass `systemd-analyze verify` (where systemd is installed).

use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::Duration;

use super::util::{pamrc, run};

fn repo(path: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join(path)
}

/// The long flags of `pamrc serve`, from its help.
fn serve_flags() -> Vec<String> {
    let out = run(&["serve", "--help"]);
    assert!(out.status.success());
    let help = String::from_utf8_lossy(&out.stdout);
    // The flags clap lists, one per line (`  -x, --flag <V>` or `      --flag`); not a
    // `--word` that a flag's help text happens to mention.
    let re = regex::Regex::new(r"(?m)^\s+(?:-[A-Za-z0-9], )?--([a-z0-9][a-z0-9-]*)").unwrap();
    let mut flags: Vec<String> = re
        .captures_iter(&help)
        .map(|c| c[1].to_string())
        .filter(|f| !matches!(f.as_str(), "help" | "version" | "config"))
        .collect();
    flags.sort();
    flags.dedup();
    flags
}

#[test]
fn serve_toml_documents_every_flag_of_serve() {
    let sample = std::fs::read_to_string(repo("deploy/serve.toml")).unwrap();
    let flags = serve_flags();
    assert!(flags.len() > 10, "{flags:?}");
    let missing: Vec<&String> = flags
        .iter()
        .filter(|f| {
            !sample.lines().any(|l| {
                let l = l.trim_start_matches('#').trim_start();
                l.strip_prefix(f.as_str())
                    .is_some_and(|rest| rest.trim_start().starts_with('='))
            })
        })
        .collect();
    assert!(missing.is_empty(), "deploy/serve.toml does not document {missing:?}");
    // And the sample is valid TOML whose keys the server accepts (what it starts with is
    // tested across hosts in tests/lab/serve_config.rs).
    let table: toml::Table = sample.parse().unwrap();
    for key in table.keys() {
        assert!(flags.contains(key), "serve.toml key {key} is not a flag");
    }
}

fn one_line_error(args: &[&str]) -> String {
    let out = run(args);
    assert_eq!(out.status.code(), Some(1), "{args:?} must fail");
    let err = String::from_utf8_lossy(&out.stderr).to_string();
    assert_eq!(err.trim().lines().count(), 1, "{args:?}: one line, got {err}");
    err
}

#[test]
fn serve_config_names_what_it_refuses() {
    let dir = tempfile::tempdir().unwrap();
    let file = |name: &str, text: &str| {
        let p = dir.path().join(name);
        std::fs::write(&p, text).unwrap();
        p.to_str().unwrap().to_string()
    };
    let e = one_line_error(&["serve", "--config", &file("a.toml", "colour = 1\n")]);
    assert!(
        e.contains("unknown key `colour`") && e.contains("grpc") && e.contains("zenoh-tls-ca"),
        "{e}"
    );
    let e = one_line_error(&["serve", "--config", &file("b.toml", "sim_seed = 1\n")]);
    assert!(e.contains("did you mean `sim-seed`"), "{e}");
    let e = one_line_error(&["serve", "--config", &file("c.toml", "sim = \"two\"\n")]);
    assert!(e.contains("c.toml") && e.contains("two") && e.contains("--sim"), "{e}");
    let e = one_line_error(&["serve", "--config", &file("d.toml", "grpc = [\n")]);
    assert!(e.contains("not valid TOML"), "{e}");
    let e = one_line_error(&["serve", "--config", "/nonexistent/serve.toml"]);
    assert!(e.contains("cannot read /nonexistent/serve.toml"), "{e}");
    // TLS flags that cannot work are named before anything starts.
    let e = one_line_error(&[
        "serve",
        "--grpc",
        "127.0.0.1:0",
        "--zenoh-connect",
        "tls/127.0.0.1:9",
        "--zenoh-mode",
        "client",
    ]);
    assert!(e.contains("--zenoh-tls-ca"), "{e}");
    let e = one_line_error(&["serve", "--grpc", "127.0.0.1:0", "--zenoh-tls-cert", "x.crt"]);
    assert!(e.contains("--zenoh-tls-key"), "{e}");
}

/// Starts `pamrc serve args`, returns its ready line.
fn ready_line(args: &[&str]) -> String {
    let mut child = pamrc()
        .args(args)
        .stdout(Stdio::piped())
        .stderr(Stdio::inherit())
        .spawn()
        .unwrap();
    let stdout = child.stdout.take().unwrap();
    let (tx, rx) = std::sync::mpsc::channel();
    std::thread::spawn(move || {
        if let Some(Ok(line)) = BufReader::new(stdout).lines().next() {
            let _ = tx.send(line);
        }
    });
    let line = rx.recv_timeout(Duration::from_secs(60));
    let _ = child.kill();
    let _ = child.wait();
    line.expect("the server printed its ready line")
}

#[test]
fn serve_config_keys_stand_under_the_flags() {
    let dir = tempfile::tempdir().unwrap();
    let data = dir.path().join("data");
    let config = dir.path().join("serve.toml");
    std::fs::write(
        &config,
        format!(
            "grpc = \"127.0.0.1:0\"\nsim = 1\nsim-seed = 3\ndata-dir = {:?}\nlog-format = \"json\"\n",
            data.to_str().unwrap()
        ),
    )
    .unwrap();
    let c = config.to_str().unwrap();
    let line = ready_line(&["serve", "--config", c]);
    // "pamrc serve listening on ADDR (rigs: ...; auth: ...; plaintext|TLS)"
    assert!(line.contains("127.0.0.1:") && line.contains("(rigs: sim-0;"), "{line}");
    assert!(data.exists(), "the file's data-dir was used");
    let line = ready_line(&["serve", "--config", c, "--sim", "2"]);
    assert!(
        line.contains("(rigs: sim-0, sim-1;"),
        "the flag overrides the key: {line}"
    );
}

/// `program` from PATH, as an absolute path.
fn which(program: &str) -> Option<PathBuf> {
    std::env::var_os("PATH")?
        .to_str()?
        .split(':')
        .map(|d| Path::new(d).join(program))
        .find(|p| p.is_file())
}

#[test]
fn systemd_units_pass_systemd_analyze_verify() {
    let Some(analyze) = which("systemd-analyze") else {
        eprintln!("SKIPPED: systemd-analyze is not installed");
        return;
    };
    let python = which("python3").expect("python3 on PATH");
    let dir = tempfile::tempdir().unwrap();
    let mut units = Vec::new();
    for entry in std::fs::read_dir(repo("deploy/systemd")).unwrap() {
        let path = entry.unwrap().path();
        let name = path.file_name().unwrap().to_str().unwrap().to_string();
        // The install paths the units name, replaced by what exists here (verify checks
        // that the programs are executable).
        let text = std::fs::read_to_string(&path)
            .unwrap()
            .replace("/usr/local/bin/pamrc", env!("CARGO_BIN_EXE_pamrc"))
            .replace("/opt/pamrc/venv/bin/python", python.to_str().unwrap());
        std::fs::write(dir.path().join(&name), &text).unwrap();
        if let Some(template) = name.strip_suffix("@.service") {
            let instance = format!("{template}@rig-a.service");
            std::fs::write(dir.path().join(&instance), &text).unwrap();
            units.push(instance);
        }
        units.push(name);
    }
    units.sort();
    assert_eq!(units.len(), 6, "{units:?}");
    for unit in &units {
        let out = Command::new(&analyze)
            .arg("verify")
            .arg(dir.path().join(unit))
            .output()
            .unwrap();
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(
            out.status.success() && err.trim().is_empty(),
            "systemd-analyze verify {unit}: {}\n{err}",
            out.status
        );
    }
}

#[test]
fn every_unit_raises_the_open_file_limit() {
    // systemd's default soft limit (1,024) is what one slowloris peer exhausted.
    for entry in std::fs::read_dir(repo("deploy/systemd")).unwrap() {
        let path = entry.unwrap().path();
        let text = std::fs::read_to_string(&path).unwrap();
        let line = text.lines().find(|l| l.starts_with("LimitNOFILE="));
        let n: u64 = line
            .and_then(|l| l["LimitNOFILE=".len()..].trim().parse().ok())
            .unwrap_or_else(|| panic!("{} sets no numeric LimitNOFILE", path.display()));
        assert!(n >= 8192, "{}: LimitNOFILE={n}", path.display());
    }
}

#[test]
fn certs_acl_write_puts_the_generated_block_into_the_router_profile_and_keeps_the_rest() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let in_dir = |args: &[&str]| {
        let out = pamrc().current_dir(d).args(args).output().unwrap();
        assert!(
            out.status.success(),
            "{args:?}: {}",
            String::from_utf8_lossy(&out.stderr)
        );
        String::from_utf8_lossy(&out.stdout).to_string()
    };
    // The example lab of deploy/README.md.
    in_dir(&["certs", "init", "pki"]);
    for (name, role) in [
        ("rig-a", "rig"),
        ("rig-b", "rig"),
        ("lab-server", "server"),
        ("dashboard", "observer"),
    ] {
        in_dir(&["certs", "issue", "pki", name, "--role", role]);
    }
    let shipped = std::fs::read_to_string(repo("deploy/zenoh-lab-secure-router.json5")).unwrap();
    // A profile whose block is stale: an empty one.
    let start = shipped.find("access_control:").unwrap();
    let profile = d.join("router.json5");
    let stale = format!("{}access_control: {{}},\n}}\n", &shipped[..start]);
    std::fs::write(&profile, &stale).unwrap();
    let said = in_dir(&["certs", "acl", "pki", "--write", "router.json5"]);
    assert!(
        said.contains("restart the router") && said.contains("rig-a, rig-b"),
        "{said}"
    );
    let written = std::fs::read_to_string(&profile).unwrap();
    assert_eq!(
        &written[..start],
        &shipped[..start],
        "the text before the block is kept"
    );
    // Through zenoh's parser: what the shipped profile (for this same lab) holds.
    let read = |p: &Path| {
        let c = pamrc_rig::session::config_from_file(p).unwrap();
        serde_json::from_str::<serde_json::Value>(&c.get_json("access_control").unwrap()).unwrap()
    };
    assert_eq!(read(&profile), read(&repo("deploy/zenoh-lab-secure-router.json5")));
    // Idempotent, and a file without a block is refused with what to add.
    in_dir(&["certs", "acl", "pki", "--write", "router.json5"]);
    assert_eq!(std::fs::read_to_string(&profile).unwrap(), written);
    std::fs::write(d.join("bare.json5"), "{ mode: \"router\" }\n").unwrap();
    let out = pamrc()
        .current_dir(d)
        .args(["certs", "acl", "pki", "--write", "bare.json5"])
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        !out.status.success() && err.contains("add `access_control: {}"),
        "{err}"
    );
}
