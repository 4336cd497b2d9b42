//! What the queue's handle, the scheduler and the item runners say to each other: the
//! scheduler's [`Msg`]s, with the requests' payloads and a run's [`Outcome`]. Both the
//! scheduler and the runner use these; neither imports the other's internals.

use std::sync::Arc;

use tokio::sync::{broadcast, oneshot};

use crate::base::error::ApiResult;
use crate::state::store::queue::NewItem;
use pamrc_proto::v1;

/// A submission, validated by the service.
#[derive(Debug, Clone)]
pub struct Submission {
    /// What to store.
    pub item: NewItem,
}

/// Who cancels.
#[derive(Debug, Clone)]
pub struct Canceller {
    /// Their name.
    pub name: String,
    /// Whether they may cancel another principal's item (an admin with a key).
    pub overrides_owners: bool,
    /// Why (shown in the item's error).
    pub reason: String,
}

/// The queue as a watcher first sees it, with the channel of what follows.
pub struct Subscription {
    /// Queued and running items, rigs, the last seq.
    pub snapshot: v1::QueueSnapshot,
    /// Every event after the snapshot.
    pub events: broadcast::Receiver<Arc<v1::QueueEvent>>,
}

/// A message to the scheduler: a request of the queue's handle (with its reply), or the
/// news of an item's runner.
pub(super) enum Msg {
    Submit {
        submission: Submission,
        max_queued: u32,
        reply: oneshot::Sender<ApiResult<(v1::QueueItem, u32)>>,
    },
    Cancel {
        id: i64,
        by: Canceller,
        reply: oneshot::Sender<ApiResult<v1::QueueItem>>,
    },
    Move {
        id: i64,
        position: u32,
        reply: oneshot::Sender<ApiResult<v1::QueueItem>>,
    },
    Pause {
        rig: String,
        pause: Option<(String, String)>,
        reply: oneshot::Sender<ApiResult<v1::QueueRig>>,
    },
    Subscribe {
        reply: oneshot::Sender<Subscription>,
    },
    Active {
        reply: oneshot::Sender<(Vec<v1::QueueItem>, Vec<v1::QueueRig>)>,
    },
    Started {
        id: i64,
        session_id: String,
        recording_id: String,
    },
    Progress {
        id: i64,
        progress: v1::Progress,
        done_steps: u64,
    },
    Ended {
        id: i64,
        outcome: Outcome,
    },
}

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
