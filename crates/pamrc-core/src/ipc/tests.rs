//! Tests of [`compute`]: hand-worked cases, reference computations, properties.

use super::*;
use crate::pam::noise;
use faer::Mat;
use proptest::prelude::*;
use rand::Rng;
use rand_distr::{Distribution, StandardNormal};

fn uniform_input(t: usize, seed: u64) -> Vec<f64> {
    let mut rng = noise::stream(seed, "ipc/test/input");
    (0..t).map(|_| rng.random_range(-1.0..=1.0)).collect()
}

/// x_n = [u_n, u_{n−1}, …, u_{n−(taps−1)}] (zero before the first sample).
fn delay_line(u: &[f64], taps: usize) -> Mat<f64> {
    Mat::from_fn(u.len(), taps, |n, j| if n >= j { u[n - j] } else { 0.0 })
}

/// An ESN-like reservoir x_{n+1} = f(W x_n + w_in u_n) with spectral scale `rho`
/// (row-sum bound), f = tanh or identity.
fn esn(u: &[f64], n: usize, seed: u64, rho: f64, nonlinear: bool) -> Mat<f64> {
    let mut rng = noise::stream(seed, "ipc/test/esn");
    let mut w: Vec<f64> = (0..n * n).map(|_| rng.random_range(-1.0..1.0)).collect();
    // Scale to max row sum of |W| = rho < 1: a contraction, hence fading memory.
    let max_row = (0..n)
        .map(|i| (0..n).map(|j| w[i * n + j].abs()).sum::<f64>())
        .fold(0.0, f64::max);
    for v in &mut w {
        *v *= rho / max_row;
    }
    let w_in: Vec<f64> = (0..n).map(|_| rng.random_range(-1.0..1.0)).collect();
    let mut x = vec![0.0; n];
    let mut out = Mat::zeros(u.len(), n);
    for (t, &ut) in u.iter().enumerate() {
        let next: Vec<f64> = (0..n)
            .map(|i| {
                let a = (0..n).map(|j| w[i * n + j] * x[j]).sum::<f64>() + w_in[i] * ut;
                if nonlinear {
                    a.tanh()
                } else {
                    a
                }
            })
            .collect();
        x = next;
        for (j, &v) in x.iter().enumerate() {
            out[(t, j)] = v;
        }
    }
    out
}

fn params(max_degree: u32, delays: &[(u32, u32)], threshold: ThresholdRule) -> IpcParams {
    IpcParams {
        max_degree,
        max_delays: delays.iter().copied().collect(),
        threshold,
        ..IpcParams::default()
    }
}

// ---------------------------------------------------------------- hand-worked

/// ζ = [−1, −1/3, 1/3, 1], x = [1, 0, 0, 0]: centred x = [3/4, −1/4, −1/4, −1/4],
/// Σx̃ζ = −1, Σζ² = 20/9, Σx̃² = 3/4, so C[P̃₁(u_n)] = corr² = 1/((20/9)(3/4)) = 3/5.
/// P₂(ζ) = [1, −1/3, −1/3, 1]: centred [2/3, −2/3, −2/3, 2/3], Σx̃z̃ = 2/3, Σz̃² = 16/9,
/// so C[P̃₂(u_n)] = (4/9)/((3/4)(16/9)) = 1/3.
#[test]
fn hand_worked_four_samples() {
    let input = [-1.0, -1.0 / 3.0, 1.0 / 3.0, 1.0];
    let states = Mat::from_fn(4, 1, |n, _| if n == 0 { 1.0 } else { 0.0 });
    let p = params(2, &[(1, 0), (2, 0)], ThresholdRule::None);
    let r = compute(states.as_ref(), &input, &p).unwrap();
    assert_eq!(r.rank, 1);
    assert_eq!(r.n_bases, 2);
    assert!((r.capacity(&[(1, 0)]) - 0.6).abs() < 1e-12, "{r:?}");
    assert!((r.capacity(&[(2, 0)]) - 1.0 / 3.0).abs() < 1e-12, "{r:?}");
    assert!((r.total - (0.6 + 1.0 / 3.0)).abs() < 1e-12);
    assert!((r.by_degree[&1] - 0.6).abs() < 1e-12);
    assert!((r.by_delay[&0] - r.total).abs() < 1e-12);
}

