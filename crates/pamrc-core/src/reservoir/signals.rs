//! Input signals (paper Eq. 1-2, 9-10; spec 2 and 4) and the tasks' target maps.
//!
//! A [`Signal`] generates a [`SignalSeries`]: the raw trajectory (sin, ζ, logistic y, Rössler
//! y₁, NARMA2 input s) and the command pressure u_n in MPa that drives the muscle.

use rand::Rng;
use serde::{Deserialize, Serialize};

use super::ReservoirError;
use crate::pam::noise;

/// Warm-up iterations of the logistic map before n = 0, so the series starts on the attractor.
const LOGISTIC_BURN_IN: usize = 1000;
/// Rössler integration step (spec 4).
const ROSSLER_DT: f64 = 0.01;
/// Rössler transient discarded, time units (spec 4).
const ROSSLER_DISCARD_T: f64 = 200.0;
/// Largest Rössler sample interval, time units: 10⁴ RK4 steps per sample. The attractor's
/// mean period is ~6 time units (spec 4 samples every 0.5), so a longer interval only
/// aliases the signal, and each sample costs interval/dt integration steps.
pub const MAX_ROSSLER_SAMPLE_INTERVAL: f64 = 100.0;
/// Most RK4 steps one Rössler series may take (samples × interval/dt plus the transient):
/// 2·10⁸, a few seconds; beyond it generation is refused before it starts.
pub const MAX_ROSSLER_RK4_STEPS: u128 = 200_000_000;

/// An input signal. Pressures in MPa; the random ones draw from the named stream
/// `input/<kind>` of the experiment's seed.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum Signal {
    /// Paper Eq. 1-2: u_n = offset + amplitude · sin(2π τ n / T).
    Sine {
        /// A, MPa.
        amplitude_mpa: f64,
        /// B, MPa.
        offset_mpa: f64,
        /// T, s.
        period_s: f64,
    },
    /// u_n i.i.d. U[low, high] MPa; raw = ζ_n ∈ [−1, 1] with u_n = mid + half-width · ζ_n.
    Uniform {
        /// Lowest pressure, MPa.
        low_mpa: f64,
        /// Highest pressure, MPa.
        high_mpa: f64,
    },
    /// Logistic map (paper Eq. 9) y_{n+1} = a y_n (1 − y_n), mapped to [low, high] MPa by the
    /// empirical extremes of the trajectory (spec 4).
    Logistic {
        /// a.
        a: f64,
        /// y₀ before the burn-in.
        y0: f64,
        /// Pressure of the trajectory's minimum, MPa.
        low_mpa: f64,
        /// Pressure of the trajectory's maximum, MPa.
        high_mpa: f64,
    },
    /// Rössler system (paper Eq. 10), y₁ sampled every `sample_interval` time units, one
    /// sample per step, mapped to [low, high] MPa by its empirical extremes (spec 4).
    Rossler {
        /// a.
        a: f64,
        /// b.
        b: f64,
        /// c.
        c: f64,
        /// Time units between samples.
        sample_interval: f64,
        /// Pressure of the minimum, MPa.
        low_mpa: f64,
        /// Pressure of the maximum, MPa.
        high_mpa: f64,
    },
    /// NARMA2 input (spec 4, Eq. 29): s_n i.i.d. U[low, high] applied directly as pressure.
    Narma2 {
        /// Lowest input, MPa.
        low_mpa: f64,
        /// Highest input, MPa.
        high_mpa: f64,
    },
    /// An explicit pressure sequence, MPa; shorter than the run is an error.
    Sequence {
        /// u_0, u_1, ...
        values_mpa: Vec<f64>,
    },
    /// A constant pressure, MPa.
    Constant {
        /// u, MPa.
        pressure_mpa: f64,
    },
}

/// A generated series: raw trajectory and command pressure, step by step.
#[derive(Debug, Clone, PartialEq)]
pub struct SignalSeries {
    /// The raw trajectory (target space).
    pub raw: Vec<f64>,
    /// u_n, MPa.
    pub pressure_mpa: Vec<f64>,
    /// Affine map raw → pressure: p = scale · raw + offset.
    pub scale: f64,
    /// Offset of the affine map, MPa.
    pub offset_mpa: f64,
}

