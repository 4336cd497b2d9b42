//! The fitted parameters as unbounded coordinates for the optimiser.
//!
//! Each parameter θ with bounds [lo, hi] from its metadata ([`pamrc_core::pam::meta`]) is
//! first placed in the unit interval, s = (w(θ) − w(lo))/(w(hi) − w(lo)) with w = ln for
//! parameters spanning over a decade and w = id otherwise, then mapped to z = logit(s). Any z
//! is a valid parameter, the optimiser needs no constraints, and the bounds are never passed.

use pamrc_core::pam::meta::{self, ParamInfo};
use pamrc_core::pam::PamParams;

use super::CalibrateError;

/// Distance of s from 0 and 1 a start is held at, so its logit is finite.
pub const EDGE: f64 = 1e-6;

/// The fitted parameters.
#[derive(Debug, Clone, PartialEq)]
pub struct FitSpace {
    infos: Vec<&'static ParamInfo>,
}

impl FitSpace {
    /// A space of the named parameters (numeric, fittable, each once).
    pub fn new<S: AsRef<str>>(names: &[S]) -> Result<Self, CalibrateError> {
        if names.is_empty() {
            return Err(CalibrateError::Settings(
                "no parameters to fit: name them with --fit, e.g. --fit fill_tau_s,exhaust_tau_s".into(),
            ));
        }
        let mut infos: Vec<&'static ParamInfo> = Vec::new();
        for name in names {
            let name = name.as_ref().trim();
            let info = meta::param_info(name).ok_or_else(|| {
                CalibrateError::Settings(format!(
                    "`{name}` is not a numeric twin parameter; `pamrc params` lists them"
                ))
            })?;
            if !info.fittable() {
                return Err(CalibrateError::Settings(format!(
                    "`{name}` is a setting of the run ({}), not a physical parameter to fit",
                    info.unit
                )));
            }
            if infos.iter().any(|i| i.name == info.name) {
                return Err(CalibrateError::Settings(format!("`{name}` is named twice in --fit")));
            }
            infos.push(info);
        }
        Ok(Self { infos })
    }

    /// Number of fitted parameters.
    pub fn dim(&self) -> usize {
        self.infos.len()
    }

    /// Names of the fitted parameters, in order.
    pub fn names(&self) -> Vec<&'static str> {
        self.infos.iter().map(|i| i.name).collect()
    }

    /// Metadata of the fitted parameters, in order.
    pub fn infos(&self) -> &[&'static ParamInfo] {
        &self.infos
    }

    fn warp(info: &ParamInfo, x: f64) -> f64 {
        if info.log_scale() {
            x.ln()
        } else {
            x
        }
    }

    fn unwarp(info: &ParamInfo, w: f64) -> f64 {
        if info.log_scale() {
            w.exp()
        } else {
            w
        }
    }

    /// Position of each fitted parameter of `params` within its bounds, in [0, 1].
    pub fn unit(&self, params: &PamParams) -> Result<Vec<f64>, CalibrateError> {
        self.infos
            .iter()
            .map(|i| {
                let x = params.get(i.name)?;
                if !(i.lower..=i.upper).contains(&x) {
                    return Err(CalibrateError::Settings(format!(
                        "{} = {x} lies outside its calibration bounds [{}, {}] {}",
                        i.name, i.lower, i.upper, i.unit
                    )));
                }
                let (lo, hi) = (Self::warp(i, i.lower), Self::warp(i, i.upper));
                Ok(((Self::warp(i, x) - lo) / (hi - lo)).clamp(0.0, 1.0))
            })
            .collect()
    }

    /// The optimiser's coordinates of `params`.
    pub fn coordinates(&self, params: &PamParams) -> Result<Vec<f64>, CalibrateError> {
        Ok(self
            .unit(params)?
            .into_iter()
            .map(|s| logit(s.clamp(EDGE, 1.0 - EDGE)))
            .collect())
    }

    /// Values of the fitted parameters at unit positions `s`.
    pub fn values_at_unit(&self, s: &[f64]) -> Vec<f64> {
        self.infos
            .iter()
            .zip(s)
            .map(|(i, &s)| {
                let (lo, hi) = (Self::warp(i, i.lower), Self::warp(i, i.upper));
                Self::unwarp(i, lo + s.clamp(0.0, 1.0) * (hi - lo)).clamp(i.lower, i.upper)
            })
            .collect()
    }

    /// `base` with the fitted parameters at coordinates `z` (checked).
    pub fn params_at(&self, base: &PamParams, z: &[f64]) -> Result<PamParams, CalibrateError> {
        let s: Vec<f64> = z.iter().map(|&z| sigmoid(z)).collect();
        self.params_at_unit(base, &s)
    }

    /// `base` with the fitted parameters at unit positions `s` (checked).
    pub fn params_at_unit(&self, base: &PamParams, s: &[f64]) -> Result<PamParams, CalibrateError> {
        let mut p = base.clone();
        for (i, x) in self.infos.iter().zip(self.values_at_unit(s)) {
            p.set(i.name, x)?;
        }
        p.check()?;
        Ok(p)
    }

    /// The fitted parameters of `params` within `margin` (unit scale) of a bound.
    pub fn at_bounds(&self, params: &PamParams, margin: f64) -> Vec<&'static str> {
        match self.unit(params) {
            Ok(s) => self
                .infos
                .iter()
                .zip(s)
                .filter(|(_, s)| *s < margin || *s > 1.0 - margin)
                .map(|(i, _)| i.name)
                .collect(),
            Err(_) => Vec::new(),
        }
    }
}

/// ln(s/(1 − s)).
pub fn logit(s: f64) -> f64 {
    (s / (1.0 - s)).ln()
}

/// 1/(1 + e^{−z}).
pub fn sigmoid(z: f64) -> f64 {
    1.0 / (1.0 + (-z).exp())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn coordinates_round_trip_and_stay_in_bounds() {
        let space = FitSpace::new(&["fill_tau_s", "rest_length_mm", "length_offset_mm"]).unwrap();
        let base = PamParams::default();
        let z = space.coordinates(&base).unwrap();
        let back = space.params_at(&base, &z).unwrap();
        for name in space.names() {
            let (a, b) = (base.get(name).unwrap(), back.get(name).unwrap());
            assert!((a - b).abs() <= 1e-9 * a.abs().max(1.0), "{name}: {a} vs {b}");
        }
        // Any coordinate is a valid parameter within the bounds.
        let far = space.params_at(&base, &[40.0, -40.0, 0.0]).unwrap();
        assert!(far.fill_tau_s <= 0.5 && far.rest_length_mm >= 80.0);
        assert_eq!(space.at_bounds(&far, 1e-3), vec!["fill_tau_s", "rest_length_mm"]);
        // fill_tau_s spans decades: its unit position is logarithmic.
        let s = space.unit(&base).unwrap()[0];
        let expected = ((base.fill_tau_s / 0.002).ln()) / (0.5f64 / 0.002).ln();
        assert!((s - expected).abs() < 1e-12);
    }

    #[test]
    fn bad_names_are_refused() {
        assert!(FitSpace::new::<&str>(&[]).is_err());
        assert!(FitSpace::new(&["tau"])
            .unwrap_err()
            .to_string()
            .contains("not a numeric"));
        assert!(FitSpace::new(&["dt_s"]).unwrap_err().to_string().contains("setting"));
        assert!(FitSpace::new(&["fill_tau_s", "fill_tau_s"])
            .unwrap_err()
            .to_string()
            .contains("twice"));
    }
}
