//! Parameters of the digital twin, with units in every name. The values come as named sets
//! ([`super::sets`]: `paper-v1`, `paper-v2` the default); a JSON file lays its values over a
//! set, and any field may be omitted. [`super::meta`] gives each number its unit, provenance
//! tag and calibration bounds.

use serde::{Deserialize, Serialize};
use std::path::Path;

use super::PamError;

/// Valve law of the pressure dynamics (spec 1.5).
///
/// **paper-v1 (the first calibration).** Spec 7 lists the all-sensor IPC deficit (about 7
/// against the paper's 9.9) as a calibration target and names the orifice law as the first
/// remedy. With it the twin met every acceptance check of the twin issue with the spec's
/// other defaults unchanged: the open-loop bifurcation stays at 155 / 225 N (paper 160 / 220),
/// the all-sensor IPC rises from 6.8 to 7.5, the load-cell IPC becomes the paper's 0.0037 and
/// the logistic-map embedding's return-map error falls from 0.17 to 0.13. `paper-v1` keeps
/// it, and so does `paper-v2` (see [`super::sets`]: the rate-limited law was tried there and
/// left off).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum ValveLaw {
    /// Spec Eq. 5: ṗ = (u − p)/τ±, integrated exactly.
    Linear,
    /// Orifice law (spec 1.5): ṗ = (u − p)/τ± · √(p_ref/(|u − p| + p_floor)): flow through
    /// the valve grows with the square root of the pressure difference (p_ref = 0.2 MPa,
    /// p_floor = 0.005 MPa in the spec). The law of `paper-v1`.
    #[default]
    Orifice,
    /// A proportional pressure regulator whose valve saturates: ṗ = clamp((u − p)/τ±,
    /// −S₋, S₊). Small errors settle with the lag τ± (spec Eq. 5); a large step is
    /// flow-limited, so the pressure ramps at the valve's largest filling (S₊) or exhausting
    /// (S₋) rate and the end of a step still remembers the previous command, the way the
    /// paper's Table 1 pressure column does (P₁(u_{n−1}) = 0.089 with a cubic
    /// P₂(u_n)P₁(u_{n−1}) = 0.036). No named set uses it yet: with it the logistic
    /// embedding's return-map NRMSE is 0.207 at seed 7, above its acceptance bound 0.15.
    RateLimited,
}