/// Input on [0, 2] (rescaled to ζ = u − 1) and states equal to the input two steps back:
/// C[P̃₁(u_{n−2})] = 1 exactly; rows: the first K = 2 are dropped.
#[test]
fn hand_worked_rescaled_range_and_delay() {
    let input = [0.0, 2.0, 1.0, 0.5, 1.5, 0.2, 1.9, 1.1];
    let states = Mat::from_fn(8, 1, |n, _| if n >= 2 { input[n - 2] * 3.0 - 1.0 } else { 7.0 });
    let p = IpcParams {
        distribution: InputDistribution::Uniform { low: 0.0, high: 2.0 },
        ..params(1, &[(1, 2)], ThresholdRule::None)
    };
    let r = compute(states.as_ref(), &input, &p).unwrap();
    assert!((r.capacity(&[(1, 2)]) - 1.0).abs() < 1e-12, "{r:?}");
    assert_eq!(r.by_delay.keys().copied().collect::<Vec<_>>(), vec![0, 1, 2]);
}

#[test]
fn capacity_lookup_is_order_insensitive_and_zero_when_absent() {
    let u = uniform_input(3000, 1);
    let x = delay_line(&u, 3);
    let mut x2 = Mat::zeros(3000, 4);
    for n in 0..3000 {
        for j in 0..3 {
            x2[(n, j)] = x[(n, j)];
        }
        // P̃₂(u_n)·P̃₁(u_{n−2}) up to scale.
        x2[(n, 3)] = if n >= 2 {
            (3.0 * u[n] * u[n] - 1.0) * u[n - 2]
        } else {
            0.0
        };
    }
    let p = params(3, &[(1, 4), (2, 4), (3, 4)], ThresholdRule::None);
    let r = compute(x2.as_ref(), &u, &p).unwrap();
    let a = r.capacity(&[(2, 0), (1, 2)]);
    let b = r.capacity(&[(1, 2), (2, 0)]);
    assert!((a - 1.0).abs() < 1e-10);
    assert_eq!(a, b);
    assert_eq!(r.capacity(&[(4, 0)]), 0.0);
    assert_eq!(r.capacity(&[(1, 0), (1, 0)]), 0.0);
}

// ---------------------------------------------------------------- reference cases

#[test]
fn delay_line_has_total_ten_all_linear() {
    let t = 20_000;
    let u = uniform_input(t, 11);
    let x = delay_line(&u, 10);
    let r = compute(x.as_ref(), &u, &IpcParams::default()).unwrap();
    assert_eq!(r.rank, 10);
    assert!((r.total - 10.0).abs() < 0.05, "total {}", r.total);
    assert!((r.by_degree[&1] - 10.0).abs() < 0.05, "{:?}", r.by_degree);
    assert!(r.by_degree[&2] + r.by_degree[&3] < 0.01, "{:?}", r.by_degree);
    for k in 0..10 {
        assert!((r.capacity(&[(1, k)]) - 1.0).abs() < 1e-9, "delay {k}");
    }
    assert_eq!(r.n_bases, 31 + 136 + 286);
}

#[test]
fn delay_line_plus_square_adds_one_quadratic_capacity() {
    let t = 20_000;
    let u = uniform_input(t, 12);
    let base = delay_line(&u, 10);
    let x = Mat::from_fn(t, 11, |n, j| {
        if j < 10 {
            base[(n, j)]
        } else if n >= 1 {
            u[n - 1] * u[n - 1]
        } else {
            0.0
        }
    });
    let r = compute(x.as_ref(), &u, &IpcParams::default()).unwrap();
    assert_eq!(r.rank, 11);
    // P̃₂(u_{n−1}) = √5(3u²−1)/2 is affine in the new column.
    assert!((r.capacity(&[(2, 1)]) - 1.0).abs() < 1e-9);
    let quadratic: Vec<&Component> = r
        .components
        .iter()
        .filter(|c| c.basis.degree() == 2 && c.capacity > 0.01)
        .collect();
    assert_eq!(quadratic.len(), 1, "{quadratic:?}");
    assert!((r.by_degree[&2] - 1.0).abs() < 0.02, "{:?}", r.by_degree);
    assert!((r.by_degree[&1] - 10.0).abs() < 0.05);
    assert!((r.total - 11.0).abs() < 0.05, "total {}", r.total);
}

