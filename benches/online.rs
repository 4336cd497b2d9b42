//! Cost of one online readout update (issue 26): RLS (UD form, joint intercept, λ_f = 0.999)
//! and normalised LMS for D = 20, 40, 100 state values and K = 1, 2 outputs, beside one step
//! of the digital twin (τ = 0.1 s, L = 5, noise on), the work the update rides on.
//!
//! Each iteration updates the readout with the next of 1,024 seeded random states (offsets and
//! scales like raw sensor readings), so the inputs vary and P stays bounded.
#![allow(clippy::unwrap_used, missing_docs)]
use criterion::{criterion_group, criterion_main, BenchmarkId, Criterion, Throughput};
use pamrc_core::pam::{noise, PamTwin, SENSOR_COUNT};
use pamrc_core::reservoir::{Intercept, Learner, LmsParams, OnlineLearner, Readout, RlsParams};
use rand::Rng;

const STATES: usize = 1024;

fn stream(dim: usize, outputs: usize) -> (Vec<f64>, Vec<f64>) {
    let mut rng = noise::stream(26, "bench/online");
    let xs = (0..STATES * dim)
        .map(|i| {
            let j = i % dim;
            [0.3, 100.0, 100.0, 170.0][j % 4] + (2.0 * rng.random::<f64>() - 1.0)
        })
        .collect();
    let ys = (0..STATES * outputs).map(|_| rng.random::<f64>()).collect();
    (xs, ys)
}

fn bench_learner(c: &mut Criterion, group_name: &str, learner: Learner) {
    let mut group = c.benchmark_group(group_name);
    group.throughput(Throughput::Elements(1));
    for dim in [20usize, 40, 100] {
        for outputs in [1usize, 2] {
            let (xs, ys) = stream(dim, outputs);
            let mut l = OnlineLearner::new(learner, dim, outputs).unwrap();
            let mut r = Readout::from_weights(dim, vec![0.0; dim * outputs], vec![0.0; outputs]).unwrap();
            let cost = l.update_cost().multiply_adds;
            let mut i = 0usize;
            group.bench_function(
                BenchmarkId::new(format!("D={dim} K={outputs}"), format!("{cost} madd")),
                |b| {
                    b.iter(|| {
                        let s = i % STATES;
                        i += 1;
                        let u = l
                            .update(&mut r, &xs[s * dim..(s + 1) * dim], &ys[s * outputs..(s + 1) * outputs])
                            .unwrap();
                        std::hint::black_box(u);
                    })
                },
            );
        }
    }
    group.finish();
}

fn online(c: &mut Criterion) {
    bench_learner(
        c,
        "online/rls update",
        Learner::Rls(RlsParams {
            forgetting_factor: 0.999,
            alpha: 1.0,
            intercept: Intercept::Joint,
        }),
    );
    bench_learner(c, "online/nlms update", Learner::Lms(LmsParams::default()));
    let mut group = c.benchmark_group("online/twin");
    group.throughput(Throughput::Elements(1));
    let mut twin = PamTwin::with_defaults(7);
    let mut out = vec![0.0; 5 * SENSOR_COUNT];
    let mut n = 0u64;
    group.bench_function("advance (hot path, noise on)", |b| {
        b.iter(|| {
            n += 1;
            let u = 0.3 + 0.2 * ((n % 12) as f64 / 12.0 * std::f64::consts::TAU).sin();
            twin.advance(u, &mut out);
            std::hint::black_box(&out);
        })
    });
    group.finish();
}

criterion_group!(benches, online);
criterion_main!(benches);