/// Every parameter of the PAM twin. Defaults are the spec's Appendix; the tag of each value
/// ([P] paper, [P*] corrected, [A] assumption) is in its doc comment.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct PamParams {
    // ---- Mechanics, spec Eq. 2-4 (paper Eq. 18), SI units ----
    /// A of Eq. 18: stiffness over mass, s⁻² [P].
    pub stiffness_a_per_s2: f64,
    /// B of Eq. 18: viscous damping over mass, s⁻¹ [P].
    pub damping_b_per_s: f64,
    /// C of Eq. 18: Coulomb friction over mass, m s⁻² [P].
    pub coulomb_c_m_per_s2: f64,
    /// D of Eq. 18: inverse effective mass, kg⁻¹ [P].
    pub inverse_mass_d_per_kg: f64,
    /// v_s of spec Eq. 4: creep velocity of the smoothed sign, m s⁻¹ [A].
    pub creep_velocity_m_per_s: f64,
    /// l_n: rest length of the spring, mm [A] (window-position knob, spec 1.9).
    pub rest_length_mm: f64,

    // ---- Schulte force, spec Eq. 1 ----
    /// l₀: equilibrium length of the muscle, mm [P].
    pub equilibrium_length_mm: f64,
    /// θ₀: braid angle at equilibrium, rad [P].
    pub braid_angle_rad: f64,
    /// D₀: inner diameter, mm [P*].
    pub inner_diameter_mm: f64,
    /// η_F: force efficiency of the Schulte model [A] (window-width knob, spec 1.9).
    pub force_efficiency: f64,

    // ---- Valve, spec Eq. 5 ----
    /// Valve law.
    pub valve: ValveLaw,
    /// τ₊: filling time constant (u > p), s [A].
    pub fill_tau_s: f64,
    /// τ₋: exhausting time constant (u ≤ p), s [A].
    pub exhaust_tau_s: f64,
    /// p_ref of the orifice law, MPa [A] (spec 1.5: 0.2).
    pub orifice_reference_mpa: f64,
    /// p_floor of the orifice law: keeps its rate finite at u = p, MPa [A] (spec 1.5: 0.005).
    pub orifice_floor_mpa: f64,
    /// S₊: largest filling rate of the rate-limited valve, MPa s⁻¹ [A].
    pub fill_rate_limit_mpa_per_s: f64,
    /// S₋: largest exhausting rate of the rate-limited valve, MPa s⁻¹ [A].
    pub exhaust_rate_limit_mpa_per_s: f64,

    // ---- External load, spec Eq. 6 ----
    /// σ_ξ: stationary standard deviation of the load fluctuation, N [A].
    pub load_fluctuation_sigma_n: f64,
    /// τ_ξ: correlation time of the load fluctuation, s [A].
    pub load_fluctuation_tau_s: f64,

    // ---- Sensors, spec Eq. 7-9 ----
    /// σ_p: pressure sensor noise, MPa [A].
    pub pressure_noise_mpa: f64,
    /// τ_ls: delay of the laser length sensor, s [A].
    pub length_delay_s: f64,
    /// Δ_l: offset of the length sensor, mm [A].
    pub length_offset_mm: f64,
    /// σ_l: length sensor noise, mm [A].
    pub length_noise_mm: f64,
    /// κ_F: pressure cross-talk of the load cell, N MPa⁻¹ [A].
    pub load_cell_pressure_gain_n_per_mpa: f64,
    /// Reference pressure of the load cell cross-talk, MPa [A].
    pub load_cell_reference_pressure_mpa: f64,
    /// σ_L: load cell noise, N [A].
    pub load_cell_noise_n: f64,

    // ---- Thickness and resistance, spec Eq. 10-14 ----
    /// Slope of the outer diameter against length (paper Eq. 12), mm per mm [P*].
    pub outer_diameter_slope: f64,
    /// Intercept of the outer diameter (paper Eq. 12), mm [P*].
    pub outer_diameter_intercept_mm: f64,
    /// r₀: inner radius at equilibrium, mm [P].
    pub inner_radius_mm: f64,
    /// Thickness slope at l₀ on the extension side, mm per mm; κ_e = slope / d₀ (spec Eq. 12) [A].
    pub extension_thickness_slope: f64,
    /// R_ref: resistance of the relaxed wall, Ω [A].
    pub resistance_ref_ohm: f64,
    /// γ: gain of the fast thickness on resistance [A].
    pub resistance_fast_gain: f64,
    /// γ_s: gain of the slow thickness on resistance [A].
    pub resistance_slow_gain: f64,
    /// k_p: radial wall compression by inner pressure, mm MPa⁻¹ [A].
    pub wall_compression_mm_per_mpa: f64,
    /// τ_R: fast thickness relaxation time, s [A].
    pub thickness_fast_tau_s: f64,
    /// τ_s: slow thickness relaxation time, s [A].
    pub thickness_slow_tau_s: f64,
    /// σ_R: resistance noise (white, per sample), Ω [A].
    pub resistance_noise_ohm: f64,
    /// σ_D: stationary standard deviation of the slow drift of the resistance reading, Ω [A].
    /// Filled rubber's resistivity drifts with temperature and slow relaxation of its carbon
    /// network (Yamaguchi–Busfield–Thomas 2003; the paper's Fig. S4 studies temperature). 0
    /// turns it off (paper-v1).
    pub resistance_drift_sigma_ohm: f64,
    /// τ_D: correlation time of the resistance drift (an Ornstein–Uhlenbeck process), s [A].
    pub resistance_drift_tau_s: f64,

    // ---- Time grid, spec 1.1 and 1.8 ----
    /// Integration step, s [A].
    pub dt_s: f64,
    /// τ: input interval (one reservoir step), s [P].
    pub tau_s: f64,
    /// L: sub-samples per step [P].
    pub subsamples: usize,

    // ---- Rig limits (safety lives in the rig) ----
    /// Lowest pressure the rig accepts; commands below are clamped, MPa.
    pub pressure_min_mpa: f64,
    /// Highest pressure the rig accepts; commands above are clamped, MPa.
    pub pressure_max_mpa: f64,
    /// Lowest settable external load, N.
    pub load_min_n: f64,
    /// Highest settable external load, N.
    pub load_max_n: f64,

    // ---- Initialisation, spec 1.8 ----
    /// Pressure held while settling, MPa [A].
    pub initial_pressure_mpa: f64,
    /// External load F₀ at start, N [A].
    pub initial_load_n: f64,
    /// Settling time at the initial pressure before the first step, s [A].
    pub settle_s: f64,
    /// Draw the load fluctuation and the sensor noises. Off gives a deterministic muscle.
    pub noise: bool,
}

