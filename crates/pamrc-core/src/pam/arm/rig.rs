//! One muscle of a shared [`ArmTwin`] behind the [`Rig`] trait.
//!
//! The muscles of an arm step on one clock: step n is integrated once every muscle has its
//! command for step n ([`Rig::begin_step`]), so a session that hands all its rigs their
//! commands before it waits ([`crate::session::Engine`], the rig agent over zenoh) moves
//! both muscles together. A muscle whose samples are asked for ([`Rig::finish_step`], or a
//! plain [`Rig::step`]) before the others have their commands forces the step: the others
//! hold their previous pressure for it, as a muscle nobody commands would on a bench, and
//! their samples of that step are dropped.

use std::sync::{Arc, Mutex, MutexGuard, PoisonError};

use super::params::ArmParams;
use super::twin::{ArmMuscle, ArmStepOut, ArmTwin, MUSCLES};
use crate::pam::twin::SENSOR_COUNT;
use crate::pam::{PamError, PamTwin};
use crate::rig::{JointSamples, Rig, RigError, RigInfo, RigReset, StepCommand, StepFlags, StepSamples, StepStart};

/// A validated command waiting for the arm's step.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Queued {
    pressure_mpa: f64,
    clamped: bool,
}

/// The arm and the commands and samples of its current step, shared by its muscles' rigs.
#[derive(Debug)]
struct Shared {
    arm: ArmTwin,
    id: String,
    queued: [Option<Queued>; MUSCLES],
    ready: [Option<StepSamples>; MUSCLES],
    /// The pressure each muscle applied last (held when a step is forced without it), MPa.
    last_mpa: [f64; MUSCLES],
    out: ArmStepOut,
}

impl Shared {
    /// Integrates the step with the queued commands (others hold their last pressure) and
    /// leaves every muscle's samples in `ready`.
    fn step(&mut self) {
        let seq = self.arm.seq();
        let t_s = seq as f64 * self.arm.params().muscle.tau_s;
        let mut u = self.last_mpa;
        let mut clamped = [false; MUSCLES];
        for ((queued, u), clamped) in self.queued.iter_mut().zip(&mut u).zip(&mut clamped) {
            if let Some(q) = queued.take() {
                *u = q.pressure_mpa;
                *clamped = q.clamped;
            }
        }
        self.arm.advance(u, &mut self.out);
        self.last_mpa = u;
        let joint = JointSamples {
            angle_rad: self.out.angle_rad.clone(),
            velocity_rad_per_s: self.out.velocity_rad_per_s.clone(),
        };
        for m in ArmMuscle::ALL {
            let i = m.index();
            self.ready[i] = Some(StepSamples {
                seq,
                t_s,
                applied_pressure_mpa: u[i],
                load_n: self.arm.extra_load_n(m),
                sensors: SENSOR_COUNT,
                values: self.out.values[i].clone(),
                flags: StepFlags {
                    clamped: clamped[i],
                    late: false,
                    slack: self.out.slack[i],
                },
                joint: Some(joint.clone()),
            });
        }
    }
}

/// An arm shared by its muscles' rigs; [`SharedArm::rigs`] makes them.
#[derive(Debug, Clone)]
pub struct SharedArm {
    shared: Arc<Mutex<Shared>>,
}

impl SharedArm {
    /// The arm `id` with checked `params`, noise seeded by `seed`.
    pub fn new(id: &str, params: ArmParams, seed: u64) -> Result<Self, PamError> {
        check_id(id)?;
        let out = ArmStepOut::new(params.muscle.subsamples);
        let arm = ArmTwin::new(params, seed)?;
        let p0 = arm.params().pretension_pressure_mpa;
        Ok(Self {
            shared: Arc::new(Mutex::new(Shared {
                arm,
                id: id.to_string(),
                queued: [None; MUSCLES],
                ready: [None, None],
                last_mpa: [p0; MUSCLES],
                out,
            })),
        })
    }

    fn lock(&self) -> MutexGuard<'_, Shared> {
        // A panic while stepping leaves the arm as it was before the step.
        self.shared.lock().unwrap_or_else(PoisonError::into_inner)
    }

    /// The rigs of the flexor and the extensor, ids `{id}/flexor` and `{id}/extensor`.
    pub fn rigs(&self) -> [ArmRig; MUSCLES] {
        ArmMuscle::ALL.map(|m| ArmRig::new(self.clone(), m))
    }

    /// Runs `f` on the arm (e.g. to read its state or set a muscle's extra load between
    /// steps).
    pub fn with_arm<R>(&self, f: impl FnOnce(&mut ArmTwin) -> R) -> R {
        f(&mut self.lock().arm)
    }
}

