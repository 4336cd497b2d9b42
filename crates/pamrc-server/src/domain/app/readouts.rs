//! Readouts: the document of a session's readout (for those who may see it), putting one
//! on a session (checked against it), sharing it.

use super::{Acting, App};
use crate::base::error::{ApiError, ApiResult};
use crate::base::model::{Principal, Visibility};
use crate::domain::{access, readouts};
use pamrc_proto::v1;

impl App {
    /// The readout document of session `id`, if `p` may see it (`Readouts.GetReadout`):
    /// the current readout, or the kept snapshot `version`.
    pub async fn readout_document(
        &self,
        p: &Principal,
        id: &str,
        version: Option<u64>,
    ) -> ApiResult<v1::ReadoutDocument> {
        let info = self.sessions.info(id)?;
        let visibility = self.access.readout(id);
        if !access::may_see(p, &info.owner, visibility) {
            return Err(access::private_to(
                &format!("the readout of session {id}"),
                &info.owner,
                p,
            ));
        }
        let infos = self.sessions.rig_infos(id)?;
        let versions = self.sessions.readout(id, version).await?.ok_or_else(|| {
            ApiError::FailedPrecondition(format!(
                "session {id} has no readout yet: collect and train first, or learn one online (a phase's online setting)"
            ))
        })?;
        let readout = &versions.snapshot.readout;
        let json = readouts::document_json(&info, infos.first().map_or(0, |i| i.subsamples), readout)?;
        Ok(v1::ReadoutDocument {
            json,
            state_dim: readout.dim as u32,
            outputs: readout.outputs as u32,
            lambda: readout.lambda,
            owner: info.owner,
            visibility: visibility.to_proto() as i32,
            version: versions.snapshot.version,
            step: versions.snapshot.step,
            kept_versions: versions.kept,
        })
    }

    /// Puts the readout of document `json` on session `id` (`Readouts.PutReadout`).
    /// Ownership is checked before the document is parsed: someone else's session is
    /// refused as such, whatever the document holds.
    pub async fn put_readout(&self, acting: &Acting, id: &str, json: String) -> ApiResult<v1::ReadoutDocument> {
        self.check_owner(id, &acting.name)?;
        let info = self.sessions.info(id)?;
        let subsamples = self.sessions.rig_infos(id)?.first().map_or(0, |i| i.subsamples);
        let ro = readouts::readout_for_session(&json, &info, subsamples)?;
        self.sessions.put_readout(id, &acting.name, ro.clone()).await?;
        // Its version (a put readout is a new one; an online phase may have moved on since).
        let (version, step, kept_versions) = match self.sessions.readout(id, None).await? {
            Some(v) => (v.snapshot.version, v.snapshot.step, v.kept),
            None => (0, 0, Vec::new()),
        };
        Ok(v1::ReadoutDocument {
            version,
            step,
            kept_versions,
            json,
            state_dim: ro.dim as u32,
            outputs: ro.outputs as u32,
            lambda: ro.lambda,
            owner: info.owner,
            visibility: self.access.readout(id).to_proto() as i32,
        })
    }

    /// Shares the readout of session `id` as `v` (`Readouts.SetReadoutVisibility`).
    pub fn set_readout_visibility(&self, acting: &Acting, id: &str, v: Visibility) -> ApiResult<Visibility> {
        self.check_owner(id, &acting.name)?;
        self.access.set_readout(id, v);
        Ok(v)
    }
}
