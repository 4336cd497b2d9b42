//! Parameters of the antagonistic arm (spec 8), with units in every name. Each muscle is a
//! §1 muscle with [`PamParams`]; only the joint, the pulley and the tendons are new. Loadable
//! from JSON; any field may be omitted and keeps its default.

use serde::{Deserialize, Serialize};
use std::path::Path;

use crate::pam::{PamError, PamParams};

/// Standard gravity, m s⁻².
pub const STANDARD_GRAVITY_M_PER_S2: f64 = 9.806_65;

/// Every parameter of the arm twin. Defaults are spec 8's suggestions ([A]) where it names
/// one; the tag of each value is in its doc comment ([E] extension beyond the paper, [A]
/// assumption of this build).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ArmParams {
    /// The §1 parameters of each muscle (both muscles share them; their noise streams are
    /// their own). `initial_load_n` is not used: a muscle of the arm is loaded by its tendon
    /// and by [`ArmParams::initial_extra_load_n`].
    pub muscle: PamParams,
    /// r: pulley radius, mm [E, A: spec 8].
    pub pulley_radius_mm: f64,
    /// I_j: inertia of the link about the joint, kg m² [E, A: spec 8].
    pub link_inertia_kg_m2: f64,
    /// b_j: viscous damping of the joint, N m s rad⁻¹ [E, A: spec 8].
    pub joint_damping_n_m_s_per_rad: f64,
    /// m_l: mass of the link, kg [E, A: spec 8].
    pub link_mass_kg: f64,
    /// l_c: distance of the link's centre of mass from the joint, m [E, A: spec 8].
    pub link_com_distance_m: f64,
    /// g: gravity; θ = 0 is the link hanging straight down, m s⁻² [E].
    pub gravity_m_per_s2: f64,
    /// θ_max: the joint moves within [−θ_max, θ_max], rad [E, A: spec 8, ±60°].
    pub joint_limit_rad: f64,
    /// Stiffness of the end stops beyond ±θ_max, N m rad⁻¹ [A]: stiff against the
    /// tendons' 2 r² k ≈ 2 N m rad⁻¹, soft enough for RK4 at dt (ω ≈ 160 rad s⁻¹).
    pub stop_stiffness_n_m_per_rad: f64,
    /// Damping of the end stops while they are pressed, N m s rad⁻¹ [A].
    pub stop_damping_n_m_s_per_rad: f64,
    /// k_t: tendon stiffness, N m⁻¹ [A]. Spec 8 takes the tendons rigid; an elastic tendon
    /// makes slack the plain unilateral case (no tension when stretch ≤ 0) and tends to
    /// spec 8's rigid equations as k_t → ∞. 10⁶ N m⁻¹ (a steel cable of 1 mm, 0.16 m)
    /// stretches 0.1 mm at 100 N; its mode (≈ 800 rad s⁻¹) is well inside RK4's
    /// stability at dt = 10⁻⁴ s.
    pub tendon_stiffness_n_per_m: f64,
    /// F_t: tension of each tendon at θ = 0 with both muscles at
    /// [`ArmParams::pretension_pressure_mpa`] and no external torque, N [E, A: spec 8, the
    /// paper's training load].
    pub pretension_n: f64,
    /// Pressure of both muscles at which the pretension is set, MPa [A: the mid pressure].
    pub pretension_pressure_mpa: f64,
    /// τ_ext: external torque on the joint, N m (+ = flexion) [E].
    pub external_torque_n_m: f64,
    /// Extra load on each muscle's end (lengthening, in series with its tendon) at start, N;
    /// a rig's `load_n` sets its muscle's extra load [E].
    pub initial_extra_load_n: f64,
}

impl Default for ArmParams {
    fn default() -> Self {
        Self {
            muscle: PamParams {
                load_min_n: 0.0,
                load_max_n: 200.0,
                initial_load_n: 0.0,
                ..PamParams::default()
            },
            pulley_radius_mm: 10.0,
            link_inertia_kg_m2: 2e-3,
            joint_damping_n_m_s_per_rad: 0.05,
            link_mass_kg: 0.2,
            link_com_distance_m: 0.1,
            gravity_m_per_s2: STANDARD_GRAVITY_M_PER_S2,
            joint_limit_rad: std::f64::consts::FRAC_PI_3,
            stop_stiffness_n_m_per_rad: 50.0,
            stop_damping_n_m_s_per_rad: 0.5,
            tendon_stiffness_n_per_m: 1e6,
            pretension_n: 100.0,
            pretension_pressure_mpa: 0.3,
            external_torque_n_m: 0.0,
            initial_extra_load_n: 0.0,
        }
    }
}

