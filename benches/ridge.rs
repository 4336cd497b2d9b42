//! Ridge fit of a 40,000 x 21 design (20 features + bias), issue target <= 1 ms.
#![allow(clippy::unwrap_used, missing_docs)]
use criterion::{criterion_group, criterion_main, Criterion};
use pamrc_core::pam::noise;
use pamrc_core::reservoir::{Lambda, RidgeData};
use rand::Rng;

fn ridge(c: &mut Criterion) {
    let (rows, dim) = (40_000, 20);
    let mut rng = noise::stream(1, "bench/ridge");
    let xs: Vec<f64> = (0..rows * dim).map(|_| rng.random::<f64>()).collect();
    let ys: Vec<f64> = (0..rows).map(|i| xs[i * dim] * 2.0 + rng.random::<f64>()).collect();
    let mut group = c.benchmark_group("ridge");
    group.bench_function("accumulate 40000 x 21 + solve", |b| {
        b.iter(|| {
            let mut data = RidgeData::new(dim, 1);
            for i in 0..rows {
                data.push(&xs[i * dim..(i + 1) * dim], &ys[i..i + 1]);
            }
            std::hint::black_box(data.train(&Lambda::Fixed(1e-4)).unwrap());
        })
    });
    let mut data = RidgeData::new(dim, 1);
    for i in 0..rows {
        data.push_split(i, rows, &xs[i * dim..(i + 1) * dim], &ys[i..i + 1]);
    }
    group.bench_function("solve with lambda grid (9 candidates), Gram given", |b| {
        b.iter(|| std::hint::black_box(data.train(&Lambda::grid()).unwrap()))
    });
    group.finish();
}

criterion_group!(benches, ridge);
criterion_main!(benches);
