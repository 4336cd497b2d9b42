//! The arm twin: two §1 muscles pulling on one revolute joint through a pulley, integrated
//! together on one clock (spec 8).
//!
//! State: joint angle θ (rad, + = flexion) and θ̇; per muscle k ∈ {flexor, extensor} its
//! displacement x_k and velocity v_k (spec 1.4), pressure p_k (spec 1.5, its own valve),
//! load fluctuation ξ_k (spec 1.6) and wall thicknesses d_f, d_s (spec 1.7).
//!
//! Coupling [E, A]. Each tendon runs from its muscle's end over the pulley of radius r. The
//! joint sets the position the tendon holds the muscle's end at (spec Eq. E1):
//! x_f* = x₀ − r θ for the flexor, x_e* = x₀ + r θ for the extensor. The tendon is a stiff
//! spring that cannot push (see [`super::ArmParams::tendon_stiffness_n_per_m`]):
//!
//! (A1) T_k = k_t · max(0, x_k* − x_k)  — tension, N; T_k = 0 is a slack tendon.
//!
//! Each muscle obeys spec Eq. 3 with its tendon and its extra load F_k + ξ_k as the external
//! force (spec Eq. E2, the force balance of Eq. 3 on the muscle's end):
//!
//! (A2) v̇_k = −A x_k − B v_k − C tanh(v_k/v_s) + D (T_k + F_k + ξ_k − F_pre(l_n + x_k, p_k))
//!
//! and the joint (spec Eq. E3 with the muscles' masses on their own tendons):
//!
//! (A3) I_j θ̈ = r (T_f − T_e) − b_j θ̇ − m_l g l_c sin θ + τ_ext + τ_stop(θ, θ̇)
//!
//! τ_stop is a stiff spring-damper beyond ±θ_max that only pushes back. As k_t → ∞ the
//! muscles' ends follow the joint exactly and (A1)–(A3) become spec Eq. E1–E3, with the
//! (I_j + 2 m r²) inertia.
//!
//! Integration (spec 1.8 per muscle): dt = 10⁻⁴ s; (θ, θ̇, x_f, v_f, x_e, v_e) by one
//! classical RK4 step with p_k, ξ_k and F_k held at their start-of-substep values; p_k,
//! ξ_k, d_f, d_s by their exact exponential updates. Sampling as spec 1.1: sample k of step
//! n is read at t_n + kδ before the sub-interval that starts there is integrated.
//!
//! Sensors per muscle as spec 1.7 (length from x_k; the load cell in series with the
//! muscle reads its external force T_k + F_k + ξ_k), and the joint's angle and velocity at
//! the same instants (an ideal encoder: no noise, no delay).

use super::params::ArmParams;
use crate::pam::model::{with_fma, Muscle, MM_PER_M};
use crate::pam::params::PamParams;
use crate::pam::tanh::{TanhTable, SCALE as TANH_SCALE};
use crate::pam::twin::{flush_tiny, gauss, NoiseStreams, ResistanceDrift, Sensor, Valve, SENSOR_COUNT};
use crate::pam::PamError;

/// Muscles of the antagonistic arm.
pub const MUSCLES: usize = 2;

/// The two muscles of the arm, in the order of every per-muscle array.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum ArmMuscle {
    /// Pulls the joint toward + θ (flexion).
    Flexor = 0,
    /// Pulls the joint toward − θ (extension).
    Extensor = 1,
}

impl ArmMuscle {
    /// Both, in array order.
    pub const ALL: [ArmMuscle; MUSCLES] = [ArmMuscle::Flexor, ArmMuscle::Extensor];

    /// Name in rig ids (`arm-1/flexor`) and noise streams.
    pub fn name(self) -> &'static str {
        match self {
            ArmMuscle::Flexor => "flexor",
            ArmMuscle::Extensor => "extensor",
        }
    }

    /// Index in per-muscle arrays.
    pub fn index(self) -> usize {
        self as usize
    }

    /// Sign of θ in the muscle's tendon position x* = x₀ + sign · r θ (spec Eq. E1).
    fn path_sign(self) -> f64 {
        match self {
            ArmMuscle::Flexor => -1.0,
            ArmMuscle::Extensor => 1.0,
        }
    }
}

/// Continuous state of one muscle of the arm (spec 1.1): a lone muscle's state, its
/// displacement and velocity following the joint.
pub type ArmMuscleState = crate::pam::twin::TwinState;

/// Continuous state of the arm.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ArmState {
    /// Joint angle θ, rad.
    pub angle_rad: f64,
    /// θ̇, rad s⁻¹.
    pub velocity_rad_per_s: f64,
    /// Flexor, extensor.
    pub muscles: [ArmMuscleState; MUSCLES],
}

