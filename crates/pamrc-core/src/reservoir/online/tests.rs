//! Tests of the online learners: hand-worked cases (1e-12), closed forms (batch ridge, the
//! exponentially weighted ridge, the textbook P recursion), reference values of ReservoirPy
//! 0.4.2, a FORCE toy, 10⁶ updates, and property tests.

use super::*;
use crate::pam::noise;
use nalgebra::{DMatrix, DVector};
use proptest::prelude::*;
use rand::Rng;

fn zero_readout(dim: usize, outputs: usize) -> Readout {
    Readout::from_weights(dim, vec![0.0; dim * outputs], vec![0.0; outputs]).unwrap()
}

fn rls(forgetting_factor: f64, alpha: f64) -> Learner {
    Learner::Rls(RlsParams {
        forgetting_factor,
        alpha,
        intercept: Intercept::Joint,
    })
}

/// θ of output c as [w; b].
fn theta(r: &Readout, c: usize) -> Vec<f64> {
    let mut t = r.weights[c * r.dim..(c + 1) * r.dim].to_vec();
    t.push(r.bias[c]);
    t
}

/// The exponentially weighted ridge fit RLS reproduces exactly (Haykin ch. 9, Eq. 9.12 with
/// the regularising term of Eq. 9.13): θ_n = (λⁿαI + Σ λ^{n−i} φᵢφᵢᵀ)⁻¹ Σ λ^{n−i} φᵢ yᵢ,
/// φ = [x; 1], started from θ₀ = 0.
fn weighted_ridge(xs: &[Vec<f64>], ys: &[Vec<f64>], lambda: f64, alpha: f64) -> Vec<Vec<f64>> {
    let n = xs[0].len() + 1;
    let k = ys[0].len();
    let steps = xs.len();
    let mut a = DMatrix::<f64>::identity(n, n) * (alpha * lambda.powi(steps as i32));
    let mut b = DMatrix::<f64>::zeros(n, k);
    for (i, (x, y)) in xs.iter().zip(ys).enumerate() {
        let w = lambda.powi((steps - 1 - i) as i32);
        let phi = DVector::from_iterator(n, x.iter().copied().chain(std::iter::once(1.0)));
        a += &phi * phi.transpose() * w;
        for c in 0..k {
            for j in 0..n {
                b[(j, c)] += w * phi[j] * y[c];
            }
        }
    }
    let sol = a.cholesky().expect("positive definite").solve(&b);
    (0..k).map(|c| sol.column(c).iter().copied().collect()).collect()
}

fn rel_norm(a: &[f64], b: &[f64]) -> f64 {
    let diff: f64 = a.iter().zip(b).map(|(x, y)| (x - y).powi(2)).sum::<f64>().sqrt();
    let norm: f64 = b.iter().map(|y| y * y).sum::<f64>().sqrt();
    diff / norm
}

/// Random states (columns with offsets and scales, like raw sensors) and a noisy linear
/// target.
fn stream(seed: u64, steps: usize, dim: usize, outputs: usize, noise_sd: f64) -> (Vec<Vec<f64>>, Vec<Vec<f64>>) {
    let mut rng = noise::stream(seed, "test/online");
    let xs: Vec<Vec<f64>> = (0..steps)
        .map(|_| {
            (0..dim)
                .map(|j| 0.3 * j as f64 + (1.0 + 0.5 * j as f64) * (2.0 * rng.random::<f64>() - 1.0))
                .collect()
        })
        .collect();
    let ys = xs
        .iter()
        .map(|x| {
            (0..outputs)
                .map(|c| {
                    let lin: f64 = x
                        .iter()
                        .enumerate()
                        .map(|(j, v)| v * ((j + c) as f64 * 0.7).sin())
                        .sum();
                    lin + 0.5 + c as f64 + noise_sd * (2.0 * rng.random::<f64>() - 1.0)
                })
                .collect()
        })
        .collect();
    (xs, ys)
}

#[test]
fn hand_worked_rls_single_feature() {
    // φ = [x, 1], α = 1, λ = 1 on (x, y) = (1, 1), (2, 3), (3, 2):
    // I + ΦᵀΦ = [[15, 6], [6, 4]], ΦᵀY = [13, 6], det 24, θ = [16, 12]/24 = [2/3, 1/2].
    let mut r = zero_readout(1, 1);
    let mut l = OnlineLearner::new(rls(1.0, 1.0), 1, 1).unwrap();
    for (x, y) in [(1.0, 1.0), (2.0, 3.0), (3.0, 2.0)] {
        l.update(&mut r, &[x], &[y]).unwrap();
    }
    assert!((r.weights[0] - 2.0 / 3.0).abs() < 1e-12, "{}", r.weights[0]);
    assert!((r.bias[0] - 0.5).abs() < 1e-12, "{}", r.bias[0]);
    // P = (I + ΦᵀΦ)⁻¹ = [[4, −6], [−6, 15]]/24.
    let p = l.covariance().unwrap();
    for (got, want) in p.iter().zip([4.0, -6.0, -6.0, 15.0]) {
        assert!((got - want / 24.0).abs() < 1e-12, "{p:?}");
    }
    assert_eq!(l.updates(), 3);
    assert_eq!(r.n_train, 3);
}

