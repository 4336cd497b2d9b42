//! The session engine: steps K rigs together as one reservoir.
//!
//! State x_n = [x_n(rig 0); …; x_n(rig K−1)], each rig's part multiplexed as paper Eq. 3;
//! outputs ŷ_n ∈ ℝ^K (paper Eq. 4); in closed loop output k, clamped (paper Eq. 6), is the
//! next command of rig k. With one rig the arithmetic is exactly
//! [`crate::reservoir::ReservoirLoop`]'s.

use serde::Serialize;

use super::phase::{LoadSchedule, OnlineSpec, PhaseKind, PhaseSpec, RigLimits, TargetSpec};
use super::SessionError;
use crate::cancel::Cancel;
use crate::reservoir::online::{Learner, OnlineLearner, Update};
use crate::reservoir::ridge::Gram;
use crate::reservoir::{clamp_command, Lambda, Multiplexer, Readout, RidgeData, Trained};
use crate::rig::{Rig, RigInfo, StepCommand, StepSamples, StepStart};

/// Settings fixed at creation.
#[derive(Debug, Clone, PartialEq)]
pub struct EngineConfig {
    /// Sensors in each rig's part of the state (unless [`RigSettings::sensors`] says
    /// otherwise for a rig).
    pub sensors: Vec<String>,
    /// Eq. 6 clamp range of every rig's command, MPa (unless [`RigSettings::clamp_mpa`]
    /// says otherwise for a rig).
    pub clamp_mpa: [f64; 2],
    /// Ridge setting used by [`Engine::train`] unless overridden.
    pub lambda: Lambda,
    /// Settings per rig, in state order: empty (every rig takes the session's), or one
    /// entry per rig.
    pub per_rig: Vec<RigSettings>,
}

impl EngineConfig {
    /// The settings of a session whose rigs all take `sensors` and `clamp_mpa`.
    pub fn uniform(sensors: Vec<String>, clamp_mpa: [f64; 2], lambda: Lambda) -> Self {
        Self {
            sensors,
            clamp_mpa,
            lambda,
            per_rig: Vec::new(),
        }
    }

    /// The sensors of rig `k`'s part of the state.
    pub fn sensors_of(&self, k: usize) -> &[String] {
        self.per_rig
            .get(k)
            .and_then(|r| r.sensors.as_deref())
            .unwrap_or(&self.sensors)
    }

    /// The Eq. 6 clamp range of rig `k`'s command, MPa.
    pub fn clamp_of(&self, k: usize) -> [f64; 2] {
        self.per_rig.get(k).and_then(|r| r.clamp_mpa).unwrap_or(self.clamp_mpa)
    }
}

/// What one rig of a session does differently from the session's settings (`None`: the
/// session's). A multi-PAM arm's muscles, say, read different sensors or need different
/// pressure ranges.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct RigSettings {
    /// Sensors in this rig's part of the state.
    pub sensors: Option<Vec<String>>,
    /// Eq. 6 clamp range of this rig's command, MPa.
    pub clamp_mpa: Option<[f64; 2]>,
}

/// Refuses `phase` (a COLLECT) if its target differs from `current`, the target of the
/// `rows` collected so far, unless it starts a new training set.
pub fn check_target_mix(current: Option<TargetSpec>, rows: u64, phase: &PhaseSpec) -> Result<(), SessionError> {
    match current {
        Some(t) if rows > 0 && t != phase.target && !phase.new_training_set => Err(SessionError::Precondition(format!(
            "phase {}: it collects target {:?} but the training set holds {rows} rows of target {t:?}; training on both would fit them at once. Set new_training_set on this phase to start a new training set (the rows so far are dropped; a trained readout stays)",
            phase.label, phase.target
        ))),
        _ => Ok(()),
    }
}

/// One step as the session saw it.
#[derive(Debug, Clone, PartialEq)]
pub struct StepOutcome {
    /// Session step index n.
    pub n: u64,
    /// Index of the step in its phase.
    pub phase_step: u64,
    /// Whether the step ran closed loop.
    pub closed: bool,
    /// Command per rig, MPa.
    pub u_mpa: Vec<f64>,
    /// Outputs (empty without a readout).
    pub y_hat: Vec<f64>,
    /// Target per output, when the phase has one.
    pub target: Vec<f64>,
    /// Load per rig after the step's change, N.
    pub load_n: Vec<f64>,
    /// x_n.
    pub state: Vec<f64>,
    /// Raw samples per rig.
    pub samples: Vec<StepSamples>,
    /// Version of the readout after the step: 0 before any readout, then one more at every
    /// change (set, trained, or one online update).
    pub readout_version: u64,
    /// The online update made at the end of the step, if the phase learns online and this
    /// step updates (its weight change norm, a-priori error norm and the learner's count).
    pub online: Option<Update>,
}

/// What training measured.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct TrainReport {
    /// NMSE on the collected rows, per output.
    pub train_nmse: Vec<f64>,
    /// NMSE on the validation block at the chosen λ (validated λ only).
    pub validation_nmse: Option<f64>,
    /// λ used.
    pub lambda: f64,
    /// Rows trained on.
    pub rows: u64,
}

/// Largest state dimension D of a session (sensors × L × rigs): every collected row adds a
/// D × D Gram update and training solves D × D systems, so D bounds both the per-step and the
/// training cost (4096: 128 MB per Gram matrix; the paper's state has 20).
pub const MAX_STATE_DIM: usize = 4096;

/// A training of the readout taken out of the engine, to run where it may take long (off
/// the session's loop); [`Engine::finish_training`] installs its outcome.
#[derive(Debug, Clone)]
pub struct TrainingJob {
    data: RidgeData,
    all_rows: Gram,
    lambda: Lambda,
}

/// What a [`TrainingJob`] computed.
#[derive(Debug, Clone)]
pub struct TrainingOutcome {
    trained: Trained,
    train_nmse: Vec<f64>,
}

impl TrainingJob {
    /// Fits the readout (ridge, Eq. 5; λ by validation if asked). Checks `cancel` before
    /// the fit and before scoring it.
    pub fn run(mut self, cancel: &Cancel) -> Result<TrainingOutcome, SessionError> {
        let cancelled = || SessionError::Precondition("training was cancelled".into());
        if cancel.is_cancelled() {
            return Err(cancelled());
        }
        let trained = self.data.train(&self.lambda)?;
        if cancel.is_cancelled() {
            return Err(cancelled());
        }
        let train_nmse = self.all_rows.nmse(&trained.readout)?;
        Ok(TrainingOutcome { trained, train_nmse })
    }
}

