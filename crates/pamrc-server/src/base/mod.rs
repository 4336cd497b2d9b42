//! # base: what every layer shares, importing nothing of the crate above it
//!
//! - [`error`]: [`ApiError`] and its [`ErrorCode`], which knows both its gRPC and HTTP status.
//! - [`limits`]: every cost limit (named default, reason, `pamrc serve` flag) and the
//!   helpers that word a refusal.
//! - [`quota`]: per-caller token buckets and held counts (rate, open streams).
//! - [`model`]: the shared model types: [`Principal`], [`Role`], scopes, [`Visibility`],
//!   [`ItemState`], session state names.
//! - [`clock`]: the wall clock in the units stored and sent.
//! - [`files`]: atomic, durable writes of the data directory.
//! - [`redact`]: messages without the server's paths.
//! - [`ids`]: session ids unique across restarts.
//!
//! **Architecture invariant:** nothing here imports `state`, `domain` or `edge`
//! (`tests/layering.rs`).

pub mod clock;
pub mod error;
pub mod files;
pub mod ids;
pub mod limits;
pub mod model;
pub mod quota;
pub mod redact;

pub use error::ApiError;
pub use model::{ItemState, Principal, Role, Visibility};