/// What one step of the arm measured, per muscle and at the joint.
#[derive(Debug, Clone, PartialEq)]
pub struct ArmStepOut {
    /// L × 4 readings per muscle, sub-sample major, columns as [`Sensor`].
    pub values: [Vec<f64>; MUSCLES],
    /// θ at the L sampling instants, rad.
    pub angle_rad: Vec<f64>,
    /// θ̇ at the L sampling instants, rad s⁻¹.
    pub velocity_rad_per_s: Vec<f64>,
    /// Whether each muscle's tendon was slack at some substep of the step.
    pub slack: [bool; MUSCLES],
}

impl ArmStepOut {
    /// Buffers for `subsamples` sub-samples.
    pub fn new(subsamples: usize) -> Self {
        Self {
            values: [
                vec![0.0; subsamples * SENSOR_COUNT],
                vec![0.0; subsamples * SENSOR_COUNT],
            ],
            angle_rad: vec![0.0; subsamples],
            velocity_rad_per_s: vec![0.0; subsamples],
            slack: [false; MUSCLES],
        }
    }
}

/// Per-substep constants of the fixed dt.
#[derive(Debug, Clone)]
struct Constants {
    dt_s: f64,
    substeps_per_subsample: usize,
    valve: Valve,
    ou_decay: f64,
    ou_kick_n: f64,
    fast_decay: f64,
    slow_decay: f64,
    /// r, m.
    r_m: f64,
    /// 1 / I_j.
    inv_inertia: f64,
    /// m_l g l_c, N m.
    gravity_torque_n_m: f64,
}

impl Constants {
    fn new(a: &ArmParams) -> Self {
        let p = &a.muscle;
        let dt = p.dt_s;
        let ou_decay = (-dt / p.load_fluctuation_tau_s).exp();
        Self {
            dt_s: dt,
            substeps_per_subsample: p.substeps_per_subsample(),
            valve: Valve::new(p),
            ou_decay,
            ou_kick_n: p.load_fluctuation_sigma_n * (1.0 - ou_decay * ou_decay).sqrt(),
            fast_decay: (-dt / p.thickness_fast_tau_s).exp(),
            slow_decay: (-dt / p.thickness_slow_tau_s).exp(),
            r_m: a.pulley_radius_m(),
            inv_inertia: 1.0 / a.link_inertia_kg_m2,
            gravity_torque_n_m: a.link_mass_kg * a.gravity_m_per_s2 * a.link_com_distance_m,
        }
    }
}

/// sin θ for the joint's range: the Taylor series to θ¹⁷ (error below 5·10⁻¹⁴ for |θ| ≤ π/2,
/// where the joint lives: its stops are at ±π/3 by default); libm beyond. libm's sin would
/// cost a third of a substep.
#[inline(always)]
fn sin_joint(x: f64) -> f64 {
    if x.abs() > std::f64::consts::FRAC_PI_2 {
        return x.sin();
    }
    let x2 = x * x;
    // Σ (−1)^k x^{2k+1}/(2k+1)!, k = 0..=8, Horner in x².
    let p = (1.0 / 355_687_428_096_000.0f64).mul_add(x2, -1.0 / 1_307_674_368_000.0);
    let p = p.mul_add(x2, 1.0 / 6_227_020_800.0);
    let p = p.mul_add(x2, -1.0 / 39_916_800.0);
    let p = p.mul_add(x2, 1.0 / 362_880.0);
    let p = p.mul_add(x2, -1.0 / 5040.0);
    let p = p.mul_add(x2, 1.0 / 120.0);
    let p = p.mul_add(x2, -1.0 / 6.0);
    (p * x2).mul_add(x, x)
}

/// The forces held over one substep: per muscle c_k = η_F π D₀²/(4 sin²θ₀) · p_k and the
/// external force F_k + ξ_k.
#[derive(Debug, Clone, Copy)]
struct Held {
    pressure_force_n: [f64; MUSCLES],
    external_n: [f64; MUSCLES],
}

/// The arm twin: the muscles of [`ArmMuscle::ALL`] on one joint. [`super::ArmRig`] exposes
/// each muscle as a [`crate::rig::Rig`].
#[derive(Debug, Clone)]
pub struct ArmTwin {
    params: ArmParams,
    muscle: Muscle,
    tanh: &'static TanhTable,
    k: Constants,
    /// x₀ of spec Eq. E1: the tendon position at θ = 0, m.
    path_offset_m: f64,
    state: ArmState,
    /// Extra load F_k on each muscle, N.
    extra_load_n: [f64; MUSCLES],
    /// Lengths l (mm) of each muscle at the last `delay + 1` substep instants.
    length_history_mm: [Vec<f64>; MUSCLES],
    history_head: usize,
    rng: [NoiseStreams; MUSCLES],
    /// Each muscle's slow drift of the resistance reading (the twin's).
    drift: [ResistanceDrift; MUSCLES],
    seed: u64,
    seq: u64,
}

