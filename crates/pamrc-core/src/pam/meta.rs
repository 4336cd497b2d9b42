//! Metadata of the twin's numeric parameters: unit, provenance tag, and the bounds a
//! calibration may move each within; access by name (`pamrc calibrate --fit NAME,...`).
//!
//! The bounds are physically plausible ranges for a McKibben muscle of the paper's size and
//! its bench, not fitted values; a calibration that ends at a bound says so.

use super::params::PamParams;
use super::PamError;

/// Where a parameter's value comes from (spec "provenance tags").
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
pub enum Tag {
    /// Stated in the paper.
    Paper,
    /// Stated in the paper, corrected (typo or units).
    PaperCorrected,
    /// A reconstructed assumption: what a calibration is for.
    Assumed,
    /// A setting of the run (time grid, limits, initial state), not physics.
    Setting,
}

/// Metadata of one numeric parameter.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct ParamInfo {
    /// Field name, as in the JSON file.
    pub name: &'static str,
    /// Unit.
    pub unit: &'static str,
    /// Provenance.
    pub tag: Tag,
    /// Lowest value a calibration may reach.
    pub lower: f64,
    /// Highest value a calibration may reach.
    pub upper: f64,
}

impl ParamInfo {
    /// Whether a calibration may fit it (settings may not).
    pub fn fittable(&self) -> bool {
        self.tag != Tag::Setting
    }

    /// Whether the calibration moves it on a log scale (positive, spanning over a decade).
    pub fn log_scale(&self) -> bool {
        self.lower > 0.0 && self.upper / self.lower > 10.0
    }
}

const fn info(name: &'static str, unit: &'static str, tag: Tag, lower: f64, upper: f64) -> ParamInfo {
    ParamInfo {
        name,
        unit,
        tag,
        lower,
        upper,
    }
}

use Tag::{Assumed as A, Paper as P, PaperCorrected as PC, Setting as S};

/// Every numeric (f64) parameter, in field order.
pub const PARAMS: [ParamInfo; 47] = [
    info("stiffness_a_per_s2", "s^-2", P, 1000.0, 40_000.0),
    info("damping_b_per_s", "s^-1", P, 0.0, 500.0),
    info("coulomb_c_m_per_s2", "m s^-2", P, 0.0, 50.0),
    info("inverse_mass_d_per_kg", "kg^-1", P, 0.1, 5.0),
    info("creep_velocity_m_per_s", "m s^-1", A, 1e-4, 0.1),
    info("rest_length_mm", "mm", A, 80.0, 108.0),
    info("equilibrium_length_mm", "mm", P, 90.0, 130.0),
    info("braid_angle_rad", "rad", P, 0.3, 0.8),
    info("inner_diameter_mm", "mm", PC, 5.0, 15.0),
    info("force_efficiency", "1", A, 0.3, 1.2),
    info("fill_tau_s", "s", A, 0.002, 0.5),
    info("exhaust_tau_s", "s", A, 0.002, 0.5),
    info("orifice_reference_mpa", "MPa", A, 0.01, 1.0),
    info("orifice_floor_mpa", "MPa", A, 1e-4, 0.1),
    info("fill_rate_limit_mpa_per_s", "MPa s^-1", A, 0.2, 50.0),
    info("exhaust_rate_limit_mpa_per_s", "MPa s^-1", A, 0.2, 50.0),
    info("load_fluctuation_sigma_n", "N", A, 0.0, 20.0),
    info("load_fluctuation_tau_s", "s", A, 0.01, 10.0),
    info("pressure_noise_mpa", "MPa", A, 0.0, 0.03),
    info("length_delay_s", "s", A, 0.0, 0.05),
    info("length_offset_mm", "mm", A, -10.0, 10.0),
    info("length_noise_mm", "mm", A, 0.0, 0.5),
    info("load_cell_pressure_gain_n_per_mpa", "N MPa^-1", A, -20.0, 20.0),
    info("load_cell_reference_pressure_mpa", "MPa", A, 0.0, 0.6),
    info("load_cell_noise_n", "N", A, 0.0, 10.0),
    info("outer_diameter_slope", "mm/mm", PC, -1.0, 0.0),
    info("outer_diameter_intercept_mm", "mm", PC, 20.0, 80.0),
    info("inner_radius_mm", "mm", P, 2.0, 8.0),
    info("extension_thickness_slope", "mm/mm", A, 0.01, 1.0),
    info("resistance_ref_ohm", "ohm", A, 10.0, 2000.0),
    info("resistance_fast_gain", "1", A, 0.0, 5.0),
    info("resistance_slow_gain", "1", A, 0.0, 3.0),
    info("wall_compression_mm_per_mpa", "mm MPa^-1", A, 0.0, 2.0),
    info("thickness_fast_tau_s", "s", A, 1e-3, 0.2),
    info("thickness_slow_tau_s", "s", A, 0.02, 5.0),
    info("resistance_noise_ohm", "ohm", A, 0.0, 2.0),
    info("resistance_drift_sigma_ohm", "ohm", A, 0.0, 5.0),
    info("resistance_drift_tau_s", "s", A, 0.5, 100.0),
    info("dt_s", "s", S, 1e-6, 1e-3),
    info("tau_s", "s", S, 1e-3, 10.0),
    info("pressure_min_mpa", "MPa", S, 0.0, 1.0),
    info("pressure_max_mpa", "MPa", S, 0.0, 1.0),
    info("load_min_n", "N", S, 0.0, 1000.0),
    info("load_max_n", "N", S, 0.0, 1000.0),
    info("initial_pressure_mpa", "MPa", S, 0.0, 1.0),
    info("initial_load_n", "N", S, 0.0, 1000.0),
    info("settle_s", "s", S, 0.0, 100.0),
];

