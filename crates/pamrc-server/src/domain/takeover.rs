//! Admin takeovers: when an admin stops or deletes a session of another principal, that
//! session's open streams (`StreamSteps`, `RunProtocol`, the dashboard's) end with ABORTED
//! and a message naming the admin, the action and the reason, instead of idling or ending
//! unexplained. A session that expires (`--session-idle-timeout`) ends its streams the same
//! way, with the expiry's message. This is the registry of the announcements; the edges'
//! streams watch it (`edge::grpc::streams::EndOnTakeover`).

use std::collections::HashMap;
use std::sync::{Mutex, PoisonError};

use tokio::sync::watch;

/// The takeover channels of the sessions being watched.
#[derive(Debug, Default)]
pub struct Takeovers {
    sessions: Mutex<HashMap<String, watch::Sender<Option<String>>>>,
}

impl Takeovers {
    /// A receiver that gets the takeover message of `session`.
    pub fn watch(&self, session: &str) -> watch::Receiver<Option<String>> {
        self.sessions
            .lock()
            .unwrap_or_else(PoisonError::into_inner)
            .entry(session.to_string())
            .or_insert_with(|| watch::channel(None).0)
            .subscribe()
    }

    /// Ends the streams of `session` with `message`.
    pub fn announce(&self, session: &str, message: String) {
        if let Some(tx) = self
            .sessions
            .lock()
            .unwrap_or_else(PoisonError::into_inner)
            .get(session)
        {
            tx.send_replace(Some(message));
        }
    }

    /// Drops the channel of a deleted session (after any announcement).
    pub fn forget(&self, session: &str) {
        self.sessions
            .lock()
            .unwrap_or_else(PoisonError::into_inner)
            .remove(session);
    }
}

/// The message of an admin's action on another principal's session.
pub fn message(session: &str, owner: &str, admin: &str, action: &str, reason: &str) -> String {
    let why = if reason.is_empty() {
        "no reason given".to_string()
    } else {
        format!("reason: {reason}")
    };
    format!("session {session} of `{owner}` was {action} by admin `{admin}` (admin takeover; {why})")
}