fn check_id(id: &str) -> Result<(), PamError> {
    if id.is_empty() || id.contains(['/', '*', '$', '#', '?']) || id.chars().any(char::is_whitespace) {
        return Err(PamError::InvalidParam {
            field: "id".into(),
            reason: format!("an arm id is one key segment without spaces or any of / * $ # ? (e.g. arm-1), got {id:?}"),
        });
    }
    Ok(())
}

/// The two rigs of a new antagonistic arm `id` (`{id}/flexor`, `{id}/extensor`).
pub fn antagonistic(id: &str, params: ArmParams, seed: u64) -> Result<[ArmRig; MUSCLES], PamError> {
    Ok(SharedArm::new(id, params, seed)?.rigs())
}

/// One muscle of a [`SharedArm`], a [`Rig`] with id `{arm}/{muscle}`.
#[derive(Debug, Clone)]
pub struct ArmRig {
    arm: SharedArm,
    muscle: ArmMuscle,
    info: RigInfo,
    coupling: String,
}

impl ArmRig {
    fn new(arm: SharedArm, muscle: ArmMuscle) -> Self {
        let (id, p) = {
            let s = arm.lock();
            (s.id.clone(), s.arm.params().muscle.clone())
        };
        let info = PamTwin::describe(&format!("{id}/{}", muscle.name()), &p);
        Self {
            arm,
            muscle,
            info,
            coupling: id,
        }
    }

    /// Which muscle this is.
    pub fn muscle(&self) -> ArmMuscle {
        self.muscle
    }

    /// The arm this muscle belongs to.
    pub fn arm(&self) -> &SharedArm {
        &self.arm
    }

    fn reject(&self, reason: String) -> RigError {
        RigError::Rejected {
            rig: self.info.id.clone(),
            reason,
        }
    }
}

impl Rig for ArmRig {
    fn info(&self) -> &RigInfo {
        &self.info
    }

    fn step(&mut self, command: &StepCommand) -> Result<StepSamples, RigError> {
        match self.begin_step(command)? {
            StepStart::Done(s) => Ok(s),
            StepStart::Pending => self.finish_step(),
        }
    }

    fn begin_step(&mut self, command: &StepCommand) -> Result<StepStart, RigError> {
        let (u, clamped) = PamTwin::validate_command(&self.info, command).map_err(|r| self.reject(r))?;
        let i = self.muscle.index();
        let mut s = self.arm.lock();
        if s.queued[i].is_some() {
            return Err(self.reject(format!(
                "step {} already has this muscle's command; wait for its samples first",
                s.arm.seq()
            )));
        }
        if let Some(load) = command.load_n {
            s.arm.set_extra_load_n(self.muscle, load);
        }
        // Samples of a step this muscle was not commanded for are nobody's.
        s.ready[i] = None;
        s.queued[i] = Some(Queued {
            pressure_mpa: u,
            clamped,
        });
        if s.queued.iter().all(Option::is_some) {
            s.step();
        }
        Ok(StepStart::Pending)
    }

    fn poll_step(&mut self) -> Result<Option<StepSamples>, RigError> {
        Ok(self.arm.lock().ready[self.muscle.index()].take())
    }

    fn finish_step(&mut self) -> Result<StepSamples, RigError> {
        let i = self.muscle.index();
        let mut s = self.arm.lock();
        if s.ready[i].is_none() {
            if s.queued[i].is_none() {
                return Err(RigError::Unsupported {
                    rig: self.info.id.clone(),
                    what: "finish_step without a pending step (call begin_step first)".into(),
                });
            }
            // The others have no command for this step: they hold their pressure.
            s.step();
            for (j, ready) in s.ready.iter_mut().enumerate() {
                if j != i {
                    *ready = None;
                }
            }
        }
        s.ready[i].take().ok_or_else(|| RigError::Transport {
            rig: self.info.id.clone(),
            reason: "the arm's step left no samples for this muscle".into(),
        })
    }