/// Metadata of the numeric parameter `name`.
pub fn param_info(name: &str) -> Option<&'static ParamInfo> {
    PARAMS.iter().find(|p| p.name == name)
}

fn unknown(name: &str) -> PamError {
    let mut near: Vec<&str> = PARAMS
        .iter()
        .map(|p| p.name)
        .filter(|n| n.split('_').next() == name.split('_').next())
        .collect();
    if near.is_empty() {
        near = PARAMS.iter().filter(|p| p.fittable()).map(|p| p.name).collect();
    }
    PamError::InvalidParam {
        field: name.to_string(),
        reason: format!("no numeric parameter of that name; e.g. {}", near.join(", ")),
    }
}

impl PamParams {
    /// The numeric parameter `name`.
    pub fn get(&self, name: &str) -> Result<f64, PamError> {
        param_info(name).ok_or_else(|| unknown(name))?;
        serde_json::to_value(self)
            .ok()
            .and_then(|v| v.get(name).and_then(serde_json::Value::as_f64))
            .ok_or_else(|| unknown(name))
    }

    /// Sets the numeric parameter `name` (not checked: call [`PamParams::check`] after).
    pub fn set(&mut self, name: &str, value: f64) -> Result<(), PamError> {
        param_info(name).ok_or_else(|| unknown(name))?;
        let mut v = serde_json::to_value(&*self).map_err(|e| PamError::InvalidParam {
            field: name.into(),
            reason: e.to_string(),
        })?;
        let slot = v.get_mut(name).ok_or_else(|| unknown(name))?;
        *slot = serde_json::Value::from(value);
        *self = serde_json::from_value(v).map_err(|e| PamError::InvalidParam {
            field: name.into(),
            reason: format!("{value} does not fit: {e}"),
        })?;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_numeric_field_has_metadata_in_field_order() {
        let v = serde_json::to_value(PamParams::default()).unwrap();
        let numeric: Vec<&str> = v
            .as_object()
            .unwrap()
            .iter()
            .filter(|(_, x)| x.is_f64())
            .map(|(k, _)| k.as_str())
            .collect();
        // Compared as sets: serde_json's map keeps field order only with `preserve_order`.
        let mut a: Vec<&str> = numeric.clone();
        a.sort_unstable();
        let mut b: Vec<&str> = PARAMS.iter().map(|p| p.name).collect();
        b.sort_unstable();
        assert_eq!(a, b);
        for p in PARAMS {
            assert!(p.lower <= p.upper, "{}", p.name);
        }
    }

    #[test]
    fn defaults_lie_within_their_bounds() {
        for set in super::super::sets::SETS {
            let params = (set.params)();
            for p in PARAMS.iter().filter(|p| p.fittable()) {
                let x = params.get(p.name).unwrap();
                assert!(
                    (p.lower..=p.upper).contains(&x),
                    "{}: {} = {x} outside [{}, {}]",
                    set.name,
                    p.name,
                    p.lower,
                    p.upper
                );
            }
        }
    }

    #[test]
    fn get_and_set_by_name() {
        let mut p = PamParams::default();
        p.set("fill_tau_s", 0.05).unwrap();
        assert_eq!(p.fill_tau_s, 0.05);
        assert_eq!(p.get("fill_tau_s").unwrap(), 0.05);
        let e = p.set("fill_tau", 0.05).unwrap_err().to_string();
        assert!(e.contains("fill_tau_s"), "{e}");
        assert!(p.get("noise").is_err(), "booleans are not numeric parameters");
    }
}
