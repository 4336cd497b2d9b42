//! Replays a stream of states and targets through pamrc's online RLS, for comparisons with
//! other implementations (`clients/python/tests/test_reservoirpy_rls.py`,
//! `benches/online_reservoirpy.py`).
//!
//! ```text
//! online_replay --states X.f64 --targets Y.f64 --dim D --outputs K [--alpha A]
//!     [--forgetting L] [--intercept joint|error_mean|fixed] [--repeat R] [--out OUT.f64]
//! ```
//! X and Y are raw little-endian f64, row-major (steps x D, steps x K). From zero weights
//! and P₀ = I/α, every step updates the readout once. OUT (f64, little-endian) holds per step
//! the a-priori outputs ŷ_n = W_{n−1}x_n + b_{n−1} (K values) and ReservoirPy's `partial_fit`
//! output W_n x_n + b_{n−1} (K values), then the final K x D weights and K intercepts.
//! Standard output: one JSON line with the time per update (the update and the second output
//! of each step, as ReservoirPy's `partial_fit` computes both), best and median of R passes.

use std::process::ExitCode;
use std::time::Instant;

use pamrc_core::reservoir::{Intercept, Learner, OnlineLearner, Readout, RlsParams};

struct Args {
    states: String,
    targets: String,
    dim: usize,
    outputs: usize,
    alpha: f64,
    forgetting: f64,
    intercept: Intercept,
    repeat: usize,
    out: Option<String>,
}

fn parse() -> Result<Args, String> {
    let mut a = Args {
        states: String::new(),
        targets: String::new(),
        dim: 0,
        outputs: 0,
        alpha: 1e-6,
        forgetting: 1.0,
        intercept: Intercept::ErrorMean,
        repeat: 1,
        out: None,
    };
    let mut it = std::env::args().skip(1);
    while let Some(flag) = it.next() {
        let mut value = || it.next().ok_or_else(|| format!("{flag} needs a value"));
        let num = |v: String| v.parse::<f64>().map_err(|e| format!("{flag}: {e}"));
        let int = |v: String| v.parse::<usize>().map_err(|e| format!("{flag}: {e}"));
        match flag.as_str() {
            "--states" => a.states = value()?,
            "--targets" => a.targets = value()?,
            "--dim" => a.dim = int(value()?)?,
            "--outputs" => a.outputs = int(value()?)?,
            "--alpha" => a.alpha = num(value()?)?,
            "--forgetting" => a.forgetting = num(value()?)?,
            "--repeat" => a.repeat = int(value()?)?.max(1),
            "--out" => a.out = Some(value()?),
            "--intercept" => {
                a.intercept = match value()?.as_str() {
                    "joint" => Intercept::Joint,
                    "error_mean" => Intercept::ErrorMean,
                    "fixed" => Intercept::Fixed,
                    other => return Err(format!("--intercept {other}: use joint, error_mean or fixed")),
                }
            }
            other => return Err(format!("unknown flag {other}")),
        }
    }
    if a.states.is_empty() || a.targets.is_empty() || a.dim == 0 || a.outputs == 0 {
        return Err("give --states, --targets, --dim and --outputs".into());
    }
    Ok(a)
}

fn read_f64(path: &str) -> Result<Vec<f64>, String> {
    let bytes = std::fs::read(path).map_err(|e| format!("{path}: {e}"))?;
    if bytes.len() % 8 != 0 {
        return Err(format!("{path}: {} bytes is not a whole number of f64", bytes.len()));
    }
    Ok(bytes
        .chunks_exact(8)
        .map(|c| f64::from_le_bytes([c[0], c[1], c[2], c[3], c[4], c[5], c[6], c[7]]))
        .collect())
}

/// One pass over the stream; fills `out` (per step: prior K, post K) when given.
fn pass(a: &Args, xs: &[f64], ys: &[f64], mut out: Option<&mut Vec<f64>>) -> Result<Readout, String> {
    let (d, k) = (a.dim, a.outputs);
    let learner = Learner::Rls(RlsParams {
        forgetting_factor: a.forgetting,
        alpha: a.alpha,
        intercept: a.intercept,
    });
    let mut l = OnlineLearner::new(learner, d, k).map_err(|e| e.to_string())?;
    let mut r = Readout::from_weights(d, vec![0.0; d * k], vec![0.0; k]).map_err(|e| e.to_string())?;
    let mut bias_before = vec![0.0; k];
    let mut sink = 0.0;
    for (x, y) in xs.chunks_exact(d).zip(ys.chunks_exact(k)) {
        if let Some(out) = out.as_deref_mut() {
            for c in 0..k {
                out.push(r.predict_output(x, c));
            }
        }
        bias_before.copy_from_slice(&r.bias);
        l.update(&mut r, x, y).map_err(|e| e.to_string())?;
        // ReservoirPy's partial_fit output: the new weights, the intercept before its update.
        for (c, before) in bias_before.iter().enumerate() {
            let v = r.predict_output(x, c) - r.bias[c] + before;
            match out.as_deref_mut() {
                Some(out) => out.push(v),
                None => sink += v,
            }
        }
    }
    std::hint::black_box(sink);
    Ok(r)
}

fn run() -> Result<(), String> {
    let a = parse()?;
    let xs = read_f64(&a.states)?;
    let ys = read_f64(&a.targets)?;
    let steps = xs.len() / a.dim;
    if xs.len() != steps * a.dim || ys.len() != steps * a.outputs {
        return Err(format!(
            "{} states and {} targets do not make whole rows of {} and {}",
            xs.len(),
            ys.len(),
            a.dim,
            a.outputs
        ));
    }
    // The outputs, once, untimed.
    let mut out = Vec::with_capacity(steps * 2 * a.outputs + a.dim * a.outputs + a.outputs);
    let r = pass(&a, &xs, &ys, Some(&mut out))?;
    out.extend_from_slice(&r.weights);
    out.extend_from_slice(&r.bias);
    if let Some(path) = &a.out {
        let bytes: Vec<u8> = out.iter().flat_map(|v| v.to_le_bytes()).collect();
        std::fs::write(path, bytes).map_err(|e| format!("{path}: {e}"))?;
    }
    let mut times = Vec::with_capacity(a.repeat);
    for _ in 0..a.repeat {
        let t = Instant::now();
        std::hint::black_box(pass(&a, &xs, &ys, None)?);
        times.push(t.elapsed().as_secs_f64() * 1e9 / steps.max(1) as f64);
    }
    times.sort_by(f64::total_cmp);
    println!(
        "{{\"steps\": {steps}, \"dim\": {}, \"outputs\": {}, \"repeat\": {}, \"ns_per_update_best\": {}, \"ns_per_update_median\": {}}}",
        a.dim,
        a.outputs,
        a.repeat,
        times[0],
        times[times.len() / 2]
    );
    Ok(())
}

fn main() -> ExitCode {
    match run() {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("online_replay: {e}");
            ExitCode::FAILURE
        }
    }
}
