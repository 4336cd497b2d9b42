//! Driving a rig as a reservoir: open loop (external input), teacher forcing (open loop with
//! the target as input), and closed loop (paper Eq. 6: the readout's previous output,
//! clamped, is the next command). One [`ReservoirLoop`] can switch between them at any step.
//!
//! Causality (spec 2): ŷ_n uses the samples of step n (up to t_n + (L−1)δ) and becomes u_{n+1}.

use serde::{Deserialize, Serialize};

use super::multiplex::Multiplexer;
use super::ridge::Readout;
use super::ReservoirError;
use crate::rig::{Rig, StepCommand, StepSamples};

/// Paper Eq. 6 clamp range (u_min, u_max) = (0, 0.5) MPa.
pub const PAPER_CLAMP_MPA: [f64; 2] = [0.0, 0.5];

/// Paper Eq. 6: u_n = u_min if ŷ_{n−1} < u_min; ŷ_{n−1} inside; u_max if ŷ_{n−1} > u_max.
/// A non-finite ŷ holds `previous` (itself clamped), so no command ever leaves the range.
#[inline]
pub fn clamp_command(y_hat: f64, range_mpa: [f64; 2], previous_mpa: f64) -> f64 {
    let [lo, hi] = range_mpa;
    let v = if y_hat.is_finite() { y_hat } else { previous_mpa };
    if v.is_nan() {
        lo
    } else {
        v.clamp(lo, hi)
    }
}

/// What drives step n.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Drive {
    /// Open loop: this pressure, MPa.
    Open(f64),
    /// Closed loop: the clamped previous output.
    Closed,
}

/// One step as the reservoir saw it.
#[derive(Debug, Clone, PartialEq)]
pub struct StepRecord {
    /// Step index n.
    pub n: u64,
    /// Whether the step ran closed loop.
    pub closed: bool,
    /// Command u_n sent (after the loop's clamp, before the rig's own limits), MPa.
    pub u_mpa: f64,
    /// ŷ_n, if a readout is set.
    pub y_hat: Option<f64>,
    /// What the rig measured.
    pub samples: StepSamples,
}

/// A rig driven as a reservoir, switchable between open and closed loop at any step.
#[derive(Debug, Clone)]
pub struct ReservoirLoop {
    mux: Multiplexer,
    readout: Option<Readout>,
    clamp_mpa: [f64; 2],
    last_y_hat: Option<f64>,
    last_u_mpa: f64,
    state: Vec<f64>,
    n: u64,
}

impl ReservoirLoop {
    /// A loop over the state chosen by `mux`, closed-loop commands clamped to `clamp_mpa`.
    pub fn new(mux: Multiplexer, clamp_mpa: [f64; 2]) -> Result<Self, ReservoirError> {
        let [lo, hi] = clamp_mpa;
        if !(lo.is_finite() && hi.is_finite() && lo < hi) {
            return Err(ReservoirError::InvalidReadout(format!(
                "clamp range must be finite with u_min < u_max, got [{lo}, {hi}]"
            )));
        }
        let dim = mux.dim();
        Ok(Self {
            mux,
            readout: None,
            clamp_mpa,
            last_y_hat: None,
            last_u_mpa: lo,
            state: vec![0.0; dim],
            n: 0,
        })
    }

    /// Sets (or replaces) the readout; its width must match the state.
    pub fn set_readout(&mut self, readout: Readout) -> Result<(), ReservoirError> {
        if readout.dim != self.mux.dim() {
            return Err(ReservoirError::InvalidReadout(format!(
                "readout has {} weights per output but the state has {} variables",
                readout.dim,
                self.mux.dim()
            )));
        }
        // ŷ of the last step was computed with the old readout; recompute for the switch.
        self.last_y_hat = (self.n > 0).then(|| readout.predict(&self.state));
        self.readout = Some(readout);
        Ok(())
    }

    /// The multiplexer.
    pub fn multiplexer(&self) -> &Multiplexer {
        &self.mux
    }

    /// State x_n of the last step.
    pub fn state(&self) -> &[f64] {
        &self.state
    }

    /// ŷ of the last step.
    pub fn last_output(&self) -> Option<f64> {
        self.last_y_hat
    }

