//! How the paper reads each closed-loop load sweep of Fig. 7 (issue 25): one named rule per
//! experiment, computed from the windows' attractors ([`regime::classify`], in load order).
//!
//! [`regime::first_change`] (the first window whose attractor differs from the trained
//! load's in anything) stays the generic switch; the paper reads each experiment by what it
//! says changed:
//!
//! | experiment | rule | the paper's sentence |
//! |---|---|---|
//! | A | [`abrupt_change`] | "the amplitude and frequency of the limit cycle continuously changed in the range from load 100 N to 200 N. However, the limit cycle structure of the output signal suddenly collapsed at an external load of 200 N, and the output signal changed to nearly static dynamics." |
//! | B | [`frequency_interpolation`] | "The results revealed that the frequency of the closed-loop dynamics with intermediate external loads was linearly interpolated." |
//! | C | [`first_period_two`] | "The dynamics switched from chaotic dynamics to period 2 dynamics when the external load was 170 N […] period 2 dynamics appeared intermittently, acting as a window of the period-doubling bifurcation." |
//! | D | [`chaos_after_period_four`] | "The dynamics switched to chaotic dynamics with a one-dimensional attractor in the delay coordinate and broad spectra at the external load 200 N" |
//!
//! [`read`] dispatches on a [`SwitchRule`], so the experiments, `Analysis.Bifurcation` and
//! the dashboard can name the rule and call one function.

use serde::{Deserialize, Serialize};

use super::regime::{self, Attractor, Change, Regime};

/// A cycle is sustained where its amplitude is at least this fraction of the trained one
/// (issue 25, experiment B).
pub const SUSTAINED_FRACTION: f64 = 0.5;
/// A frequency may go back against the trend by this fraction of the furthest it reached
/// and still count as monotone (the twin's window-to-window scatter of the closed-loop period
/// is a few percent).
pub const MONOTONE_SLACK: f64 = 0.05;
/// An oscillation that rides the clamp with at least this amplitude (half its 5–95 %
/// spread) swings rail to rail (0 ↔ 0.5 MPa is 0.25).
pub const RAIL_AMPLITUDE_MPA: f64 = 0.2;
/// After a collapse, an amplitude below this fraction of the window's before it is "nearly
/// static" (the paper's words for A after 200 N).
pub const NEARLY_STATIC_FRACTION: f64 = 0.25;

/// The reading rules, by name.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum SwitchRule {
    /// [`regime::first_change`]: the first window whose attractor differs from the first.
    FirstChange,
    /// Experiment A: [`abrupt_change`].
    AbruptChange,
    /// Experiment B: [`frequency_interpolation`].
    FrequencyInterpolation,
    /// Experiment C: [`first_period_two`].
    FirstPeriodTwo,
    /// Experiment D: [`chaos_after_period_four`].
    ChaosAfterPeriodFour,
}

impl SwitchRule {
    /// Every rule.
    pub const ALL: [SwitchRule; 5] = [
        SwitchRule::FirstChange,
        SwitchRule::AbruptChange,
        SwitchRule::FrequencyInterpolation,
        SwitchRule::FirstPeriodTwo,
        SwitchRule::ChaosAfterPeriodFour,
    ];

    /// The rule's name (`first_change`, `abrupt_change`, …).
    pub fn name(self) -> &'static str {
        match self {
            SwitchRule::FirstChange => "first_change",
            SwitchRule::AbruptChange => "abrupt_change",
            SwitchRule::FrequencyInterpolation => "frequency_interpolation",
            SwitchRule::FirstPeriodTwo => "first_period_two",
            SwitchRule::ChaosAfterPeriodFour => "chaos_after_period_four",
        }
    }

    /// The rule of that name.
    pub fn from_name(name: &str) -> Option<Self> {
        Self::ALL.into_iter().find(|r| r.name() == name)
    }

    /// The paper's sentence the rule implements.
    pub fn paper_sentence(self) -> &'static str {
        match self {
            SwitchRule::FirstChange => "(none: the generic switch, any change of the attractor from the trained load's)",
            SwitchRule::AbruptChange => {
                "the amplitude and frequency of the limit cycle continuously changed in the range from load 100 N to 200 N. However, the limit cycle structure of the output signal suddenly collapsed at an external load of 200 N, and the output signal changed to nearly static dynamics."
            }
            SwitchRule::FrequencyInterpolation => {
                "The results revealed that the frequency of the closed-loop dynamics with intermediate external loads was linearly interpolated."
            }
            SwitchRule::FirstPeriodTwo => {
                "The dynamics switched from chaotic dynamics to period 2 dynamics when the external load was 170 N […] period 2 dynamics appeared intermittently, acting as a window of the period-doubling bifurcation."
            }
            SwitchRule::ChaosAfterPeriodFour => {
                "The dynamics switched to chaotic dynamics with a one-dimensional attractor in the delay coordinate and broad spectra at the external load 200 N"
            }
        }
    }
}

