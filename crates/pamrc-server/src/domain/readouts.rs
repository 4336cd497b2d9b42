//! The readout document (`pamrc.readout.v1`, JSON): a session's trained weights with what
//! is needed to reuse them (rigs, sensors, L, clamp), as `Readouts.GetReadout` returns and
//! `Readouts.PutReadout` takes it, checked against the session it is put on.

use pamrc_core::reservoir::Readout;
use pamrc_proto::v1;

use crate::base::error::{ApiError, ApiResult};
use crate::base::limits::clip;

/// The JSON document of a session's readout.
#[derive(serde::Serialize, serde::Deserialize)]
struct ReadoutDoc {
    format: String,
    /// The principal that owns the readout (the session's owner).
    #[serde(default)]
    owner: String,
    readout: Readout,
    rigs: Vec<String>,
    sensors: Vec<String>,
    /// Each rig's sensors, when some rig's differ from `sensors` (per-rig settings).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    rig_sensors: Vec<Vec<String>>,
    subsamples: usize,
    clamp_mpa: [f64; 2],
}

/// Each rig's sensors of a session whose rigs do not all use the session's sensors; empty
/// when they all do.
fn rig_sensors_of(info: &v1::SessionInfo) -> Vec<Vec<String>> {
    if info.rig_settings.iter().all(|r| r.sensors == info.sensors) {
        Vec::new()
    } else {
        info.rig_settings.iter().map(|r| r.sensors.clone()).collect()
    }
}

/// Format tag of readout documents.
pub const READOUT_FORMAT: &str = "pamrc.readout.v1";

/// The readout of a `PutReadout` document for a session on `sensors`, validated.
pub fn readout_from_json(json: &str, sensors: &[String]) -> ApiResult<Readout> {
    readout_for_rigs(json, sensors, &[], None)
}

/// The readout of a `PutReadout` document for a session on `sensors` whose rigs use
/// `rig_sensors` each (empty: every rig the session's `sensors`) and take `subsamples` (L)
/// samples per step (none: not checked), validated.
pub fn readout_for_rigs(
    json: &str,
    sensors: &[String],
    rig_sensors: &[Vec<String>],
    subsamples: Option<usize>,
) -> ApiResult<Readout> {
    let doc: ReadoutDoc = serde_json::from_str(json).map_err(|e| {
        ApiError::InvalidArgument(format!(
            "the readout document is not valid JSON of {READOUT_FORMAT}: {e}"
        ))
    })?;
    if doc.format != READOUT_FORMAT {
        return Err(ApiError::InvalidArgument(format!(
            "readout format `{}` is not {READOUT_FORMAT}",
            clip(&doc.format)
        )));
    }
    if doc.sensors != sensors {
        return Err(ApiError::InvalidArgument(format!(
            "the readout was trained on sensors {} but the session uses {:?}",
            clip(&format!("{:?}", doc.sensors)),
            sensors
        )));
    }
    if doc.rig_sensors != rig_sensors {
        return Err(ApiError::InvalidArgument(format!(
            "the readout was trained on per-rig sensors {} but the session's rigs use {:?}",
            clip(&format!("{:?}", doc.rig_sensors)),
            rig_sensors
        )));
    }
    if let Some(l) = subsamples.filter(|l| *l != doc.subsamples) {
        return Err(ApiError::InvalidArgument(format!(
            "the readout was trained with L = {} subsamples per step but the session's rigs take L = {l}: train it on a session like this one",
            doc.subsamples
        )));
    }
    let ro = Readout::from_weights(doc.readout.dim, doc.readout.weights.clone(), doc.readout.bias.clone())?;
    Ok(Readout {
        lambda: doc.readout.lambda,
        n_train: doc.readout.n_train,
        ..ro
    })
}

/// The JSON document of `readout`, the readout of session `info` whose rigs take `subsamples`
/// sub-samples per step (L).
pub fn document_json(info: &v1::SessionInfo, subsamples: usize, readout: &Readout) -> ApiResult<String> {
    let doc = ReadoutDoc {
        format: READOUT_FORMAT.into(),
        owner: info.owner.clone(),
        rigs: info.rig_ids.clone(),
        sensors: info.sensors.clone(),
        rig_sensors: rig_sensors_of(info),
        subsamples,
        clamp_mpa: [info.clamp_min_mpa, info.clamp_max_mpa],
        readout: readout.clone(),
    };
    serde_json::to_string_pretty(&doc).map_err(|e| ApiError::Internal(format!("writing the readout document: {e}")))
}

/// The readout of a `PutReadout` document for session `info`, whose rigs take `subsamples`
/// (L) samples per step, validated against it.
pub fn readout_for_session(json: &str, info: &v1::SessionInfo, subsamples: usize) -> ApiResult<Readout> {
    readout_for_rigs(json, &info.sensors, &rig_sensors_of(info), Some(subsamples))
}