    /// Steps taken.
    pub fn steps(&self) -> u64 {
        self.n
    }

    /// The command a closed-loop step would send now.
    pub fn closed_loop_command(&self) -> Result<f64, ReservoirError> {
        match self.last_y_hat {
            Some(y) => Ok(clamp_command(y, self.clamp_mpa, self.last_u_mpa)),
            None => Err(ReservoirError::Precondition(
                "closed loop needs a trained readout and at least one step with it".into(),
            )),
        }
    }

    /// Runs one step: u_n from `drive`, the load change (if any) from this step on.
    pub fn step(&mut self, rig: &mut dyn Rig, drive: Drive, load_n: Option<f64>) -> Result<StepRecord, ReservoirError> {
        let (u, closed) = match drive {
            Drive::Open(u) => (u, false),
            Drive::Closed => (self.closed_loop_command()?, true),
        };
        let samples = rig.step(&StepCommand {
            pressure_mpa: u,
            load_n,
        })?;
        self.mux.check(&samples)?;
        self.mux.fill(&samples, &mut self.state);
        self.last_y_hat = self.readout.as_ref().map(|r| r.predict(&self.state));
        self.last_u_mpa = clamp_command(u, self.clamp_mpa, self.clamp_mpa[0]);
        let record = StepRecord {
            n: self.n,
            closed,
            u_mpa: u,
            y_hat: self.last_y_hat,
            samples,
        };
        self.n += 1;
        Ok(record)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::pam::PamTwin;
    use proptest::prelude::*;

    #[test]
    fn clamp_is_eq_6() {
        let r = PAPER_CLAMP_MPA;
        assert_eq!(clamp_command(-0.1, r, 0.2), 0.0);
        assert_eq!(clamp_command(0.3, r, 0.2), 0.3);
        assert_eq!(clamp_command(0.7, r, 0.2), 0.5);
        assert_eq!(clamp_command(f64::NAN, r, 0.2), 0.2);
        assert_eq!(clamp_command(f64::INFINITY, r, 0.2), 0.2);
        assert_eq!(clamp_command(f64::NAN, r, f64::NAN), 0.0);
    }

    #[test]
    fn closed_loop_needs_a_readout() {
        let mut twin = PamTwin::with_defaults(1);
        let mux = Multiplexer::new(twin.info(), &["pressure"]).unwrap();
        let mut lp = ReservoirLoop::new(mux, PAPER_CLAMP_MPA).unwrap();
        assert!(lp.step(&mut twin, Drive::Closed, None).is_err());
        lp.step(&mut twin, Drive::Open(0.3), None).unwrap();
        assert!(lp.step(&mut twin, Drive::Closed, None).is_err());
        let wrong = Readout::from_weights(3, vec![0.0; 3], vec![0.0]).unwrap();
        assert!(lp.set_readout(wrong).is_err());
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(48))]
        /// No closed-loop command ever leaves [u_min, u_max], whatever the readout.
        #[test]
        fn closed_loop_commands_stay_in_range(
            weights in prop::collection::vec(-1e6f64..1e6, 5),
            bias in -1e6f64..1e6,
            lo in 0.0f64..0.3,
            width in 0.01f64..0.3,
            steps in 1usize..12,
        ) {
            let mut twin = PamTwin::with_defaults(2);
            let mux = Multiplexer::new(twin.info(), &["resistance"]).unwrap();
            let range = [lo, lo + width];
            let mut lp = ReservoirLoop::new(mux, range).unwrap();
            lp.set_readout(Readout::from_weights(5, weights, vec![bias]).unwrap()).unwrap();
            lp.step(&mut twin, Drive::Open(0.3), None).unwrap();
            for _ in 0..steps {
                let rec = lp.step(&mut twin, Drive::Closed, None).unwrap();
                prop_assert!(rec.u_mpa >= range[0] && rec.u_mpa <= range[1], "{} outside {:?}", rec.u_mpa, range);
                prop_assert!(rec.samples.applied_pressure_mpa >= range[0] && rec.samples.applied_pressure_mpa <= range[1]);
            }
        }
    }
}
