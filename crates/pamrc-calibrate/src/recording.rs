//! A rig's recording as the calibration replays it: the command and load applied at every
//! step and the sensor sub-samples the rig returned (the layout of the twin's samples:
//! sub-sample major, `L × M` values per step).

use pamrc_core::pam::Sensor;

use super::CalibrateError;

/// Steps a recording must have at least (a fit of a few parameters to fewer is noise).
pub const MIN_STEPS: usize = 50;

/// A recording: T steps of (u_n, F_n, L × M sensor values).
#[derive(Debug, Clone, PartialEq)]
pub struct Recording {
    /// Input interval τ, s.
    pub tau_s: f64,
    /// Sub-samples per step L.
    pub subsamples: usize,
    /// Sensor names in column order (M of them).
    pub sensors: Vec<String>,
    /// Applied command of every step, MPa.
    pub commands_mpa: Vec<f64>,
    /// External load of every step, N.
    pub loads_n: Vec<f64>,
    /// Sensor values, T × L × M, step major, then sub-sample, then sensor; NaN where a value
    /// is missing (it is left out of the NMSE).
    pub samples: Vec<f64>,
    /// Where it came from, for reports.
    pub source: String,
}

impl Recording {
    /// A checked recording: consistent lengths, finite commands and loads, τ > 0, L ≥ 1, at
    /// least [`MIN_STEPS`] steps, and at least one sensor the twin has.
    pub fn new(
        tau_s: f64,
        subsamples: usize,
        sensors: Vec<String>,
        commands_mpa: Vec<f64>,
        loads_n: Vec<f64>,
        samples: Vec<f64>,
        source: &str,
    ) -> Result<Self, CalibrateError> {
        let bad = |m: String| Err(CalibrateError::Recording(format!("{source}: {m}")));
        if !(tau_s.is_finite() && tau_s > 0.0) {
            return bad(format!("τ must be a finite number of seconds > 0, got {tau_s}"));
        }
        if subsamples == 0 {
            return bad("L (sub-samples per step) must be at least 1".into());
        }
        let t = commands_mpa.len();
        if t < MIN_STEPS {
            return bad(format!("{t} steps; a calibration needs at least {MIN_STEPS}"));
        }
        if loads_n.len() != t {
            return bad(format!("{t} commands but {} loads", loads_n.len()));
        }
        let m = sensors.len();
        if samples.len() != t * subsamples * m {
            return bad(format!(
                "{} sensor values do not make {t} steps × {subsamples} sub-samples × {m} sensors",
                samples.len()
            ));
        }
        if let Some(n) = commands_mpa.iter().position(|u| !u.is_finite()) {
            return bad(format!(
                "the command of step {n} is {} (every step needs one)",
                commands_mpa[n]
            ));
        }
        if let Some(n) = loads_n.iter().position(|f| !f.is_finite()) {
            return bad(format!("the load of step {n} is {} (every step needs one)", loads_n[n]));
        }
        if !sensors.iter().any(|s| Sensor::from_name(s).is_some()) {
            return bad(format!(
                "none of its sensors ({}) is one the twin has ({})",
                sensors.join(", "),
                Sensor::ALL.map(Sensor::name).join(", ")
            ));
        }
        Ok(Self {
            tau_s,
            subsamples,
            sensors,
            commands_mpa,
            loads_n,
            samples,
            source: source.to_string(),
        })
    }

    /// Number of steps T.
    pub fn steps(&self) -> usize {
        self.commands_mpa.len()
    }

    /// Value of sensor column `j` at sub-sample `k` of step `n`.
    pub fn sample(&self, n: usize, k: usize, j: usize) -> f64 {
        let m = self.sensors.len();
        self.samples[(n * self.subsamples + k) * m + j]
    }

    /// The recording's sensors the twin has: (column in the recording, twin sensor).
    pub fn twin_sensors(&self) -> Vec<(usize, Sensor)> {
        self.sensors
            .iter()
            .enumerate()
            .filter_map(|(j, s)| Sensor::from_name(s).map(|t| (j, t)))
            .collect()
    }

    /// The first `steps` steps (a shorter recording for a quick fit).
    pub fn head(&self, steps: usize) -> Result<Self, CalibrateError> {
        let t = steps.min(self.steps());
        let per = self.subsamples * self.sensors.len();
        Self::new(
            self.tau_s,
            self.subsamples,
            self.sensors.clone(),
            self.commands_mpa[..t].to_vec(),
            self.loads_n[..t].to_vec(),
            self.samples[..t * per].to_vec(),
            &self.source,
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn rec(t: usize) -> Result<Recording, CalibrateError> {
        Recording::new(
            0.1,
            2,
            vec!["pressure".into(), "strain".into()],
            vec![0.3; t],
            vec![100.0; t],
            (0..t * 4).map(|i| i as f64).collect(),
            "test",
        )
    }

    #[test]
    fn layout_and_checks() {
        let r = rec(60).unwrap();
        assert_eq!(r.steps(), 60);
        // Step 1, sub-sample 1, sensor 0: index (1·2 + 1)·2 + 0 = 6.
        assert_eq!(r.sample(1, 1, 0), 6.0);
        assert_eq!(r.twin_sensors(), vec![(0, Sensor::Pressure)]);
        assert_eq!(r.head(55).unwrap().steps(), 55);
        assert!(rec(10).unwrap_err().to_string().contains("at least"));
        let mut bad = rec(60).unwrap();
        bad.commands_mpa[7] = f64::NAN;
        let e = Recording::new(0.1, 2, bad.sensors, bad.commands_mpa, bad.loads_n, bad.samples, "x")
            .unwrap_err()
            .to_string();
        assert!(e.contains("step 7"), "{e}");
        let e = Recording::new(
            0.1,
            1,
            vec!["strain".into()],
            vec![0.3; 60],
            vec![1.0; 60],
            vec![0.0; 60],
            "x",
        )
        .unwrap_err()
        .to_string();
        assert!(e.contains("none of its sensors"), "{e}");
    }
}
