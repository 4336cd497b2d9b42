//! The digital twin: state, integration and sensors of one muscle (spec section 1).
//!
//! Integration (spec 1.8): dt = 1e-4 s; (x, v) by classical RK4 with p, ξ and F_ex held at
//! their start-of-substep values; p, ξ, d_f, d_s by exact exponential updates (operator
//! splitting). Sampling (spec 1.1): sample k of step n is read at t_n + kδ, δ = τ/L, before
//! the sub-interval that starts there is integrated. The slow resistance drift (paper-v2) is
//! an Ornstein–Uhlenbeck process advanced exactly from one reading to the next.

use rand_distr::{Distribution, StandardNormal};

use super::model::{with_fma, Muscle};
use super::noise::{self, StreamRng};
use super::params::{PamParams, ValveLaw};
use super::PamError;
use crate::rig::{
    Rig, RigError, RigInfo, RigKind, RigReset, SensorInfo, StepCommand, StepFlags, StepSamples, TimingMode,
};

/// Number of sensor channels of the twin.
pub const SENSOR_COUNT: usize = 4;

/// The twin's sensor channels, in the column order of its samples.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Sensor {
    /// Chamber pressure, MPa (spec Eq. 7).
    Pressure = 0,
    /// Laser length, mm (spec Eq. 8).
    Length = 1,
    /// Load cell, N (spec Eq. 9).
    Load = 2,
    /// Wall resistance, Ω (spec Eq. 14).
    Resistance = 3,
}

impl Sensor {
    /// All four, in column order.
    pub const ALL: [Sensor; SENSOR_COUNT] = [Sensor::Pressure, Sensor::Length, Sensor::Load, Sensor::Resistance];

    /// Channel name on the wire and in files.
    pub fn name(self) -> &'static str {
        match self {
            Sensor::Pressure => "pressure",
            Sensor::Length => "length",
            Sensor::Load => "load",
            Sensor::Resistance => "resistance",
        }
    }

    /// Unit of the readings.
    pub fn unit(self) -> &'static str {
        match self {
            Sensor::Pressure => "MPa",
            Sensor::Length => "mm",
            Sensor::Load => "N",
            Sensor::Resistance => "ohm",
        }
    }

    /// Parses a channel name.
    pub fn from_name(name: &str) -> Option<Sensor> {
        Sensor::ALL.into_iter().find(|s| s.name() == name)
    }

    /// Column index in the twin's samples.
    pub fn index(self) -> usize {
        self as usize
    }
}

/// The twin's independent noise streams (spec 1.8: "separate seeded RNG streams").
#[derive(Debug, Clone)]
pub(crate) struct NoiseStreams {
    pub(crate) load_fluctuation: StreamRng,
    pub(crate) pressure: StreamRng,
    pub(crate) length: StreamRng,
    pub(crate) load_cell: StreamRng,
    pub(crate) resistance: StreamRng,
    pub(crate) resistance_drift: StreamRng,
}

impl NoiseStreams {
    fn new(seed: u64) -> Self {
        Self::named(seed, "")
    }

    /// The streams of a muscle whose names start with `prefix` (e.g. `arm/flexor/`).
    pub(crate) fn named(seed: u64, prefix: &str) -> Self {
        let s = |name: &str| noise::stream(seed, &format!("{prefix}pam/{name}"));
        Self {
            load_fluctuation: s("load_fluctuation"),
            pressure: s("pressure_sensor"),
            length: s("length_sensor"),
            load_cell: s("load_cell"),
            resistance: s("resistance_sensor"),
            resistance_drift: s("resistance_drift"),
        }
    }
}

#[inline]
pub(crate) fn gauss(rng: &mut StreamRng) -> f64 {
    StandardNormal.sample(rng)
}

/// Continuous state s = (x, v, p, ξ, d_f, d_s) of spec 1.1.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TwinState {
    /// x = l − l_n, m.
    pub displacement_m: f64,
    /// v = ẋ, m s⁻¹.
    pub velocity_m_per_s: f64,
    /// Chamber gauge pressure p, MPa.
    pub pressure_mpa: f64,
    /// Load fluctuation ξ, N.
    pub load_fluctuation_n: f64,
    /// Fast relaxed wall thickness d_f, mm.
    pub fast_thickness_mm: f64,
    /// Slow relaxed wall thickness d_s, mm.
    pub slow_thickness_mm: f64,
}

/// Per-substep constants that the fixed dt allows to precompute.
#[derive(Debug, Clone)]
struct StepConstants {
    dt_s: f64,
    substeps_per_subsample: usize,
    valve: Valve,
    ou_decay: f64,
    ou_kick_n: f64,
    fast_decay: f64,
    slow_decay: f64,
}

impl StepConstants {
    fn new(p: &PamParams) -> Self {
        let dt = p.dt_s;
        let ou_decay = (-dt / p.load_fluctuation_tau_s).exp();
        Self {
            dt_s: dt,
            substeps_per_subsample: p.substeps_per_subsample(),
            valve: Valve::new(p),
            ou_decay,
            // Exact OU update (spec Eq. 6): σ_ξ √(1 − e^{−2dt/τ_ξ}).
            ou_kick_n: p.load_fluctuation_sigma_n * (1.0 - ou_decay * ou_decay).sqrt(),
            fast_decay: (-dt / p.thickness_fast_tau_s).exp(),
            slow_decay: (-dt / p.thickness_slow_tau_s).exp(),
        }
    }
}