impl Default for PamParams {
    /// The default parameter set, `paper-v2` ([`super::sets`]).
    fn default() -> Self {
        super::sets::paper_v2()
    }
}

/// Most integration sub-steps one step of τ may take (τ/dt). A step is integrated in one go
/// while the rig answers nothing else (a lockstep command, a realtime boundary, a reset), so
/// it must stay short: 10⁶ sub-steps take ~40 ms at the twin's ~24 M sub-steps/s (τ = 100 s
/// at dt = 1e-4 s, a thousand times the paper's τ).
pub const MAX_SUBSTEPS_PER_STEP: f64 = 1e6;
/// Most sub-steps of the settling run at creation and at every reset (settle_s/dt):
/// 10⁷, ~0.4 s (1000 s of settling at dt = 1e-4 s; the spec settles for 2 s).
pub const MAX_SETTLE_SUBSTEPS: f64 = 1e7;
/// Most sub-samples per step L: each step sends L × 4 readings (the paper uses 5).
pub const MAX_SUBSAMPLES: usize = 1000;
/// Most sub-steps of the laser's delay line (length_delay_s/dt): its ring buffer holds one
/// value per sub-step (10⁶ values, 8 MB; the spec's delay is 10 sub-steps).
pub const MAX_DELAY_SUBSTEPS: f64 = 1e6;

impl PamParams {
    /// Reads parameters from a JSON file: an object of parameter names and values, laid
    /// over a named set. The set is the file's `"base"` (e.g. `{"base": "paper-v1", "noise":
    /// false}`), or the default set ([`super::sets::DEFAULT_SET`]); omitted fields keep the
    /// set's values, unknown names are refused.
    pub fn from_json_file(path: &Path) -> Result<Self, PamError> {
        let text = std::fs::read_to_string(path).map_err(|e| PamError::ParamsFile {
            path: path.display().to_string(),
            reason: e.to_string(),
        })?;
        Self::from_json_str(&text).map_err(|e| match e {
            PamError::ParamsFile { reason, .. } => PamError::ParamsFile {
                path: path.display().to_string(),
                reason,
            },
            other => other,
        })
    }

    /// [`Self::from_json_file`] of a JSON text (errors name the path `<json>`).
    pub fn from_json_str(text: &str) -> Result<Self, PamError> {
        let file_error = |reason: String| PamError::ParamsFile {
            path: "<json>".into(),
            reason,
        };
        let value: serde_json::Value = serde_json::from_str(text).map_err(|e| file_error(e.to_string()))?;
        let serde_json::Value::Object(mut fields) = value else {
            // serde would read a JSON array positionally, field by field: not what anyone means.
            return Err(file_error(
                "expected a JSON object of parameter names and values, e.g. {\"tau_s\": 0.1}".into(),
            ));
        };
        let base = match fields.remove("base") {
            None => super::sets::DEFAULT_SET.to_string(),
            Some(serde_json::Value::String(name)) => name,
            Some(other) => {
                return Err(file_error(format!(
                    "`base` names a parameter set ({}), got {other}",
                    super::sets::names().join(", ")
                )))
            }
        };
        let base_params = super::sets::named(&base).ok_or_else(|| {
            file_error(format!(
                "`base`: no parameter set `{base}`; known: {}",
                super::sets::names().join(", ")
            ))
        })?;
        let mut merged = match serde_json::to_value(&base_params) {
            Ok(serde_json::Value::Object(map)) => map,
            _ => return Err(file_error("the base set does not serialise to an object".into())),
        };
        merged.extend(fields);
        let params: Self =
            serde_json::from_value(serde_json::Value::Object(merged)).map_err(|e| file_error(e.to_string()))?;
        params.check()?;
        Ok(params)
    }

