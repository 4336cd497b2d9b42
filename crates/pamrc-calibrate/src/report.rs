//! The output directory of a calibration, written atomically (`Staging`):
//!
//! - `params.json`: the fitted parameters in full (usable as `--params`);
//! - `fit.json`: what was fitted (bounds, start, fitted value, at a bound?), the loss and
//!   each part before and after (per-sensor NMSE, or the paper's figures beside the paper's
//!   values), evaluations, the loss history, the sensitivities and the settings;
//! - `summary.md`: the same as tables;
//! - figures: `history.png` (loss against evaluations), `sensitivity.png` (per parameter,
//!   how far it may move before the loss rises 1 %: short bars are well identified), and for a recording `fit.png` (recorded against twin for
//!   each sensor, before and after), for the paper `table1.png`.

use std::path::{Path, PathBuf};

use serde_json::{json, Value};

use pamrc_core::pam::{meta, sets, PamParams, Sensor, SENSOR_COUNT};
use pamrc_experiments::plot::{self, Bars, Panel, Series};
use pamrc_experiments::Staging;

use super::fit::{FitOutcome, FitSettings};
use super::objective::RecordingObjective;
use super::replay::replay;
use super::sensitivity::Sensitivity;
use super::space::FitSpace;
use super::CalibrateError;

/// Steps of a recording shown in `fit.png`.
pub const FIGURE_STEPS: usize = 120;

/// Everything a report shows.
pub struct Report<'a> {
    /// The fit.
    pub outcome: &'a FitOutcome,
    /// What was fitted.
    pub space: &'a FitSpace,
    /// Where it started.
    pub base: &'a PamParams,
    /// The objective, in words.
    pub objective: String,
    /// Settings of the fit.
    pub settings: &'a FitSettings,
    /// Sensitivities around the fit.
    pub sensitivities: &'a [Sensitivity],
    /// The paper's value of a part, where it has one.
    pub paper_value: &'a dyn Fn(&str) -> Option<f64>,
}

fn io(path: &Path, e: impl std::fmt::Display) -> CalibrateError {
    CalibrateError::Io {
        path: path.display().to_string(),
        reason: e.to_string(),
    }
}

fn fmt(x: f64) -> String {
    if !x.is_finite() {
        "n/a".into()
    } else if x != 0.0 && (x.abs() < 1e-3 || x.abs() >= 1e5) {
        format!("{x:.4e}")
    } else {
        format!("{x:.4}")
    }
}

/// `fit.json` of a report.
pub fn fit_json(r: &Report<'_>) -> Result<Value, CalibrateError> {
    let o = r.outcome;
    let fitted: Vec<Value> = r
        .space
        .infos()
        .iter()
        .map(|i| {
            Ok(json!({
                "name": i.name, "unit": i.unit, "tag": i.tag,
                "bounds": [i.lower, i.upper],
                "start": r.base.get(i.name)?,
                "fitted": o.params.get(i.name)?,
                "at_bound": o.at_bounds.contains(&i.name),
            }))
        })
        .collect::<Result<_, pamrc_core::pam::PamError>>()?;
    let parts: serde_json::Map<String, Value> = o
        .start
        .parts
        .iter()
        .map(|(k, &v)| {
            (
                k.clone(),
                json!({ "start": v, "fitted": o.best.parts.get(k), "paper": (r.paper_value)(k) }),
            )
        })
        .collect();
    Ok(json!({
        "objective": r.objective,
        "fitted": fitted,
        "loss": { "start": o.start.loss, "fitted": o.best.loss },
        "parts": parts,
        "evaluations": o.evaluations,
        "failed_evaluations": o.failed_evaluations,
        "first_failure": o.first_failure,
        "history": o.history,
        "sensitivities": r.sensitivities,
        "settings": r.settings,
        "base_set": sets::identify(r.base),
        "fitted_sha256": sets::content_hash(&o.params),
    }))
}