#[test]
fn hand_worked_first_rls_step() {
    // One step from θ = 0, P₀ = I/α: g = φ/(α λ + ‖φ‖²)·... exactly g = φ/(αλ + φᵀφ) when
    // P₀ = I/α and the measurement variance is λ: g = (φ/α)/(λ + φᵀφ/α).
    // x = 2, y = 3, α = 0.5, λ = 0.9: φ = [2, 1], φᵀφ/α = 10, g = [4, 2]/10.9, e = −3.
    let mut r = zero_readout(1, 1);
    let mut l = OnlineLearner::new(rls(0.9, 0.5), 1, 1).unwrap();
    let u = l.update(&mut r, &[2.0], &[3.0]).unwrap();
    assert!((r.weights[0] - 12.0 / 10.9).abs() < 1e-12);
    assert!((r.bias[0] - 6.0 / 10.9).abs() < 1e-12);
    assert!((u.prior_error_norm - 3.0).abs() < 1e-12);
    assert!((u.weight_change_norm - 3.0 * 20f64.sqrt() / 10.9).abs() < 1e-12);
    // P₁ = (P₀ − g φᵀP₀)/λ with P₀ = 2I.
    let p = l.covariance().unwrap();
    let g = [4.0 / 10.9, 2.0 / 10.9];
    let phi = [2.0, 1.0];
    for i in 0..2 {
        for j in 0..2 {
            let want = (2.0 * f64::from(u8::from(i == j)) - g[i] * phi[j] * 2.0) / 0.9;
            assert!((p[i * 2 + j] - want).abs() < 1e-12, "{p:?}");
        }
    }
}

#[test]
fn hand_worked_lms_and_nlms_step() {
    // LMS, μ = 0.1, x = 2, y = 3: e = −3, w = 0.1·3·2 = 0.6, b = 0.3.
    let mut r = zero_readout(1, 1);
    let lms = Learner::Lms(LmsParams {
        learning_rate: 0.1,
        normalised: false,
        fit_intercept: true,
    });
    let u = OnlineLearner::new(lms, 1, 1)
        .unwrap()
        .update(&mut r, &[2.0], &[3.0])
        .unwrap();
    assert!((r.weights[0] - 0.6).abs() < 1e-12 && (r.bias[0] - 0.3).abs() < 1e-12);
    assert!((u.weight_change_norm - 0.3 * 5f64.sqrt()).abs() < 1e-12);
    // NLMS, μ = 0.5, ‖φ‖² = 5: the same step 0.1.
    let mut r = zero_readout(1, 1);
    let nlms = Learner::Lms(LmsParams {
        learning_rate: 0.5,
        normalised: true,
        fit_intercept: true,
    });
    OnlineLearner::new(nlms, 1, 1)
        .unwrap()
        .update(&mut r, &[2.0], &[3.0])
        .unwrap();
    assert!((r.weights[0] - 0.6).abs() < 1e-12 && (r.bias[0] - 0.3).abs() < 1e-12);
    // Without the intercept ‖φ‖² = 4 and the bias stays.
    let mut r = zero_readout(1, 1);
    let no_b = Learner::Lms(LmsParams {
        learning_rate: 0.5,
        normalised: true,
        fit_intercept: false,
    });
    OnlineLearner::new(no_b, 1, 1)
        .unwrap()
        .update(&mut r, &[2.0], &[3.0])
        .unwrap();
    assert!((r.weights[0] - 0.75).abs() < 1e-12 && r.bias[0] == 0.0);
}

#[test]
fn rls_at_forgetting_one_equals_the_batch_ridge_fit() {
    // The exact identity (no approximation): RLS with λ_f = 1 from θ₀ = 0, P₀ = I/α gives
    // θ = (αI + ΦᵀΦ)⁻¹ΦᵀY on Φ = [X, 1], every coefficient (the intercept too) penalised by
    // α, in the raw units of X. Checked for a weak and a strong regulariser, K = 2.
    let (xs, ys) = stream(1, 600, 6, 2, 0.05);
    for alpha in [1e-3, 10.0] {
        let mut r = zero_readout(6, 2);
        let mut l = OnlineLearner::new(rls(1.0, alpha), 6, 2).unwrap();
        for (x, y) in xs.iter().zip(&ys) {
            l.update(&mut r, x, y).unwrap();
        }
        let want = weighted_ridge(&xs, &ys, 1.0, alpha);
        for (c, w) in want.iter().enumerate() {
            let e = rel_norm(&theta(&r, c), w);
            assert!(e < 1e-9, "alpha {alpha}, output {c}: relative {e:e}");
        }
    }
}

