//! The regime of a window of closed-loop commands u_n (paper Fig. 7): what the paper sees
//! when it says the embedded dynamics "switch" — a change of the attractor's kind (static,
//! periodic, chaotic), of its period, of its amplitude, of its number of branches, or
//! whether it rides the clamp.
//!
//! One function, [`classify`], takes a window of u_n and τ and returns an [`Attractor`];
//! [`Attractor::differs_from`] says whether (and how) a window's attractor differs from a
//! reference one (the trained load's). The experiments, the server's `Analysis.Bifurcation`
//! and the dashboard use these two.
//!
//! How a window is classified, in order:
//! 1. **static**: its amplitude (half the 5–95 % spread) is below [`STATIC_AMPLITUDE_MPA`];
//! 2. **periodic, on the step grid** (maps, and cycles of a few steps): the smallest
//!    K ≤ [`MAX_GRID_PERIOD`] with RMS(u_{n+K} − u_n) < [`RECURRENCE_FRACTION`]·std(u);
//!    `periodic:K`, the period is K steps;
//! 3. **periodic, an oscillation**: the Welch spectrum concentrates at least
//!    [`PERIODIC_CONCENTRATION`] of its power in narrow bands at a fundamental f (the
//!    dominant frequency or a subharmonic of it) and its harmonics up to Nyquist, and
//!    1/f ≥ [`MIN_OSCILLATION_PERIOD`] steps; `periodic:K` with K the number of branches of
//!    its maxima (1 for a simple limit cycle), the period 1/f;
//! 4. otherwise **chaotic**. The criterion is spectral breadth: the power outside the
//!    dominant peak and its harmonics exceeds 1 − [`PERIODIC_CONCENTRATION`]. It is tested
//!    on the logistic map (chaotic at a = 3.7 and 3.9, periodic at 3.2, 3.5 and 3.55, the
//!    last "visually period 4" as the paper calls it) and on sines, a period-doubled sum of
//!    sines and noise.
//!
//! Thresholds are in MPa and sized to the twin's closed-loop jitter (about 0.01–0.03 MPa
//! on the commands).

use serde::{Serialize, Serializer};

use crate::reservoir::metrics::{clusters, local_extrema, mean_std, welch};

/// Below this amplitude (half the 5–95 % spread of u_n) the loop is static, MPa.
pub const STATIC_AMPLITUDE_MPA: f64 = 0.01;
/// A cycle on the step grid has period K if RMS(u_{n+K} − u_n) is below this fraction of
/// std(u).
pub const RECURRENCE_FRACTION: f64 = 0.25;
/// Longest cycle searched on the step grid (the logistic tasks' periods 1, 2, 4, 8).
pub const MAX_GRID_PERIOD: usize = 8;
/// A spectral peak of a shorter period than this many steps is no resolved oscillation: a
/// cycle that fast is periodic only if it recurs on the grid (step 2), so two-band chaos,
/// which alternates strictly, is chaotic.
pub const MIN_OSCILLATION_PERIOD: f64 = 3.0;
/// Maxima of an oscillation closer than this belong to one branch, MPa.
pub const MAXIMA_GAP_MPA: f64 = 0.03;
/// A branch of maxima must hold at least this share of them.
pub const BRANCH_SHARE: f64 = 0.1;
/// Branches must together hold this share of the maxima to count.
pub const PERIODIC_COVERAGE: f64 = 0.8;
/// Most branches an oscillation is said to have.
pub const MAX_BRANCHES: usize = 8;
/// Half-width of a spectral peak, as a fraction of its fundamental frequency ...
pub const PEAK_BAND: f64 = 0.15;
/// ... and at most this many bins of the Welch spectrum (512-point segments: 4 bins is
/// 0.0078 cycles per step, twice the Hann window's main lobe), so that a line at a high
/// frequency (period-2 alternation at Nyquist) is not credited with a whole band.
pub const MAX_PEAK_BINS: f64 = 4.0;
/// Share of the spectral power at the dominant frequency and its harmonics above which an
/// oscillation is periodic (a noisy limit cycle of the twin holds about 0.9; the logistic
/// map at a = 3.7 about 0.4).
pub const PERIODIC_CONCENTRATION: f64 = 0.7;
/// A step within this of the window's extreme sits at it, MPa.
pub const PLATEAU_TOLERANCE_MPA: f64 = 1e-9;
/// A window rides the clamp when at least this share of its steps sits at its highest or
/// lowest value, that value held more than once (commands held at u_min or u_max, or an
/// exact alternation between them).
pub const CLAMP_SHARE: f64 = 0.1;
/// Periods that differ by more than this fraction are different attractors (the twin's
/// window-to-window scatter at a fixed load is a few percent).
pub const PERIOD_TOLERANCE: f64 = 0.1;
/// Amplitudes whose ratio exceeds 1 + this are different attractors.
pub const AMPLITUDE_TOLERANCE: f64 = 0.3;

