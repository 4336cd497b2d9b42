//! Phases of a session and their load schedules.

use serde::{Deserialize, Serialize};

use super::SessionError;
use crate::rig::RigInfo;

/// What a rig accepts (or every rig of a session: the intersection of their limits).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RigLimits {
    /// Load range, N.
    pub load_n: [f64; 2],
    /// Pressure command range, MPa.
    pub pressure_mpa: [f64; 2],
}

impl RigLimits {
    /// What any rig accepts before its own limits are met.
    const ANY: Self = Self {
        load_n: [f64::NEG_INFINITY, f64::INFINITY],
        pressure_mpa: [f64::NEG_INFINITY, f64::INFINITY],
    };

    /// The limits every rig of `rigs` accepts.
    pub fn of(rigs: &[RigInfo]) -> Self {
        Self::meet(&Self::each(rigs))
    }

    /// The limits of each rig of `rigs`, in order.
    pub fn each(rigs: &[RigInfo]) -> Vec<Self> {
        rigs.iter()
            .map(|r| Self {
                load_n: r.load_limits_n,
                pressure_mpa: r.pressure_limits_mpa,
            })
            .collect()
    }

    /// What every one of `each` accepts: the intersection of their ranges.
    pub fn meet(each: &[Self]) -> Self {
        let meet = |[a, b]: [f64; 2], [c, d]: [f64; 2]| [a.max(c), b.min(d)];
        each.iter().fold(Self::ANY, |acc, o| Self {
            load_n: meet(acc.load_n, o.load_n),
            pressure_mpa: meet(acc.pressure_mpa, o.pressure_mpa),
        })
    }
}

/// What a phase does.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum PhaseKind {
    /// Open loop with the signal; nothing collected.
    Washout,
    /// Open loop with the signal; (x_n, target) rows collected.
    Collect,
    /// Fit the readout on everything collected.
    Train,
    /// Open loop with the signal; outputs computed.
    Open,
    /// Closed loop (paper Eq. 6).
    Closed,
}

/// What a collect phase learns.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum TargetSpec {
    /// Teacher forcing: each rig's next input p*_{n+1}.
    NextInput,
    /// A sensor of each rig (column in its samples) at a sub-sample of the same step.
    Sensor {
        /// Column of the sensor in the rig's samples.
        column: usize,
        /// Sub-sample index.
        subsample: usize,
    },
}

/// Load from `start_n`, changed by `step_n` every `every_steps` steps, never past `stop_n`;
/// `every_steps = 0` holds `start_n`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct LoadSchedule {
    /// First load, N.
    pub start_n: f64,
    /// Bound of the ramp, N.
    pub stop_n: f64,
    /// Change per interval, N.
    pub step_n: f64,
    /// Steps per interval (0: constant).
    pub every_steps: u64,
}

impl LoadSchedule {
    /// A constant load.
    pub fn constant(load_n: f64) -> Self {
        Self {
            start_n: load_n,
            stop_n: load_n,
            step_n: 0.0,
            every_steps: 0,
        }
    }

    /// Checks the numbers against the rigs' load limits.
    pub fn check(&self, limits_n: [f64; 2]) -> Result<(), SessionError> {
        let [lo, hi] = limits_n;
        for (name, v) in [
            ("start_n", self.start_n),
            ("stop_n", self.stop_n),
            ("step_n", self.step_n),
        ] {
            if !v.is_finite() {
                return Err(SessionError::Invalid(format!(
                    "load schedule {name} must be finite, got {v}"
                )));
            }
        }
        for (name, v) in [("start_n", self.start_n), ("stop_n", self.stop_n)] {
            if v < lo || v > hi {
                return Err(SessionError::Invalid(format!(
                    "load schedule {name} = {v} N is outside the rigs' load range [{lo}, {hi}] N"
                )));
            }
        }
        Ok(())
    }

    /// Load at step `i` of the phase.
    pub fn load_at(&self, i: u64) -> f64 {
        if self.every_steps == 0 || self.step_n == 0.0 {
            return self.start_n;
        }
        let v = self.start_n + self.step_n * (i / self.every_steps) as f64;
        if self.step_n > 0.0 {
            v.min(self.stop_n)
        } else {
            v.max(self.stop_n)
        }
    }

    /// The load to send at step `i`: at the first step and at every interval boundary.
    pub fn change_at(&self, i: u64) -> Option<f64> {
        let boundary = i == 0 || (self.every_steps > 0 && i % self.every_steps == 0);
        boundary.then(|| self.load_at(i))
    }
}