/// The valve's pressure update over one substep (spec Eq. 5 and the laws of [`ValveLaw`]),
/// with its constants precomputed for the fixed dt. One implementation for the lone twin
/// and the arm's muscles.
#[derive(Debug, Clone)]
pub(crate) struct Valve {
    law: ValveLaw,
    dt_s: f64,
    fill_tau_s: f64,
    exhaust_tau_s: f64,
    /// e^{−dt/τ₊} and e^{−dt/τ₋}.
    fill_decay: f64,
    exhaust_decay: f64,
    /// S₊ τ₊ and S₋ τ₋: the pressure gaps beyond which the rate-limited valve saturates, MPa.
    fill_saturation_gap_mpa: f64,
    exhaust_saturation_gap_mpa: f64,
    /// S₊ dt and S₋ dt: the saturated valve's pressure change per substep, MPa.
    fill_ramp_mpa: f64,
    exhaust_ramp_mpa: f64,
}

impl Valve {
    pub(crate) fn new(p: &PamParams) -> Self {
        let dt = p.dt_s;
        Self {
            law: p.valve,
            dt_s: dt,
            fill_tau_s: p.fill_tau_s,
            exhaust_tau_s: p.exhaust_tau_s,
            fill_decay: (-dt / p.fill_tau_s).exp(),
            exhaust_decay: (-dt / p.exhaust_tau_s).exp(),
            fill_saturation_gap_mpa: p.fill_rate_limit_mpa_per_s * p.fill_tau_s,
            exhaust_saturation_gap_mpa: p.exhaust_rate_limit_mpa_per_s * p.exhaust_tau_s,
            fill_ramp_mpa: p.fill_rate_limit_mpa_per_s * dt,
            exhaust_ramp_mpa: p.exhaust_rate_limit_mpa_per_s * dt,
        }
    }

    /// The chamber pressure after one substep from `p_mpa` under command `u_mpa` (before
    /// the clip at 0): p ← u + (p − u) e^{−dt/τ±}, τ₊ filling, τ₋ exhausting (spec Eq. 5),
    /// with the orifice's rate factor (spec 1.5) or the rate limit as the law says.
    #[inline(always)]
    pub(crate) fn next_pressure_mpa(&self, m: &Muscle, u_mpa: f64, p_mpa: f64) -> f64 {
        let (u, p) = (u_mpa, p_mpa);
        let filling = u > p;
        match self.law {
            ValveLaw::Linear => {
                let decay = if filling { self.fill_decay } else { self.exhaust_decay };
                u + (p - u) * decay
            }
            ValveLaw::Orifice => {
                let tau = if filling { self.fill_tau_s } else { self.exhaust_tau_s };
                let decay = exp_neg_small(self.dt_s * m.valve_rate_factor(u, p) / tau);
                u + (p - u) * decay
            }
            ValveLaw::RateLimited => {
                // ṗ = clamp((u − p)/τ±, −S₋, S₊): a ramp at the valve's largest flow while
                // the gap exceeds S±τ± (where the lag's rate would pass S±), the exact lag
                // inside it; the two meet continuously at the boundary.
                if filling {
                    if u - p > self.fill_saturation_gap_mpa {
                        p + self.fill_ramp_mpa
                    } else {
                        u + (p - u) * self.fill_decay
                    }
                } else if p - u > self.exhaust_saturation_gap_mpa {
                    p - self.exhaust_ramp_mpa
                } else {
                    u + (p - u) * self.exhaust_decay
                }
            }
        }
    }
}

/// The slow drift D of the resistance reading (an OU process of σ_D over τ_D, paper-v2's
/// baseline wander of the conductive rubber), on its own clock of substeps: advanced
/// exactly over the time since its last reading, so it costs nothing between readings.
#[derive(Debug, Clone, Default)]
pub(crate) struct ResistanceDrift {
    /// D now, Ω.
    ohm: f64,
    /// Substeps integrated since the restart.
    clock_substeps: u64,
    /// The clock when D was last advanced.
    read_at_substeps: u64,
}

impl ResistanceDrift {
    /// Whether the resistance reading drifts (noise on and σ_D > 0).
    #[inline(always)]
    pub(crate) fn active(p: &PamParams) -> bool {
        p.noise && p.resistance_drift_sigma_ohm > 0.0
    }

    /// The drift at a restart: drawn from its stationary law (it is slow, a start at 0
    /// would show), or 0 when off.
    pub(crate) fn start(p: &PamParams, rng: &mut StreamRng) -> Self {
        Self {
            ohm: if Self::active(p) {
                p.resistance_drift_sigma_ohm * gauss(rng)
            } else {
                0.0
            },
            clock_substeps: 0,
            read_at_substeps: 0,
        }
    }

    /// `substeps` more were integrated.
    #[inline(always)]
    pub(crate) fn tick(&mut self, substeps: u64) {
        self.clock_substeps += substeps;
    }

