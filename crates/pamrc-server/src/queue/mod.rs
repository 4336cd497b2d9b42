//! The experiment queue: a shared rig runs one protocol at a time, in order, across
//! restarts (proto/pamrc/v1/queue.proto has the contract).
//!
//! An item is a protocol (session settings and phases) for one or more rigs, submitted by a
//! principal. One owner task ([`scheduler`]) holds the queue: it takes submissions,
//! cancels, moves and pauses as messages, writes every change to the state store before it
//! answers or acts (items and their numbered transitions, `store::queue`), and starts an
//! item when all its rigs are free. A started item runs as an ordinary recorded session of
//! its submitter ([`runner`]), which reports progress and the outcome back; its results
//! stay in the store after the session is deleted.
//!
//! **Order (the no-starvation rule):** one global order (submission order, changed by an
//! admin's Move). Walking it front to back, an item starts when all its rigs are free and
//! no earlier queued item waits for any of them: every waiting item reserves its rigs for
//! itself. So each rig serves its items first in, first out, and an item needing several
//! rigs is never overtaken on any of them: it waits at most for the items ahead of it. The
//! price is no backfilling (a rig may idle while the earlier multi-rig item waits for its
//! other rig). Items waiting for a paused rig reserve nothing (a pause must not stall other
//! rigs).
//!
//! **Persistence:** a transition is committed before anything acts on it (`running` is on
//! disk before the session is created), so after a SIGKILL the item that ran is found
//! `running` at the next start and becomes `interrupted` (its recording's manifest too,
//! `recording`), every queued item is still queued, and nothing runs twice.
//!
//! # Layout
//!
//! - [`scheduler`]: the owner task, its messages, the start rule, the watchers' channel.
//! - [`runner`]: one item's run as a session (create, run the protocol, collect, delete).
//! - [`service`]: the tonic `Queue` service (validation, limits, roles, Watch).
//! - [`items`]: store rows ⇄ proto messages.

pub mod items;
pub mod runner;
pub mod scheduler;
pub mod service;

use std::time::Duration;

pub use scheduler::QueueHandle;

/// Queued items one principal may have at once unless `--queue-max-queued` says otherwise:
/// a night's worth of protocols for a lab, small enough that one principal cannot fill the
/// store by accident.
pub const DEFAULT_MAX_QUEUED_PER_PRINCIPAL: u32 = 100;
/// Steps one item may take unless `--queue-max-steps` says otherwise: ten times the
/// paper's longest protocol (B: about 2·3000 training steps, 500 forced, a 31-load sweep of
/// 2000 steps each, ≈ 69,000), i.e. hours of a realtime rig at τ = 0.1 s.
pub const DEFAULT_MAX_STEPS_PER_ITEM: u64 = 1_000_000;
/// Finished items a List returns unless it says (the benchmark's "last 100").
pub const DEFAULT_LIST_LIMIT: u32 = 100;
/// How often the scheduler looks at the rigs without being told of a change (a session
/// deleted, a grant expired): the longest a free rig waits for its next item.
pub const RESCHEDULE_EVERY: Duration = Duration::from_millis(250);
/// How long an item that could not start (its rig was taken in between) waits before the
/// next try, so a rig that stays taken is not hammered.
pub const RETRY_AFTER: Duration = Duration::from_secs(1);
/// Messages waiting for the scheduler; senders wait when it is full.
pub const SCHEDULER_QUEUE: usize = 1024;
/// Events kept for slow watchers (transitions they miss are re-read from the store;
/// progress events are skipped).
pub const WATCH_BUFFER: usize = 1024;

/// The queue's limits (server flags).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct QueueOptions {
    /// Queued items per principal (`--queue-max-queued`).
    pub max_queued_per_principal: u32,
    /// Steps per item (`--queue-max-steps`).
    pub max_steps_per_item: u64,
}

impl Default for QueueOptions {
    fn default() -> Self {
        Self {
            max_queued_per_principal: DEFAULT_MAX_QUEUED_PER_PRINCIPAL,
            max_steps_per_item: DEFAULT_MAX_STEPS_PER_ITEM,
        }
    }
}

/// The state of a queue item.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum ItemState {
    /// Waiting for its rigs.
    Queued,
    /// Its session runs.
    Running,
    /// Every phase ran.
    Done,
    /// A phase failed.
    Failed,
    /// Cancelled by its owner or an admin.
    Cancelled,
    /// The server stopped while it ran.
    Interrupted,
}

impl ItemState {
    /// The states of an item that will not change again.
    pub const FINISHED: [ItemState; 4] = [
        ItemState::Done,
        ItemState::Failed,
        ItemState::Cancelled,
        ItemState::Interrupted,
    ];

    /// Its name in the store.
    pub fn as_str(self) -> &'static str {
        match self {
            ItemState::Queued => "queued",
            ItemState::Running => "running",
            ItemState::Done => "done",
            ItemState::Failed => "failed",
            ItemState::Cancelled => "cancelled",
            ItemState::Interrupted => "interrupted",
        }
    }

    /// From its name in the store.
    pub fn parse(s: &str) -> Option<Self> {
        [
            ItemState::Queued,
            ItemState::Running,
            ItemState::Done,
            ItemState::Failed,
            ItemState::Cancelled,
            ItemState::Interrupted,
        ]
        .into_iter()
        .find(|x| x.as_str() == s)
    }

    /// Whether it will not change again.
    pub fn is_finished(self) -> bool {
        Self::FINISHED.contains(&self)
    }

    /// The proto value.
    pub fn to_proto(self) -> pamrc_proto::v1::QueueItemState {
        use pamrc_proto::v1::QueueItemState as P;
        match self {
            ItemState::Queued => P::Queued,
            ItemState::Running => P::Running,
            ItemState::Done => P::Done,
            ItemState::Failed => P::Failed,
            ItemState::Cancelled => P::Cancelled,
            ItemState::Interrupted => P::Interrupted,
        }
    }

    /// From a request's value (UNSPECIFIED and unknown values: none).
    pub fn from_proto(v: i32) -> Option<Self> {
        use pamrc_proto::v1::QueueItemState as P;
        match P::try_from(v).ok()? {
            P::Queued => Some(ItemState::Queued),
            P::Running => Some(ItemState::Running),
            P::Done => Some(ItemState::Done),
            P::Failed => Some(ItemState::Failed),
            P::Cancelled => Some(ItemState::Cancelled),
            P::Interrupted => Some(ItemState::Interrupted),
            P::Unspecified => None,
        }
    }
}

/// `q17` of item 17.
pub fn item_name(id: i64) -> String {
    format!("q{id}")
}

/// Item 17 of `q17` (or `17`).
pub fn parse_item_id(s: &str) -> Option<i64> {
    s.strip_prefix('q').unwrap_or(s).parse::<i64>().ok().filter(|n| *n > 0)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn states_round_trip_through_their_names_and_the_proto() {
        for s in [ItemState::Queued, ItemState::Running]
            .into_iter()
            .chain(ItemState::FINISHED)
        {
            assert_eq!(ItemState::parse(s.as_str()), Some(s));
            assert_eq!(ItemState::from_proto(s.to_proto() as i32), Some(s));
        }
        assert_eq!(ItemState::from_proto(0), None);
        assert_eq!((parse_item_id("q12"), parse_item_id("12")), (Some(12), Some(12)));
        assert_eq!((parse_item_id("q0"), parse_item_id("x")), (None, None));
    }
}
