//! `arm-rossler`: the Rössler task of paper Fig. 6 with reservoirs of 1, 2 and 3 muscles,
//! and with the antagonistic arm.
//!
//! The paper's single muscle reproduces only the main spectral peak of the Rössler y₁ and
//! attributes the failure to a single PAM's memory. Here the same protocol (spec 2: 1000
//! washout, 4000 teacher-forced training steps, 1000 forced steps, then closed loop) runs on
//! K = 1, 2, 3 independent twins (loads 100, 130, 160 N: the same input, different operating
//! points [A]) with one output per muscle, each trained on the next target pressure, and on
//! the arm (flexor driven by p*, extensor by its mirror). The first muscle's closed-loop
//! command is compared with the target's continuation: its first three spectral peaks and
//! the spectral distance ([`super::spectral_distance`]).

use serde_json::{json, Value};

use super::{mirrored, new_arm, run_phase, spectral_distance, spectral_peaks, teacher_force};
use crate::embed::Target;
use crate::output::{fmt, Comparison};
use crate::plot::{self, Panel, Series};
use crate::protocol::ClosedLoopSettings;
use crate::{Context, ExperimentError, Outcome, Staging};
use pamrc_core::pam::PamTwin;
use pamrc_core::reservoir::metrics::{delay_coordinates, welch, Spectrum};
use pamrc_core::rig::Rig;
use pamrc_core::session::{PhaseKind, PhaseSpec};

/// Loads of the independent twins, N [A]: the paper's training load and two more below the
/// open-loop bifurcation (spec 1.9), so the muscles answer the same input differently.
pub const TWIN_LOADS_N: [f64; 3] = [100.0, 130.0, 160.0];
/// Closed-loop steps analysed [A]: longer than spec 2's 2000 so that the Welch spectrum
/// (512-point segments) averages 15 segments.
pub const CLOSED_STEPS: usize = 4000;
/// Peaks compared.
pub const PEAKS: usize = 3;

/// One reservoir's closed-loop result.
struct Case {
    name: String,
    muscles: usize,
    closed_u: Vec<f64>,
    spectrum: Spectrum,
    train_nmse: Vec<f64>,
}

fn peaks_json(s: &Spectrum) -> Value {
    let p = spectral_peaks(s, PEAKS);
    json!(p
        .iter()
        .map(|(f, pw)| json!({ "frequency_hz": f, "power": pw }))
        .collect::<Vec<_>>())
}

fn peak_list(s: &Spectrum) -> String {
    spectral_peaks(s, PEAKS)
        .iter()
        .map(|(f, _)| format!("{f:.3}"))
        .collect::<Vec<_>>()
        .join(", ")
}

/// Teacher forcing and closed loop on `rigs` with drives `signals`; the first rig's
/// closed-loop commands.
fn case(
    ctx: &Context<'_>,
    name: &str,
    rigs: &mut [&mut dyn Rig],
    signals: Vec<Vec<f64>>,
    settings: &ClosedLoopSettings,
    tau: f64,
) -> Result<Case, ExperimentError> {
    let mut forced = teacher_force(rigs, signals, settings, ctx)?;
    let phase = PhaseSpec::new(PhaseKind::Closed, CLOSED_STEPS as u64, "closed");
    let closed = run_phase(&mut forced.engine, rigs, &phase, ctx, |_| {})?;
    let closed_u: Vec<f64> = closed.iter().map(|r| r.u_mpa[0]).collect();
    Ok(Case {
        name: name.into(),
        muscles: rigs.len(),
        spectrum: welch(&closed_u, tau),
        closed_u,
        train_nmse: forced.report.train_nmse,
    })
}

