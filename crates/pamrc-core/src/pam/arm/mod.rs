//! The antagonistic arm (spec 8, an extension beyond the paper [E]): two §1 muscles pulling
//! on one revolute joint through a pulley, integrated together on one clock, each muscle
//! exposed as a [`crate::rig::Rig`] (`arm-1/flexor`, `arm-1/extensor`) whose samples also
//! carry the joint's angle and velocity.
//!
//! - [`params`]: [`ArmParams`], the joint's, pulley's and tendons' parameters with units.
//! - [`twin`]: [`ArmTwin`], the coupled equations (spec Eq. E1–E3 with elastic tendons),
//!   their integration and the sensors.
//! - [`rig`]: [`ArmRig`], one muscle of a shared arm behind the `Rig` trait; the arm steps
//!   once every muscle has its command for the step.

pub mod params;
pub mod rig;
pub mod twin;

pub use params::ArmParams;
pub use rig::{antagonistic, ArmRig, SharedArm};
pub use twin::{ArmMuscle, ArmState, ArmStepOut, ArmTwin, MUSCLES};