impl SignalSeries {
    /// Maps a pressure back to the raw (target) space.
    pub fn raw_from_pressure(&self, pressure_mpa: f64) -> f64 {
        (pressure_mpa - self.offset_mpa) / self.scale
    }

    fn affine(raw: Vec<f64>, scale: f64, offset_mpa: f64) -> Self {
        let pressure_mpa = raw.iter().map(|r| scale * r + offset_mpa).collect();
        Self {
            raw,
            pressure_mpa,
            scale,
            offset_mpa,
        }
    }

    /// Maps `raw` onto [low, high] by its own extremes.
    fn stretched(raw: Vec<f64>, low: f64, high: f64) -> Self {
        let (lo, hi) = raw
            .iter()
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), &v| (a.min(v), b.max(v)));
        let scale = if hi > lo { (high - low) / (hi - lo) } else { 0.0 };
        Self::affine(raw, scale, low - scale * lo)
    }
}

fn finite(name: &str, v: f64) -> Result<(), ReservoirError> {
    if v.is_finite() {
        Ok(())
    } else {
        Err(ReservoirError::InvalidSignal(format!("{name} must be finite, got {v}")))
    }
}

impl Signal {
    /// Paper Eq. 1-2 with the paper's values: A = 0.2, B = 0.3 MPa, T = 1.2 s.
    pub fn paper_sine() -> Self {
        Signal::Sine {
            amplitude_mpa: 0.2,
            offset_mpa: 0.3,
            period_s: 1.2,
        }
    }

    /// Checks the signal's numbers.
    pub fn check(&self) -> Result<(), ReservoirError> {
        match self {
            Signal::Sine {
                amplitude_mpa,
                offset_mpa,
                period_s,
            } => {
                finite("amplitude_mpa", *amplitude_mpa)?;
                finite("offset_mpa", *offset_mpa)?;
                if !(period_s.is_finite() && *period_s > 0.0) {
                    return Err(ReservoirError::InvalidSignal(format!(
                        "period_s must be > 0, got {period_s}"
                    )));
                }
            }
            Signal::Uniform { low_mpa, high_mpa } | Signal::Narma2 { low_mpa, high_mpa } => {
                finite("low_mpa", *low_mpa)?;
                finite("high_mpa", *high_mpa)?;
                if high_mpa < low_mpa {
                    return Err(ReservoirError::InvalidSignal(format!(
                        "high_mpa ({high_mpa}) must be >= low_mpa ({low_mpa})"
                    )));
                }
            }
            Signal::Logistic {
                a,
                y0,
                low_mpa,
                high_mpa,
            } => {
                finite("a", *a)?;
                finite("low_mpa", *low_mpa)?;
                finite("high_mpa", *high_mpa)?;
                let y0_inside = *y0 > 0.0 && *y0 < 1.0;
                if !(0.0..=4.0).contains(a) || !y0_inside {
                    return Err(ReservoirError::InvalidSignal(format!(
                        "logistic map needs 0 <= a <= 4 and 0 < y0 < 1, got a={a}, y0={y0}"
                    )));
                }
            }
            Signal::Rossler {
                a,
                b,
                c,
                sample_interval,
                low_mpa,
                high_mpa,
            } => {
                for (n, v) in [
                    ("a", a),
                    ("b", b),
                    ("c", c),
                    ("low_mpa", low_mpa),
                    ("high_mpa", high_mpa),
                ] {
                    finite(n, *v)?;
                }
                if !(sample_interval.is_finite() && *sample_interval > 0.0) {
                    return Err(ReservoirError::InvalidSignal(format!(
                        "sample_interval must be > 0, got {sample_interval}"
                    )));
                }
                if *sample_interval > MAX_ROSSLER_SAMPLE_INTERVAL {
                    return Err(ReservoirError::InvalidSignal(format!(
                        "sample_interval must be at most {MAX_ROSSLER_SAMPLE_INTERVAL} time units (limit max_rossler_sample_interval), got {sample_interval}"
                    )));
                }
            }
            Signal::Sequence { values_mpa } => {
                if let Some((i, v)) = values_mpa.iter().enumerate().find(|(_, v)| !v.is_finite()) {
                    return Err(ReservoirError::InvalidSignal(format!(
                        "sequence value {i} is not finite ({v})"
                    )));
                }
            }
            Signal::Constant { pressure_mpa } => finite("pressure_mpa", *pressure_mpa)?,
        }
        Ok(())
    }