#[test]
fn gaussian_delay_line_with_hermite() {
    let t = 20_000;
    let mut rng = noise::stream(13, "ipc/test/gauss");
    let u: Vec<f64> = (0..t)
        .map(|_| 0.5 + 2.0 * Distribution::<f64>::sample(&StandardNormal, &mut rng))
        .collect();
    let x = delay_line(&u, 5);
    let p = IpcParams {
        distribution: InputDistribution::Gaussian { mean: 0.5, std: 2.0 },
        ..params(2, &[(1, 10), (2, 5)], ThresholdRule::surrogate())
    };
    let r = compute(x.as_ref(), &u, &p).unwrap();
    assert!((r.total - 5.0).abs() < 0.05, "total {}", r.total);
    assert!(r.by_degree[&2] < 0.01);
}

fn noise_states(t: usize, n: usize, seed: u64) -> Mat<f64> {
    let mut rng = noise::stream(seed, "ipc/test/noise-states");
    Mat::from_fn(t, n, |_, _| StandardNormal.sample(&mut rng))
}

#[test]
fn noise_states_have_no_capacity_after_surrogates() {
    let t = 20_000;
    let u = uniform_input(t, 21);
    let x = noise_states(t, 20, 22);
    let raw = compute(
        x.as_ref(),
        &u,
        &IpcParams {
            threshold: ThresholdRule::None,
            ..IpcParams::default()
        },
    )
    .unwrap();
    // Without a threshold the bias is about r/T per basis: 453 · 20/20000 ≈ 0.45.
    assert!(raw.total > 0.2, "raw total {}", raw.total);
    let r = compute(x.as_ref(), &u, &IpcParams::default()).unwrap();
    assert!(r.total < 0.05, "total {}", r.total);
    let ThresholdReport::Surrogate { patterns, .. } = &r.threshold else {
        panic!("surrogate threshold expected");
    };
    assert_eq!(patterns.len(), 1 + 2 + 3);
    for p in patterns {
        // Largest of 200 draws of χ²₂₀/T: well above the mean r/T = 1e-3, below 10×.
        assert!(p.max_surrogate > 1e-3 && p.max_surrogate < 1e-2, "{p:?}");
        assert!((p.theta - 1.2 * p.max_surrogate).abs() < 1e-15);
    }
}

#[test]
fn noise_states_have_no_capacity_after_chi_squared() {
    let t = 20_000;
    let u = uniform_input(t, 23);
    let x = noise_states(t, 20, 24);
    let p = IpcParams {
        threshold: ThresholdRule::chi_squared(),
        ..IpcParams::default()
    };
    let r = compute(x.as_ref(), &u, &p).unwrap();
    assert!(r.total < 0.05, "total {}", r.total);
    let ThresholdReport::ChiSquared { theta, .. } = r.threshold else {
        panic!("chi2 expected");
    };
    let want = threshold::chi_squared_threshold(20, 20_000 - 30, 0.999, 2.0);
    assert_eq!(theta, want);
}

