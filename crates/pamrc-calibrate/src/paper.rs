//! The paper's open-loop figures as a calibration target: Table 1 (the IPC of each sensor
//! and of all 20 multiplexed variables, with the named components) and Fig. 2D (the loads
//! where the resistance minima split and merge). Each evaluation runs the `ipc-table`
//! recording and the `bifurcation-open` sweep of the experiments, with the experiments' own
//! run names and seeds, so a fit sees exactly what `pamrc experiment` reports.
//!
//! No closed-loop figure enters this objective: the closed-loop switching loads are
//! consequences to report, not targets (issue 17).

use std::collections::BTreeMap;

use pamrc_core::pam::PamParams;
use pamrc_experiments::ipc_table::{self, NAMED, PAPER};
use pamrc_experiments::{bifurcation_open, Context, NoProgress, TwinSource};

use super::objective::{Evaluation, Objective};
use super::CalibrateError;

/// Paper Fig. 2D: the minima split at 160 N and merge at 220 N.
pub const PAPER_SPLIT_N: f64 = 160.0;
/// See [`PAPER_SPLIT_N`].
pub const PAPER_MERGE_N: f64 = 220.0;

/// Weights of the loss's terms, each a squared difference to the paper's value.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct PaperWeights {
    /// A single sensor's IPC total (the issue asks for each within 0.03 of Table 1).
    pub sensor_total: f64,
    /// A named component of a single sensor.
    pub sensor_component: f64,
    /// The IPC total of all 20 variables (paper 9.861).
    pub all_total: f64,
    /// A named component of all 20 variables.
    pub all_component: f64,
    /// Fig. 2D, per (load difference / 10 N)².
    pub bifurcation: f64,
}

impl Default for PaperWeights {
    fn default() -> Self {
        Self {
            // A 0.03 miss of a total (the tolerance) costs as much as a 0.1 miss of a
            // component.
            sensor_total: 10.0,
            sensor_component: 1.0,
            // One unit of all-sensor capacity costs as much as a 0.1 miss of a single total.
            all_total: 0.1,
            all_component: 1.0,
            bifurcation: 1.0,
        }
    }
}

/// Table 1 and Fig. 2D of the paper.
#[derive(Debug, Clone)]
pub struct PaperObjective {
    /// Seed of the experiments' runs (7: the experiments' default).
    pub seed: u64,
    /// IPC rows after the washout (Table 1: [`ipc_table::SAMPLES`]).
    pub ipc_samples: usize,
    /// Weights of the terms.
    pub weights: PaperWeights,
}

impl Default for PaperObjective {
    fn default() -> Self {
        Self {
            seed: 7,
            ipc_samples: ipc_table::SAMPLES,
            weights: PaperWeights::default(),
        }
    }
}

/// Name of a Table 1 part: `table1.SET.COMPONENT` (`total` for the IPC).
pub fn part_name(set: &str, component: &str) -> String {
    format!("table1.{set}.{component}")
}

impl Objective for PaperObjective {
    fn evaluate(&self, params: &PamParams) -> Result<Evaluation, CalibrateError> {
        let source = TwinSource::new(params.clone())?;
        let ctx = Context {
            seed: self.seed,
            rigs: &source,
            progress: &NoProgress,
            server: None,
        };
        let (rec, open) = rayon::join(
            || ipc_table::record_samples(&ctx, "ipc-table", 100.0, self.ipc_samples),
            || bifurcation_open::measure(&ctx),
        );
        let reports = ipc_table::capacities(&rec?, self.seed)?;
        let open = open?;
        let w = &self.weights;
        let mut parts = BTreeMap::new();
        let mut loss = 0.0;
        for (set, report) in &reports {
            let paper = PAPER
                .iter()
                .find(|(s, _)| s == set)
                .map(|(_, v)| *v)
                .ok_or_else(|| CalibrateError::Settings(format!("no paper value for {set}")))?;
            let measured = ipc_table::table_row(report);
            for (j, (m, p)) in measured.iter().zip(paper).enumerate() {
                let name = if j == 0 { "total" } else { NAMED[j - 1].0 };
                // The load cell carries no input information: only its total is a target.
                let weight = match (*set == "all", j == 0, *set == "load") {
                    (true, true, _) => w.all_total,
                    (true, false, _) => w.all_component,
                    (false, true, _) => w.sensor_total,
                    (false, false, true) => 0.0,
                    (false, false, false) => w.sensor_component,
                };
                loss += weight * (m - p).powi(2);
                parts.insert(part_name(set, name), *m);
            }
        }
        let (split, merge) = open.interpolated_split_merge_n();
        // A missing split or merge costs as much as one 100 N off.
        let miss = |x: Option<f64>, target: f64| x.map_or(100.0, |x| (x - target).abs()).powi(2) / 100.0;
        loss += w.bifurcation * (miss(split, PAPER_SPLIT_N) + miss(merge, PAPER_MERGE_N));
        parts.insert("fig2d.split_n".into(), split.unwrap_or(f64::NAN));
        parts.insert("fig2d.merge_n".into(), merge.unwrap_or(f64::NAN));
        parts.insert("fig2d.split_grid_n".into(), open.split_load_n.unwrap_or(f64::NAN));
        parts.insert("fig2d.merge_grid_n".into(), open.merge_load_n.unwrap_or(f64::NAN));
        Ok(Evaluation { loss, parts })
    }

    fn describe(&self) -> String {
        format!(
            "weighted squared differences to the paper's Table 1 (IPC, {} samples, seed {}) and Fig. 2D (160 / 220 N)",
            self.ipc_samples, self.seed
        )
    }
}

/// The paper's value of a part of [`PaperObjective`]'s evaluation, if it has one.
pub fn paper_value(part: &str) -> Option<f64> {
    match part {
        "fig2d.split_n" | "fig2d.split_grid_n" => return Some(PAPER_SPLIT_N),
        "fig2d.merge_n" | "fig2d.merge_grid_n" => return Some(PAPER_MERGE_N),
        _ => {}
    }
    let rest = part.strip_prefix("table1.")?;
    let (set, component) = rest.split_once('.')?;
    let row = PAPER.iter().find(|(s, _)| *s == set)?.1;
    if component == "total" {
        return Some(row[0]);
    }
    NAMED.iter().position(|(n, _)| *n == component).map(|j| row[j + 1])
}
