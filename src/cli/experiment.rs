//! `pamrc experiment NAME --out DIR [--seed N] [--params F]`: runs one of the paper's
//! experiments (or `all`) on the in-process twin and writes `results.json`, figures and
//! `summary.md` into DIR.

use std::path::PathBuf;
use std::sync::Mutex;

use anyhow::Context as _;
use indicatif::{ProgressBar, ProgressStyle};
use pamrc::experiments::{self, Context, Progress, TwinSource};
use pamrc::pam::PamParams;

/// Arguments of `pamrc experiment`.
#[derive(Debug, clap::Args)]
pub struct ExperimentArgs {
    /// Experiment name (`list` prints them all).
    name: String,
    /// Output directory (created if missing).
    #[arg(long, default_value = "out")]
    out: PathBuf,
    /// Master seed of inputs, ESN weights and rig noise.
    #[arg(long, default_value_t = 7)]
    seed: u64,
    /// Twin parameters (JSON; omitted fields keep the spec's defaults).
    #[arg(long)]
    params: Option<PathBuf>,
}

/// indicatif bars, one per phase; hidden when stderr is not a terminal.
struct Bars {
    bar: Mutex<Option<ProgressBar>>,
}

impl Progress for Bars {
    fn start(&self, label: &str, total: u64) {
        let bar = ProgressBar::new(total);
        bar.set_style(
            ProgressStyle::with_template("{prefix:>22} [{bar:40}] {pos}/{len} steps {per_sec} eta {eta}")
                .unwrap_or_else(|_| ProgressStyle::default_bar())
                .progress_chars("=> "),
        );
        bar.set_prefix(label.to_string());
        if let Ok(mut slot) = self.bar.lock() {
            if let Some(old) = slot.replace(bar) {
                old.finish_and_clear();
            }
        }
    }
    fn advance(&self, n: u64) {
        if let Ok(slot) = self.bar.lock() {
            if let Some(bar) = slot.as_ref() {
                bar.inc(n);
            }
        }
    }
    fn finish(&self) {
        if let Ok(mut slot) = self.bar.lock() {
            if let Some(bar) = slot.take() {
                bar.finish_and_clear();
            }
        }
    }
}

/// Runs the experiment.
pub fn run(args: ExperimentArgs) -> anyhow::Result<()> {
    if args.name == "list" {
        let names: Vec<&str> = experiments::NAMES.iter().copied().filter(|n| *n != "list").collect();
        return super::print_stdout(&names.join("\n"));
    }
    if !experiments::NAMES.contains(&args.name.as_str()) {
        return Err(experiments::ExperimentError::Unknown(args.name).into());
    }
    let params = match &args.params {
        Some(path) => PamParams::from_json_file(path)?,
        None => PamParams::default(),
    };
    let source = TwinSource::new(params)?;
    let bars = Bars { bar: Mutex::new(None) };
    let ctx = Context {
        seed: args.seed,
        rigs: &source,
        progress: &bars,
    };
    let started = std::time::Instant::now();
    experiments::run(&args.name, &ctx, &args.out).with_context(|| format!("experiment {}", args.name))?;
    bars.finish();
    super::print_stdout(&format!(
        "{} done in {:.1} s: {}",
        args.name,
        started.elapsed().as_secs_f64(),
        args.out.join("results.json").display()
    ))
}
