//! Bifurcation embedding in closed loop (paper Fig. 7, spec 4): train at one or two loads,
//! close the loop at 100 N, then raise the load by 5 N every 2000 steps up to 250 N; in each
//! window discard 1000 steps and classify the rest. Then the same loop sweeps back down,
//! 250 → 100 N (hysteresis, issue 25).
//!
//! - A: sine T = 1.2 s trained at 100 N.
//! - B: sines T = 1.2 s at 100 N and T = 2.4 s at 250 N, one readout on both blocks.
//! - C: logistic map a = 3.7 at 100 N (τ = 0.2 s).
//! - D: logistic map a = 3.55 at 100 N (τ = 0.2 s).
//! - `embed-both-sides` (Supplementary Fig. S6): chaos (a = 3.7) at 100 N and the period-4
//!   orbit (a = 3.5) at 250 N in one readout: "this switching can be turned off by explicit
//!   training on both sides of the bifurcation" (paper, experiment B), here for a chaotic and
//!   a periodic attractor.
//!
//! Each sweep is read by the experiment's own rule ([`pamrc_core::reservoir::switch`]) and by
//! the generic one (`switch_load_n`: the first window whose attractor differs from the
//! trained load's). The readout's sensors and λ are settings ([`ClosedOptions`]); the default
//! λ comes from the rule of [`super::lambda_rule`].

use serde::Serialize;

mod analysis;

pub use analysis::{analyse, analyse_with, read, ChaosEvidence, SweepReading, TrainingRecord};

use super::bifurcation_open::loads;
use super::embed::closed_loop;
use super::lambda_rule::{self, LambdaChoice, LambdaSetting};
use super::protocol::{self, ClosedLoopSettings, ForcedBlock, SensorSet};
use super::{Context, ExperimentError, Outcome, Progress, Staging};
use pamrc_core::reservoir::regime::{self, Attractor};
use pamrc_core::reservoir::ridge::{lambda_from_per_row, LAMBDA_PER_ROW_GRID};
use pamrc_core::reservoir::switch::SwitchRule;
use pamrc_core::reservoir::{Drive, Lambda, RidgeData, Signal, Trained};

/// Steps per load window [P].
pub const WINDOW: usize = 2000;
/// Steps discarded at the start of each window [A].
pub const DISCARD: usize = 1000;
/// Steps of a window shown in the map bifurcation diagram [P].
pub const MAP_LAST: usize = 500;
/// The absolute λ of the experiments before issue 25 (spec 2's default).
pub const LEGACY_LAMBDA: f64 = 1e-4;

/// Which protocol of Fig. 7 (or Supplementary Fig. S6).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
pub enum Protocol {
    /// Sine at 100 N.
    A,
    /// Sines at 100 N and 250 N.
    B,
    /// Logistic a = 3.7.
    C,
    /// Logistic a = 3.55.
    D,
    /// Chaos at 100 N and period 4 at 250 N in one readout (Fig. S6).
    BothSides,
}

impl Protocol {
    /// The four protocols of Fig. 7.
    pub const FIG7: [Protocol; 4] = [Protocol::A, Protocol::B, Protocol::C, Protocol::D];

    /// Experiment name.
    pub fn name(self) -> &'static str {
        match self {
            Protocol::A => "bifurcation-closed-a",
            Protocol::B => "bifurcation-closed-b",
            Protocol::C => "bifurcation-closed-c",
            Protocol::D => "bifurcation-closed-d",
            Protocol::BothSides => "embed-both-sides",
        }
    }

    /// One letter (or `S6`).
    pub fn letter(self) -> &'static str {
        match self {
            Protocol::A => "A",
            Protocol::B => "B",
            Protocol::C => "C",
            Protocol::D => "D",
            Protocol::BothSides => "S6",
        }
    }

    /// Logistic (map) task.
    pub fn is_map(self) -> bool {
        matches!(self, Protocol::C | Protocol::D | Protocol::BothSides)
    }

    /// τ, s.
    pub fn tau_s(self) -> f64 {
        if self.is_map() {
            0.2
        } else {
            0.1
        }
    }

    /// Training blocks in order (signal, load); the last one is at the closing load and is
    /// continued by the forced steps.
    pub fn blocks(self) -> Vec<(Signal, f64)> {
        let sine = |period_s| Signal::Sine {
            amplitude_mpa: 0.2,
            offset_mpa: 0.3,
            period_s,
        };
        let logistic = |a| Signal::Logistic {
            a,
            y0: 0.3,
            low_mpa: 0.1,
            high_mpa: 0.5,
        };
        match self {
            Protocol::A => vec![(sine(1.2), 100.0)],
            Protocol::B => vec![(sine(2.4), 250.0), (sine(1.2), 100.0)],
            Protocol::C => vec![(logistic(3.7), 100.0)],
            Protocol::D => vec![(logistic(3.55), 100.0)],
            Protocol::BothSides => vec![(logistic(3.5), 250.0), (logistic(3.7), 100.0)],
        }
    }

    /// How the paper reads this protocol's sweep.
    pub fn rule(self) -> SwitchRule {
        match self {
            Protocol::A => SwitchRule::AbruptChange,
            Protocol::B => SwitchRule::FrequencyInterpolation,
            Protocol::C => SwitchRule::FirstPeriodTwo,
            Protocol::D => SwitchRule::ChaosAfterPeriodFour,
            Protocol::BothSides => SwitchRule::FirstChange,
        }
    }

    /// The paper's switching load, N.
    fn paper_switch(self) -> &'static str {
        match self {
            Protocol::A => "200 (limit cycle collapses)",
            Protocol::B => "none (frequency interpolates)",
            Protocol::C => "170 (chaos → period 2)",
            Protocol::D => "200 (period 4 → chaos)",
            Protocol::BothSides => "— (Fig. S6 not available)",
        }
    }
}

