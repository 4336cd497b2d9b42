//! `pamrc calibrate`: fits named twin parameters to a rig's recording (the recorded commands
//! and loads replayed through the twin, the sensors' NMSE minimised) or, with `--paper`, to
//! the paper's open-loop figures (Table 1, Fig. 2D), and writes the fitted parameters, the
//! NMSE before and after, figures and sensitivities into `--out`.

use std::path::PathBuf;

use anyhow::{bail, Context as _};
use pamrc_calibrate::objective::DEFAULT_WARMUP_STEPS;
use pamrc_calibrate::paper::{self, PaperObjective};
use pamrc_calibrate::report::{self, Report};
use pamrc_calibrate::sensitivity::sensitivities;
use pamrc_calibrate::{fit, FitSettings, FitSpace, Objective, RecordingObjective};
use pamrc_core::pam::PamParams;

use super::progress::Bars;
use super::recording_input::{self, Hints};

/// Arguments of `pamrc calibrate`.
#[derive(Debug, clap::Args)]
pub struct CalibrateArgs {
    /// The recording: a `pamrc serve` recording (its directory, its `parts/`, or an exported
    /// .parquet file) or a .csv with the same column names.
    #[arg(long, value_name = "PATH", conflicts_with_all = ["samples", "paper"])]
    recording: Option<PathBuf>,
    /// Fit to the paper's open-loop figures (Table 1, Fig. 2D) instead of a recording.
    #[arg(long)]
    paper: bool,
    /// .npy recording: sensor samples, T × L × M (or T × L·M).
    #[arg(long, value_name = "S.npy", requires = "commands")]
    samples: Option<PathBuf>,
    /// .npy recording: the applied commands, T values (MPa).
    #[arg(long, value_name = "U.npy", requires = "samples")]
    commands: Option<PathBuf>,
    /// .npy recording: the loads, T values (N).
    #[arg(long, value_name = "F.npy", requires = "samples")]
    loads: Option<PathBuf>,
    /// .npy recording: the names of the M sensor columns.
    #[arg(long, value_delimiter = ',', default_value = "pressure,length,load,resistance")]
    sensors: Vec<String>,
    /// .npy recording with 2-D samples: sub-samples per step L.
    #[arg(long)]
    subsamples: Option<usize>,
    /// τ of the recording, s (default: from the recording's manifest or its `t_s` column).
    #[arg(long)]
    tau_s: Option<f64>,
    /// A constant load, N, for a recording without a load column.
    #[arg(long)]
    load_n: Option<f64>,
    /// The rig of a multi-rig recording (default: the first).
    #[arg(long)]
    rig: Option<String>,
    /// Use only the first N steps of the recording.
    #[arg(long)]
    steps: Option<usize>,
    /// Steps at the start left out of the NMSE while the twin forgets its start.
    #[arg(long, default_value_t = DEFAULT_WARMUP_STEPS)]
    warmup_steps: usize,
    /// Sensors in the loss (default: every sensor of the recording the twin has).
    #[arg(long, value_delimiter = ',')]
    fit_sensors: Vec<String>,
    /// Parameters to fit, comma-separated (`pamrc params` shows them; bounds from their
    /// metadata).
    #[arg(long, value_delimiter = ',', required = true)]
    fit: Vec<String>,
    /// Starting parameters: a named set or a JSON file (default: the default set).
    #[arg(long)]
    params: Option<String>,
    /// Output directory.
    #[arg(long)]
    out: PathBuf,
    /// Evaluations of the objective, over every start.
    #[arg(long, default_value_t = 400)]
    max_evaluations: usize,
    /// Independent starts, run in parallel.
    #[arg(long, default_value_t = 1)]
    starts: usize,
    /// Fresh simplexes around the best point after a converged round.
    #[arg(long, default_value_t = 3)]
    restarts: usize,
    /// Edge of the first simplex, as a share of each parameter's range.
    #[arg(long, default_value_t = 0.1)]
    initial_step: f64,
    /// Relative spread of a round's losses at which it ends.
    #[arg(long, default_value_t = 1e-4)]
    tolerance: f64,
    /// Seed of the extra starts (and, with --paper, of the experiments' runs).
    #[arg(long, default_value_t = 7)]
    seed: u64,
    /// With --paper: IPC rows after the washout per evaluation (Table 1: 49000).
    #[arg(long, default_value_t = pamrc_experiments::ipc_table::SAMPLES)]
    ipc_samples: usize,
}

