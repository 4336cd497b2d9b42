//! Open-loop bifurcation of the resistance (paper Fig. 2, spec 1.9): the paper's sine
//! (A, B, τ, T) = (0.2 MPa, 0.3 MPa, 0.1 s, 1.2 s) at loads 100…250 N in 5 N steps, 300 steps
//! per load with the first 60 discarded; local minima of the resistance (all sub-samples,
//! 5-point moving average, 0.5 Ω prominence within ±15 samples) per load.
//!
//! The load is stepped during one continuous run, as on the bench; the discarded steps
//! absorb each transition.

use serde_json::json;

use super::output::{fmt, Comparison};
use super::plot::{self, Panel, Series};
use super::protocol::{self, ALL_SENSORS};
use super::{Context, ExperimentError, Outcome, Staging};
use pamrc_core::reservoir::metrics::{local_minima, MinimaSettings};
use pamrc_core::reservoir::{Drive, Multiplexer, ReservoirLoop, Signal, PAPER_CLAMP_MPA};

/// Settings of the sweep.
#[derive(Debug, Clone, PartialEq)]
pub struct Settings {
    /// First load, N.
    pub load_start_n: f64,
    /// Last load, N.
    pub load_stop_n: f64,
    /// Load step, N.
    pub load_step_n: f64,
    /// Steps per load.
    pub steps_per_load: usize,
    /// Steps discarded after each load change.
    pub discard: usize,
    /// Input signal.
    pub signal: Signal,
    /// τ, s.
    pub tau_s: f64,
    /// Minimum detector.
    pub minima: MinimaSettings,
}

impl Default for Settings {
    fn default() -> Self {
        Self {
            load_start_n: 100.0,
            load_stop_n: 250.0,
            load_step_n: 5.0,
            steps_per_load: 300,
            discard: 60,
            signal: Signal::paper_sine(),
            tau_s: 0.1,
            minima: MinimaSettings::default(),
        }
    }
}

/// Per-load measurements.
#[derive(Debug, Clone, Default)]
struct LoadBlock {
    load_n: f64,
    resistance_ohm: Vec<f64>,
    pressure_mpa: Vec<f64>,
    length_mm: Vec<f64>,
}

/// Loads of a sweep, inclusive.
pub fn loads(start: f64, stop: f64, step: f64) -> Vec<f64> {
    let n = ((stop - start) / step).round() as usize;
    (0..=n).map(|i| start + step * i as f64).collect()
}

/// Number of branches of the diagram at one load: the minima per input period, rounded
/// (one minimum per cycle in the compression and extension phases, two in the mixed phase,
/// spec 1.9). Robust to the occasional noise-induced double dip.
pub fn branch_count(minima: usize, periods: f64) -> usize {
    (minima as f64 / periods).round() as usize
}

/// What one sweep measured.
#[derive(Debug, Clone)]
pub struct Measured {
    /// The settings of the sweep.
    pub settings: Settings,
    /// Loads, N.
    pub loads: Vec<f64>,
    /// Per-load kept samples.
    blocks: Vec<LoadBlock>,
    /// Sub-samples per step.
    subsamples: usize,
    /// Minimum values per load, Ω.
    pub minima_ohm: Vec<Vec<f64>>,
    /// Minima per input period, per load.
    pub minima_per_period: Vec<f64>,
    /// Branches per load ([`branch_count`]).
    pub branch_count: Vec<usize>,
    /// First load with two branches, N.
    pub split_load_n: Option<f64>,
    /// First load after the split back to one branch, N.
    pub merge_load_n: Option<f64>,
}

impl Measured {
    /// Split and merge loads located between the grid's loads: where the minima per period
    /// cross 1.5 (the rounding boundary of [`branch_count`]) upward and then downward,
    /// linearly interpolated. A continuous measure of Fig. 2D's bifurcation points for a
    /// calibration, whose objective the 5 N grid would make piecewise constant.
    pub fn interpolated_split_merge_n(&self) -> (Option<f64>, Option<f64>) {
        let m = &self.minima_per_period;
        let f = &self.loads;
        let cross = |i: usize| f[i] + (1.5 - m[i]) / (m[i + 1] - m[i]) * (f[i + 1] - f[i]);
        let up = (0..m.len().saturating_sub(1)).find(|&i| m[i] < 1.5 && m[i + 1] >= 1.5);
        let down = up.and_then(|u| (u + 1..m.len() - 1).find(|&i| m[i] >= 1.5 && m[i + 1] < 1.5));
        (up.map(cross), down.map(cross))
    }
}

