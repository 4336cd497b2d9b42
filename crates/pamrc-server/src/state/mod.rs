//! # state: what the server keeps, and the pool that does long work on it
//!
//! - [`store`]: the SQLite state store (keys, audit log, visibility, the queue's tables;
//!   migrations; its owner thread), the only module with SQL.
//! - [`recording`]: recordings in the data directory (format, writer, catalog and
//!   retention, replay).
//! - [`jobs`]: the bounded, cancellable pool of long work (IPC, analysis, exports, resets,
//!   signal generation, training).
//!
//! **Architecture invariant:** this layer imports only `base` (`tests/layering.rs`): it
//! knows nothing of sessions, rigs, principals' rules or the edges.

pub mod jobs;
pub mod recording;
pub mod store;
