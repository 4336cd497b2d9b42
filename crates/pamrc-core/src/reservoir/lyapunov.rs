//! The largest Lyapunov exponent of a scalar series, by the method of Rosenstein, Collins &
//! De Luca, "A practical method for calculating largest Lyapunov exponents from small data
//! sets", Physica D 65, 117 (1993), and the shape of a series' return map (u_n, u_{n+1}).
//!
//! Rosenstein's method (their Eqs. 1–11): delay-embed the series, X_i = (x_i, x_{i+J}, …,
//! x_{i+(m−1)J}); pair every X_j with its nearest neighbour X_ĵ at least a Theiler window w
//! steps away in time (|j − ĵ| > w, so a neighbour is not merely the next point of the same
//! stretch of trajectory); follow each pair k steps, d_j(k) = ‖X_{j+k} − X_{ĵ+k}‖; the mean
//! ⟨ln d_j(k)⟩ over j grows as λ₁·k while the pairs separate, so λ₁ (per step) is the
//! least-squares slope of that curve over a fitting range of k. The paper (experiment D)
//! calls the closed loop chaotic from its broad spectrum and its attractor; the issue asks for
//! this exponent as the quantitative test: positive for chaos, ≤ 0 for a periodic orbit.
//!
//! The fit starts at k = m (the embedding dimension), not 0: d_j(0) is the *smallest* of many
//! distances, and for k < m the embedded vectors still share coordinates with the matched
//! pair, so on a noisy series ⟨ln d⟩ rises over the first steps whatever the dynamics. Even
//! so, a noisy periodic orbit whose steps expand and contract in turn shows a short-time rise
//! while its pairs spread to the noise level: on the logistic map's period 4 (a = 3.5) with
//! uniform dynamic noise of ±0.001 the estimate is about +0.1 per step (period 2: +0.02),
//! against +0.30…0.38 for a = 3.7 with the same noise (derivative average 0.355). A positive
//! exponent confirms chaos where the classifier sees a broad spectrum; it does not replace it.

use serde::Serialize;

/// Settings of [`rosenstein`].
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct RosensteinParams {
    /// Embedding dimension m.
    pub embedding_dim: usize,
    /// Embedding lag J, steps.
    pub lag: usize,
    /// Theiler window w: neighbours are more than this many steps apart in time.
    pub theiler_window: usize,
    /// First k of the fit (≥ m: see the module doc).
    pub fit_from: usize,
    /// Last k of the fit.
    pub fit_to: usize,
}

impl RosensteinParams {
    /// Settings for a discrete map sampled once per step (experiments C and D, the logistic
    /// map at τ = 0.2 s): m = 2, J = 1, w = 10 steps, fit over k = 2…9 (at λ₁ ≈ ln 2 per step
    /// a pair 0.1 % of the attractor apart reaches its size in about 10 steps; chosen on the
    /// synthetic series of the tests, not on the twin).
    pub const MAP: RosensteinParams = RosensteinParams {
        embedding_dim: 2,
        lag: 1,
        theiler_window: 10,
        fit_from: 2,
        fit_to: 9,
    };
}

impl Default for RosensteinParams {
    fn default() -> Self {
        Self::MAP
    }
}

/// Distances below this fraction of the series' spread are taken as this (an exactly
/// recurring orbit has d = 0; ln 0 would be −∞).
pub const DISTANCE_FLOOR: f64 = 1e-12;

/// What [`rosenstein`] measured.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Lyapunov {
    /// λ₁ per step: the slope of ⟨ln d(k)⟩ over the fitting range.
    pub per_step: f64,
    /// ⟨ln d(k)⟩ for k = 0 … fit_to (the divergence curve).
    pub mean_log_divergence: Vec<f64>,
    /// Pairs averaged.
    pub pairs: usize,
    /// The settings used.
    pub params: RosensteinParams,
}