impl ArmParams {
    /// Reads parameters from a JSON file; omitted fields keep their defaults.
    pub fn from_json_file(path: &Path) -> Result<Self, PamError> {
        let file_error = |reason: String| PamError::ParamsFile {
            path: path.display().to_string(),
            reason,
        };
        let text = std::fs::read_to_string(path).map_err(|e| file_error(e.to_string()))?;
        let value: serde_json::Value = serde_json::from_str(&text).map_err(|e| file_error(e.to_string()))?;
        if !value.is_object() {
            return Err(file_error(
                "expected a JSON object of parameter names and values, e.g. {\"pulley_radius_mm\": 10}".into(),
            ));
        }
        let params: Self = serde_json::from_value(value).map_err(|e| file_error(e.to_string()))?;
        params.check()?;
        Ok(params)
    }

    /// r in m.
    pub fn pulley_radius_m(&self) -> f64 {
        self.pulley_radius_mm / 1000.0
    }

    /// Validates every value once; the arm only accepts checked parameters.
    pub fn check(&self) -> Result<(), PamError> {
        let bad = |field: &str, why: String| {
            Err(PamError::InvalidParam {
                field: field.to_string(),
                reason: why,
            })
        };
        self.muscle.check().map_err(|e| match e {
            PamError::InvalidParam { field, reason } => PamError::InvalidParam {
                field: format!("muscle.{field}"),
                reason,
            },
            other => other,
        })?;
        let positive = [
            ("pulley_radius_mm", self.pulley_radius_mm),
            ("link_inertia_kg_m2", self.link_inertia_kg_m2),
            ("joint_limit_rad", self.joint_limit_rad),
            ("tendon_stiffness_n_per_m", self.tendon_stiffness_n_per_m),
            ("pretension_n", self.pretension_n),
        ];
        for (name, value) in positive {
            if !value.is_finite() || value <= 0.0 {
                return bad(name, format!("must be a finite number > 0, got {value}"));
            }
        }
        let non_negative = [
            ("joint_damping_n_m_s_per_rad", self.joint_damping_n_m_s_per_rad),
            ("link_mass_kg", self.link_mass_kg),
            ("link_com_distance_m", self.link_com_distance_m),
            ("gravity_m_per_s2", self.gravity_m_per_s2),
            ("stop_stiffness_n_m_per_rad", self.stop_stiffness_n_m_per_rad),
            ("stop_damping_n_m_s_per_rad", self.stop_damping_n_m_s_per_rad),
        ];
        for (name, value) in non_negative {
            if !value.is_finite() || value < 0.0 {
                return bad(name, format!("must be a finite number >= 0, got {value}"));
            }
        }
        if !self.external_torque_n_m.is_finite() {
            return bad(
                "external_torque_n_m",
                format!("must be finite, got {}", self.external_torque_n_m),
            );
        }
        if self.joint_limit_rad >= std::f64::consts::PI {
            return bad(
                "joint_limit_rad",
                format!(
                    "the joint moves within ±joint_limit_rad, which must stay below π rad (spec 8: π/3), got {}",
                    self.joint_limit_rad
                ),
            );
        }
        let [u_lo, u_hi] = [self.muscle.pressure_min_mpa, self.muscle.pressure_max_mpa];
        if !(self.pretension_pressure_mpa.is_finite() && (u_lo..=u_hi).contains(&self.pretension_pressure_mpa)) {
            return bad(
                "pretension_pressure_mpa",
                format!(
                    "must lie within the muscles' pressure limits [{u_lo}, {u_hi}] MPa, got {}",
                    self.pretension_pressure_mpa
                ),
            );
        }
        let [f_lo, f_hi] = [self.muscle.load_min_n, self.muscle.load_max_n];
        if !(self.initial_extra_load_n.is_finite() && (f_lo..=f_hi).contains(&self.initial_extra_load_n)) {
            return bad(
                "initial_extra_load_n",
                format!(
                    "must lie within the muscles' load limits [{f_lo}, {f_hi}] N, got {}",
                    self.initial_extra_load_n
                ),
            );
        }
        // RK4 stability (spec 1.8: |λ| dt < 2.78) for the stiffest mode, the muscle's mass on
        // its tendon: ω = √((A/D + k_t) D).
        let omega = ((self.muscle.stiffness_a_per_s2 / self.muscle.inverse_mass_d_per_kg
            + self.tendon_stiffness_n_per_m)
            * self.muscle.inverse_mass_d_per_kg)
            .sqrt();
        if omega * self.muscle.dt_s > RK4_MARGIN_OMEGA_DT {
            return bad(
                "tendon_stiffness_n_per_m",
                format!(
                    "the muscle's mode on its tendon (ω = {omega:.0} rad/s) is too fast for dt = {} s: keep ω·dt below {RK4_MARGIN_OMEGA_DT} (lower the stiffness or dt_s)",
                    self.muscle.dt_s
                ),
            );
        }
        Ok(())
    }
}

/// Largest ω·dt accepted for the stiffest mode: a tenth of RK4's stability limit on the
/// imaginary axis (2.83), so that the mode is also resolved, not only stable.
pub const RK4_MARGIN_OMEGA_DT: f64 = 0.28;
