//! Sessions: create one, convert the phases of a request, stop and delete (announcing an
//! admin's takeover to the owner's streams), expiry notices.

use tokio::sync::broadcast::error::RecvError;

use super::{blocking, Acting, App};
use crate::base::error::{ApiError, ApiResult};
use crate::base::model::Visibility;
use crate::domain::convert;
use crate::domain::sessions::SessionRequest;
use crate::domain::takeover;
use pamrc_core::reservoir::Lambda;
use pamrc_core::session::PhaseSpec;
use pamrc_proto::v1;

/// The phases of a request, converted: each phase and its ridge setting.
pub type Phases = Vec<(PhaseSpec, Option<Lambda>)>;

impl App {
    /// Creates a session of `owner` (`Sessions.CreateSession`, a queue item's session):
    /// `pool:NAME` rig entries become free members of the pool; a rig another principal has
    /// booked for now is refused unless `admin`.
    pub async fn create_session(
        &self,
        owner: String,
        admin: bool,
        r: &v1::CreateSessionRequest,
    ) -> ApiResult<v1::SessionInfo> {
        let visibility = Visibility::from_proto(r.visibility)?;
        let mut r = r.clone();
        r.rig_ids = self.session_rigs(&owner, admin, &r.rig_ids)?;
        let req = SessionRequest::from_proto(&r)?;
        let sessions = self.sessions.clone();
        let info = if req.reset.is_some() {
            // Resetting the rigs integrates their settling run: long work.
            let caller = owner.clone();
            self.jobs
                .run(&caller, "session start (rig reset)", move |_| {
                    sessions.create(&owner, req)
                })
                .await?
        } else {
            blocking(move || sessions.create(&owner, req)).await?
        };
        self.access.set_readout(&info.session_id, visibility);
        if !info.recording_id.is_empty() && visibility != Visibility::Private {
            self.access
                .set_recording(&info.recording_id, visibility, &info.owner)
                .await?;
        }
        Ok(info)
    }

    /// The phases of a request for session `session`, converted on the job pool for
    /// `caller`: generating the signals is bounded by the request's admission
    /// (`max_signal_work`) but may take a second.
    pub async fn session_phases(&self, caller: &str, session: &str, phases: Vec<v1::Phase>) -> ApiResult<Phases> {
        let sessions = self.sessions.clone();
        let session = session.to_string();
        self.jobs
            .run(caller, "signal generation", move |_| {
                let infos = sessions.rig_infos(&session)?;
                phases
                    .iter()
                    .enumerate()
                    .map(|(i, p)| convert::phase(p, i, &infos))
                    .collect()
            })
            .await
    }

    /// Tells the streams of session `id` that an admin took it over (no-op when `acting`
    /// acts on its own).
    fn announce_takeover(&self, acting: &Acting, id: &str, action: &str, reason: &str) {
        if let Some(owner) = &acting.takeover_of {
            let m = takeover::message(id, owner, acting.principal.name(), action, reason);
            tracing::warn!("{m}");
            self.takeovers.announce(id, m);
        }
    }

    /// Stops session `id`'s running phase and queue (`Sessions.StopSession`, the
    /// dashboard's stop); an admin's stop of another's session is announced to its streams.
    pub async fn stop_session(&self, acting: &Acting, id: &str, reason: &str) -> ApiResult<v1::SessionInfo> {
        self.announce_takeover(acting, id, "stopped", reason);
        self.sessions.stop(id, &acting.name, acting.stopped_by(reason)).await
    }

    /// Stops and removes session `id` (`Sessions.DeleteSession`); its recording is finished,
    /// its rigs freed, what the server kept for it forgotten.
    pub async fn delete_session(&self, acting: &Acting, id: &str, reason: &str) -> ApiResult<()> {
        self.announce_takeover(acting, id, "deleted", reason);
        let (sessions, sid, owner) = (self.sessions.clone(), id.to_string(), acting.name.clone());
        blocking(move || sessions.delete(&sid, &owner)).await?;
        self.forget_session(id);
        Ok(())
    }

    /// Deletes session `id` of `owner` that a server-side run made and no longer needs (a
    /// queue item's after its run, a RunProtocol session whose phases were refused),
    /// forgetting what the server kept for it.
    pub async fn end_session(&self, owner: &str, id: &str) -> ApiResult<()> {
        let (sessions, sid, owner) = (self.sessions.clone(), id.to_string(), owner.to_string());
        let deleted = blocking(move || sessions.delete(&sid, &owner)).await;
        self.forget_session(id);
        deleted
    }

    /// Forgets a deleted session's takeover channel and readout visibility.
    fn forget_session(&self, id: &str) {
        self.takeovers.forget(id);
        self.access.forget_session(id);
    }

    /// PERMISSION_DENIED unless session `id` is `client`'s (NOT_FOUND if there is none).
    pub(super) fn check_owner(&self, id: &str, client: &str) -> ApiResult<()> {
        let owner = self.sessions.info(id)?.owner;
        if owner != client {
            return Err(ApiError::PermissionDenied(format!(
                "session {id} belongs to {owner}, not {client}"
            )));
        }
        Ok(())
    }

    /// Ends the streams of every session that expires (idle past
    /// `--session-idle-timeout`) with ABORTED and the expiry's message, as a takeover ends
    /// them; runs until shutdown.
    pub fn spawn_expiry_notices(&self) {
        let mut rx = self.sessions.expirations();
        let takeovers = self.takeovers.clone();
        let shutdown = self.shutdown.clone();
        tokio::spawn(async move {
            loop {
                let next = tokio::select! {
                    n = rx.recv() => n,
                    () = shutdown.cancelled() => return,
                };
                match next {
                    Ok((session, message)) => takeovers.announce(&session, message),
                    Err(RecvError::Lagged(n)) => {
                        tracing::warn!("{n} session expiry notices were missed by their streams");
                    }
                    Err(RecvError::Closed) => return,
                }
            }
        });
    }
}