    /// D at the current clock, Ω (a repeated reading of the same instant draws nothing).
    #[inline(never)]
    pub(crate) fn read_ohm(&mut self, p: &PamParams, rng: &mut StreamRng) -> f64 {
        let elapsed = self.clock_substeps - self.read_at_substeps;
        if elapsed > 0 {
            let decay = (-(elapsed as f64) * p.dt_s / p.resistance_drift_tau_s).exp();
            let kick = p.resistance_drift_sigma_ohm * (1.0 - decay * decay).sqrt();
            self.ohm = self.ohm * decay + kick * gauss(rng);
            self.read_at_substeps = self.clock_substeps;
        }
        self.ohm
    }
}

/// e^{−x} for the small x of one substep's valve decay (x ≤ dt·√40/τ₊ ≈ 0.021 at the
/// defaults): a degree-6 Taylor polynomial, relative error below x⁷/5040 ≤ 1.6e-13 for
/// x ≤ 0.05; libm's exp beyond.
#[inline(always)]
pub(crate) fn exp_neg_small(x: f64) -> f64 {
    if x > 0.05 {
        return (-x).exp();
    }
    // Σ (−x)ᵏ/k!, k = 0..=6, Horner.
    let p = (1.0 / 720.0f64).mul_add(x, -1.0 / 120.0);
    let p = p.mul_add(x, 1.0 / 24.0);
    let p = p.mul_add(x, -1.0 / 6.0);
    let p = p.mul_add(x, 0.5);
    let p = p.mul_add(x, -1.0);
    p.mul_add(x, 1.0)
}

/// Values below this magnitude are flushed to zero. A pressure held at 0 MPa, or a velocity
/// in a noise-free rest, decays geometrically and would reach subnormal floats after ~85 s
/// of simulated time, where arithmetic is ~100x slower; nothing physical lives below 1e-300.
const FLUSH_BELOW: f64 = 1e-300;

#[inline(always)]
pub(crate) fn flush_tiny(v: f64) -> f64 {
    if v.abs() < FLUSH_BELOW {
        0.0
    } else {
        v
    }
}

/// The PAM digital twin. Implements [`Rig`].
#[derive(Debug, Clone)]
pub struct PamTwin {
    params: PamParams,
    muscle: Muscle,
    k: StepConstants,
    info: RigInfo,
    state: TwinState,
    /// External load F₀, N.
    load_n: f64,
    /// Lengths l (mm) at the last `delay + 1` substep instants, for the delayed laser reading.
    length_history_mm: Vec<f64>,
    history_head: usize,
    rng: NoiseStreams,
    seed: u64,
    seq: u64,
    /// Slow drift of the resistance reading, on its clock of substeps.
    drift: ResistanceDrift,
    /// The muscle's ageing since the reset (none unless [`PamTwin::with_ageing`]).
    ageing: Ageing,
    /// R_ref(t)/R_ref of the ageing, applied to the resistance reading.
    resistance_scale: f64,
}

/// A slow, deterministic change of the muscle over the twin's time since its reset: the
/// rubber stiffens (or softens) and the electrode's reference resistance creeps (issue 26:
/// a readout trained once degrades over hours, one that learns online follows). Not one of
/// the paper's parameters, and no parameter set has it: a setting of one twin
/// ([`PamTwin::with_ageing`]), constant within a step of τ.
#[derive(Debug, Clone, Copy, PartialEq, Default, serde::Serialize, serde::Deserialize)]
pub struct Ageing {
    /// δ_A, h⁻¹: the stiffness A of paper Eq. 18 at time t (hours since the reset) is
    /// A (1 + δ_A t), floored at A/10.
    pub stiffness_per_h: f64,
    /// δ_R, Ω h⁻¹: the reference resistance R_ref of spec Eq. 10 at time t is R_ref + δ_R t
    /// (the reading scales with it), floored at R_ref/10.
    pub resistance_ref_ohm_per_h: f64,
}

impl Ageing {
    /// Checks the rates: finite.
    pub fn check(&self) -> Result<(), PamError> {
        for (field, v) in [
            ("ageing.stiffness_per_h", self.stiffness_per_h),
            ("ageing.resistance_ref_ohm_per_h", self.resistance_ref_ohm_per_h),
        ] {
            if !v.is_finite() {
                return Err(PamError::InvalidParam {
                    field: field.to_string(),
                    reason: format!("must be a finite rate per hour, got {v}"),
                });
            }
        }
        Ok(())
    }

    fn active(&self) -> bool {
        self.stiffness_per_h != 0.0 || self.resistance_ref_ohm_per_h != 0.0
    }

    /// (A(t)/A, R_ref(t)/R_ref) after `hours`.
    fn factors(&self, hours: f64, resistance_ref_ohm: f64) -> (f64, f64) {
        (
            (1.0 + self.stiffness_per_h * hours).max(0.1),
            (1.0 + self.resistance_ref_ohm_per_h * hours / resistance_ref_ohm).max(0.1),
        )
    }
}

