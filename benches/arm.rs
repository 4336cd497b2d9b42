//! Arm twin step throughput (issue 16: >= 10,000 steps/s on one core): one step of the
//! antagonistic arm at τ = 0.1 s, L = 5, dt = 1e-4 (1,000 coupled RK4 substeps of both
//! muscles and the joint, two valves, eight noisy sensors and the joint's readings).
#![allow(clippy::unwrap_used, missing_docs)]
use criterion::{criterion_group, criterion_main, Criterion, Throughput};
use pamrc_core::pam::arm::{antagonistic, ArmParams, ArmStepOut, ArmTwin};
use pamrc_rig::{Rig, StepCommand, StepStart};

fn drive(n: u64) -> [f64; 2] {
    let s = ((n % 12) as f64 / 12.0 * std::f64::consts::TAU).sin();
    [0.3 + 0.2 * s, 0.3 - 0.2 * s]
}

fn arm_step(c: &mut Criterion) {
    let mut group = c.benchmark_group("arm");
    group.throughput(Throughput::Elements(1));
    let mut arm = ArmTwin::new(ArmParams::default(), 7).unwrap();
    let mut out = ArmStepOut::new(5);
    let mut n = 0u64;
    group.bench_function("advance (hot path, noise on)", |b| {
        b.iter(|| {
            n += 1;
            arm.advance(drive(n), &mut out);
            std::hint::black_box(&out);
        })
    });
    let [mut f, mut e] = antagonistic("arm-1", ArmParams::default(), 7).unwrap();
    group.bench_function("both rigs: begin_step x2 + finish_step x2", |b| {
        b.iter(|| {
            n += 1;
            let [uf, ue] = drive(n);
            let a = f.begin_step(&StepCommand::pressure(uf)).unwrap();
            let c = e.begin_step(&StepCommand::pressure(ue)).unwrap();
            assert!(matches!((a, c), (StepStart::Pending, StepStart::Pending)));
            std::hint::black_box((f.finish_step().unwrap(), e.finish_step().unwrap()));
        })
    });
    group.finish();
}

criterion_group!(benches, arm_step);
criterion_main!(benches);