#[test]
fn standardised_rls_is_the_ridge_fit_in_standard_units_mapped_back_to_raw_units() {
    // z = (x − c)/s; RLS on [z; 1] gives θ_z = (αI + Φ_zᵀΦ_z)⁻¹Φ_zᵀY, and the readout holds
    // w = w_z/s, b = b_z − Σ w_z c/s: the same outputs as θ_z on z.
    let (xs, ys) = stream(8, 500, 4, 2, 0.05);
    let centre = [0.1, 0.4, 0.5, 1.0];
    let scale = [0.6, 0.9, 1.5, 2.0];
    let alpha = 0.5;
    let mut r = zero_readout(4, 2);
    let mut l = OnlineLearner::new(rls(1.0, alpha), 4, 2)
        .unwrap()
        .standardised(&centre, &scale)
        .unwrap();
    for (x, y) in xs.iter().zip(&ys) {
        l.update(&mut r, x, y).unwrap();
    }
    let zs: Vec<Vec<f64>> = xs
        .iter()
        .map(|x| {
            x.iter()
                .zip(centre.iter().zip(&scale))
                .map(|(v, (c, s))| (v - c) / s)
                .collect()
        })
        .collect();
    let want = weighted_ridge(&zs, &ys, 1.0, alpha);
    for (c, wz) in want.iter().enumerate() {
        let w: Vec<f64> = (0..4).map(|j| wz[j] / scale[j]).collect();
        let b = wz[4] - (0..4).map(|j| wz[j] * centre[j] / scale[j]).sum::<f64>();
        let mut raw = w;
        raw.push(b);
        let e = rel_norm(&theta(&r, c), &raw);
        assert!(e < 1e-9, "output {c}: relative {e:e}");
    }
    assert_eq!(l.standardisation().unwrap().1, scale.as_slice());
    // Refused: a scale of 0, a centre that is not finite, no joint intercept.
    let fresh = || OnlineLearner::new(rls(1.0, 1.0), 2, 1).unwrap();
    assert_eq!(
        fresh().standardised(&[0.0, 0.0], &[1.0, 0.0]).unwrap_err().field(),
        Some("standardise")
    );
    assert_eq!(
        fresh().standardised(&[f64::NAN, 0.0], &[1.0, 1.0]).unwrap_err().field(),
        Some("standardise")
    );
    assert!(matches!(
        fresh().standardised(&[0.0], &[1.0]),
        Err(OnlineError::Shape(_))
    ));
    let rpy = OnlineLearner::new(Learner::Rls(RlsParams::reservoirpy(1.0, 1.0, true)), 2, 1).unwrap();
    assert_eq!(
        rpy.standardised(&[0.0, 0.0], &[1.0, 1.0]).unwrap_err().field(),
        Some("standardise")
    );
}

#[test]
fn rls_with_forgetting_equals_the_exponentially_weighted_ridge_fit() {
    let (xs, ys) = stream(2, 400, 5, 1, 0.1);
    for lambda in [0.99, 0.9] {
        let mut r = zero_readout(5, 1);
        let mut l = OnlineLearner::new(rls(lambda, 0.1), 5, 1).unwrap();
        for (x, y) in xs.iter().zip(&ys) {
            l.update(&mut r, x, y).unwrap();
        }
        let want = weighted_ridge(&xs, &ys, lambda, 0.1);
        let e = rel_norm(&theta(&r, 0), &want[0]);
        assert!(e < 1e-9, "lambda {lambda}: relative {e:e}");
    }
}