impl std::fmt::Display for SwitchRule {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

/// What a window turned into after an abrupt change (experiment A).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum AfterState {
    /// Static (a fixed point).
    Static,
    /// Amplitude below [`NEARLY_STATIC_FRACTION`] of the window's before: "nearly static".
    NearlyStatic,
    /// Rides the clamp at an amplitude ≥ [`RAIL_AMPLITUDE_MPA`]: swings rail to rail.
    RailOscillation,
    /// Another oscillation (periodic).
    Oscillation,
    /// Chaotic.
    Chaotic,
}

impl AfterState {
    /// The state of `after`, the window after a change from `before`.
    pub fn of(after: &Attractor, before: &Attractor) -> Self {
        match after.regime {
            Regime::Static => AfterState::Static,
            _ if after.amplitude_mpa < NEARLY_STATIC_FRACTION * before.amplitude_mpa => AfterState::NearlyStatic,
            _ if after.rides_clamp && after.amplitude_mpa >= RAIL_AMPLITUDE_MPA => AfterState::RailOscillation,
            Regime::Chaotic => AfterState::Chaotic,
            Regime::Periodic(_) => AfterState::Oscillation,
        }
    }

    /// Its name.
    pub fn name(self) -> &'static str {
        match self {
            AfterState::Static => "static",
            AfterState::NearlyStatic => "nearly static",
            AfterState::RailOscillation => "rail oscillation",
            AfterState::Oscillation => "oscillation",
            AfterState::Chaotic => "chaotic",
        }
    }
}

/// The drift of the attractor over the windows before a switch (experiment A's
/// "continuously changed").
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Drift {
    /// First and last load of the drift, N.
    pub from_n: f64,
    /// See `from_n`.
    pub to_n: f64,
    /// Relative change of the period from the first window to the last: p_last/p_first − 1.
    pub period_change: Option<f64>,
    /// Relative change of the frequency: f_last/f_first − 1.
    pub frequency_change: Option<f64>,
    /// Relative change of the amplitude.
    pub amplitude_change: f64,
    /// Largest relative change of the period between neighbouring windows.
    pub max_step_period_change: Option<f64>,
    /// Largest relative change of the amplitude between neighbouring windows.
    pub max_step_amplitude_change: f64,
}

/// [`Drift`] of `windows[0..=last]` at `loads`.
pub fn drift(loads: &[f64], windows: &[Attractor], last: usize) -> Option<Drift> {
    let (a, b) = (windows.first()?, windows.get(last)?);
    let rel = |x: f64, y: f64| if y != 0.0 { x / y - 1.0 } else { f64::NAN };
    let period_change = a.period_s.zip(b.period_s).map(|(p0, p1)| rel(p1, p0));
    let mut max_p: Option<f64> = None;
    let mut max_a: f64 = 0.0;
    for w in windows[..=last].windows(2) {
        if let (Some(p0), Some(p1)) = (w[0].period_s, w[1].period_s) {
            let c = rel(p1, p0).abs();
            max_p = Some(max_p.map_or(c, |m| m.max(c)));
        }
        if w[0].amplitude_mpa > 0.0 {
            max_a = max_a.max(rel(w[1].amplitude_mpa, w[0].amplitude_mpa).abs());
        }
    }
    Some(Drift {
        from_n: loads[0],
        to_n: loads[last],
        period_change,
        frequency_change: period_change.map(|c| 1.0 / (1.0 + c) - 1.0),
        amplitude_change: rel(b.amplitude_mpa, a.amplitude_mpa),
        max_step_period_change: max_p,
        max_step_amplitude_change: max_a,
    })
}

/// Experiment A's reading.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct AbruptChange {
    /// Index of the first window that differs abruptly from its neighbour below.
    pub index: Option<usize>,
    /// Its load, N.
    pub load_n: Option<f64>,
    /// What changed between the neighbours (kind, branches, period or amplitude).
    pub change: Option<Change>,
    /// The window before and the window at the switch.
    pub before: Option<Attractor>,
    /// See `before`.
    pub after: Option<Attractor>,
    /// What the loop does after it.
    pub after_state: Option<AfterState>,
    /// The continuous drift before it (over every window when there is no switch).
    pub drift: Option<Drift>,
}