    /// The work of generating `steps` values, in elementary iterations: one per value, plus
    /// the logistic burn-in, or the RK4 steps of a Rössler series (its transient and
    /// interval/dt steps per sample). What a caller bounds before it generates.
    pub fn work(&self, steps: usize) -> u128 {
        let n = steps as u128;
        match self {
            Signal::Logistic { .. } => n + LOGISTIC_BURN_IN as u128,
            Signal::Rossler { sample_interval, .. } => {
                let per_sample = rossler_steps_per_sample(*sample_interval);
                n.saturating_mul(per_sample) + (ROSSLER_DISCARD_T / ROSSLER_DT).round() as u128
            }
            _ => n,
        }
    }

    /// Generates `steps` values for a muscle stepped every `tau_s`, random draws from `seed`.
    pub fn generate(&self, steps: usize, tau_s: f64, seed: u64) -> Result<SignalSeries, ReservoirError> {
        self.check()?;
        if matches!(self, Signal::Rossler { .. }) && self.work(steps) > MAX_ROSSLER_RK4_STEPS {
            return Err(ReservoirError::InvalidSignal(format!(
                "a Rössler series of {steps} samples takes {} RK4 steps, more than the {MAX_ROSSLER_RK4_STEPS} allowed; use fewer steps or a shorter sample_interval",
                self.work(steps)
            )));
        }
        Ok(match self {
            Signal::Sine {
                amplitude_mpa,
                offset_mpa,
                period_s,
            } => {
                // Eq. 2: u_n = sin(2π τ n / T); Eq. 1: u(t) = A u_n + B.
                let raw = (0..steps)
                    .map(|n| (2.0 * std::f64::consts::PI * tau_s * n as f64 / period_s).sin())
                    .collect();
                SignalSeries::affine(raw, *amplitude_mpa, *offset_mpa)
            }
            Signal::Uniform { low_mpa, high_mpa } => {
                let mut rng = noise::stream(seed, "input/uniform");
                let raw = (0..steps).map(|_| rng.random_range(-1.0..=1.0)).collect();
                SignalSeries::affine(raw, (high_mpa - low_mpa) / 2.0, (high_mpa + low_mpa) / 2.0)
            }
            Signal::Logistic {
                a,
                y0,
                low_mpa,
                high_mpa,
            } => {
                let mut y = *y0;
                for _ in 0..LOGISTIC_BURN_IN {
                    y = a * y * (1.0 - y);
                }
                let raw = (0..steps)
                    .map(|_| {
                        let v = y;
                        y = a * y * (1.0 - y);
                        v
                    })
                    .collect();
                SignalSeries::stretched(raw, *low_mpa, *high_mpa)
            }
            Signal::Rossler {
                a,
                b,
                c,
                sample_interval,
                low_mpa,
                high_mpa,
            } => {
                let raw = rossler_y1(*a, *b, *c, *sample_interval, steps);
                SignalSeries::stretched(raw, *low_mpa, *high_mpa)
            }
            Signal::Narma2 { low_mpa, high_mpa } => {
                let mut rng = noise::stream(seed, "input/narma2");
                let raw = (0..steps).map(|_| rng.random_range(*low_mpa..=*high_mpa)).collect();
                SignalSeries::affine(raw, 1.0, 0.0)
            }
            Signal::Sequence { values_mpa } => {
                if values_mpa.len() < steps {
                    return Err(ReservoirError::InvalidSignal(format!(
                        "sequence has {} values but {steps} steps were asked for",
                        values_mpa.len()
                    )));
                }
                SignalSeries::affine(values_mpa[..steps].to_vec(), 1.0, 0.0)
            }
            Signal::Constant { pressure_mpa } => SignalSeries::affine(vec![*pressure_mpa; steps], 1.0, 0.0),
        })
    }
}

