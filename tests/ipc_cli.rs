//! `pamrc ipc` end to end: the real binary on .npy files written to a temp dir.
#![allow(clippy::unwrap_used, missing_docs)]

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use npyz::WriterBuilder;
use pamrc_core::pam::noise;
use rand::Rng;

/// Writes `data` (stored in `order`) with `shape` as a float64 .npy file.
fn write_npy(path: &Path, shape: &[u64], data: &[f64], order: npyz::Order) {
    let file = std::fs::File::create(path).unwrap();
    let mut w = npyz::WriteOptions::new()
        .default_dtype()
        .shape(shape)
        .order(order)
        .writer(std::io::BufWriter::new(file))
        .begin_nd()
        .unwrap();
    w.extend(data.iter().copied()).unwrap();
    w.finish().unwrap();
}

fn uniform(t: usize, seed: u64) -> Vec<f64> {
    let mut rng = noise::stream(seed, "ipc/cli-test/input");
    (0..t).map(|_| rng.random_range(-1.0..=1.0)).collect()
}

/// A delay line x_n = [u_n, …, u_{n−taps+1}] in row-major (C) order.
fn delay_line_c(u: &[f64], taps: usize) -> Vec<f64> {
    let mut out = Vec::with_capacity(u.len() * taps);
    for n in 0..u.len() {
        for j in 0..taps {
            out.push(if n >= j { u[n - j] } else { 0.0 });
        }
    }
    out
}

fn run(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_pamrc"))
        .arg("ipc")
        .args(args)
        .output()
        .unwrap()
}

struct Case {
    dir: tempfile::TempDir,
}

impl Case {
    fn new() -> Self {
        Self {
            dir: tempfile::tempdir().unwrap(),
        }
    }
    fn path(&self, name: &str) -> PathBuf {
        self.dir.path().join(name)
    }
    fn p(&self, name: &str) -> String {
        self.path(name).to_string_lossy().into_owned()
    }
}

fn results(dir: &Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(dir.join("results.json")).unwrap()).unwrap()
}

/// A failed run: non-zero exit, one line `error: ...` on stderr containing `needle`.
fn assert_one_line_error(out: &Output, needle: &str) {
    assert!(!out.status.success(), "expected failure");
    let err = String::from_utf8_lossy(&out.stderr);
    let lines: Vec<&str> = err.lines().collect();
    assert_eq!(lines.len(), 1, "stderr: {err}");
    assert!(lines[0].starts_with("error: "), "stderr: {err}");
    assert!(lines[0].contains(needle), "stderr: {err}");
}

