//! What the hub says to a session's thread (replies over oneshot), and where a run's
//! outcome goes.

use tokio::sync::oneshot;

use super::snapshots::ReadoutVersions;
use crate::base::error::{ApiError, ApiResult};
use pamrc_core::reservoir::{Lambda, Readout};
use pamrc_core::session::{LoadSchedule, PhaseSpec};
use pamrc_proto::v1;

/// Where a run's outcome goes.
pub(super) enum Sink {
    /// Nobody waits.
    None,
    /// `Run { wait }` / `Train`: the phase results when the run ends.
    Reply(oneshot::Sender<ApiResult<Vec<v1::PhaseResult>>>),
    /// `RunProtocol`: every event.
    Protocol {
        tx: tokio::sync::mpsc::Sender<Result<v1::ProtocolEvent, ApiError>>,
        steps: bool,
        state: bool,
        skipped: u64,
    },
}

pub(super) enum Command {
    Run {
        phases: Vec<(PhaseSpec, Option<Lambda>)>,
        sink: Sink,
        reply: oneshot::Sender<ApiResult<u64>>,
    },
    SetMode {
        closed: bool,
        reply: oneshot::Sender<ApiResult<u64>>,
    },
    SetLoad {
        schedule: LoadSchedule,
        reply: oneshot::Sender<ApiResult<u64>>,
    },
    /// Schedules per rig (state order; `None`: the rig keeps its load), from one step.
    SetLoads {
        loads: Vec<Option<LoadSchedule>>,
        reply: oneshot::Sender<ApiResult<u64>>,
    },
    Stop {
        /// Who stopped it and why, for WatchSessions (`stopped by admin `ops` for `ana`: ...`).
        why: String,
        reply: oneshot::Sender<()>,
    },
    GetReadout {
        /// A kept version; `None`: the current readout.
        version: Option<u64>,
        /// `Ok(None)`: the session has no readout yet.
        reply: oneshot::Sender<ApiResult<Option<ReadoutVersions>>>,
    },
    PutReadout {
        readout: Readout,
        reply: oneshot::Sender<ApiResult<()>>,
    },
    Shutdown {
        reply: Option<oneshot::Sender<()>>,
    },
    /// A notice for the session's watchers (StepEvent.notice from now on, SessionInfo.notice,
    /// one ProtocolEvent.notice); empty clears it.
    Notice {
        text: String,
    },
    /// Ends the session as an expiry does (runs aborted with `why`, recording finished, rigs
    /// back, state EXPIRED, streams told): another principal's booking begins.
    End {
        why: String,
    },
}