/// The kind of dynamics of a window.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Regime {
    /// The command settles (a fixed point).
    Static,
    /// Period K: K steps for a cycle on the step grid, K branches of maxima for an
    /// oscillation.
    Periodic(usize),
    /// Neither: a broad spectrum.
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

/// How a periodic window's period was found.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum PeriodSource {
    /// An exact recurrence on the step grid (K steps).
    Recurrence,
    /// The dominant peak of the Welch spectrum.
    Spectrum,
}

/// What a window of u_n does.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Attractor {
    /// Static, periodic:K or chaotic.
    pub regime: Regime,
    /// Period in steps (K for a grid cycle; 1/(f₀τ) for an oscillation; the dominant
    /// spectral period for a chaotic window; none when static).
    pub period_steps: Option<f64>,
    /// The same in seconds.
    pub period_s: Option<f64>,
    /// How the period was found.
    pub period_source: Option<PeriodSource>,
    /// Half the 5–95 % spread of u_n, MPa (≈ the amplitude of a sine).
    pub amplitude_mpa: f64,
    /// Mean of u_n, MPa.
    pub mean_mpa: f64,
    /// Share of the steps on a plateau at the window's highest or lowest value.
    pub clamp_share: f64,
    /// `clamp_share` ≥ [`CLAMP_SHARE`]: the commands ride the clamp.
    pub rides_clamp: bool,
    /// Share of the spectral power at the dominant frequency and its harmonics.
    pub spectral_concentration: f64,
}

/// Which attribute makes two attractors differ.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Change {
    /// Static, periodic and chaotic differ.
    Kind,
    /// Periodic with another K.
    Branches,
    /// Periodic with a period more than [`PERIOD_TOLERANCE`] away.
    Period,
    /// An amplitude ratio beyond 1 + [`AMPLITUDE_TOLERANCE`].
    Amplitude,
    /// One rides the clamp, the other does not.
    Clamp,
}

impl std::fmt::Display for Change {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            Change::Kind => "kind",
            Change::Branches => "branches",
            Change::Period => "period",
            Change::Amplitude => "amplitude",
            Change::Clamp => "clamp",
        })
    }
}

impl Attractor {
    /// The first attribute in which `self` differs from `reference` (kind, branches,
    /// period, amplitude, clamp, in that order), if any.
    pub fn differs_from(&self, reference: &Attractor) -> Option<Change> {
        use Regime::{Chaotic, Periodic, Static};
        match (self.regime, reference.regime) {
            (Static, Static) => return None,
            (Periodic(a), Periodic(b)) if a != b => return Some(Change::Branches),
            (Periodic(_), Periodic(_)) | (Chaotic, Chaotic) => {}
            _ => return Some(Change::Kind),
        }
        if let (Periodic(_), Some(a), Some(b)) = (self.regime, self.period_s, reference.period_s) {
            if (a / b - 1.0).abs() > PERIOD_TOLERANCE {
                return Some(Change::Period);
            }
        }
        let ratio = self.amplitude_mpa / reference.amplitude_mpa;
        if !(1.0 / (1.0 + AMPLITUDE_TOLERANCE)..=1.0 + AMPLITUDE_TOLERANCE).contains(&ratio) {
            return Some(Change::Amplitude);
        }
        (self.rides_clamp != reference.rides_clamp).then_some(Change::Clamp)
    }

