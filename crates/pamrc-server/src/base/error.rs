//! The server's error: one [`ApiError`] that every layer returns, whose [`ErrorCode`] knows
//! both its gRPC status and its HTTP status, so the two edges (gRPC, the dashboard) cannot
//! disagree about what a refusal means. The edges only apply the mapping
//! (`edge::grpc::status_of`, `edge::web` answers).

use thiserror::Error;

use pamrc_core::ipc::IpcError;
use pamrc_core::reservoir::ReservoirError;
use pamrc_core::session::SessionError;
use pamrc_proto::ProtoError;
use pamrc_rig::{NetError, RigError};

use super::redact::scrub_paths;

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
    /// A limit of the server was reached (request rate, jobs, queued steps, message size,
    /// disk space); the message names the limit and what to do.
    #[error("{0}")]
    ResourceExhausted(String),
    /// The work was cancelled (its caller left, its deadline passed, or the server stops).
    #[error("{0}")]
    Cancelled(String),
    /// The caller has no valid credential (none, malformed, unknown, revoked, expired).
    #[error("{0}")]
    Unauthenticated(String),
    /// The thing acted on was taken over (an admin stopped or deleted the session; it
    /// expired) while the call was on it.
    #[error("{0}")]
    Aborted(String),
}

/// What kind of refusal or failure an [`ApiError`] is, with its gRPC code and its HTTP
/// status. The HTTP statuses follow Google's mapping of the gRPC codes
/// (`google/rpc/code.proto`), with FAILED_PRECONDITION as 409 (the dashboard's "the state
/// does not allow it").
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum ErrorCode {
    /// INVALID_ARGUMENT, 400.
    InvalidArgument,
    /// NOT_FOUND, 404.
    NotFound,
    /// FAILED_PRECONDITION, 409.
    FailedPrecondition,
    /// PERMISSION_DENIED, 403.
    PermissionDenied,
    /// UNAVAILABLE, 503.
    Unavailable,
    /// INTERNAL, 500.
    Internal,
    /// RESOURCE_EXHAUSTED, 429.
    ResourceExhausted,
    /// CANCELLED, 499 (client closed request).
    Cancelled,
    /// UNAUTHENTICATED, 401.
    Unauthenticated,
    /// ABORTED, 409.
    Aborted,
}

impl ErrorCode {
    /// Every code.
    pub const ALL: [ErrorCode; 10] = [
        ErrorCode::InvalidArgument,
        ErrorCode::NotFound,
        ErrorCode::FailedPrecondition,
        ErrorCode::PermissionDenied,
        ErrorCode::Unavailable,
        ErrorCode::Internal,
        ErrorCode::ResourceExhausted,
        ErrorCode::Cancelled,
        ErrorCode::Unauthenticated,
        ErrorCode::Aborted,
    ];

    /// The gRPC status code.
    pub fn grpc(self) -> tonic::Code {
        match self {
            ErrorCode::InvalidArgument => tonic::Code::InvalidArgument,
            ErrorCode::NotFound => tonic::Code::NotFound,
            ErrorCode::FailedPrecondition => tonic::Code::FailedPrecondition,
            ErrorCode::PermissionDenied => tonic::Code::PermissionDenied,
            ErrorCode::Unavailable => tonic::Code::Unavailable,
            ErrorCode::Internal => tonic::Code::Internal,
            ErrorCode::ResourceExhausted => tonic::Code::ResourceExhausted,
            ErrorCode::Cancelled => tonic::Code::Cancelled,
            ErrorCode::Unauthenticated => tonic::Code::Unauthenticated,
            ErrorCode::Aborted => tonic::Code::Aborted,
        }
    }

    /// The HTTP status.
    pub fn http(self) -> http::StatusCode {
        match self {
            ErrorCode::InvalidArgument => http::StatusCode::BAD_REQUEST,
            ErrorCode::NotFound => http::StatusCode::NOT_FOUND,
            ErrorCode::FailedPrecondition | ErrorCode::Aborted => http::StatusCode::CONFLICT,
            ErrorCode::PermissionDenied => http::StatusCode::FORBIDDEN,
            ErrorCode::Unavailable => http::StatusCode::SERVICE_UNAVAILABLE,
            ErrorCode::Internal => http::StatusCode::INTERNAL_SERVER_ERROR,
            ErrorCode::ResourceExhausted => http::StatusCode::TOO_MANY_REQUESTS,
            // 499 "client closed request" is a valid status code (100..=999).
            ErrorCode::Cancelled => http::StatusCode::from_u16(499).unwrap_or(http::StatusCode::BAD_REQUEST),
            ErrorCode::Unauthenticated => http::StatusCode::UNAUTHORIZED,
        }
    }
}

