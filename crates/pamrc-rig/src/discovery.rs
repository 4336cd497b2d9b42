//! Which rigs are on the network: a one-off list and a watch of appear / disappear events,
//! both from the rigs' liveliness tokens on `{prefix}/rigs/*/alive`.

use std::collections::BTreeSet;
use std::sync::mpsc::{self, Receiver};
use std::time::{Duration, Instant};

use zenoh::pubsub::Subscriber;
use zenoh::sample::SampleKind;
use zenoh::{Session, Wait};

use super::session::NetError;
use super::topics;

/// A rig came or went.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum RigPresence {
    /// The rig's token appeared.
    Appeared(String),
    /// The rig's token is gone: the rig stopped, crashed or lost its link.
    Vanished(String),
}

/// Ids of the rigs alive under `prefix`, sorted; waits at most `timeout` for answers.
pub fn list_rigs(session: &Session, prefix: &str, timeout: Duration) -> Result<Vec<String>, NetError> {
    let key = topics::all_alive(prefix)?;
    let replies = session
        .liveliness()
        .get(&key)
        .timeout(timeout)
        .wait()
        .map_err(|e| NetError::Declare {
            what: format!("liveliness query {key}"),
            reason: e.to_string(),
        })?;
    let deadline = Instant::now() + timeout + Duration::from_millis(100);
    let mut ids = BTreeSet::new();
    loop {
        let left = deadline.saturating_duration_since(Instant::now());
        match replies.recv_timeout(left) {
            Ok(Some(reply)) => {
                if let Ok(sample) = reply.result() {
                    if let Some(id) = topics::rig_of_alive_key(prefix, sample.key_expr().as_str()) {
                        ids.insert(id.to_string());
                    }
                }
            }
            // Timed out, or the query finished (all replies in).
            Ok(None) | Err(_) => break,
        }
    }
    Ok(ids.into_iter().collect())
}

/// A live feed of rigs appearing and vanishing; rigs already alive are reported first.
#[derive(Debug)]
pub struct RigWatcher {
    events: Receiver<RigPresence>,
    _subscriber: Subscriber<()>,
}

/// Events a watcher keeps for a reader that is not reading (newer ones are dropped).
pub const WATCH_BUFFER: usize = 4096;

impl RigWatcher {
    /// Watches rigs under `prefix`.
    pub fn new(session: &Session, prefix: &str) -> Result<Self, NetError> {
        let key = topics::all_alive(prefix)?;
        let (tx, rx) = mpsc::sync_channel(WATCH_BUFFER);
        let p = prefix.to_string();
        let subscriber = session
            .liveliness()
            .declare_subscriber(&key)
            .history(true)
            .callback(move |sample| {
                let Some(id) = topics::rig_of_alive_key(&p, sample.key_expr().as_str()) else {
                    return;
                };
                let event = match sample.kind() {
                    SampleKind::Put => RigPresence::Appeared(id.to_string()),
                    SampleKind::Delete => RigPresence::Vanished(id.to_string()),
                };
                if tx.try_send(event).is_err() {
                    tracing::warn!("rig watcher buffer full: dropping a presence event");
                }
            })
            .wait()
            .map_err(|e| NetError::Declare {
                what: format!("liveliness subscriber {key}"),
                reason: e.to_string(),
            })?;
        Ok(Self {
            events: rx,
            _subscriber: subscriber,
        })
    }

    /// The next event, or `None` after `timeout`.
    pub fn recv_timeout(&self, timeout: Duration) -> Option<RigPresence> {
        self.events.recv_timeout(timeout).ok()
    }

    /// Waits until every rig of `ids` has appeared (in any order), at most `timeout`. Returns
    /// the ids still missing.
    pub fn wait_for(&self, ids: &[String], timeout: Duration) -> Vec<String> {
        let deadline = Instant::now() + timeout;
        let mut missing: BTreeSet<&String> = ids.iter().collect();
        while !missing.is_empty() {
            let left = deadline.saturating_duration_since(Instant::now());
            if left.is_zero() {
                break;
            }
            match self.recv_timeout(left) {
                Some(RigPresence::Appeared(id)) => {
                    missing.remove(&id);
                }
                Some(RigPresence::Vanished(_)) => {}
                None => break,
            }
        }
        missing.into_iter().cloned().collect()
    }
}