fn recording(args: &CalibrateArgs) -> anyhow::Result<pamrc_calibrate::Recording> {
    let hints = Hints {
        rig: args.rig.clone(),
        tau_s: args.tau_s,
        load_n: args.load_n,
    };
    let rec = match (&args.recording, &args.samples, &args.commands) {
        (Some(path), _, _) => {
            let csv = path.extension().is_some_and(|x| x.eq_ignore_ascii_case("csv"));
            if csv {
                recording_input::read_csv(path, &hints)?
            } else {
                recording_input::read_parquet(path, &hints)?
            }
        }
        (None, Some(s), Some(u)) => {
            recording_input::read_npy(s, u, args.loads.as_deref(), &args.sensors, args.subsamples, &hints)?
        }
        _ => bail!("give --recording PATH, or --samples S.npy --commands U.npy, or --paper"),
    };
    Ok(match args.steps {
        Some(n) => rec.head(n)?,
        None => rec,
    })
}

/// Fits, measures the sensitivities around the fit and writes the report with `write`.
fn fit_and_report<O: Objective>(
    objective: &O,
    base: &PamParams,
    space: &FitSpace,
    settings: &FitSettings,
    progress: &Bars,
    paper_value: &dyn Fn(&str) -> Option<f64>,
    write: impl FnOnce(&Report<'_>) -> Result<Vec<PathBuf>, pamrc_calibrate::CalibrateError>,
) -> anyhow::Result<Vec<PathBuf>> {
    let outcome = fit(objective, base, space, settings, progress)?;
    let sens = sensitivities(objective, &outcome.params, &outcome.best, space)?;
    let r = Report {
        outcome: &outcome,
        space,
        base,
        objective: objective.describe(),
        settings,
        sensitivities: &sens,
        paper_value,
    };
    Ok(write(&r)?)
}

/// Runs the calibration.
pub fn run(args: CalibrateArgs) -> anyhow::Result<()> {
    let base = match &args.params {
        Some(spec) => PamParams::load(spec)?,
        None => PamParams::default(),
    };
    let space = FitSpace::new(&args.fit)?;
    let settings = FitSettings {
        max_evaluations: args.max_evaluations,
        initial_step: args.initial_step,
        tolerance: args.tolerance,
        restarts: args.restarts,
        starts: args.starts,
        seed: args.seed,
    };
    let bar = Bars::new("evaluations", 10).with_log_lines();
    let started = std::time::Instant::now();
    let written = if args.paper {
        if args.ipc_samples < 1000 {
            bail!(
                "--ipc-samples {} is too few for an IPC of degree 5; give at least 1000",
                args.ipc_samples
            );
        }
        let objective = PaperObjective {
            seed: args.seed,
            ipc_samples: args.ipc_samples,
            ..PaperObjective::default()
        };
        fit_and_report(&objective, &base, &space, &settings, &bar, &paper::paper_value, |r| {
            report::write_paper_report(&args.out, r)
        })?
    } else {
        let rec = recording(&args)?;
        let mut objective = RecordingObjective::new(rec);
        objective.warmup_steps = args.warmup_steps;
        objective.sensors = args
            .fit_sensors
            .iter()
            .map(|s| report::sensor_named(s))
            .collect::<Result<_, _>>()?;
        fit_and_report(&objective, &base, &space, &settings, &bar, &|_| None, |r| {
            report::write_recording_report(&args.out, r, &objective)
        })?
    };
    let summary = written
        .iter()
        .find(|p| p.file_name().is_some_and(|n| n == "summary.md"))
        .context("the report has no summary.md")?;
    let text = std::fs::read_to_string(summary)?;
    // The summary up to its sensitivities: the objective, the loss before and after, the
    // fitted values beside their start and bounds, each part before and after.
    let head: String = text
        .lines()
        .take_while(|l| !l.starts_with("Sensitivities"))
        .collect::<Vec<_>>()
        .join("\n");
    let head = head.trim_end();
    super::print_stdout(&format!(
        "{head}\ncalibrate done in {:.1} s: {}",
        started.elapsed().as_secs_f64(),
        args.out.display()
    ))
}