/// One phase, with its signals already generated.
#[derive(Debug, Clone, PartialEq)]
pub struct PhaseSpec {
    /// What it does.
    pub kind: PhaseKind,
    /// Steps (0 for train).
    pub steps: u64,
    /// Drive pressures per rig (one series for all rigs, or one per rig), MPa; read from
    /// `offset`. Needs `offset + steps + 1` values for a next-input target.
    pub signals: Vec<Vec<f64>>,
    /// First index into the signals.
    pub offset: usize,
    /// Load schedule of every rig during the phase (`None`: keep the current load).
    pub load: Option<LoadSchedule>,
    /// Load schedules per rig (empty, or one entry per rig in state order): an entry
    /// replaces `load` for its rig (`None`: the rig follows `load`).
    pub rig_loads: Vec<Option<LoadSchedule>>,
    /// Collect target.
    pub target: TargetSpec,
    /// Label.
    pub label: String,
    /// COLLECT only: drop the rows collected so far and start a new training set with this
    /// phase's target (a trained readout stays). Without it, a COLLECT whose target differs
    /// from the rows already collected is refused: mixed rows would fit both targets at once.
    pub new_training_set: bool,
}

impl PhaseSpec {
    /// A phase without signals.
    pub fn new(kind: PhaseKind, steps: u64, label: &str) -> Self {
        Self {
            kind,
            steps,
            signals: Vec::new(),
            offset: 0,
            load: None,
            rig_loads: Vec::new(),
            target: TargetSpec::NextInput,
            label: label.into(),
            new_training_set: false,
        }
    }

    /// Starts a new training set (COLLECT; see [`PhaseSpec::new_training_set`]).
    pub fn with_new_training_set(mut self) -> Self {
        self.new_training_set = true;
        self
    }

    /// Drive signal, one series for every rig, read from `offset`.
    pub fn with_signal(mut self, series: Vec<f64>, offset: usize) -> Self {
        self.signals = vec![series];
        self.offset = offset;
        self
    }

    /// Load schedule.
    pub fn with_load(mut self, load: LoadSchedule) -> Self {
        self.load = Some(load);
        self
    }

    /// Load schedule of rig `k` (state order) alone, the others following `load`.
    pub fn with_rig_load(mut self, rigs: usize, k: usize, load: LoadSchedule) -> Self {
        self.rig_loads.resize(rigs, None);
        if let Some(slot) = self.rig_loads.get_mut(k) {
            *slot = Some(load);
        }
        self
    }

    /// The load schedule rig `k` follows during the phase (`None`: it keeps its load).
    pub fn load_for(&self, k: usize) -> Option<&LoadSchedule> {
        self.rig_loads.get(k).and_then(Option::as_ref).or(self.load.as_ref())
    }

    /// Whether the phase sets rig `k`'s load (and so ends a load override of that rig).
    pub fn sets_load_of(&self, k: usize) -> bool {
        self.load_for(k).is_some()
    }

    /// Collect target.
    pub fn with_target(mut self, target: TargetSpec) -> Self {
        self.target = target;
        self
    }

    /// Input of rig `k` at step `i` of the phase.
    pub fn input(&self, k: usize, i: u64) -> Option<f64> {
        let s = self.signals.get(k).or_else(|| self.signals.first())?;
        let index = usize::try_from(i).ok().and_then(|i| self.offset.checked_add(i))?;
        s.get(index).copied()
    }