/// `summary.md` of a report.
pub fn summary_markdown(r: &Report<'_>, title: &str) -> String {
    let o = r.outcome;
    let base = sets::identify(r.base);
    let mut s = format!(
        "# {title}\n\nObjective: {}.\nStarted from `{}` (sha256 {}); {} evaluations ({} failed); loss {} → {}.\n\n",
        r.objective,
        base.name,
        &base.sha256[..12],
        o.evaluations,
        o.failed_evaluations,
        fmt(o.start.loss),
        fmt(o.best.loss)
    );
    s.push_str("| parameter | unit | bounds | start | fitted | note |\n|---|---|---|---|---|---|\n");
    for i in r.space.infos() {
        let (a, b) = (
            r.base.get(i.name).unwrap_or(f64::NAN),
            o.params.get(i.name).unwrap_or(f64::NAN),
        );
        let note = if o.at_bounds.contains(&i.name) {
            "at a bound"
        } else {
            ""
        };
        s.push_str(&format!(
            "| {} | {} | [{}, {}] | {} | {} | {note} |\n",
            i.name,
            i.unit,
            i.lower,
            i.upper,
            fmt(a),
            fmt(b)
        ));
    }
    s.push_str("\n| part | start | fitted | paper |\n|---|---|---|---|\n");
    for (k, &v) in &o.start.parts {
        let f = o.best.parts.get(k).copied().unwrap_or(f64::NAN);
        let p = (r.paper_value)(k).map_or("—".to_string(), fmt);
        s.push_str(&format!("| {k} | {} | {} | {p} |\n", fmt(v), fmt(f)));
    }
    s.push_str(
        "\nSensitivities (the loss with each fitted value moved ±5%; curvature = d² loss / d(ln θ)² over the loss; \
         ±1% band: how far θ may move before the loss rises 1%, a quadratic through the three losses):\n\n\
         | parameter | loss at −5% / +5% | elasticity | curvature | ±1% band | at a minimum | flat |\n\
         |---|---|---|---|---|---|---|\n",
    );
    for x in r.sensitivities {
        s.push_str(&format!(
            "| {} | {} / {} | {} | {} | {} | {} | {} |\n",
            x.name,
            fmt(x.loss[0]),
            fmt(x.loss[1]),
            fmt(x.elasticity),
            fmt(x.curvature),
            x.band_1pct.map_or("—".to_string(), |b| format!("±{:.2} %", 100.0 * b)),
            if x.minimum { "yes" } else { "no" },
            if x.flat { "yes (poorly identified)" } else { "no" }
        ));
    }
    s.push('\n');
    s
}

fn common_figures(st: &Staging, r: &Report<'_>) -> Result<(), CalibrateError> {
    let h: Vec<(f64, f64)> = r
        .outcome
        .history
        .iter()
        .map(|&(n, l)| (n as f64, l))
        .filter(|(_, l)| *l > 0.0)
        .collect();
    plot::render(
        &st.path("history.png"),
        &[Panel::new("best loss so far", "evaluation", "loss")
            .log_y()
            .with(Series::line("", h, 0))],
        1,
        (800, 420),
    )?;
    plot::stacked_bars(
        &st.path("sensitivity.png"),
        &[Bars {
            title: "how far θ may move before the loss rises 1 %".into(),
            x_label: "parameter (no bar: not at a minimum)".into(),
            y_label: "±% of θ".into(),
            categories: r.sensitivities.iter().map(|x| x.name.to_string()).collect(),
            stacks: vec![(
                "±1 % band".into(),
                r.sensitivities
                    .iter()
                    .map(|x| x.band_1pct.map_or(0.0, |b| 100.0 * b))
                    .collect(),
            )],
        }],
        1,
        // Room for a long parameter name under each bar.
        (240 * r.sensitivities.len().max(3) as u32, 480),
    )?;
    Ok(())
}