#[test]
fn ud_covariance_is_the_inverse_weighted_gram_and_beats_the_textbook_recursion() {
    // P_n = (λⁿαI + Σ λ^{n−i} φᵢφᵢᵀ)⁻¹ exactly; against it, the UD factors and Haykin's
    // Table 9.1 run in plain f64 (P ← λ⁻¹(P − k πᵀ)) over 300 steps of offset features.
    let (xs, ys) = stream(3, 300, 4, 1, 0.1);
    let (lambda, alpha) = (0.95, 0.5);
    let n = 5;
    let mut p = DMatrix::<f64>::identity(n, n) / alpha;
    let mut g = DMatrix::<f64>::identity(n, n) * alpha;
    let mut r = zero_readout(4, 1);
    let mut l = OnlineLearner::new(rls(lambda, alpha), 4, 1).unwrap();
    for (x, y) in xs.iter().zip(&ys) {
        let phi = DVector::from_iterator(n, x.iter().copied().chain(std::iter::once(1.0)));
        let pi = &p * &phi;
        let k = &pi / (lambda + phi.dot(&pi));
        p = (&p - &k * pi.transpose()) / lambda;
        g = &g * lambda + &phi * phi.transpose();
        l.update(&mut r, x, y).unwrap();
    }
    let exact = g.clone().cholesky().unwrap().inverse();
    let ud = DMatrix::from_row_slice(n, n, &l.covariance().unwrap());
    let e_ud = (&ud - &exact).norm() / exact.norm();
    let e_textbook = (&p - &exact).norm() / exact.norm();
    let eig = g.symmetric_eigen().eigenvalues;
    let kappa = eig.max() / eig.min();
    eprintln!("300 steps, condition {kappa:e}: |P - G^-1|/|G^-1| UD {e_ud:e}, textbook {e_textbook:e}");
    assert!(e_ud < 1e-14 * kappa, "UD {e_ud:e} at condition {kappa:e}");
    assert!(e_ud <= e_textbook, "UD {e_ud:e}, textbook {e_textbook:e}");
}

#[test]
fn lms_converges_on_a_noiseless_linear_target() {
    let w_true = [0.8, -1.5, 0.25];
    let b_true = 0.4;
    let target = |x: &[f64]| x.iter().zip(&w_true).map(|(a, b)| a * b).sum::<f64>() + b_true;
    for params in [
        LmsParams {
            learning_rate: 0.05,
            normalised: false,
            fit_intercept: true,
        },
        LmsParams {
            learning_rate: 0.5,
            normalised: true,
            fit_intercept: true,
        },
    ] {
        let mut rng = noise::stream(4, "test/lms");
        let mut r = zero_readout(3, 1);
        let mut l = OnlineLearner::new(Learner::Lms(params), 3, 1).unwrap();
        for _ in 0..20_000 {
            let x: Vec<f64> = (0..3).map(|_| 2.0 * rng.random::<f64>() - 1.0).collect();
            l.update(&mut r, &x, &[target(&x)]).unwrap();
        }
        let mut want = w_true.to_vec();
        want.push(b_true);
        let e = rel_norm(&theta(&r, 0), &want);
        assert!(e < 1e-10, "{params:?}: relative {e:e}, {:?}", r.weights);
    }
}

/// ‖P − Pᵀ‖_F / ‖P‖_F.
fn asymmetry(p: &DMatrix<f64>) -> f64 {
    (p - p.transpose()).norm() / p.norm()
}

#[test]
fn a_million_updates_keep_p_symmetric_positive_definite_and_exact() {
    // λ_f = 0.999 on a seeded stream shaped like raw sensor readings: columns with offsets of
    // 100 and 170 beside fluctuations of 0.1–1 (the pamrc state's conditioning). Beside it,
    // the exponentially weighted Gram G_n = λG_{n−1} + φφᵀ, G₀ = αI, whose inverse P must be.
    const UPDATES: usize = 1_000_000;
    let (dim, lambda, alpha) = (20, 0.999, 1e-2);
    let n = dim + 1;
    let offsets: Vec<f64> = (0..dim).map(|j| [0.3, 100.0, 100.0, 170.0][j % 4]).collect();
    let scales: Vec<f64> = (0..dim)
        .map(|j| [0.2, 1.0, 0.5, 0.3][j % 4] * (1.0 + 0.1 * j as f64))
        .collect();
    let mut rng = noise::stream(5, "test/online-million");
    let mut r = zero_readout(dim, 2);
    let mut l = OnlineLearner::new(rls(lambda, alpha), dim, 2).unwrap();
    let mut gram = vec![0.0; n * n];
    for j in 0..n {
        gram[j * n + j] = alpha;
    }
    let mut x = vec![0.0; dim];
    let mut phi = vec![1.0; n];
    let mut worst_asymmetry = 0.0f64;
    for step in 0..UPDATES {
        for j in 0..dim {
            x[j] = offsets[j] + scales[j] * (2.0 * rng.random::<f64>() - 1.0);
            phi[j] = x[j];
        }
        let y = [0.01 * x[1] - 0.2 * x[0], x[3] * 0.003 + rng.random::<f64>()];
        l.update(&mut r, &x, &y).unwrap();
        // Lower triangle of G.
        for i in 0..n {
            let row = &mut gram[i * n..i * n + i + 1];
            for (j, g) in row.iter_mut().enumerate() {
                *g = lambda * *g + phi[i] * phi[j];
            }
        }
        if step % 100_000 == 99_999 {
            let p = DMatrix::from_row_slice(n, n, &l.covariance().unwrap());
            worst_asymmetry = worst_asymmetry.max(asymmetry(&p));
        }
    }
    let p = DMatrix::from_row_slice(n, n, &l.covariance().unwrap());
    let g = DMatrix::from_fn(n, n, |i, j| gram[i.max(j) * n + i.min(j)]);
    let asym = asymmetry(&p);
    let d = l.covariance_factor_diagonal().unwrap();
    let d_min = d.iter().copied().fold(f64::INFINITY, f64::min);
    let exact = g.clone().cholesky().expect("G is positive definite").inverse();
    let accuracy = (&p - &exact).norm() / exact.norm();
    let eig = p.clone().symmetric_eigen().eigenvalues;
    let (e_min, e_max) = (eig.min(), eig.max());
    eprintln!(
        "after {UPDATES} updates: |P - P'|/|P| = {asym:e} (worst checked {worst_asymmetry:e}), min d = {d_min:e}, eigenvalues of P in [{e_min:e}, {e_max:e}], |P - G^-1|/|G^-1| = {accuracy:e}"
    );
    assert!(asym <= 1e-9 && worst_asymmetry <= 1e-9, "{asym:e} {worst_asymmetry:e}");
    assert!(d_min > 0.0, "{d:?}");
    assert!(p.clone().cholesky().is_some(), "P lost positive definiteness");
    assert!(e_min > 0.0);
    // P is the inverse of the weighted Gram to the conditioning's round-off: κ(G) ≈ e_max/e_min.
    let kappa = e_max / e_min;
    assert!(accuracy < 1e-13 * kappa.max(1.0), "{accuracy:e} at condition {kappa:e}");
    assert_eq!(l.updates(), UPDATES as u64);
}