#[test]
fn delay_line_total_ten_in_c_and_fortran_order() {
    let c = Case::new();
    let t = 20_000;
    let taps = 10;
    let u = uniform(t, 1);
    let x = delay_line_c(&u, taps);
    write_npy(&c.path("x.npy"), &[t as u64, taps as u64], &x, npyz::Order::C);
    // The same matrix stored column by column.
    let mut xf = vec![0.0; t * taps];
    for n in 0..t {
        for j in 0..taps {
            xf[j * t + n] = x[n * taps + j];
        }
    }
    write_npy(&c.path("xf.npy"), &[t as u64, taps as u64], &xf, npyz::Order::Fortran);
    write_npy(&c.path("u.npy"), &[t as u64, 1], &u, npyz::Order::C);

    let out = run(&[
        "--states",
        &c.p("x.npy"),
        "--input",
        &c.p("u.npy"),
        "--out",
        &c.p("out"),
    ]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(stdout.contains("IPC total") && stdout.contains("degree 1:"), "{stdout}");
    let v = results(&c.path("out"));
    let total = v["total"].as_f64().unwrap();
    assert!((total - 10.0).abs() < 0.05, "total {total}");
    assert!((v["by_degree"]["1"].as_f64().unwrap() - 10.0).abs() < 0.05);
    assert_eq!(v["rank"], 10);
    assert_eq!(v["n_bases"], 31 + 136 + 286);
    assert_eq!(v["components"].as_array().unwrap().len(), 453);
    assert_eq!(v["threshold"]["method"], "surrogate");
    assert!(v["elapsed_s"].as_f64().unwrap() > 0.0);
    assert!(v["by_delay"]["30"].is_f64());

    let out = run(&[
        "--states",
        &c.p("xf.npy"),
        "--input",
        &c.p("u.npy"),
        "--out",
        &c.p("outf"),
    ]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let vf = results(&c.path("outf"));
    assert_eq!(v["components"], vf["components"]);
    assert_eq!(v["total"], vf["total"]);
}

#[test]
fn options_chi2_none_gaussian_range_and_one_d_input() {
    let c = Case::new();
    let t = 5000;
    // Input uniform on [0.1, 0.5] (u = 0.2ζ + 0.3, spec 3), states a 3-tap delay line of it.
    let u: Vec<f64> = uniform(t, 2).iter().map(|z| 0.2 * z + 0.3).collect();
    let x = delay_line_c(&u, 3);
    write_npy(&c.path("x.npy"), &[t as u64, 3], &x, npyz::Order::C);
    write_npy(&c.path("u.npy"), &[t as u64], &u, npyz::Order::C);
    let common = ["--states", &c.p("x.npy"), "--input", &c.p("u.npy")];

    // Out of the default range [-1, 1]? No: within it, but the declared range matters.
    let out = run(&[
        &common[..],
        &["--input-range", "0.1:0.5", "--threshold", "chi2", "--out", &c.p("a")],
    ]
    .concat());
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let v = results(&c.path("a"));
    assert_eq!(v["threshold"]["method"], "chi2");
    assert!(v["threshold"]["theta"].as_f64().unwrap() > 0.0);
    assert!((v["total"].as_f64().unwrap() - 3.0).abs() < 0.05);

    let out = run(&[
        &common[..],
        &[
            "--input-range",
            "0.1:0.5",
            "--threshold",
            "none",
            "--max-degree",
            "2",
            "--max-delay",
            "1:5,2:2",
            "--washout",
            "100",
            "--out",
            &c.p("b"),
        ],
    ]
    .concat());
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let v = results(&c.path("b"));
    assert_eq!(v["threshold"], serde_json::json!({"method": "none"}));
    assert_eq!(v["n_bases"], 6 + 3 + 3);

    // Gaussian declared for this uniform input: refused, its fourth moment gives it away.
    let out = run(&[&common[..], &["--distribution", "gaussian", "--out", &c.p("c")]].concat());
    assert_one_line_error(&out, "not an i.i.d. sample of the declared Gaussian law");
    // With the check off (mean and std estimated): runs, thresholds, reports.
    let out = run(&[
        &common[..],
        &[
            "--distribution",
            "gaussian",
            "--no-input-check",
            "--surrogates",
            "20",
            "--out",
            &c.p("c"),
        ],
    ]
    .concat());
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let v = results(&c.path("c"));
    assert_eq!(v["threshold"]["surrogates"], 20);
    // A linear readout of u_n captures P̃₁ whatever the law: 3 delays, capacity 1 each.
    assert!((v["by_degree"]["1"].as_f64().unwrap() - 3.0).abs() < 0.05);

    // Declared range that the data leave.
    let out = run(&[&common[..], &["--input-range", "0.2:0.4", "--out", &c.p("d")]].concat());
    assert_one_line_error(&out, "outside the declared uniform range");
    let out = run(&[
        &common[..],
        &["--input-range", "0.1:0.5", "--input-mean", "0", "--out", &c.p("d")],
    ]
    .concat());
    assert_one_line_error(&out, "--input-mean");
}

#[test]
fn errors_exit_non_zero_with_one_line() {
    let c = Case::new();
    let t = 400;
    let u = uniform(t, 3);
    let x = delay_line_c(&u, 4);
    write_npy(&c.path("x.npy"), &[t as u64, 4], &x, npyz::Order::C);
    write_npy(&c.path("u.npy"), &[t as u64], &u, npyz::Order::C);
    write_npy(&c.path("short.npy"), &[t as u64 - 1], &u[1..], npyz::Order::C);
    let mut bad = x.clone();
    bad[37 * 4 + 2] = f64::NAN;
    write_npy(&c.path("nan.npy"), &[t as u64, 4], &bad, npyz::Order::C);
    let wide: Vec<f64> = (0..20 * 30).map(|i| (i as f64 * 0.1).sin()).collect();
    write_npy(&c.path("wide.npy"), &[20, 30], &wide, npyz::Order::C);
    write_npy(&c.path("u20.npy"), &[20], &u[..20], npyz::Order::C);
    let out_dir = c.p("out");

    let out = run(&[
        "--states",
        &c.p("x.npy"),
        "--input",
        &c.p("short.npy"),
        "--out",
        &out_dir,
    ]);
    assert_one_line_error(&out, "400 rows but the input has 399 samples");
    let out = run(&["--states", &c.p("nan.npy"), "--input", &c.p("u.npy"), "--out", &out_dir]);
    assert_one_line_error(&out, "row 37, column 2");
    let out = run(&[
        "--states",
        &c.p("x.npy"),
        "--input",
        &c.p("u.npy"),
        "--washout",
        "400",
        "--out",
        &out_dir,
    ]);
    assert_one_line_error(&out, "washout 400");
    let out = run(&[
        "--states",
        &c.p("wide.npy"),
        "--input",
        &c.p("u20.npy"),
        "--max-degree",
        "1",
        "--max-delay",
        "1:2",
        "--out",
        &out_dir,
    ]);
    assert_one_line_error(&out, "30 state variables but only 20 samples");
    let out = run(&[
        "--states",
        &c.p("x.npy"),
        "--input",
        &c.p("u.npy"),
        "--max-degree",
        "7",
        "--out",
        &out_dir,
    ]);
    assert_one_line_error(&out, "no entry for degree 6");
    let out = run(&[
        "--states",
        &c.p("missing.npy"),
        "--input",
        &c.p("u.npy"),
        "--out",
        &out_dir,
    ]);
    assert_one_line_error(&out, "cannot open --states");
    let out = run(&["--states", &c.p("u.npy"), "--input", &c.p("x.npy"), "--out", &out_dir]);
    assert_one_line_error(&out, "--input must have shape");
    // Nothing was written by any failed run.
    assert!(!c.path("out").join("results.json").exists());
}

#[test]
fn rejects_non_float64_arrays() {
    let c = Case::new();
    let file = std::fs::File::create(c.path("i.npy")).unwrap();
    let mut w = npyz::WriteOptions::new()
        .default_dtype()
        .shape(&[10, 2])
        .writer(std::io::BufWriter::new(file))
        .begin_nd()
        .unwrap();
    w.extend(0..20i64).unwrap();
    w.finish().unwrap();
    write_npy(&c.path("u.npy"), &[10], &uniform(10, 4), npyz::Order::C);
    let out = run(&["--states", &c.p("i.npy"), "--input", &c.p("u.npy"), "--out", &c.p("o")]);
    assert_one_line_error(&out, "must be float64");
}
