//! # pamrc-calibrate
//!
//! Calibration of the PAM twin's parameters. Two users: a lab that wants a twin of *its*
//! rig (fit to a recording: the recorded commands and loads are replayed through the twin
//! and the sensors' NMSE is minimised), and a researcher who wants the twin to reproduce
//! the paper's open-loop figures (fit to Table 1 and Fig. 2D). The optimiser is argmin's
//! Nelder–Mead on bounded coordinates from the parameters' metadata
//! ([`pamrc_core::pam::meta`]), with parallel evaluations (rayon) where the method allows.
//!
//! # Layout
//!
//! - [`recording`]: a recording as the calibration sees it (commands, loads, sensor
//!   sub-samples, τ, L). Reading files (Parquet, CSV, .npy) is the binary's job: this
//!   crate has no file formats and no networking.
//! - [`replay`]: the recorded commands and loads through a noise-free twin; per-sensor NMSE.
//! - [`objective`]: what a fit minimises ([`objective::Objective`]): a recording's sensor
//!   NMSE ([`objective::RecordingObjective`]) or the paper's open-loop figures ([`paper`]).
//! - [`space`]: the fitted parameters as unbounded coordinates (logit of the position
//!   within the bounds, on a log scale for parameters spanning decades).
//! - [`fit`]: Nelder–Mead with restarts and parallel starts, an evaluation budget and a
//!   cache; [`sensitivity`]: the loss and its parts around the fit, per parameter.
//! - [`report`]: the output directory (fitted parameters, NMSE before/after, figures,
//!   sensitivities, `summary.md`).
//!
//! **Architecture invariant:** like `pamrc-core`, this crate knows nothing of networks,
//! async runtimes or columnar files (`tests/layering.rs`).

pub mod fit;
pub mod objective;
pub mod paper;
pub mod recording;
pub mod replay;
pub mod report;
pub mod sensitivity;
pub mod space;

use thiserror::Error;

pub use fit::{fit, FitOutcome, FitSettings};
pub use objective::{Evaluation, Objective, RecordingObjective};
pub use recording::Recording;
pub use space::FitSpace;

use pamrc_core::pam::PamError;
use pamrc_core::rig::RigError;
use pamrc_experiments::ExperimentError;

/// Errors of a calibration.
#[derive(Debug, Error)]
#[non_exhaustive]
pub enum CalibrateError {
    /// The recording is unusable as given.
    #[error("recording: {0}")]
    Recording(String),
    /// A fitted parameter is unknown, not fittable, or its value is out of range.
    #[error(transparent)]
    Params(#[from] PamError),
    /// The twin refused a replayed command.
    #[error(transparent)]
    Rig(#[from] RigError),
    /// An experiment behind the paper objective failed.
    #[error(transparent)]
    Experiment(#[from] ExperimentError),
    /// The settings of the fit are unusable.
    #[error("{0}")]
    Settings(String),
    /// The optimiser failed.
    #[error("optimiser: {0}")]
    Optimiser(String),
    /// An output file could not be written.
    #[error("cannot write {path}: {reason}")]
    Io {
        /// Path.
        path: String,
        /// Why.
        reason: String,
    },
}
