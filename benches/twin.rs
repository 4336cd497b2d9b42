//! Twin step throughput (issue: >= 20,000 steps/s on one core at tau = 0.1 s, L = 5,
//! dt = 1e-4, noise on).
#![allow(clippy::unwrap_used, missing_docs)]
use criterion::{criterion_group, criterion_main, Criterion, Throughput};
use pamrc_core::pam::{PamParams, PamTwin, SENSOR_COUNT};
use pamrc_rig::{Rig, StepCommand};

fn twin_step(c: &mut Criterion) {
    let mut group = c.benchmark_group("twin");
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
    let mut twin = PamTwin::with_defaults(7);
    group.bench_function("Rig::step (validated, allocating)", |b| {
        b.iter(|| {
            n += 1;
            let u = 0.3 + 0.2 * ((n % 12) as f64 / 12.0 * std::f64::consts::TAU).sin();
            std::hint::black_box(twin.step(&StepCommand::pressure(u)).unwrap());
        })
    });
    let mut quiet = PamTwin::new(
        "q",
        PamParams {
            noise: false,
            ..PamParams::default()
        },
        7,
    )
    .unwrap();
    group.bench_function("advance (noise off)", |b| {
        b.iter(|| {
            n += 1;
            quiet.advance(0.3 + 0.001 * (n % 100) as f64, &mut out);
            std::hint::black_box(&out);
        })
    });
    group.finish();
}

criterion_group!(benches, twin_step);
criterion_main!(benches);