/// The readout settings and the sweep of a closed-loop protocol (issue 25).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ClosedOptions {
    /// Sensors of the closed-loop state.
    pub sensors: SensorSet,
    /// How λ is set.
    pub lambda: LambdaSetting,
    /// The rule's candidates λ' per row.
    pub candidates: Vec<f64>,
    /// Loads of the up-sweep, N, in order (the down-sweep runs them backwards).
    pub sweep_n: Vec<f64>,
    /// Run the down-sweep after the up-sweep.
    pub down_sweep: bool,
}

impl Default for ClosedOptions {
    fn default() -> Self {
        Self {
            sensors: SensorSet::All,
            lambda: LambdaSetting::Rule,
            candidates: LAMBDA_PER_ROW_GRID.to_vec(),
            sweep_n: sweep(),
            down_sweep: true,
        }
    }
}

impl ClosedOptions {
    /// The options of the experiments before issue 25: all sensors, λ = 1e-4 absolute,
    /// the paper's sweep, no down-sweep.
    pub fn legacy() -> Self {
        Self {
            lambda: LambdaSetting::Absolute(LEGACY_LAMBDA),
            down_sweep: false,
            ..Self::default()
        }
    }

    /// The teacher-forcing sizes and the state of these options.
    pub fn settings(&self) -> ClosedLoopSettings {
        ClosedLoopSettings {
            sensors: self.sensors.sensors().iter().map(|s| s.to_string()).collect(),
            ..ClosedLoopSettings::default()
        }
    }

    /// Checks the options.
    pub fn check(&self) -> Result<(), ExperimentError> {
        if self.sweep_n.len() < 2 || self.sweep_n.iter().any(|f| !f.is_finite()) {
            return Err(ExperimentError::Invalid(format!(
                "a sweep needs at least two finite loads, got {:?}",
                self.sweep_n
            )));
        }
        let bad = |l: f64| !(l.is_finite() && l >= 0.0);
        match self.lambda {
            LambdaSetting::PerRow(l) | LambdaSetting::Absolute(l) if bad(l) => {
                return Err(ExperimentError::Invalid(format!(
                    "lambda must be finite and >= 0, got {l}"
                )));
            }
            LambdaSetting::Rule if self.candidates.is_empty() || self.candidates.iter().any(|l| bad(*l)) => {
                return Err(ExperimentError::Invalid(
                    "the λ rule needs a non-empty list of finite candidates >= 0".into(),
                ));
            }
            _ => {}
        }
        Ok(())
    }
}

/// The load sweep of every protocol: 100 → 250 N by 5 N.
pub fn sweep() -> Vec<f64> {
    loads(100.0, 250.0, 5.0)
}

/// A protocol's closed-loop commands: the up-sweep, and the down-sweep when it ran.
#[derive(Debug, Clone)]
pub struct SweepRun {
    /// u_n over the up-sweep, one window of [`WINDOW`] steps per load.
    pub up: Vec<f64>,
    /// u_n over the down-sweep (the loads backwards), if run.
    pub down: Option<Vec<f64>>,
    /// The trained readout.
    pub trained: Trained,
    /// The trained targets' attractors (last 1000 trained steps of each block).
    pub targets: Vec<(f64, Attractor)>,
}