/// The engine of one session.
#[derive(Debug, Clone)]
pub struct Engine {
    config: EngineConfig,
    muxes: Vec<Multiplexer>,
    /// Each rig's limits, and their intersection.
    each_limits: Vec<RigLimits>,
    limits: RigLimits,
    /// Each rig's Eq. 6 clamp range, MPa.
    clamps_mpa: Vec<[f64; 2]>,
    dim: usize,
    data: RidgeData,
    /// Gram of every collected row, for the training NMSE.
    all_rows: Gram,
    readout: Option<Readout>,
    last_y_hat: Option<Vec<f64>>,
    last_u_mpa: Vec<f64>,
    loads_n: Vec<f64>,
    state: Vec<f64>,
    n: u64,
    /// Open/closed override of the running phase (set by a mode switch).
    mode_override: Option<bool>,
    /// Per rig: the load schedule override set between phases or during one, and the step
    /// it starts.
    load_override: Vec<Option<(LoadSchedule, u64)>>,
    /// The target of the rows collected so far (None: none collected).
    training_target: Option<TargetSpec>,
    /// M, sensor channels of each rig's samples (for sensor targets of online phases).
    sensor_counts: Vec<usize>,
    /// The running phase's online learning setting.
    online: Option<OnlineSpec>,
    /// The learner of the last online phase (kept for a phase that resumes it).
    learner: Option<OnlineLearner>,
    /// Changes of the readout so far (see [`StepOutcome::readout_version`]).
    readout_version: u64,
    /// Running mean and sum of squared deviations (Welford) of every state so far: the
    /// standard units of online learning. They change no output.
    state_mean: Vec<f64>,
    state_m2: Vec<f64>,
}

impl Engine {
    /// An engine over rigs described by `rigs` (state order), with `config`.
    pub fn new(rigs: &[RigInfo], config: EngineConfig) -> Result<Self, SessionError> {
        if rigs.is_empty() {
            return Err(SessionError::Invalid("a session needs at least one rig".into()));
        }
        let k = rigs.len();
        if !config.per_rig.is_empty() && config.per_rig.len() != k {
            return Err(SessionError::Invalid(format!(
                "give per-rig settings for none of the rigs or for each of the {k}, got {}",
                config.per_rig.len()
            )));
        }
        let each_limits = RigLimits::each(rigs);
        let mut clamps_mpa = Vec::with_capacity(k);
        for (r, (info, limits)) in rigs.iter().zip(&each_limits).enumerate() {
            let [lo, hi] = config.clamp_of(r);
            if !(lo.is_finite() && hi.is_finite() && lo < hi) {
                return Err(SessionError::Invalid(format!(
                    "rig {}: clamp range must be finite with min < max, got [{lo}, {hi}]",
                    info.id
                )));
            }
            let [p_lo, p_hi] = limits.pressure_mpa;
            if lo < p_lo || hi > p_hi {
                return Err(SessionError::Invalid(format!(
                    "rig {}: clamp range [{lo}, {hi}] MPa goes beyond the rig's pressure limits [{p_lo}, {p_hi}] MPa; keep it within them",
                    info.id
                )));
            }
            clamps_mpa.push([lo, hi]);
        }
        let muxes = rigs
            .iter()
            .enumerate()
            .map(|(r, info)| {
                let names: Vec<&str> = config.sensors_of(r).iter().map(String::as_str).collect();
                Multiplexer::new(info, &names)
            })
            .collect::<Result<Vec<_>, _>>()?;
        let dim = muxes.iter().map(Multiplexer::dim).sum();
        if dim > MAX_STATE_DIM {
            return Err(SessionError::Invalid(format!(
                "the state would have {dim} variables (sensors x L x rigs), more than the {MAX_STATE_DIM} allowed; use fewer sensors or rigs"
            )));
        }
        Ok(Self {
            muxes,
            limits: RigLimits::meet(&each_limits),
            each_limits,
            last_u_mpa: clamps_mpa.iter().map(|c| c[0]).collect(),
            clamps_mpa,
            dim,
            data: RidgeData::new(dim, k),
            all_rows: Gram::new(dim, k),
            readout: None,
            last_y_hat: None,
            loads_n: vec![f64::NAN; k],
            state: vec![0.0; dim],
            n: 0,
            mode_override: None,
            load_override: vec![None; k],
            training_target: None,
            sensor_counts: rigs.iter().map(|r| r.sensors.len()).collect(),
            online: None,
            learner: None,
            readout_version: 0,
            state_mean: vec![0.0; dim],
            state_m2: vec![0.0; dim],
            config,
        })
    }

    /// State dimension D.
    pub fn dim(&self) -> usize {
        self.dim
    }

    /// Outputs K (= rigs).
    pub fn outputs(&self) -> usize {
        self.muxes.len()
    }

    /// Steps taken.
    pub fn steps(&self) -> u64 {
        self.n
    }

    /// Rows collected.
    pub fn collected(&self) -> u64 {
        self.data.count()
    }

    /// The readout, if trained or set.
    pub fn readout(&self) -> Option<&Readout> {
        self.readout.as_ref()
    }

    /// The configuration.
    pub fn config(&self) -> &EngineConfig {
        &self.config
    }

    /// Load limits common to every rig, N.
    pub fn load_limits_n(&self) -> [f64; 2] {
        self.limits.load_n
    }

    /// Each rig's limits, in state order.
    pub fn rig_limits(&self) -> &[RigLimits] {
        &self.each_limits
    }

    /// Sets the readout; its shape must match the state and the rigs.
    pub fn set_readout(&mut self, readout: Readout) -> Result<(), SessionError> {
        if readout.dim != self.dim || readout.outputs != self.outputs() {
            return Err(SessionError::Invalid(format!(
                "the readout is {} outputs x {} weights but the session needs {} x {}",
                readout.outputs,
                readout.dim,
                self.outputs(),
                self.dim
            )));
        }
        self.last_y_hat = (self.n > 0).then(|| readout.predict_all(&self.state));
        self.readout = Some(readout);
        self.readout_version += 1;
        Ok(())
    }

    /// Version of the readout: 0 before any, then one more at every change (set, trained,
    /// or an online update). With [`Engine::steps`] it names a snapshot of the weights.
    pub fn readout_version(&self) -> u64 {
        self.readout_version
    }