impl ArmTwin {
    /// An arm with checked `params`, noise seeded by `seed`, settled (spec 1.8).
    pub fn new(params: ArmParams, seed: u64) -> Result<Self, PamError> {
        params.check()?;
        let muscle = Muscle::new(&params.muscle);
        let k = Constants::new(&params);
        let delay = (params.muscle.length_delay_s / params.muscle.dt_s).round() as usize;
        let zero = ArmMuscleState {
            displacement_m: 0.0,
            velocity_m_per_s: 0.0,
            pressure_mpa: 0.0,
            load_fluctuation_n: 0.0,
            fast_thickness_mm: 0.0,
            slow_thickness_mm: 0.0,
        };
        let mut arm = Self {
            muscle,
            tanh: TanhTable::get(),
            k,
            path_offset_m: 0.0,
            state: ArmState {
                angle_rad: 0.0,
                velocity_rad_per_s: 0.0,
                muscles: [zero; MUSCLES],
            },
            extra_load_n: [params.initial_extra_load_n; MUSCLES],
            length_history_mm: [vec![0.0; delay + 1], vec![0.0; delay + 1]],
            history_head: 0,
            rng: [
                Self::streams(seed, ArmMuscle::Flexor),
                Self::streams(seed, ArmMuscle::Extensor),
            ],
            drift: Default::default(),
            seed,
            seq: 0,
            params,
        };
        arm.restart(seed);
        Ok(arm)
    }

    fn streams(seed: u64, m: ArmMuscle) -> NoiseStreams {
        NoiseStreams::named(seed, &format!("arm/{}/", m.name()))
    }

    /// The parameters.
    pub fn params(&self) -> &ArmParams {
        &self.params
    }

    /// The muscles' derived constants (both muscles share them).
    pub fn muscle(&self) -> &Muscle {
        &self.muscle
    }

    /// The continuous state now.
    pub fn state(&self) -> ArmState {
        self.state
    }

    /// Steps taken since the last restart.
    pub fn seq(&self) -> u64 {
        self.seq
    }

    /// The seed of the running noise streams.
    pub fn seed(&self) -> u64 {
        self.seed
    }

    /// x₀: the tendon position of both muscles at θ = 0, m.
    pub fn path_offset_m(&self) -> f64 {
        self.path_offset_m
    }

    /// Extra load F_k on muscle `m`, N.
    pub fn extra_load_n(&self, m: ArmMuscle) -> f64 {
        self.extra_load_n[m.index()]
    }

    /// Sets the extra load F_k on muscle `m` from now on, N (validated by the caller against
    /// the muscle's load limits).
    pub fn set_extra_load_n(&mut self, m: ArmMuscle, load_n: f64) {
        self.extra_load_n[m.index()] = load_n;
    }

    /// Changes τ (validated like the muscle's parameters).
    pub fn set_tau_s(&mut self, tau_s: f64) -> Result<(), PamError> {
        let mut params = self.params.clone();
        params.muscle.tau_s = tau_s;
        params.check()?;
        self.k = Constants::new(&params);
        self.params = params;
        Ok(())
    }

    /// Tendon tension T_k of muscle `m` now (spec Eq. A1), N.
    pub fn tension_n(&self, m: ArmMuscle) -> f64 {
        let s = &self.state.muscles[m.index()];
        let target = m
            .path_sign()
            .mul_add(self.k.r_m * self.state.angle_rad, self.path_offset_m);
        self.params.tendon_stiffness_n_per_m * (target - s.displacement_m).max(0.0)
    }

    /// Initialisation (spec 1.8, 8): θ = 0, each muscle at the pretension pressure and at
    /// the length where its tendon carries the pretension, ξ = 0, d_f = d_s = d(l); then
    /// both muscles hold that pressure for `settle_s`.
    pub fn restart(&mut self, seed: u64) {
        self.seed = seed;
        self.rng = [
            Self::streams(seed, ArmMuscle::Flexor),
            Self::streams(seed, ArmMuscle::Extensor),
        ];
        self.seq = 0;
        let p0 = self.params.pretension_pressure_mpa;
        let f_t = self.params.pretension_n;
        // The muscle at rest under the tension F_t: A x = D (F_t − F_pre) (spec Eq. 3).
        let x_t = self.muscle.static_displacement_m(p0, f_t);
        self.path_offset_m = x_t + f_t / self.params.tendon_stiffness_n_per_m;
        let l = self.muscle.length_mm(x_t);
        let d = self.muscle.thickness_mm(l);
        let m = ArmMuscleState {
            displacement_m: x_t,
            velocity_m_per_s: 0.0,
            pressure_mpa: p0,
            load_fluctuation_n: 0.0,
            fast_thickness_mm: d,
            slow_thickness_mm: d,
        };
        self.state = ArmState {
            angle_rad: 0.0,
            velocity_rad_per_s: 0.0,
            muscles: [m; MUSCLES],
        };
        for h in &mut self.length_history_mm {
            h.fill(l);
        }
        self.history_head = 0;
        let [f, e] = &mut self.rng;
        self.drift = [
            ResistanceDrift::start(&self.params.muscle, &mut f.resistance_drift),
            ResistanceDrift::start(&self.params.muscle, &mut e.resistance_drift),
        ];
        let settle = (self.params.muscle.settle_s / self.k.dt_s).round() as usize;
        with_fma(
            #[inline(always)]
            || {
                for _ in 0..settle {
                    self.substep([p0, p0]);
                }
            },
        );
    }