/// Writes the report of a fit to a recording into `dir`.
pub fn write_recording_report(
    dir: &Path,
    r: &Report<'_>,
    objective: &RecordingObjective,
) -> Result<Vec<PathBuf>, CalibrateError> {
    let st = Staging::new(dir)?;
    common_figures(&st, r)?;
    let rec = &objective.recording;
    let before = replay(rec, r.base)?;
    let after = replay(rec, &r.outcome.params)?;
    let l = rec.subsamples;
    let delta = rec.tau_s / l as f64;
    let from = objective.warmup_steps.min(rec.steps().saturating_sub(1));
    let to = (from + FIGURE_STEPS).min(rec.steps());
    let mut panels = Vec::new();
    for (j, sensor) in rec.twin_sensors() {
        let series = |values: &dyn Fn(usize, usize) -> f64| -> Vec<(f64, f64)> {
            (from..to)
                .flat_map(|n| (0..l).map(move |k| (n, k)))
                .map(|(n, k)| ((n * l + k) as f64 * delta, values(n, k)))
                .filter(|(_, v)| v.is_finite())
                .collect()
        };
        let col = sensor.index();
        panels.push(
            Panel::new(
                &format!("{} ({})", sensor.name(), sensor.unit()),
                "t (s)",
                sensor.unit(),
            )
            .with(Series::line("recorded", series(&|n, k| rec.sample(n, k, j)), 0))
            .with(Series::line(
                "twin, start",
                series(&|n, k| before[(n * l + k) * SENSOR_COUNT + col]),
                1,
            ))
            .with(Series::line(
                "twin, fitted",
                series(&|n, k| after[(n * l + k) * SENSOR_COUNT + col]),
                2,
            )),
        );
    }
    plot::render(&st.path("fit.png"), &panels, 1, (1100, 300))?;
    finish(st, r, "Calibration to a recording")
}

/// Writes the report of a fit to the paper's figures into `dir`.
pub fn write_paper_report(dir: &Path, r: &Report<'_>) -> Result<Vec<PathBuf>, CalibrateError> {
    let st = Staging::new(dir)?;
    common_figures(&st, r)?;
    let mut panels = Vec::new();
    for set in ["pressure", "length", "resistance", "all"] {
        let prefix = format!("table1.{set}.");
        let keys: Vec<&String> = r
            .outcome
            .start
            .parts
            .keys()
            .filter(|k| k.starts_with(&prefix))
            .collect();
        let pts = |f: &dyn Fn(&str) -> Option<f64>| -> Vec<(f64, f64)> {
            keys.iter()
                .enumerate()
                .filter_map(|(i, k)| f(k).map(|v| (i as f64, v)))
                .collect()
        };
        panels.push(
            Panel::new(
                &format!(
                    "Table 1, {set}: {}",
                    keys.iter().map(|k| &k[prefix.len()..]).collect::<Vec<_>>().join(", ")
                ),
                "component (in the order of the title)",
                "capacity",
            )
            .with(Series::points("paper", pts(&|k| (r.paper_value)(k)), 0, 5))
            .with(Series::points(
                "start",
                pts(&|k| r.outcome.start.parts.get(k).copied()),
                1,
                4,
            ))
            .with(Series::points(
                "fitted",
                pts(&|k| r.outcome.best.parts.get(k).copied()),
                2,
                4,
            )),
        );
    }
    plot::render(&st.path("table1.png"), &panels, 2, (700, 380))?;
    finish(st, r, "Calibration to the paper's open-loop figures")
}

fn finish(st: Staging, r: &Report<'_>, title: &str) -> Result<Vec<PathBuf>, CalibrateError> {
    let params = serde_json::to_string_pretty(&r.outcome.params).map_err(|e| io(&st.path("params.json"), e))?;
    st.write("params.json", params.as_bytes())?;
    st.write("summary.md", summary_markdown(r, title).as_bytes())?;
    // fit.json last but one; Staging moves results-like files in order, the summary is
    // complete either way.
    st.write_json("fit.json", &fit_json(r)?)?;
    Ok(st.commit()?)
}

/// Names of the numeric parameters a recording can inform: every fittable one, for help
/// texts.
pub fn fittable_names() -> Vec<&'static str> {
    meta::PARAMS.iter().filter(|p| p.fittable()).map(|p| p.name).collect()
}

/// The twin sensor of a name, with the known names in the error.
pub fn sensor_named(name: &str) -> Result<Sensor, CalibrateError> {
    Sensor::from_name(name).ok_or_else(|| {
        CalibrateError::Settings(format!(
            "no sensor `{name}`; the twin has {}",
            Sensor::ALL.map(Sensor::name).join(", ")
        ))
    })
}