/// Runs the sweep of [`Settings::default`] and finds the minima (no figures).
pub fn measure(ctx: &Context<'_>) -> Result<Measured, ExperimentError> {
    let s = Settings::default();
    let loads = loads(s.load_start_n, s.load_stop_n, s.load_step_n);
    let total = loads.len() * s.steps_per_load;
    let input = s.signal.generate(total, s.tau_s, ctx.seed)?;
    let mut rig = ctx.rig("bifurcation-open", s.tau_s, loads[0])?;
    let l = rig.info().subsamples;
    let mux = Multiplexer::new(rig.info(), &ALL_SENSORS)?;
    let cols: Vec<usize> = ["pressure", "length", "resistance"]
        .iter()
        .map(|n| {
            rig.info()
                .sensor_index(n)
                .ok_or_else(|| ExperimentError::Invalid(format!("the rig has no {n} sensor")))
        })
        .collect::<Result<_, _>>()?;
    let mut lp = ReservoirLoop::new(mux, PAPER_CLAMP_MPA)?;
    let mut blocks: Vec<LoadBlock> = loads
        .iter()
        .map(|&f| LoadBlock {
            load_n: f,
            ..Default::default()
        })
        .collect();
    ctx.progress.start("bifurcation-open", total as u64);
    protocol::drive(
        &mut lp,
        rig.as_mut(),
        total,
        ctx.progress,
        |i| Drive::Open(input.pressure_mpa[i]),
        |i| (i % s.steps_per_load == 0).then(|| loads[i / s.steps_per_load]),
        |i, rec, _| {
            if i % s.steps_per_load >= s.discard {
                let b = &mut blocks[i / s.steps_per_load];
                for k in 0..l {
                    b.pressure_mpa.push(rec.samples.get(k, cols[0]));
                    b.length_mm.push(rec.samples.get(k, cols[1]));
                    b.resistance_ohm.push(rec.samples.get(k, cols[2]));
                }
            }
            Ok(())
        },
    )?;
    ctx.progress.finish();

    let period_steps = match &s.signal {
        Signal::Sine { period_s, .. } => period_s / s.tau_s,
        _ => 12.0,
    };
    let periods = (s.steps_per_load - s.discard) as f64 / period_steps;
    let minima_ohm: Vec<Vec<f64>> = blocks
        .iter()
        .map(|b| {
            local_minima(&b.resistance_ohm, &s.minima)
                .iter()
                .map(|m| m.value)
                .collect()
        })
        .collect();
    let minima_per_period: Vec<f64> = minima_ohm.iter().map(|m| m.len() as f64 / periods).collect();
    let branch_count: Vec<usize> = minima_ohm
        .iter()
        .map(|m| self::branch_count(m.len(), periods))
        .collect();
    let split = branch_count.iter().position(|&c| c >= 2);
    let merge = split.and_then(|i| branch_count[i..].iter().position(|&c| c <= 1).map(|j| i + j));
    let split_load_n = split.map(|i| loads[i]);
    let merge_load_n = merge.map(|i| loads[i]);

    Ok(Measured {
        settings: s,
        loads,
        blocks,
        subsamples: l,
        minima_ohm,
        minima_per_period,
        branch_count,
        split_load_n,
        merge_load_n,
    })
}

/// Runs the experiment.
pub fn run(ctx: &Context<'_>, st: &Staging) -> Result<Outcome, ExperimentError> {
    let Measured {
        settings: s,
        loads,
        blocks,
        subsamples: l,
        minima_ohm,
        minima_per_period,
        branch_count,
        split_load_n,
        merge_load_n,
    } = measure(ctx)?;
    figures(st, &s, &blocks, &loads, &minima_ohm, l)?;

    let results = json!({
        "loads_n": loads,
        "minima_ohm": minima_ohm,
        "branch_count": branch_count,
        "minima_per_period": minima_per_period,
        "split_load_n": split_load_n,
        "merge_load_n": merge_load_n,
        "settings": {
            "signal": s.signal,
            "tau_s": s.tau_s,
            "steps_per_load": s.steps_per_load,
            "discard_steps": s.discard,
            "minima": s.minima,
            "branch_rule": "minima per input period, rounded",
        },
    });
    let summary = vec![
        Comparison::new(
            "first load with two minima branches (N)",
            fmt(split_load_n, 0),
            "160",
            "accept 150–170",
        ),
        Comparison::new(
            "first load back to one branch (N)",
            fmt(merge_load_n, 0),
            "220",
            "accept 210–230",
        ),
    ];
    Ok(Outcome {
        results,
        summary,
        notes: String::new(),
    })
}