/// Reference: each capacity recomputed by ordinary least squares on [X, 1] with nalgebra
/// (normal equations, Cholesky), C = 1 − SSE/Σ(z − z̄)², targets built from closed-form
/// Legendre polynomials, on the same rows.
#[test]
fn agrees_with_direct_least_squares_basis_by_basis() {
    use nalgebra::{DMatrix, DVector};
    let t = 3000;
    let u = uniform_input(t, 31);
    let x = esn(&u, 6, 32, 0.9, true);
    let p = params(3, &[(1, 6), (2, 4), (3, 3)], ThresholdRule::None);
    let r = compute(x.as_ref(), &u, &p).unwrap();
    let first = 6;
    let rows = t - first;
    let p_tilde = |d: u32, z: f64| match d {
        1 => 3f64.sqrt() * z,
        2 => 5f64.sqrt() * (3.0 * z * z - 1.0) / 2.0,
        3 => 7f64.sqrt() * (5.0 * z * z * z - 3.0 * z) / 2.0,
        _ => unreachable!(),
    };
    let a = DMatrix::from_fn(rows, 7, |i, j| if j < 6 { x[(first + i, j)] } else { 1.0 });
    let ata = a.transpose() * &a;
    let chol = ata.cholesky().expect("well-conditioned design");
    let mut worst = 0.0f64;
    for c in &r.components {
        let z = DVector::from_fn(rows, |i, _| {
            c.basis
                .factors()
                .iter()
                .map(|&(d, k)| p_tilde(d, u[first + i - k as usize]))
                .product::<f64>()
        });
        let w = chol.solve(&(a.transpose() * &z));
        let resid = &z - &a * w;
        let mean = z.mean();
        let sst: f64 = z.iter().map(|v| (v - mean).powi(2)).sum();
        let want = 1.0 - resid.norm_squared() / sst;
        worst = worst.max((want - c.capacity).abs());
    }
    assert_eq!(r.n_bases, 7 + (5 + 10) + (4 + 12 + 4));
    assert!(worst < 1e-3, "largest difference {worst}");
    // In practice the two agree to rounding.
    assert!(worst < 1e-9, "largest difference {worst}");
}

#[test]
fn same_seed_same_report_other_seed_other_thresholds() {
    let t = 4000;
    let u = uniform_input(t, 41);
    let x = esn(&u, 8, 42, 0.8, true);
    let p = params(2, &[(1, 10), (2, 5)], ThresholdRule::surrogate());
    let mut a = compute(x.as_ref(), &u, &p).unwrap();
    let mut b = compute(x.as_ref(), &u, &p).unwrap();
    a.elapsed_s = 0.0;
    b.elapsed_s = 0.0;
    assert_eq!(a, b);
    let c = compute(x.as_ref(), &u, &IpcParams { seed: 1, ..p }).unwrap();
    assert_ne!(a.threshold, c.threshold);
}

#[test]
fn report_serialises_to_the_documented_json() {
    let u = uniform_input(500, 51);
    let x = delay_line(&u, 2);
    let r = compute(
        x.as_ref(),
        &u,
        &params(2, &[(1, 2), (2, 1)], ThresholdRule::surrogate()),
    )
    .unwrap();
    let v = serde_json::to_value(&r).unwrap();
    let keys: Vec<&str> = v.as_object().unwrap().keys().map(String::as_str).collect();
    let mut want = vec![
        "total",
        "rank",
        "by_degree",
        "by_delay",
        "components",
        "threshold",
        "n_bases",
        "elapsed_s",
    ];
    let mut got = keys.clone();
    got.sort_unstable();
    want.sort_unstable();
    assert_eq!(got, want);
    assert!(v["by_degree"]["1"].is_f64());
    assert!(v["by_delay"]["2"].is_f64());
    assert_eq!(v["components"][0]["basis"], serde_json::json!([[1, 0]]));
    assert_eq!(v["threshold"]["method"], "surrogate");
    assert_eq!(v["threshold"]["patterns"][2]["pattern"], serde_json::json!([1, 1]));
    let back: IpcReport = serde_json::from_value(v).unwrap();
    assert_eq!(back, r);
}

// ---------------------------------------------------------------- errors

