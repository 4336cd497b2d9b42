#![allow(clippy::unwrap_used, missing_docs)]
use std::time::Instant;
use faer::Mat;
use pamrc::ipc::basis::*;
use pamrc::ipc::capacity::*;
use pamrc::pam::noise;
use rand::Rng;

fn main() {
    let (t, n) = (100_000usize, 20usize);
    let mut rng = noise::stream(1, "bench/ipc");
    let u: Vec<f64> = (0..t).map(|_| rng.random_range(-1.0..=1.0)).collect();
    let x = Mat::from_fn(t, n, |_, _| rng.random_range(-1.0..1.0));
    for _ in 0..4 {
    let t0 = Instant::now();
    let proj = Projector::new(x.as_ref().subrows(30, t - 30), false).unwrap();
    println!("svd {:?} {}", t0.elapsed(), proj.rank());
    }
    let proj = Projector::new(x.as_ref().subrows(30, t - 30), false).unwrap();
    let t0 = Instant::now();
    let table = PolynomialTable::new(PolynomialFamily::Legendre, &u, 5);
    println!("table {:?}", t0.elapsed());
    let mut bases = vec![];
    for (d, k) in [(1, 30), (2, 15), (3, 10), (4, 6), (5, 5)] {
        for p in partitions(d, k as usize + 1) { bases.extend(bases_for_pattern(&p, k)); }
    }
    let targets: Vec<Target<'_>> = bases.iter().map(|b| Target { table: &table, factors: b.factors(), origin: 30 }).collect();
    for _ in 0..3 {
        let t0 = Instant::now();
        let c = proj.capacities(&targets);
        println!("{} bases par {:?} sum {}", c.len(), t0.elapsed(), c.iter().sum::<f64>());
        let mut ws = Workspace::new(proj.rank());
        let mut out = vec![];
        let t0 = Instant::now();
        proj.capacities_into(&targets, &mut ws, &mut out);
        println!("{} bases seq {:?}", out.len(), t0.elapsed());
    }
}
