//! IPC of 20 state variables over T = 100,000 samples, degrees ≤ 5 with maximum delays
//! {1:30, 2:15, 3:10, 4:6, 5:5} (915 bases, 18 degree patterns), 200 surrogates per pattern
//! (issue 3 target: ≤ 2 s wall on the 2-core machine). Smaller T for the scaling.
#![allow(clippy::unwrap_used, missing_docs)]
use std::time::Duration;

use criterion::{criterion_group, criterion_main, BenchmarkId, Criterion};
use faer::Mat;
use pamrc::ipc::{compute, IpcParams, ThresholdRule};
use pamrc::pam::noise;
use rand::Rng;

/// A tanh echo-state reservoir of 20 units driven by u ~ U[−1, 1]:
/// x_{n+1} = tanh(W x_n + w_in u_n), W scaled to a row-sum bound of 0.9.
fn workload(t: usize, n: usize) -> (Mat<f64>, Vec<f64>) {
    let mut rng = noise::stream(1, "bench/ipc");
    let u: Vec<f64> = (0..t).map(|_| rng.random_range(-1.0..=1.0)).collect();
    let mut w: Vec<f64> = (0..n * n).map(|_| rng.random_range(-1.0..1.0)).collect();
    let max_row = (0..n)
        .map(|i| (0..n).map(|j| w[i * n + j].abs()).sum::<f64>())
        .fold(0.0, f64::max);
    w.iter_mut().for_each(|v| *v *= 0.9 / max_row);
    let w_in: Vec<f64> = (0..n).map(|_| rng.random_range(-1.0..1.0)).collect();
    let mut x = vec![0.0; n];
    let mut states = Mat::zeros(t, n);
    for (k, &uk) in u.iter().enumerate() {
        let next: Vec<f64> = (0..n)
            .map(|i| ((0..n).map(|j| w[i * n + j] * x[j]).sum::<f64>() + w_in[i] * uk).tanh())
            .collect();
        x = next;
        for (j, &v) in x.iter().enumerate() {
            states[(k, j)] = v;
        }
    }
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
