//! Identifiability (issue 17): a twin whose chosen parameters are perturbed by ±20 % records
//! 5,000 steps of a random staircase of commands (with its sensor noise, load fluctuation and
//! resistance drift on); a calibration from the defaults recovers each perturbed parameter
//! within 5 % and brings the sensors' NMSE down to the noise floor (the NMSE of the true
//! parameters replayed against the same recording).

use pamrc_calibrate::{fit, FitSettings, FitSpace, Objective, Recording, RecordingObjective};
use pamrc_core::pam::{noise, PamParams, PamTwin, Sensor};
use pamrc_core::rig::{Rig, StepCommand};
use pamrc_experiments::NoProgress;
use rand::Rng;

/// Steps recorded (the 5,000).
const STEPS: usize = 5000;
/// The perturbed parameters and their factors (±20 %).
const PERTURBED: [(&str, f64); 4] = [
    ("fill_tau_s", 1.2),
    ("exhaust_tau_s", 0.8),
    ("stiffness_a_per_s2", 1.2),
    ("resistance_fast_gain", 0.8),
];
/// Recovery tolerance (the 5 %).
const RECOVERED: f64 = 0.05;

fn record(truth: &PamParams) -> Recording {
    let mut twin = PamTwin::new("truth", truth.clone(), 11).expect("the perturbed twin is valid");
    let mut rng = noise::stream(5, "identifiability/commands");
    let mut commands = Vec::with_capacity(STEPS);
    let mut samples = Vec::new();
    for _ in 0..STEPS {
        let u = rng.random_range(0.1..0.5);
        commands.push(u);
        samples.extend(
            twin.step(&StepCommand::pressure(u))
                .expect("a command within range")
                .values,
        );
    }
    Recording::new(
        truth.tau_s,
        truth.subsamples,
        Sensor::ALL.iter().map(|s| s.name().to_string()).collect(),
        commands,
        vec![truth.initial_load_n; STEPS],
        samples,
        "perturbed twin",
    )
    .expect("a consistent recording")
}

#[test]
fn perturbed_parameters_are_recovered_within_five_percent_at_the_noise_floor() {
    let defaults = PamParams::default();
    let mut truth = defaults.clone();
    for (name, factor) in PERTURBED {
        let v = truth.get(name).expect("a numeric parameter");
        truth.set(name, v * factor).expect("within its bounds");
    }
    let objective = RecordingObjective::new(record(&truth));
    let floor = objective.evaluate(&truth).expect("the truth replays");
    let start = objective.evaluate(&defaults).expect("the defaults replay");
    let names: Vec<&str> = PERTURBED.iter().map(|(n, _)| *n).collect();
    let space = FitSpace::new(&names).expect("fittable parameters");
    let settings = FitSettings {
        max_evaluations: 600,
        tolerance: 1e-6,
        ..FitSettings::default()
    };
    let out = fit(&objective, &defaults, &space, &settings, &NoProgress).expect("the fit runs");
    assert_eq!(out.failed_evaluations, 0, "{:?}", out.first_failure);
    // What the run measured, for `cargo test -- --nocapture` and the note.
    eprintln!(
        "identifiability: loss start {:.6} -> fitted {:.6}, floor {:.6} ({} evaluations)",
        start.loss, out.best.loss, floor.loss, out.evaluations
    );
    for (name, _) in PERTURBED {
        let (got, want) = (out.params.get(name).expect("fitted"), truth.get(name).expect("set"));
        let miss = (got / want - 1.0).abs();
        eprintln!(
            "identifiability: {name}: true {want:.6}, recovered {got:.6} ({:+.3} %)",
            100.0 * (got / want - 1.0)
        );
        assert!(
            miss < RECOVERED,
            "{name}: recovered {got}, true {want} ({:.2} % off; start {})",
            100.0 * miss,
            defaults.get(name).expect("default")
        );
    }
    // The fit is at the noise floor: within 2 % of the truth's NMSE (it may be below it by
    // fitting part of the noise), far below the start's.
    assert!(
        out.best.loss <= floor.loss * 1.02,
        "fitted loss {} vs the floor {} (start {})",
        out.best.loss,
        floor.loss,
        start.loss
    );
    assert!(
        start.loss > 3.0 * floor.loss,
        "the perturbation is visible: start {} floor {}",
        start.loss,
        floor.loss
    );
    for (part, &v) in &out.best.parts {
        let f = floor.parts[part];
        assert!(v <= f * 1.05 + 1e-9, "{part}: fitted NMSE {v} vs floor {f}");
    }
}