#[test]
fn reservoirpy_042_rls_reference_values() {
    // Reference: ReservoirPy 0.4.2, `reservoirpy.nodes.RLS(alpha, forgetting, fit_bias=True)`
    // fed one step at a time by `partial_fit`, on the splitmix64 stream (seed 7, 300 steps,
    // D = 4, K = 2) of `clients/python/tests/test_reservoirpy_rls.py`; printed by
    // `python3 clients/python/tests/test_reservoirpy_rls.py --print-rust-reference`.
    // `partial_fit` returns x_n W_n + b_{n−1}: the updated weights with the intercept before
    // its update.
    // Tolerance: ReservoirPy's textbook update loses about log10(1/α) digits to cancellation
    // in P − PxxᵀP/(λ + xᵀPx) when P₀ = I/α is large (at α = 1e-6 its first output is off by
    // 1.0e-9 relative: the exact value, y xᵀx/(αλ + xᵀx), is what pamrc gives bit for bit).
    type Case = (f64, f64, f64, [(usize, [f64; 2]); 6], [[f64; 4]; 2], [f64; 2]);
    let cases: [Case; 2] = [
        (
            1e-10,
            1e-2,
            0.98,
            [
                (0, [-1.1592871431791236, 2.0191363666294624]),
                (1, [0.7503408437811605, 1.354012025817795]),
                (2, [0.27001097858378936, 1.2024785598419605]),
                (10, [0.41555685531393494, 0.911130333779099]),
                (100, [-0.22803360282795726, 0.8730658806349816]),
                (299, [0.594240350704474, 2.5456827088486986]),
            ],
            [
                [
                    -0.007301213467860079,
                    0.5005251870958933,
                    -0.49409710013803,
                    0.0004228146586017507,
                ],
                [
                    0.509865658078721,
                    -0.502897804020799,
                    0.016114418708692218,
                    0.5022111208936159,
                ],
            ],
            [0.5151175363063433, 0.9930783938662392],
        ),
        (
            1e-7,
            1e-6,
            1.0,
            [
                (0, [-1.1608503818348532, 2.0218590674185424]),
                (1, [0.7693085029471172, 1.3506665561724884]),
                (2, [0.2799039812615999, 1.1970133363320767]),
                (10, [1.2077298577055788, -0.27330699976641204]),
                (100, [0.04683450176216575, 0.537953061120991]),
                (299, [0.722308230888839, 2.4193099131229]),
            ],
            [
                [
                    0.0528154905195579,
                    0.39737036519528685,
                    -0.6134661469906565,
                    -0.11941331472440553,
                ],
                [
                    0.4251298114499549,
                    -0.3951037807050877,
                    0.14554898194406898,
                    0.6461425575576079,
                ],
            ],
            [0.767234113660995, 0.6768547054117976],
        ),
    ];
    let (xs, ys) = splitmix_stream(7, 300, 4, 2);
    // The first output exactly (λ = 1, α = 1e-6): y xᵀx/(αλ + xᵀx), as computed by Python's
    // fractions: −1.1608503806737902, 2.0218590653963133.
    let mut r = zero_readout(4, 2);
    let mut l = OnlineLearner::new(Learner::Rls(RlsParams::reservoirpy(1e-6, 1.0, true)), 4, 2).unwrap();
    l.update(&mut r, &xs[0], &ys[0]).unwrap();
    let first: Vec<f64> = (0..2).map(|c| r.predict_output(&xs[0], c) - r.bias[c]).collect();
    assert!(
        (first[0] - -1.1608503806737902).abs() < 1e-15 && (first[1] - 2.0218590653963133).abs() < 1e-15,
        "{first:?}"
    );
    for (tol, alpha, forgetting, outputs, weights, bias) in cases {
        let mut r = zero_readout(4, 2);
        let mut l = OnlineLearner::new(Learner::Rls(RlsParams::reservoirpy(alpha, forgetting, true)), 4, 2).unwrap();
        let mut checked = 0;
        for (n, (x, y)) in xs.iter().zip(&ys).enumerate() {
            let bias_before = r.bias.clone();
            l.update(&mut r, x, y).unwrap();
            if let Some((_, want)) = outputs.iter().find(|(m, _)| *m == n) {
                for c in 0..2 {
                    let got = r.predict_output(x, c) - r.bias[c] + bias_before[c];
                    assert!(
                        (got - want[c]).abs() <= tol * want[c].abs().max(1.0),
                        "alpha {alpha}, step {n}, output {c}: {got} vs {}",
                        want[c]
                    );
                }
                checked += 1;
            }
        }
        assert_eq!(checked, 6);
        for c in 0..2 {
            let e = rel_norm(&r.weights[c * 4..(c + 1) * 4], &weights[c]);
            assert!(e < tol, "alpha {alpha}, weights {c}: {e:e}");
            assert!((r.bias[c] - bias[c]).abs() < tol * bias[c].abs().max(1.0));
        }
    }
}

