//! One item's run: an ordinary recorded session of its submitter (created as
//! `Sessions.CreateSession` would, with `record` on), the protocol's phases run as
//! `Sessions.RunProtocol` runs them, progress reported to the scheduler, the phase results
//! collected, and the session deleted at the end (which finishes its recording and frees
//! the rigs); the results stay with the item.

use tokio::sync::mpsc;
use tokio_util::sync::CancellationToken;

use super::messages::{Msg, Outcome};
use super::Host;
use crate::base::error::ErrorCode;
use crate::base::model::item_name;
use crate::state::store::queue::ItemRow;
use pamrc_proto::v1;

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
fn transient(code: ErrorCode) -> bool {
    matches!(
        code,
        ErrorCode::FailedPrecondition
            | ErrorCode::PermissionDenied
            | ErrorCode::Unavailable
            | ErrorCode::ResourceExhausted
    )
}

/// Runs `item` with `protocol` on `host` until it ends, is cancelled (`cancel`) or the
/// server stops.
pub async fn run<H: Host>(
    host: &H,
    item: &ItemRow,
    protocol: v1::Protocol,
    cancel: CancellationToken,
    reporter: &Reporter,
) -> Outcome {
    let name = item_name(item.id);
    let mut settings = protocol.session.clone().unwrap_or_default();
    settings.rig_ids = item.rigs.clone();
    settings.record = true;
    let info = match host.create_session(&item.owner, settings).await {
        Ok(info) => info,
        Err(e) if transient(e.code()) => return Outcome::NotStarted(e.message()),
        Err(e) => {
            return Outcome::Failed {
                results: Vec::new(),
                error: format!("its session could not be created: {}", e.message()),
            }
        }
    };
    let session = info.session_id.clone();
    reporter.started(&session, &info.recording_id).await;
    tracing::info!(item = %name, session = %session, recording = %info.recording_id, "queue item started");
    let outcome = drive(host, item, &session, protocol, &cancel, reporter).await;
    // Ending the session finishes its recording and frees the rigs for the next item.
    if let Err(e) = host.end_session(&item.owner, &session).await {
        tracing::debug!(item = %name, "ending the item's session: {e}");
    }
    outcome
}

async fn drive<H: Host>(
    host: &H,
    item: &ItemRow,
    session: &str,
    protocol: v1::Protocol,
    cancel: &CancellationToken,
    reporter: &Reporter,
) -> Outcome {
    let mut results = Vec::new();
    let phases = match host.phases(&item.owner, session, protocol.phases.clone()).await {
        Ok(p) => p,
        Err(e) => {
            return Outcome::Failed {
                results,
                error: format!("the protocol does not fit the rigs: {e}"),
            }
        }
    };
    let mut rx = match host.run_protocol(&item.owner, session, phases).await {
        Ok(rx) => rx,
        Err(e) => {
            return Outcome::Failed {
                results,
                error: e.to_string(),
            }
        }
    };
    let mut base = 0u64;
    let mut stopping = false;
    loop {
        let next = tokio::select! {
            e = rx.recv() => e,
            () = cancel.cancelled(), if !stopping => {
                stopping = true;
                if let Err(e) = host.stop_session(&item.owner, session).await {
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
            Some(Err(e)) => return ended_early(host, results, e.to_string()),
            None => return ended_early(host, results, "the session ended before the protocol did".into()),
        }
    }
}

fn ended_early<H: Host>(host: &H, results: Vec<v1::PhaseResult>, error: String) -> Outcome {
    if host.shutdown().is_cancelled() {
        Outcome::Interrupted {
            results,
            why: format!("the server shut down while it ran ({error})"),
        }
    } else {
        Outcome::Failed { results, error }
    }
}
