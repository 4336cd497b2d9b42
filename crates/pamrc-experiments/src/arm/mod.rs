//! Experiments on the antagonistic arm and on reservoirs of several muscles (issue 16,
//! spec 8 [E]): beyond the paper, so nothing here is compared with a paper figure, and
//! every number is reported as measured.
//!
//! - [`limit_cycle`] (`arm-limit-cycle`): a joint-angle limit cycle embedded with both
//!   muscles in closed loop (K = 2 outputs, each clamped by paper Eq. 6); period and
//!   amplitude against the teacher-forced motion; the return after a push (a load pulse).
//! - [`rossler`] (`arm-rossler`): the Rössler task (paper Fig. 6) with 1, 2 and 3 muscles
//!   and with the arm; the first three spectral peaks and the spectral distance.
//! - [`bifurcation`] (`arm-bifurcation`): a sweep of one muscle's load under the closed
//!   loop of `arm-limit-cycle`: the bifurcation diagram of the joint angle.
//!
//! The runs use in-process twins and arms with the parameters of the context's rig source
//! (they need several rigs stepped together, which a [`crate::RigSource`] does not lend).
//! Each drives a [`pamrc_core::session::Engine`]: the same arithmetic as a server session.

pub mod bifurcation;
pub mod limit_cycle;
pub mod rossler;

use pamrc_core::pam::arm::{ArmParams, ArmRig, SharedArm};
use pamrc_core::pam::PamParams;
use pamrc_core::reservoir::metrics::Spectrum;
use pamrc_core::rig::Rig;
use pamrc_core::session::{Engine, EngineConfig, PhaseKind, PhaseSpec, StepOutcome, TrainReport};

use super::protocol::ClosedLoopSettings;
use super::{Context, ExperimentError};

/// The muscle parameters of the context's rig source; the arm experiments need them to
/// build their own twins and arms.
pub fn muscle_params(ctx: &Context<'_>) -> Result<PamParams, ExperimentError> {
    ctx.rigs.params().cloned().ok_or_else(|| {
        ExperimentError::Invalid(format!(
            "the arm experiments step several muscles together in this process; they cannot run on the rig source `{}` (run them without a remote rig)",
            ctx.rigs.describe()
        ))
    })
}

/// The default arm with the context's muscle parameters (the arm's own load range: a
/// muscle of the arm starts without extra load).
pub fn arm_params(ctx: &Context<'_>) -> Result<ArmParams, ExperimentError> {
    let muscle = muscle_params(ctx)?;
    let base = ArmParams::default();
    Ok(ArmParams {
        muscle: PamParams {
            load_min_n: base.muscle.load_min_n,
            load_max_n: base.muscle.load_max_n,
            initial_load_n: base.muscle.initial_load_n,
            ..muscle
        },
        ..base
    })
}

/// A new arm `id` for the run `run`, seeded from the context.
pub fn new_arm(ctx: &Context<'_>, run: &str) -> Result<(SharedArm, [ArmRig; 2]), ExperimentError> {
    let arm = SharedArm::new("arm", arm_params(ctx)?, ctx.run_seed(run))?;
    let rigs = arm.rigs();
    Ok((arm, rigs))
}

/// Teacher-forced drive of the pair: the flexor follows p*, the extensor its mirror
/// p_lo + p_hi − p* (antagonistic), so that the joint swings with the target [A].
pub fn mirrored(p: &[f64], range_mpa: [f64; 2]) -> Vec<f64> {
    p.iter().map(|v| range_mpa[0] + range_mpa[1] - v).collect()
}

/// One step of a run as the experiments keep it.
#[derive(Debug, Clone, PartialEq)]
pub struct Record {
    /// Commands per rig, MPa.
    pub u_mpa: Vec<f64>,
    /// Outputs per rig (NaN before training).
    pub y_hat: Vec<f64>,
    /// Joint angle at the L sub-samples (empty without an arm), rad.
    pub angle_rad: Vec<f64>,
    /// Whether any tendon was slack during the step.
    pub slack: bool,
}

impl From<&StepOutcome> for Record {
    fn from(o: &StepOutcome) -> Self {
        Self {
            u_mpa: o.u_mpa.clone(),
            y_hat: if o.y_hat.is_empty() {
                vec![f64::NAN; o.u_mpa.len()]
            } else {
                o.y_hat.clone()
            },
            angle_rad: o
                .samples
                .first()
                .and_then(|s| s.joint.as_ref())
                .map(|j| j.angle_rad.clone())
                .unwrap_or_default(),
            slack: o.samples.iter().any(|s| s.flags.slack),
        }
    }
}

/// Runs `steps` steps of `phase` on `rigs`; `before(i, engine)` runs before step i (e.g. a
/// load pulse on the arm).
pub fn run_phase(
    engine: &mut Engine,
    rigs: &mut [&mut dyn Rig],
    phase: &PhaseSpec,
    ctx: &Context<'_>,
    mut before: impl FnMut(u64),
) -> Result<Vec<Record>, ExperimentError> {
    engine.begin_phase(phase)?;
    let mut out = Vec::with_capacity(phase.steps as usize);
    for i in 0..phase.steps {
        before(i);
        let o = engine.step(rigs, phase, i)?;
        out.push(Record::from(&o));
        if (i + 1) % 500 == 0 {
            ctx.progress.advance(500);
        }
    }
    Ok(out)
}

