//! Metrics and diagnostics: NMSE (paper Eq. 8), Welch power spectrum and dominant period
//! (spec 4), local minima with prominence (spec 1.9), local extrema, delay coordinates.

use rustfft::{num_complex::Complex, FftPlanner};
use serde::{Deserialize, Serialize};

/// Welch segment length (spec 4: 512-point segments).
pub const WELCH_SEGMENT: usize = 512;

/// NMSE = ⟨(ŷ − y)²⟩ / σ²(y) (paper Eq. 8), σ² the population variance of the target.
pub fn nmse(prediction: &[f64], target: &[f64]) -> f64 {
    assert_eq!(
        prediction.len(),
        target.len(),
        "nmse: prediction and target lengths differ"
    );
    let n = target.len() as f64;
    let mean = target.iter().sum::<f64>() / n;
    let var = target.iter().map(|y| (y - mean).powi(2)).sum::<f64>() / n;
    let mse = prediction.iter().zip(target).map(|(p, y)| (p - y).powi(2)).sum::<f64>() / n;
    mse / var
}

/// Mean and population standard deviation.
pub fn mean_std(x: &[f64]) -> (f64, f64) {
    let n = x.len() as f64;
    let mean = x.iter().sum::<f64>() / n;
    let var = x.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / n;
    (mean, var.sqrt())
}

/// One-sided power spectral density.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Spectrum {
    /// Bin frequencies, Hz.
    pub frequency_hz: Vec<f64>,
    /// Power spectral density, unit² Hz⁻¹.
    pub power: Vec<f64>,
}

impl Spectrum {
    /// Dominant period, s: the highest non-DC peak, refined by a parabola through the peak
    /// and its neighbours. `None` for a flat (static) signal.
    pub fn dominant_period_s(&self) -> Option<f64> {
        let p = &self.power;
        if p.len() < 3 {
            return None;
        }
        let (i, &peak) = p.iter().enumerate().skip(1).max_by(|a, b| a.1.total_cmp(b.1))?;
        if peak.is_nan() || peak <= 0.0 {
            return None;
        }
        let df = self.frequency_hz[1] - self.frequency_hz[0];
        let mut f = self.frequency_hz[i];
        if i + 1 < p.len() {
            let (a, b, c) = (p[i - 1], p[i], p[i + 1]);
            let denom = a - 2.0 * b + c;
            if denom.abs() > 0.0 {
                let delta = (0.5 * (a - c) / denom).clamp(-0.5, 0.5);
                f += delta * df;
            }
        }
        (f > 0.0).then(|| 1.0 / f)
    }
}

/// Welch periodogram (spec 4): Hann window, segments of `WELCH_SEGMENT` points (or the whole
/// series if shorter), 50% overlap, mean removed per segment, density scaling, sampling
/// interval `dt_s`.
pub fn welch(x: &[f64], dt_s: f64) -> Spectrum {
    let seg = WELCH_SEGMENT.min(x.len()).max(2);
    let fs = 1.0 / dt_s;
    let window: Vec<f64> = (0..seg)
        .map(|i| 0.5 - 0.5 * (2.0 * std::f64::consts::PI * i as f64 / seg as f64).cos())
        .collect();
    let wss: f64 = window.iter().map(|w| w * w).sum();
    let bins = seg / 2 + 1;
    let mut power = vec![0.0; bins];
    let fft = FftPlanner::<f64>::new().plan_fft_forward(seg);
    let step = seg / 2;
    let mut buf = vec![Complex::new(0.0, 0.0); seg];
    let mut segments = 0usize;
    let mut start = 0;
    while start + seg <= x.len() {
        let s = &x[start..start + seg];
        let mean = s.iter().sum::<f64>() / seg as f64;
        for (b, (v, w)) in buf.iter_mut().zip(s.iter().zip(&window)) {
            *b = Complex::new((v - mean) * w, 0.0);
        }
        fft.process(&mut buf);
        for (k, p) in power.iter_mut().enumerate() {
            *p += buf[k].norm_sqr();
        }
        segments += 1;
        start += step.max(1);
    }
    let norm = 1.0 / (fs * wss * segments.max(1) as f64);
    for (k, p) in power.iter_mut().enumerate() {
        *p *= norm;
        // One-sided: double all but DC and (for even lengths) Nyquist.
        if k != 0 && !(seg % 2 == 0 && k == bins - 1) {
            *p *= 2.0;
        }
    }
    Spectrum {
        frequency_hz: (0..bins).map(|k| k as f64 * fs / seg as f64).collect(),
        power,
    }
}