/// Runs the experiment.
pub fn run(ctx: &Context<'_>, st: &Staging) -> Result<Outcome, ExperimentError> {
    let settings = ClosedLoopSettings::default();
    let muscle = super::muscle_params(ctx)?;
    let tau = Target::Rossler.tau_s();
    let total = settings.wash + settings.train + settings.forced + CLOSED_STEPS + 1;
    let series = Target::Rossler.signal().generate(total, tau, ctx.seed)?;
    let p = series.pressure_mpa.clone();
    let per_run = (settings.wash + settings.train + settings.forced + CLOSED_STEPS) as u64;
    ctx.progress.start("arm-rossler", per_run * 4);
    let mut cases = Vec::new();
    for k in 1..=TWIN_LOADS_N.len() {
        let name = format!("{k} PAM{}", if k > 1 { "s" } else { "" });
        let mut twins = TWIN_LOADS_N[..k]
            .iter()
            .enumerate()
            .map(|(i, &load)| {
                let params = pamrc_core::pam::PamParams {
                    tau_s: tau,
                    initial_load_n: load,
                    ..muscle.clone()
                };
                PamTwin::new(
                    &format!("twin-{i}"),
                    params,
                    ctx.run_seed(&format!("arm-rossler/{k}/{i}")),
                )
            })
            .collect::<Result<Vec<_>, _>>()?;
        let mut rigs: Vec<&mut dyn Rig> = twins.iter_mut().map(|t| t as &mut dyn Rig).collect();
        cases.push(case(ctx, &name, &mut rigs, vec![p.clone()], &settings, tau)?);
    }
    let (_arm, [mut f, mut e]) = new_arm(ctx, "arm-rossler/arm")?;
    let mut rigs: [&mut dyn Rig; 2] = [&mut f, &mut e];
    let mirror = mirrored(&p, [0.1, 0.5]);
    cases.push(case(
        ctx,
        "arm (2 coupled PAMs)",
        &mut rigs,
        vec![p.clone(), mirror],
        &settings,
        tau,
    )?);
    ctx.progress.finish();

    let start = settings.wash + settings.train + settings.forced;
    let target = &p[start..start + CLOSED_STEPS];
    let target_spec = welch(target, tau);
    let mut summary = vec![Comparison::new(
        "target: first three spectral peaks (Hz)",
        peak_list(&target_spec),
        "—",
        "Rössler y₁ mapped to [0.1, 0.5] MPa",
    )];
    let mut rows = Vec::new();
    for c in &cases {
        let d = spectral_distance(&target_spec, &c.spectrum);
        summary.push(Comparison::new(
            &format!("{}: first three peaks (Hz) / spectral distance", c.name),
            format!("{} / {}", peak_list(&c.spectrum), fmt(d, 3)),
            if c.muscles == 1 && c.name.starts_with('1') {
                "only the main peak (Fig. 6)"
            } else {
                "—"
            },
            "distance: total variation of the normalised spectra, 0 = same shape",
        ));
        rows.push(json!({
            "reservoir": c.name,
            "muscles": c.muscles,
            "peaks": peaks_json(&c.spectrum),
            "spectral_distance": d,
            "dominant_period_s": c.spectrum.dominant_period_s(),
            "train_nmse": c.train_nmse,
        }));
    }
    figures(st, &cases, target, &target_spec, tau)?;
    let results = json!({
        "target": { "peaks": peaks_json(&target_spec), "dominant_period_s": target_spec.dominant_period_s() },
        "reservoirs": rows,
        "settings": {
            "tau_s": tau,
            "signal": Target::Rossler.signal(),
            "twin_loads_n": TWIN_LOADS_N,
            "sensors": settings.sensors,
            "wash": settings.wash, "train": settings.train, "forced": settings.forced, "closed": CLOSED_STEPS,
            "clamp_mpa": settings.clamp_mpa,
            "analysed": "the first muscle's closed-loop command u_n against the target's continuation",
        },
    });
    Ok(Outcome {
        results,
        summary,
        notes: String::new(),
    })
}

fn figures(
    st: &Staging,
    cases: &[Case],
    target: &[f64],
    target_spec: &Spectrum,
    tau: f64,
) -> Result<(), ExperimentError> {
    let spec = |s: &Spectrum| -> Vec<(f64, f64)> {
        s.frequency_hz
            .iter()
            .zip(&s.power)
            .skip(1)
            .filter(|(_, p)| **p > 0.0)
            .map(|(f, p)| (*f, *p))
            .collect()
    };
    let mut panels = Vec::new();
    for c in cases {
        panels.push(
            Panel::new(&format!("{}: power spectrum", c.name), "f (Hz)", "PSD (MPa²/Hz)")
                .with(Series::line("target", spec(target_spec), 6))
                .with(Series::line("closed loop", spec(&c.spectrum), 1))
                .log_y(),
        );
    }
    plot::render(&st.path("spectra.png"), &panels, 2, (620, 400))?;
    let mut panels = vec![
        Panel::new("target (delay 3)", "u_n (MPa)", "u_n+3 (MPa)").with(Series::points(
            "",
            delay_coordinates(target, 3),
            6,
            1,
        )),
    ];
    for c in cases {
        panels.push(
            Panel::new(&format!("{} (delay 3)", c.name), "u_n (MPa)", "u_n+3 (MPa)").with(Series::points(
                "",
                delay_coordinates(&c.closed_u, 3),
                1,
                1,
            )),
        );
    }
    plot::render(&st.path("attractors.png"), &panels, 3, (420, 400))?;
    let n = 400.min(target.len());
    let mut ts = Panel::new("closed loop, first 40 s", "t (s)", "u (MPa)").with(Series::line(
        "target",
        target[..n]
            .iter()
            .enumerate()
            .map(|(i, v)| (i as f64 * tau, *v))
            .collect(),
        6,
    ));
    for (j, c) in cases.iter().enumerate() {
        ts = ts.with(Series::line(
            &c.name,
            c.closed_u[..n]
                .iter()
                .enumerate()
                .map(|(i, v)| (i as f64 * tau, *v))
                .collect(),
            j + 1,
        ));
    }
    plot::render(&st.path("timeseries.png"), &[ts], 1, (1100, 380))?;
    Ok(())
}
