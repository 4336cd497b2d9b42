//! Phases of a session and their load schedules.

use serde::{Deserialize, Serialize};

use super::SessionError;
use crate::reservoir::online::{Learner, OnlineError, UpdateCost};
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
    /// OPEN or CLOSED only: the readout learns online during the phase (issue 26; see
    /// [`OnlineSpec`]). `None`: the readout stays as it is.
    pub online: Option<OnlineSpec>,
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
            online: None,
        }
    }

    /// Learns the readout online during the phase (see [`PhaseSpec::online`]).
    pub fn with_online(mut self, online: OnlineSpec) -> Self {
        self.online = Some(online);
        self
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
        if let Some(online) = &self.online {
            online
                .check(self)
                .map_err(|e| SessionError::Invalid(format!("phase {label}: {e}")))?;
        }
        Ok(())
    }
}

/// Online learning during an OPEN or CLOSED phase: the readout keeps learning while the
/// phase runs (RLS or LMS teacher-forced in an OPEN phase, FORCE in a CLOSED one). The
/// target is the phase's own ([`PhaseSpec::target`]): with [`TargetSpec::NextInput`] the
/// phase's signal read one step ahead, p*_{n+1} (in a CLOSED phase the signal is the target
/// only; it drives nothing), with [`TargetSpec::Sensor`] that sensor of each rig.
///
/// The update of step i happens after the step's output ŷ_n (and in closed loop after the
/// next command was taken from it), at the step boundary: ŷ_n uses the weights before the
/// update, as in Sussillo & Abbott 2009.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct OnlineSpec {
    /// The learner and its settings.
    pub learner: Learner,
    /// Update every k-th step of the window (k >= 1).
    #[serde(default = "one")]
    pub every_steps: u64,
    /// First phase step that updates.
    #[serde(default)]
    pub start_step: u64,
    /// Phase step where the updates stop (exclusive); `None`: the phase's end.
    #[serde(default)]
    pub stop_step: Option<u64>,
    /// Continue the previous online phase's learner state (P, its update count) instead
    /// of starting from P₀ = I/α; the learner settings must be the same (RLS may resume as
    /// FORCE and back: the same rule).
    #[serde(default)]
    pub resume: bool,
    /// Learn in standard units (the default): each state value centred and scaled by the
    /// mean and standard deviation of the session's states before the phase (spec 2's
    /// z-scoring, as the ridge fit), so that P₀ = I/α and a learning rate mean the same for
    /// a pressure in MPa and a resistance in Ω. The readout stays in raw units. Off: the
    /// learner works on the raw state (as ReservoirPy does).
    #[serde(default = "yes")]
    pub standardise: bool,
}

fn one() -> u64 {
    1
}

fn yes() -> bool {
    true
}

impl OnlineSpec {
    /// Updates at every step of the whole phase, from a fresh learner.
    pub fn new(learner: Learner) -> Self {
        Self {
            learner,
            every_steps: 1,
            start_step: 0,
            stop_step: None,
            resume: false,
            standardise: true,
        }
    }

    /// Learns on the raw state, not in standard units (see [`OnlineSpec::standardise`]).
    pub fn raw_units(mut self) -> Self {
        self.standardise = false;
        self
    }

    /// Updates every `k` steps.
    pub fn every(mut self, k: u64) -> Self {
        self.every_steps = k;
        self
    }

    /// Updates from phase step `start` to `stop` (exclusive; `None`: the phase's end).
    pub fn window(mut self, start: u64, stop: Option<u64>) -> Self {
        self.start_step = start;
        self.stop_step = stop;
        self
    }

    /// Continues the previous online phase's learner.
    pub fn resumed(mut self) -> Self {
        self.resume = true;
        self
    }

    /// The phase step where the updates stop, for a phase of `steps` steps.
    pub fn stop_in(&self, steps: u64) -> u64 {
        self.stop_step.unwrap_or(steps)
    }

    /// Whether phase step `i` of a phase of `steps` steps updates.
    #[inline]
    pub fn updates_at(&self, i: u64, steps: u64) -> bool {
        i >= self.start_step && i < self.stop_in(steps) && (i - self.start_step) % self.every_steps.max(1) == 0
    }

    /// Updates the setting makes in a phase of `steps` steps.
    pub fn updates_in(&self, steps: u64) -> u64 {
        let stop = self.stop_in(steps).min(steps);
        if stop <= self.start_step {
            return 0;
        }
        (stop - self.start_step).div_ceil(self.every_steps.max(1))
    }

    /// The cost of one update for a D-dimensional state and K outputs.
    pub fn update_cost(&self, dim: usize, outputs: usize) -> UpdateCost {
        self.learner.update_cost(dim, outputs)
    }