    /// Checks the phase for rigs with limits `each` (one entry per rig, state order): each
    /// rig's load schedule within that rig's load limits, the drive signals within the
    /// pressure limits (so that what a recording says was commanded is what the rigs
    /// applied).
    pub fn check(&self, each: &[RigLimits]) -> Result<(), SessionError> {
        let rigs = each.len();
        let limits = &RigLimits::meet(each);
        let label = if self.label.is_empty() {
            format!("{:?}", self.kind).to_lowercase()
        } else {
            self.label.clone()
        };
        if !self.rig_loads.is_empty() && self.rig_loads.len() != rigs {
            return Err(SessionError::Invalid(format!(
                "phase {label}: give no per-rig loads or one entry per rig ({rigs}), got {}",
                self.rig_loads.len()
            )));
        }
        for (k, rig) in each.iter().enumerate() {
            if let Some(l) = self.load_for(k) {
                l.check(rig.load_n)
                    .map_err(|e| SessionError::Invalid(format!("phase {label}, rig {k}: {e}")))?;
            }
        }
        let needs_signal = matches!(self.kind, PhaseKind::Washout | PhaseKind::Collect | PhaseKind::Open);
        if self.kind != PhaseKind::Train && self.steps == 0 {
            return Err(SessionError::Invalid(format!("phase {label}: steps must be > 0")));
        }
        if !self.signals.is_empty() && self.signals.len() != 1 && self.signals.len() != rigs {
            return Err(SessionError::Invalid(format!(
                "phase {label}: give one signal for all rigs or one per rig ({rigs}), got {}",
                self.signals.len()
            )));
        }
        if needs_signal && self.signals.is_empty() {
            return Err(SessionError::Invalid(format!(
                "phase {label}: a {:?} phase needs a signal",
                self.kind
            )));
        }
        let extra = usize::from(self.kind == PhaseKind::Collect && self.target == TargetSpec::NextInput);
        // Checked: an offset near usize::MAX must not wrap the length check around (it did,
        // and the rig then got pressures that were not in the sequence).
        let need = usize::try_from(self.steps)
            .ok()
            .and_then(|steps| self.offset.checked_add(steps))
            .and_then(|n| n.checked_add(extra));
        for (k, s) in self.signals.iter().enumerate() {
            let need = need.ok_or_else(|| {
                SessionError::Invalid(format!(
                    "phase {label}: signal offset {} + {} steps is beyond any signal; use an offset within the signal",
                    self.offset, self.steps
                ))
            })?;
            if needs_signal && s.len() < need {
                return Err(SessionError::Invalid(format!(
                    "phase {label}: signal {k} has {} values but needs {need} (offset {} + {} steps{})",
                    s.len(),
                    self.offset,
                    self.steps,
                    if extra == 1 {
                        " + 1 for the next-input target"
                    } else {
                        ""
                    }
                )));
            }
            if let Some((i, v)) = s.iter().enumerate().find(|(_, v)| !v.is_finite()) {
                return Err(SessionError::Invalid(format!(
                    "phase {label}: signal {k} value {i} is not finite ({v})"
                )));
            }
            let [lo, hi] = limits.pressure_mpa;
            let mut used = s.iter().enumerate().skip(self.offset).take(self.steps as usize + extra);
            if let Some((i, v)) = used.find(|(_, &v)| v < lo || v > hi) {
                return Err(SessionError::Invalid(format!(
                    "phase {label}: signal {k} asks for {v} MPa at value {i}, outside the rigs' pressure limits [{lo}, {hi}] MPa; scale the signal into them"
                )));
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const TEST_LIMITS: RigLimits = RigLimits {
        load_n: [0.0, 400.0],
        pressure_mpa: [0.0, 0.6],
    };

    #[test]
    fn ramp_of_the_paper() {
        // 100 -> 250 N by 5 N every 2000 steps.
        let s = LoadSchedule {
            start_n: 100.0,
            stop_n: 250.0,
            step_n: 5.0,
            every_steps: 2000,
        };
        assert_eq!(s.change_at(0), Some(100.0));
        assert_eq!(s.change_at(1), None);
        assert_eq!(s.change_at(2000), Some(105.0));
        assert_eq!(s.load_at(61_999), 250.0);
        assert_eq!(s.load_at(1_000_000), 250.0);
        assert_eq!(LoadSchedule::constant(80.0).change_at(500), None);
        assert!(s.check([0.0, 200.0]).is_err());
        assert!(LoadSchedule { step_n: f64::NAN, ..s }.check([0.0, 400.0]).is_err());
    }

    #[test]
    fn signals_beyond_the_pressure_limits_are_refused() {
        let high = PhaseSpec::new(PhaseKind::Open, 3, "o").with_signal(vec![0.1, 5.0, 0.3], 0);
        let e = high.check(&[TEST_LIMITS]).unwrap_err().to_string();
        assert!(e.contains("5 MPa") && e.contains("[0, 0.6]"), "{e}");
        // Values outside the steps the phase reads do not matter.
        let unused = PhaseSpec::new(PhaseKind::Open, 2, "o").with_signal(vec![-1.0, 0.1, 0.2, 9.0], 1);
        assert!(unused.check(&[TEST_LIMITS]).is_ok());
    }

    #[test]
    fn phases_are_checked() {
        let ok = PhaseSpec::new(PhaseKind::Collect, 3, "c").with_signal(vec![0.1, 0.2, 0.3, 0.4], 0);
        assert!(ok.check(&[TEST_LIMITS]).is_ok());
        let short = PhaseSpec::new(PhaseKind::Collect, 4, "c").with_signal(vec![0.1, 0.2, 0.3, 0.4], 0);
        assert!(short.check(&[TEST_LIMITS]).unwrap_err().to_string().contains("needs 5"));
        assert!(PhaseSpec::new(PhaseKind::Open, 3, "o").check(&[TEST_LIMITS]).is_err());
        assert!(PhaseSpec::new(PhaseKind::Closed, 0, "z").check(&[TEST_LIMITS]).is_err());
        let nan = PhaseSpec::new(PhaseKind::Open, 1, "n").with_signal(vec![f64::NAN, 0.1], 0);
        assert!(nan.check(&[TEST_LIMITS]).is_err());
    }

    #[test]
    fn an_offset_near_the_end_of_usize_does_not_wrap_the_length_check() {
        // Regression: offset 2⁶⁴−1 made offset + steps + 1 wrap to a small number, the check
        // passed and the phase drove pressures that were not in the sequence.
        let s = vec![0.3; 4];
        for offset in [usize::MAX, usize::MAX - 1, usize::MAX - 3] {
            let p = PhaseSpec::new(PhaseKind::Collect, 3, "c").with_signal(s.clone(), offset);
            let e = p.check(&[TEST_LIMITS]).unwrap_err().to_string();
            assert!(e.contains("beyond") || e.contains("needs"), "{e}");
            assert_eq!(p.input(0, 2), None);
        }
    }
}
