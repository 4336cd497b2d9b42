//! # domain: the lab's rules over the state
//!
//! - [`rigs`]: discovery, grants, telemetry fan-out, leased handles ([`rigs::RigHub`]),
//!   pools of equivalent rigs ([`rigs::pools`]).
//! - [`bookings`]: reservations of rigs and pools for a window, and who may use a rig when.
//! - [`sessions`]: one owner thread per session around an `Engine` ([`sessions::SessionHub`]).
//! - [`analysis`]: IPC and bifurcation diagrams of recordings, bounded and cancellable.
//! - [`convert`]: the validated domain values of proto messages (phases, signals, loads,
//!   ridge): the queue converts a stored protocol when its item runs, so conversion is a
//!   domain service, not only an edge one.
//! - [`auth`]: API keys, the key cache, the server's authentication mode.
//! - [`access`]: who may see which recording and readout.
//! - [`takeover`]: the announcements that end a session's streams (admin stop, expiry).
//! - [`readouts`]: the readout document format.
//! - [`queue`]: the experiment queue's owner task and runner, behind its [`queue::Host`].
//! - [`app`]: [`App`], the one state struct, with the use cases both edges call.
//!
//! **Architecture invariant:** the domain imports `base` and `state`, never `edge`; its
//! modules import each other in one direction (the order of `tests/layering.rs`), and no
//! tonic or axum type crosses it: errors are [`crate::base::ApiError`], mapped once at
//! each edge.

pub mod access;
pub mod analysis;
pub mod app;
pub mod auth;
pub mod bookings;
pub mod convert;
pub mod queue;
pub mod readouts;
pub mod rigs;
pub mod sessions;
pub mod takeover;

pub use app::{Acting, App};