impl Lyapunov {
    /// λ₁ per second for steps of `tau_s`.
    pub fn per_second(&self, tau_s: f64) -> f64 {
        self.per_step / tau_s
    }
}

/// Why an exponent could not be estimated.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[non_exhaustive]
pub enum LyapunovError {
    /// Too few points for the embedding, the Theiler window and the horizon.
    #[error(
        "a series of {got} values is too short for Rosenstein's method with these settings (needs at least {need})"
    )]
    TooShort {
        /// Values given.
        got: usize,
        /// Values needed.
        need: usize,
    },
    /// Settings that cannot work (m = 0, J = 0, an empty fitting range).
    #[error("invalid Rosenstein settings: {0}")]
    Settings(String),
    /// NaN or infinite values.
    #[error("the series holds non-finite values")]
    NonFinite,
}

/// λ₁ of `x` by Rosenstein's method (module doc).
pub fn rosenstein(x: &[f64], params: &RosensteinParams) -> Result<Lyapunov, LyapunovError> {
    let RosensteinParams {
        embedding_dim: m,
        lag,
        theiler_window: w,
        fit_from,
        fit_to,
    } = *params;
    if m == 0 || lag == 0 || fit_to <= fit_from {
        return Err(LyapunovError::Settings(format!(
            "need m ≥ 1, J ≥ 1 and fit_from < fit_to; got m = {m}, J = {lag}, k = {fit_from}…{fit_to}"
        )));
    }
    if x.iter().any(|v| !v.is_finite()) {
        return Err(LyapunovError::NonFinite);
    }
    let span = (m - 1) * lag;
    // Points that can be followed fit_to steps.
    let need = span + fit_to + 2 * (w + 1) + 8;
    if x.len() < need {
        return Err(LyapunovError::TooShort { got: x.len(), need });
    }
    let points = x.len() - span - fit_to;
    let (lo, hi) = x
        .iter()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), &v| (a.min(v), b.max(v)));
    let floor = DISTANCE_FLOOR * (hi - lo).max(f64::MIN_POSITIVE);
    let dist = |i: usize, j: usize| -> f64 {
        let d2: f64 = (0..m).map(|c| (x[i + c * lag] - x[j + c * lag]).powi(2)).sum();
        d2.sqrt().max(floor)
    };
    let mut sums = vec![0.0; fit_to + 1];
    let mut pairs = 0usize;
    for i in 0..points {
        let nearest = (0..points)
            .filter(|&j| i.abs_diff(j) > w)
            .map(|j| (j, dist(i, j)))
            .min_by(|a, b| a.1.total_cmp(&b.1));
        let Some((j, _)) = nearest else { continue };
        for (k, s) in sums.iter_mut().enumerate() {
            *s += dist(i + k, j + k).ln();
        }
        pairs += 1;
    }
    if pairs == 0 {
        return Err(LyapunovError::TooShort { got: x.len(), need });
    }
    let curve: Vec<f64> = sums.iter().map(|s| s / pairs as f64).collect();
    let ks: Vec<f64> = (fit_from..=fit_to).map(|k| k as f64).collect();
    let ys = &curve[fit_from..=fit_to];
    let per_step = slope(&ks, ys);
    Ok(Lyapunov {
        per_step,
        mean_log_divergence: curve,
        pairs,
        params: *params,
    })
}

/// Least-squares slope of y on x.
fn slope(x: &[f64], y: &[f64]) -> f64 {
    let n = x.len() as f64;
    let mx = x.iter().sum::<f64>() / n;
    let my = y.iter().sum::<f64>() / n;
    let sxy: f64 = x.iter().zip(y).map(|(a, b)| (a - mx) * (b - my)).sum();
    let sxx: f64 = x.iter().map(|a| (a - mx).powi(2)).sum();
    sxy / sxx
}

