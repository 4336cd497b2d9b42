//! Rigs: the [`Rig`] trait every muscle implements (the in-process twin, a rig over zenoh,
//! hardware), and the types that cross it. This module knows nothing of networks; the zenoh
//! rig protocol is the `pamrc-rig` crate, which re-exports everything here.
//!
//! Step semantics (paper Eq. 1-3, design brief): step `n` holds pressure `u_n` for `tau`; the
//! rig reads all M sensors at `t_n + k·tau/L`, `k = 0..L-1`, the first read just before `u_n`
//! takes effect.

use serde::{Deserialize, Serialize};
use thiserror::Error;

/// Whether a rig is a simulation or a muscle on a bench.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum RigKind {
    /// The digital twin of [`crate::pam`].
    Simulated,
    /// Hardware behind a lab's agent.
    Hardware,
}

/// How a rig advances in time.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum TimingMode {
    /// The rig integrates step `n` when command `seq = n` arrives: as fast as the CPU allows.
    #[default]
    Lockstep,
    /// The rig advances every `tau` on its own clock and applies the newest command.
    Realtime,
}

/// One sensor channel of a rig.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct SensorInfo {
    /// Channel name, e.g. `pressure`.
    pub name: String,
    /// Unit of the readings, e.g. `MPa`.
    pub unit: String,
}

impl SensorInfo {
    /// A channel called `name` measured in `unit`.
    pub fn new(name: &str, unit: &str) -> Self {
        Self {
            name: name.to_string(),
            unit: unit.to_string(),
        }
    }
}

/// What a rig is and what it accepts.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RigInfo {
    /// Rig id, unique on the network.
    pub id: String,
    /// Simulated or hardware.
    pub kind: RigKind,
    /// The M sensor channels, in the column order of [`StepSamples::values`].
    pub sensors: Vec<SensorInfo>,
    /// Input interval τ, s.
    pub tau_s: f64,
    /// L: sub-samples per step.
    pub subsamples: usize,
    /// `[u_min, u_max]`: commands outside are clamped, MPa.
    pub pressure_limits_mpa: [f64; 2],
    /// Settable external load range, N.
    pub load_limits_n: [f64; 2],
    /// Lockstep or realtime.
    pub timing: TimingMode,
}

impl RigInfo {
    /// Column of the sensor called `name`.
    pub fn sensor_index(&self, name: &str) -> Option<usize> {
        self.sensors.iter().position(|s| s.name == name)
    }
}

/// One step's command.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StepCommand {
    /// Control pressure u_n held over the step, MPa.
    pub pressure_mpa: f64,
    /// New external load F₀ from this step on, N; `None` keeps the current load.
    pub load_n: Option<f64>,
}

impl StepCommand {
    /// Pressure only, load unchanged.
    pub fn pressure(pressure_mpa: f64) -> Self {
        Self {
            pressure_mpa,
            load_n: None,
        }
    }
}

/// Flags a rig attaches to a step.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
pub struct StepFlags {
    /// The commanded pressure was outside the rig's limits and was clamped.
    pub clamped: bool,
    /// Realtime only: the command missed its step boundary; the previous pressure was held.
    pub late: bool,
    /// Arm only (spec 8): the muscle's tendon went slack (carried no tension) at some
    /// instant of the step, so the muscle moved on its own.
    #[serde(default)]
    pub slack: bool,
}

/// The joint of an arm during one step (spec 8): one value per sub-sample, read at the same
/// instants as [`StepSamples::values`]' rows. Every muscle of the arm carries the same joint.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct JointSamples {
    /// Joint angle θ at t_n + kτ/L, rad (+ = flexion).
    pub angle_rad: Vec<f64>,
    /// Angular velocity θ̇ at t_n + kτ/L, rad s⁻¹.
    pub velocity_rad_per_s: Vec<f64>,
}

/// What a rig measured during one step.
#[derive(Debug, Clone, PartialEq)]
pub struct StepSamples {
    /// Step index n.
    pub seq: u64,
    /// Step start time t_n since the rig's last reset, s.
    pub t_s: f64,
    /// Pressure actually applied (after clamping), MPa.
    pub applied_pressure_mpa: f64,
    /// External load F₀ in effect during the step, N.
    pub load_n: f64,
    /// M, the number of sensor channels.
    pub sensors: usize,
    /// L x M readings, sub-sample major: `values[k * M + m]` is sensor m at t_n + kτ/L.
    pub values: Vec<f64>,
    /// Clamped / late / slack.
    pub flags: StepFlags,
    /// The joint the muscle pulls on, for a muscle of an arm; `None` for a lone muscle.
    pub joint: Option<JointSamples>,
}

impl StepSamples {
    /// L, the number of sub-samples.
    pub fn subsamples(&self) -> usize {
        self.values.len().checked_div(self.sensors).unwrap_or(0)
    }

    /// Reading of sensor `m` at sub-sample `k`.
    #[inline]
    pub fn get(&self, k: usize, m: usize) -> f64 {
        self.values[k * self.sensors + m]
    }
}