/// **Experiment A** — the paper: "the amplitude and frequency of the limit cycle
/// continuously changed in the range from load 100 N to 200 N. However, the limit cycle
/// structure of the output signal suddenly collapsed at an external load of 200 N, and the
/// output signal changed to nearly static dynamics."
///
/// The switch is the first *abrupt* change between neighbouring loads: the first window i ≥ 1
/// whose attractor differs from window i − 1's ([`Attractor::differs_from`]: another kind,
/// another number of branches, a period more than [`regime::PERIOD_TOLERANCE`] away or an
/// amplitude ratio beyond 1 + [`regime::AMPLITUDE_TOLERANCE`]); a change of clamp riding
/// alone is no collapse. A smooth drift, however large in total, changes little between
/// neighbours and is reported as [`Drift`] over the windows before the switch. The state
/// after it is classified as static, nearly static, a rail oscillation, another oscillation
/// or chaos ([`AfterState`]).
pub fn abrupt_change(loads: &[f64], windows: &[Attractor]) -> AbruptChange {
    let n = windows.len().min(loads.len());
    let hit = (1..n).find_map(|i| match windows[i].differs_from(&windows[i - 1]) {
        Some(Change::Clamp) | None => None,
        Some(c) => Some((i, c)),
    });
    let last_before = hit.map_or(n.saturating_sub(1), |(i, _)| i - 1);
    AbruptChange {
        index: hit.map(|(i, _)| i),
        load_n: hit.map(|(i, _)| loads[i]),
        change: hit.map(|(_, c)| c),
        before: hit.map(|(i, _)| windows[i - 1].clone()),
        after: hit.map(|(i, _)| windows[i].clone()),
        after_state: hit.map(|(i, _)| AfterState::of(&windows[i], &windows[i - 1])),
        drift: if n == 0 {
            None
        } else {
            drift(loads, windows, last_before)
        },
    }
}

/// A least-squares line y = slope·x + intercept and its R².
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct LineFit {
    /// Slope, y units per N.
    pub slope: f64,
    /// Intercept.
    pub intercept: f64,
    /// Coefficient of determination.
    pub r2: f64,
}

/// The least-squares line through `pts`; `None` for fewer than 3 points or no spread.
pub fn line_fit(pts: &[(f64, f64)]) -> Option<LineFit> {
    if pts.len() < 3 {
        return None;
    }
    let n = pts.len() as f64;
    let mx = pts.iter().map(|p| p.0).sum::<f64>() / n;
    let my = pts.iter().map(|p| p.1).sum::<f64>() / n;
    let sxy: f64 = pts.iter().map(|p| (p.0 - mx) * (p.1 - my)).sum();
    let sxx: f64 = pts.iter().map(|p| (p.0 - mx).powi(2)).sum();
    let syy: f64 = pts.iter().map(|p| (p.1 - my).powi(2)).sum();
    if sxx <= 0.0 || syy <= 0.0 {
        return None;
    }
    let slope = sxy / sxx;
    Some(LineFit {
        slope,
        intercept: my - slope * mx,
        r2: sxy * sxy / (sxx * syy),
    })
}

/// Experiment B's reading.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Interpolation {
    /// Whether each window sustains a cycle (not static, a period, amplitude ≥
    /// [`SUSTAINED_FRACTION`] of the trained one).
    pub sustained: Vec<bool>,
    /// Frequency of each sustained window, Hz (1 / its period).
    pub frequency_hz: Vec<Option<f64>>,
    /// Loads without a sustained cycle, N.
    pub unsustained_loads_n: Vec<f64>,
    /// The least-squares line of frequency against load over the sustained windows.
    pub fit: Option<LineFit>,
    /// The frequency moves one way with the load: no sustained window goes back against the
    /// trend (the sign of the fitted slope) by more than [`MONOTONE_SLACK`] of the furthest
    /// frequency reached before it, and at least 3 windows are sustained.
    pub monotonic: bool,
    /// Windows back against the trend beyond the slack.
    pub reversals: usize,
    /// Spearman rank correlation of frequency and load.
    pub spearman: Option<f64>,
    /// The amplitude a window needs to count as sustained, MPa.
    pub sustained_min_amplitude_mpa: f64,
    /// The first load without a sustained cycle (where the embedded cycle fails), N.
    pub first_unsustained_n: Option<f64>,
}

