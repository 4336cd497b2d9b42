#![allow(clippy::unwrap_used, missing_docs)]
use std::time::Instant;
use faer::Mat;
use pamrc::pam::noise;
use rand::Rng;
fn main() {
    let (t, n) = (100_000usize, 20usize);
    let mut rng = noise::stream(1, "bench/ipc");
    let x = Mat::from_fn(t, n, |_, _| rng.random_range(-1.0..1.0));
    for par in [faer::Par::Seq, faer::Par::rayon(2)] {
        faer::set_global_parallelism(par);
        let t0 = Instant::now();
        let s = x.thin_svd().unwrap();
        println!("{par:?} thin_svd {:?} {}", t0.elapsed(), s.S()[0]);
        let t0 = Instant::now();
        let q = x.qr();
        let qt = q.compute_thin_Q();
        println!("{par:?} qr+thinQ {:?} {}", t0.elapsed(), qt[(0,0)]);
        let t0 = Instant::now();
        let sv = x.singular_values().unwrap();
        println!("{par:?} singular values only {:?} {}", t0.elapsed(), sv[0]);
    }
}