/// A reset request: a simulated rig restarts its state and its noise streams; hardware may
/// refuse.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RigReset {
    /// Master seed of the rig's noise streams.
    pub seed: u64,
    /// New input interval τ, s; `None` keeps the current one.
    pub tau_s: Option<f64>,
    /// External load F₀ after the reset, N; `None` keeps the current one.
    pub load_n: Option<f64>,
}

impl RigReset {
    /// Reset to `seed`, keeping τ and the load.
    pub fn seed(seed: u64) -> Self {
        Self {
            seed,
            tau_s: None,
            load_n: None,
        }
    }
}

/// Errors at the rig boundary.
#[derive(Debug, Error, Clone, PartialEq)]
#[non_exhaustive]
pub enum RigError {
    /// A command or setting was rejected; the message says what to fix.
    #[error("rig {rig}: {reason}")]
    Rejected {
        /// Rig id.
        rig: String,
        /// What was wrong.
        reason: String,
    },
    /// The rig does not support the request (e.g. a hardware rig refusing a reset).
    #[error("rig {rig} does not support {what}")]
    Unsupported {
        /// Rig id.
        rig: String,
        /// The refused request.
        what: String,
    },
    /// The rig vanished from the network.
    #[error("rig {0} lost")]
    Lost(String),
    /// No answer within the deadline.
    #[error("rig {rig}: no answer within {timeout_ms} ms")]
    Timeout {
        /// Rig id.
        rig: String,
        /// Deadline, ms.
        timeout_ms: u64,
    },
    /// The caller does not hold the rig's control lease.
    #[error("rig {rig}: {reason}")]
    Lease {
        /// Rig id.
        rig: String,
        /// Why.
        reason: String,
    },
    /// Transport or protocol failure.
    #[error("rig {rig}: {reason}")]
    Transport {
        /// Rig id.
        rig: String,
        /// Why.
        reason: String,
    },
}

/// What [`Rig::begin_step`] did with a command.
#[derive(Debug, Clone, PartialEq)]
pub enum StepStart {
    /// The step was taken; here are its samples.
    Done(StepSamples),
    /// The step waits for something else (the other muscles of an arm, or the rig's answer
    /// over the network); [`Rig::finish_step`] waits for it, [`Rig::poll_step`] asks.
    Pending,
}

/// A muscle that can be stepped: the in-process twin, a remote rig over zenoh, or hardware.
/// Experiments are written against this trait only.
///
/// K rigs stepped together (a session) hand every rig its command with
/// [`Rig::begin_step`] before they wait for any samples with [`Rig::finish_step`], so rigs
/// that step on one clock (the muscles of an arm, spec 8) see all their commands of a step
/// before they integrate it, and K rigs over a network step in parallel. A lone muscle only
/// needs [`Rig::step`]: the defaults of the other three take the step at once.
pub trait Rig: Send {
    /// What the rig is: sensors, τ, L, limits.
    fn info(&self) -> &RigInfo;

    /// Applies one step: holds `command.pressure_mpa` (clamped to the rig's limits) for τ,
    /// reads L x M samples. Non-finite values and out-of-range loads are rejected.
    fn step(&mut self, command: &StepCommand) -> Result<StepSamples, RigError>;

    /// Restarts the rig (state, noise streams, optionally τ and load).
    fn reset(&mut self, reset: &RigReset) -> Result<(), RigError>;

    /// Hands over the command of the next step. The default takes the step at once.
    fn begin_step(&mut self, command: &StepCommand) -> Result<StepStart, RigError> {
        self.step(command).map(StepStart::Done)
    }

    /// The samples of a pending step if they are ready, without waiting or forcing.
    fn poll_step(&mut self) -> Result<Option<StepSamples>, RigError> {
        Ok(None)
    }

    /// Waits for (or forces) the samples of the step begun by [`Rig::begin_step`] that
    /// returned [`StepStart::Pending`].
    fn finish_step(&mut self) -> Result<StepSamples, RigError> {
        Err(RigError::Unsupported {
            rig: self.info().id.clone(),
            what: "finish_step without a pending step (call begin_step first)".into(),
        })
    }

    /// The name of the group of rigs this one steps together with on one clock (the arm's
    /// id for the muscles of an arm); `None` for a rig that steps alone.
    fn coupling(&self) -> Option<&str> {
        None
    }
}

impl<R: Rig + ?Sized> Rig for Box<R> {
    fn info(&self) -> &RigInfo {
        (**self).info()
    }
    fn step(&mut self, command: &StepCommand) -> Result<StepSamples, RigError> {
        (**self).step(command)
    }
    fn reset(&mut self, reset: &RigReset) -> Result<(), RigError> {
        (**self).reset(reset)
    }
    fn begin_step(&mut self, command: &StepCommand) -> Result<StepStart, RigError> {
        (**self).begin_step(command)
    }
    fn poll_step(&mut self) -> Result<Option<StepSamples>, RigError> {
        (**self).poll_step()
    }
    fn finish_step(&mut self) -> Result<StepSamples, RigError> {
        (**self).finish_step()
    }
    fn coupling(&self) -> Option<&str> {
        (**self).coupling()
    }
}
