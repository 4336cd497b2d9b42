//! How much each closed-loop switch of Fig. 7 depends on what the paper left unstated
//! (issue 25): the switching loads of A–D (each read by its own rule) and B's R² over seeds ×
//! sensor sets × a decade grid of λ' per row, and the λ' the rule of [`super::lambda_rule`]
//! picks for each seed and sensor set. Every cell is the run `bifurcation-closed-X` would
//! make at that seed with those settings (same run name, so the same muscle), up-sweep only.
//! Runs in parallel over the cells (rayon, as the other multi-run experiments).

use serde::Serialize;
use serde_json::json;

use super::bifurcation_closed::{self, ClosedOptions, Protocol};
use super::fidelity::{median_range, DEFAULT_SEEDS};
use super::lambda_rule::{self, LambdaSetting};
use super::output::Comparison;
use super::plot::{self, Panel, Series};
use super::protocol::SensorSet;
use super::{Context, ExperimentError, Outcome, Staging};
use pamrc_core::reservoir::ridge::LAMBDA_PER_ROW_GRID;
use pamrc_core::reservoir::switch::SwitchDetail;
use pamrc_core::reservoir::Lambda;

/// The grid.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct GridOptions {
    /// Seeds.
    pub seeds: Vec<u64>,
    /// Sensor sets.
    pub sensor_sets: Vec<SensorSet>,
    /// λ' per row.
    pub lambdas: Vec<f64>,
    /// Protocols.
    pub protocols: Vec<Protocol>,
    /// Also run the λ rule for every seed, sensor set and protocol (which λ' it picks).
    pub rule: bool,
}

impl Default for GridOptions {
    fn default() -> Self {
        Self {
            seeds: DEFAULT_SEEDS.to_vec(),
            sensor_sets: SensorSet::ALL_SETS.to_vec(),
            lambdas: LAMBDA_PER_ROW_GRID.to_vec(),
            protocols: Protocol::FIG7.to_vec(),
            rule: true,
        }
    }
}

/// One cell of the grid.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Cell {
    /// Protocol letter.
    pub protocol: &'static str,
    /// Seed.
    pub seed: u64,
    /// Sensor set.
    pub sensors: &'static str,
    /// λ' per row.
    pub lambda_per_row: f64,
    /// The switch by the protocol's rule, N.
    pub switch_load_n: Option<f64>,
    /// The generic switch (`first_change`), N.
    pub first_change_load_n: Option<f64>,
    /// B: R² of frequency against load.
    pub frequency_r2: Option<f64>,
    /// B: frequency monotone.
    pub monotonic: Option<bool>,
    /// B: the last load's cycle sustained.
    pub sustained_at_last: Option<bool>,
    /// A: the state after the switch.
    pub after_state: Option<&'static str>,
    /// D: λ₁ per step at the switch window.
    pub lyapunov_at_switch: Option<f64>,
    /// Why the cell has no result (e.g. training failed).
    pub error: Option<String>,
}

fn target_met(p: Protocol, c: &Cell) -> bool {
    let within = |x: Option<f64>, paper: f64| x.is_some_and(|x| (x - paper).abs() <= 15.0);
    match p {
        Protocol::A => within(c.switch_load_n, 200.0),
        Protocol::B => {
            c.frequency_r2.is_some_and(|r| r >= 0.9) && c.monotonic == Some(true) && c.sustained_at_last == Some(true)
        }
        Protocol::C => within(c.switch_load_n, 170.0),
        Protocol::D => within(c.switch_load_n, 200.0) && c.lyapunov_at_switch.is_some_and(|l| l > 0.0),
        Protocol::BothSides => false,
    }
}

