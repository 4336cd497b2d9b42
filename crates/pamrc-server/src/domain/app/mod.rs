//! The server's state, and the use cases both edges call.
//!
//! [`App`] holds every hub of the domain (rigs, sessions, auth, access, takeovers, the
//! queue) and of the state layer (recordings, the job pool, the limits). A use case that an
//! edge needs (stop a session, who may read a recording, a recording's bifurcation through
//! the job pool, a readout document, a rig's load) is a method here, written once: the gRPC
//! services and the dashboard call the same method, so the two cannot drift apart. Reads
//! that are one call of a hub (`sessions.list()`, `rigs.list()`) the edges make directly.
//!
//! # Layout
//!
//! - [`Acting`] (`acting`): on whose behalf a call acts (the caller, or the owner an admin
//!   acts for).
//! - `sessions`: create, the phases of a request, stop, delete, expiry notices.
//! - `rigs`: a rig's load, through its session when one uses it.
//! - `recordings`: who may read a recording, its list, analysis and export on the job
//!   pool, sharing, deletion.
//! - `readouts`: the readout document of a session, putting one, sharing it.
//! - `bookings`: pools and bookings in a session's start, the guard that warns and ends
//!   the sessions in a booking's way.
//! - `queue_host`: the queue's [`crate::domain::queue::Host`], the narrow handle its
//!   scheduler holds.

mod acting;
mod bookings;
mod queue_host;
mod readouts;
mod recordings;
mod rigs;
mod sessions;

use std::sync::Arc;

use tokio_util::sync::CancellationToken;

use crate::base::error::{ApiError, ApiResult};
use crate::base::limits::Limits;
use crate::domain::access::Access;
use crate::domain::auth::Auth;
use crate::domain::bookings::Bookings;
use crate::domain::queue::QueueHandle;
use crate::domain::rigs::pools::Pools;
use crate::domain::rigs::RigHub;
use crate::domain::sessions::SessionHub;
use crate::domain::takeover::Takeovers;
use crate::state::jobs::Jobs;
use crate::state::recording::RecordingStore;

pub use acting::Acting;

/// The server's state (cheap to clone: every part is shared).
#[derive(Clone)]
pub struct App {
    /// Rigs: discovery, grants, telemetry.
    pub rigs: Arc<RigHub>,
    /// Sessions: one owner thread each.
    pub sessions: Arc<SessionHub>,
    /// Recordings in the data directory.
    pub recordings: RecordingStore,
    /// Cancelled when the server begins to shut down: every stream then ends.
    pub shutdown: CancellationToken,
    /// Keys and modes.
    pub auth: Arc<Auth>,
    /// Who may see which recording and readout.
    pub access: Arc<Access>,
    /// Admin takeovers of sessions, announced to their streams.
    pub takeovers: Arc<Takeovers>,
    /// The cost limits.
    pub limits: Arc<Limits>,
    /// The pool of long work.
    pub jobs: Arc<Jobs>,
    /// The experiment queue.
    pub queue: QueueHandle,
    /// Pools of equivalent rigs.
    pub pools: Arc<Pools>,
    /// Bookings of rigs and pools.
    pub bookings: Arc<Bookings>,
}

/// Runs `f` on tokio's blocking pool (short blocking work: a file read, a thread join).
pub(crate) async fn blocking<T: Send + 'static>(f: impl FnOnce() -> ApiResult<T> + Send + 'static) -> ApiResult<T> {
    tokio::task::spawn_blocking(f)
        .await
        .map_err(|e| ApiError::Internal(format!("worker failed: {e}")))?
}