#[test]
fn errors_name_what_to_fix() {
    let u = uniform_input(100, 61);
    let x = delay_line(&u, 3);
    let p = params(1, &[(1, 5)], ThresholdRule::None);
    let err = |x: MatRef<'_, f64>, u: &[f64], p: &IpcParams| compute(x, u, p).unwrap_err();

    assert_eq!(
        err(x.as_ref(), &u[..99], &p),
        IpcError::LengthMismatch { states: 100, input: 99 }
    );
    let mut bad = x.clone();
    bad[(17, 2)] = f64::NAN;
    let e = err(bad.as_ref(), &u, &p);
    assert!(matches!(e, IpcError::NonFiniteState { row: 17, column: 2, .. }), "{e}");
    assert!(e.to_string().contains("row 17, column 2"));
    let mut bad_u = u.clone();
    bad_u[5] = f64::INFINITY;
    assert!(matches!(
        err(x.as_ref(), &bad_u, &p),
        IpcError::NonFiniteInput { index: 5, .. }
    ));
    bad_u[5] = 3.0;
    assert!(matches!(
        err(x.as_ref(), &bad_u, &p),
        IpcError::InputOutOfRange { index: 5, .. }
    ));
    let wash = IpcParams {
        washout: 100,
        ..p.clone()
    };
    assert_eq!(
        err(x.as_ref(), &u, &wash),
        IpcError::WashoutTooLong {
            washout: 100,
            samples: 100
        }
    );
    let wide = Mat::from_fn(10, 12, |i, j| (i * j) as f64);
    assert!(matches!(
        err(wide.as_ref(), &u[..10], &p),
        IpcError::MoreVariablesThanSamples {
            variables: 12,
            samples: 10
        }
    ));
    let long_delay = params(1, &[(1, 97)], ThresholdRule::None);
    let e = err(x.as_ref(), &u, &long_delay);
    assert!(matches!(e, IpcError::TooFewSamples { left: 3, .. }), "{e}");
    let e = err(x.as_ref(), &u, &params(0, &[(1, 5)], ThresholdRule::None));
    assert!(e.to_string().contains("max_degree is 0"), "{e}");
    assert_eq!(
        err(x.as_ref(), &u, &params(3, &[(1, 5), (3, 2)], ThresholdRule::None)),
        IpcError::MissingDelay {
            degree: 2,
            max_degree: 3
        }
    );
    assert!(matches!(
        err(
            x.as_ref(),
            &u,
            &params(12, &(1..=12).map(|d| (d, 30)).collect::<Vec<_>>(), ThresholdRule::None)
        ),
        IpcError::TooManyBases { .. }
    ));
    let no_surr = params(
        1,
        &[(1, 5)],
        ThresholdRule::Surrogate {
            surrogates: 0,
            factor: 1.2,
        },
    );
    assert!(matches!(err(x.as_ref(), &u, &no_surr), IpcError::InvalidParams(_)));
    let empty = Mat::<f64>::zeros(0, 3);
    assert_eq!(err(empty.as_ref(), &[], &p), IpcError::NoSamples);
    let no_vars = Mat::<f64>::zeros(100, 0);
    assert_eq!(err(no_vars.as_ref(), &u, &p), IpcError::NoStateVariables);
}

#[test]
fn inputs_of_another_law_are_refused() {
    // Each of these gave totals far above the rank (258, 27, 435 of rank 20) before the check.
    let t = 20_000;
    let u = uniform_input(t, 5);
    let x = esn(&u, 20, 5, 0.9, true);
    let p = params(3, &[(1, 10), (2, 4), (3, 2)], ThresholdRule::None);
    let mismatch = |input: &[f64], p: &IpcParams| match compute(x.as_ref(), input, p) {
        Err(IpcError::InputLawMismatch { what, .. }) => what,
        other => panic!("expected an input-law error, got {other:?}"),
    };
    // Declared U[-1, 1], but the input fills only [0, 1].
    let shifted: Vec<f64> = u.iter().map(|v| 0.5 * v + 0.5).collect();
    assert!(mismatch(&shifted, &p).contains("P̃₁"));
    // Declared Gaussian (moments matched), but the input is uniform: the fourth moment is off.
    let mut gaussian = p.clone();
    gaussian.distribution = InputDistribution::Gaussian {
        mean: 0.0,
        std: (1.0f64 / 3.0).sqrt(),
    };
    assert!(mismatch(&u, &gaussian).contains("P̃₄"));
    // A sine fills [-1, 1] but is neither uniform nor independent.
    let sine: Vec<f64> = (0..t).map(|n| (n as f64 * 0.7).sin()).collect();
    mismatch(&sine, &p);
    // A correlated input with the right marginal law fails on the lag-1 term alone.
    let mut sorted_pairs = u.clone();
    for pair in sorted_pairs.chunks_mut(2) {
        if pair.len() == 2 {
            pair[1] = pair[0];
        }
    }
    assert!(mismatch(&sorted_pairs, &p).contains("lag-1"));
    // The right input passes, and the check can be turned off.
    assert!(compute(x.as_ref(), &u, &p).is_ok());
    let mut unchecked = p.clone();
    unchecked.check_input = false;
    assert!(compute(x.as_ref(), &shifted, &unchecked).is_ok());
    // i.i.d. Gaussian input under the Gaussian law passes.
    let mut rng = noise::stream(9, "ipc/test/gauss");
    let g: Vec<f64> = (0..t)
        .map(|_| 2.0 + 0.5 * Distribution::<f64>::sample(&StandardNormal, &mut rng))
        .collect();
    let mut gp = p.clone();
    gp.distribution = InputDistribution::Gaussian { mean: 2.0, std: 0.5 };
    assert!(compute(esn(&g, 20, 5, 0.9, true).as_ref(), &g, &gp).is_ok());
}