    /// Accelerations (θ̈, v̇_f, v̇_e) and the tensions of spec Eq. A1–A3 at one RK4 stage.
    #[inline(always)]
    fn derivatives(&self, y: &[f64; 6], held: &Held) -> [f64; 3] {
        let m = &self.muscle;
        let a = &self.params;
        let (th, om) = (y[0], y[1]);
        let r = self.k.r_m;
        let kt = a.tendon_stiffness_n_per_m;
        let ivs = m.inv_creep_s_per_m * TANH_SCALE;
        let mut tension = [0.0; MUSCLES];
        let mut acc = [0.0; MUSCLES];
        for (i, muscle) in ArmMuscle::ALL.into_iter().enumerate() {
            let (x, v) = (y[2 + 2 * i], y[3 + 2 * i]);
            let target = muscle.path_sign().mul_add(r * th, self.path_offset_m);
            let t = kt * (target - x).max(0.0);
            tension[i] = t;
            let l = MM_PER_M.mul_add(x, m.rest_length_mm);
            let f_pre = held.pressure_force_n[i] * m.length_factor_per_mm2.mul_add(l * l, -1.0);
            let friction = m.c_m_per_s2 * self.tanh.tanh_scaled(v * ivs);
            acc[i] = m.d_per_kg.mul_add(
                t + held.external_n[i] - f_pre,
                (-m.a_per_s2).mul_add(x, (-m.b_per_s).mul_add(v, -friction)),
            );
        }
        let limit = a.joint_limit_rad;
        let stop = if th > limit {
            (-a.stop_stiffness_n_m_per_rad * (th - limit) - a.stop_damping_n_m_s_per_rad * om).min(0.0)
        } else if th < -limit {
            (-a.stop_stiffness_n_m_per_rad * (th + limit) - a.stop_damping_n_m_s_per_rad * om).max(0.0)
        } else {
            0.0
        };
        let torque = r * (tension[0] - tension[1])
            - a.joint_damping_n_m_s_per_rad * om
            - self.k.gravity_torque_n_m * sin_joint(th)
            + a.external_torque_n_m
            + stop;
        [torque * self.k.inv_inertia, acc[0], acc[1]]
    }

    /// One RK4 step of length h of (θ, θ̇, x_f, v_f, x_e, v_e) with `held` constant.
    #[inline(always)]
    fn rk4(&self, y: [f64; 6], held: &Held, h: f64) -> [f64; 6] {
        let rate = |y: &[f64; 6]| -> [f64; 6] {
            let [alpha, af, ae] = self.derivatives(y, held);
            [y[1], alpha, y[3], af, y[5], ae]
        };
        let shift = |y: &[f64; 6], k: &[f64; 6], s: f64| -> [f64; 6] { std::array::from_fn(|i| s.mul_add(k[i], y[i])) };
        let hh = 0.5 * h;
        let k1 = rate(&y);
        let k2 = rate(&shift(&y, &k1, hh));
        let k3 = rate(&shift(&y, &k2, hh));
        let k4 = rate(&shift(&y, &k3, h));
        let h6 = h / 6.0;
        std::array::from_fn(|i| h6.mul_add(2.0f64.mul_add(k2[i] + k3[i], k1[i] + k4[i]), y[i]))
    }