/// Spearman rank correlation (no tie correction: loads are distinct, frequencies continuous).
fn spearman(pts: &[(f64, f64)]) -> Option<f64> {
    let ranks = |v: Vec<f64>| -> Vec<f64> {
        let mut idx: Vec<usize> = (0..v.len()).collect();
        idx.sort_by(|&a, &b| v[a].total_cmp(&v[b]));
        let mut r = vec![0.0; v.len()];
        for (rank, &i) in idx.iter().enumerate() {
            r[i] = rank as f64;
        }
        r
    };
    let rx = ranks(pts.iter().map(|p| p.0).collect());
    let ry = ranks(pts.iter().map(|p| p.1).collect());
    let pairs: Vec<(f64, f64)> = rx.into_iter().zip(ry).collect();
    line_fit(&pairs).map(|f| f.slope.signum() * f.r2.sqrt())
}

/// **Experiment B** — the paper: "The results revealed that the frequency of the
/// closed-loop dynamics with intermediate external loads was linearly interpolated."
///
/// The paper reads *frequency*, not period, and only where there is a cycle to read: a
/// window counts where it is not static, has a period, and its amplitude is at least
/// [`SUSTAINED_FRACTION`] of `trained_amplitude_mpa` (the trained targets' amplitude). Over
/// those windows: the frequency 1/period, its least-squares line against the load (R²), and
/// whether it is monotone in the load; windows without a sustained cycle are listed.
pub fn frequency_interpolation(loads: &[f64], windows: &[Attractor], trained_amplitude_mpa: f64) -> Interpolation {
    let min_amplitude = SUSTAINED_FRACTION * trained_amplitude_mpa;
    let n = windows.len().min(loads.len());
    let sustained: Vec<bool> = windows[..n]
        .iter()
        .map(|a| a.regime != Regime::Static && a.period_s.is_some() && a.amplitude_mpa >= min_amplitude)
        .collect();
    let frequency_hz: Vec<Option<f64>> = windows[..n]
        .iter()
        .zip(&sustained)
        .map(|(a, &s)| if s { a.period_s.map(|p| 1.0 / p) } else { None })
        .collect();
    let pts: Vec<(f64, f64)> = loads[..n]
        .iter()
        .zip(&frequency_hz)
        .filter_map(|(&l, f)| f.map(|f| (l, f)))
        .collect();
    let unsustained_loads_n: Vec<f64> = loads[..n]
        .iter()
        .zip(&sustained)
        .filter(|(_, s)| !**s)
        .map(|(l, _)| *l)
        .collect();
    let fit = line_fit(&pts);
    // The trend is the sign of the fitted line's slope.
    let trend = fit.map_or(0.0, |f| if f.slope == 0.0 { 0.0 } else { f.slope.signum() });
    // A reversal: a window whose frequency goes back against the trend by more than the
    // slack from the furthest the trend had reached (so a slow V counts, not only a jump).
    let mut reversals = 0;
    let mut furthest: Option<f64> = None;
    for &(_, f) in &pts {
        if let Some(r) = furthest {
            if trend != 0.0 && (f - r) * trend < -MONOTONE_SLACK * r.abs() {
                reversals += 1;
            }
        }
        furthest = Some(match furthest {
            Some(r) if (f - r) * trend <= 0.0 => r,
            _ => f,
        });
    }
    Interpolation {
        first_unsustained_n: unsustained_loads_n.first().copied(),
        sustained,
        frequency_hz,
        unsustained_loads_n,
        fit,
        monotonic: pts.len() >= 3 && trend != 0.0 && reversals == 0,
        reversals,
        spearman: spearman(&pts),
        sustained_min_amplitude_mpa: min_amplitude,
    }
}

/// Experiment C's reading.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct PeriodTwo {
    /// Index of the first period-2 window after the trained one.
    pub index: Option<usize>,
    /// Its load, N.
    pub load_n: Option<f64>,
    /// Every period-2 window's load, N.
    pub loads_n: Vec<f64>,
    /// Runs of consecutive period-2 windows.
    pub runs: usize,
    /// Period 2 appears intermittently: its windows are interrupted by others (more than
    /// one run).
    pub intermittent: bool,
    /// Whether the first period-2 window rides the clamp.
    pub first_rides_clamp: Option<bool>,
    /// The trained window's regime.
    pub trained: Option<Regime>,
}

/// **Experiment C** — the paper: "The dynamics switched from chaotic dynamics to period 2
/// dynamics when the external load was 170 N […] period 2 dynamics appeared intermittently,
/// acting as a window of the period-doubling bifurcation."
///
/// The switch is the first window after the trained one (window 0) classified
/// `periodic:2`, including one that alternates between the clamp limits (it rides the
/// clamp, and says so); period 2 is intermittent when its windows form more than one run.
pub fn first_period_two(loads: &[f64], windows: &[Attractor]) -> PeriodTwo {
    let n = windows.len().min(loads.len());
    let is_p2: Vec<bool> = windows[..n].iter().map(|a| a.regime == Regime::Periodic(2)).collect();
    let first = (1..n).find(|&i| is_p2[i]);
    let runs = (0..n).filter(|&i| is_p2[i] && (i == 0 || !is_p2[i - 1])).count();
    PeriodTwo {
        index: first,
        load_n: first.map(|i| loads[i]),
        loads_n: (0..n).filter(|&i| is_p2[i]).map(|i| loads[i]).collect(),
        runs,
        intermittent: runs > 1,
        first_rides_clamp: first.map(|i| windows[i].rides_clamp),
        trained: windows.first().map(|a| a.regime),
    }
}