/// Centred moving average over `width` points (shrinking at the ends).
pub fn moving_average(x: &[f64], width: usize) -> Vec<f64> {
    let half = width / 2;
    (0..x.len())
        .map(|i| {
            let lo = i.saturating_sub(half);
            let hi = (i + half + 1).min(x.len());
            x[lo..hi].iter().sum::<f64>() / (hi - lo) as f64
        })
        .collect()
}

/// Settings of the minimum detector of spec 1.9.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct MinimaSettings {
    /// Moving-average width, samples (spec: 5).
    pub smooth: usize,
    /// Half window for the prominence test, samples (spec: 15).
    pub window: usize,
    /// Required rise on both sides, signal units (spec: 0.5 Ω).
    pub prominence: f64,
}

impl Default for MinimaSettings {
    fn default() -> Self {
        Self {
            smooth: 5,
            window: 15,
            prominence: 0.5,
        }
    }
}

/// A local minimum: index into the series and value of the smoothed series.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Minimum {
    /// Sample index.
    pub index: usize,
    /// Smoothed value there.
    pub value: f64,
}

/// Local minima with prominence (spec 1.9): smooth, take strict local minima, keep those
/// where the smoothed signal rises by at least `prominence` within `window` samples on both
/// sides.
pub fn local_minima(x: &[f64], settings: &MinimaSettings) -> Vec<Minimum> {
    let s = moving_average(x, settings.smooth);
    let w = settings.window;
    let mut out = Vec::new();
    for i in 1..s.len().saturating_sub(1) {
        if !(s[i] < s[i - 1] && s[i] < s[i + 1]) {
            continue;
        }
        let left = s[i.saturating_sub(w)..i]
            .iter()
            .copied()
            .fold(f64::NEG_INFINITY, f64::max);
        let right = s[i + 1..(i + 1 + w).min(s.len())]
            .iter()
            .copied()
            .fold(f64::NEG_INFINITY, f64::max);
        if left - s[i] >= settings.prominence && right - s[i] >= settings.prominence {
            out.push(Minimum { index: i, value: s[i] });
        }
    }
    out
}

/// Local maxima and minima of a sequence (closed-loop sine tasks, spec 4), as values. A
/// plateau (e.g. commands held at the clamp) counts once, like a strict extremum.
pub fn local_extrema(x: &[f64]) -> (Vec<f64>, Vec<f64>) {
    let mut compressed: Vec<f64> = Vec::with_capacity(x.len());
    for &v in x {
        if compressed.last() != Some(&v) {
            compressed.push(v);
        }
    }
    let mut maxima = Vec::new();
    let mut minima = Vec::new();
    for w in compressed.windows(3) {
        if w[1] > w[0] && w[1] > w[2] {
            maxima.push(w[1]);
        } else if w[1] < w[0] && w[1] < w[2] {
            minima.push(w[1]);
        }
    }
    (maxima, minima)
}

/// Delay coordinates (x_n, x_{n+Δ}).
pub fn delay_coordinates(x: &[f64], delta: usize) -> Vec<(f64, f64)> {
    if delta >= x.len() {
        return Vec::new();
    }
    x.iter().zip(&x[delta..]).map(|(&a, &b)| (a, b)).collect()
}

/// Number of distinct values at resolution `resolution` (values rounded to that grid).
pub fn distinct_values(x: &[f64], resolution: f64) -> usize {
    let mut keys: Vec<i64> = x
        .iter()
        .filter(|v| v.is_finite())
        .map(|v| (v / resolution).round() as i64)
        .collect();
    keys.sort_unstable();
    keys.dedup();
    keys.len()
}

