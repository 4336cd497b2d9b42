//! IPC of 20 state variables over T = 100,000 samples, degrees ≤ 5 with maximum delays
//! {1:30, 2:15, 3:10, 4:6, 5:5} (915 bases, 18 degree patterns), 200 surrogates per pattern
//! (issue 3 target: ≤ 2 s wall on the 2-core machine). Smaller T for the scaling; and the
//! 915 bases alone, without a threshold.
#![allow(clippy::unwrap_used, missing_docs)]
use std::time::Duration;

use criterion::{criterion_group, criterion_main, BenchmarkId, Criterion};
use faer::Mat;
use pamrc_core::ipc::{compute, IpcParams, ThresholdRule};
use pamrc_core::pam::noise;
use pamrc_core::reservoir::esn::Esn;
use rand::Rng;

/// The project's ESN baseline (spectral radius 1, coupling 0.9) of `n` units driven by
/// u ~ U[−1, 1] for `t` steps: x_t = tanh(0.9·W x_{t−1} + W_in u_t).
fn workload(t: usize, n: usize) -> (Mat<f64>, Vec<f64>) {
    let mut rng = noise::stream(1, "bench/ipc");
    let u: Vec<f64> = (0..t).map(|_| rng.random_range(-1.0..=1.0)).collect();
    let esn = Esn::new(n, 1).unwrap();
    let mut states = Mat::zeros(t, n);
    esn.run_batch(&u, &[0.9], |k, x| {
        for j in 0..n {
            states[(k, j)] = x[(j, 0)];
        }
    });
    (states, u)
}

fn params(threshold: ThresholdRule) -> IpcParams {
    IpcParams {
        max_degree: 5,
        threshold,
        ..IpcParams::default()
    }
}

fn ipc(c: &mut Criterion) {
    let mut group = c.benchmark_group("ipc");
    group.sample_size(10).measurement_time(Duration::from_secs(15));
    for t in [10_000usize, 100_000] {
        let (x, u) = workload(t, 20);
        group.bench_with_input(
            BenchmarkId::new("N=20 deg<=5 915 bases, 200 surrogates", t),
            &t,
            |b, _| {
                b.iter(|| std::hint::black_box(compute(x.as_ref(), &u, &params(ThresholdRule::surrogate())).unwrap()))
            },
        );
    }
    let (x, u) = workload(100_000, 20);
    group.bench_function("N=20 deg<=5 915 bases, no threshold/100000", |b| {
        b.iter(|| std::hint::black_box(compute(x.as_ref(), &u, &params(ThresholdRule::None)).unwrap()))
    });
    group.finish();
}

criterion_group!(benches, ipc);
criterion_main!(benches);