    /// The running phase's online learning setting, if it learns online.
    pub fn online(&self) -> Option<&OnlineSpec> {
        self.online.as_ref()
    }

    /// The learner of the running or last online phase (its P and update count).
    pub fn online_learner(&self) -> Option<&OnlineLearner> {
        self.learner.as_ref()
    }

    /// Multiply-adds per step that `spec` costs on this session's state (D) and outputs (K):
    /// see [`OnlineSpec::multiply_adds_per_step`].
    pub fn online_multiply_adds_per_step(&self, spec: &OnlineSpec) -> f64 {
        spec.multiply_adds_per_step(self.dim, self.outputs())
    }

    /// Switches open/closed from the next step until the running phase ends.
    pub fn set_mode(&mut self, closed: bool) -> Result<u64, SessionError> {
        if closed && self.last_y_hat.is_none() {
            return Err(SessionError::Precondition(
                "closed loop needs a trained readout and at least one step with it; train first".into(),
            ));
        }
        self.mode_override = Some(closed);
        Ok(self.n)
    }

    /// Sets a load schedule of every rig from the next step; it replaces the running
    /// phase's schedules and holds until a phase with its own schedule starts.
    pub fn set_load(&mut self, schedule: LoadSchedule) -> Result<u64, SessionError> {
        self.set_loads(&vec![Some(schedule); self.outputs()])
    }

    /// Sets the load schedule of rig `k` (state order) alone from the next step, as
    /// [`Engine::set_load`] does for every rig; the other rigs keep theirs.
    pub fn set_rig_load(&mut self, k: usize, schedule: LoadSchedule) -> Result<u64, SessionError> {
        let mut loads = vec![None; self.outputs()];
        let slot = loads.get_mut(k).ok_or_else(|| {
            SessionError::Invalid(format!("rig {k} is not in the session of {} rigs", self.outputs()))
        })?;
        *slot = Some(schedule);
        self.set_loads(&loads)
    }

    /// Sets load schedules per rig (one entry per rig, state order; `None`: that rig keeps
    /// its load) from the next step, all at the same step. Nothing changes if one is
    /// refused.
    pub fn set_loads(&mut self, loads: &[Option<LoadSchedule>]) -> Result<u64, SessionError> {
        if loads.len() != self.outputs() {
            return Err(SessionError::Invalid(format!(
                "give one load entry per rig ({}), got {}",
                self.outputs(),
                loads.len()
            )));
        }
        for (k, (s, limits)) in loads.iter().zip(&self.each_limits).enumerate() {
            if let Some(s) = s {
                s.check(limits.load_n)
                    .map_err(|e| SessionError::Invalid(format!("rig {k}: {e}")))?;
            }
        }
        for (slot, s) in self.load_override.iter_mut().zip(loads) {
            if let Some(s) = s {
                *slot = Some((*s, self.n));
            }
        }
        Ok(self.n)
    }

    /// Call when a new phase starts: clears the mode override, and a phase with its own
    /// load schedule replaces a load override. A phase with [`PhaseSpec::online`] learns
    /// online (see [`Engine::begin_phase_online`]).
    pub fn begin_phase(&mut self, phase: &PhaseSpec) -> Result<(), SessionError> {
        self.begin_phase_online(phase, phase.online.as_ref())
    }

    /// [`Engine::begin_phase`] with the online setting given apart from the phase (it
    /// replaces [`PhaseSpec::online`]): with `online`, the readout is updated by its learner
    /// at the end of the phase's updating steps (an OPEN phase without a readout starts from
    /// zero weights). Nothing changes if it is refused.
    pub fn begin_phase_online(&mut self, phase: &PhaseSpec, online: Option<&OnlineSpec>) -> Result<(), SessionError> {
        phase.check(&self.each_limits)?;
        if phase.kind == PhaseKind::Closed && self.last_y_hat.is_none() {
            return Err(SessionError::Precondition(format!(
                "phase {}: closed loop needs a trained readout and at least one step with it; collect, train and run an open or collect step first",
                phase.label
            )));
        }
        if let Some(spec) = online {
            self.check_online(phase, spec)?;
        }
        if phase.kind == PhaseKind::Collect {
            self.check_training_target(phase)?;
            if phase.new_training_set {
                self.data = RidgeData::new(self.dim, self.outputs());
                self.all_rows = Gram::new(self.dim, self.outputs());
            }
            self.training_target = Some(phase.target);
        }
        self.online = None;
        if let Some(spec) = online {
            let resumed = self.learner.take().filter(|_| spec.resume);
            let learner = match resumed {
                Some(l) => l,
                None if spec.standardise => {
                    let (centre, scale) = self.state_units();
                    OnlineLearner::new(spec.learner, self.dim, self.outputs())?.standardised(&centre, &scale)?
                }
                None => OnlineLearner::new(spec.learner, self.dim, self.outputs())?,
            };
            self.learner = Some(learner);
            if self.readout.is_none() {
                let k = self.outputs();
                self.set_readout(Readout::from_weights(self.dim, vec![0.0; self.dim * k], vec![0.0; k])?)?;
            }
            self.online = Some(spec.clone());
        }
        self.mode_override = None;
        for (k, slot) in self.load_override.iter_mut().enumerate() {
            if phase.sets_load_of(k) {
                *slot = None;
            }
        }
        Ok(())
    }

    /// Mean and standard deviation (population) of every state so far, per state value; a
    /// constant value gets scale 1 (as the ridge fit keeps it unscaled).
    pub fn state_units(&self) -> (Vec<f64>, Vec<f64>) {
        let n = self.n.max(1) as f64;
        let scale = self
            .state_mean
            .iter()
            .zip(&self.state_m2)
            .map(|(m, m2)| {
                let sd = (m2 / n).max(0.0).sqrt();
                if sd > 1e-12 * (1.0 + m.abs()) {
                    sd
                } else {
                    1.0
                }
            })
            .collect();
        (self.state_mean.clone(), scale)
    }