/// Fixed points are looked for where the fitted return map crosses the diagonal; a point
/// u_n within this fraction of the series' range of the unstable one is "near" it.
pub const NEAR_FIXED_POINT_FRACTION: f64 = 0.05;
/// The cubic's residual variance must be at most this fraction of the parabola's for the
/// map to be cubic-like (the cubic term explains at least half of what a parabola leaves).
pub const CUBIC_RESIDUAL_RATIO: f64 = 0.5;
/// ... and the cubic must explain at least this share of the variance of u_{n+1} (the
/// points lie on a curve: a one-dimensional attractor in the delay coordinate).
pub const CUBIC_MIN_R2: f64 = 0.8;
/// A hole: the share of points near the unstable fixed point is below this fraction of the
/// share a uniform spread over the range would put there (2·[`NEAR_FIXED_POINT_FRACTION`]).
pub const HOLE_FRACTION: f64 = 0.5;

/// The return map (u_n, u_{n+1}) of a window fitted by a parabola and a cubic (paper,
/// experiment D: "The chaotic attractor in the delay coordinate had an alternative shape,
/// similar to a cubic function, to the logistic map. In addition, dynamics had an unstable
/// fixed point near y_{t+1} = y_t, as there was a hole at the intersection of y_{t+1} = y_t
/// and the attractor.").
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ReturnMap {
    /// Pairs (u_n, u_{n+1}).
    pub points: usize,
    /// R² of the least-squares parabola u_{n+1} = c₀ + c₁u_n + c₂u_n².
    pub quadratic_r2: f64,
    /// R² of the least-squares cubic.
    pub cubic_r2: f64,
    /// The cubic's coefficients c₀ … c₃ (u in MPa).
    pub cubic: [f64; 4],
    /// Critical points of the cubic inside the range of u_n, MPa.
    pub turning_points_mpa: Vec<f64>,
    /// Cubic-like: R²_cubic ≥ [`CUBIC_MIN_R2`], its residual at most [`CUBIC_RESIDUAL_RATIO`]
    /// of the parabola's, and two turning points inside the range (an S, not a parabola).
    pub cubic_like: bool,
    /// The unstable fixed point of the cubic (crossing of the diagonal inside the range with
    /// |slope| > 1; the one nearest the middle of the range when several), MPa.
    pub unstable_fixed_point_mpa: Option<f64>,
    /// The cubic's slope there.
    pub fixed_point_slope: Option<f64>,
    /// Share of the points u_n within [`NEAR_FIXED_POINT_FRACTION`] of the range of it.
    pub near_fixed_point_share: Option<f64>,
    /// The share a uniform spread over the range would put there (for comparison).
    pub uniform_share: f64,
    /// A hole at the fixed point: the share below [`HOLE_FRACTION`] of the uniform one.
    pub hole: Option<bool>,
}

/// Least-squares polynomial of degree `deg` through (x, y), coefficients lowest first, and
/// its R²; `None` when the fit is singular. Solved in a centred and scaled x for conditioning.
fn polyfit(x: &[f64], y: &[f64], deg: usize) -> Option<(Vec<f64>, f64)> {
    let n = x.len();
    let mx = x.iter().sum::<f64>() / n as f64;
    let sx = (x.iter().map(|v| (v - mx).powi(2)).sum::<f64>() / n as f64).sqrt();
    // A NaN spread is no spread (not fitted either).
    let spread = sx.is_finite() && sx > 1e-12 * (1.0 + mx.abs());
    if !spread || n <= deg + 1 {
        return None;
    }
    let a = nalgebra::DMatrix::from_fn(n, deg + 1, |i, j| ((x[i] - mx) / sx).powi(j as i32));
    let b = nalgebra::DVector::from_column_slice(y);
    let svd = a.clone().svd(true, true);
    let c = svd.solve(&b, 1e-12).ok()?;
    let fitted = &a * &c;
    let my = y.iter().sum::<f64>() / n as f64;
    let ss_tot: f64 = y.iter().map(|v| (v - my).powi(2)).sum();
    let ss_res: f64 = y.iter().zip(fitted.iter()).map(|(a, b)| (a - b).powi(2)).sum();
    if ss_tot <= 0.0 {
        return None;
    }
    // Back to powers of x: Σ c_j ((x − mx)/sx)^j expanded.
    let mut coef = vec![0.0; deg + 1];
    for (j, cj) in c.iter().enumerate() {
        // ((x − mx)/sx)^j = Σ_k binom(j,k) x^k (−mx)^(j−k) / sx^j
        for (k, slot) in coef.iter_mut().enumerate().take(j + 1) {
            *slot += cj * binomial(j, k) * (-mx).powi((j - k) as i32) / sx.powi(j as i32);
        }
    }
    Some((coef, 1.0 - ss_res / ss_tot))
}

