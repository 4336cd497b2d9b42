//! Time-multiplexing (paper Eq. 3): the state of step n is the chosen sensors at all L
//! sub-samples, x_n = [s_{n,0}; …; s_{n,L−1}] (the "+1" bias of Eq. 3 is the readout's
//! intercept, see [`super::ridge`]).

use serde::{Deserialize, Serialize};

use super::ReservoirError;
use crate::rig::{RigInfo, StepSamples};

/// Which sensor columns of which rigs make up the state, and in what order.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Multiplexer {
    /// Names of the chosen sensors, in state order.
    pub sensors: Vec<String>,
    /// Column of each chosen sensor in the rig's samples.
    pub columns: Vec<usize>,
    /// L, sub-samples per step.
    pub subsamples: usize,
}

impl Multiplexer {
    /// Chooses `sensors` (by name) of a rig described by `info`.
    pub fn new(info: &RigInfo, sensors: &[&str]) -> Result<Self, ReservoirError> {
        if sensors.is_empty() {
            return Err(ReservoirError::InvalidFeatures("choose at least one sensor".into()));
        }
        let mut columns = Vec::with_capacity(sensors.len());
        for name in sensors {
            let col = info.sensor_index(name).ok_or_else(|| {
                let known: Vec<&str> = info.sensors.iter().map(|s| s.name.as_str()).collect();
                ReservoirError::InvalidFeatures(format!(
                    "rig {} has no sensor `{name}` (it has {})",
                    info.id,
                    known.join(", ")
                ))
            })?;
            if columns.contains(&col) {
                return Err(ReservoirError::InvalidFeatures(format!("sensor `{name}` chosen twice")));
            }
            columns.push(col);
        }
        Ok(Self {
            sensors: sensors.iter().map(|s| s.to_string()).collect(),
            columns,
            subsamples: info.subsamples,
        })
    }

    /// Dimension of the state, M·L (without the bias).
    pub fn dim(&self) -> usize {
        self.columns.len() * self.subsamples
    }

    /// Names of the state variables, `sensor[k]`, in state order.
    pub fn variable_names(&self) -> Vec<String> {
        (0..self.subsamples)
            .flat_map(|k| self.sensors.iter().map(move |s| format!("{s}[{k}]")))
            .collect()
    }

    /// Writes x_n (Eq. 3, sub-sample major) into `out[..dim]`.
    #[inline]
    pub fn fill(&self, samples: &StepSamples, out: &mut [f64]) {
        let m = self.columns.len();
        for k in 0..self.subsamples {
            for (j, &col) in self.columns.iter().enumerate() {
                out[k * m + j] = samples.get(k, col);
            }
        }
    }

    /// x_n as a new vector.
    pub fn state(&self, samples: &StepSamples) -> Vec<f64> {
        let mut out = vec![0.0; self.dim()];
        self.fill(samples, &mut out);
        out
    }

    /// Checks that `samples` has the shape this multiplexer expects.
    pub fn check(&self, samples: &StepSamples) -> Result<(), ReservoirError> {
        let max_col = self.columns.iter().copied().max().unwrap_or(0);
        if samples.subsamples() != self.subsamples || max_col >= samples.sensors {
            return Err(ReservoirError::InvalidFeatures(format!(
                "samples are {} x {}, expected {} sub-samples with column {max_col}",
                samples.subsamples(),
                samples.sensors,
                self.subsamples
            )));
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::pam::PamTwin;
    use crate::rig::{Rig, StepCommand};

    #[test]
    fn state_is_sub_sample_major() {
        let mut twin = PamTwin::with_defaults(1);
        let mux = Multiplexer::new(twin.info(), &["pressure", "resistance"]).unwrap();
        assert_eq!(mux.dim(), 10);
        let s = twin.step(&StepCommand::pressure(0.4)).unwrap();
        let x = mux.state(&s);
        assert_eq!(x[0], s.get(0, 0));
        assert_eq!(x[1], s.get(0, 3));
        assert_eq!(x[2], s.get(1, 0));
        assert_eq!(x[9], s.get(4, 3));
        assert_eq!(mux.variable_names()[3], "resistance[1]");
    }

    #[test]
    fn unknown_or_repeated_sensors_are_refused() {
        let twin = PamTwin::with_defaults(1);
        assert!(Multiplexer::new(twin.info(), &["temperature"]).is_err());
        assert!(Multiplexer::new(twin.info(), &["length", "length"]).is_err());
        assert!(Multiplexer::new(twin.info(), &[]).is_err());
    }
}