fn cell(
    ctx: &Context<'_>,
    p: Protocol,
    seed: u64,
    set: SensorSet,
    lambda: f64,
    closed: &ClosedOptions,
) -> Result<Cell, ExperimentError> {
    let opts = ClosedOptions {
        sensors: set,
        lambda: LambdaSetting::PerRow(lambda),
        down_sweep: false,
        ..closed.clone()
    };
    let at = Context { seed, ..*ctx };
    let mut c = Cell {
        protocol: p.letter(),
        seed,
        sensors: set.name(),
        lambda_per_row: lambda,
        switch_load_n: None,
        first_change_load_n: None,
        frequency_r2: None,
        monotonic: None,
        sustained_at_last: None,
        after_state: None,
        lyapunov_at_switch: None,
        error: None,
    };
    let run = match bifurcation_closed::simulate(&at, p, &opts, &Lambda::PerRow(lambda), ctx.progress) {
        Ok(r) => r,
        Err(ExperimentError::Reservoir(e)) => {
            c.error = Some(e.to_string());
            return Ok(c);
        }
        Err(e) => return Err(e),
    };
    let targets = bifurcation_closed::target_attractors(p, seed)?;
    let amp = targets.iter().map(|t| t.1.amplitude_mpa).sum::<f64>() / targets.len() as f64;
    let r = bifurcation_closed::read(p, &opts.sweep_n, &run.up, amp);
    c.switch_load_n = r.paper_switch.load_n;
    c.first_change_load_n = r.first_change.load_n;
    match &r.paper_switch.detail {
        SwitchDetail::FrequencyInterpolation(b) => {
            c.frequency_r2 = b.fit.map(|f| f.r2);
            c.monotonic = Some(b.monotonic);
            c.sustained_at_last = b.sustained.last().copied();
        }
        SwitchDetail::AbruptChange(a) => c.after_state = a.after_state.map(|s| s.name()),
        SwitchDetail::ChaosAfterPeriodFour(_) => {
            c.lyapunov_at_switch = r.paper_switch.index.and_then(|i| r.lyapunov_per_step[i]);
        }
        _ => {}
    }
    Ok(c)
}

/// The rule's pick for one protocol, seed and sensor set.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct RulePick {
    /// Protocol letter.
    pub protocol: &'static str,
    /// Seed.
    pub seed: u64,
    /// Sensor set.
    pub sensors: &'static str,
    /// The λ' picked.
    pub lambda_per_row: f64,
    /// Whether it held the trained attractors.
    pub held: bool,
    /// Candidates that held.
    pub holding: Vec<f64>,
}

/// Runs `bifurcation-sensitivity`.
pub fn run(
    ctx: &Context<'_>,
    st: &Staging,
    closed: &ClosedOptions,
    grid: &GridOptions,
) -> Result<Outcome, ExperimentError> {
    closed.check()?;
    if grid.seeds.is_empty() || grid.sensor_sets.is_empty() || grid.lambdas.is_empty() || grid.protocols.is_empty() {
        return Err(ExperimentError::Invalid(
            "the sensitivity grid needs at least one seed, sensor set, λ' and protocol".into(),
        ));
    }
    let base = ClosedOptions {
        down_sweep: false,
        ..closed.clone()
    };
    let mut items = Vec::new();
    for &p in &grid.protocols {
        for &seed in &grid.seeds {
            for &set in &grid.sensor_sets {
                for &l in &grid.lambdas {
                    items.push((p, seed, set, l));
                }
            }
        }
    }
    let mut rule_items = Vec::new();
    if grid.rule {
        for &p in &grid.protocols {
            for &seed in &grid.seeds {
                for &set in &grid.sensor_sets {
                    rule_items.push((p, seed, set));
                }
            }
        }
    }
    let total: usize = items
        .iter()
        .map(|(p, ..)| bifurcation_closed::simulate_steps(*p, &base))
        .chain(rule_items.iter().map(|(p, ..)| lambda_rule::steps(*p, &base)))
        .sum();
    ctx.progress.start("bifurcation-sensitivity", total as u64);
    let cells = ctx.map_runs(&items, |&(p, seed, set, l)| cell(ctx, p, seed, set, l, &base))?;
    let picks = ctx.map_runs(&rule_items, |&(p, seed, set)| {
        let opts = ClosedOptions {
            sensors: set,
            ..base.clone()
        };
        let choice = lambda_rule::choose(&Context { seed, ..*ctx }, p, &opts)?;
        Ok(RulePick {
            protocol: p.letter(),
            seed,
            sensors: set.name(),
            lambda_per_row: choice.per_row,
            held: choice.held,
            holding: choice.candidates.iter().filter(|c| c.held).map(|c| c.per_row).collect(),
        })
    })?;
    ctx.progress.finish();

    let notes = tables(grid, &cells, &picks);
    figure(st, grid, &cells)?;
    let met = |p: Protocol| {
        cells
            .iter()
            .filter(|c| c.protocol == p.letter() && target_met(p, c))
            .count()
    };
    let summary = grid
        .protocols
        .iter()
        .map(|&p| {
            Comparison::new(
                &format!("{}: cells meeting the target", p.letter()),
                format!(
                    "{} of {}",
                    met(p),
                    cells.iter().filter(|c| c.protocol == p.letter()).count()
                ),
                "—",
                "seeds × sensor sets × λ'; the tables below",
            )
        })
        .collect();
    Ok(Outcome {
        results: json!({
            "cells": cells,
            "rule_picks": picks,
            "grid": grid,
            "sweep_n": base.sweep_n,
            "rule": lambda_rule::RULE,
        }),
        summary,
        notes,
    })
}