    /// Multiply-adds per step of the update window, averaged (one update's cost / k): what a
    /// server multiplies by its step rate (1/τ) to bound the learning's CPU per second.
    pub fn multiply_adds_per_step(&self, dim: usize, outputs: usize) -> f64 {
        self.update_cost(dim, outputs).multiply_adds as f64 / self.every_steps.max(1) as f64
    }

    /// Checks the setting against `phase`: the learner's numbers, every_steps >= 1, the
    /// window inside the phase, the learner fit for the phase's kind (RLS, LMS in OPEN;
    /// FORCE in CLOSED), and a target for every updating step. Each error names its field.
    pub fn check(&self, phase: &PhaseSpec) -> Result<(), OnlineError> {
        self.learner.check()?;
        let joint = match &self.learner {
            Learner::Rls(p) | Learner::Force(p) => p.intercept == crate::reservoir::online::Intercept::Joint,
            Learner::Lms(p) => p.fit_intercept,
        };
        if self.standardise && !joint {
            return Err(OnlineError::setting(
                "standardise",
                true,
                "centring the state moves the intercept: learn it jointly (intercept = joint, or fit_intercept for LMS), or set standardise = false",
            ));
        }
        if self.every_steps == 0 {
            return Err(OnlineError::setting(
                "every_steps",
                0,
                "update every k >= 1 steps (1: every step)",
            ));
        }
        let stop = self.stop_in(phase.steps);
        if self.start_step >= stop {
            return Err(OnlineError::setting(
                "start_step",
                self.start_step,
                format!("the updates must start before they stop (stop_step {stop}); use start_step < stop_step"),
            ));
        }
        if stop > phase.steps {
            return Err(OnlineError::setting(
                "stop_step",
                stop,
                format!(
                    "the phase has {} steps; use stop_step <= {} or leave it unset for the phase's end",
                    phase.steps, phase.steps
                ),
            ));
        }
        match (phase.kind, &self.learner) {
            (PhaseKind::Open, Learner::Rls(_) | Learner::Lms(_)) | (PhaseKind::Closed, Learner::Force(_)) => {}
            (PhaseKind::Open, Learner::Force(_)) => {
                return Err(OnlineError::setting(
                    "learner",
                    "force",
                    "FORCE learns while the loop is closed on the readout: use it in a CLOSED phase, or rls/lms in an OPEN one",
                ))
            }
            (PhaseKind::Closed, l) => {
                return Err(OnlineError::setting(
                    "learner",
                    l.name(),
                    "in a CLOSED phase the readout learns from its own fed-back output: that is FORCE (the RLS rule); choose learner force",
                ))
            }
            (kind, _) => {
                return Err(OnlineError::setting(
                    "phase",
                    format!("{kind:?}").to_lowercase(),
                    "online learning runs in OPEN (teacher-forced) or CLOSED (FORCE) phases",
                ))
            }
        }
        if phase.target == TargetSpec::NextInput {
            // The last update, at step stop − 1, reads the signal at offset + stop.
            let need = usize::try_from(stop)
                .ok()
                .and_then(|s| phase.offset.checked_add(s))
                .and_then(|s| s.checked_add(1));
            let short = match need {
                None => true,
                Some(need) => phase.signals.is_empty() || phase.signals.iter().any(|s| s.len() < need),
            };
            if short {
                return Err(OnlineError::setting(
                    "target",
                    "next_input",
                    format!(
                        "the next-input target of the updates up to step {stop} needs a signal of at least offset {} + {stop} + 1 values in the phase (in a CLOSED phase, the target cycle)",
                        phase.offset
                    ),
                ));
            }
        }
        Ok(())
    }
}

impl From<OnlineError> for SessionError {
    /// Settings and shapes are the request's fault (Invalid); a learner that diverged
    /// while running needs a new readout or settings (Precondition).
    fn from(e: OnlineError) -> Self {
        match e {
            OnlineError::Diverged(_) => SessionError::Precondition(e.to_string()),
            other => SessionError::Invalid(other.to_string()),
        }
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

    #[test]
    fn online_settings_read_from_json_with_their_defaults() {
        let spec: OnlineSpec = serde_json::from_str(
            r#"{"learner": {"learner": "force", "forgetting_factor": 0.999, "alpha": 1.0}, "every_steps": 2}"#,
        )
        .unwrap();
        assert_eq!(spec.every_steps, 2);
        assert_eq!(
            (spec.start_step, spec.stop_step, spec.resume, spec.standardise),
            (0, None, false, true)
        );
        let p = spec.learner.rls().unwrap();
        assert_eq!((p.forgetting_factor, p.alpha), (0.999, 1.0));
        assert_eq!(p.intercept, crate::reservoir::online::Intercept::Joint);
        assert_eq!(
            serde_json::from_str::<OnlineSpec>(&serde_json::to_string(&spec).unwrap()).unwrap(),
            spec
        );
        assert!(serde_json::from_str::<OnlineSpec>(r#"{"learner": {"learner": "sgd"}}"#).is_err());
    }
}
