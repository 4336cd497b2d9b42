//! # edge: how the world reaches the server
//!
//! - [`grpc`]: the tonic services (one file per service), the one preamble of every call,
//!   admission, message sizes, the auth layer, streams.
//! - [`web`]: the dashboard (axum on the same runtime): pages, JSON, live streams, login,
//!   controls.
//! - [`metrics`]: `/metrics` and the tower layer counting RPCs.
//! - [`tls`]: the gRPC listener's TLS.
//! - [`conn`]: the connection budgets of both listeners (per listener within the fd limit,
//!   per peer, first bytes within the header timeout) and the fd limit itself.
//! - [`idle`]: which gRPC connections have no call in flight, and for how long (the idle
//!   timeout that [`conn`] applies).
//!
//! **Architecture invariant:** the edges only wire: a request is validated and converted,
//! then a use case of [`crate::domain::App`] (or a read of a hub) answers it, and its
//! [`crate::base::ApiError`] is mapped once — to a gRPC status by `grpc::status_of`, to an
//! HTTP answer by `web::api::web_error`, both from the error's one code. Nothing imports
//! the edge but the composition in `lib.rs`.

pub mod conn;
pub mod grpc;
pub mod idle;
pub mod metrics;
pub mod tls;
pub mod web;
