//! The four sensors' responses to the base sine (paper Fig. 1C): Eq. 1–2 with (A, B, τ, T) =
//! (0.2 MPa, 0.3 MPa, 0.1 s, 1.2 s) at 100 N, every sub-sample of pressure, length, load and
//! resistance, and each sensor against the command.
//!
//! The paper describes the figure in words, and each sentence gets a number here:
//! - "Measured pressure showed nearly the same behavior as control pressure": the
//!   correlation of the pressure at the end of step n with u_n, and their RMS difference;
//! - "length and resistance exhibited different curves between the compression and
//!   extension phases and possessed the nonlinearity and hysteresis for the input": the
//!   area of each sensor's loop against the command (shoelace over each 12-step period,
//!   normalised by the ranges: 0 for a single-valued response, 0.75 for a sine lagging a
//!   quarter period, sampled 12 times a period) and 1 − R² of a straight line through it;
//! - "The load value barely responded to the control pressure and was likely a noise
//!   signal": the load's correlation with u_n and its swing beside its noise.
//!
//! "Sensor value sampling timing was the timing of updating the next input signal": the
//! values against the command are s_{n+1,0}, read as u_{n+1} takes over (spec 1.1).

use serde_json::json;

use super::output::{fmt, Comparison};
use super::plot::{self, Panel, Series};
use super::protocol::{self, ALL_SENSORS};
use super::{Context, ExperimentError, Outcome, Staging};
use pamrc_core::reservoir::switch::line_fit;
use pamrc_core::reservoir::{Drive, Multiplexer, ReservoirLoop, Signal, PAPER_CLAMP_MPA};

/// Washout steps before the recorded ones.
pub const WASH: usize = 240;
/// Steps recorded (20 periods of 12 steps).
pub const STEPS: usize = 240;
/// Steps per period of the base sine (T/τ).
pub const PERIOD_STEPS: usize = 12;
/// Load, N [P: Fig. 1C is at the base condition].
pub const LOAD_N: f64 = 100.0;

/// Mean over whole periods of the shoelace area of the loop (x_n, y_n), normalised by the
/// ranges of x and y; its sign says the direction (positive: counter-clockwise).
pub fn loop_area(x: &[f64], y: &[f64], period: usize) -> f64 {
    let range = |v: &[f64]| {
        let (lo, hi) = v
            .iter()
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), &x| (a.min(x), b.max(x)));
        hi - lo
    };
    let (rx, ry) = (range(x), range(y));
    let cycles = x.len().min(y.len()) / period;
    if cycles == 0 || rx <= 0.0 || ry <= 0.0 {
        return 0.0;
    }
    let mut total = 0.0;
    for c in 0..cycles {
        let s = c * period;
        let mut a = 0.0;
        for i in 0..period {
            let j = s + (i + 1) % period;
            a += x[s + i] * y[j] - x[j] * y[s + i];
        }
        total += 0.5 * a;
    }
    total / cycles as f64 / (rx * ry)
}

/// Pearson correlation.
fn correlation(x: &[f64], y: &[f64]) -> f64 {
    let n = x.len() as f64;
    let (mx, my) = (x.iter().sum::<f64>() / n, y.iter().sum::<f64>() / n);
    let sxy: f64 = x.iter().zip(y).map(|(a, b)| (a - mx) * (b - my)).sum();
    let sxx: f64 = x.iter().map(|a| (a - mx).powi(2)).sum();
    let syy: f64 = y.iter().map(|b| (b - my).powi(2)).sum();
    sxy / (sxx * syy).sqrt()
}