/// What [`teacher_force`] leaves: the trained engine and the forced block.
pub struct Forced {
    /// The engine, trained, after the forced block (ready to close the loop).
    pub engine: Engine,
    /// What training measured.
    pub report: TrainReport,
    /// The teacher-forced prediction block (after training).
    pub forced: Vec<Record>,
}

/// Spec 2's teacher forcing on K rigs: washout, collect (target p*_{k,n+1}), train, then
/// the forced prediction block; `signals[k]` is rig k's drive (length ≥ wash + train +
/// forced + 1).
pub fn teacher_force(
    rigs: &mut [&mut dyn Rig],
    signals: Vec<Vec<f64>>,
    settings: &ClosedLoopSettings,
    ctx: &Context<'_>,
) -> Result<Forced, ExperimentError> {
    let infos: Vec<_> = rigs.iter().map(|r| r.info().clone()).collect();
    let mut engine = Engine::new(
        &infos,
        EngineConfig {
            sensors: settings.sensors.clone(),
            clamp_mpa: settings.clamp_mpa,
            lambda: settings.lambda.clone(),
            per_rig: Vec::new(),
        },
    )?;
    let with = |kind, steps: usize, offset: usize, label: &str| PhaseSpec {
        signals: signals.clone(),
        offset,
        ..PhaseSpec::new(kind, steps as u64, label)
    };
    let wash = with(PhaseKind::Washout, settings.wash, 0, "wash");
    run_phase(&mut engine, rigs, &wash, ctx, |_| {})?;
    let collect = with(PhaseKind::Collect, settings.train, settings.wash, "collect");
    run_phase(&mut engine, rigs, &collect, ctx, |_| {})?;
    let report = engine.train(None)?;
    let open = with(
        PhaseKind::Open,
        settings.forced,
        settings.wash + settings.train,
        "forced",
    );
    let forced = run_phase(&mut engine, rigs, &open, ctx, |_| {})?;
    Ok(Forced { engine, report, forced })
}

/// The joint angle at every sub-sample of `records`, rad.
pub fn angles(records: &[Record]) -> Vec<f64> {
    records.iter().flat_map(|r| r.angle_rad.iter().copied()).collect()
}

/// Half the peak-to-peak swing of `x`.
pub fn amplitude(x: &[f64]) -> f64 {
    let (lo, hi) = x
        .iter()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), &v| (a.min(v), b.max(v)));
    0.5 * (hi - lo)
}

/// The `n` highest local maxima of a spectrum (DC excluded), by power: (frequency Hz,
/// power), highest first, each refined by a parabola through its neighbours.
pub fn spectral_peaks(s: &Spectrum, n: usize) -> Vec<(f64, f64)> {
    let p = &s.power;
    if p.len() < 3 {
        return Vec::new();
    }
    let df = s.frequency_hz[1] - s.frequency_hz[0];
    let mut peaks: Vec<(f64, f64)> = (1..p.len() - 1)
        .filter(|&i| p[i] > p[i - 1] && p[i] >= p[i + 1] && p[i] > 0.0)
        .map(|i| {
            let (a, b, c) = (p[i - 1], p[i], p[i + 1]);
            let denom = a - 2.0 * b + c;
            let delta = if denom.abs() > 0.0 {
                (0.5 * (a - c) / denom).clamp(-0.5, 0.5)
            } else {
                0.0
            };
            (s.frequency_hz[i] + delta * df, b)
        })
        .collect();
    peaks.sort_by(|a, b| b.1.total_cmp(&a.1));
    peaks.truncate(n);
    peaks
}

/// Spectral distance of two spectra on the same bins: the total variation between the
/// power distributions, ½ Σ |P/ΣP − Q/ΣQ| over the non-DC bins; 0 for the same shape, 1 for
/// disjoint spectra [A].
pub fn spectral_distance(a: &Spectrum, b: &Spectrum) -> Option<f64> {
    if a.power.len() != b.power.len() || a.power.len() < 2 {
        return None;
    }
    let sa: f64 = a.power[1..].iter().sum();
    let sb: f64 = b.power[1..].iter().sum();
    if !(sa > 0.0 && sb > 0.0) {
        return None;
    }
    Some(
        0.5 * a.power[1..]
            .iter()
            .zip(&b.power[1..])
            .map(|(p, q)| (p / sa - q / sb).abs())
            .sum::<f64>(),
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn peaks_and_distance_of_hand_spectra() {
        let s = Spectrum {
            frequency_hz: vec![0.0, 1.0, 2.0, 3.0, 4.0, 5.0, 6.0],
            power: vec![9.0, 1.0, 4.0, 1.0, 2.0, 1.0, 0.5],
        };
        let peaks = spectral_peaks(&s, 3);
        assert_eq!(peaks.len(), 2);
        assert_eq!(peaks[0], (2.0, 4.0));
        assert_eq!(peaks[1], (4.0, 2.0));
        assert_eq!(spectral_distance(&s, &s), Some(0.0));
        let other = Spectrum {
            frequency_hz: s.frequency_hz.clone(),
            power: vec![0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0],
        };
        // P/ΣP puts 0.5/9.5 on the last bin: TV = 1 − 0.5/9.5.
        let d = spectral_distance(&s, &other).unwrap();
        assert!((d - (1.0 - 0.5 / 9.5)).abs() < 1e-12, "{d}");
        assert!((amplitude(&[1.0, -3.0, 2.0]) - 2.5).abs() < 1e-15);
        let m = mirrored(&[0.1, 0.5], [0.1, 0.5]);
        assert!((m[0] - 0.5).abs() < 1e-15 && (m[1] - 0.1).abs() < 1e-15, "{m:?}");
    }
}
