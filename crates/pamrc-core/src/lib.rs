//! # pamrc
//!
//! Physical reservoir computing on pneumatic artificial muscles (PAMs): a digital twin of the
//! muscle, the reservoir-computing core, information processing capacity, the paper's
//! experiments, the zenoh rig protocol, and (in a later layer) the gRPC service.
//!
//! # Layout
//!
//! - [`pam`]: the muscle model, its sensors and the digital twin. Knows nothing of networks.
//! - [`rig`]: the [`rig::Rig`] trait every muscle implements and the types that cross it,
//!   and the zenoh rig protocol: key expressions ([`rig::topics`]), the agent that serves any
//!   rig ([`rig::RigAgent`]), the remote handle ([`rig::RemoteRig`]), leases, discovery.
//!   No gRPC here.
//! - [`proto`]: the generated protobuf messages of `proto/` (package `pamrc.v1`) and their
//!   validated conversions to the domain types.
//! - [`reservoir`]: input signals, time-multiplexing, ridge readout, open/closed loop, ESN and
//!   physical-model baselines, metrics. Knows nothing of networks.
//! - [`ipc`]: information processing capacity of states driven by a scalar input
//!   (orthonormal bases, batched projection, surrogate / χ² thresholds). Pure numerics.
//! - [`session`]: reservoir sessions on one or more rigs as a synchronous engine (phases,
//!   multi-PAM states, open/closed switching, load schedules). Knows nothing of networks.
//! - [`server`]: `pamrc serve`, the gRPC service over the rigs on zenoh: rig hub, session
//!   threads, recordings, analysis. Composes the rest.
//! - [`experiments`]: the paper's experiments as protocols over a [`rig::Rig`], with
//!   figures and `results.json`.
pub mod experiments;
pub mod ipc;
pub mod pam;
pub mod proto;
pub mod reservoir;
pub mod rig;
pub mod server;
pub mod session;