    /// Checks `spec` for `phase` on this session: its settings ([`OnlineSpec::check`]), a
    /// sensor target within every rig's samples, and a learner to resume if it resumes.
    pub fn check_online(&self, phase: &PhaseSpec, spec: &OnlineSpec) -> Result<(), SessionError> {
        let label = &phase.label;
        spec.check(phase)
            .map_err(|e| SessionError::Invalid(format!("phase {label}: {e}")))?;
        if let TargetSpec::Sensor { column, subsample } = phase.target {
            for (r, (mux, &m)) in self.muxes.iter().zip(&self.sensor_counts).enumerate() {
                if column >= m || subsample >= mux.subsamples {
                    return Err(SessionError::Invalid(format!(
                        "phase {label}: online learning: target sensor column {column} at sub-sample {subsample} is outside rig {r}'s {m} sensors x {} sub-samples",
                        mux.subsamples
                    )));
                }
            }
        }
        if spec.standardise && !spec.resume && self.n < 2 {
            return Err(SessionError::Invalid(format!(
                "phase {label}: online learning: standardise = true takes the standard units from the states before the phase, and there were {}; run a washout first or set standardise = false",
                self.n
            )));
        }
        if spec.resume {
            let same = |a: &Learner, b: &Learner| match (a, b) {
                (Learner::Lms(p), Learner::Lms(q)) => p == q,
                _ => a.rls().is_some() && a.rls() == b.rls(),
            };
            match &self.learner {
                Some(l) if same(l.learner(), &spec.learner) && l.standardisation().is_some() == spec.standardise => {}
                Some(l) => {
                    return Err(SessionError::Invalid(format!(
                        "phase {label}: online learning: resume asks for the previous learner, but it was {:?} and this phase asks for {:?}; give the same settings or resume = false",
                        l.learner(),
                        spec.learner
                    )))
                }
                None => {
                    return Err(SessionError::Invalid(format!(
                        "phase {label}: online learning: resume = true but no earlier phase learned online; set resume = false"
                    )))
                }
            }
        }
        Ok(())
    }

    /// The target of the rows collected so far (None before the first COLLECT step).
    pub fn training_target(&self) -> Option<TargetSpec> {
        self.training_target.filter(|_| self.data.count() > 0)
    }

    /// Refuses a COLLECT phase whose target differs from the rows collected so far, unless
    /// it starts a new training set: mixed rows would fit both targets at once.
    pub fn check_training_target(&self, phase: &PhaseSpec) -> Result<(), SessionError> {
        check_target_mix(self.training_target(), self.data.count(), phase)
    }

    /// Trains the readout on everything collected (with `lambda`, or the session's).
    pub fn train(&mut self, lambda: Option<&Lambda>) -> Result<TrainReport, SessionError> {
        let outcome = self.training(lambda).run(&Cancel::never())?;
        self.finish_training(outcome)
    }

    /// The training of [`Engine::train`] as a job to run elsewhere (it copies the
    /// collected data: D² values per Gram matrix).
    pub fn training(&self, lambda: Option<&Lambda>) -> TrainingJob {
        TrainingJob {
            data: self.data.clone(),
            all_rows: self.all_rows.clone(),
            lambda: lambda.unwrap_or(&self.config.lambda).clone(),
        }
    }

    /// Installs the readout a [`TrainingJob`] fitted; returns what training measured.
    pub fn finish_training(&mut self, outcome: TrainingOutcome) -> Result<TrainReport, SessionError> {
        let TrainingOutcome { trained, train_nmse } = outcome;
        let report = TrainReport {
            train_nmse,
            validation_nmse: trained.validation_nmse,
            lambda: trained.readout.lambda,
            rows: trained.readout.n_train,
        };
        self.set_readout(trained.readout)?;
        Ok(report)
    }

    /// Runs step `i` of `phase` on `rigs` (in state order). Call [`Engine::begin_phase`]
    /// before the first step of each phase.
    pub fn step(&mut self, rigs: &mut [&mut dyn Rig], phase: &PhaseSpec, i: u64) -> Result<StepOutcome, SessionError> {
        let k = self.outputs();
        if rigs.len() != k {
            return Err(SessionError::Invalid(format!(
                "the session has {k} rigs, {} given",
                rigs.len()
            )));
        }
        let closed = self.mode_override.unwrap_or(phase.kind == PhaseKind::Closed);
        // Commands u_n.
        let mut u = Vec::with_capacity(k);
        for r in 0..k {
            let cmd = if closed {
                let y = self.last_y_hat.as_ref().ok_or_else(|| {
                    SessionError::Precondition("closed loop needs a trained readout and one step with it".into())
                })?;
                clamp_command(y[r], self.clamps_mpa[r], self.last_u_mpa[r])
            } else {
                // A closed phase switched open without a signal holds the last command.
                phase.input(r, i).unwrap_or(self.last_u_mpa[r])
            };
            u.push(cmd);
        }
        // Hand every rig its command before waiting for any samples: rigs on one clock (the
        // muscles of an arm) integrate the step once all their commands are in, and rigs over
        // a network step in parallel. Then build the state.
        let mut started = Vec::with_capacity(k);
        for (r, rig) in rigs.iter_mut().enumerate() {
            // Load change of this step, per rig.
            let load_n = match &self.load_override[r] {
                Some((s, from)) => s.change_at(self.n - from),
                None => phase.load_for(r).and_then(|s| s.change_at(i)),
            };
            started.push(rig.begin_step(&StepCommand {
                pressure_mpa: u[r],
                load_n,
            })?);
        }
        let mut samples = Vec::with_capacity(k);
        for (r, (rig, start)) in rigs.iter_mut().zip(started).enumerate() {
            let s = match start {
                StepStart::Done(s) => s,
                StepStart::Pending => rig.finish_step()?,
            };
            self.loads_n[r] = s.load_n;
            samples.push(s);
        }
        let mut offset = 0;
        for (mux, s) in self.muxes.iter().zip(&samples) {
            mux.check(s)?;
            mux.fill(s, &mut self.state[offset..offset + mux.dim()]);
            offset += mux.dim();
        }
        // Welford's update of the state statistics (count n + 1).
        let count = (self.n + 1) as f64;
        for ((m, m2), x) in self.state_mean.iter_mut().zip(&mut self.state_m2).zip(&self.state) {
            let delta = x - *m;
            *m += delta / count;
            *m2 += delta * (x - *m);
        }
        let y_hat = self.readout.as_ref().map(|r| r.predict_all(&self.state));
        // Targets.
        let target: Vec<f64> = match (phase.kind, phase.target) {
            (PhaseKind::Collect, TargetSpec::Sensor { column, subsample }) => {
                samples.iter().map(|s| s.get(subsample, column)).collect()
            }
            (PhaseKind::Collect | PhaseKind::Open | PhaseKind::Closed, TargetSpec::NextInput) => {
                (0..k).filter_map(|r| phase.input(r, i + 1)).collect()
            }
            // Only an online phase has a use for a sensor target outside COLLECT.
            (PhaseKind::Open | PhaseKind::Closed, TargetSpec::Sensor { column, subsample })
                if self.online.is_some() =>
            {
                samples
                    .iter()
                    .filter_map(|s| s.values.get(subsample * s.sensors + column).copied())
                    .collect()
            }
            _ => Vec::new(),
        };
        if phase.kind == PhaseKind::Collect {
            if target.len() != k {
                return Err(SessionError::Invalid(format!(
                    "phase {}: no target for step {i}",
                    phase.label
                )));
            }
            self.data
                .push_split(i as usize, phase.steps as usize, &self.state, &target);
            self.all_rows.push(&self.state, &target);
        }
        for ((last, &cmd), &clamp) in self.last_u_mpa.iter_mut().zip(&u).zip(&self.clamps_mpa) {
            *last = clamp_command(cmd, clamp, clamp[0]);
        }
        self.last_y_hat = y_hat.clone();
        // Online learning at the step boundary, after the output (and in closed loop after
        // the next command was taken from it): ŷ_n used the weights before this update.
        let updates = self.online.as_ref().is_some_and(|spec| spec.updates_at(i, phase.steps));
        let online = updates.then(|| self.update_online(phase, i, &target));
        let online = match online.transpose() {
            Ok(u) => u,
            Err(e) => {
                // The step ran: count it, stop learning for the rest of the phase.
                self.n += 1;
                self.online = None;
                return Err(e);
            }
        };
        let outcome = StepOutcome {
            n: self.n,
            phase_step: i,
            closed,
            u_mpa: u,
            y_hat: y_hat.unwrap_or_default(),
            target,
            load_n: self.loads_n.clone(),
            state: self.state.clone(),
            samples,
            readout_version: self.readout_version,
            online,
        };
        self.n += 1;
        Ok(outcome)
    }