    /// A one-line description, e.g. `periodic:1, 1.19 s, ±0.20 MPa` or `static at 0.50 MPa`.
    pub fn describe(&self) -> String {
        match self.regime {
            Regime::Static => format!("static at {:.2} MPa", self.mean_mpa),
            r => {
                let period = self.period_s.map_or(String::new(), |p| format!(", {p:.2} s"));
                let clamp = if self.rides_clamp { ", rides the clamp" } else { "" };
                format!("{r}{period}, ±{:.2} MPa{clamp}", self.amplitude_mpa)
            }
        }
    }
}

/// Quantile `q` of `sorted` (linear interpolation).
fn quantile(sorted: &[f64], q: f64) -> f64 {
    let pos = q * (sorted.len() - 1) as f64;
    let i = pos.floor() as usize;
    let j = (i + 1).min(sorted.len() - 1);
    sorted[i] + (pos - i as f64) * (sorted[j] - sorted[i])
}

/// Smallest K ≤ [`MAX_GRID_PERIOD`] with RMS(u_{n+K} − u_n) < [`RECURRENCE_FRACTION`]·std.
fn recurrence(u: &[f64], sd: f64) -> Option<usize> {
    (1..=MAX_GRID_PERIOD.min(u.len() / 4)).find(|&k| {
        let rms = (u.iter().zip(&u[k..]).map(|(a, b)| (b - a).powi(2)).sum::<f64>() / (u.len() - k) as f64).sqrt();
        rms < RECURRENCE_FRACTION * sd
    })
}

/// Branches of maxima: clusters holding at least [`BRANCH_SHARE`] of them, if they cover
/// [`PERIODIC_COVERAGE`] of all; `None` when the values are spread.
fn branch_count(values: &[f64]) -> Option<usize> {
    let cl = clusters(values, MAXIMA_GAP_MPA);
    let min_count = (BRANCH_SHARE * values.len() as f64).ceil() as usize;
    let branches: Vec<_> = cl.iter().filter(|c| c.count >= min_count).collect();
    let covered: usize = branches.iter().map(|c| c.count).sum();
    (!branches.is_empty() && covered as f64 >= PERIODIC_COVERAGE * values.len() as f64).then_some(branches.len())
}

/// Fundamentals tried below the dominant frequency f₀: f₀/m for m = 1..=this (a
/// period-doubled cycle's strongest peak is often its second harmonic).
pub const MAX_SUBHARMONIC: usize = 4;
/// A candidate fundamental must itself hold this share of the power.
pub const FUNDAMENTAL_SHARE: f64 = 0.05;

/// Share of the (non-DC) spectral power within ±[`PEAK_BAND`]·f of a fundamental f and of
/// each of its harmonics below Nyquist, and that fundamental's period in steps: near 1 for a
/// noisy periodic signal, small for broadband motion (a comb of such bands covers at most
/// 30% of the frequency axis, so white noise gives at most about 0.3). The fundamental is the dominant
/// frequency f₀ or a subharmonic f₀/m (m ≤ [`MAX_SUBHARMONIC`]) that holds a peak of its
/// own ([`FUNDAMENTAL_SHARE`]), whichever concentrates the most power.
pub fn spectral_concentration(u: &[f64]) -> (f64, Option<f64>) {
    let spec = welch(u, 1.0);
    let Some(period) = spec.dominant_period_s() else {
        return (0.0, None);
    };
    let f0 = 1.0 / period;
    let total: f64 = spec.power.iter().skip(1).sum();
    if total <= 0.0 {
        return (0.0, None);
    }
    let bins = || spec.frequency_hz.iter().zip(&spec.power).skip(1);
    let df = spec.frequency_hz[1] - spec.frequency_hz[0];
    let mut best = (0.0, None);
    for m in 1..=MAX_SUBHARMONIC {
        let f = f0 / m as f64;
        let band = (PEAK_BAND * f).min(MAX_PEAK_BINS * df);
        let own: f64 = bins().filter(|(x, _)| (**x - f).abs() <= band).map(|(_, p)| p).sum();
        if m > 1 && own < FUNDAMENTAL_SHARE * total {
            continue;
        }
        let near: f64 = bins()
            .filter(|(x, _)| {
                let h = (**x / f).round().max(1.0);
                (**x - h * f).abs() <= band
            })
            .map(|(_, p)| p)
            .sum();
        // A subharmonic must explain clearly more than f₀ alone to be the fundamental.
        if near / total > best.0 + if m > 1 { 0.05 } else { 0.0 } {
            best = (near / total, Some(1.0 / f));
        }
    }
    best
}

