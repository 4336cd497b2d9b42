//! Recordings: who may read one (the same answer on every edge), their list, their
//! analysis (IPC, bifurcation) and export on the job pool with the server's limits and
//! cancellation, sharing and deletion.

use super::{blocking, App};
use crate::base::error::{ApiError, ApiResult};
use crate::base::model::{Principal, Visibility};
use crate::domain::analysis;
use pamrc_proto::v1;

impl App {
    /// Recording `id`, if `p` may read it (NOT_FOUND for an unknown one, PERMISSION_DENIED
    /// for another's private one), with its visibility filled in.
    pub async fn readable_recording(&self, p: &Principal, id: &str) -> ApiResult<v1::RecordingInfo> {
        let (store, rid) = (self.recordings.clone(), id.to_string());
        let mut info = blocking(move || store.describe(&rid)).await?;
        self.access.check_recording(p, &mut info)?;
        Ok(info)
    }

    /// The recordings `p` may read, in the store's order.
    pub async fn recordings_for(&self, p: &Principal) -> ApiResult<Vec<v1::RecordingInfo>> {
        let store = self.recordings.clone();
        let mut all = blocking(move || store.list()).await?;
        all.retain_mut(|info| self.access.check_recording(p, info).is_ok());
        Ok(all)
    }

    /// The bifurcation diagram of a recording `p` may read (`Analysis.Bifurcation`, the
    /// dashboard's diagram): on the job pool as a job of `caller`, within the server's
    /// limits, cancelled when the caller goes away or the server stops.
    pub async fn recording_bifurcation(
        &self,
        p: &Principal,
        caller: &str,
        r: v1::BifurcationRequest,
    ) -> ApiResult<v1::BifurcationResponse> {
        self.readable_recording(p, &r.recording_id).await?;
        let (store, limits) = (self.recordings.clone(), self.limits.clone());
        self.jobs
            .run(caller, "bifurcation analysis", move |cancel| {
                analysis::bifurcation_bounded(&store, &limits, &r, cancel)
            })
            .await
    }

    /// The IPC of a recording `p` may read, or of uploaded states (`Analysis.ComputeIpc`),
    /// on the job pool as a job of `caller`.
    pub async fn ipc(&self, p: &Principal, caller: &str, r: v1::IpcRequest) -> ApiResult<v1::IpcResponse> {
        if let Some(v1::ipc_request::Source::RecordingId(id)) = &r.source {
            self.readable_recording(p, id).await?;
        }
        let (store, limits) = (self.recordings.clone(), self.limits.clone());
        self.jobs
            .run(caller, "IPC", move |cancel| {
                analysis::ipc_bounded(&store, &limits, &r, cancel)
            })
            .await
    }

    /// A recording `p` may read merged into one Parquet file in the data directory's
    /// temporary space (memory independent of its length), written on the job pool as a
    /// job of `caller`; the edges stream it from there.
    pub async fn export_recording(&self, p: &Principal, caller: &str, id: &str) -> ApiResult<tempfile::NamedTempFile> {
        self.readable_recording(p, id).await?;
        let (store, id) = (self.recordings.clone(), id.to_string());
        self.jobs
            .run(caller, "recording export", move |cancel| {
                store.export_to_file(&id, cancel)
            })
            .await
    }

    /// Shares recording `id` as `v` (`Recordings.SetRecordingVisibility`): only its owner
    /// (or an admin) may.
    pub async fn set_recording_visibility(
        &self,
        p: &Principal,
        id: &str,
        v: Visibility,
    ) -> ApiResult<v1::RecordingInfo> {
        // Of a recording `p` may not see, nothing is said but what an unknown id gets.
        let mut info = self.readable_recording(p, id).await?;
        check_owner(p, &info, "shares")?;
        self.access.set_recording(id, v, p.name()).await?;
        info.visibility = v.to_proto() as i32;
        Ok(info)
    }

    /// Deletes finished recording `id` of `p` (an admin's key may delete anyone's). Who may
    /// is settled before anything else is said: of a recording `p` may not see, nothing
    /// (whether it exists, whether it is being written) is told: it is answered as an unknown id.
    pub async fn delete_recording(&self, p: &Principal, id: &str) -> ApiResult<()> {
        let info = self.readable_recording(p, id).await?;
        check_owner(p, &info, "deletes")?;
        if self.sessions.records_into(id) {
            return Err(ApiError::FailedPrecondition(format!(
                "recording {id} is being written by its session; delete the session first (Sessions.DeleteSession)"
            )));
        }
        let (store, id, client, admin) = (
            self.recordings.clone(),
            id.to_string(),
            p.name().to_string(),
            p.overrides_owners(),
        );
        blocking(move || store.delete(&id, &client, admin)).await
    }
}

/// That `p` owns recording `info` (or is an admin): what sharing and deleting it need.
fn check_owner(p: &Principal, info: &v1::RecordingInfo, verb: &str) -> ApiResult<()> {
    let mine = info.owner == p.name() || (info.owner.is_empty() && p.sees_everything());
    if mine || p.overrides_owners() {
        return Ok(());
    }
    Err(ApiError::PermissionDenied(format!(
        "recording {} belongs to `{}`, not {}: only its owner (or an admin) {verb} it",
        info.recording_id,
        info.owner,
        p.describe()
    )))
}
