//! The reservoir-computing core (paper Eq. 1-8, 14-15, 18; spec 2, 4, 5): input signals,
//! time-multiplexing, the streaming ridge readout, online readout learning (RLS, LMS,
//! FORCE: [`online`]), open / teacher-forced / closed loop, metrics, and the ESN and
//! physical-model baselines; the regime of a closed-loop window ([`regime`]), how the paper
//! reads each experiment's load sweep ([`switch`]), and the largest Lyapunov exponent and
//! return map of a window ([`lyapunov`]).
//!
//! **Architecture invariant:** `reservoir` knows nothing of networks; it drives any
//! [`crate::rig::Rig`].

pub mod drive;
pub mod esn;
pub mod lyapunov;
pub mod metrics;
pub mod multiplex;
pub mod online;
pub mod physical;
pub mod regime;
pub mod ridge;
pub mod signals;
pub mod switch;

pub use drive::{clamp_command, Drive, ReservoirLoop, StepRecord, PAPER_CLAMP_MPA};
pub use multiplex::Multiplexer;
pub use online::{Intercept, Learner, LmsParams, OnlineError, OnlineLearner, RlsParams, Update, UpdateCost};
pub use ridge::{Lambda, Readout, RidgeData, Trained};
pub use signals::{Signal, SignalSeries};

use thiserror::Error;

use crate::rig::RigError;

/// Errors of the reservoir layer.
#[derive(Debug, Error, Clone, PartialEq)]
#[non_exhaustive]
pub enum ReservoirError {
    /// A signal's parameters are invalid.
    #[error("invalid signal: {0}")]
    InvalidSignal(String),
    /// The chosen features do not fit the rig.
    #[error("invalid features: {0}")]
    InvalidFeatures(String),
    /// Training failed.
    #[error("training failed: {0}")]
    Training(String),
    /// A readout does not fit.
    #[error("invalid readout: {0}")]
    InvalidReadout(String),
    /// The operation needs something that is not there yet.
    #[error("{0}")]
    Precondition(String),
    /// The rig failed or refused.
    #[error(transparent)]
    Rig(#[from] RigError),
}