/// Share of the steps of `u` at its highest or lowest value, counting an extreme only when
/// `u` takes it more than once. Under the twin's (and a rig's) noise the commands are
/// continuous, so only the clamp (paper Eq. 6) repeats a value exactly: a plateau at u_max,
/// and also an exact two-value alternation u_min ↔ u_max, which never holds a value on two
/// consecutive steps (issue 25: experiment C's period 2 at 0 ↔ 0.5 MPa rides the clamp).
fn plateau_share(u: &[f64], lo: f64, hi: f64) -> f64 {
    let at = |v: f64, edge: f64| (v - edge).abs() <= PLATEAU_TOLERANCE_MPA;
    let mut count = 0usize;
    for edge in [lo, hi] {
        let n = u.iter().filter(|&&v| at(v, edge)).count();
        if n >= 2 {
            count += n;
        }
        if hi - lo <= PLATEAU_TOLERANCE_MPA {
            break;
        }
    }
    count as f64 / u.len() as f64
}

/// The attractor of a window `u` of commands u_n (MPa) stepped every `tau_s` seconds.
/// A window shorter than 8 steps, or with non-finite values, is static at its mean.
pub fn classify(u: &[f64], tau_s: f64) -> Attractor {
    let (mean, sd) = mean_std(u);
    let mut sorted: Vec<f64> = u.iter().copied().filter(|v| v.is_finite()).collect();
    let static_at = |mean: f64| Attractor {
        regime: Regime::Static,
        period_steps: None,
        period_s: None,
        period_source: None,
        amplitude_mpa: 0.0,
        mean_mpa: mean,
        clamp_share: 0.0,
        rides_clamp: false,
        spectral_concentration: 0.0,
    };
    if sorted.len() < 8 || sorted.len() != u.len() {
        return static_at(mean);
    }
    sorted.sort_by(f64::total_cmp);
    let amplitude = 0.5 * (quantile(&sorted, 0.95) - quantile(&sorted, 0.05));
    let clamp_share = plateau_share(u, sorted[0], sorted[sorted.len() - 1]);
    let (concentration, spectral_period) = spectral_concentration(u);
    let mut a = Attractor {
        amplitude_mpa: amplitude,
        clamp_share,
        rides_clamp: clamp_share >= CLAMP_SHARE,
        spectral_concentration: concentration,
        ..static_at(mean)
    };
    if amplitude < STATIC_AMPLITUDE_MPA {
        a.amplitude_mpa = amplitude;
        return a;
    }
    let with_period = |mut a: Attractor, steps: f64, source| {
        a.period_steps = Some(steps);
        a.period_s = Some(steps * tau_s);
        a.period_source = Some(source);
        a
    };
    if let Some(k) = recurrence(u, sd) {
        a.regime = Regime::Periodic(k);
        return with_period(a, k as f64, PeriodSource::Recurrence);
    }
    let Some(period) = spectral_period else {
        a.regime = Regime::Chaotic;
        return a;
    };
    if concentration < PERIODIC_CONCENTRATION || period < MIN_OSCILLATION_PERIOD {
        a.regime = Regime::Chaotic;
        return with_period(a, period, PeriodSource::Spectrum);
    }
    let (maxima, _) = local_extrema(u);
    a.regime = Regime::Periodic(branch_count(&maxima).filter(|&k| k <= MAX_BRANCHES).unwrap_or(1));
    with_period(a, period, PeriodSource::Spectrum)
}