#[test]
fn standardising_keeps_the_span_and_the_capacities() {
    let t = 3000;
    let u = uniform_input(t, 81);
    let base = esn(&u, 5, 82, 0.8, true);
    let scaled = |s0: f64, s3: f64| {
        Mat::from_fn(t, 5, |n, j| {
            base[(n, j)]
                * match j {
                    0 => s0,
                    3 => s3,
                    _ => 1.0,
                }
        })
    };
    let p = params(2, &[(1, 8), (2, 4)], ThresholdRule::None);
    let std_p = IpcParams {
        standardize: true,
        ..p.clone()
    };
    // Scales 1e2 and 1e-2: the span, hence every capacity, is the same either way.
    let x = scaled(1e2, 1e-2);
    let a = compute(x.as_ref(), &u, &p).unwrap();
    let b = compute(x.as_ref(), &u, &std_p).unwrap();
    assert_eq!((a.rank, b.rank), (5, 5));
    for (ca, cb) in a.components.iter().zip(&b.components) {
        assert!((ca.capacity - cb.capacity).abs() < 1e-10, "{ca:?} {cb:?}");
    }
    // Scales 1e4 and 1e-3: the rank rule (relative to σ₁) drops the small column unless the
    // variables are standardised first.
    let x = scaled(1e4, 1e-3);
    let a = compute(x.as_ref(), &u, &p).unwrap();
    let b = compute(x.as_ref(), &u, &std_p).unwrap();
    assert!(a.rank < 5, "rank {}", a.rank);
    assert_eq!(b.rank, 5);
}

#[test]
fn constant_states_have_rank_zero_and_no_capacity() {
    let u = uniform_input(200, 71);
    let x = Mat::from_fn(200, 3, |_, j| j as f64);
    let r = compute(x.as_ref(), &u, &IpcParams::default()).unwrap();
    assert_eq!(r.rank, 0);
    assert_eq!(r.total, 0.0);
}

// ---------------------------------------------------------------- properties

proptest! {
    #![proptest_config(ProptestConfig { cases: 6, ..ProptestConfig::default() })]

    /// C_tot ≤ r (Eq. 7) after the surrogate threshold, for linear and tanh reservoirs.
    #[test]
    fn total_is_at_most_rank(seed in 0u64..1_000, n in 2usize..8, rho in 0.3f64..0.95, nonlinear: bool) {
        let t = 4000;
        let u = uniform_input(t, seed);
        let x = esn(&u, n, seed + 1, rho, nonlinear);
        let p = params(3, &[(1, 20), (2, 8), (3, 5)], ThresholdRule::surrogate());
        let r = compute(x.as_ref(), &u, &p).unwrap();
        prop_assert!(r.rank <= n);
        // Tolerance: sample correlation of the targets, a few r/T.
        let tol = 0.02 * r.rank as f64 + 0.05;
        prop_assert!(r.total <= r.rank as f64 + tol, "total {} rank {}", r.total, r.rank);
        for c in &r.components {
            prop_assert!((0.0..=1.0 + 1e-9).contains(&c.capacity), "{:?}", c);
        }
        let sum_deg: f64 = r.by_degree.values().sum();
        let sum_del: f64 = r.by_delay.values().sum();
        prop_assert!((sum_deg - r.total).abs() < 1e-9 && (sum_del - r.total).abs() < 1e-9);
    }
}
