//! The errors of the API edge and their one mapping to gRPC status codes.

use thiserror::Error;
use tonic::Status;

use pamrc_core::ipc::IpcError;
use pamrc_core::reservoir::ReservoirError;
use pamrc_core::session::SessionError;
use pamrc_proto::ProtoError;
use pamrc_rig::{NetError, RigError};

/// An API error; the message says what to fix.
#[derive(Debug, Error, Clone, PartialEq)]
#[non_exhaustive]
pub enum ApiError {
    /// Malformed request: bad numbers, sizes, names.
    #[error("{0}")]
    InvalidArgument(String),
    /// Unknown rig, session or recording.
    #[error("{0}")]
    NotFound(String),
    /// The request is valid but the state does not allow it (no readout yet, rig held by
    /// someone else, session busy).
    #[error("{0}")]
    FailedPrecondition(String),
    /// The caller may not do this (not the grant holder or the session owner).
    #[error("{0}")]
    PermissionDenied(String),
    /// A rig or the network is gone.
    #[error("{0}")]
    Unavailable(String),
    /// A server-side failure (disk, thread).
    #[error("{0}")]
    Internal(String),
    /// A limit of the server or of the caller was reached (the message names it).
    #[error("{0}")]
    ResourceExhausted(String),
}

impl From<ApiError> for Status {
    fn from(e: ApiError) -> Self {
        match e {
            ApiError::InvalidArgument(m) => Status::invalid_argument(m),
            ApiError::NotFound(m) => Status::not_found(m),
            ApiError::FailedPrecondition(m) => Status::failed_precondition(m),
            ApiError::PermissionDenied(m) => Status::permission_denied(m),
            ApiError::Unavailable(m) => Status::unavailable(m),
            ApiError::Internal(m) => Status::internal(m),
            ApiError::ResourceExhausted(m) => Status::resource_exhausted(m),
        }
    }
}

impl From<RigError> for ApiError {
    fn from(e: RigError) -> Self {
        let m = e.to_string();
        match e {
            RigError::Rejected { .. } => ApiError::InvalidArgument(m),
            RigError::Unsupported { .. } | RigError::Lease { .. } => ApiError::FailedPrecondition(m),
            RigError::Lost(_) | RigError::Timeout { .. } | RigError::Transport { .. } => ApiError::Unavailable(m),
            // A variant added to pamrc-core later: an internal error until mapped here.
            _ => ApiError::Internal(m),
        }
    }
}

impl From<ReservoirError> for ApiError {
    fn from(e: ReservoirError) -> Self {
        let m = e.to_string();
        match e {
            ReservoirError::InvalidSignal(_)
            | ReservoirError::InvalidFeatures(_)
            | ReservoirError::InvalidReadout(_) => ApiError::InvalidArgument(m),
            ReservoirError::Training(_) | ReservoirError::Precondition(_) => ApiError::FailedPrecondition(m),
            ReservoirError::Rig(r) => r.into(),
            _ => ApiError::Internal(m),
        }
    }
}

impl From<SessionError> for ApiError {
    fn from(e: SessionError) -> Self {
        match e {
            SessionError::Invalid(m) => ApiError::InvalidArgument(m),
            SessionError::Precondition(m) => ApiError::FailedPrecondition(m),
            SessionError::Reservoir(r) => r.into(),
            SessionError::Rig(r) => r.into(),
            other => ApiError::Internal(other.to_string()),
        }
    }
}

impl From<ProtoError> for ApiError {
    fn from(e: ProtoError) -> Self {
        ApiError::InvalidArgument(e.to_string())
    }
}

impl From<IpcError> for ApiError {
    fn from(e: IpcError) -> Self {
        match e {
            IpcError::Svd(_) => ApiError::Internal(e.to_string()),
            other => ApiError::InvalidArgument(other.to_string()),
        }
    }
}

impl From<NetError> for ApiError {
    fn from(e: NetError) -> Self {
        ApiError::Unavailable(e.to_string())
    }
}

/// Result of an API operation.
pub type ApiResult<T> = Result<T, ApiError>;