/// Rössler y₁ (paper Eq. 10) by RK4 at dt = 0.01 from (1, 1, 1), transient t < 200 dropped,
/// one sample every `sample_interval` time units (spec 4).
pub fn rossler_y1(a: f64, b: f64, c: f64, sample_interval: f64, samples: usize) -> Vec<f64> {
    let f = |y: [f64; 3]| [-y[1] - y[2], y[0] + a * y[1], b + y[0] * y[2] - c * y[2]];
    let add = |y: [f64; 3], k: [f64; 3], h: f64| [y[0] + h * k[0], y[1] + h * k[1], y[2] + h * k[2]];
    let mut y = [1.0, 1.0, 1.0];
    let h = ROSSLER_DT;
    let rk4 = |y: &mut [f64; 3]| {
        let k1 = f(*y);
        let k2 = f(add(*y, k1, h / 2.0));
        let k3 = f(add(*y, k2, h / 2.0));
        let k4 = f(add(*y, k3, h));
        for i in 0..3 {
            y[i] += h / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i]);
        }
    };
    for _ in 0..(ROSSLER_DISCARD_T / h).round() as usize {
        rk4(&mut y);
    }
    let per_sample = rossler_steps_per_sample(sample_interval) as usize;
    let mut out = Vec::with_capacity(samples);
    for _ in 0..samples {
        out.push(y[0]);
        for _ in 0..per_sample {
            rk4(&mut y);
        }
    }
    out
}

/// RK4 steps between two Rössler samples (at least one); saturates for absurd intervals.
fn rossler_steps_per_sample(sample_interval: f64) -> u128 {
    let steps = (sample_interval / ROSSLER_DT).round().max(1.0);
    if steps.is_finite() && steps < u64::MAX as f64 {
        steps as u128
    } else {
        u128::MAX
    }
}