impl ApiError {
    /// Its code.
    pub fn code(&self) -> ErrorCode {
        match self {
            ApiError::InvalidArgument(_) => ErrorCode::InvalidArgument,
            ApiError::NotFound(_) => ErrorCode::NotFound,
            ApiError::FailedPrecondition(_) => ErrorCode::FailedPrecondition,
            ApiError::PermissionDenied(_) => ErrorCode::PermissionDenied,
            ApiError::Unavailable(_) => ErrorCode::Unavailable,
            ApiError::Internal(_) => ErrorCode::Internal,
            ApiError::ResourceExhausted(_) => ErrorCode::ResourceExhausted,
            ApiError::Cancelled(_) => ErrorCode::Cancelled,
            ApiError::Unauthenticated(_) => ErrorCode::Unauthenticated,
            ApiError::Aborted(_) => ErrorCode::Aborted,
        }
    }

    /// An error of `code` saying `message`.
    pub fn new(code: ErrorCode, message: String) -> Self {
        match code {
            ErrorCode::InvalidArgument => ApiError::InvalidArgument(message),
            ErrorCode::NotFound => ApiError::NotFound(message),
            ErrorCode::FailedPrecondition => ApiError::FailedPrecondition(message),
            ErrorCode::PermissionDenied => ApiError::PermissionDenied(message),
            ErrorCode::Unavailable => ApiError::Unavailable(message),
            ErrorCode::Internal => ApiError::Internal(message),
            ErrorCode::ResourceExhausted => ApiError::ResourceExhausted(message),
            ErrorCode::Cancelled => ApiError::Cancelled(message),
            ErrorCode::Unauthenticated => ApiError::Unauthenticated(message),
            ErrorCode::Aborted => ApiError::Aborted(message),
        }
    }

    /// What it says, as a client may see it: every absolute path cut to what a client may
    /// see ([`scrub_paths`]: the OS's errors name the server's files), then cut to
    /// [`MAX_STATUS_MESSAGE_BYTES`] at a character boundary. Both edges send only this.
    pub fn message(&self) -> String {
        bounded(scrub_paths(&self.to_string()))
    }
}

/// Longest status message sent, bytes: the message travels in an HTTP/2 header, and
/// clients refuse headers past a few KiB (a 20,000-character message once turned NOT_FOUND
/// into RESOURCE_EXHAUSTED "metadata size exceeds hard limit"). Messages quote at most
/// [`crate::base::limits::ECHO_CHARS`] characters of client input; this is the backstop.
pub const MAX_STATUS_MESSAGE_BYTES: usize = 2048;

/// `m`, cut to [`MAX_STATUS_MESSAGE_BYTES`] at a character boundary (`…` marks a cut).
pub fn bounded(mut m: String) -> String {
    if m.len() > MAX_STATUS_MESSAGE_BYTES {
        let mut cut = MAX_STATUS_MESSAGE_BYTES - 3;
        while !m.is_char_boundary(cut) {
            cut -= 1;
        }
        m.truncate(cut);
        m.push('…');
    }
    m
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
            IpcError::Cancelled => ApiError::Cancelled(e.to_string()),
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn no_message_shows_a_server_path() {
        // What "Too many open files" looked like on a recorded CreateSession (issue 24).
        let e = ApiError::Internal(
            "creating /srv/pamrc/data/recordings/s1-5/part-0.parquet: Too many open files (os error 24)".into(),
        );
        assert_eq!(
            e.message(),
            "creating recordings/s1-5/part-0.parquet: Too many open files (os error 24)"
        );
        // Rig ids with a slash (an arm's muscles) are not paths.
        let e = ApiError::NotFound("no rig arm-1/flexor".into());
        assert_eq!(e.message(), "no rig arm-1/flexor");
    }

    #[test]
    fn long_messages_are_cut_at_a_char_boundary() {
        let m = ApiError::NotFound(format!("no session `{}`", "ü".repeat(20_000))).message();
        assert!(m.len() <= MAX_STATUS_MESSAGE_BYTES);
        assert!(m.ends_with('…'));
    }

    /// The dashboard once answered RESOURCE_EXHAUSTED and CANCELLED with 500 while gRPC said
    /// what they were: every code has its own pair now, and both edges read it here.
    #[test]
    fn every_code_has_its_grpc_and_http_status_and_round_trips() {
        let want = [
            (ErrorCode::InvalidArgument, tonic::Code::InvalidArgument, 400),
            (ErrorCode::NotFound, tonic::Code::NotFound, 404),
            (ErrorCode::FailedPrecondition, tonic::Code::FailedPrecondition, 409),
            (ErrorCode::PermissionDenied, tonic::Code::PermissionDenied, 403),
            (ErrorCode::Unavailable, tonic::Code::Unavailable, 503),
            (ErrorCode::Internal, tonic::Code::Internal, 500),
            (ErrorCode::ResourceExhausted, tonic::Code::ResourceExhausted, 429),
            (ErrorCode::Cancelled, tonic::Code::Cancelled, 499),
            (ErrorCode::Unauthenticated, tonic::Code::Unauthenticated, 401),
            (ErrorCode::Aborted, tonic::Code::Aborted, 409),
        ];
        assert_eq!(want.len(), ErrorCode::ALL.len());
        for (code, grpc, http) in want {
            assert_eq!(code.grpc(), grpc, "{code:?}");
            assert_eq!(code.http().as_u16(), http, "{code:?}");
            let e = ApiError::new(code, "m".into());
            assert_eq!(e.code(), code);
            assert_eq!(e.message(), "m");
        }
    }
}
