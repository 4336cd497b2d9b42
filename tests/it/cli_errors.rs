//! Bad input on the command line: a one-line error saying what to fix, non-zero exit, and
//! nothing half-written.

use super::util::run;

fn assert_one_line_error(args: &[&str], needle: &str) {
    let out = run(args);
    assert!(!out.status.success(), "{args:?} should fail");
    let err = String::from_utf8_lossy(&out.stderr);
    let lines: Vec<&str> = err.lines().filter(|l| !l.trim().is_empty()).collect();
    assert_eq!(lines.len(), 1, "{args:?}: expected one line, got:\n{err}");
    assert!(lines[0].starts_with("error: "), "{err}");
    assert!(lines[0].contains(needle), "{args:?}: {err} should mention {needle}");
}

fn params_file(dir: &std::path::Path, name: &str, json: &str) -> String {
    let p = dir.join(name);
    std::fs::write(&p, json).unwrap();
    p.to_str().unwrap().to_string()
}

#[test]
fn bad_parameters_and_names_fail_with_one_line() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("out");
    let out = out.to_str().unwrap();
    let cases = [
        (params_file(dir.path(), "tau.json", r#"{"tau_s": -0.1}"#), "tau_s"),
        (params_file(dir.path(), "l.json", r#"{"subsamples": 0}"#), "subsamples"),
        (
            params_file(dir.path(), "grid.json", r#"{"tau_s": 0.10005}"#),
            "multiple of dt_s",
        ),
        (
            params_file(dir.path(), "p.json", r#"{"pressure_max_mpa": -1.0}"#),
            "pressure_max_mpa",
        ),
        (
            params_file(dir.path(), "load.json", r#"{"initial_load_n": 1e6}"#),
            "initial_load_n",
        ),
        (
            params_file(dir.path(), "typo.json", r#"{"tau": 0.1}"#),
            "unknown field `tau`",
        ),
        (
            params_file(dir.path(), "p0.json", r#"{"initial_pressure_mpa": 5}"#),
            "initial_pressure_mpa",
        ),
        (
            params_file(dir.path(), "braid.json", r#"{"braid_angle_rad": 3}"#),
            "braid_angle_rad",
        ),
        (params_file(dir.path(), "dt.json", r#"{"dt_s": 1.0}"#), "dt_s"),
        (params_file(dir.path(), "array.json", "[]"), "expected a JSON object"),
        (
            params_file(dir.path(), "garbage.json", "not json"),
            "cannot read parameters file",
        ),
        (
            dir.path().join("missing.json").to_str().unwrap().to_string(),
            "cannot read parameters file",
        ),
    ];
    for (file, needle) in &cases {
        assert_one_line_error(
            &["experiment", "bifurcation-open", "--out", out, "--params", file],
            needle,
        );
    }
    assert_one_line_error(
        &["experiment", "no-such-thing", "--out", out],
        "unknown experiment `no-such-thing`",
    );
    // Flags that would be ignored are refused.
    let file = params_file(dir.path(), "ok.json", r#"{"tau_s": 0.1}"#);
    assert_one_line_error(
        &[
            "experiment",
            "bifurcation-open",
            "--out",
            out,
            "--rig",
            "zenoh:rig-1",
            "--params",
            &file,
        ],
        "--params sets the in-process twin",
    );
    assert_one_line_error(
        &[
            "experiment",
            "bifurcation-open",
            "--out",
            out,
            "--server",
            "http://127.0.0.1:9",
            "--params",
            &file,
        ],
        "--params sets the in-process twin",
    );
    assert_one_line_error(
        &[
            "experiment",
            "bifurcation-open",
            "--out",
            out,
            "--connect",
            "tcp/127.0.0.1:9",
        ],
        "(--connect, --listen, --zenoh-*) are for --rig zenoh:ID",
    );
    // Values clap checks: its error line, then its usual pointer to --help; no panic.
    for bad in ["-1", "nan", "1e30", "abc"] {
        let flag = format!("--duration-s={bad}");
        let args = ["rig", "sim", "--listen", "tcp/127.0.0.1:0", flag.as_str()];
        let out = run(&args);
        assert_eq!(out.status.code(), Some(2), "{args:?} is a usage error");
        let err = String::from_utf8_lossy(&out.stderr);
        let first = err.lines().next().unwrap_or_default();
        assert!(
            first.starts_with("error: invalid value") && first.contains("--duration-s") && first.contains("seconds"),
            "{args:?}: {err}"
        );
        assert!(!err.contains("panicked"), "{err}");
    }
    // Nothing was written for the failed runs.
    assert!(!std::path::Path::new(out).join("results.json").exists());
}

#[test]
fn experiment_list_names_every_experiment() {
    let out = run(&["experiment", "list"]);
    assert!(out.status.success());
    let text = String::from_utf8_lossy(&out.stdout);
    for name in [
        "bifurcation-open",
        "length-emulation",
        "embed-logistic",
        "bifurcation-closed-d",
        "all",
    ] {
        assert!(text.lines().any(|l| l == name), "{name} missing from:\n{text}");
    }
}

#[test]
fn every_example_answers_help_with_its_usage_and_starts_nothing() {
    // The benchmark programs of examples/ (built beside the binary by the test command's
    // build): `--help` prints the usage and exits 0 before any server or rig starts
    // (issue 28: queue_overhead ran on with `--help` and panicked on its own data).
    let bin = std::path::PathBuf::from(env!("CARGO_BIN_EXE_pamrc"));
    let examples = bin.parent().unwrap().join("examples");
    let mut names: Vec<String> = std::fs::read_dir(std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("examples"))
        .unwrap()
        .filter_map(|e| {
            let p = e.unwrap().path();
            (p.extension().is_some_and(|x| x == "rs")).then(|| p.file_stem().unwrap().to_string_lossy().into_owned())
        })
        .collect();
    names.sort();
    assert!(names.len() >= 9, "{names:?}");
    for name in names {
        let path = examples.join(&name);
        assert!(
            path.exists(),
            "{} is not built: run `cargo test --release --no-run` (tests/run-all.sh does)",
            path.display()
        );
        let out = std::process::Command::new(&path).arg("--help").output().unwrap();
        let stdout = String::from_utf8_lossy(&out.stdout);
        assert!(
            out.status.success(),
            "{name} --help: {}",
            String::from_utf8_lossy(&out.stderr)
        );
        assert!(
            stdout.starts_with("usage: ") && stdout.contains(&format!("--example {name}")),
            "{name}: {stdout}"
        );
    }
}