impl PamTwin {
    /// A twin with id `id`, checked `params`, noise seeded by `seed`; settled at the initial
    /// pressure and load for `params.settle_s` (spec 1.8).
    pub fn new(id: &str, params: PamParams, seed: u64) -> Result<Self, PamError> {
        params.check()?;
        let muscle = Muscle::new(&params);
        let k = StepConstants::new(&params);
        let delay = (params.length_delay_s / params.dt_s).round() as usize;
        let info = Self::describe(id, &params);
        let mut twin = Self {
            load_n: params.initial_load_n,
            muscle,
            k,
            info,
            state: TwinState {
                displacement_m: 0.0,
                velocity_m_per_s: 0.0,
                pressure_mpa: 0.0,
                load_fluctuation_n: 0.0,
                fast_thickness_mm: 0.0,
                slow_thickness_mm: 0.0,
            },
            length_history_mm: vec![0.0; delay + 1],
            history_head: 0,
            rng: NoiseStreams::new(seed),
            seed,
            seq: 0,
            drift: ResistanceDrift::default(),
            ageing: Ageing::default(),
            resistance_scale: 1.0,
            params,
        };
        twin.restart(seed);
        Ok(twin)
    }

    /// The twin ages by `ageing` from its last reset on (the clock restarts at every reset).
    pub fn with_ageing(mut self, ageing: Ageing) -> Result<Self, PamError> {
        ageing.check()?;
        self.ageing = ageing;
        Ok(self)
    }

    /// The ageing setting.
    pub fn ageing(&self) -> Ageing {
        self.ageing
    }

    /// The stiffness A of paper Eq. 18 the twin integrates with now, s⁻² (its parameter's
    /// value unless it ages).
    pub fn stiffness_now_a_per_s2(&self) -> f64 {
        self.muscle.a_per_s2
    }

    /// A twin with the spec's default parameters.
    pub fn with_defaults(seed: u64) -> Self {
        // The defaults pass their own check; a failure here is a bug in the defaults.
        Self::new("sim-0", PamParams::default(), seed).expect("default parameters are valid")
    }

    /// The rig description of a simulated muscle `id` with parameters `p` (lockstep).
    pub(crate) fn describe(id: &str, p: &PamParams) -> RigInfo {
        RigInfo {
            id: id.to_string(),
            kind: RigKind::Simulated,
            sensors: Sensor::ALL
                .iter()
                .map(|s| SensorInfo::new(s.name(), s.unit()))
                .collect(),
            tau_s: p.tau_s,
            subsamples: p.subsamples,
            pressure_limits_mpa: [p.pressure_min_mpa, p.pressure_max_mpa],
            load_limits_n: [p.load_min_n, p.load_max_n],
            timing: TimingMode::Lockstep,
        }
    }

    /// Initialisation of spec 1.8: p = p_init, x at the static equilibrium, ξ = 0,
    /// d_f = d_s = d(l), then hold u = p_init for `settle_s`.
    fn restart(&mut self, seed: u64) {
        self.seed = seed;
        self.rng = NoiseStreams::new(seed);
        self.seq = 0;
        // The ageing's clock restarts with the muscle as it was.
        self.muscle.a_per_s2 = self.params.stiffness_a_per_s2;
        self.resistance_scale = 1.0;
        let p0 = self.params.initial_pressure_mpa;
        let x0 = self.muscle.static_displacement_m(p0, self.load_n);
        let l0 = self.muscle.length_mm(x0);
        let d = self.muscle.thickness_mm(l0);
        self.state = TwinState {
            displacement_m: x0,
            velocity_m_per_s: 0.0,
            pressure_mpa: p0,
            load_fluctuation_n: 0.0,
            fast_thickness_mm: d,
            slow_thickness_mm: d,
        };
        self.length_history_mm.fill(l0);
        self.history_head = 0;
        self.drift = ResistanceDrift::start(&self.params, &mut self.rng.resistance_drift);
        let settle_substeps = (self.params.settle_s / self.k.dt_s).round() as usize;
        self.integrate(p0, settle_substeps);
    }

    /// The parameters.
    pub fn params(&self) -> &PamParams {
        &self.params
    }

    /// The continuous state now.
    pub fn state(&self) -> TwinState {
        self.state
    }

    /// Current external load F₀, N.
    pub fn load_n(&self) -> f64 {
        self.load_n
    }

    /// True length l = l_n + x now, mm (no sensor offset, delay or noise).
    pub fn length_mm(&self) -> f64 {
        self.muscle.length_mm(self.state.displacement_m)
    }

    /// The muscle's derived constants.
    pub fn muscle(&self) -> &Muscle {
        &self.muscle
    }