    /// One integration substep under the commands `u_mpa` (spec 1.8 per muscle). Returns
    /// whether each tendon was slack at the start of the substep.
    #[inline(always)]
    fn substep(&mut self, u_mpa: [f64; MUSCLES]) -> [bool; MUSCLES] {
        let h = self.k.dt_s;
        let s = self.state;
        let held = Held {
            pressure_force_n: s.muscles.map(|m| self.muscle.force_per_mpa_n * m.pressure_mpa),
            external_n: std::array::from_fn(|i| self.extra_load_n[i] + s.muscles[i].load_fluctuation_n),
        };
        let slack = [
            self.tension_n(ArmMuscle::Flexor) <= 0.0,
            self.tension_n(ArmMuscle::Extensor) <= 0.0,
        ];
        let y = [
            s.angle_rad,
            s.velocity_rad_per_s,
            s.muscles[0].displacement_m,
            s.muscles[0].velocity_m_per_s,
            s.muscles[1].displacement_m,
            s.muscles[1].velocity_m_per_s,
        ];
        let y = self.rk4(y, &held, h);
        self.state.angle_rad = y[0];
        self.state.velocity_rad_per_s = flush_tiny(y[1]);
        let noise = self.params.muscle.noise;
        let m = &self.muscle;
        for i in 0..MUSCLES {
            let ms = &mut self.state.muscles[i];
            let x_start = ms.displacement_m;
            ms.displacement_m = y[2 + 2 * i];
            ms.velocity_m_per_s = flush_tiny(y[3 + 2 * i]);
            // Thickness relaxation toward d(l) at the start-of-substep length, spec Eq. 13.
            let target = m.thickness_mm(m.length_mm(x_start));
            ms.fast_thickness_mm = target + (ms.fast_thickness_mm - target) * self.k.fast_decay;
            ms.slow_thickness_mm = target + (ms.slow_thickness_mm - target) * self.k.slow_decay;
            // Valve, spec Eq. 5 (the twin's law, `twin::Valve`).
            ms.pressure_mpa = flush_tiny(self.k.valve.next_pressure_mpa(m, u_mpa[i], ms.pressure_mpa).max(0.0));
            // Load fluctuation, spec Eq. 6 (exact OU update).
            if noise {
                ms.load_fluctuation_n = ms.load_fluctuation_n * self.k.ou_decay
                    + self.k.ou_kick_n * gauss(&mut self.rng[i].load_fluctuation);
            }
            self.length_history_mm[i][self.history_head] = m.length_mm(ms.displacement_m);
        }
        self.history_head += 1;
        if self.history_head == self.length_history_mm[0].len() {
            self.history_head = 0;
        }
        slack
    }

    /// Reads muscle `i`'s four sensors now into `out` (columns of [`Sensor`]), spec Eq. 7-9,
    /// 14; the load cell reads the muscle's external force T + F + ξ.
    #[inline(always)]
    fn read_sensors(&mut self, i: usize, out: &mut [f64]) {
        let tension = self.tension_n(ArmMuscle::ALL[i]);
        let s = self.state.muscles[i];
        let p: &PamParams = &self.params.muscle;
        let delayed_length_mm = self.length_history_mm[i][self.history_head];
        let mut pressure = s.pressure_mpa;
        let mut length = delayed_length_mm + p.length_offset_mm;
        let mut load = tension
            + self.extra_load_n[i]
            + s.load_fluctuation_n
            + p.load_cell_pressure_gain_n_per_mpa * (s.pressure_mpa - p.load_cell_reference_pressure_mpa);
        let mut resistance = self
            .muscle
            .resistance_ohm(p, s.fast_thickness_mm, s.slow_thickness_mm, s.pressure_mpa);
        if p.noise {
            let rng = &mut self.rng[i];
            pressure += p.pressure_noise_mpa * gauss(&mut rng.pressure);
            length += p.length_noise_mm * gauss(&mut rng.length);
            load += p.load_cell_noise_n * gauss(&mut rng.load_cell);
            resistance += p.resistance_noise_ohm * gauss(&mut rng.resistance);
        }
        if ResistanceDrift::active(p) {
            resistance += self.drift[i].read_ohm(p, &mut self.rng[i].resistance_drift);
        }
        out[Sensor::Pressure.index()] = pressure;
        out[Sensor::Length.index()] = length;
        out[Sensor::Load.index()] = load;
        out[Sensor::Resistance.index()] = resistance;
    }

    /// Integrates one step of τ with muscle k held at the (validated) command `u_mpa[k]`,
    /// writing each muscle's L × 4 samples and the joint's L readings into `out`. The hot
    /// path behind the rigs.
    pub fn advance(&mut self, u_mpa: [f64; MUSCLES], out: &mut ArmStepOut) {
        let l = self.params.muscle.subsamples;
        let per_subsample = self.k.substeps_per_subsample;
        out.slack = [false; MUSCLES];
        with_fma(
            #[inline(always)]
            || {
                for k in 0..l {
                    for i in 0..MUSCLES {
                        let mut row = [0.0; SENSOR_COUNT];
                        self.read_sensors(i, &mut row);
                        out.values[i][k * SENSOR_COUNT..(k + 1) * SENSOR_COUNT].copy_from_slice(&row);
                    }
                    out.angle_rad[k] = self.state.angle_rad;
                    out.velocity_rad_per_s[k] = self.state.velocity_rad_per_s;
                    for _ in 0..per_subsample {
                        let slack = self.substep(u_mpa);
                        out.slack[0] |= slack[0];
                        out.slack[1] |= slack[1];
                    }
                    for d in &mut self.drift {
                        d.tick(per_subsample as u64);
                    }
                }
            },
        );
        self.seq += 1;
    }