/// Experiment D's reading.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ChaosAfterPeriodFour {
    /// Index of the first period-4 window.
    pub period_four_index: Option<usize>,
    /// Index of the first chaotic window after it.
    pub index: Option<usize>,
    /// Its load, N.
    pub load_n: Option<f64>,
    /// Every chaotic window's load after the first period-4 one, N.
    pub chaotic_loads_n: Vec<f64>,
    /// What the windows after period 4 are, in order, until the switch (e.g. `periodic:2`
    /// windows between period 4 and chaos).
    pub regimes_before: Vec<Regime>,
}

/// **Experiment D** — the paper: "The dynamics switched to chaotic dynamics with a
/// one-dimensional attractor in the delay coordinate and broad spectra at the external load
/// 200 N".
///
/// The switch is the first window classified chaotic after the first `periodic:4` window
/// (the trained orbit; `None` when no window is period 4). The experiment confirms the chaos
/// of that window with its largest Lyapunov exponent and its return map
/// ([`super::lyapunov`]).
pub fn chaos_after_period_four(loads: &[f64], windows: &[Attractor]) -> ChaosAfterPeriodFour {
    let n = windows.len().min(loads.len());
    let p4 = (0..n).find(|&i| windows[i].regime == Regime::Periodic(4));
    let first = p4.and_then(|p| (p + 1..n).find(|&i| windows[i].regime == Regime::Chaotic));
    ChaosAfterPeriodFour {
        period_four_index: p4,
        index: first,
        load_n: first.map(|i| loads[i]),
        chaotic_loads_n: p4.map_or(Vec::new(), |p| {
            (p + 1..n)
                .filter(|&i| windows[i].regime == Regime::Chaotic)
                .map(|i| loads[i])
                .collect()
        }),
        regimes_before: match (p4, first) {
            (Some(p), Some(f)) => windows[p + 1..f].iter().map(|a| a.regime).collect(),
            (Some(p), None) => windows[p + 1..n].iter().map(|a| a.regime).collect(),
            _ => Vec::new(),
        },
    }
}

/// The detail of a [`SwitchReading`]: the rule's own result.
#[derive(Debug, Clone, PartialEq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum SwitchDetail {
    /// [`regime::first_change`]'s change.
    FirstChange(Option<Change>),
    /// [`abrupt_change`].
    AbruptChange(AbruptChange),
    /// [`frequency_interpolation`].
    FrequencyInterpolation(Interpolation),
    /// [`first_period_two`].
    FirstPeriodTwo(PeriodTwo),
    /// [`chaos_after_period_four`].
    ChaosAfterPeriodFour(ChaosAfterPeriodFour),
}

/// One rule's reading of a sweep: its switching window and load, in one shape for every rule.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct SwitchReading {
    /// The rule.
    pub rule: SwitchRule,
    /// The switching window (for B: the first window without a sustained cycle).
    pub index: Option<usize>,
    /// Its load, N.
    pub load_n: Option<f64>,
    /// One line: what changed into what.
    pub reason: String,
    /// The rule's own result.
    pub detail: SwitchDetail,
}