    /// One integration substep under command `u_mpa` (spec 1.8).
    #[inline(always)]
    fn substep(&mut self, u_mpa: f64) {
        let m = &self.muscle;
        let h = self.k.dt_s;
        let s = &mut self.state;
        let x = s.displacement_m;
        let v = s.velocity_m_per_s;
        let p = s.pressure_mpa;
        // Held over the substep: p, ξ, F_ex = F₀ + ξ (spec 1.8).
        let load_n = self.load_n + s.load_fluctuation_n;
        // Classical RK4 on (x, v), spec Eq. 2-3.
        let (xn, vn) = m.rk4_substep(x, v, p, load_n, h);
        s.displacement_m = xn;
        s.velocity_m_per_s = flush_tiny(vn);

        // Thickness relaxation toward d(l) at the start-of-substep length, spec Eq. 13.
        let target = m.thickness_mm(m.length_mm(x));
        s.fast_thickness_mm = target + (s.fast_thickness_mm - target) * self.k.fast_decay;
        s.slow_thickness_mm = target + (s.slow_thickness_mm - target) * self.k.slow_decay;

        // Valve, spec Eq. 5.
        let next = self.k.valve.next_pressure_mpa(m, u_mpa, p);
        s.pressure_mpa = flush_tiny(next.max(0.0));

        // Load fluctuation, spec Eq. 6 (exact OU update).
        if self.params.noise {
            s.load_fluctuation_n =
                s.load_fluctuation_n * self.k.ou_decay + self.k.ou_kick_n * gauss(&mut self.rng.load_fluctuation);
        }

        // Length history for the delayed laser reading.
        let l_end = m.length_mm(s.displacement_m);
        self.length_history_mm[self.history_head] = l_end;
        self.history_head += 1;
        if self.history_head == self.length_history_mm.len() {
            self.history_head = 0;
        }
    }

    /// Reads the four sensors now into `out` (column order of [`Sensor`]), spec Eq. 7-9, 14.
    #[inline(always)]
    fn read_sensors(&mut self, out: &mut [f64]) {
        let s = self.state;
        let p = &self.params;
        // The oldest entry of the ring is l(t − τ_ls).
        let delayed_length_mm = self.length_history_mm[self.history_head];
        let mut pressure = s.pressure_mpa;
        let mut length = delayed_length_mm + p.length_offset_mm;
        let mut load = self.load_n
            + s.load_fluctuation_n
            + p.load_cell_pressure_gain_n_per_mpa * (s.pressure_mpa - p.load_cell_reference_pressure_mpa);
        let mut resistance = self
            .muscle
            .resistance_ohm(p, s.fast_thickness_mm, s.slow_thickness_mm, s.pressure_mpa)
            * self.resistance_scale;
        if p.noise {
            pressure += p.pressure_noise_mpa * gauss(&mut self.rng.pressure);
            length += p.length_noise_mm * gauss(&mut self.rng.length);
            load += p.load_cell_noise_n * gauss(&mut self.rng.load_cell);
            resistance += p.resistance_noise_ohm * gauss(&mut self.rng.resistance);
        }
        if ResistanceDrift::active(p) {
            resistance += self.drift.read_ohm(p, &mut self.rng.resistance_drift);
        }
        out[Sensor::Pressure.index()] = pressure;
        out[Sensor::Length.index()] = length;
        out[Sensor::Load.index()] = load;
        out[Sensor::Resistance.index()] = resistance;
    }

    /// Integrates one step of τ under the (already validated) command `u_mpa`, writing L x 4
    /// samples into `out` (sub-sample major). The hot path behind [`Rig::step`].
    pub fn advance(&mut self, u_mpa: f64, out: &mut [f64]) {
        let l = self.params.subsamples;
        debug_assert_eq!(out.len(), l * SENSOR_COUNT);
        let per_subsample = self.k.substeps_per_subsample;
        if self.ageing.active() {
            let hours = self.seq as f64 * self.params.tau_s / 3600.0;
            let (stiffness, resistance) = self.ageing.factors(hours, self.params.resistance_ref_ohm);
            self.muscle.a_per_s2 = self.params.stiffness_a_per_s2 * stiffness;
            self.resistance_scale = resistance;
        }
        with_fma(
            #[inline(always)]
            || {
                for k in 0..l {
                    self.read_sensors(&mut out[k * SENSOR_COUNT..(k + 1) * SENSOR_COUNT]);
                    for _ in 0..per_subsample {
                        self.substep(u_mpa);
                    }
                    self.drift.tick(per_subsample as u64);
                }
            },
        );
        self.seq += 1;
    }

    /// Integrates `count` substeps under `u_mpa` without reading the sensors.
    fn integrate(&mut self, u_mpa: f64, count: usize) {
        with_fma(
            #[inline(always)]
            || {
                for _ in 0..count {
                    self.substep(u_mpa);
                }
            },
        );
        self.drift.tick(count as u64);
    }

    /// Reads the sensors at the current instant without advancing (e.g. s_{n+1,0}, the
    /// single-sensor value at the end of step n, spec 1.1). Draws sensor noise.
    pub fn read_now(&mut self) -> [f64; SENSOR_COUNT] {
        let mut out = [0.0; SENSOR_COUNT];
        self.read_sensors(&mut out);
        out
    }

    fn reject(&self, reason: String) -> RigError {
        RigError::Rejected {
            rig: self.info.id.clone(),
            reason,
        }
    }

    /// Validates a command against the rig limits: clamps the pressure, rejects non-finite
    /// values and out-of-range loads. Returns the pressure to apply and whether it was clamped.
    pub fn validate_command(info: &RigInfo, command: &StepCommand) -> Result<(f64, bool), String> {
        if !command.pressure_mpa.is_finite() {
            return Err(format!(
                "pressure must be a finite number of MPa, got {}",
                command.pressure_mpa
            ));
        }
        if let Some(load) = command.load_n {
            let [lo, hi] = info.load_limits_n;
            if !load.is_finite() || load < lo || load > hi {
                return Err(format!(
                    "load must be a finite number of N within [{lo}, {hi}], got {load}"
                ));
            }
        }
        let [u_min, u_max] = info.pressure_limits_mpa;
        let u = command.pressure_mpa.clamp(u_min, u_max);
        Ok((u, u != command.pressure_mpa))
    }
}