    /// Integrates `count` substeps under `u_mpa` without reading the sensors.
    pub fn integrate(&mut self, u_mpa: [f64; MUSCLES], count: usize) {
        with_fma(
            #[inline(always)]
            || {
                for _ in 0..count {
                    self.substep(u_mpa);
                }
            },
        );
        for d in &mut self.drift {
            d.tick(count as u64);
        }
    }

    /// Mechanical energy now, J: ½ I_j θ̇² + Σ_k [½ m v_k² + ½ k x_k² + U_pre,k(x_k) + ½ k_t
    /// max(0, x_k* − x_k)² − (F_k + ξ_k) x_k] + m_l g l_c (1 − cos θ) − τ_ext θ + U_stop(θ),
    /// with m = 1/D, k = A/D and U_pre,k = ∫ F_pre dx = c p_k (q l³/3 − l)/1000 at the
    /// pressure now (spec Eq. 1 integrated in l, mm). Without damping (B = C = b_j = 0 and no
    /// stop damping), with the pressures and loads held, (A1)–(A3) conserve it: the test of
    /// the coupling's bookkeeping.
    pub fn mechanical_energy_j(&self) -> f64 {
        let m = &self.muscle;
        let a = &self.params;
        let s = &self.state;
        let mass = 1.0 / m.d_per_kg;
        let k = m.a_per_s2 / m.d_per_kg;
        let mut e = 0.5 * a.link_inertia_kg_m2 * s.velocity_rad_per_s.powi(2);
        for muscle in ArmMuscle::ALL {
            let i = muscle.index();
            let ms = &s.muscles[i];
            let x = ms.displacement_m;
            let l = m.length_mm(x);
            let c = m.force_per_mpa_n * ms.pressure_mpa;
            let stretch = (muscle.path_sign() * self.k.r_m * s.angle_rad + self.path_offset_m - x).max(0.0);
            e += 0.5 * mass * ms.velocity_m_per_s.powi(2)
                + 0.5 * k * x * x
                + c * (m.length_factor_per_mm2 * l.powi(3) / 3.0 - l) / MM_PER_M
                + 0.5 * a.tendon_stiffness_n_per_m * stretch * stretch
                - (self.extra_load_n[i] + ms.load_fluctuation_n) * x;
        }
        let beyond = (s.angle_rad.abs() - a.joint_limit_rad).max(0.0);
        e + self.k.gravity_torque_n_m * (1.0 - s.angle_rad.cos()) - a.external_torque_n_m * s.angle_rad
            + 0.5 * a.stop_stiffness_n_m_per_rad * beyond * beyond
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::pam::ValveLaw;

    /// Noise off, the linear valve (a held pressure stays exactly).
    fn quiet() -> ArmParams {
        let mut a = ArmParams::default();
        a.muscle.noise = false;
        a.muscle.valve = ValveLaw::Linear;
        a
    }

    fn settle(arm: &mut ArmTwin, u: [f64; 2], seconds: f64) {
        let n = (seconds / arm.params().muscle.dt_s).round() as usize;
        arm.integrate(u, n);
    }

    #[test]
    fn sin_joint_matches_libm() {
        let mut x = -1.6;
        while x < 1.6 {
            assert!((sin_joint(x) - x.sin()).abs() < 5e-14, "{x}");
            x += 1e-3;
        }
        assert_eq!(sin_joint(2.0), 2.0f64.sin());
    }

    #[test]
    fn pretension_holds_at_rest() {
        // Spec 8: at θ = 0, both muscles at the mid pressure, τ_ext = 0: each tendon ≈ F_t.
        let arm = ArmTwin::new(quiet(), 1).unwrap();
        assert!(arm.state().angle_rad.abs() < 1e-9, "{}", arm.state().angle_rad);
        for m in ArmMuscle::ALL {
            assert!((arm.tension_n(m) - 100.0).abs() < 1e-6, "{}", arm.tension_n(m));
        }
    }

    /// k_s = k k_t/(k + k_t): the muscle (k = A/D) and its tendon in series.
    fn series_stiffness(a: &ArmParams) -> f64 {
        let k = a.muscle.stiffness_a_per_s2 / a.muscle.inverse_mass_d_per_kg;
        k * a.tendon_stiffness_n_per_m / (k + a.tendon_stiffness_n_per_m)
    }

    #[test]
    fn static_equilibrium_of_the_unpressurised_pair_matches_the_hand_solution() {
        // Hand case: p_f = p_e = 0 (no Schulte force), no gravity, τ_ext = 0.5 N m. Each
        // side is the muscle's spring k in series with the tendon k_t: T_f = k_s (x₀ − r θ),
        // T_e = k_s (x₀ + r θ), so r (T_f − T_e) + τ_ext = 0 gives θ* = τ_ext / (2 r² k_s).
        // k = 6353/0.635 = 10004.72 N/m, k_s = 9905.62 N/m, r = 0.01 m:
        // θ* = 0.5 / 1.981124 = 0.252382 rad.
        let mut a = quiet();
        a.gravity_m_per_s2 = 0.0;
        a.external_torque_n_m = 0.5;
        let ks = series_stiffness(&a);
        assert!((ks - 9905.62).abs() < 0.01, "{ks}");
        let theta_hand = 0.5 / (2.0 * 0.01f64.powi(2) * ks);
        assert!((theta_hand - 0.252382).abs() < 1e-6, "{theta_hand}");
        let mut arm = ArmTwin::new(a, 1).unwrap();
        settle(&mut arm, [0.0, 0.0], 20.0);
        let s = arm.state();
        assert!(
            s.velocity_rad_per_s.abs() < 1e-9,
            "still moving: {}",
            s.velocity_rad_per_s
        );
        assert!(
            (s.angle_rad - theta_hand).abs() < 1e-7,
            "θ = {} vs hand {theta_hand}",
            s.angle_rad
        );
        // The tensions: T = k_s (x₀ ∓ r θ*).
        let x0 = arm.path_offset_m();
        let tf = ks * (x0 - 0.01 * theta_hand);
        assert!((arm.tension_n(ArmMuscle::Flexor) - tf).abs() < 1e-4, "{tf}");
    }

    #[test]
    fn static_equilibrium_with_gravity_matches_newton_by_hand() {
        // Same pair with gravity: 2 r² k_s θ + m_l g l_c sin θ = τ_ext, solved by Newton
        // (three iterations from θ = τ_ext / (2 r² k_s + m g l_c) reach 1e-15 here).
        let mut a = quiet();
        a.external_torque_n_m = 0.5;
        let ks = series_stiffness(&a);
        let stiff = 2.0 * 0.01f64.powi(2) * ks;
        let mgl = 0.2 * STANDARD_GRAVITY * 0.1;
        let mut th: f64 = 0.5 / (stiff + mgl);
        for _ in 0..6 {
            th -= (stiff * th + mgl * th.sin() - 0.5) / (stiff + mgl * th.cos());
        }
        // By hand: stiff = 1.981124, mgl = 0.196133; θ ≈ 0.2299 rad.
        assert!((th - 0.2299).abs() < 1e-3, "{th}");
        let mut arm = ArmTwin::new(a, 1).unwrap();
        settle(&mut arm, [0.0, 0.0], 20.0);
        assert!(
            (arm.state().angle_rad - th).abs() < 1e-7,
            "{} vs {th}",
            arm.state().angle_rad
        );
    }

    const STANDARD_GRAVITY: f64 = super::super::params::STANDARD_GRAVITY_M_PER_S2;

    #[test]
    fn static_equilibrium_of_the_pressurised_pair_balances_both_muscles() {
        // p_f = 0.4, p_e = 0.2 MPa: the flexor pulls harder, θ* > 0. At rest each muscle
        // carries T_k = k x_k + F_pre(l_n + x_k, p_k) (spec Eq. 3 at v = 0), its tendon
        // stretches T_k / k_t, and the joint balances r (T_f − T_e) = m g l_c sin θ. Solved
        // here by bisection on θ with the muscle's own closed-form static length.
        let a = quiet();
        let mut arm = ArmTwin::new(a.clone(), 1).unwrap();
        settle(&mut arm, [0.4, 0.2], 30.0);
        let m = Muscle::new(&a.muscle);
        let x0 = arm.path_offset_m();
        let kt = a.tendon_stiffness_n_per_m;
        let k = a.muscle.stiffness_a_per_s2 / a.muscle.inverse_mass_d_per_kg;
        // Tension of a muscle at pressure p whose tendon holds its end at target x*:
        // solve k x + F_pre(x) = k_t (x* − x) for x by bisection.
        let tension = |p: f64, target: f64| {
            let (mut lo, mut hi) = (-0.05, 0.05);
            for _ in 0..200 {
                let x = 0.5 * (lo + hi);
                let f = k * x + m.pressure_force_n(m.length_mm(x), p) - kt * (target - x);
                if f > 0.0 {
                    hi = x;
                } else {
                    lo = x;
                }
            }
            kt * (target - 0.5 * (lo + hi))
        };
        let r = 0.01;
        let mgl = 0.2 * STANDARD_GRAVITY * 0.1;
        let torque = |th: f64| r * (tension(0.4, x0 - r * th) - tension(0.2, x0 + r * th)) - mgl * th.sin();
        let (mut lo, mut hi) = (0.0, 1.0);
        assert!(torque(lo) > 0.0 && torque(hi) < 0.0);
        for _ in 0..100 {
            let mid = 0.5 * (lo + hi);
            if torque(mid) > 0.0 {
                lo = mid;
            } else {
                hi = mid;
            }
        }
        let theta = 0.5 * (lo + hi);
        assert!(theta > 0.05, "{theta}");
        assert!(
            (arm.state().angle_rad - theta).abs() < 1e-6,
            "{} vs {theta}",
            arm.state().angle_rad
        );
    }

    fn undamped() -> ArmParams {
        let mut a = quiet();
        a.muscle.damping_b_per_s = 0.0;
        a.muscle.coulomb_c_m_per_s2 = 0.0;
        a.joint_damping_n_m_s_per_rad = 0.0;
        a.stop_damping_n_m_s_per_rad = 0.0;
        a.muscle.settle_s = 0.0;
        a
    }

    /// Largest |E(t) − E(0)| over `seconds` after a kick of the joint from rest (pressures
    /// held), relative to the kick's kinetic energy ½ I_j θ̇₀²; and the largest |θ| reached.
    fn energy_drift(a: ArmParams, seconds: f64) -> (f64, f64) {
        const KICK_RAD_PER_S: f64 = 3.0;
        let kick_j = 0.5 * a.link_inertia_kg_m2 * KICK_RAD_PER_S.powi(2);
        let mut arm = ArmTwin::new(a, 1).unwrap();
        arm.state.velocity_rad_per_s = KICK_RAD_PER_S;
        let u = [arm.state.muscles[0].pressure_mpa, arm.state.muscles[1].pressure_mpa];
        let e0 = arm.mechanical_energy_j();
        let dt = arm.params().muscle.dt_s;
        let mut worst: f64 = 0.0;
        let mut swing: f64 = 0.0;
        for _ in 0..(seconds / dt).round() as usize {
            arm.integrate(u, 1);
            worst = worst.max((arm.mechanical_energy_j() - e0).abs());
            swing = swing.max(arm.state.angle_rad.abs());
        }
        (worst / kick_j, swing)
    }

    #[test]
    fn energy_is_conserved_without_damping_to_the_integrators_order() {
        // B = C = b_j = 0, pressures held: (A1)-(A3) conserve the mechanical energy. RK4's
        // energy error on an oscillator is (ω dt)⁶/144 per step, so the drift over a fixed
        // time shrinks 2⁵ = 32x when dt halves (measured: 1.5e-5 → 4.7e-7 of the kick).
        let a = undamped();
        let (drift, swing) = energy_drift(a.clone(), 2.0);
        assert!(swing > 0.05, "the kick must move the joint: {swing}");
        assert!(drift < 1e-4, "relative drift {drift:e}");
        let mut fine = a;
        fine.muscle.dt_s = 5e-5;
        let (drift_fine, _) = energy_drift(fine, 2.0);
        eprintln!("energy drift relative to the kick: {drift:e} at dt, {drift_fine:e} at dt/2");
        assert!(
            drift / drift_fine > 16.0,
            "drift {drift:e} at dt, {drift_fine:e} at dt/2: not fourth order"
        );
    }

    #[test]
    fn same_seed_same_bits() {
        let mut a = ArmTwin::new(ArmParams::default(), 5).unwrap();
        let mut b = ArmTwin::new(ArmParams::default(), 5).unwrap();
        let mut oa = ArmStepOut::new(5);
        let mut ob = ArmStepOut::new(5);
        for n in 0..5 {
            let u = [0.3 + 0.02 * n as f64, 0.3 - 0.02 * n as f64];
            a.advance(u, &mut oa);
            b.advance(u, &mut ob);
            assert_eq!(oa, ob);
        }
        assert!(oa.angle_rad[4] > 0.0, "the flexor pulls harder: {:?}", oa.angle_rad);
    }

    #[test]
    fn the_joint_limit_holds_and_a_slack_tendon_is_flagged() {
        // τ_ext = 5 N m would flex the joint to ≈ 2.5 rad; the stop at π/3 holds it. On the
        // way the flexor's tendon (its path shortens by r θ > x₀) goes slack: the flexor is
        // then only loaded by its own spring, and the step is flagged.
        let mut a = quiet();
        a.external_torque_n_m = 5.0;
        a.muscle.settle_s = 0.0;
        let mut arm = ArmTwin::new(a, 1).unwrap();
        let mut out = ArmStepOut::new(5);
        let mut slack = [false; 2];
        for _ in 0..30 {
            arm.advance([0.3, 0.3], &mut out);
            slack[0] |= out.slack[0];
            slack[1] |= out.slack[1];
        }
        let th = arm.state().angle_rad;
        let limit = std::f64::consts::FRAC_PI_3;
        assert!(th > limit && th < limit + 0.1, "{th}");
        assert!(slack[0] && !slack[1], "{slack:?}");
        assert_eq!(arm.tension_n(ArmMuscle::Flexor), 0.0);
    }
}