    fn reset(&mut self, reset: &RigReset) -> Result<(), RigError> {
        if let Some(load) = reset.load_n {
            let [lo, hi] = self.info.load_limits_n;
            if !load.is_finite() || load < lo || load > hi {
                return Err(self.reject(format!("reset load must be within [{lo}, {hi}] N, got {load}")));
            }
        }
        let mut s = self.arm.lock();
        if let Some(tau) = reset.tau_s {
            s.arm.set_tau_s(tau).map_err(|e| self.reject(e.to_string()))?;
            self.info.tau_s = tau;
        }
        if let Some(load) = reset.load_n {
            s.arm.set_extra_load_n(self.muscle, load);
        }
        // A reset of either muscle restarts the whole arm (one state, one clock).
        let seed = reset.seed;
        s.arm.restart(seed);
        s.queued = [None; MUSCLES];
        s.ready = [None, None];
        s.last_mpa = [s.arm.params().pretension_pressure_mpa; MUSCLES];
        Ok(())
    }

    fn coupling(&self) -> Option<&str> {
        Some(&self.coupling)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ids_and_coupling() {
        let [f, e] = antagonistic("arm-1", ArmParams::default(), 1).unwrap();
        assert_eq!(f.info().id, "arm-1/flexor");
        assert_eq!(e.info().id, "arm-1/extensor");
        assert_eq!(f.coupling(), Some("arm-1"));
        assert!(antagonistic("a/b", ArmParams::default(), 1).is_err());
        assert!(antagonistic("", ArmParams::default(), 1).is_err());
    }

    #[test]
    fn begin_both_then_finish_equals_the_arm_stepped_directly() {
        let [mut f, mut e] = antagonistic("arm-1", ArmParams::default(), 3).unwrap();
        let mut twin = ArmTwin::new(ArmParams::default(), 3).unwrap();
        let mut out = ArmStepOut::new(5);
        for n in 0..4 {
            let (uf, ue) = (0.3 + 0.05 * n as f64, 0.25);
            assert_eq!(f.begin_step(&StepCommand::pressure(uf)).unwrap(), StepStart::Pending);
            assert!(f.poll_step().unwrap().is_none(), "the arm waits for the extensor");
            e.begin_step(&StepCommand::pressure(ue)).unwrap();
            let sf = f.finish_step().unwrap();
            let se = e.poll_step().unwrap().unwrap();
            twin.advance([uf, ue], &mut out);
            assert_eq!(sf.values, out.values[0]);
            assert_eq!(se.values, out.values[1]);
            assert_eq!(sf.seq, n);
            assert_eq!(sf.joint.as_ref().unwrap().angle_rad, out.angle_rad);
            assert_eq!(sf.joint, se.joint);
        }
    }

    #[test]
    fn a_lone_step_holds_the_other_muscle() {
        let [mut f, mut e] = antagonistic("arm-1", ArmParams::default(), 3).unwrap();
        let s = f.step(&StepCommand::pressure(0.5)).unwrap();
        assert_eq!(s.seq, 0);
        // The extensor's samples of step 0 were dropped; its next step is the arm's step 1.
        assert!(e.poll_step().unwrap().is_none());
        let s = e.step(&StepCommand::pressure(0.3)).unwrap();
        assert_eq!(s.seq, 1);
        assert!(e.finish_step().is_err(), "nothing pending");
        assert!(f.begin_step(&StepCommand::pressure(f64::NAN)).is_err());
        f.begin_step(&StepCommand::pressure(0.3)).unwrap();
        assert!(f.begin_step(&StepCommand::pressure(0.3)).is_err(), "twice for one step");
    }

    #[test]
    fn reset_restarts_the_whole_arm() {
        let [mut f, mut e] = antagonistic("arm-1", ArmParams::default(), 3).unwrap();
        let run = |f: &mut ArmRig, e: &mut ArmRig| {
            (0..3)
                .map(|_| {
                    f.begin_step(&StepCommand::pressure(0.4)).unwrap();
                    e.begin_step(&StepCommand::pressure(0.2)).unwrap();
                    (f.finish_step().unwrap(), e.finish_step().unwrap())
                })
                .collect::<Vec<_>>()
        };
        let first = run(&mut f, &mut e);
        e.reset(&RigReset::seed(3)).unwrap();
        assert_eq!(run(&mut f, &mut e), first);
    }
}