/// Runs `sensor-responses`.
pub fn run(ctx: &Context<'_>, st: &Staging) -> Result<Outcome, ExperimentError> {
    let tau = 0.1;
    let signal = Signal::paper_sine();
    let series = signal.generate(WASH + STEPS + 1, tau, ctx.seed)?;
    ctx.progress.start("sensor-responses", (WASH + STEPS + 1) as u64);
    let mut rig = ctx.rig("sensor-responses", tau, LOAD_N)?;
    let mux = Multiplexer::new(rig.info(), &ALL_SENSORS)?;
    let cols: Vec<usize> = ALL_SENSORS
        .iter()
        .map(|s| {
            rig.info()
                .sensor_index(s)
                .ok_or_else(|| ExperimentError::Invalid(format!("the rig has no {s} sensor")))
        })
        .collect::<Result<_, _>>()?;
    let units: Vec<String> = cols.iter().map(|&c| rig.info().sensors[c].unit.clone()).collect();
    let mut lp = ReservoirLoop::new(mux, PAPER_CLAMP_MPA)?;
    let l = rig.info().subsamples;
    // Every sub-sample (t, value) per sensor over the recorded steps, and s_{n+1,0}.
    let mut fine: Vec<Vec<(f64, f64)>> = vec![Vec::new(); ALL_SENSORS.len()];
    let mut end_of_step: Vec<Vec<f64>> = vec![Vec::new(); ALL_SENSORS.len()];
    let mut command = Vec::new();
    protocol::drive(
        &mut lp,
        rig.as_mut(),
        WASH + STEPS + 1,
        ctx.progress,
        |i| Drive::Open(series.pressure_mpa[i]),
        |_| None,
        |i, rec, _| {
            if i >= WASH {
                for (m, &c) in cols.iter().enumerate() {
                    if i > WASH {
                        end_of_step[m].push(rec.samples.get(0, c));
                    }
                    if i < WASH + STEPS {
                        for k in 0..l {
                            let t = (i - WASH) as f64 * tau + k as f64 * tau / l as f64;
                            fine[m].push((t, rec.samples.get(k, c)));
                        }
                    }
                }
                if i < WASH + STEPS {
                    command.push(rec.u_mpa);
                }
            }
            Ok(())
        },
    )?;
    drop(rig);
    ctx.progress.finish();

    let mut per_sensor = serde_json::Map::new();
    let mut rows = Vec::new();
    for (m, name) in ALL_SENSORS.iter().enumerate() {
        let y = &end_of_step[m];
        let corr = correlation(&command, y);
        let pts: Vec<(f64, f64)> = command.iter().copied().zip(y.iter().copied()).collect();
        let r2 = line_fit(&pts).map(|f| f.r2);
        let area = loop_area(&command, y, PERIOD_STEPS);
        let (lo, hi) = y
            .iter()
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), &v| (a.min(v), b.max(v)));
        per_sensor.insert(
            (*name).into(),
            json!({
                "unit": units[m],
                "correlation_with_command": corr,
                "linear_r2": r2,
                "loop_area": area,
                "swing": hi - lo,
            }),
        );
        rows.push((name, corr, r2, area, hi - lo));
    }
    let rms_pressure = (command
        .iter()
        .zip(&end_of_step[0])
        .map(|(u, p)| (u - p).powi(2))
        .sum::<f64>()
        / command.len() as f64)
        .sqrt();
    let get = |name: &str| rows.iter().find(|r| *r.0 == name);
    let mut summary = Vec::new();
    if let Some(&(_, corr, _, area, _)) = get("pressure") {
        summary.push(Comparison::new(
            "pressure: correlation with u_n, RMS(u_n − p), loop area",
            format!("{corr:.3}, {rms_pressure:.4} MPa, {area:.3}"),
            "nearly the same behaviour as the control pressure",
            "",
        ));
    }
    for name in ["length", "resistance"] {
        if let Some(&(_, corr, r2, area, swing)) = get(name) {
            summary.push(Comparison::new(
                &format!("{name}: loop area against u_n, 1 − R² of a line, correlation"),
                format!(
                    "{area:.3}, {}, {corr:.3} (swing {swing:.3} {})",
                    fmt(r2.map(|r| 1.0 - r), 3),
                    units[ALL_SENSORS.iter().position(|s| *s == name).unwrap_or(0)]
                ),
                "different curves in compression and extension; nonlinearity and hysteresis",
                "area 0: single-valued; 0.75: a quarter-period lag (12 samples a period)",
            ));
        }
    }
    if let Some(&(_, corr, _, _, swing)) = get("load") {
        summary.push(Comparison::new(
            "load: correlation with u_n, swing",
            format!("{corr:.3}, {swing:.1} N"),
            "barely responds; likely noise",
            "",
        ));
    }

    // Figure: each sensor over 3 periods at every sub-sample, and length / resistance
    // against the command.
    let show = 3.0 * PERIOD_STEPS as f64 * tau;
    let mut panels: Vec<Panel> = ALL_SENSORS
        .iter()
        .enumerate()
        .map(|(m, name)| {
            Panel::new(
                &format!("{name} (every sub-sample)"),
                "t (s)",
                &format!("{name} ({})", units[m]),
            )
            .with(Series::line(
                "",
                fine[m].iter().copied().filter(|(t, _)| *t <= show).collect(),
                m,
            ))
        })
        .collect();
    let cmd: Vec<(f64, f64)> = command
        .iter()
        .enumerate()
        .flat_map(|(i, &u)| [(i as f64 * tau, u), ((i + 1) as f64 * tau, u)])
        .filter(|(t, _)| *t <= show)
        .collect();
    panels[0] = panels[0].clone().with(Series::line("command u_n", cmd, 6));
    for name in ["length", "resistance"] {
        if let Some(m) = ALL_SENSORS.iter().position(|s| *s == name) {
            panels.push(
                Panel::new(
                    &format!("{name} against the command"),
                    "u_n (MPa)",
                    &format!("{name} ({})", units[m]),
                )
                .with(Series::line(
                    "",
                    command.iter().copied().zip(end_of_step[m].iter().copied()).collect(),
                    m,
                )),
            );
        }
    }
    plot::render(&st.path("sensor_responses.png"), &panels, 2, (620, 360))?;
    Ok(Outcome {
        results: json!({
            "sensors": per_sensor,
            "pressure_rms_difference_mpa": rms_pressure,
            "settings": { "signal": signal, "tau_s": tau, "load_n": LOAD_N, "wash": WASH, "steps": STEPS },
        }),
        summary,
        notes: String::new(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn loop_area_of_a_line_is_zero_and_of_a_lagged_sine_is_pi_over_4() {
        let n = 12 * 50;
        let x: Vec<f64> = (0..n)
            .map(|i| (i as f64 * std::f64::consts::TAU / 12.0).sin())
            .collect();
        assert!(loop_area(&x, &x, 12).abs() < 1e-12);
        // y lags x by a quarter period: a circle of area π (sampled at 12 points: 3) over
        // ranges 2 × 2.
        let y: Vec<f64> = (0..n)
            .map(|i| -(i as f64 * std::f64::consts::TAU / 12.0).cos())
            .collect();
        let a = loop_area(&x, &y, 12);
        assert!((a.abs() - 3.0 / 4.0).abs() < 1e-9, "{a}");
        assert!((correlation(&x, &x) - 1.0).abs() < 1e-12);
    }
}
