//! The readout settings of the closed-loop experiments (issue 25): which sensors feed the
//! closed loop and how λ is chosen. The paper states neither (only L = 5, and 20 = 4 × 5
//! variables for the IPC; its Table S1 is not available), so both are settings, recorded in
//! `results.json`, and the default λ comes from one rule, fixed before any switching load
//! was looked at and the same for every protocol:
//!
//! > **λ rule.** Among the per-row candidates λ' (ridge λ = λ'·N on z-scored features, see
//! > [`pamrc_core::reservoir::ridge`]), keep those whose closed loop *holds the trained
//! > attractor at every trained load*: teacher-force the trained target for the usual 1,000
//! > steps at its load, close the loop for 2,000 steps, and classify the last 1,000
//! > ([`regime::classify`]); it holds when it does not differ from the target's own
//! > attractor ([`Attractor::differs_from`]: same kind and branches, period within 10 %,
//! > amplitude within 30 %, same clamp riding). Of those, take the one with the lowest
//! > validation NMSE on the held-out last 10 % of the teacher-forced rows (the larger λ' on
//! > a tie). If none holds, take the lowest validation NMSE and say so.
//!
//! The rule asks only what training is for — that the loop reproduce what it was trained on
//! where it was trained — and how well the readout predicts held-out data; it never looks at
//! another load. It runs on its own rig run (`<protocol>/lambda-rule`, reset from its own
//! seed), so the sweep's run is not the one λ was chosen on.

use serde::Serialize;

use super::bifurcation_closed::{target_attractor, ClosedOptions, Protocol, DISCARD, WINDOW};
use super::embed::closed_loop;
use super::protocol::{self, ForcedBlock};
use super::{Context, ExperimentError};
use pamrc_core::reservoir::regime::{self, Attractor, Change};
use pamrc_core::reservoir::{Drive, Lambda, RidgeData};

/// The rule in one sentence, for `results.json` and `summary.md`.
pub const RULE: &str = "lowest validation NMSE (held-out last 10 % of the teacher-forced rows) among the per-row λ' whose closed loop holds the trained attractor at every trained load (teacher-forced 1000 steps, closed 2000, the last 1000 classified; same kind and branches, period within 10 %, amplitude within 30 %, same clamp riding); none holding: the lowest validation NMSE";

/// How λ is set for a closed-loop protocol.
#[derive(Debug, Clone, PartialEq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum LambdaSetting {
    /// The λ rule of this module over [`ClosedOptions::candidates`].
    Rule,
    /// This λ' per row.
    PerRow(f64),
    /// This absolute λ (the experiments before issue 25 used 1e-4).
    Absolute(f64),
}

impl LambdaSetting {
    /// `rule`, `per_row` or `absolute`.
    pub fn name(&self) -> &'static str {
        match self {
            LambdaSetting::Rule => "rule",
            LambdaSetting::PerRow(_) => "per_row",
            LambdaSetting::Absolute(_) => "absolute",
        }
    }
}

/// The closed loop at one trained load under one candidate.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Hold {
    /// The trained load, N.
    pub load_n: f64,
    /// The target's attractor (the last 1000 trained target steps).
    pub target: Attractor,
    /// The closed loop's attractor there.
    pub closed: Attractor,
    /// How it differs from the target (`None`: it holds).
    pub differs: Option<Change>,
}

/// One candidate λ'.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Candidate {
    /// λ' per row.
    pub per_row: f64,
    /// Its validation NMSE (fitted on the first 90 % of each block's rows).
    pub validation_nmse: Option<f64>,
    /// Each trained load's check (empty when training failed).
    pub holds: Vec<Hold>,
    /// It holds at every trained load.
    pub held: bool,
    /// Why training failed, if it did.
    pub error: Option<String>,
}

/// What the rule chose and why.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct LambdaChoice {
    /// The rule.
    pub rule: &'static str,
    /// The chosen λ' per row.
    pub per_row: f64,
    /// Whether the chosen λ' held every trained attractor.
    pub held: bool,
    /// Every candidate.
    pub candidates: Vec<Candidate>,
    /// The run the rule used.
    pub run: String,
}

/// Steps the rule's run takes for protocol `p` with `candidates` candidates.
pub fn steps(p: Protocol, opts: &ClosedOptions) -> usize {
    let s = opts.settings();
    let blocks = p.blocks().len();
    blocks * (s.wash + s.train) + opts.candidates.len() * blocks * (s.forced + WINDOW)
}

