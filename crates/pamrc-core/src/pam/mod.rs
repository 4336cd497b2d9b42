//! The digital twin of the McKibben muscle (spec section 1): parameters (`params`, their
//! metadata `meta` and the named, versioned sets `sets`), the muscle's equations (`model`),
//! seeded noise streams (`noise`) and the integrator with its four sensors (`twin`); and
//! [`arm`], two muscles on one joint (spec 8).
//!
//! **Architecture invariant:** `pam` knows nothing of networks, readouts or experiments.

pub mod arm;
pub mod meta;
pub mod model;
pub mod noise;
pub mod params;
pub mod sets;
pub mod tanh;
pub mod twin;

pub use model::Muscle;
pub use params::{PamParams, ValveLaw};
pub use sets::{NamedSet, SetInfo};
pub use twin::{Ageing, PamTwin, Sensor, TwinState, SENSOR_COUNT};

use thiserror::Error;

/// Errors of the twin's boundary: parameters and their files.
#[derive(Debug, Error, Clone, PartialEq)]
#[non_exhaustive]
pub enum PamError {
    /// A parameter is out of its valid range.
    #[error("invalid parameter `{field}`: {reason}")]
    InvalidParam {
        /// Field name as in the JSON file.
        field: String,
        /// What is wrong and what is allowed.
        reason: String,
    },
    /// The parameters file could not be read or parsed.
    #[error("cannot read parameters file {path}: {reason}")]
    ParamsFile {
        /// Path as given.
        path: String,
        /// Why.
        reason: String,
    },
}
