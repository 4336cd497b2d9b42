//! # pamrc-core
//!
//! The science of pamrc, physical reservoir computing on pneumatic artificial muscles (PAMs):
//! a digital twin of the muscle, the reservoir-computing core, information processing
//! capacity, the session engine, and the [`rig::Rig`] trait every muscle implements. Use it
//! alone to simulate the muscle, train readouts or compute IPC without any network stack.
//!
//! # Layout
//!
//! - [`cancel`]: cooperative cancellation flags polled by long computations (IPC, training).
//! - [`pam`]: the muscle model, its sensors and the digital twin ([`pam::PamTwin`]).
//! - [`rig`]: the [`rig::Rig`] trait and the types that cross it (`RigInfo`, `StepCommand`,
//!   `StepSamples`, `RigReset`, `RigError`). The zenoh protocol is the `pamrc-rig` crate.
//! - [`reservoir`]: input signals, time-multiplexing, ridge readout, open/closed loop, ESN and
//!   physical-model baselines, metrics, the regime classifier of closed-loop windows.
//! - [`ipc`]: information processing capacity of states driven by a scalar input
//!   (orthonormal bases, batched projection, surrogate / χ² thresholds). Pure numerics.
//! - [`session`]: reservoir sessions on one or more rigs as a synchronous engine (phases,
//!   multi-PAM states, open/closed switching, load schedules).
//!
//! **Architecture invariant:** this crate knows nothing of networks, async runtimes, gRPC,
//! zenoh or columnar files; `tests/layering.rs` at the workspace root fails if its dependency
//! closure gains one.
pub mod cancel;
pub mod ipc;
pub mod pam;
pub mod reservoir;
pub mod rig;
pub mod session;