    /// One online update of the readout with the current state and `target`.
    fn update_online(&mut self, phase: &PhaseSpec, i: u64, target: &[f64]) -> Result<Update, SessionError> {
        let k = self.outputs();
        if target.len() != k {
            return Err(SessionError::Invalid(format!(
                "phase {}: online learning has no target for step {i} ({} of {k} values)",
                phase.label,
                target.len()
            )));
        }
        let (Some(readout), Some(learner)) = (self.readout.as_mut(), self.learner.as_mut()) else {
            return Err(SessionError::Precondition(format!(
                "phase {}: online learning needs a readout and a learner; begin the phase with begin_phase_online",
                phase.label
            )));
        };
        let update = learner.update(readout, &self.state, target).map_err(|e| {
            let e = SessionError::from(e);
            match e {
                SessionError::Precondition(m) => {
                    SessionError::Precondition(format!("phase {}, step {i}: {m}", phase.label))
                }
                SessionError::Invalid(m) => SessionError::Invalid(format!("phase {}, step {i}: {m}", phase.label)),
                other => other,
            }
        })?;
        self.readout_version += 1;
        Ok(update)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::pam::PamTwin;
    use crate::reservoir::metrics::nmse;
    use crate::reservoir::online::{Intercept, LmsParams, RlsParams};
    use crate::reservoir::Signal;

    const ALL_SENSORS: [&str; 4] = ["pressure", "length", "load", "resistance"];

    fn config() -> EngineConfig {
        EngineConfig {
            sensors: ALL_SENSORS.iter().map(|s| s.to_string()).collect(),
            clamp_mpa: [0.0, 0.5],
            lambda: Lambda::Fixed(1e-4),
            per_rig: Vec::new(),
        }
    }

    #[test]
    fn two_rigs_train_one_readout_and_drive_both() {
        let mut a = PamTwin::with_defaults(1);
        let mut b = PamTwin::with_defaults(2);
        let mut e = Engine::new(&[a.info().clone(), b.info().clone()], config()).unwrap();
        assert_eq!((e.dim(), e.outputs()), (40, 2));
        let s1 = Signal::paper_sine().generate(1200, 0.1, 0).unwrap().pressure_mpa;
        let s2 = Signal::Sine {
            amplitude_mpa: 0.2,
            offset_mpa: 0.3,
            period_s: 2.4,
        }
        .generate(1200, 0.1, 0)
        .unwrap()
        .pressure_mpa;
        let collect = PhaseSpec {
            signals: vec![s1, s2],
            ..PhaseSpec::new(PhaseKind::Collect, 1000, "c")
        };
        e.begin_phase(&collect).unwrap();
        for i in 0..collect.steps {
            e.step(&mut [&mut a, &mut b], &collect, i).unwrap();
        }
        let report = e.train(None).unwrap();
        assert_eq!(report.train_nmse.len(), 2);
        assert!(report.train_nmse.iter().all(|v| *v < 0.05), "{report:?}");
        let close = PhaseSpec::new(PhaseKind::Closed, 200, "z");
        e.begin_phase(&close).unwrap();
        let mut us = Vec::new();
        for i in 0..close.steps {
            let o = e.step(&mut [&mut a, &mut b], &close, i).unwrap();
            assert_eq!(o.u_mpa.len(), 2);
            us.push(o.u_mpa);
        }
        // Both muscles oscillate, at different periods.
        let swing = |k: usize| {
            us.iter().map(|u| u[k]).fold(f64::NEG_INFINITY, f64::max)
                - us.iter().map(|u| u[k]).fold(f64::INFINITY, f64::min)
        };
        assert!(swing(0) > 0.2 && swing(1) > 0.2, "{} {}", swing(0), swing(1));
    }

    #[test]
    fn mode_and_load_switch_at_the_next_step() {
        let mut twin = PamTwin::with_defaults(1);
        let mut e = Engine::new(&[twin.info().clone()], config()).unwrap();
        let s = Signal::paper_sine().generate(2000, 0.1, 0).unwrap().pressure_mpa;
        let collect = PhaseSpec::new(PhaseKind::Collect, 800, "c").with_signal(s.clone(), 0);
        assert!(e.set_mode(true).is_err());
        e.begin_phase(&collect).unwrap();
        for i in 0..collect.steps {
            e.step(&mut [&mut twin], &collect, i).unwrap();
        }
        e.train(None).unwrap();
        let open = PhaseSpec::new(PhaseKind::Open, 100, "o").with_signal(s, 800);
        e.begin_phase(&open).unwrap();
        for i in 0..10 {
            assert!(!e.step(&mut [&mut twin], &open, i).unwrap().closed);
        }
        e.set_mode(true).unwrap();
        e.set_load(LoadSchedule::constant(150.0)).unwrap();
        let o = e.step(&mut [&mut twin], &open, 10).unwrap();
        assert!(o.closed);
        assert_eq!(o.load_n, vec![150.0]);
        e.set_mode(false).unwrap();
        assert!(!e.step(&mut [&mut twin], &open, 11).unwrap().closed);
        assert!(e.set_load(LoadSchedule::constant(1e9)).is_err());
    }

    #[test]
    fn loads_clamps_and_sensors_are_per_rig() {
        let mut a = PamTwin::with_defaults(1);
        let mut b = PamTwin::with_defaults(2);
        let per_rig = vec![
            RigSettings::default(),
            RigSettings {
                sensors: Some(vec!["length".into()]),
                clamp_mpa: Some([0.1, 0.3]),
            },
        ];
        let mut e = Engine::new(
            &[a.info().clone(), b.info().clone()],
            EngineConfig { per_rig, ..config() },
        )
        .unwrap();
        // Rig 0: 4 sensors x L = 5; rig 1: 1 sensor x 5.
        assert_eq!(e.dim(), 25);
        assert_eq!(e.config().sensors_of(1), ["length".to_string()]);
        assert_eq!(e.config().clamp_of(0), [0.0, 0.5]);
        let s = Signal::paper_sine().generate(3000, 0.1, 0).unwrap().pressure_mpa;
        // The phase holds rig 0 at 100 N and ramps rig 1 100 -> 140 N.
        let ramp = LoadSchedule {
            start_n: 100.0,
            stop_n: 140.0,
            step_n: 20.0,
            every_steps: 100,
        };
        let collect = PhaseSpec::new(PhaseKind::Collect, 600, "c")
            .with_signal(s.clone(), 0)
            .with_load(LoadSchedule::constant(100.0))
            .with_rig_load(2, 1, ramp);
        e.begin_phase(&collect).unwrap();
        for i in 0..collect.steps {
            let o = e.step(&mut [&mut a, &mut b], &collect, i).unwrap();
            let want_1 = [100.0, 120.0, 140.0][(i / 100).min(2) as usize];
            assert_eq!(o.load_n, vec![100.0, want_1], "step {i}");
        }
        e.train(None).unwrap();
        // One rig's override leaves the other's schedule alone; a bad one changes nothing.
        let open = PhaseSpec::new(PhaseKind::Open, 200, "o")
            .with_signal(s, 600)
            .with_load(LoadSchedule::constant(110.0));
        e.begin_phase(&open).unwrap();
        e.step(&mut [&mut a, &mut b], &open, 0).unwrap();
        e.set_rig_load(1, LoadSchedule::constant(90.0)).unwrap();
        assert_eq!(
            e.step(&mut [&mut a, &mut b], &open, 1).unwrap().load_n,
            vec![110.0, 90.0]
        );
        let refused = e.set_loads(&[Some(LoadSchedule::constant(50.0)), Some(LoadSchedule::constant(1e9))]);
        assert!(refused.unwrap_err().to_string().contains("rig 1"));
        assert!(e.set_rig_load(2, LoadSchedule::constant(50.0)).is_err());
        assert_eq!(
            e.step(&mut [&mut a, &mut b], &open, 2).unwrap().load_n,
            vec![110.0, 90.0]
        );
        // Closed loop: each rig's command within its own clamp range.
        e.set_mode(true).unwrap();
        for i in 3..200 {
            let o = e.step(&mut [&mut a, &mut b], &open, i).unwrap();
            assert!(
                (0.0..=0.5).contains(&o.u_mpa[0]) && (0.1..=0.3).contains(&o.u_mpa[1]),
                "{:?}",
                o.u_mpa
            );
        }
    }

    #[test]
    fn per_rig_settings_are_checked() {
        let a = PamTwin::with_defaults(1);
        let info = a.info().clone();
        let bad = |per_rig: Vec<RigSettings>| {
            Engine::new(&[info.clone(), info.clone()], EngineConfig { per_rig, ..config() })
                .unwrap_err()
                .to_string()
        };
        assert!(bad(vec![RigSettings::default()]).contains("each of the 2"));
        let wide = RigSettings {
            clamp_mpa: Some([0.0, 5.0]),
            ..RigSettings::default()
        };
        assert!(bad(vec![RigSettings::default(), wide]).contains("pressure limits"));
        let unknown = RigSettings {
            sensors: Some(vec!["torque".into()]),
            ..RigSettings::default()
        };
        assert!(bad(vec![unknown, RigSettings::default()]).contains("torque"));
        let phase = PhaseSpec::new(PhaseKind::Closed, 5, "z").with_rig_load(3, 0, LoadSchedule::constant(100.0));
        let mut e = Engine::new(&[info.clone(), info], config()).unwrap();
        assert!(e
            .begin_phase(&phase)
            .unwrap_err()
            .to_string()
            .contains("one entry per rig"));
    }

    #[test]
    fn a_collect_with_another_target_is_refused_unless_it_starts_a_new_training_set() {
        // Regression: a second COLLECT with a sensor target after a next-input COLLECT mixed
        // the rows, and training fitted both targets at once (NMSE 0.995) without a word.
        let mut twin = PamTwin::with_defaults(1);
        let mut e = Engine::new(&[twin.info().clone()], config()).unwrap();
        let s = Signal::paper_sine().generate(400, 0.1, 0).unwrap().pressure_mpa;
        let first = PhaseSpec::new(PhaseKind::Collect, 100, "c1").with_signal(s.clone(), 0);
        e.begin_phase(&first).unwrap();
        for i in 0..first.steps {
            e.step(&mut [&mut twin], &first, i).unwrap();
        }
        let sensor = TargetSpec::Sensor {
            column: 1,
            subsample: 0,
        };
        let other = PhaseSpec::new(PhaseKind::Collect, 100, "c2")
            .with_signal(s.clone(), 100)
            .with_target(sensor);
        let err = e.begin_phase(&other).unwrap_err().to_string();
        assert!(err.contains("new_training_set") && err.contains("100 rows"), "{err}");
        // The same target again adds to the set.
        let same = PhaseSpec::new(PhaseKind::Collect, 50, "c3").with_signal(s.clone(), 100);
        e.begin_phase(&same).unwrap();
        for i in 0..same.steps {
            e.step(&mut [&mut twin], &same, i).unwrap();
        }
        assert_eq!(e.collected(), 150);
        // Explicitly a new set: the old rows are dropped.
        let fresh = other.with_new_training_set();
        e.begin_phase(&fresh).unwrap();
        assert_eq!(e.collected(), 0);
        for i in 0..fresh.steps {
            e.step(&mut [&mut twin], &fresh, i).unwrap();
        }
        assert_eq!(e.training_target(), Some(sensor));
        e.train(None).unwrap();
    }

    fn rls(forgetting_factor: f64, alpha: f64) -> RlsParams {
        RlsParams {
            forgetting_factor,
            alpha,
            intercept: Intercept::Joint,
        }
    }

    /// Washout and a teacher-forced OPEN phase that learns by RLS from no readout at all.
    fn learn_open(twin: &mut PamTwin, e: &mut Engine, s: &[f64], steps: u64) -> Vec<StepOutcome> {
        let wash = PhaseSpec::new(PhaseKind::Washout, 100, "w").with_signal(s.to_vec(), 0);
        e.begin_phase(&wash).unwrap();
        for i in 0..wash.steps {
            e.step(&mut [&mut *twin], &wash, i).unwrap();
        }
        let open = PhaseSpec::new(PhaseKind::Open, steps, "rls").with_signal(s.to_vec(), 100);
        let spec = OnlineSpec::new(Learner::Rls(rls(1.0, 1e-2)));
        e.begin_phase_online(&open, Some(&spec)).unwrap();
        (0..open.steps)
            .map(|i| e.step(&mut [&mut *twin], &open, i).unwrap())
            .collect()
    }

    #[test]
    fn rls_in_an_open_phase_learns_the_teacher_forced_readout_and_versions_it() {
        let mut twin = PamTwin::with_defaults(3);
        let mut e = Engine::new(&[twin.info().clone()], config()).unwrap();
        let s = Signal::paper_sine().generate(3000, 0.1, 0).unwrap().pressure_mpa;
        assert_eq!(e.readout_version(), 0);
        let outs = learn_open(&mut twin, &mut e, &s, 1000);
        // The zero readout set at the phase's start is version 1, then one per update.
        for (i, o) in outs.iter().enumerate() {
            let u = o.online.expect("every step updates");
            assert_eq!(u.updates, i as u64 + 1);
            assert_eq!(o.readout_version, i as u64 + 2);
            assert!(u.weight_change_norm.is_finite() && u.prior_error_norm.is_finite());
            assert_eq!(o.target.len(), 1);
        }
        assert_eq!(e.online_learner().unwrap().updates(), 1000);
        assert_eq!(e.readout().unwrap().n_train, 1000);
        // The weights settle: the late changes are small against the early ones.
        let change = |r: std::ops::Range<usize>| {
            outs[r]
                .iter()
                .map(|o| o.online.unwrap().weight_change_norm)
                .sum::<f64>()
        };
        assert!(
            change(900..1000) < 0.05 * change(0..100),
            "{} {}",
            change(0..100),
            change(900..1000)
        );
        // The learned readout predicts the next input on fresh steps, without learning.
        let test = PhaseSpec::new(PhaseKind::Open, 300, "test").with_signal(s.clone(), 1100);
        e.begin_phase(&test).unwrap();
        assert!(e.online().is_none());
        let (mut y, mut t) = (Vec::new(), Vec::new());
        for i in 0..test.steps {
            let o = e.step(&mut [&mut twin], &test, i).unwrap();
            assert!(o.online.is_none());
            assert_eq!(o.readout_version, 1001);
            y.push(o.y_hat[0]);
            t.push(o.target[0]);
        }
        let err = nmse(&y, &t);
        assert!(err < 0.05, "NMSE of the RLS readout {err}");
    }

    #[test]
    fn updates_follow_every_k_and_the_window() {
        let mut twin = PamTwin::with_defaults(4);
        let mut e = Engine::new(&[twin.info().clone()], config()).unwrap();
        let s = Signal::paper_sine().generate(200, 0.1, 0).unwrap().pressure_mpa;
        let open = PhaseSpec::new(PhaseKind::Open, 40, "o").with_signal(s, 0);
        let spec = OnlineSpec::new(Learner::Lms(LmsParams::default()))
            .every(3)
            .window(5, Some(20))
            .raw_units();
        assert_eq!(spec.updates_in(40), 5);
        e.begin_phase_online(&open, Some(&spec)).unwrap();
        let mut updated = Vec::new();
        for i in 0..open.steps {
            if e.step(&mut [&mut twin], &open, i).unwrap().online.is_some() {
                updated.push(i);
            }
        }
        assert_eq!(updated, vec![5, 8, 11, 14, 17]);
        assert_eq!(e.online_learner().unwrap().updates(), 5);
        assert_eq!(e.readout_version(), 6);
    }

    #[test]
    fn bad_online_settings_are_refused_naming_the_field_and_change_nothing() {
        let mut twin = PamTwin::with_defaults(5);
        let mut e = Engine::new(&[twin.info().clone()], config()).unwrap();
        let s = Signal::paper_sine().generate(300, 0.1, 0).unwrap().pressure_mpa;
        let open = PhaseSpec::new(PhaseKind::Open, 100, "o").with_signal(s.clone(), 0);
        let refused = |e: &mut Engine, phase: &PhaseSpec, spec: OnlineSpec| {
            let msg = e.begin_phase_online(phase, Some(&spec)).unwrap_err().to_string();
            assert!(
                e.online().is_none() && e.readout().is_none() && e.readout_version() == 0,
                "{msg}"
            );
            msg
        };
        let r = |l, a| Learner::Rls(rls(l, a));
        assert!(refused(&mut e, &open, OnlineSpec::new(r(1.5, 1.0))).contains("forgetting_factor = 1.5"));
        assert!(refused(&mut e, &open, OnlineSpec::new(r(1.0, 0.0))).contains("alpha = 0"));
        let lms = Learner::Lms(LmsParams {
            learning_rate: -1.0,
            ..LmsParams::default()
        });
        assert!(refused(&mut e, &open, OnlineSpec::new(lms)).contains("learning_rate"));
        assert!(refused(&mut e, &open, OnlineSpec::new(r(1.0, 1.0)).every(0)).contains("every_steps"));
        assert!(refused(&mut e, &open, OnlineSpec::new(r(1.0, 1.0)).window(50, Some(50))).contains("start_step"));
        assert!(refused(&mut e, &open, OnlineSpec::new(r(1.0, 1.0)).window(0, Some(101))).contains("stop_step"));
        assert!(refused(&mut e, &open, OnlineSpec::new(Learner::Force(rls(1.0, 1.0)))).contains("learner = force"));
        assert!(refused(&mut e, &open, OnlineSpec::new(r(1.0, 1.0)).resumed()).contains("resume"));
        // The next-input target needs the signal one step past the last update.
        let exact = PhaseSpec::new(PhaseKind::Open, 300, "o").with_signal(s.clone(), 0);
        assert!(refused(&mut e, &exact, OnlineSpec::new(r(1.0, 1.0))).contains("target = next_input"));
        // Standard units need states to take them from; centring needs a joint intercept.
        assert!(refused(&mut e, &open, OnlineSpec::new(r(1.0, 1.0))).contains("standardise"));
        let rpy = Learner::Rls(RlsParams::reservoirpy(1e-6, 1.0, true));
        assert!(refused(&mut e, &open, OnlineSpec::new(rpy)).contains("standardise = true"));
        assert!(e
            .begin_phase_online(
                &exact,
                Some(&OnlineSpec::new(r(1.0, 1.0)).window(0, Some(299)).raw_units())
            )
            .is_ok());
        let sensor = open.clone().with_target(TargetSpec::Sensor {
            column: 9,
            subsample: 0,
        });
        let mut e = Engine::new(&[twin.info().clone()], config()).unwrap();
        assert!(refused(&mut e, &sensor, OnlineSpec::new(r(1.0, 1.0))).contains("column 9"));
        let collect = PhaseSpec::new(PhaseKind::Collect, 10, "c").with_signal(s.clone(), 0);
        assert!(refused(&mut e, &collect, OnlineSpec::new(r(1.0, 1.0))).contains("phase = collect"));
        // A CLOSED phase learns by FORCE only.
        let mut e = Engine::new(&[twin.info().clone()], config()).unwrap();
        learn_open(&mut twin, &mut e, &s, 150);
        let closed = PhaseSpec::new(PhaseKind::Closed, 20, "z").with_signal(s.clone(), 0);
        let v = e.readout_version();
        let msg = e
            .begin_phase_online(&closed, Some(&OnlineSpec::new(r(1.0, 1.0))))
            .unwrap_err()
            .to_string();
        assert!(msg.contains("learner = rls") && msg.contains("force"), "{msg}");
        let other = OnlineSpec::new(Learner::Force(rls(1.0, 2.0))).resumed();
        let msg = e.begin_phase_online(&closed, Some(&other)).unwrap_err().to_string();
        assert!(msg.contains("resume"), "{msg}");
        assert_eq!(e.readout_version(), v);
        // A learner that diverges is reported as a failed step, counted, and learning stops.
        let sensor_open = PhaseSpec::new(PhaseKind::Open, 20, "s")
            .with_signal(s, 0)
            .with_target(TargetSpec::Sensor {
                column: 2,
                subsample: 0,
            });
        e.begin_phase_online(
            &sensor_open,
            Some(&OnlineSpec::new(Learner::Lms(LmsParams {
                learning_rate: 1e300,
                normalised: false,
                fit_intercept: true,
            }))),
        )
        .unwrap();
        let n = e.steps();
        let err = e.step(&mut [&mut twin], &sensor_open, 0).unwrap_err().to_string();
        assert!(err.contains("step 0") && err.contains("non-finite"), "{err}");
        assert_eq!(e.steps(), n + 1);
        assert!(e.online().is_none());
        assert!(e.step(&mut [&mut twin], &sensor_open, 1).unwrap().online.is_none());
    }

    #[test]
    fn force_resumes_the_open_phase_learner_and_holds_the_closed_loop_nearer_its_target() {
        // RLS teacher-forced on the paper's sine (standard units), then the loop closed for
        // 2000 steps with the sine as FORCE's target: the same closed phase from the same
        // state, once with the readout frozen, once learning by FORCE resuming the open
        // phase's P. The frozen loop's cycle runs at its own period and drifts out of phase
        // with the target (NMSE 0.03 over the first 200 steps, 1.56 over the last 500);
        // FORCE holds it nearer (0.53). Measured, not general: at 120 and 140 N, and with a
        // fresh P (α from 1e-2 to 1e4, λ_f 0.995–1), FORCE collapsed the cycle to its mean
        // (NMSE ≈ 1) on this damped reservoir (see the report of issue 26).
        let mut twin = PamTwin::with_defaults(6);
        let mut e = Engine::new(&[twin.info().clone()], config()).unwrap();
        let s = Signal::paper_sine().generate(6000, 0.1, 0).unwrap().pressure_mpa;
        learn_open(&mut twin, &mut e, &s, 1000);
        let closed = PhaseSpec::new(PhaseKind::Closed, 2000, "z").with_signal(s.clone(), 1100);
        let run = |mut twin: PamTwin, mut e: Engine, online: Option<OnlineSpec>| {
            e.begin_phase_online(&closed, online.as_ref()).unwrap();
            let (mut y, mut t, mut versions) = (Vec::new(), Vec::new(), Vec::new());
            for i in 0..closed.steps {
                let o = e.step(&mut [&mut twin], &closed, i).unwrap();
                assert!(o.closed);
                y.push(o.y_hat[0]);
                t.push(o.target[0]);
                versions.push(o.readout_version);
            }
            (y, t, versions, e)
        };
        let (y0, t0, v0, _) = run(twin.clone(), e.clone(), None);
        let force = OnlineSpec::new(Learner::Force(rls(1.0, 1e-2))).resumed();
        let (y1, t1, v1, e1) = run(twin, e, Some(force));
        assert!(v0.iter().all(|v| *v == 1001));
        assert_eq!(v1.last(), Some(&3001));
        assert_eq!(e1.online_learner().unwrap().updates(), 3000);
        let late = 1500..2000;
        let frozen = nmse(&y0[late.clone()], &t0[late.clone()]);
        let learning = nmse(&y1[late.clone()], &t1[late]);
        eprintln!("closed loop, NMSE of the last 500 steps: frozen readout {frozen:.4}, FORCE {learning:.4}");
        assert!(learning < 0.5 * frozen, "FORCE {learning} vs frozen {frozen}");
    }
}