/// Steps of one [`simulate`] run.
pub fn simulate_steps(p: Protocol, opts: &ClosedOptions) -> usize {
    let s = opts.settings();
    let sweeps = if opts.down_sweep { 2 } else { 1 };
    p.blocks().len() * (s.wash + s.train) + s.forced + sweeps * opts.sweep_n.len() * WINDOW
}

/// The attractor of a stretch of a target signal. A noise-free target repeats its values
/// exactly, which the classifier reads as riding a clamp; a target is no closed loop and has
/// none, so its clamp share is 0.
pub fn target_attractor(u: &[f64], tau_s: f64) -> Attractor {
    let mut a = regime::classify(u, tau_s);
    a.clamp_share = 0.0;
    a.rides_clamp = false;
    a
}

/// The targets' attractors of protocol `p` (the last 1000 trained steps of each block).
pub fn target_attractors(p: Protocol, seed: u64) -> Result<Vec<(f64, Attractor)>, ExperimentError> {
    let s = ClosedLoopSettings::default();
    let kept = WINDOW - DISCARD;
    let end = s.wash + s.train;
    p.blocks()
        .iter()
        .map(|(signal, load)| {
            let series = signal.generate(end + 1, p.tau_s(), seed)?;
            Ok((
                *load,
                target_attractor(&series.pressure_mpa[end - kept..end], p.tau_s()),
            ))
        })
        .collect()
}

/// Teacher forcing on every block, training with `lambda`, the forced steps, the up-sweep
/// and (with `opts.down_sweep`) the down-sweep, on the run `p.name()` of `ctx` (so the same
/// seed gives the same muscle whatever the settings). Advances `progress` only.
pub fn simulate(
    ctx: &Context<'_>,
    p: Protocol,
    opts: &ClosedOptions,
    lambda: &Lambda,
    progress: &dyn Progress,
) -> Result<SweepRun, ExperimentError> {
    let ctx = Context { progress, ..*ctx };
    let settings = opts.settings();
    let tau = p.tau_s();
    let blocks = p.blocks();
    let sweep = &opts.sweep_n;
    let mut rig = ctx.rig(p.name(), tau, blocks[0].1)?;
    let mut lp = settings.new_loop(rig.as_ref())?;
    let mut data = RidgeData::new(lp.multiplexer().dim(), 1);
    let mut last_series = None;
    for (signal, load) in &blocks {
        let series = signal.generate(settings.wash + settings.train + settings.forced + 1, tau, ctx.seed)?;
        let block = ForcedBlock {
            wash: settings.wash,
            train: settings.train,
            load_n: Some(*load),
        };
        protocol::collect_teacher_forced(&mut lp, rig.as_mut(), &series.pressure_mpa, block, &mut data, progress)?;
        last_series = Some(series);
    }
    let trained = data.train(lambda)?;
    lp.set_readout(trained.readout.clone())?;
    let series = last_series.ok_or_else(|| ExperimentError::Invalid("no training block".into()))?;
    let offset = settings.wash + settings.train;
    protocol::drive(
        &mut lp,
        rig.as_mut(),
        settings.forced,
        progress,
        |i| Drive::Open(series.pressure_mpa[offset + i]),
        |_| None,
        |_, _, _| Ok(()),
    )?;
    let (_, up) = closed_loop(&mut lp, rig.as_mut(), sweep.len() * WINDOW, &ctx, |i| {
        (i % WINDOW == 0).then(|| sweep[i / WINDOW])
    })?;
    let down = if opts.down_sweep {
        let n = sweep.len();
        let (_, d) = closed_loop(&mut lp, rig.as_mut(), n * WINDOW, &ctx, |i| {
            (i % WINDOW == 0).then(|| sweep[n - 1 - i / WINDOW])
        })?;
        Some(d)
    } else {
        None
    };
    Ok(SweepRun {
        up,
        down,
        trained,
        targets: target_attractors(p, ctx.seed)?,
    })
}

/// The λ of Eq. 5 for `setting` (and the rule's choice when it chose).
pub fn resolve_lambda(
    ctx: &Context<'_>,
    p: Protocol,
    opts: &ClosedOptions,
) -> Result<(Lambda, Option<LambdaChoice>), ExperimentError> {
    Ok(match opts.lambda {
        LambdaSetting::Rule => {
            let choice = lambda_rule::choose(ctx, p, opts)?;
            (Lambda::PerRow(choice.per_row), Some(choice))
        }
        LambdaSetting::PerRow(l) => (Lambda::PerRow(l), None),
        LambdaSetting::Absolute(l) => (Lambda::Fixed(l), None),
    })
}

