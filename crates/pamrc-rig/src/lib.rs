//! # pamrc-rig
//!
//! The zenoh rig protocol of pamrc (design brief, "Rig protocol"): any [`Rig`] served on
//! zenoh, and any rig on zenoh driven behind the [`Rig`] trait. No gRPC here. The domain types
//! of [`pamrc_core::rig`] (the [`Rig`] trait, [`RigInfo`], [`StepCommand`], [`StepSamples`], …)
//! are re-exported at this crate's root, so `pamrc_rig::Rig` is the one trait.
//!
//! # Layout
//!
//! - [`topics`]: every key expression, with its payload type.
//! - [`session`]: zenoh configuration helpers (explicit endpoints, scouting off, TLS).
//! - [`acl`]: the lab router's access control over these keys, and certificate names.
//! - [`wire`]: validated conversions between the protobuf messages and the domain types.
//! - [`lease`]: the control lease rules.
//! - [`core`]: one served rig's protocol state: lease, safety rules, step bookkeeping.
//! - [`agent`]: [`agent::RigAgent`] serves local rigs over zenoh (lockstep or realtime).
//! - [`remote`]: [`remote::RemoteRig`] drives a rig over zenoh behind the [`Rig`] trait.
//! - [`discovery`]: list rigs alive, watch them appear and vanish.
//! - [`rtsched`]: real-time scheduling and memory locking for the threads that keep a
//!   realtime rig's time (the agent's clocks, a server's session threads).
//!
//! **Architecture invariant:** every zenoh key expression is built in [`topics`] and nowhere
//! else (the access-control rules of [`acl`] included); payloads are the messages of
//! `proto/pamrc/v1/rig.proto`, converted in [`wire`].

pub mod acl;
pub mod agent;
pub mod core;
pub mod discovery;
pub mod lease;
pub mod remote;
pub mod rtsched;
pub mod session;
pub mod topics;
pub mod wire;

pub use agent::{AgentOptions, RigAgent};
pub use core::SafetyConfig;
pub use discovery::{list_rigs, RigPresence, RigWatcher};
pub use pamrc_core::rig::*;
pub use remote::{RemoteOptions, RemoteRig, StepTiming};
pub use session::{NetError, TlsIdentity, TlsOptions, ZenohMode, ZenohOptions};
pub use wire::RigDescriptor;