fn binomial(n: usize, k: usize) -> f64 {
    (0..k).fold(1.0, |acc, i| acc * (n - i) as f64 / (i + 1) as f64)
}

/// The return map of `u` (module doc; `None` for fewer than 10 points or a flat series).
pub fn return_map(u: &[f64]) -> Option<ReturnMap> {
    if u.len() < 10 || u.iter().any(|v| !v.is_finite()) {
        return None;
    }
    let x = &u[..u.len() - 1];
    let y = &u[1..];
    let (_, quadratic_r2) = polyfit(x, y, 2)?;
    let (c, cubic_r2) = polyfit(x, y, 3)?;
    let cubic = [c[0], c[1], c[2], c[3]];
    let (lo, hi) = x
        .iter()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), &v| (a.min(v), b.max(v)));
    let inside = |v: f64| v.is_finite() && v > lo && v < hi;
    let f = |v: f64| cubic[0] + cubic[1] * v + cubic[2] * v * v + cubic[3] * v * v * v;
    let df = |v: f64| cubic[1] + 2.0 * cubic[2] * v + 3.0 * cubic[3] * v * v;
    // f'(v) = 0: 3c₃v² + 2c₂v + c₁ = 0.
    let turning_points_mpa: Vec<f64> = quadratic_roots(3.0 * cubic[3], 2.0 * cubic[2], cubic[1])
        .into_iter()
        .filter(|v| inside(*v))
        .collect();
    let cubic_like = cubic_r2 >= CUBIC_MIN_R2
        && (1.0 - cubic_r2) <= CUBIC_RESIDUAL_RATIO * (1.0 - quadratic_r2)
        && turning_points_mpa.len() == 2;
    // Fixed points: f(v) − v = 0 on a fine grid of the range, refined by bisection.
    let g = |v: f64| f(v) - v;
    let grid = 400;
    let mut fixed = Vec::new();
    for i in 0..grid {
        let (mut a, mut b) = (
            lo + (hi - lo) * i as f64 / grid as f64,
            lo + (hi - lo) * (i + 1) as f64 / grid as f64,
        );
        if g(a) == 0.0 {
            fixed.push(a);
            continue;
        }
        if g(a).signum() == g(b).signum() {
            continue;
        }
        for _ in 0..60 {
            let mid = 0.5 * (a + b);
            if g(a).signum() == g(mid).signum() {
                a = mid;
            } else {
                b = mid;
            }
        }
        fixed.push(0.5 * (a + b));
    }
    let middle = 0.5 * (lo + hi);
    let unstable = fixed
        .into_iter()
        .filter(|v| df(*v).abs() > 1.0)
        .min_by(|a, b| (a - middle).abs().total_cmp(&(b - middle).abs()));
    let band = NEAR_FIXED_POINT_FRACTION * (hi - lo);
    let near = unstable.map(|p| x.iter().filter(|v| (**v - p).abs() <= band).count() as f64 / x.len() as f64);
    let uniform_share = 2.0 * NEAR_FIXED_POINT_FRACTION;
    Some(ReturnMap {
        points: x.len(),
        quadratic_r2,
        cubic_r2,
        cubic,
        turning_points_mpa,
        cubic_like,
        unstable_fixed_point_mpa: unstable,
        fixed_point_slope: unstable.map(df),
        near_fixed_point_share: near,
        uniform_share,
        hole: near.map(|s| s < HOLE_FRACTION * uniform_share),
    })
}

