//! One item's run: an ordinary recorded session of its submitter (created as
//! `Sessions.CreateSession` would, with `record` on), the protocol's phases run as
//! `Sessions.RunProtocol` runs them, progress reported to the scheduler, the phase results
//! collected, and the session deleted at the end (which finishes its recording and frees
//! the rigs); the results stay with the item.

use tokio::sync::mpsc;
use tokio_util::sync::CancellationToken;
use tonic::Code;

use super::item_name;
use super::scheduler::Msg;
use crate::services::Api;
use crate::sessions::PROTOCOL_BUFFER;
use crate::store::queue::ItemRow;
use pamrc_proto::v1;

/// How an item's run ended.
#[derive(Debug, Clone)]
pub enum Outcome {
    /// No session could be made (its rigs were taken in between, the server is full): the
    /// item waits again.
    NotStarted(String),
    /// Every phase ran.
    Done {
        /// Phase results, in order.
        results: Vec<v1::PhaseResult>,
    },
    /// A phase failed, the protocol was refused, or the run was cancelled.
    Failed {
        /// The phases that ended before.
        results: Vec<v1::PhaseResult>,
        /// Why.
        error: String,
    },
    /// The server shut down during the run.
    Interrupted {
        /// The phases that ended before.
        results: Vec<v1::PhaseResult>,
        /// Why.
        why: String,
    },
}

/// Sends a runner's news to the scheduler.
pub struct Reporter {
    id: i64,
    tx: mpsc::Sender<Msg>,
}

impl Reporter {
    pub(super) fn new(id: i64, tx: mpsc::Sender<Msg>) -> Self {
        Self { id, tx }
    }

    async fn started(&self, session_id: &str, recording_id: &str) {
        let _ = self
            .tx
            .send(Msg::Started {
                id: self.id,
                session_id: session_id.to_string(),
                recording_id: recording_id.to_string(),
            })
            .await;
    }

    fn progress(&self, progress: v1::Progress, done_steps: u64) {
        // Progress may be dropped when the scheduler is busy; the outcome never is.
        let _ = self.tx.try_send(Msg::Progress {
            id: self.id,
            progress,
            done_steps,
        });
    }
}

/// Whether a session could not be created for a reason that passes (a rig held, the hub
/// full, a rig gone for a moment), so the item should wait rather than fail.
fn transient(code: Code) -> bool {
    matches!(
        code,
        Code::FailedPrecondition | Code::PermissionDenied | Code::Unavailable | Code::ResourceExhausted
    )
}

/// Runs `item` with `protocol` until it ends, is cancelled (`cancel`) or the server stops.
pub async fn run(
    api: Api,
    item: &ItemRow,
    protocol: v1::Protocol,
    cancel: CancellationToken,
    reporter: &Reporter,
) -> Outcome {
    let name = item_name(item.id);
    let mut settings = protocol.session.clone().unwrap_or_default();
    settings.rig_ids = item.rigs.clone();
    settings.record = true;
    let info = match api.create(item.owner.clone(), &settings).await {
        Ok(info) => info,
        Err(s) if transient(s.code()) => return Outcome::NotStarted(s.message().to_string()),
        Err(s) => {
            return Outcome::Failed {
                results: Vec::new(),
                error: format!("its session could not be created: {}", s.message()),
            }
        }
    };
    let session = info.session_id.clone();
    reporter.started(&session, &info.recording_id).await;
    tracing::info!(item = %name, session = %session, recording = %info.recording_id, "queue item started");
    let outcome = drive(&api, item, &session, protocol, &cancel, reporter).await;
    // Deleting the session finishes its recording and frees the rigs for the next item.
    let sessions = api.sessions.clone();
    let (s, owner) = (session.clone(), item.owner.clone());
    match tokio::task::spawn_blocking(move || sessions.delete(&s, &owner)).await {
        Ok(Ok(())) => {}
        Ok(Err(e)) => tracing::debug!(item = %name, "deleting the item's session: {e}"),
        Err(e) => tracing::error!(item = %name, "deleting the item's session failed: {e}"),
    }
    api.takeovers.forget(&session);
    api.access.forget_session(&session);
    outcome
}

async fn drive(
    api: &Api,
    item: &ItemRow,
    session: &str,
    protocol: v1::Protocol,
    cancel: &CancellationToken,
    reporter: &Reporter,
) -> Outcome {
    let mut results = Vec::new();
    let phases = match api
        .phases_off_executor(&item.owner, session, protocol.phases.clone())
        .await
    {
        Ok(p) => p,
        Err(e) => {
            return Outcome::Failed {
                results,
                error: format!("the protocol does not fit the rigs: {e}"),
            }
        }
    };
    let (tx, mut rx) = mpsc::channel(PROTOCOL_BUFFER);
    if let Err(e) = api
        .sessions
        .run_protocol(session, &item.owner, phases, tx, false, false)
        .await
    {
        return Outcome::Failed {
            results,
            error: e.to_string(),
        };
    }
    let mut base = 0u64;
    let mut stopping = false;
    loop {
        let next = tokio::select! {
            e = rx.recv() => e,
            () = cancel.cancelled(), if !stopping => {
                stopping = true;
                if let Err(e) = api.sessions.stop(session, &item.owner).await {
                    tracing::debug!(session, "stopping a cancelled item's session: {e}");
                }
                continue;
            }
        };
        match next {
            Some(Ok(v1::ProtocolEvent {
                event: Some(v1::protocol_event::Event::Progress(p)),
            })) => {
                let done = base + p.done_steps;
                reporter.progress(p, done);
            }
            Some(Ok(v1::ProtocolEvent {
                event: Some(v1::protocol_event::Event::PhaseDone(r)),
            })) => {
                base += r.steps;
                results.push(r);
            }
            Some(Ok(v1::ProtocolEvent {
                event: Some(v1::protocol_event::Event::Finished(_)),
            })) => return Outcome::Done { results },
            Some(Ok(_)) => {}
            Some(Err(e)) => return ended_early(api, results, e.to_string()),
            None => return ended_early(api, results, "the session ended before the protocol did".into()),
        }
    }
}

fn ended_early(api: &Api, results: Vec<v1::PhaseResult>, error: String) -> Outcome {
    if api.shutdown.is_cancelled() {
        Outcome::Interrupted {
            results,
            why: format!("the server shut down while it ran ({error})"),
        }
    } else {
        Outcome::Failed { results, error }
    }
}
