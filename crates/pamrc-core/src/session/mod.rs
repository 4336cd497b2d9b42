//! Reservoir sessions on one or more rigs, as a synchronous engine: phases (washout,
//! collect, train, open, closed) with signals and load schedules, multi-PAM states (the
//! rigs' multiplexed sensors side by side, one output per rig), open/closed switching and
//! load changes at any step boundary, and readouts that keep learning online during a phase
//! (RLS/LMS teacher-forced, FORCE in closed loop; [`OnlineSpec`]), versioned step by step.
//!
//! **Architecture invariant:** `session` knows nothing of networks; the gRPC service drives
//! an [`Engine`] on a thread of its own, experiments can drive one in process. The
//! arithmetic of one rig is the same as [`crate::reservoir::ReservoirLoop`]'s, so a protocol
//! run here gives the same numbers as the experiment code.

pub mod engine;
pub mod phase;

pub use engine::{
    check_target_mix, Engine, EngineConfig, RigSettings, StepOutcome, TrainReport, TrainingJob, TrainingOutcome,
    MAX_STATE_DIM,
};
pub use phase::{LoadSchedule, OnlineSpec, PhaseKind, PhaseSpec, RigLimits, TargetSpec};

use thiserror::Error;

use crate::reservoir::ReservoirError;
use crate::rig::RigError;

/// Errors of a session.
#[derive(Debug, Error, Clone, PartialEq)]
#[non_exhaustive]
pub enum SessionError {
    /// The request is malformed; the message says what to fix.
    #[error("{0}")]
    Invalid(String),
    /// The request needs something that is not there yet.
    #[error("{0}")]
    Precondition(String),
    /// The reservoir layer failed.
    #[error(transparent)]
    Reservoir(#[from] ReservoirError),
    /// A rig failed.
    #[error(transparent)]
    Rig(#[from] RigError),
}