/// The first window of `windows` (after the reference, window 0) whose attractor differs
/// from window 0's, and how: the switching load of a sweep whose first window is the
/// trained load.
pub fn first_change(windows: &[Attractor]) -> Option<(usize, Change)> {
    let reference = windows.first()?;
    windows
        .iter()
        .enumerate()
        .skip(1)
        .find_map(|(i, a)| a.differs_from(reference).map(|c| (i, c)))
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

    fn jitter(v: Vec<f64>, amount: f64, seed: u64) -> Vec<f64> {
        let mut rng = noise::stream(seed, "test/regime");
        v.into_iter()
            .map(|x| x + amount * (rng.random::<f64>() - 0.5))
            .collect()
    }

    fn sine(period_steps: f64, amplitude: f64, n: usize) -> Vec<f64> {
        (0..n)
            .map(|i| 0.3 + amplitude * (i as f64 * std::f64::consts::TAU / period_steps).sin())
            .collect()
    }

    #[test]
    fn logistic_map_static_periodic_chaotic() {
        let c = |v: Vec<f64>| classify(&v, 0.2).regime;
        assert_eq!(c(jitter(vec![0.3; 1000], 0.005, 1)), Regime::Static);
        assert_eq!(c(jitter(logistic(3.2, 1000), 0.005, 2)), Regime::Periodic(2));
        assert_eq!(c(jitter(logistic(3.5, 1000), 0.005, 3)), Regime::Periodic(4));
        // a = 3.55 is period 8 with pairs 0.006 MPa apart: "visually period 4" (spec 4), as
        // the paper calls experiment D's trained orbit.
        assert_eq!(c(jitter(logistic(3.55, 1000), 0.002, 4)), Regime::Periodic(4));
        assert_eq!(c(jitter(logistic(3.7, 1000), 0.005, 5)), Regime::Chaotic);
        assert_eq!(c(jitter(logistic(3.9, 1000), 0.005, 6)), Regime::Chaotic);
        let p4 = classify(&logistic(3.5, 1000), 0.2);
        assert_eq!(p4.period_steps, Some(4.0));
        assert!((p4.period_s.unwrap() - 0.8).abs() < 1e-12);
        // Two-band chaos (below the band merging at a = 3.6786) alternates strictly but is
        // no cycle: chaotic.
        assert_eq!(c(jitter(logistic(3.6, 1000), 0.005, 9)), Regime::Chaotic);
        assert_eq!(c(jitter(logistic(3.65, 1000), 0.005, 10)), Regime::Chaotic);
        assert_eq!(p4.period_source, Some(PeriodSource::Recurrence));
        assert!(classify(&logistic(3.7, 1000), 0.2).spectral_concentration < PERIODIC_CONCENTRATION);
        assert_eq!(Regime::Periodic(4).to_string(), "periodic:4");
    }

    #[test]
    fn oscillations_have_a_period_an_amplitude_and_branches() {
        // A limit cycle of 12.5 steps: no recurrence on the grid, a spectral peak.
        let a = classify(&jitter(sine(12.5, 0.2, 1000), 0.02, 7), 0.1);
        assert_eq!(a.regime, Regime::Periodic(1));
        assert!((a.period_s.unwrap() - 1.25).abs() < 0.02, "{:?}", a.period_s);
        assert_eq!(a.period_source, Some(PeriodSource::Spectrum));
        assert!((a.amplitude_mpa - 0.2).abs() < 0.01, "{}", a.amplitude_mpa);
        assert!(!a.rides_clamp);
        // Two maxima per cycle.
        let two: Vec<f64> = (0..1000)
            .map(|n| {
                let t = n as f64 * std::f64::consts::TAU / 12.0;
                0.3 + 0.1 * t.sin() + 0.08 * (t / 2.0).sin()
            })
            .collect();
        let two = classify(&two, 0.1);
        assert_eq!(two.regime, Regime::Periodic(2));
        assert!((two.period_steps.unwrap() - 24.0).abs() < 0.5, "{:?}", two.period_steps);
        // A 0.45 s cycle (4.5 steps) recurs only every 9 steps: an oscillation.
        let fast = classify(&jitter(sine(4.5, 0.1, 1000), 0.01, 11), 0.1);
        assert_eq!(fast.regime, Regime::Periodic(1));
        assert!((fast.period_s.unwrap() - 0.45).abs() < 0.01, "{:?}", fast.period_s);
        // A fast cycle of 4 steps is a grid cycle.
        assert_eq!(
            classify(&jitter(sine(4.0, 0.1, 1000), 0.01, 8), 0.1).regime,
            Regime::Periodic(4)
        );
        // Noise is broadband.
        let mut rng = noise::stream(2, "test/regime-osc");
        let noise: Vec<f64> = (0..1000).map(|_| rng.random_range(0.1..0.5)).collect();
        assert_eq!(classify(&noise, 0.1).regime, Regime::Chaotic);
        assert_eq!(classify(&[0.5; 1000], 0.1).regime, Regime::Static);
        assert_eq!(classify(&[0.5, f64::NAN, 0.2], 0.1).regime, Regime::Static);
    }

    #[test]
    fn riding_the_clamp_is_seen() {
        // A cycle that saturates at 0.5 MPa for a third of its period.
        let clamped: Vec<f64> = sine(12.0 * 1.07, 0.3, 1000).into_iter().map(|v| v.min(0.5)).collect();
        let a = classify(&clamped, 0.1);
        assert!(a.rides_clamp, "{a:?}");
        assert!(a.clamp_share > 0.2, "{}", a.clamp_share);
        let b = classify(&sine(12.0 * 1.07, 0.2, 1000), 0.1);
        assert!(!b.rides_clamp);
        assert_eq!(a.differs_from(&b), Some(Change::Clamp));
    }

    #[test]
    fn an_exact_alternation_at_the_clamp_rides_it() {
        // Issue 25: C's period 2 at 0 ↔ 0.5 MPa holds no value on two consecutive steps.
        let rail: Vec<f64> = (0..1000).map(|n| if n % 2 == 0 { 0.0 } else { 0.5 }).collect();
        let a = classify(&rail, 0.2);
        assert_eq!(a.regime, Regime::Periodic(2));
        assert!(a.rides_clamp, "{a:?}");
        assert!((a.clamp_share - 1.0).abs() < 1e-12);
        // Rail at the top only, a free value below: half the steps ride the clamp.
        let top: Vec<f64> = (0..1000)
            .map(|n| if n % 2 == 0 { 0.5 } else { 0.2 + 1e-6 * n as f64 })
            .collect();
        let b = classify(&top, 0.2);
        assert!(b.rides_clamp && (b.clamp_share - 0.5).abs() < 1e-12, "{b:?}");
        // A free period 2 under noise repeats no value: it does not.
        let free = jitter(logistic(3.2, 1000), 0.005, 12);
        let c = classify(&free, 0.2);
        assert_eq!(c.regime, Regime::Periodic(2));
        assert!(!c.rides_clamp && c.clamp_share < 0.01, "{c:?}");
        assert_eq!(a.differs_from(&c), Some(Change::Amplitude), "±0.25 against ±0.06 MPa");
    }

    #[test]
    fn changes_of_period_amplitude_kind_are_switches() {
        let trained = classify(&jitter(sine(12.3, 0.2, 1000), 0.02, 1), 0.1);
        let same = classify(&jitter(sine(12.7, 0.19, 1000), 0.02, 2), 0.1);
        assert_eq!(same.differs_from(&trained), None);
        let slower = classify(&jitter(sine(15.5, 0.2, 1000), 0.02, 3), 0.1);
        assert_eq!(slower.differs_from(&trained), Some(Change::Period));
        let smaller = classify(&jitter(sine(12.3, 0.1, 1000), 0.02, 4), 0.1);
        assert_eq!(smaller.differs_from(&trained), Some(Change::Amplitude));
        let fast = classify(&jitter(sine(5.0, 0.2, 1000), 0.01, 5), 0.1);
        assert_eq!(fast.differs_from(&trained), Some(Change::Branches));
        let still = classify(&[0.5; 1000], 0.1);
        assert_eq!(still.differs_from(&trained), Some(Change::Kind));
        let windows = vec![trained.clone(), same, slower, still];
        assert_eq!(first_change(&windows), Some((2, Change::Period)));
        assert!(
            trained.describe().starts_with("periodic:1, 1.2"),
            "{}",
            trained.describe()
        );
    }
}