/// The stream of `clients/python/tests/test_reservoirpy_rls.py::splitmix_stream`.
fn splitmix_stream(seed: u64, steps: usize, dim: usize, outputs: usize) -> (Vec<Vec<f64>>, Vec<Vec<f64>>) {
    let mut state = seed;
    let mut uniform = || {
        state = state.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = state;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^= z >> 31;
        (z >> 11) as f64 * 2f64.powi(-53)
    };
    let mut xs = Vec::with_capacity(steps);
    let mut ys = Vec::with_capacity(steps);
    for _ in 0..steps {
        let x: Vec<f64> = (0..dim)
            .map(|j| (2.0 * uniform() - 1.0) * (1.0 + 0.5 * j as f64) + 0.25 * j as f64)
            .collect();
        let y: Vec<f64> = (0..outputs)
            .map(|c| {
                let mut s = 0.1 * (2.0 * uniform() - 1.0) + 0.5 * (c + 1) as f64;
                for (j, v) in x.iter().enumerate() {
                    s += v * (((j + 1 + c) % 3) as f64 - 1.0) * 0.5;
                }
                s
            })
            .collect();
        xs.push(x);
        ys.push(y);
    }
    (xs, ys)
}

/// A small rate network with output feedback (Sussillo & Abbott 2009, Eq. 1 in discrete
/// time, leak dt/τ = 0.1): r = tanh(a), a ← a + 0.1(−a + J r + w_f z), z = readout(r).
#[derive(Clone)]
struct Toy {
    j: Vec<f64>,
    w_f: Vec<f64>,
    a: Vec<f64>,
    r: Vec<f64>,
}