fn cell_text(p: Protocol, cs: &[&Cell]) -> String {
    let n = cs.len();
    let met = cs.iter().filter(|c| target_met(p, c)).count();
    let errors = cs.iter().filter(|c| c.error.is_some()).count();
    let body = if p == Protocol::B {
        let r2: Vec<f64> = cs.iter().filter_map(|c| c.frequency_r2).collect();
        let mono = cs.iter().filter(|c| c.monotonic == Some(true)).count();
        let sus = cs.iter().filter(|c| c.sustained_at_last == Some(true)).count();
        format!(
            "R² {}; mono {mono}, 250 N {sus}",
            median_range(&r2).map_or("—".into(), |(m, lo, hi)| format!("{m:.2} ({lo:.2}–{hi:.2})"))
        )
    } else {
        let loads: Vec<f64> = cs.iter().filter_map(|c| c.switch_load_n).collect();
        let none = cs
            .iter()
            .filter(|c| c.switch_load_n.is_none() && c.error.is_none())
            .count();
        format!(
            "{}{}",
            median_range(&loads).map_or("—".into(), |(m, lo, hi)| if lo == hi {
                format!("{m:.0}")
            } else {
                format!("{m:.0} ({lo:.0}–{hi:.0})")
            }),
            if none > 0 {
                format!(", {none}× none")
            } else {
                String::new()
            }
        )
    };
    format!(
        "{body}; **{met}/{n}**{}",
        if errors > 0 {
            format!(", {errors} failed")
        } else {
            String::new()
        }
    )
}

/// The markdown tables: per protocol, sensor sets × λ' (median (range) over seeds, targets met).
fn tables(grid: &GridOptions, cells: &[Cell], picks: &[RulePick]) -> String {
    let mut md = format!(
        "Each cell: the switching load by the protocol's rule, median (range) over seeds {}, \
         \"none\" = no switch up to 250 N, and **met/seeds** (A 200 ± 15 N; B R² ≥ 0.9, monotone \
         and the 250 N cycle sustained; C 170 ± 15 N; D 200 ± 15 N with λ₁ > 0). λ' is the ridge \
         per row (λ = λ'·N on z-scored features; 1e-8 is the old absolute 1e-4).\n\n",
        grid.seeds.iter().map(u64::to_string).collect::<Vec<_>>().join(", ")
    );
    for &p in &grid.protocols {
        md.push_str(&format!(
            "**{}** (`{}`)\n\n| sensors | {} |\n|---|{}\n",
            p.letter(),
            p.rule(),
            grid.lambdas
                .iter()
                .map(|l| format!("λ' {l:e}"))
                .collect::<Vec<_>>()
                .join(" | "),
            "---|".repeat(grid.lambdas.len())
        ));
        for &set in &grid.sensor_sets {
            let row: Vec<String> = grid
                .lambdas
                .iter()
                .map(|&l| {
                    let cs: Vec<&Cell> = cells
                        .iter()
                        .filter(|c| c.protocol == p.letter() && c.sensors == set.name() && c.lambda_per_row == l)
                        .collect();
                    cell_text(p, &cs)
                })
                .collect();
            md.push_str(&format!("| {} | {} |\n", set.name(), row.join(" | ")));
        }
        let rule: Vec<String> = grid
            .sensor_sets
            .iter()
            .filter_map(|&set| {
                let ps: Vec<&RulePick> = picks
                    .iter()
                    .filter(|r| r.protocol == p.letter() && r.sensors == set.name())
                    .collect();
                (!ps.is_empty()).then(|| {
                    format!(
                        "{}: {}",
                        set.name(),
                        ps.iter()
                            .map(|r| format!("{:e}{}", r.lambda_per_row, if r.held { "" } else { "†" }))
                            .collect::<Vec<_>>()
                            .join(", ")
                    )
                })
            })
            .collect();
        if !rule.is_empty() {
            md.push_str(&format!(
                "\nλ' the rule picks per seed — {} († none held the trained attractor)\n",
                rule.join("; ")
            ));
        }
        md.push('\n');
    }
    md
}

