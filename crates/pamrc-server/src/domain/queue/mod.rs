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
//! **Pools:** an entry `pool:NAME` of an item's rigs asks for any one member of the pool;
//! the item starts on the first free members (in the pool's order) that no earlier item
//! waits for, and while it waits it reserves every member of its pools, so each pool is
//! first in, first out too and nothing overtakes an item on its pool. The rigs it got are
//! the item's `rig_ids` from its start on (its requested entries stay in
//! `requested_rig_ids`).
//!
//! **Bookings:** an item does not start on a rig that another principal's approved booking
//! holds at any time between now and the item's estimated end (a realtime rig: steps × τ;
//! a lockstep rig: steps at the rate measured on that rig by the items before, or
//! [`DEFAULT_LOCKSTEP_STEPS_PER_S`] until one ran there, plus [`ESTIMATE_MARGIN`]). It
//! reserves nothing a booking bars it from, so the booker's own items run in the booking.
//!
//! **Persistence:** a transition is committed before anything acts on it (`running` is on
//! disk before the session is created), so after a SIGKILL the item that ran is found
//! `running` at the next start and becomes `interrupted` (its recording's manifest too,
//! `recording`), every queued item is still queued, and nothing runs twice.
//!
//! # Layout
//!
//! - [`scheduler`]: the owner task, the start rule, the watchers' channel.
//! - `messages`: what the handle, the scheduler and the runners say to each other.
//! - `runner`: one item's run as a session (create, run the protocol, collect, end).
//! - [`items`]: store rows ⇄ proto messages.
//!
//! The queue reaches the rest of the server only through a [`Host`]: the rigs it schedules
//! on and the few session use cases an item needs. The `Queue` service (validation, limits,
//! roles, Watch) is the gRPC edge's.

pub mod items;
mod messages;
mod runner;
pub mod scheduler;

use std::future::Future;
use std::time::Duration;

use tokio::sync::{broadcast, mpsc};
use tokio_util::sync::CancellationToken;

use crate::base::error::ApiResult;
use pamrc_proto::v1;

pub use messages::{Canceller, Submission};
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
/// The rate assumed for a lockstep rig on which no item has run yet, steps/s: below what a
/// twin does through zenoh (2-10 thousand), so an estimate errs on the long side.
pub const DEFAULT_LOCKSTEP_STEPS_PER_S: f64 = 200.0;
/// Added to every duration estimate: a session's start (reset, recording) and slack.
pub const ESTIMATE_MARGIN: Duration = Duration::from_secs(10);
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

/// What the queue needs of the server, and nothing more: the narrow handle its scheduler
/// and runners hold (the domain's `App` implements it).
pub trait Host: Clone + Send + Sync + 'static {
    /// The phases of a protocol, converted for a session's rigs.
    type Phases: Send;

    /// The rigs now.
    fn rigs(&self) -> Vec<v1::RigState>;
    /// Changes of the rigs (a hint to look again).
    fn rig_changes(&self) -> broadcast::Receiver<v1::RigChange>;
    /// The members of pool `name` that may serve it now (online, equivalent), in the
    /// pool's order; none for an unknown pool.
    fn pool_members(&self, name: &str) -> Vec<String>;
    /// Why `owner` may not use rig `rig` during `[from, to)` (Unix ms): another
    /// principal's booking, named; none if it may.
    fn booked(&self, rig: &str, owner: &str, from_unix_ms: i64, to_unix_ms: i64) -> Option<String>;
    /// A hint after every change of the bookings.
    fn booking_changes(&self) -> broadcast::Receiver<()>;
    /// Cancelled when the server shuts down.
    fn shutdown(&self) -> &CancellationToken;
    /// Creates the recorded session of an item of `owner`, as `Sessions.CreateSession`.
    fn create_session(
        &self,
        owner: &str,
        settings: v1::CreateSessionRequest,
    ) -> impl Future<Output = ApiResult<v1::SessionInfo>> + Send;
    /// The phases of a protocol for session `session` (validated, signals generated).
    fn phases(
        &self,
        owner: &str,
        session: &str,
        phases: Vec<v1::Phase>,
    ) -> impl Future<Output = ApiResult<Self::Phases>> + Send;
    /// Runs `phases` on session `session`, as `Sessions.RunProtocol` without steps.
    fn run_protocol(
        &self,
        owner: &str,
        session: &str,
        phases: Self::Phases,
    ) -> impl Future<Output = ApiResult<mpsc::Receiver<ApiResult<v1::ProtocolEvent>>>> + Send;
    /// Stops session `session` (a cancelled item).
    fn stop_session(&self, owner: &str, session: &str) -> impl Future<Output = ApiResult<()>> + Send;
    /// Ends session `session` after its item ran: deletes it (finishing its recording,
    /// freeing its rigs) and forgets what the server kept for it.
    fn end_session(&self, owner: &str, session: &str) -> impl Future<Output = ApiResult<()>> + Send;
}