/// Reads the windows `windows` at `loads` (load order) by `rule`. `trained_amplitude_mpa` is
/// the trained targets' amplitude ([`frequency_interpolation`] only; the first window's
/// amplitude when `None`).
pub fn read(
    rule: SwitchRule,
    loads: &[f64],
    windows: &[Attractor],
    trained_amplitude_mpa: Option<f64>,
) -> SwitchReading {
    let describe = |i: Option<usize>| i.and_then(|i| windows.get(i)).map(Attractor::describe);
    let none = "no switch up to the last load".to_string();
    match rule {
        SwitchRule::FirstChange => {
            let c = regime::first_change(windows);
            SwitchReading {
                rule,
                index: c.map(|(i, _)| i),
                load_n: c.and_then(|(i, _)| loads.get(i).copied()),
                reason: c.map_or(none, |(i, ch)| {
                    format!("{ch}: {} → {}", windows[0].describe(), windows[i].describe())
                }),
                detail: SwitchDetail::FirstChange(c.map(|(_, ch)| ch)),
            }
        }
        SwitchRule::AbruptChange => {
            let a = abrupt_change(loads, windows);
            let reason = match (&a.change, &a.before, &a.after, a.after_state) {
                (Some(c), Some(b), Some(x), Some(s)) => {
                    format!("{c}: {} → {} ({})", b.describe(), x.describe(), s.name())
                }
                _ => none,
            };
            SwitchReading {
                rule,
                index: a.index,
                load_n: a.load_n,
                reason,
                detail: SwitchDetail::AbruptChange(a),
            }
        }
        SwitchRule::FrequencyInterpolation => {
            let amp = trained_amplitude_mpa
                .or_else(|| windows.first().map(|a| a.amplitude_mpa))
                .unwrap_or(0.0);
            let b = frequency_interpolation(loads, windows, amp);
            let index = b.sustained.iter().position(|s| !s);
            let reason = format!(
                "{} of {} windows sustain a cycle; frequency R² {}, {}",
                b.sustained.iter().filter(|s| **s).count(),
                b.sustained.len(),
                b.fit.map_or("n/a".into(), |f| format!("{:.3}", f.r2)),
                if b.monotonic { "monotone" } else { "not monotone" }
            );
            SwitchReading {
                rule,
                index,
                load_n: b.first_unsustained_n,
                reason,
                detail: SwitchDetail::FrequencyInterpolation(b),
            }
        }
        SwitchRule::FirstPeriodTwo => {
            let c = first_period_two(loads, windows);
            let reason = c.index.map_or(none, |i| {
                format!(
                    "{} → {}{}",
                    windows[0].describe(),
                    windows[i].describe(),
                    if c.intermittent { "; period 2 intermittent" } else { "" }
                )
            });
            SwitchReading {
                rule,
                index: c.index,
                load_n: c.load_n,
                reason,
                detail: SwitchDetail::FirstPeriodTwo(c),
            }
        }
        SwitchRule::ChaosAfterPeriodFour => {
            let d = chaos_after_period_four(loads, windows);
            let reason = match (d.period_four_index, d.index) {
                (None, _) => "no window is period 4".to_string(),
                (Some(p), Some(_)) => format!(
                    "{} → {}",
                    describe(Some(p)).unwrap_or_default(),
                    describe(d.index).unwrap_or_default()
                ),
                (Some(_), None) => "no chaotic window after period 4".to_string(),
            };
            SwitchReading {
                rule,
                index: d.index,
                load_n: d.load_n,
                reason,
                detail: SwitchDetail::ChaosAfterPeriodFour(d),
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::pam::noise;
    use crate::reservoir::regime::classify;
    use rand::Rng;

    fn sweep() -> Vec<f64> {
        (0..31).map(|i| 100.0 + 5.0 * i as f64).collect()
    }

    fn jitter(v: Vec<f64>, amount: f64, seed: u64) -> Vec<f64> {
        let mut rng = noise::stream(seed, "test/switch");
        v.into_iter()
            .map(|x| x + amount * (rng.random::<f64>() - 0.5))
            .collect()
    }

    fn sine(period_steps: f64, amplitude: f64, n: usize) -> Vec<f64> {
        (0..n)
            .map(|i| 0.3 + amplitude * (i as f64 * std::f64::consts::TAU / period_steps).sin())
            .collect()
    }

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
    fn a_smooth_drift_then_a_collapse_switches_at_the_collapse() {
        // The period drifts 12 → 14.4 steps (+20 %) and the amplitude 0.2 → 0.14 MPa over
        // 100–190 N, 1–3 % per window; at 195 N the cycle collapses to a nearly static
        // jitter. first_change fires inside the drift; the abrupt-change rule at 195 N.
        let loads = sweep();
        let windows: Vec<Attractor> = loads
            .iter()
            .enumerate()
            .map(|(i, &f)| {
                let u = if f < 195.0 {
                    let t = i as f64 / 18.0;
                    sine(12.0 * (1.0 + 0.2 * t), 0.2 * (1.0 - 0.3 * t), 1000)
                } else {
                    vec![0.45; 1000]
                };
                classify(&jitter(u, 0.004, i as u64), 0.1)
            })
            .collect();
        let generic = regime::first_change(&windows).unwrap();
        assert!(
            loads[generic.0] < 190.0,
            "the generic rule fires on the drift at {}",
            loads[generic.0]
        );
        let a = abrupt_change(&loads, &windows);
        assert_eq!(a.load_n, Some(195.0));
        assert_eq!(a.change, Some(Change::Kind));
        assert_eq!(a.after_state, Some(AfterState::Static));
        let d = a.drift.unwrap();
        assert_eq!((d.from_n, d.to_n), (100.0, 190.0));
        assert!((d.period_change.unwrap() - 0.2).abs() < 0.03, "{d:?}");
        assert!((d.amplitude_change + 0.3).abs() < 0.05, "{d:?}");
        assert!(d.frequency_change.unwrap() < -0.1);
        assert!(d.max_step_period_change.unwrap() < regime::PERIOD_TOLERANCE);
        let r = read(SwitchRule::AbruptChange, &loads, &windows, None);
        assert_eq!(r.load_n, Some(195.0));
        assert!(r.reason.contains("static"), "{}", r.reason);
    }

    #[test]
    fn a_jump_to_a_rail_oscillation_is_a_switch_and_says_so() {
        let loads = sweep();
        let windows: Vec<Attractor> = loads
            .iter()
            .enumerate()
            .map(|(i, &f)| {
                let u = if f < 190.0 {
                    jitter(sine(12.0, 0.2, 1000), 0.004, i as u64)
                } else {
                    // Rail to rail every 9 steps: 4 steps at 0.5, 5 at 0.
                    (0..1000).map(|n| if n % 9 < 4 { 0.5 } else { 0.0 }).collect()
                };
                classify(&u, 0.1)
            })
            .collect();
        let a = abrupt_change(&loads, &windows);
        assert_eq!(a.load_n, Some(190.0));
        assert_eq!(a.after_state, Some(AfterState::RailOscillation), "{:?}", a.after);
        // Nearly static: an oscillation a fifth of the size.
        let small = classify(&jitter(sine(12.0, 0.04, 1000), 0.004, 99), 0.1);
        assert_eq!(AfterState::of(&small, &windows[0]), AfterState::NearlyStatic);
        // No change at all: no switch, the drift spans the sweep.
        let flat: Vec<Attractor> = (0..31)
            .map(|i| classify(&jitter(sine(12.0, 0.2, 1000), 0.004, i), 0.1))
            .collect();
        let a = abrupt_change(&loads, &flat);
        assert_eq!(a.index, None);
        assert_eq!(a.drift.unwrap().to_n, 250.0);
    }

    #[test]
    fn interpolated_frequency_is_linear_and_monotone_and_gaps_are_counted() {
        let loads = sweep();
        // Period 12 → 24 steps with the frequency linear in the load; two windows (150, 155 N)
        // lose their cycle (amplitude 0.03 < half of 0.2).
        let windows: Vec<Attractor> = loads
            .iter()
            .enumerate()
            .map(|(i, &f)| {
                let freq = 1.0 / 12.0 + (1.0 / 24.0 - 1.0 / 12.0) * (f - 100.0) / 150.0;
                let amp = if f == 150.0 || f == 155.0 { 0.03 } else { 0.2 };
                classify(&jitter(sine(1.0 / freq, amp, 1000), 0.004, i as u64), 0.1)
            })
            .collect();
        let b = frequency_interpolation(&loads, &windows, 0.2);
        assert_eq!(b.unsustained_loads_n, vec![150.0, 155.0]);
        assert_eq!(b.first_unsustained_n, Some(150.0));
        let fit = b.fit.unwrap();
        assert!(fit.r2 > 0.99, "{fit:?}");
        assert!(fit.slope < 0.0);
        assert!(b.monotonic && b.reversals == 0, "{b:?}");
        assert!(b.spearman.unwrap() < -0.99);
        // A flat frequency with a jump at the end: no linear interpolation.
        let jump: Vec<Attractor> = loads
            .iter()
            .enumerate()
            .map(|(i, &f)| {
                let p = if f < 230.0 { 12.0 } else { 20.0 };
                classify(&jitter(sine(p, 0.2, 1000), 0.004, 50 + i as u64), 0.1)
            })
            .collect();
        let j = frequency_interpolation(&loads, &jump, 0.2);
        assert!(j.fit.unwrap().r2 < 0.9, "{:?}", j.fit);
        // A frequency that falls, then rises again, is not monotone.
        let vee: Vec<Attractor> = loads
            .iter()
            .enumerate()
            .map(|(i, &f)| {
                let p = 12.0 + 8.0 * (1.0 - ((f - 175.0) / 75.0).abs());
                classify(&jitter(sine(p, 0.2, 1000), 0.004, 90 + i as u64), 0.1)
            })
            .collect();
        let v = frequency_interpolation(&loads, &vee, 0.2);
        assert!(!v.monotonic && v.reversals > 0, "{v:?}");
    }

    #[test]
    fn period_two_after_chaos_and_its_intermittency() {
        // Chaos (a = 3.7) to 165 N, period 2 at 170–180 N, chaos at 185–195 N, period 2
        // (a 0/0.5 alternation at the clamp) from 200 N.
        let loads = sweep();
        let windows: Vec<Attractor> = loads
            .iter()
            .enumerate()
            .map(|(i, &f)| {
                let u = if f < 170.0 || (185.0..200.0).contains(&f) {
                    jitter(logistic(3.7, 1000), 0.005, i as u64)
                } else if f < 185.0 {
                    jitter(logistic(3.2, 1000), 0.005, i as u64)
                } else {
                    (0..1000).map(|n| if n % 2 == 0 { 0.0 } else { 0.5 }).collect()
                };
                classify(&u, 0.2)
            })
            .collect();
        let c = first_period_two(&loads, &windows);
        assert_eq!(c.load_n, Some(170.0));
        assert_eq!(c.trained, Some(Regime::Chaotic));
        assert_eq!(c.runs, 2);
        assert!(c.intermittent);
        assert_eq!(c.first_rides_clamp, Some(false));
        assert_eq!(c.loads_n.first(), Some(&170.0));
        assert!(c.loads_n.contains(&200.0) && c.loads_n.contains(&250.0));
        // Only the clamp alternation: it is the switch, and it rides the clamp.
        let rail: Vec<Attractor> = loads
            .iter()
            .enumerate()
            .map(|(i, &f)| {
                let u = if f < 190.0 {
                    jitter(logistic(3.7, 1000), 0.005, 200 + i as u64)
                } else {
                    (0..1000).map(|n| if n % 2 == 0 { 0.0 } else { 0.5 }).collect()
                };
                classify(&u, 0.2)
            })
            .collect();
        let c = first_period_two(&loads, &rail);
        assert_eq!(
            (c.load_n, c.first_rides_clamp, c.intermittent),
            (Some(190.0), Some(true), false)
        );
    }

    #[test]
    fn chaos_after_period_four_from_a_logistic_sequence() {
        // Period 4 (a = 3.5) to 185 N, then period 2 (a = 3.2) at 190–195, chaos (a = 3.7)
        // from 200 N: the switch is 200 N, the period 2 on the way is reported.
        let loads = sweep();
        let windows: Vec<Attractor> = loads
            .iter()
            .enumerate()
            .map(|(i, &f)| {
                let a = if f < 190.0 {
                    3.5
                } else if f < 200.0 {
                    3.2
                } else {
                    3.7
                };
                classify(&jitter(logistic(a, 1000), 0.005, i as u64), 0.2)
            })
            .collect();
        let d = chaos_after_period_four(&loads, &windows);
        assert_eq!(d.period_four_index, Some(0));
        assert_eq!(d.load_n, Some(200.0));
        let mut before = vec![Regime::Periodic(4); 17];
        before.extend([Regime::Periodic(2); 2]);
        assert_eq!(d.regimes_before, before);
        assert_eq!(d.chaotic_loads_n.len(), 11);
        let r = read(SwitchRule::ChaosAfterPeriodFour, &loads, &windows, None);
        assert_eq!(r.load_n, Some(200.0));
        // Chaos from the start (no period 4): no reading.
        let chaos: Vec<Attractor> = (0..31)
            .map(|i| classify(&jitter(logistic(3.7, 1000), 0.005, 300 + i), 0.2))
            .collect();
        let d = chaos_after_period_four(&loads, &chaos);
        assert_eq!((d.period_four_index, d.load_n), (None, None));
        assert_eq!(
            read(SwitchRule::ChaosAfterPeriodFour, &loads, &chaos, None).reason,
            "no window is period 4"
        );
    }

    #[test]
    fn rules_have_names_and_the_papers_sentences() {
        for r in SwitchRule::ALL {
            assert_eq!(SwitchRule::from_name(r.name()), Some(r));
            assert!(!r.paper_sentence().is_empty());
        }
        assert_eq!(SwitchRule::from_name("nope"), None);
        assert_eq!(
            serde_json::to_value(SwitchRule::FirstPeriodTwo).unwrap(),
            serde_json::json!("first_period_two")
        );
        // The generic rule is first_change's.
        let loads = sweep();
        let w: Vec<Attractor> = (0..31)
            .map(|i| {
                classify(
                    &jitter(sine(12.0, if i < 10 { 0.2 } else { 0.05 }, 1000), 0.004, i),
                    0.1,
                )
            })
            .collect();
        let r = read(SwitchRule::FirstChange, &loads, &w, None);
        assert_eq!(r.load_n, Some(150.0));
        assert_eq!(r.detail, SwitchDetail::FirstChange(Some(Change::Amplitude)));
    }
}