/// The absolute λ a server's `Train` must be sent to train what [`simulate`] trains with
/// `lambda` on protocol `p` (the same bits: [`lambda_from_per_row`] on the rows).
pub fn absolute_lambda(p: Protocol, lambda: &Lambda) -> Result<f64, ExperimentError> {
    let rows = (p.blocks().len() * ClosedLoopSettings::default().train) as u64;
    match lambda {
        Lambda::Fixed(l) => Ok(*l),
        Lambda::PerRow(l) => Ok(lambda_from_per_row(*l, rows)),
        other => Err(ExperimentError::Invalid(format!(
            "a closed-loop protocol trains with one λ, not {other:?}"
        ))),
    }
}

/// Runs protocol `p` with the default options.
pub fn run(ctx: &Context<'_>, st: &Staging, p: Protocol) -> Result<Outcome, ExperimentError> {
    run_with(ctx, st, p, &ClosedOptions::default())
}

/// Runs protocol `p` with `opts`: λ (by the rule, unless set), the sweeps, the analysis.
pub fn run_with(
    ctx: &Context<'_>,
    st: &Staging,
    p: Protocol,
    opts: &ClosedOptions,
) -> Result<Outcome, ExperimentError> {
    opts.check()?;
    let rule_steps = if opts.lambda == LambdaSetting::Rule {
        lambda_rule::steps(p, opts)
    } else {
        0
    };
    ctx.progress
        .start(p.name(), (rule_steps + simulate_steps(p, opts)) as u64);
    let (lambda, choice) = resolve_lambda(ctx, p, opts)?;
    let run = simulate(ctx, p, opts, &lambda, ctx.progress)?;
    ctx.progress.finish();
    let training = TrainingRecord {
        lambda: run.trained.readout.lambda,
        lambda_per_row: run.trained.lambda_per_row,
        n_train: run.trained.readout.n_train,
        sensors: opts.sensors,
        lambda_setting: opts.lambda.name(),
        lambda_choice: choice,
    };
    analyse_with(st, p, &run.up, run.down.as_deref(), &training, opts)
}

#[cfg(test)]
mod tests {
    use super::*;
    use pamrc_core::reservoir::regime::Regime;

    #[test]
    fn options_are_checked() {
        assert!(ClosedOptions::default().check().is_ok());
        let bad = ClosedOptions {
            lambda: LambdaSetting::PerRow(f64::NAN),
            ..ClosedOptions::default()
        };
        assert!(bad.check().is_err());
        let none = ClosedOptions {
            candidates: Vec::new(),
            ..ClosedOptions::default()
        };
        assert!(none.check().is_err());
        let short = ClosedOptions {
            sweep_n: vec![100.0],
            ..ClosedOptions::default()
        };
        assert!(short.check().is_err());
    }

    #[test]
    fn a_per_row_lambda_sent_to_a_server_is_the_product_simulate_uses() {
        assert_eq!(
            absolute_lambda(Protocol::A, &Lambda::PerRow(1e-2)).unwrap(),
            1e-2 * 4000.0
        );
        assert_eq!(
            absolute_lambda(Protocol::B, &Lambda::PerRow(1e-2)).unwrap(),
            1e-2 * 8000.0
        );
        assert_eq!(absolute_lambda(Protocol::C, &Lambda::Fixed(1e-4)).unwrap(), 1e-4);
        assert!(absolute_lambda(Protocol::C, &Lambda::grid()).is_err());
    }

    #[test]
    fn targets_are_what_was_trained() {
        let a = target_attractors(Protocol::A, 7).unwrap();
        assert_eq!(a[0].1.regime, Regime::Periodic(1));
        assert!((a[0].1.period_s.unwrap() - 1.2).abs() < 0.02);
        let d = target_attractors(Protocol::D, 7).unwrap();
        assert_eq!(d[0].1.regime, Regime::Periodic(4));
        let c = target_attractors(Protocol::C, 7).unwrap();
        assert_eq!(c[0].1.regime, Regime::Chaotic);
        let s6 = target_attractors(Protocol::BothSides, 7).unwrap();
        assert_eq!(s6.len(), 2);
        assert_eq!((s6[0].0, s6[0].1.regime), (250.0, Regime::Periodic(4)));
        assert_eq!((s6[1].0, s6[1].1.regime), (100.0, Regime::Chaotic));
    }
}