impl Toy {
    fn new(n: usize, g: f64, seed: u64) -> Self {
        let mut rng = noise::stream(seed, "test/force-toy");
        let gauss = |rng: &mut noise::StreamRng| {
            let u1: f64 = rng.random::<f64>().max(1e-300);
            let u2: f64 = rng.random();
            (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
        };
        let j = (0..n * n).map(|_| g * gauss(&mut rng) / (n as f64).sqrt()).collect();
        let w_f = (0..n).map(|_| 2.0 * rng.random::<f64>() - 1.0).collect();
        let a: Vec<f64> = (0..n).map(|_| 0.5 * gauss(&mut rng)).collect();
        let r = a.iter().map(|v| v.tanh()).collect();
        Self { j, w_f, a, r }
    }

    fn step(&mut self, z: f64) {
        let n = self.a.len();
        for i in 0..n {
            let rec: f64 = self.j[i * n..(i + 1) * n].iter().zip(&self.r).map(|(a, b)| a * b).sum();
            self.a[i] += 0.1 * (-self.a[i] + rec + self.w_f[i] * z);
        }
        for (r, a) in self.r.iter_mut().zip(&self.a) {
            *r = a.tanh();
        }
    }
}

#[test]
fn force_learns_a_sine_in_closed_loop_and_keeps_it_without_learning() {
    // FORCE from zero weights on a chaotic network (g = 1.5) whose only input is its own
    // fed-back output; target a sine of period 60 steps. Sussillo & Abbott's measure: the
    // error of the loop running free (learning off) after training, against before it.
    let n = 120;
    let target = |t: usize| 0.8 * (std::f64::consts::TAU * t as f64 / 60.0).sin();
    let mean = |s: &[f64]| s.iter().sum::<f64>() / s.len() as f64;
    let free_run = |toy: &mut Toy, r: &Readout, from: usize, z0: f64| {
        let mut z = z0;
        let mut err = Vec::new();
        for t in from..from + 600 {
            toy.step(z);
            z = r.predict(&toy.r);
            err.push((z - target(t)).abs());
        }
        mean(&err)
    };
    let mut toy = Toy::new(n, 1.5, 9);
    let mut r = zero_readout(n, 1);
    let before = free_run(&mut toy.clone(), &r, 0, 0.0);
    let force = Learner::Force(RlsParams {
        forgetting_factor: 1.0,
        alpha: 1.0,
        intercept: Intercept::Joint,
    });
    let mut l = OnlineLearner::new(force, n, 1).unwrap();
    let mut errors = Vec::new();
    let mut z = 0.0;
    for t in 0..6000 {
        toy.step(z);
        // The readout's output is fed back before the update (Sussillo & Abbott's z(t)).
        z = r.predict(&toy.r);
        errors.push((z - target(t)).abs());
        l.update(&mut r, &toy.r, &[target(t)]).unwrap();
    }
    // While learning the a-priori error stays small (FORCE's point: the fed-back output is
    // kept near the target from the first steps).
    let learning = mean(&errors[1000..]);
    let after = free_run(&mut toy, &r, 6000, z);
    eprintln!("FORCE toy: mean |error| free-running before {before:.4}, while learning {learning:.4}, free-running after {after:.4}");
    assert!(learning < 0.1, "{learning}");
    assert!(
        after < 0.25 * before,
        "free-running error {before} -> {after} (target amplitude 0.8)"
    );
}

#[test]
fn bad_settings_are_refused_naming_the_field() {
    let field = |l: Learner| l.check().unwrap_err().field();
    for lambda in [0.0, -0.5, 1.0 + 1e-12, f64::NAN, f64::INFINITY] {
        assert_eq!(field(rls(lambda, 1.0)), Some("forgetting_factor"), "{lambda}");
    }
    for alpha in [0.0, -1.0, f64::NAN, f64::INFINITY] {
        assert_eq!(field(rls(1.0, alpha)), Some("alpha"), "{alpha}");
    }
    let lms = |learning_rate, normalised| {
        Learner::Lms(LmsParams {
            learning_rate,
            normalised,
            fit_intercept: true,
        })
    };
    for (rate, normalised) in [(0.0, false), (-1.0, true), (f64::NAN, false), (2.0, true)] {
        assert_eq!(field(lms(rate, normalised)), Some("learning_rate"), "{rate}");
    }
    assert!(lms(5.0, false).check().is_ok());
    let msg = rls(1.5, 1.0).check().unwrap_err().to_string();
    assert!(
        msg.contains("forgetting_factor = 1.5") && msg.contains("(0, 1]"),
        "{msg}"
    );
    assert!(OnlineLearner::new(rls(0.0, 1.0), 3, 1).is_err());
    assert!(OnlineLearner::new(rls(1.0, 1.0), 3, 0).is_err());
}

#[test]
fn bad_updates_are_refused_and_change_nothing() {
    let mut l = OnlineLearner::new(rls(0.99, 1.0), 2, 1).unwrap();
    let mut r = zero_readout(2, 1);
    l.update(&mut r, &[1.0, 2.0], &[0.5]).unwrap();
    let (before, p_before) = (r.clone(), l.covariance());
    assert!(matches!(l.update(&mut r, &[1.0], &[0.5]), Err(OnlineError::Shape(_))));
    assert!(matches!(
        l.update(&mut r, &[1.0, 2.0], &[0.5, 1.0]),
        Err(OnlineError::Shape(_))
    ));
    assert!(matches!(
        l.update(&mut r, &[f64::NAN, 2.0], &[0.5]),
        Err(OnlineError::NonFinite {
            what: "state",
            index: 0,
            ..
        })
    ));
    assert!(matches!(
        l.update(&mut r, &[1.0, 2.0], &[f64::INFINITY]),
        Err(OnlineError::NonFinite { what: "target", .. })
    ));
    let mut wrong = zero_readout(3, 1);
    assert!(l.update(&mut wrong, &[1.0, 2.0, 3.0], &[0.5]).is_err());
    assert_eq!(r, before);
    assert_eq!(l.covariance(), p_before);
    assert_eq!(l.updates(), 1);
}

#[test]
fn wind_up_is_refused_before_it_overflows() {
    // λ_f = 0.5 and a state that never excites its first value: that direction of P doubles
    // every step; the update that would carry it past MAX_P_DIAGONAL is refused.
    let mut l = OnlineLearner::new(
        Learner::Rls(RlsParams {
            forgetting_factor: 0.5,
            alpha: 1.0,
            intercept: Intercept::Fixed,
        }),
        2,
        1,
    )
    .unwrap();
    let mut r = zero_readout(2, 1);
    let mut refused = None;
    for step in 0..2000 {
        match l.update(&mut r, &[0.0, 1.0], &[1.0]) {
            Ok(_) => {}
            Err(e) => {
                refused = Some((step, e));
                break;
            }
        }
    }
    let (step, e) = refused.expect("wind-up must be refused");
    assert!(matches!(e, OnlineError::Diverged(_)), "{e}");
    assert!(e.to_string().contains("forgetting"), "{e}");
    assert!(step > 700 && step < 900, "{step}");
    assert!(r.weights.iter().chain(&r.bias).all(|w| w.is_finite()));
}

#[test]
fn update_costs_follow_the_loops() {
    // RLS, D = 20, K = 1, joint intercept: n = 21: 20 + 210 + 420 + 147 + 21 + 1 = 819.
    let c = rls(1.0, 1.0).update_cost(20, 1);
    assert_eq!(c.multiply_adds, 819);
    assert_eq!(c.state_values, 210 + 84);
    // Quadratic in D, linear in K.
    // D = 100, K = 2: n = 101: 200 + 5050 + 10100 + 707 + 202 + 2.
    let big = rls(1.0, 1.0).update_cost(100, 2);
    assert_eq!(big.multiply_adds, 16_261);
    let lms = Learner::Lms(LmsParams::default()).update_cost(100, 2);
    assert_eq!(lms.multiply_adds, 200 + 101 + 202 + 2);
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(64))]
    /// For any small problem: the weights are the exponentially weighted ridge fit, P is the
    /// textbook recursion's and stays positive definite, the reported change norm is the
    /// change, and the version counts the updates.
    #[test]
    fn rls_invariants(
        dim in 1usize..6,
        outputs in 1usize..3,
        steps in 1usize..80,
        lambda in 0.9f64..=1.0,
        log_alpha in -2.0f64..2.0,
        seed in 0u64..1000,
    ) {
        let alpha = 10f64.powf(log_alpha);
        let (xs, ys) = stream(seed, steps, dim, outputs, 0.2);
        let n = dim + 1;
        let mut r = zero_readout(dim, outputs);
        let mut l = OnlineLearner::new(rls(lambda, alpha), dim, outputs).unwrap();
        let mut p = DMatrix::<f64>::identity(n, n) / alpha;
        for (i, (x, y)) in xs.iter().zip(&ys).enumerate() {
            let before: Vec<f64> = r.weights.iter().chain(&r.bias).copied().collect();
            let u = l.update(&mut r, x, y).unwrap();
            let after: Vec<f64> = r.weights.iter().chain(&r.bias).copied().collect();
            let change = before.iter().zip(&after).map(|(a, b)| (a - b).powi(2)).sum::<f64>().sqrt();
            prop_assert!((u.weight_change_norm - change).abs() <= 1e-9 * (1.0 + change));
            prop_assert_eq!(u.updates, i as u64 + 1);
            let phi = DVector::from_iterator(n, x.iter().copied().chain(std::iter::once(1.0)));
            let pi = &p * &phi;
            let k = &pi / (lambda + phi.dot(&pi));
            p = (&p - &k * pi.transpose()) / lambda;
        }
        prop_assert!(l.covariance_factor_diagonal().unwrap().iter().all(|d| *d > 0.0));
        let ud = DMatrix::from_row_slice(n, n, &l.covariance().unwrap());
        let tol = 1e-9 * (steps as f64).max(1.0);
        prop_assert!((&ud - &p).norm() <= tol * p.norm(), "P {:e}", (&ud - &p).norm() / p.norm());
        let want = weighted_ridge(&xs, &ys, lambda, alpha);
        for (c, w) in want.iter().enumerate() {
            let t = theta(&r, c);
            let scale = w.iter().map(|v| v * v).sum::<f64>().sqrt().max(1.0);
            let gap = t.iter().zip(w).map(|(a, b)| (a - b).powi(2)).sum::<f64>().sqrt();
            prop_assert!(gap <= tol * scale, "theta {c}: {gap:e}");
        }
    }
}
