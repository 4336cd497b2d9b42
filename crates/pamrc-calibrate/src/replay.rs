//! Replaying a recording through the twin: the recorded commands and loads drive a
//! noise-free twin with the candidate parameters, which predicts every sensor sub-sample;
//! the per-sensor NMSE (paper Eq. 8) of prediction against recording is what a fit lowers.
//!
//! The twin starts settled at the first step's command and load (spec 1.8); the rig's state
//! before the recording is unknown, so the first `warmup` steps are left out of the NMSE
//! (the muscle forgets its start within a few τ: spec 1.8's slowest mode is 0.3 s).

use std::collections::BTreeMap;

use pamrc_core::pam::{PamParams, PamTwin, Sensor, SENSOR_COUNT};
use pamrc_core::rig::{Rig, StepCommand};

use super::recording::Recording;
use super::CalibrateError;

/// The twin's parameters for replaying `recording`: `params` with the recording's τ and L,
/// noise off (the prediction is the deterministic muscle), the first step's command and
/// load as the settled start, and pressure and load limits wide enough for every recorded
/// command and load (the recording holds what the rig applied).
pub fn replay_params(recording: &Recording, params: &PamParams) -> PamParams {
    let u_max = recording.commands_mpa.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    let u_min = recording.commands_mpa.iter().copied().fold(f64::INFINITY, f64::min);
    let f_max = recording.loads_n.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    let f_min = recording.loads_n.iter().copied().fold(f64::INFINITY, f64::min);
    let mut p = PamParams {
        tau_s: recording.tau_s,
        subsamples: recording.subsamples,
        noise: false,
        pressure_min_mpa: params.pressure_min_mpa.min(u_min.max(0.0)),
        pressure_max_mpa: params.pressure_max_mpa.max(u_max),
        load_min_n: params.load_min_n.min(f_min.max(0.0)),
        load_max_n: params.load_max_n.max(f_max),
        ..params.clone()
    };
    p.initial_load_n = recording.loads_n[0].clamp(p.load_min_n, p.load_max_n);
    p.initial_pressure_mpa = recording.commands_mpa[0].clamp(p.pressure_min_mpa, p.pressure_max_mpa);
    p
}

/// The twin's predicted samples for every step of `recording` (T × L × 4, the twin's column
/// order [`Sensor::ALL`]).
pub fn replay(recording: &Recording, params: &PamParams) -> Result<Vec<f64>, CalibrateError> {
    let p = replay_params(recording, params);
    p.check()?;
    let mut twin = PamTwin::new("replay", p, 0)?;
    let mut out = Vec::with_capacity(recording.steps() * recording.subsamples * SENSOR_COUNT);
    for (&u, &f) in recording.commands_mpa.iter().zip(&recording.loads_n) {
        let s = twin.step(&StepCommand {
            pressure_mpa: u,
            load_n: Some(f),
        })?;
        out.extend_from_slice(&s.values);
    }
    Ok(out)
}

/// Per-sensor fit of a prediction: NMSE and the number of values compared.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct SensorFit {
    /// ⟨(ŷ − y)²⟩/σ²(y) over the compared values (paper Eq. 8).
    pub nmse: f64,
    /// Values compared (finite recorded values after the warmup).
    pub values: usize,
    /// σ²(y) of the recorded values, in the sensor's unit squared.
    pub variance: f64,
}

/// NMSE of `predicted` (from [`replay`]) against the recording, per twin sensor the
/// recording has, over steps `warmup..`. A sensor whose recorded values do not vary has no
/// NMSE and is left out.
pub fn sensor_fit(
    recording: &Recording,
    predicted: &[f64],
    warmup: usize,
) -> Result<BTreeMap<Sensor, SensorFit>, CalibrateError> {
    let l = recording.subsamples;
    let t = recording.steps();
    if warmup + 10 > t {
        return Err(CalibrateError::Settings(format!(
            "a warmup of {warmup} steps leaves too little of the {t}-step recording"
        )));
    }
    let mut out = BTreeMap::new();
    for (j, sensor) in recording.twin_sensors() {
        let pairs = (warmup..t).flat_map(|n| {
            (0..l).map(move |k| {
                (
                    recording.sample(n, k, j),
                    predicted[(n * l + k) * SENSOR_COUNT + sensor.index()],
                )
            })
        });
        let (mut count, mut sum, mut sum2, mut err2) = (0usize, 0.0, 0.0, 0.0);
        // Two passes in one: the mean from a first pass keeps the variance exact.
        let mean = {
            let (c, s) = pairs
                .clone()
                .filter(|(y, _)| y.is_finite())
                .fold((0usize, 0.0), |(c, s), (y, _)| (c + 1, s + y));
            if c == 0 {
                continue;
            }
            s / c as f64
        };
        for (y, yhat) in pairs {
            if !y.is_finite() {
                continue;
            }
            count += 1;
            sum += y - mean;
            sum2 += (y - mean).powi(2);
            err2 += (yhat - y).powi(2);
        }
        let n = count as f64;
        let variance = sum2 / n - (sum / n).powi(2);
        if variance <= 0.0 || !variance.is_finite() {
            continue;
        }
        out.insert(
            sensor,
            SensorFit {
                nmse: err2 / n / variance,
                values: count,
                variance,
            },
        );
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A recording of a twin's own samples under a square wave.
    fn recorded(params: &PamParams, steps: usize) -> Recording {
        let mut twin = PamTwin::new("rec", params.clone(), 3).unwrap();
        let mut commands = Vec::new();
        let mut samples = Vec::new();
        for n in 0..steps {
            let u = if (n / 7) % 2 == 0 { 0.15 } else { 0.45 };
            commands.push(u);
            samples.extend(twin.step(&StepCommand::pressure(u)).unwrap().values);
        }
        Recording::new(
            params.tau_s,
            params.subsamples,
            Sensor::ALL.iter().map(|s| s.name().to_string()).collect(),
            commands,
            vec![params.initial_load_n; steps],
            samples,
            "twin",
        )
        .unwrap()
    }

    #[test]
    fn a_noise_free_twin_replays_its_own_recording_exactly() {
        let params = PamParams {
            noise: false,
            initial_pressure_mpa: 0.15,
            ..PamParams::default()
        };
        let rec = recorded(&params, 120);
        let pred = replay(&rec, &params).unwrap();
        assert_eq!(pred, rec.samples);
        let fit = sensor_fit(&rec, &pred, 20).unwrap();
        // The load cell reads F0 + κ_F (p − p_ref): it varies with the pressure.
        assert_eq!(fit.len(), 4);
        assert!(fit.values().all(|f| f.nmse == 0.0));
        // Another parameter set does not.
        let other = PamParams {
            fill_tau_s: params.fill_tau_s * 2.0,
            ..params.clone()
        };
        let fit = sensor_fit(&rec, &replay(&rec, &other).unwrap(), 20).unwrap();
        assert!(fit[&Sensor::Pressure].nmse > 1e-4, "{:?}", fit[&Sensor::Pressure]);
    }

    #[test]
    fn noise_sets_the_floor() {
        let noisy = PamParams {
            initial_pressure_mpa: 0.15,
            ..PamParams::default()
        };
        let rec = recorded(&noisy, 300);
        let fit = sensor_fit(&rec, &replay(&rec, &noisy).unwrap(), 20).unwrap();
        // Pressure noise 0.003 MPa on a ~0.15 MPa square wave: NMSE of order 1e-3 at most.
        let p = fit[&Sensor::Pressure].nmse;
        assert!(p > 0.0 && p < 5e-3, "{p}");
        assert!(sensor_fit(&rec, &rec.samples, 295).is_err());
    }
}
