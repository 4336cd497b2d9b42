//! Shared helpers: run the real binary, read results.

use std::path::Path;
use std::process::{Command, Output};

/// The `pamrc` binary built for these tests.
pub fn pamrc() -> Command {
    Command::new(env!("CARGO_BIN_EXE_pamrc"))
}

/// Runs `pamrc args...`, returning its output.
pub fn run(args: &[&str]) -> Output {
    pamrc().args(args).output().expect("the pamrc binary runs")
}

/// Runs experiment `name` with seed 7 into `dir` and returns its results.json.
pub fn experiment(name: &str, dir: &Path) -> serde_json::Value {
    let out = run(&[
        "experiment",
        name,
        "--out",
        dir.to_str().expect("utf-8 path"),
        "--seed",
        "7",
    ]);
    assert!(
        out.status.success(),
        "{name} failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    let text = std::fs::read_to_string(dir.join("results.json")).expect("results.json written");
    serde_json::from_str(&text).expect("results.json is JSON")
}

/// `v[key]` as f64, with a clear message when missing.
pub fn f64_at(v: &serde_json::Value, path: &[&str]) -> f64 {
    let mut cur = v;
    for k in path {
        cur = &cur[*k];
    }
    cur.as_f64()
        .unwrap_or_else(|| panic!("{path:?} is not a number: {cur}"))
}