    /// Parameters from `spec`: a named set (`paper-v1`, `paper-v2`, ...) or a JSON file
    /// ([`Self::from_json_file`]). A name wins over a file of the same name; write
    /// `./paper-v1` for the file.
    pub fn load(spec: &str) -> Result<Self, PamError> {
        match super::sets::named(spec) {
            Some(p) => Ok(p),
            None => Self::from_json_file(Path::new(spec)),
        }
    }

    /// Integration sub-steps per sub-sample interval δ = τ/L.
    pub fn substeps_per_subsample(&self) -> usize {
        (self.tau_s / (self.subsamples as f64 * self.dt_s)).round() as usize
    }

    /// Validates every value once; the twin only accepts checked parameters.
    pub fn check(&self) -> Result<(), PamError> {
        let bad = |field: &str, why: &str| {
            Err(PamError::InvalidParam {
                field: field.to_string(),
                reason: why.to_string(),
            })
        };
        let positive: [(&str, f64); 22] = [
            ("stiffness_a_per_s2", self.stiffness_a_per_s2),
            ("inverse_mass_d_per_kg", self.inverse_mass_d_per_kg),
            ("creep_velocity_m_per_s", self.creep_velocity_m_per_s),
            ("rest_length_mm", self.rest_length_mm),
            ("equilibrium_length_mm", self.equilibrium_length_mm),
            ("braid_angle_rad", self.braid_angle_rad),
            ("inner_diameter_mm", self.inner_diameter_mm),
            ("force_efficiency", self.force_efficiency),
            ("fill_tau_s", self.fill_tau_s),
            ("exhaust_tau_s", self.exhaust_tau_s),
            ("orifice_reference_mpa", self.orifice_reference_mpa),
            ("orifice_floor_mpa", self.orifice_floor_mpa),
            ("fill_rate_limit_mpa_per_s", self.fill_rate_limit_mpa_per_s),
            ("exhaust_rate_limit_mpa_per_s", self.exhaust_rate_limit_mpa_per_s),
            ("resistance_drift_tau_s", self.resistance_drift_tau_s),
            ("load_fluctuation_tau_s", self.load_fluctuation_tau_s),
            ("inner_radius_mm", self.inner_radius_mm),
            ("resistance_ref_ohm", self.resistance_ref_ohm),
            ("thickness_fast_tau_s", self.thickness_fast_tau_s),
            ("thickness_slow_tau_s", self.thickness_slow_tau_s),
            ("dt_s", self.dt_s),
            ("tau_s", self.tau_s),
        ];
        for (name, value) in positive {
            if !value.is_finite() || value <= 0.0 {
                return bad(name, &format!("must be a finite number > 0, got {value}"));
            }
        }
        let non_negative: [(&str, f64); 13] = [
            ("damping_b_per_s", self.damping_b_per_s),
            ("coulomb_c_m_per_s2", self.coulomb_c_m_per_s2),
            ("load_fluctuation_sigma_n", self.load_fluctuation_sigma_n),
            ("pressure_noise_mpa", self.pressure_noise_mpa),
            ("length_delay_s", self.length_delay_s),
            ("length_noise_mm", self.length_noise_mm),
            ("load_cell_noise_n", self.load_cell_noise_n),
            ("resistance_noise_ohm", self.resistance_noise_ohm),
            ("resistance_drift_sigma_ohm", self.resistance_drift_sigma_ohm),
            ("pressure_min_mpa", self.pressure_min_mpa),
            ("load_min_n", self.load_min_n),
            ("initial_pressure_mpa", self.initial_pressure_mpa),
            ("settle_s", self.settle_s),
        ];
        for (name, value) in non_negative {
            if !value.is_finite() || value < 0.0 {
                return bad(name, &format!("must be a finite number >= 0, got {value}"));
            }
        }
        let finite: [(&str, f64); 10] = [
            ("length_offset_mm", self.length_offset_mm),
            (
                "load_cell_pressure_gain_n_per_mpa",
                self.load_cell_pressure_gain_n_per_mpa,
            ),
            (
                "load_cell_reference_pressure_mpa",
                self.load_cell_reference_pressure_mpa,
            ),
            ("outer_diameter_slope", self.outer_diameter_slope),
            ("outer_diameter_intercept_mm", self.outer_diameter_intercept_mm),
            ("extension_thickness_slope", self.extension_thickness_slope),
            ("resistance_fast_gain", self.resistance_fast_gain),
            ("resistance_slow_gain", self.resistance_slow_gain),
            ("wall_compression_mm_per_mpa", self.wall_compression_mm_per_mpa),
            ("initial_load_n", self.initial_load_n),
        ];
        for (name, value) in finite {
            if !value.is_finite() {
                return bad(name, &format!("must be finite, got {value}"));
            }
        }
        if self.subsamples == 0 {
            return bad("subsamples", "L must be at least 1");
        }
        if self.dt_s > 1e-3 {
            return bad(
                "dt_s",
                "must be at most 1e-3 s (RK4 stability limit is 1.3 ms, spec 1.8)",
            );
        }
        if self.subsamples > MAX_SUBSAMPLES {
            return bad(
                "subsamples",
                &format!("L must be at most {MAX_SUBSAMPLES}, got {}", self.subsamples),
            );
        }
        let substeps = self.tau_s / self.dt_s;
        if substeps > MAX_SUBSTEPS_PER_STEP {
            return bad(
                "tau_s",
                &format!(
                    "tau_s / dt_s = {substeps:.3e} sub-steps per step is more than the {MAX_SUBSTEPS_PER_STEP:e} allowed (tau_s at most {} s at this dt_s)",
                    MAX_SUBSTEPS_PER_STEP * self.dt_s
                ),
            );
        }
        if self.settle_s / self.dt_s > MAX_SETTLE_SUBSTEPS {
            return bad(
                "settle_s",
                &format!(
                    "settle_s / dt_s is more than the {MAX_SETTLE_SUBSTEPS:e} sub-steps allowed (settle_s at most {} s at this dt_s)",
                    MAX_SETTLE_SUBSTEPS * self.dt_s
                ),
            );
        }
        if self.length_delay_s / self.dt_s > MAX_DELAY_SUBSTEPS {
            return bad(
                "length_delay_s",
                &format!("length_delay_s / dt_s is more than the {MAX_DELAY_SUBSTEPS:e} sub-steps allowed"),
            );
        }
        let per_sub = self.tau_s / (self.subsamples as f64 * self.dt_s);
        if per_sub < 1.0 || (per_sub - per_sub.round()).abs() > 1e-6 {
            return bad(
                "tau_s",
                &format!(
                    "tau_s / subsamples ({} s) must be a whole multiple of dt_s ({} s)",
                    self.tau_s / self.subsamples as f64,
                    self.dt_s
                ),
            );
        }
        if !(self.pressure_max_mpa.is_finite() && self.pressure_max_mpa > self.pressure_min_mpa) {
            return bad("pressure_max_mpa", "must be finite and above pressure_min_mpa");
        }
        if !(self.load_max_n.is_finite() && self.load_max_n > self.load_min_n) {
            return bad("load_max_n", "must be finite and above load_min_n");
        }
        if self.initial_load_n < self.load_min_n || self.initial_load_n > self.load_max_n {
            return bad("initial_load_n", "must lie within [load_min_n, load_max_n]");
        }
        if self.initial_pressure_mpa < self.pressure_min_mpa || self.initial_pressure_mpa > self.pressure_max_mpa {
            return bad(
                "initial_pressure_mpa",
                &format!(
                    "must lie within [pressure_min_mpa, pressure_max_mpa] = [{}, {}], got {}",
                    self.pressure_min_mpa, self.pressure_max_mpa, self.initial_pressure_mpa
                ),
            );
        }
        if self.braid_angle_rad >= std::f64::consts::FRAC_PI_2 {
            return bad(
                "braid_angle_rad",
                &format!(
                    "a braid angle is below π/2 rad (the paper's muscle: π/6), got {}",
                    self.braid_angle_rad
                ),
            );
        }
        let r0 = self.outer_radius_mm(self.equilibrium_length_mm);
        if r0 <= self.inner_radius_mm {
            return bad(
                "outer_diameter_intercept_mm",
                "the outer radius at l0 must exceed inner_radius_mm (the wall needs a thickness)",
            );
        }
        Ok(())
    }

    /// R(l) = (slope·l + intercept)/2, the outer radius in mm (spec Eq. 10, paper Eq. 12).
    pub fn outer_radius_mm(&self, length_mm: f64) -> f64 {
        (self.outer_diameter_slope * length_mm + self.outer_diameter_intercept_mm) / 2.0
    }
}
