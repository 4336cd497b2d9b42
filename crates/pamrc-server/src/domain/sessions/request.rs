//! A CreateSession request, validated: rigs, sensors, clamp, ridge, recording, reset, and
//! the per-rig settings.

use crate::base::error::{ApiError, ApiResult};
use crate::domain::convert;
use crate::domain::rigs::check_reset;
use pamrc_core::reservoir::{Lambda, PAPER_CLAMP_MPA};
use pamrc_core::session::RigSettings;
use pamrc_proto::v1;
use pamrc_rig::RigReset;

/// A validated session request.
#[derive(Debug, Clone, PartialEq)]
pub struct SessionRequest {
    /// Rigs, in state order.
    pub rig_ids: Vec<String>,
    /// Sensors.
    pub sensors: Vec<String>,
    /// Clamp, MPa.
    pub clamp_mpa: [f64; 2],
    /// Ridge setting.
    pub lambda: Lambda,
    /// Record the steps.
    pub record: bool,
    /// Reset the rigs first: seed, τ, load.
    pub reset: Option<RigReset>,
    /// Per rig, in state order (empty: every rig takes the session's sensors and clamp).
    pub per_rig: Vec<RigSettings>,
}

/// A clamp range from its proto fields: both 0 = `default`; finite with min < max.
fn clamp_range(min_mpa: f64, max_mpa: f64, default: [f64; 2], what: &str) -> ApiResult<[f64; 2]> {
    let clamp_mpa = if min_mpa == 0.0 && max_mpa == 0.0 {
        default
    } else {
        [min_mpa, max_mpa]
    };
    let [lo, hi] = clamp_mpa;
    if !(lo.is_finite() && hi.is_finite() && lo < hi) {
        return Err(ApiError::InvalidArgument(format!(
            "{what}clamp range must be finite with min < max, got [{lo}, {hi}]"
        )));
    }
    Ok(clamp_mpa)
}

/// The per-rig settings of a proto request, in `rig_ids` order (empty when it names none).
fn per_rig_settings(r: &v1::CreateSessionRequest) -> ApiResult<Vec<RigSettings>> {
    if r.rig_settings.is_empty() {
        return Ok(Vec::new());
    }
    let mut per_rig = vec![RigSettings::default(); r.rig_ids.len()];
    let mut seen = vec![false; r.rig_ids.len()];
    for s in &r.rig_settings {
        let k = r.rig_ids.iter().position(|id| *id == s.rig_id).ok_or_else(|| {
            ApiError::InvalidArgument(format!(
                "rig_settings names rig `{}`, which is not one of the session's rig_ids; name one of {:?}",
                s.rig_id, r.rig_ids
            ))
        })?;
        if std::mem::replace(&mut seen[k], true) {
            return Err(ApiError::InvalidArgument(format!(
                "rig_settings names rig `{}` twice; give one entry per rig",
                s.rig_id
            )));
        }
        let what = format!("rig_settings of `{}`: ", s.rig_id);
        per_rig[k] = RigSettings {
            sensors: (!s.sensors.is_empty()).then(|| s.sensors.clone()),
            clamp_mpa: (s.clamp_min_mpa != 0.0 || s.clamp_max_mpa != 0.0)
                .then(|| clamp_range(s.clamp_min_mpa, s.clamp_max_mpa, PAPER_CLAMP_MPA, &what))
                .transpose()?,
        };
    }
    Ok(per_rig)
}

/// The sensors of a session that names none: those of the first rig that every rig of
/// the session has, in the first rig's order (for the paper's rigs: pressure, length, load, resistance).
pub fn common_sensors(infos: &[pamrc_core::rig::RigInfo]) -> Vec<String> {
    let Some(first) = infos.first() else {
        return Vec::new();
    };
    first
        .sensors
        .iter()
        .map(|s| s.name.clone())
        .filter(|name| infos.iter().all(|i| i.sensors.iter().any(|s| &s.name == name)))
        .collect()
}

impl SessionRequest {
    /// Validates a proto request.
    pub fn from_proto(r: &v1::CreateSessionRequest) -> ApiResult<Self> {
        if r.rig_ids.is_empty() {
            return Err(ApiError::InvalidArgument(
                "rig_ids is empty: name at least one rig (Rigs.ListRigs)".into(),
            ));
        }
        // Empty: the rigs' own sensors, settled when the rigs are known (`common_sensors`).
        let sensors: Vec<String> = r.sensors.clone();
        let clamp_mpa = clamp_range(r.clamp_min_mpa, r.clamp_max_mpa, PAPER_CLAMP_MPA, "")?;
        // 0 (the proto default) keeps the rig's τ and load; anything else follows the
        // reset rule of `Rigs.ResetRig` (whether or not the rigs are reset).
        let settings = RigReset {
            seed: r.reset_seed.unwrap_or(0),
            tau_s: (r.tau_s != 0.0).then_some(r.tau_s),
            load_n: (r.load_n != 0.0).then_some(r.load_n),
        };
        check_reset(&settings)?;
        let reset = r.reset_seed.map(|_| settings);
        Ok(Self {
            rig_ids: r.rig_ids.clone(),
            sensors,
            clamp_mpa,
            lambda: convert::ridge(r.ridge.as_ref())?,
            record: r.record,
            reset,
            per_rig: per_rig_settings(r)?,
        })
    }
}