/// `sensitivity.png`: per protocol the switching load (B: R²) against λ', per sensor set the
/// median line and every seed's point (no switch plotted at 260 N).
fn figure(st: &Staging, grid: &GridOptions, cells: &[Cell]) -> Result<(), ExperimentError> {
    const NONE_N: f64 = 260.0;
    let mut panels = Vec::new();
    for &p in &grid.protocols {
        let (title, y) = if p == Protocol::B {
            (format!("{}: R² of frequency vs load", p.letter()), "R²")
        } else {
            (
                format!("{}: switching load ({}; 260 = none)", p.letter(), p.rule()),
                "load (N)",
            )
        };
        let mut panel = Panel::new(&title, "λ' per row", y).log_x();
        for (ci, &set) in grid.sensor_sets.iter().enumerate() {
            let value = |c: &Cell| {
                if p == Protocol::B {
                    c.frequency_r2
                } else if c.error.is_some() {
                    None
                } else {
                    Some(c.switch_load_n.unwrap_or(NONE_N))
                }
            };
            let mine: Vec<&Cell> = cells
                .iter()
                .filter(|c| c.protocol == p.letter() && c.sensors == set.name())
                .collect();
            let pts: Vec<(f64, f64)> = mine
                .iter()
                .filter_map(|c| value(c).map(|v| (c.lambda_per_row, v)))
                .collect();
            let medians: Vec<(f64, f64)> = grid
                .lambdas
                .iter()
                .filter_map(|&l| {
                    let v: Vec<f64> = mine
                        .iter()
                        .filter(|c| c.lambda_per_row == l)
                        .filter_map(|c| value(c))
                        .collect();
                    median_range(&v).map(|(m, _, _)| (l, m))
                })
                .collect();
            panel = panel
                .with(Series::line(set.name(), medians, ci))
                .with(Series::points("", pts, ci, 3));
        }
        panels.push(panel);
    }
    plot::render(&st.path("sensitivity.png"), &panels, 2, (640, 420))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn c(p: Protocol, switch: Option<f64>) -> Cell {
        Cell {
            protocol: p.letter(),
            seed: 7,
            sensors: "all",
            lambda_per_row: 1e-2,
            switch_load_n: switch,
            first_change_load_n: None,
            frequency_r2: Some(0.95),
            monotonic: Some(true),
            sustained_at_last: Some(true),
            after_state: None,
            lyapunov_at_switch: Some(0.1),
            error: None,
        }
    }

    #[test]
    fn targets_and_cells_read_as_the_issue_says() {
        assert!(target_met(Protocol::A, &c(Protocol::A, Some(190.0))));
        assert!(!target_met(Protocol::A, &c(Protocol::A, Some(180.0))));
        assert!(!target_met(Protocol::A, &c(Protocol::A, None)));
        assert!(target_met(Protocol::C, &c(Protocol::C, Some(160.0))));
        let mut d = c(Protocol::D, Some(200.0));
        assert!(target_met(Protocol::D, &d));
        d.lyapunov_at_switch = Some(-0.01);
        assert!(!target_met(Protocol::D, &d), "no chaos, no target");
        let mut b = c(Protocol::B, None);
        assert!(target_met(Protocol::B, &b));
        b.sustained_at_last = Some(false);
        assert!(!target_met(Protocol::B, &b));
        let cells = [
            c(Protocol::A, Some(190.0)),
            c(Protocol::A, Some(200.0)),
            c(Protocol::A, None),
        ];
        let refs: Vec<&Cell> = cells.iter().collect();
        assert_eq!(cell_text(Protocol::A, &refs), "195 (190–200), 1× none; **2/3**");
    }
}