fn figures(
    st: &Staging,
    s: &Settings,
    blocks: &[LoadBlock],
    loads: &[f64],
    minima: &[Vec<f64>],
    l: usize,
) -> Result<(), ExperimentError> {
    // Fig. 2D: bifurcation diagram.
    let pts: Vec<(f64, f64)> = loads
        .iter()
        .zip(minima)
        .flat_map(|(&f, m)| m.iter().map(move |&v| (f, v)))
        .collect();
    plot::render(
        &st.path("bifurcation.png"),
        &[Panel::new(
            "Local minima of the resistance vs load (Fig. 2D)",
            "load F0 (N)",
            "resistance minimum (ohm)",
        )
        .with(Series::points("", pts, 0, 2))],
        1,
        (900, 600),
    )?;

    // Fig. 2B: length over load x pressure, binned by the pressure reading.
    let bins = 20;
    let (p_lo, p_hi) = (0.1, 0.5);
    let width = (p_hi - p_lo) / bins as f64;
    let ys: Vec<f64> = (0..bins).map(|j| p_lo + width * (j as f64 + 0.5)).collect();
    let mut grid = vec![vec![f64::NAN; loads.len()]; bins];
    for (ix, b) in blocks.iter().enumerate() {
        let mut sum = vec![0.0; bins];
        let mut cnt = vec![0usize; bins];
        for (&p, &len) in b.pressure_mpa.iter().zip(&b.length_mm) {
            let j = ((p - p_lo) / width).floor();
            if j >= 0.0 && (j as usize) < bins {
                sum[j as usize] += len;
                cnt[j as usize] += 1;
            }
        }
        for j in 0..bins {
            if cnt[j] > 0 {
                grid[j][ix] = sum[j] / cnt[j] as f64;
            }
        }
    }
    plot::heatmap(
        &st.path("length_map.png"),
        "Length over load and pressure (Fig. 2B)",
        "load F0 (N)",
        "pressure (MPa)",
        "length (mm)",
        loads,
        &ys,
        &grid,
    )?;

    // Fig. 2C: resistance and pressure at four loads, three input periods.
    let delta_s = s.tau_s / l as f64;
    let show = (36 * l).min(blocks[0].resistance_ohm.len());
    let mut panels = Vec::new();
    for target in [100.0, 150.0, 200.0, 250.0] {
        if let Some(b) = blocks.iter().find(|b| (b.load_n - target).abs() < 1e-9) {
            let r: Vec<(f64, f64)> = b.resistance_ohm[..show]
                .iter()
                .enumerate()
                .map(|(i, &v)| (i as f64 * delta_s, v))
                .collect();
            let p: Vec<(f64, f64)> = b.pressure_mpa[..show]
                .iter()
                .enumerate()
                .map(|(i, &v)| (i as f64 * delta_s, v))
                .collect();
            panels.push(
                Panel::new(&format!("resistance at {target:.0} N"), "t (s)", "resistance (ohm)")
                    .with(Series::line("", r, 0)),
            );
            panels.push(
                Panel::new(&format!("pressure at {target:.0} N"), "t (s)", "pressure (MPa)")
                    .with(Series::line("", p, 1)),
            );
        }
    }
    plot::render(&st.path("timeseries.png"), &panels, 2, (600, 300))?;

    // Fig. 2A: length vs resistance at a few loads.
    let mut panel = Panel::new(
        "Length vs resistance (Fig. 2A)",
        "length reading (mm)",
        "resistance (ohm)",
    );
    for (c, target) in [100.0, 150.0, 175.0, 200.0, 250.0].iter().enumerate() {
        if let Some(b) = blocks.iter().find(|b| (b.load_n - target).abs() < 1e-9) {
            let pts = b
                .length_mm
                .iter()
                .zip(&b.resistance_ohm)
                .map(|(&x, &y)| (x, y))
                .collect();
            panel.series.push(Series::points(&format!("{target:.0} N"), pts, c, 1));
        }
    }
    plot::render(&st.path("length_resistance.png"), &[panel], 1, (900, 600))?;
    Ok(())
}
