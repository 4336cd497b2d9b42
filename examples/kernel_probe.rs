#![allow(clippy::unwrap_used, missing_docs)]
use std::time::Instant;
use faer::{Mat, Accum, Par};
use faer::linalg::matmul::matmul;
use pamrc::ipc::basis::*;
use pamrc::pam::noise;
use rand::Rng;

fn main() {
    let (t, n) = (100_000usize, 20usize);
    let mut rng = noise::stream(1, "bench/ipc");
    let u: Vec<f64> = (0..t + 30).map(|_| rng.random_range(-1.0..=1.0)).collect();
    let x = Mat::from_fn(t, n, |_, _| rng.random_range(-1.0..1.0));
    let svd = x.thin_svd().unwrap();
    let q = svd.U().to_owned();
    let qt = q.transpose().to_owned();
    let table = PolynomialTable::new(PolynomialFamily::Legendre, &u, 5);
    let mut bases = vec![];
    for (d, k) in [(1, 30), (2, 15), (3, 10), (4, 6), (5, 5)] {
        for p in partitions(d, k as usize + 1) { bases.extend(bases_for_pattern(&p, k)); }
    }
    let facs: Vec<&[(u32,u32)]> = bases.iter().map(|b| b.factors()).collect();
    for &(rt, bc) in &[(512usize, 64usize), (1024, 64), (2048, 64), (1024, 128), (4096, 32), (256, 256)] {
        let mut tile = Mat::<f64>::zeros(rt, bc);
        let mut acc = Mat::<f64>::zeros(n, bc);
        let mut acc2 = Mat::<f64>::zeros(bc, n);
        for mode in 0..4 {
            let t0 = Instant::now();
            let mut chk = 0.0;
            for block in facs.chunks(bc) {
                let b = block.len();
                let mut r0 = 0;
                while r0 < t {
                    let len = rt.min(t - r0);
                    if mode != 3 {
                    for (c, f) in block.iter().enumerate() {
                        let col = &mut tile.col_as_slice_mut(c)[..len];
                        let (d0, k0) = f[0];
                        let s0 = 30 + r0 - k0 as usize;
                        col.copy_from_slice(&table.degree(d0)[s0..s0 + len]);
                        for &(d, k) in &f[1..] {
                            let s = 30 + r0 - k as usize;
                            for (z, &p) in col.iter_mut().zip(&table.degree(d)[s..s + len]) { *z *= p; }
                        }
                    }
                    }
                    match mode {
                        0 => matmul(acc.as_mut().subcols_mut(0, b), if r0 == 0 { Accum::Replace } else { Accum::Add }, qt.as_ref().subcols(r0, len), tile.as_ref().submatrix(0, 0, len, b), 1.0, Par::Seq),
                        1 => matmul(acc.as_mut().subcols_mut(0, b), if r0 == 0 { Accum::Replace } else { Accum::Add }, q.as_ref().subrows(r0, len).transpose(), tile.as_ref().submatrix(0, 0, len, b), 1.0, Par::Seq),
                        2 => matmul(acc2.as_mut().subrows_mut(0, b), if r0 == 0 { Accum::Replace } else { Accum::Add }, tile.as_ref().submatrix(0, 0, len, b).transpose(), q.as_ref().subrows(r0, len), 1.0, Par::Seq),
                        _ => matmul(acc.as_mut().subcols_mut(0, b), if r0 == 0 { Accum::Replace } else { Accum::Add }, qt.as_ref().subcols(r0, len), tile.as_ref().submatrix(0, 0, len, b), 1.0, Par::Seq),
                    }
                    r0 += len;
                }
                chk += acc[(0, 0)] + acc2[(0,0)];
            }
            println!("tile {rt}x{bc} mode {mode} ({}) {:?} {chk:.3}", ["QtZ qt-stored","QtZ q-transposed","ZtQ","matmul only"][mode], t0.elapsed());
        }
    }
    // fill only
    let mut tile = Mat::<f64>::zeros(1024, 64);
    let t0 = Instant::now();
    let mut chk = 0.0;
    for block in facs.chunks(64) {
        let mut r0 = 0;
        while r0 < t {
            let len = 1024.min(t - r0);
            for (c, f) in block.iter().enumerate() {
                let col = &mut tile.col_as_slice_mut(c)[..len];
                let (d0, k0) = f[0];
                let s0 = 30 + r0 - k0 as usize;
                col.copy_from_slice(&table.degree(d0)[s0..s0 + len]);
                for &(d, k) in &f[1..] {
                    let s = 30 + r0 - k as usize;
                    for (z, &p) in col.iter_mut().zip(&table.degree(d)[s..s + len]) { *z *= p; }
                }
            }
            chk += tile[(0,0)];
            r0 += len;
        }
    }
    println!("fill only {:?} {chk}", t0.elapsed());
}
