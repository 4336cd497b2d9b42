//! # pamrc-proto
//!
//! The protobuf messages of `proto/pamrc/v1` (package `pamrc.v1`), generated once by
//! `build.rs` with protox (no system `protoc`) for every crate that speaks them: the zenoh
//! rig protocol (`pamrc-rig`, messages only), the gRPC server (`pamrc-server`) and the Rust
//! client (`pamrc-client`). With the `grpc` feature (off by default; the server and the client turn it on) the module also holds the
//! tonic clients and servers of `service.proto`.
//!
//! # Layout
//!
//! - [`v1`]: the generated messages (and services).
//! - [`FILE_DESCRIPTOR_SET`]: the encoded descriptors, for gRPC reflection.
//! - [`decode`], [`ProtoError`]: decoding bytes, and the error every validated conversion
//!   to a domain type uses (the conversions live with the domain: `pamrc_rig::wire`,
//!   `pamrc_server::convert`).

use prost::Message;
use thiserror::Error;

/// Messages (and, with the `grpc` feature, gRPC clients and servers) of package `pamrc.v1`.
#[allow(missing_docs, clippy::all, clippy::pedantic)]
pub mod v1 {
    include!(concat!(env!("OUT_DIR"), "/pamrc.v1.rs"));
}

/// Encoded `FileDescriptorSet` of every file under `proto/`, for gRPC reflection.
pub const FILE_DESCRIPTOR_SET: &[u8] = include_bytes!(concat!(env!("OUT_DIR"), "/pamrc_descriptor.bin"));

/// Errors of decoding or validating a protobuf message.
#[derive(Debug, Error, Clone, PartialEq)]
#[non_exhaustive]
pub enum ProtoError {
    /// The bytes are not a valid encoding of the message.
    #[error("cannot decode {message}: {reason}")]
    Decode {
        /// Message type.
        message: &'static str,
        /// Decoder's reason.
        reason: String,
    },
    /// A required field is missing or zero.
    #[error("{message}.{field} is missing: {hint}")]
    Missing {
        /// Message type.
        message: &'static str,
        /// Field name.
        field: &'static str,
        /// What to send.
        hint: &'static str,
    },
    /// A field has a value outside its domain.
    #[error("{message}.{field} is invalid: {reason}")]
    Invalid {
        /// Message type.
        message: &'static str,
        /// Field name.
        field: &'static str,
        /// What was wrong and what is allowed.
        reason: String,
    },
}

/// Decodes `bytes` as message `M`.
pub fn decode<M: Message + Default>(message: &'static str, bytes: &[u8]) -> Result<M, ProtoError> {
    M::decode(bytes).map_err(|e| ProtoError::Decode {
        message,
        reason: e.to_string(),
    })
}