/// Chooses λ' for protocol `p` by the rule of this module, on its own run of `ctx`'s rigs.
pub fn choose(ctx: &Context<'_>, p: Protocol, opts: &ClosedOptions) -> Result<LambdaChoice, ExperimentError> {
    if opts.candidates.is_empty() {
        return Err(ExperimentError::Invalid(
            "the λ rule needs at least one candidate λ'".into(),
        ));
    }
    let settings = opts.settings();
    let tau = p.tau_s();
    let blocks = p.blocks();
    let run = format!("{}/lambda-rule", p.name());
    let mut rig = ctx.rig(&run, tau, blocks[0].1)?;
    let mut lp = settings.new_loop(rig.as_ref())?;
    let mut data = RidgeData::new(lp.multiplexer().dim(), 1);
    let n = settings.wash + settings.train + opts.candidates.len() * settings.forced + 1;
    let mut series = Vec::with_capacity(blocks.len());
    for (signal, load) in &blocks {
        let s = signal.generate(n, tau, ctx.seed)?;
        let block = ForcedBlock {
            wash: settings.wash,
            train: settings.train,
            load_n: Some(*load),
        };
        protocol::collect_teacher_forced(&mut lp, rig.as_mut(), &s.pressure_mpa, block, &mut data, ctx.progress)?;
        series.push(s.pressure_mpa);
    }
    let kept = WINDOW - DISCARD;
    let end = settings.wash + settings.train;
    let targets: Vec<Attractor> = series
        .iter()
        .map(|s| target_attractor(&s[end - kept..end], tau))
        .collect();
    let scores = data.validation_nmse_per_row(&opts.candidates);
    let mut candidates = Vec::with_capacity(opts.candidates.len());
    for (ci, (&per_row, score)) in opts.candidates.iter().zip(&scores).enumerate() {
        let trained = match data.train(&Lambda::PerRow(per_row)) {
            Ok(t) => t,
            Err(e) => {
                candidates.push(Candidate {
                    per_row,
                    validation_nmse: *score,
                    holds: Vec::new(),
                    held: false,
                    error: Some(e.to_string()),
                });
                continue;
            }
        };
        lp.set_readout(trained.readout)?;
        let mut holds = Vec::with_capacity(blocks.len());
        for (b, (_, load)) in blocks.iter().enumerate() {
            let offset = end + ci * settings.forced;
            let s = &series[b];
            protocol::drive(
                &mut lp,
                rig.as_mut(),
                settings.forced,
                ctx.progress,
                |i| Drive::Open(s[offset + i]),
                |i| (i == 0).then_some(*load),
                |_, _, _| Ok(()),
            )?;
            let (_, u) = closed_loop(&mut lp, rig.as_mut(), WINDOW, ctx, |_| None)?;
            let closed = regime::classify(&u[DISCARD..], tau);
            let differs = closed.differs_from(&targets[b]);
            holds.push(Hold {
                load_n: *load,
                target: targets[b].clone(),
                closed,
                differs,
            });
        }
        let held = holds.iter().all(|h| h.differs.is_none());
        candidates.push(Candidate {
            per_row,
            validation_nmse: *score,
            holds,
            held,
            error: None,
        });
    }
    let (per_row, held) = pick(&candidates);
    Ok(LambdaChoice {
        rule: RULE,
        per_row,
        held,
        candidates,
        run,
    })
}

/// The rule's pick among scored candidates: (λ', whether it held).
pub fn pick(candidates: &[Candidate]) -> (f64, bool) {
    let score = |c: &Candidate| c.validation_nmse.unwrap_or(f64::INFINITY);
    let best = |held_only: bool| {
        candidates
            .iter()
            .filter(|c| c.error.is_none() && (!held_only || c.held))
            .min_by(|a, b| score(a).total_cmp(&score(b)).then(b.per_row.total_cmp(&a.per_row)))
    };
    match best(true) {
        Some(c) => (c.per_row, true),
        None => (best(false).map_or(candidates[0].per_row, |c| c.per_row), false),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn candidate(per_row: f64, nmse: f64, held: bool) -> Candidate {
        Candidate {
            per_row,
            validation_nmse: Some(nmse),
            holds: Vec::new(),
            held,
            error: None,
        }
    }

    #[test]
    fn the_rule_takes_the_best_validation_among_those_that_hold() {
        let c = [
            candidate(1e-8, 0.001, false),
            candidate(1e-4, 0.002, true),
            candidate(1e-2, 0.003, true),
            candidate(1.0, 0.2, false),
        ];
        assert_eq!(pick(&c), (1e-4, true));
        // A tie goes to the larger λ'.
        let tie = [candidate(1e-4, 0.002, true), candidate(1e-3, 0.002, true)];
        assert_eq!(pick(&tie), (1e-3, true));
        // None holds: the best validation, flagged.
        let none = [candidate(1e-8, 0.001, false), candidate(1e-2, 0.003, false)];
        assert_eq!(pick(&none), (1e-8, false));
        // A failed fit is never picked.
        let mut failed = candidate(1e-6, 0.0, true);
        failed.error = Some("singular".into());
        assert_eq!(pick(&[failed, candidate(1e-2, 0.5, true)]), (1e-2, true));
    }
}