/// A group of nearby values.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Cluster {
    /// Mean of the members.
    pub mean: f64,
    /// Number of members.
    pub count: usize,
    /// Smallest member.
    pub min: f64,
    /// Largest member.
    pub max: f64,
}

/// Groups values into clusters separated by gaps larger than `gap` (single linkage on the
/// sorted values), in ascending order.
pub fn clusters(values: &[f64], gap: f64) -> Vec<Cluster> {
    let mut v: Vec<f64> = values.iter().copied().filter(|x| x.is_finite()).collect();
    v.sort_by(f64::total_cmp);
    let mut out = Vec::new();
    let mut start = 0;
    for i in 1..=v.len() {
        if i == v.len() || v[i] - v[i - 1] > gap {
            if i > start {
                out.push(Cluster {
                    mean: v[start..i].iter().sum::<f64>() / (i - start) as f64,
                    count: i - start,
                    min: v[start],
                    max: v[i - 1],
                });
            }
            start = i;
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn nmse_hand_values() {
        // target var = 1.25 (1,2,3,4), errors all 0.5 -> mse 0.25 -> 0.2.
        let t = [1.0, 2.0, 3.0, 4.0];
        let p = [1.5, 2.5, 3.5, 4.5];
        assert!((nmse(&p, &t) - 0.2).abs() < 1e-15);
        assert_eq!(nmse(&t, &t), 0.0);
    }

    #[test]
    fn welch_finds_the_period_of_a_sine() {
        let dt = 0.1;
        let x: Vec<f64> = (0..2000)
            .map(|n| (2.0 * std::f64::consts::PI * n as f64 * dt / 1.2).sin())
            .collect();
        let s = welch(&x, dt);
        let period = s.dominant_period_s().unwrap();
        assert!((period - 1.2).abs() < 0.01, "{period}");
        // Parseval-like check: ∫PSD df ≈ variance 0.5.
        let df = s.frequency_hz[1];
        let total: f64 = s.power.iter().sum::<f64>() * df;
        assert!((total - 0.5).abs() < 0.02, "{total}");
        assert!(welch(&vec![1.0; 600], dt).dominant_period_s().is_none());
    }

    #[test]
    fn minima_need_prominence() {
        // A slow cosine with deep minima every 60 samples plus tiny ripples.
        let x: Vec<f64> = (0..600)
            .map(|i| (2.0 * std::f64::consts::PI * i as f64 / 60.0).cos() + 0.01 * ((i * 7) % 3) as f64)
            .collect();
        let m = local_minima(&x, &MinimaSettings::default());
        // Minima at 30, 90, ..., 570.
        assert_eq!(m.len(), 10, "{m:?}");
        for w in m.windows(2) {
            assert!((w[1].index as i64 - w[0].index as i64 - 60).abs() <= 1);
        }
        let flat: Vec<f64> = (0..300).map(|i| 0.1 * (i as f64 * 0.7).sin()).collect();
        assert!(local_minima(&flat, &MinimaSettings::default()).is_empty());
    }

    #[test]
    fn extrema_delay_distinct_clusters() {
        let (mx, mn) = local_extrema(&[0.0, 1.0, 0.0, -1.0, 0.0]);
        assert_eq!((mx, mn), (vec![1.0], vec![-1.0]));
        // Plateaus at a clamp count once.
        let (mx, mn) = local_extrema(&[0.1, 0.5, 0.5, 0.5, 0.2, 0.0, 0.0, 0.3, 0.5, 0.5, 0.1]);
        assert_eq!((mx, mn), (vec![0.5, 0.5], vec![0.0]));
        assert_eq!(delay_coordinates(&[1.0, 2.0, 3.0], 1), vec![(1.0, 2.0), (2.0, 3.0)]);
        assert_eq!(distinct_values(&[0.1, 0.1004, 0.2], 1e-3), 2);
        let c = clusters(&[5.2, 1.0, 1.1, 5.0, 9.0], 0.5);
        assert_eq!(c.iter().map(|c| c.count).collect::<Vec<_>>(), vec![2, 2, 1]);
        assert!((c[0].mean - 1.05).abs() < 1e-12 && (c[1].mean - 5.1).abs() < 1e-12);
    }
}