impl Rig for PamTwin {
    fn info(&self) -> &RigInfo {
        &self.info
    }

    fn step(&mut self, command: &StepCommand) -> Result<StepSamples, RigError> {
        let (u, clamped) = Self::validate_command(&self.info, command).map_err(|r| self.reject(r))?;
        if let Some(load) = command.load_n {
            self.load_n = load;
        }
        let seq = self.seq;
        let t_s = seq as f64 * self.params.tau_s;
        let mut values = vec![0.0; self.params.subsamples * SENSOR_COUNT];
        self.advance(u, &mut values);
        Ok(StepSamples {
            seq,
            t_s,
            applied_pressure_mpa: u,
            load_n: self.load_n,
            sensors: SENSOR_COUNT,
            values,
            flags: StepFlags {
                clamped,
                ..StepFlags::default()
            },
            joint: None,
        })
    }

    fn reset(&mut self, reset: &RigReset) -> Result<(), RigError> {
        if let Some(load) = reset.load_n {
            let [lo, hi] = self.info.load_limits_n;
            if !load.is_finite() || load < lo || load > hi {
                return Err(self.reject(format!("reset load must be within [{lo}, {hi}] N, got {load}")));
            }
        }
        if let Some(tau) = reset.tau_s {
            let mut params = self.params.clone();
            params.tau_s = tau;
            params.check().map_err(|e| self.reject(e.to_string()))?;
            self.params = params;
            self.k = StepConstants::new(&self.params);
            self.info.tau_s = tau;
        }
        if let Some(load) = reset.load_n {
            self.load_n = load;
        }
        self.restart(reset.seed);
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The spec's values (paper-v1: orifice valve), noise off.
    fn quiet() -> PamParams {
        PamParams {
            noise: false,
            ..crate::pam::sets::paper_v1()
        }
    }

    #[test]
    fn same_seed_same_bits() {
        let mut a = PamTwin::with_defaults(7);
        let mut b = PamTwin::with_defaults(7);
        let mut c = PamTwin::with_defaults(8);
        let cmd = StepCommand::pressure(0.4);
        let sa = a.step(&cmd).unwrap();
        let sb = b.step(&cmd).unwrap();
        let sc = c.step(&cmd).unwrap();
        assert_eq!(
            sa.values.iter().map(|v| v.to_bits()).collect::<Vec<_>>(),
            sb.values.iter().map(|v| v.to_bits()).collect::<Vec<_>>()
        );
        assert_ne!(sa.values, sc.values);
    }

    #[test]
    fn reset_restores_the_initial_run() {
        let mut a = PamTwin::with_defaults(3);
        let first: Vec<_> = (0..5)
            .map(|i| a.step(&StepCommand::pressure(0.1 * i as f64)).unwrap())
            .collect();
        a.reset(&RigReset::seed(3)).unwrap();
        let again: Vec<_> = (0..5)
            .map(|i| a.step(&StepCommand::pressure(0.1 * i as f64)).unwrap())
            .collect();
        assert_eq!(first, again);
    }

    #[test]
    fn settles_at_static_equilibrium_without_noise() {
        let twin = PamTwin::new("t", quiet(), 1).unwrap();
        let m = twin.muscle();
        let x = m.static_displacement_m(0.3, 100.0);
        assert!((twin.state().displacement_m - x).abs() < 1e-6);
        assert!(twin.state().velocity_m_per_s.abs() < 1e-6);
    }

    fn quiet_linear() -> PamParams {
        PamParams {
            valve: ValveLaw::Linear,
            ..quiet()
        }
    }

    #[test]
    fn small_exponential_matches_libm() {
        let mut x = 0.0;
        while x < 0.2 {
            let rel = (exp_neg_small(x) - (-x).exp()).abs() / (-x).exp();
            assert!(rel < 2e-13, "x = {x}: {rel:e}");
            x += 1e-4;
        }
    }

    #[test]
    fn orifice_valve_settles_faster_near_the_target() {
        // Spec 1.5: the rate factor √(0.2/(|u − p| + 0.005)) is < 1 for |u − p| > 0.195 MPa
        // and grows as p nears u, so a step settles faster than the linear lag.
        let p = Sensor::Pressure.index();
        let remaining = |params: PamParams| {
            let mut twin = PamTwin::new("t", params, 1).unwrap();
            let s = twin.step(&StepCommand::pressure(0.5)).unwrap();
            assert!((s.get(0, p) - 0.3).abs() < 1e-9);
            (0.5 - twin.state().pressure_mpa, 0.5 - s.get(1, p))
        };
        let (lin_end, lin_first) = remaining(quiet_linear());
        let (ori_end, ori_first) = remaining(quiet());
        assert!(ori_end < lin_end / 5.0, "{ori_end} vs {lin_end}");
        assert!(ori_first < lin_first, "{ori_first} vs {lin_first}");
        assert!(ori_end >= 0.0);
    }

    #[test]
    fn rate_limited_valve_ramps_then_settles_with_the_lag() {
        let p_idx = Sensor::Pressure.index();
        let params = PamParams {
            valve: ValveLaw::RateLimited,
            fill_tau_s: 0.03,
            exhaust_tau_s: 0.05,
            fill_rate_limit_mpa_per_s: 2.0,
            exhaust_rate_limit_mpa_per_s: 1.0,
            ..quiet()
        };
        // Filling 0.3 -> 0.5: the lag's rate 0.2/0.03 = 6.7 MPa/s exceeds S+ = 2, so p ramps
        // at 2 MPa/s until the gap is S+ tau+ = 0.06 MPa, then relaxes with tau+.
        let mut twin = PamTwin::new("t", params.clone(), 1).unwrap();
        let s = twin.step(&StepCommand::pressure(0.5)).unwrap();
        assert!(
            (s.get(1, p_idx) - (0.3 + 2.0 * 0.02)).abs() < 1e-9,
            "{}",
            s.get(1, p_idx)
        );
        // The ramp reaches the gap 0.06 at t = 0.07 s; 0.03 s of lag later (end of the step):
        let end = 0.5 - 0.06 * (-0.03f64 / 0.03).exp();
        assert!(
            (twin.state().pressure_mpa - end).abs() < 1e-6,
            "{}",
            twin.state().pressure_mpa
        );
        // Exhausting 0.3 -> 0.0 at S- = 1 MPa/s: still ramping at the end of the step.
        let mut twin = PamTwin::new("t", params, 1).unwrap();
        let s = twin.step(&StepCommand::pressure(0.0)).unwrap();
        assert!((s.get(1, p_idx) - (0.3 - 0.02)).abs() < 1e-9);
        assert!((twin.state().pressure_mpa - 0.2).abs() < 1e-9);
    }

    #[test]
    fn ageing_changes_stiffness_and_resistance_with_the_twin_time_and_restarts_with_a_reset() {
        let ageing = Ageing {
            stiffness_per_h: 0.05,
            resistance_ref_ohm_per_h: 17.2,
        };
        let p = quiet();
        let (a0, r0) = (p.stiffness_a_per_s2, p.resistance_ref_ohm);
        let mut aged = PamTwin::new("a", p.clone(), 3).unwrap().with_ageing(ageing).unwrap();
        let mut fresh = PamTwin::new("f", p.clone(), 3).unwrap();
        let steps = (3600.0 / p.tau_s).round() as u64;
        let mut out = vec![0.0; p.subsamples * SENSOR_COUNT];
        let mut fresh_out = out.clone();
        for _ in 0..=steps {
            aged.advance(0.3, &mut out);
            fresh.advance(0.3, &mut fresh_out);
        }
        // One hour: A 5 % higher, R_ref 17.2 ohm (10 %) higher.
        let a = aged.stiffness_now_a_per_s2();
        assert!((a / a0 - 1.05).abs() < 1e-9, "A {a} of {a0}");
        assert_eq!(fresh.stiffness_now_a_per_s2(), a0);
        let r = Sensor::Resistance.index();
        let (ra, rf) = (out[r], fresh_out[r]);
        assert!(ra > rf * 1.05, "aged resistance {ra} vs {rf} (R_ref {r0})");
        // A stiffer muscle under the same pressure and load sits elsewhere.
        let l = Sensor::Length.index();
        assert!((out[l] - fresh_out[l]).abs() > 1e-3, "{} vs {}", out[l], fresh_out[l]);
        aged.reset(&RigReset::seed(3)).unwrap();
        assert_eq!(aged.stiffness_now_a_per_s2(), a0);
        assert!(Ageing {
            stiffness_per_h: f64::NAN,
            ..ageing
        }
        .check()
        .unwrap_err()
        .to_string()
        .contains("ageing.stiffness_per_h"));
    }

    #[test]
    fn resistance_drift_is_slow_and_seeded() {
        let params = PamParams {
            resistance_drift_sigma_ohm: 1.0,
            resistance_drift_tau_s: 10.0,
            resistance_noise_ohm: 0.0,
            ..crate::pam::sets::paper_v1()
        };
        let r = Sensor::Resistance.index();
        let run = |seed| {
            let mut twin = PamTwin::new("t", params.clone(), seed).unwrap();
            (0..2000)
                .map(|_| twin.step(&StepCommand::pressure(0.3)).unwrap().get(0, r))
                .collect::<Vec<f64>>()
        };
        let a = run(3);
        assert_eq!(a, run(3));
        // Held pressure: the reading is the drift around a constant. Over 200 s (20 τ_D) its
        // spread is of order σ_D, and neighbouring steps (0.1 s = τ_D/100) barely differ.
        let mean = a.iter().sum::<f64>() / a.len() as f64;
        let sd = (a.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / a.len() as f64).sqrt();
        assert!((0.4..2.0).contains(&sd), "{sd}");
        let step_sd = (a.windows(2).map(|w| (w[1] - w[0]).powi(2)).sum::<f64>() / (a.len() - 1) as f64).sqrt();
        assert!(step_sd < 0.25 * sd, "{step_sd} vs {sd}");
        // Off without noise.
        let quiet_params = PamParams {
            noise: false,
            ..params.clone()
        };
        let mut twin = PamTwin::new("t", quiet_params, 3).unwrap();
        let first = twin.step(&StepCommand::pressure(0.3)).unwrap().get(0, r);
        for _ in 0..50 {
            twin.step(&StepCommand::pressure(0.3)).unwrap();
        }
        assert!((twin.step(&StepCommand::pressure(0.3)).unwrap().get(0, r) - first).abs() < 1e-9);
    }

    #[test]
    fn first_sample_has_not_seen_the_command() {
        // Spec 1.1: s_{n,0} = s(t_n⁻); a step change shows from sub-sample 1 on.
        let mut twin = PamTwin::new("t", quiet_linear(), 1).unwrap();
        let s = twin.step(&StepCommand::pressure(0.5)).unwrap();
        let p = Sensor::Pressure.index();
        assert!((s.get(0, p) - 0.3).abs() < 1e-9, "{}", s.get(0, p));
        // After δ = 0.02 s of filling with τ₊ = 0.03 s: 0.5 − 0.2 e^{−2/3}.
        let expected = 0.5 - 0.2 * (-0.02f64 / 0.03).exp();
        assert!((s.get(1, p) - expected).abs() < 1e-9, "{} vs {expected}", s.get(1, p));
        // Exhausting uses τ₋ = 0.12 s.
        let mut twin = PamTwin::new("t", quiet_linear(), 1).unwrap();
        let s = twin.step(&StepCommand::pressure(0.0)).unwrap();
        let expected = 0.3 * (-0.02f64 / 0.12).exp();
        assert!((s.get(1, p) - expected).abs() < 1e-9);
    }

    #[test]
    fn length_sensor_is_delayed_and_offset() {
        let mut twin = PamTwin::new("t", quiet(), 1).unwrap();
        let l_true = twin.length_mm();
        let s = twin.step(&StepCommand::pressure(0.3)).unwrap();
        assert!((s.get(0, Sensor::Length.index()) - (l_true - 2.0)).abs() < 1e-6);
    }

    #[test]
    fn more_pressure_shortens_more_load_lengthens() {
        let mut twin = PamTwin::new("t", quiet(), 1).unwrap();
        let base = twin.length_mm();
        for _ in 0..20 {
            twin.step(&StepCommand::pressure(0.5)).unwrap();
        }
        assert!(twin.length_mm() < base - 2.0);
        for _ in 0..20 {
            twin.step(&StepCommand {
                pressure_mpa: 0.5,
                load_n: Some(250.0),
            })
            .unwrap();
        }
        assert!(twin.length_mm() > base + 5.0);
    }

    #[test]
    fn pressure_held_at_zero_never_goes_subnormal() {
        // Regression: 0 MPa for minutes decayed p geometrically into subnormal floats, which
        // made closed-loop sweeps that collapse to 0 MPa four times slower.
        let mut twin = PamTwin::new("t", quiet(), 1).unwrap();
        for _ in 0..1000 {
            twin.step(&StepCommand::pressure(0.0)).unwrap();
        }
        let s = twin.state();
        assert_eq!(s.pressure_mpa, 0.0);
        assert!(s.velocity_m_per_s == 0.0 || s.velocity_m_per_s.is_normal());
    }

    #[test]
    fn bad_commands_are_rejected_or_clamped() {
        let mut twin = PamTwin::with_defaults(1);
        assert!(twin.step(&StepCommand::pressure(f64::NAN)).is_err());
        assert!(twin
            .step(&StepCommand {
                pressure_mpa: 0.3,
                load_n: Some(-5.0)
            })
            .is_err());
        assert!(twin
            .step(&StepCommand {
                pressure_mpa: 0.3,
                load_n: Some(f64::INFINITY)
            })
            .is_err());
        let s = twin.step(&StepCommand::pressure(3.0)).unwrap();
        assert!(s.flags.clamped);
        assert_eq!(s.applied_pressure_mpa, 0.6);
        let s = twin.step(&StepCommand::pressure(-1.0)).unwrap();
        assert!(s.flags.clamped);
        assert_eq!(s.applied_pressure_mpa, 0.0);
    }

    #[test]
    fn bad_params_are_refused() {
        for p in [
            PamParams {
                tau_s: -0.1,
                ..PamParams::default()
            },
            PamParams {
                subsamples: 0,
                ..PamParams::default()
            },
            PamParams {
                tau_s: 0.10005,
                ..PamParams::default()
            },
            PamParams {
                dt_s: f64::NAN,
                ..PamParams::default()
            },
        ] {
            assert!(PamTwin::new("t", p, 1).is_err());
        }
    }

    #[test]
    fn reset_changes_tau() {
        let mut twin = PamTwin::with_defaults(1);
        twin.reset(&RigReset {
            seed: 1,
            tau_s: Some(0.2),
            load_n: Some(150.0),
        })
        .unwrap();
        assert_eq!(twin.info().tau_s, 0.2);
        assert_eq!(twin.load_n(), 150.0);
        let s = twin.step(&StepCommand::pressure(0.3)).unwrap();
        assert_eq!(s.subsamples(), 5);
        assert!(twin
            .reset(&RigReset {
                seed: 1,
                tau_s: Some(0.0),
                load_n: None
            })
            .is_err());
    }
}
