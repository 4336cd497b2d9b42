//! What a fit minimises.

use std::collections::BTreeMap;

use pamrc_core::pam::{PamParams, Sensor};

use super::recording::Recording;
use super::replay::{replay, sensor_fit};
use super::CalibrateError;

/// The loss of one parameter set and the named parts it is made of (per-sensor NMSE, the
/// paper's figures, ...).
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct Evaluation {
    /// The number minimised.
    pub loss: f64,
    /// Named parts, for reports and sensitivities.
    pub parts: BTreeMap<String, f64>,
}

/// A loss over parameter sets.
pub trait Objective: Sync {
    /// Evaluates `params` (already checked).
    fn evaluate(&self, params: &PamParams) -> Result<Evaluation, CalibrateError>;

    /// One line on what is minimised, for reports.
    fn describe(&self) -> String;
}

/// Default steps left out of a recording's NMSE while the twin forgets its start.
pub const DEFAULT_WARMUP_STEPS: usize = 20;

/// A recording's sensors: the mean over the fitted sensors of their NMSE between the
/// replayed twin and the recording (each sensor counts equally, whatever its unit).
#[derive(Debug, Clone)]
pub struct RecordingObjective {
    /// The recording.
    pub recording: Recording,
    /// Sensors in the loss (all the recording's twin sensors that vary, when empty).
    pub sensors: Vec<Sensor>,
    /// Steps left out at the start.
    pub warmup_steps: usize,
}

impl RecordingObjective {
    /// Over every sensor of `recording` the twin has, after [`DEFAULT_WARMUP_STEPS`].
    pub fn new(recording: Recording) -> Self {
        Self {
            recording,
            sensors: Vec::new(),
            warmup_steps: DEFAULT_WARMUP_STEPS,
        }
    }

    /// Per-sensor fits of `params`, every sensor of the recording the twin has.
    pub fn sensor_fits(
        &self,
        params: &PamParams,
    ) -> Result<BTreeMap<Sensor, super::replay::SensorFit>, CalibrateError> {
        let predicted = replay(&self.recording, params)?;
        sensor_fit(&self.recording, &predicted, self.warmup_steps)
    }
}

impl Objective for RecordingObjective {
    fn evaluate(&self, params: &PamParams) -> Result<Evaluation, CalibrateError> {
        let fits = self.sensor_fits(params)?;
        let used: Vec<(&Sensor, f64)> = fits
            .iter()
            .filter(|(s, _)| self.sensors.is_empty() || self.sensors.contains(s))
            .map(|(s, f)| (s, f.nmse))
            .collect();
        if used.is_empty() {
            return Err(CalibrateError::Recording(format!(
                "{}: none of the fitted sensors varies after the warmup",
                self.recording.source
            )));
        }
        let loss = used.iter().map(|(_, e)| e).sum::<f64>() / used.len() as f64;
        let parts = fits
            .iter()
            .map(|(s, f)| (format!("nmse.{}", s.name()), f.nmse))
            .collect();
        Ok(Evaluation { loss, parts })
    }

    fn describe(&self) -> String {
        let names: Vec<&str> = if self.sensors.is_empty() {
            self.recording.twin_sensors().iter().map(|(_, s)| s.name()).collect()
        } else {
            self.sensors.iter().map(|s| s.name()).collect()
        };
        format!(
            "mean sensor NMSE ({}) of the twin replaying {} ({} steps, first {} left out)",
            names.join(", "),
            self.recording.source,
            self.recording.steps(),
            self.warmup_steps
        )
    }
}
