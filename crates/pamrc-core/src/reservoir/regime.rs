//! Classification of closed-loop dynamics per load window (Fig. 7): static, periodic with K
//! distinct visits, or chaotic. Thresholds are in MPa and sized to the twin's closed-loop
//! noise (about 0.01-0.03 MPa of jitter on the commands).

use serde::{Serialize, Serializer};

use crate::reservoir::metrics::{clusters, local_extrema, mean_std, welch};

/// Below this standard deviation of u_n the loop is static, MPa.
pub const STATIC_STD_MPA: f64 = 0.01;
/// A map orbit has period K if RMS(u_{n+K} − u_n) is below this fraction of std(u).
pub const RECURRENCE_FRACTION: f64 = 0.25;
/// Longest period searched.
pub const MAX_PERIOD: usize = 32;
/// Maxima of an oscillation closer than this belong to one branch, MPa.
pub const MAXIMA_GAP_MPA: f64 = 0.03;
/// A branch of maxima must hold at least this share of them.
pub const BRANCH_SHARE: f64 = 0.1;
/// Branches must together hold this share of the maxima for the motion to be periodic.
pub const PERIODIC_COVERAGE: f64 = 0.8;
/// Relative half-width of a spectral peak.
pub const PEAK_BAND: f64 = 0.15;
/// Harmonics counted with the dominant frequency.
pub const HARMONICS: usize = 3;
/// Spectral concentration above which an oscillation is periodic.
pub const PERIODIC_CONCENTRATION: f64 = 0.5;

/// Dynamics of one load window.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Regime {
    /// The command settles (a fixed point).
    Static,
    /// Period K (maps: K steps; oscillations: K distinct maxima per cycle).
    Periodic(usize),
    /// Neither.
    Chaotic,
}

impl std::fmt::Display for Regime {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Regime::Static => write!(f, "static"),
            Regime::Periodic(k) => write!(f, "periodic:{k}"),
            Regime::Chaotic => write!(f, "chaotic"),
        }
    }
}

impl Serialize for Regime {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        s.collect_str(self)
    }
}

/// Regime of a map-like sequence (logistic tasks): static, the smallest K ≤ [`MAX_PERIOD`]
/// with RMS(u_{n+K} − u_n) < [`RECURRENCE_FRACTION`]·std(u), or chaotic.
pub fn classify_map(u: &[f64]) -> Regime {
    let (_, sd) = mean_std(u);
    if sd.is_nan() || sd < STATIC_STD_MPA {
        return Regime::Static;
    }
    for k in 1..=MAX_PERIOD.min(u.len() / 4) {
        let rms = (u.iter().zip(&u[k..]).map(|(a, b)| (b - a).powi(2)).sum::<f64>() / (u.len() - k) as f64).sqrt();
        if rms < RECURRENCE_FRACTION * sd {
            return Regime::Periodic(k);
        }
    }
    Regime::Chaotic
}

/// Branches of extremum values: clusters holding at least [`BRANCH_SHARE`] of them, if they
/// cover [`PERIODIC_COVERAGE`] of all; `None` when the values are spread.
fn branch_count(values: &[f64]) -> Option<usize> {
    let cl = clusters(values, MAXIMA_GAP_MPA);
    let min_count = (BRANCH_SHARE * values.len() as f64).ceil() as usize;
    let branches: Vec<_> = cl.iter().filter(|c| c.count >= min_count).collect();
    let covered: usize = branches.iter().map(|c| c.count).sum();
    (!branches.is_empty() && covered as f64 >= PERIODIC_COVERAGE * values.len() as f64).then_some(branches.len())
}

/// Share of the (non-DC) spectral power within ±[`PEAK_BAND`] of the dominant frequency and
/// its first harmonics: near 1 for a noisy limit cycle, small for broadband motion.
pub fn spectral_concentration(u: &[f64]) -> f64 {
    let spec = welch(u, 1.0);
    let Some(period) = spec.dominant_period_s() else {
        return 0.0;
    };
    let f0 = 1.0 / period;
    let total: f64 = spec.power.iter().skip(1).sum();
    let near: f64 = spec
        .frequency_hz
        .iter()
        .zip(&spec.power)
        .skip(1)
        .filter(|(f, _)| (1..=HARMONICS).any(|h| (**f - h as f64 * f0).abs() <= PEAK_BAND * f0))
        .map(|(_, p)| p)
        .sum();
    if total > 0.0 {
        near / total
    } else {
        0.0
    }
}

/// Regime of an oscillation (sine tasks): static; periodic if the spectrum concentrates at
/// one frequency and its harmonics ([`PERIODIC_CONCENTRATION`]), with K the number of
/// branches of maxima (1 if they do not form clear branches); otherwise chaotic.
pub fn classify_oscillation(u: &[f64]) -> Regime {
    let (_, sd) = mean_std(u);
    if sd.is_nan() || sd < STATIC_STD_MPA {
        return Regime::Static;
    }
    if spectral_concentration(u) < PERIODIC_CONCENTRATION {
        return Regime::Chaotic;
    }
    let (maxima, _) = local_extrema(u);
    Regime::Periodic(branch_count(&maxima).filter(|&k| k <= 8).unwrap_or(1))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::pam::noise;
    use rand::Rng;

    fn logistic(a: f64, n: usize) -> Vec<f64> {
        let mut y = 0.3;
        for _ in 0..1000 {
            y = a * y * (1.0 - y);
        }
        (0..n)
            .map(|_| {
                y = a * y * (1.0 - y);
                0.1 + 0.4 * y
            })
            .collect()
    }

    #[test]
    fn maps_static_periodic_chaotic() {
        let mut rng = noise::stream(1, "test/regime");
        let mut jitter = |v: Vec<f64>| {
            v.into_iter()
                .map(|x| x + 0.005 * (rng.random::<f64>() - 0.5))
                .collect::<Vec<_>>()
        };
        assert_eq!(classify_map(&jitter(vec![0.3; 500])), Regime::Static);
        assert_eq!(classify_map(&jitter(logistic(3.2, 500))), Regime::Periodic(2));
        assert_eq!(classify_map(&jitter(logistic(3.5, 500))), Regime::Periodic(4));
        assert_eq!(classify_map(&jitter(logistic(3.7, 500))), Regime::Chaotic);
        assert_eq!(Regime::Periodic(4).to_string(), "periodic:4");
    }

    #[test]
    fn oscillations() {
        let sine: Vec<f64> = (0..1000)
            .map(|n| 0.3 + 0.2 * (n as f64 * std::f64::consts::TAU / 12.5).sin())
            .collect();
        assert_eq!(classify_oscillation(&sine), Regime::Periodic(1));
        let two: Vec<f64> = (0..1000)
            .map(|n| {
                let t = n as f64 * std::f64::consts::TAU / 12.0;
                0.3 + 0.1 * t.sin() + 0.08 * (t / 2.0).sin()
            })
            .collect();
        assert_eq!(classify_oscillation(&two), Regime::Periodic(2));
        assert_eq!(classify_oscillation(&[0.5; 1000]), Regime::Static);
        let mut rng = noise::stream(2, "test/regime-osc");
        let noise: Vec<f64> = (0..1000).map(|_| rng.random_range(0.1..0.5)).collect();
        assert_eq!(classify_oscillation(&noise), Regime::Chaotic);
    }
}