/// NARMA2 target (spec Eq. 29): y_{n+1} = 0.4 y_n + 0.4 y_n y_{n−1} + 0.6 s_n³ + 0.1, y₀ = y₋₁ = 0.
/// Element n of the result is y_{n+1}, the value the reservoir must give after seeing s_n.
pub fn narma2_target(inputs: &[f64]) -> Vec<f64> {
    let (mut y_prev, mut y) = (0.0, 0.0);
    inputs
        .iter()
        .map(|s| {
            let next = 0.4 * y + 0.4 * y * y_prev + 0.6 * s * s * s + 0.1;
            y_prev = y;
            y = next;
            next
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sine_is_eq_1_2() {
        let s = Signal::paper_sine().generate(13, 0.1, 0).unwrap();
        assert!((s.pressure_mpa[0] - 0.3).abs() < 1e-12);
        assert!((s.pressure_mpa[3] - 0.5).abs() < 1e-12); // quarter period: 3 steps of 12
        assert!((s.pressure_mpa[9] - 0.1).abs() < 1e-12);
        assert!((s.pressure_mpa[12] - 0.3).abs() < 1e-12);
    }

    #[test]
    fn logistic_is_on_the_map_and_scaled() {
        let s = Signal::Logistic {
            a: 3.7,
            y0: 0.3,
            low_mpa: 0.1,
            high_mpa: 0.5,
        }
        .generate(500, 0.2, 0)
        .unwrap();
        for w in s.raw.windows(2) {
            assert!((w[1] - 3.7 * w[0] * (1.0 - w[0])).abs() < 1e-12);
        }
        let (lo, hi) = s
            .pressure_mpa
            .iter()
            .fold((9.0f64, -9.0f64), |(a, b), &v| (a.min(v), b.max(v)));
        assert!((lo - 0.1).abs() < 1e-12 && (hi - 0.5).abs() < 1e-12);
        // Spec 4: a = 3.7 gives y in [0.257, 0.925].
        let (ylo, yhi) = s.raw.iter().fold((9.0f64, -9.0f64), |(a, b), &v| (a.min(v), b.max(v)));
        assert!((ylo - 0.257).abs() < 0.01 && (yhi - 0.925).abs() < 0.003, "{ylo} {yhi}");
        assert!((s.raw_from_pressure(s.pressure_mpa[10]) - s.raw[10]).abs() < 1e-12);
    }

    #[test]
    fn logistic_3_5_has_period_4() {
        let s = Signal::Logistic {
            a: 3.5,
            y0: 0.3,
            low_mpa: 0.1,
            high_mpa: 0.5,
        }
        .generate(8, 0.2, 0)
        .unwrap();
        for i in 0..4 {
            assert!((s.raw[i] - s.raw[i + 4]).abs() < 1e-9);
        }
    }

    #[test]
    fn rossler_range_and_period() {
        let y = rossler_y1(0.2, 0.2, 5.7, 0.5, 4000);
        let (lo, hi) = y.iter().fold((99.0f64, -99.0f64), |(a, b), &v| (a.min(v), b.max(v)));
        // Spec 4: y₁ ≈ [−9.1, 11.4]; mean period about 12 samples.
        assert!((lo + 9.1).abs() < 1.0 && (hi - 11.4).abs() < 1.0, "{lo} {hi}");
        let ups = y.windows(2).filter(|w| w[0] < 0.0 && w[1] >= 0.0).count();
        let period = 4000.0 / ups as f64;
        assert!((period - 12.0).abs() < 1.0, "{period}");
    }

    #[test]
    fn narma2_hand_values() {
        let t = narma2_target(&[0.5, 0.0, 0.2]);
        let y1 = 0.6 * 0.125 + 0.1;
        let y2 = 0.4 * y1 + 0.1;
        let y3 = 0.4 * y2 + 0.4 * y2 * y1 + 0.6 * 0.008 + 0.1;
        assert!((t[0] - y1).abs() < 1e-15 && (t[1] - y2).abs() < 1e-15 && (t[2] - y3).abs() < 1e-15);
    }

    #[test]
    fn uniform_is_seeded_and_in_range() {
        let sig = Signal::Uniform {
            low_mpa: 0.1,
            high_mpa: 0.5,
        };
        let a = sig.generate(1000, 0.1, 5).unwrap();
        let b = sig.generate(1000, 0.1, 5).unwrap();
        assert_eq!(a, b);
        assert!(a.pressure_mpa.iter().all(|&u| (0.1..=0.5).contains(&u)));
        assert_ne!(a, sig.generate(1000, 0.1, 6).unwrap());
    }

    #[test]
    fn bad_signals_are_refused() {
        assert!(Signal::Sine {
            amplitude_mpa: 0.2,
            offset_mpa: 0.3,
            period_s: 0.0
        }
        .generate(3, 0.1, 0)
        .is_err());
        assert!(Signal::Constant { pressure_mpa: f64::NAN }.generate(3, 0.1, 0).is_err());
        assert!(Signal::Sequence { values_mpa: vec![0.1] }.generate(3, 0.1, 0).is_err());
    }

    #[test]
    fn rossler_cost_is_bounded_before_generation() {
        // Regression: sample_interval 1e12 ran RK4 for ~10¹⁴ steps per sample.
        let r = |sample_interval: f64| Signal::Rossler {
            a: 0.2,
            b: 0.2,
            c: 5.7,
            sample_interval,
            low_mpa: 0.1,
            high_mpa: 0.5,
        };
        for si in [1e12, 1e6, f64::MAX] {
            let e = r(si).generate(10, 0.1, 0).unwrap_err().to_string();
            assert!(e.contains("at most 100"), "{e}");
        }
        let e = r(100.0).generate(1_000_000, 0.1, 0).unwrap_err().to_string();
        assert!(e.contains("RK4 steps"), "{e}");
        assert_eq!(r(0.5).work(10), 10 * 50 + 20_000);
    }
}
