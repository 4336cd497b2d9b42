//! What `Sessions.WatchSessions` streams: each session's thread announces its changes
//! (phase started and ended, mode switched, stopped, failed, deleted) on the hub's one
//! broadcast channel of [`v1::SessionChange`]; the hub announces creations. Watchers that
//! fall behind skip changes (a watcher re-reads `ListSessions` when told it skipped).

use super::actor::Actor;
use crate::base::clock::unix_now_ns;
use pamrc_proto::v1;

/// Session changes kept for watchers that read slowly.
pub const CHANGES_BUFFER: usize = 1024;

/// A change of `session`, stamped now.
pub fn change(
    kind: v1::SessionChangeKind,
    session: v1::SessionInfo,
    result: Option<v1::PhaseResult>,
    detail: String,
) -> v1::SessionChange {
    v1::SessionChange {
        kind: kind as i32,
        step: session.steps,
        session: Some(session),
        result,
        detail,
        server_time_unix_ns: unix_now_ns(),
    }
}

impl Actor {
    /// Announces `kind` with the session's current info (publish the info first). A phase
    /// that ends, a stop, a failure or the end of the session also closes the live diagram's
    /// filling window, so a watcher sees the diagram as of that moment.
    pub(super) fn announce(&mut self, kind: v1::SessionChangeKind, result: Option<v1::PhaseResult>, detail: String) {
        use v1::SessionChangeKind as K;
        if matches!(kind, K::PhaseEnded | K::Stopped | K::Failed | K::Deleted) {
            self.windows.flush();
        }
        let info = self.info.borrow().clone();
        // No watcher is not an error.
        let _ = self.changes.send(change(kind, info, result, detail));
    }
}