/// Real roots of a v² + b v + c (a linear equation when a = 0).
fn quadratic_roots(a: f64, b: f64, c: f64) -> Vec<f64> {
    if a.abs() < 1e-300 {
        return if b.abs() < 1e-300 { Vec::new() } else { vec![-c / b] };
    }
    let disc = b * b - 4.0 * a * c;
    if disc < 0.0 {
        return Vec::new();
    }
    let q = -0.5 * (b + b.signum() * disc.sqrt());
    let mut r = vec![q / a];
    if q != 0.0 {
        r.push(c / q);
    }
    r
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::pam::noise;
    use rand::Rng;

    fn logistic(a: f64, y0: f64, n: usize, burn: usize) -> Vec<f64> {
        let mut y = y0;
        for _ in 0..burn {
            y = a * y * (1.0 - y);
        }
        (0..n)
            .map(|_| {
                y = a * y * (1.0 - y);
                y
            })
            .collect()
    }

    /// The exponent of a 1-D map by Oseledets' time average ⟨ln |f'(y_n)|⟩ (exact for
    /// the map, independent of Rosenstein's method).
    fn derivative_average(a: f64, n: usize) -> f64 {
        let y = logistic(a, 0.3, n, 1000);
        y.iter().map(|v| (a * (1.0 - 2.0 * v)).abs().ln()).sum::<f64>() / n as f64
    }

    #[test]
    fn the_logistic_map_at_r_4_has_exponent_ln_2() {
        // Known exactly: λ₁ = ln 2 for y → 4y(1 − y) (e.g. Ott, Chaos in Dynamical Systems).
        let y = logistic(4.0, 0.3, 1000, 100);
        let l = rosenstein(&y, &RosensteinParams::MAP).unwrap();
        let ln2 = std::f64::consts::LN_2;
        assert!(
            (l.per_step - ln2).abs() < 0.1 * ln2,
            "λ₁ = {} (ln 2 = {ln2})",
            l.per_step
        );
        assert!(l.pairs > 900);
        assert!((l.per_second(0.2) - l.per_step / 0.2).abs() < 1e-12);
    }

    #[test]
    fn the_logistic_map_at_r_3_7_matches_its_derivative_average() {
        // Closed-loop windows are 1000 steps of the map scaled to MPa with a little noise.
        let exact = derivative_average(3.7, 1_000_000);
        assert!((exact - 0.355).abs() < 0.005, "{exact}");
        let mut rng = noise::stream(4, "test/lyapunov");
        let u: Vec<f64> = logistic(3.7, 0.3, 1000, 100)
            .into_iter()
            .map(|y| 0.1 + 0.4 * y + 0.001 * (rng.random::<f64>() - 0.5))
            .collect();
        let l = rosenstein(&u, &RosensteinParams::MAP).unwrap();
        assert!(l.per_step > 0.0);
        assert!(
            (l.per_step - exact).abs() < 0.25 * exact,
            "λ₁ = {} vs {exact}",
            l.per_step
        );
    }

    #[test]
    fn periodic_orbits_do_not_diverge() {
        // Period 4 at r = 3.5 from off the orbit: the transient contracts, the orbit recurs
        // exactly (distance floored), so ⟨ln d⟩ never rises.
        let y = logistic(3.5, 0.3, 1000, 0);
        let l = rosenstein(&y, &RosensteinParams::MAP).unwrap();
        assert!(l.per_step <= 0.0, "{}", l.per_step);
        // Period 2 driven by noise at every iterate (dynamic noise, as in a closed loop):
        // pairs stay at the noise level (the module doc has period 4's short-time bias).
        let mut rng = noise::stream(5, "test/lyapunov-p2");
        let mut v = 0.5;
        let noisy: Vec<f64> = (0..1000)
            .map(|_| {
                v = (3.2 * v * (1.0 - v) + 0.002 * (rng.random::<f64>() - 0.5)).clamp(0.0, 1.0);
                v
            })
            .collect();
        let l = rosenstein(&noisy, &RosensteinParams::MAP).unwrap();
        assert!(l.per_step < 0.05, "{}", l.per_step);
        // A limit cycle that is no cycle on the step grid (12.3 steps).
        let sine: Vec<f64> = (0..1000)
            .map(|n| 0.3 + 0.2 * (n as f64 * std::f64::consts::TAU / 12.3).sin())
            .collect();
        let l = rosenstein(&sine, &RosensteinParams::MAP).unwrap();
        assert!(l.per_step.abs() < 0.01, "{}", l.per_step);
    }

    #[test]
    fn bad_series_and_settings_are_errors() {
        assert!(matches!(
            rosenstein(&[0.1; 20], &RosensteinParams::MAP),
            Err(LyapunovError::TooShort { .. })
        ));
        let mut y = logistic(4.0, 0.3, 200, 10);
        y[7] = f64::NAN;
        assert_eq!(rosenstein(&y, &RosensteinParams::MAP), Err(LyapunovError::NonFinite));
        let bad = RosensteinParams {
            fit_to: 1,
            ..RosensteinParams::MAP
        };
        assert!(matches!(
            rosenstein(&logistic(4.0, 0.3, 200, 10), &bad),
            Err(LyapunovError::Settings(_))
        ));
    }

    #[test]
    fn the_logistic_return_map_is_a_parabola_and_a_cubic_map_is_cubic_like() {
        let y = logistic(3.7, 0.3, 1000, 100);
        let rm = return_map(&y).unwrap();
        assert!(rm.quadratic_r2 > 0.999_999, "{}", rm.quadratic_r2);
        assert!(!rm.cubic_like, "{rm:?}");
        // Its unstable fixed point 1 − 1/a, slope 2 − a.
        let p = rm.unstable_fixed_point_mpa.unwrap();
        assert!((p - (1.0 - 1.0 / 3.7)).abs() < 1e-6, "{p}");
        assert!((rm.fixed_point_slope.unwrap() - (2.0 - 3.7)).abs() < 1e-5);
        // A chaotic cubic map x → r x (1 − x²) on [−1, 1] (r = 2.6): two turning points, an
        // unstable fixed point at 0 with slope r.
        let mut x = 0.3;
        let cubic: Vec<f64> = (0..2000)
            .map(|_| {
                x = 2.6 * x * (1.0 - x * x);
                x
            })
            .skip(100)
            .collect();
        let rm = return_map(&cubic).unwrap();
        assert!(rm.cubic_like, "{rm:?}");
        assert_eq!(rm.turning_points_mpa.len(), 2);
        assert!(rm.unstable_fixed_point_mpa.unwrap().abs() < 1e-6);
        assert!((rm.fixed_point_slope.unwrap() - 2.6).abs() < 1e-6);
        assert!(return_map(&[0.3; 50]).is_none());
    }

    #[test]
    fn a_hole_at_the_fixed_point_is_seen() {
        // The share near the logistic map's unstable fixed point, counted directly.
        let y = logistic(3.7, 0.3, 1000, 100);
        let rm = return_map(&y).unwrap();
        let p = rm.unstable_fixed_point_mpa.unwrap();
        let (lo, hi) = y[..999]
            .iter()
            .fold((1.0f64, 0.0f64), |(a, b), &v| (a.min(v), b.max(v)));
        let band = NEAR_FIXED_POINT_FRACTION * (hi - lo);
        let share = y[..999].iter().filter(|v| (**v - p).abs() <= band).count() as f64 / 999.0;
        assert!((rm.near_fixed_point_share.unwrap() - share).abs() < 1e-12);
        assert_eq!(rm.hole, Some(share < HOLE_FRACTION * rm.uniform_share));
    }
}
