//! # pamrc-experiments
//!
//! The paper's experiments as protocols over a [`Rig`]: each writes `results.json`, PNG
//! figures and a `summary.md` (measured beside the paper) into its output directory,
//! atomically ([`output::Staging`]). No networking: a run through a `pamrc serve` server
//! comes in as a [`ClosedLoopRunner`] (the `pamrc` binary has one over the gRPC client).
//!
//! # Layout
//!
//! - [`bifurcation_open`], [`sensor_responses`], [`length_emulation`], [`narma2`],
//!   [`embed`], [`bifurcation_closed`] (Fig. 7 A–D and Fig. S6), [`sensitivity`],
//!   [`ipc_table`], [`ipc_load`], [`ipc_conditions`]: one module per experiment.
//! - [`lambda_rule`]: the closed loop's readout settings and the rule that chooses λ.
//! - [`online_drift`]: online readout learning on an ageing twin (issue 26).
//! - [`arm`]: the antagonistic arm and multi-muscle reservoirs (issue 16, spec 8):
//!   `arm-limit-cycle`, `arm-rossler`, `arm-bifurcation`.
//! - [`protocol`]: stepping, teacher-forced collection and training, the paper's
//!   closed-loop settings; [`baselines`]: ESN and physical-model comparisons.
//! - [`fidelity`]: issue 17's figures (Table 1 totals, Fig. 2D, the closed-loop switches)
//!   over seeds, median and range, for `experiment all`'s `summary.md`.
//! - [`output`]: staging directories, `summary.md` rows; [`plot`]: the figures (plotters).
//!
//! **Architecture invariant:** an experiment sees rigs only through [`RigSource`]: the
//! in-process twin, a twin over zenoh and hardware differ only in the source behind it.
//! Every run inside an experiment starts with a reset to a seed derived from the
//! experiment's seed and the run's name, so results do not depend on how runs are scheduled.

pub mod arm;
pub mod baselines;
pub mod bifurcation_closed;
pub mod bifurcation_open;
pub mod embed;
pub mod fidelity;
pub mod ipc_conditions;
pub mod ipc_load;
pub mod ipc_table;
pub mod lambda_rule;
pub mod length_emulation;
pub mod narma2;
pub mod online_drift;
pub mod output;
pub mod plot;
pub mod protocol;
pub mod sensitivity;
pub mod sensor_responses;

use std::path::Path;
use std::sync::Mutex;

use serde_json::Value;
use thiserror::Error;

pub use output::{Comparison, Staging};
use pamrc_core::pam::{noise, sets, PamError, PamParams, PamTwin};
use pamrc_core::reservoir::ReservoirError;
use pamrc_core::rig::{Rig, RigError, RigReset};

/// Errors of an experiment.
#[derive(Debug, Error)]
#[non_exhaustive]
pub enum ExperimentError {
    /// No experiment of that name.
    #[error("unknown experiment `{0}`; known: {known}", known = NAMES.join(", "))]
    Unknown(String),
    /// The rig failed or refused.
    #[error(transparent)]
    Rig(#[from] RigError),
    /// The reservoir layer failed.
    #[error(transparent)]
    Reservoir(#[from] ReservoirError),
    /// A multi-rig session (the arm experiments) failed.
    #[error(transparent)]
    Session(#[from] pamrc_core::session::SessionError),
    /// Parameters were invalid.
    #[error(transparent)]
    Params(#[from] PamError),
    /// A file could not be written.
    #[error("cannot write {path}: {reason}")]
    Io {
        /// Path.
        path: String,
        /// Why.
        reason: String,
    },
    /// A figure could not be drawn.
    #[error("figure: {0}")]
    Plot(String),
    /// Anything else that is wrong with the request.
    #[error("{0}")]
    Invalid(String),
}

/// Where an experiment gets its rigs.
pub trait RigSource: Sync {
    /// A rig reset to `reset` (seed, τ, load).
    fn open(&self, reset: &RigReset) -> Result<Box<dyn Rig + '_>, ExperimentError>;

    /// How many rigs may run at once (1 for a single remote rig).
    fn parallelism(&self) -> usize;

    /// Short description for `results.json`, e.g. `sim` or `zenoh:rig-1`.
    fn describe(&self) -> String;

    /// The twin parameters the runs use, when this process knows them (in-process twins),
    /// for `results.json`.
    fn params(&self) -> Option<&PamParams> {
        None
    }
}

/// In-process twins with the given parameters: a fresh twin per run, runs in parallel.
#[derive(Debug, Clone)]
pub struct TwinSource {
    params: PamParams,
}

impl TwinSource {
    /// Twins with `params` (checked now).
    pub fn new(params: PamParams) -> Result<Self, ExperimentError> {
        params.check()?;
        Ok(Self { params })
    }
}

impl RigSource for TwinSource {
    fn open(&self, reset: &RigReset) -> Result<Box<dyn Rig + '_>, ExperimentError> {
        let mut params = self.params.clone();
        if let Some(tau) = reset.tau_s {
            params.tau_s = tau;
        }
        if let Some(load) = reset.load_n {
            params.initial_load_n = load;
        }
        Ok(Box::new(PamTwin::new("sim", params, reset.seed)?))
    }

    fn parallelism(&self) -> usize {
        rayon::current_num_threads()
    }

    fn describe(&self) -> String {
        "sim".into()
    }

    fn params(&self) -> Option<&PamParams> {
        Some(&self.params)
    }
}

/// One rig shared by every run (e.g. a remote rig): runs go one at a time, each starting
/// with a reset.
pub struct SharedRig<R: Rig> {
    slot: Mutex<Option<R>>,
    label: String,
}

impl<R: Rig> SharedRig<R> {
    /// Wraps `rig`, described as `label`.
    pub fn new(rig: R, label: &str) -> Self {
        Self {
            slot: Mutex::new(Some(rig)),
            label: label.into(),
        }
    }

    /// Gives the rig back.
    pub fn into_inner(self) -> Option<R> {
        self.slot.into_inner().ok().flatten()
    }
}

/// The rig of a [`SharedRig`], lent to one run and returned on drop.
struct Lent<'a, R: Rig> {
    slot: &'a Mutex<Option<R>>,
    rig: Option<R>,
}

impl<R: Rig> Lent<'_, R> {
    fn get(&mut self) -> Result<&mut R, RigError> {
        self.rig.as_mut().ok_or_else(|| RigError::Transport {
            rig: "shared".into(),
            reason: "rig already returned".into(),
        })
    }
}

impl<R: Rig> Drop for Lent<'_, R> {
    fn drop(&mut self) {
        if let (Some(rig), Ok(mut slot)) = (self.rig.take(), self.slot.lock()) {
            *slot = Some(rig);
        }
    }
}

impl<R: Rig> Rig for Lent<'_, R> {
    fn info(&self) -> &pamrc_core::rig::RigInfo {
        // Present from creation until drop.
        match &self.rig {
            Some(r) => r.info(),
            None => unreachable!("a lent rig is present until it is dropped"),
        }
    }
    fn step(&mut self, command: &pamrc_core::rig::StepCommand) -> Result<pamrc_core::rig::StepSamples, RigError> {
        self.get()?.step(command)
    }
    fn reset(&mut self, reset: &RigReset) -> Result<(), RigError> {
        self.get()?.reset(reset)
    }
}

impl<R: Rig> RigSource for SharedRig<R> {
    fn open(&self, reset: &RigReset) -> Result<Box<dyn Rig + '_>, ExperimentError> {
        let mut rig = self
            .slot
            .lock()
            .map_err(|_| ExperimentError::Invalid("the shared rig's lock was poisoned".into()))?
            .take()
            .ok_or_else(|| ExperimentError::Invalid("the shared rig is busy with another run".into()))?;
        let reset_result = rig.reset(reset);
        let lent = Lent {
            slot: &self.slot,
            rig: Some(rig),
        };
        reset_result?;
        Ok(Box::new(lent))
    }

    fn parallelism(&self) -> usize {
        1
    }

    fn describe(&self) -> String {
        self.label.clone()
    }
}

/// Progress reporting for long runs (the CLI draws bars; the server streams it).
pub trait Progress: Sync {
    /// A phase of `total` units starts.
    fn start(&self, label: &str, total: u64);
    /// `n` units done.
    fn advance(&self, n: u64);
    /// The phase ended.
    fn finish(&self);
}

/// Progress that goes nowhere.
#[derive(Debug, Default, Clone, Copy)]
pub struct NoProgress;

impl Progress for NoProgress {
    fn start(&self, _label: &str, _total: u64) {}
    fn advance(&self, _n: u64) {}
    fn finish(&self) {}
}

/// Runs the closed-loop protocols (A–D, S6) somewhere other than this process, e.g.
/// server-side through a `pamrc serve` server, and analyses them into `st` as
/// [`bifurcation_closed::analyse_with`] does.
pub trait ClosedLoopRunner: Sync {
    /// Runs protocol `p` with the context's seed and the readout settings and sweep of
    /// `opts`, and writes its outputs into `st`.
    fn run_closed(
        &self,
        p: bifurcation_closed::Protocol,
        ctx: &Context<'_>,
        st: &Staging,
        opts: &bifurcation_closed::ClosedOptions,
    ) -> Result<Outcome, ExperimentError>;
}

/// Settings of a run beyond the context: the closed-loop experiments' readout and sweep,
/// the sensitivity grid, and which experiments `all` skips.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Options {
    /// Readout settings and sweep of the closed-loop protocols.
    pub closed: bifurcation_closed::ClosedOptions,
    /// The sensitivity grid.
    pub grid: sensitivity::GridOptions,
    /// Experiments `all` leaves out.
    pub skip: Vec<String>,
    /// Experiments of [`OPT_IN`] `all` runs too.
    pub with: Vec<String>,
}

/// Experiments `all` runs only when asked ([`Options::with`]): the sensitivity grid takes
/// about 4,900 CPU-seconds (540 closed-loop sweeps and 60 runs of the λ rule), the rest of
/// `all` a few hundred.
/// `online-drift` ages the in-process twin (4 × 42,000 steps, about a minute of CPU) and
/// cannot run on a remote rig.
pub const OPT_IN: [&str; 2] = ["bifurcation-sensitivity", "online-drift"];

/// Everything an experiment needs besides its own settings.
pub struct Context<'a> {
    /// Master seed: inputs, ESN weights, and the rig resets of every run.
    pub seed: u64,
    /// Where rigs come from.
    pub rigs: &'a dyn RigSource,
    /// Progress sink.
    pub progress: &'a dyn Progress,
    /// Run the closed-loop protocols here instead of in process (e.g. server-side); `rigs`
    /// then steps the same server's rig.
    pub server: Option<&'a dyn ClosedLoopRunner>,
}

impl Context<'_> {
    /// Seed of the named run.
    pub fn run_seed(&self, run: &str) -> u64 {
        noise::stream_seed(self.seed, &format!("run/{run}"))
    }

    /// A rig reset for the named run with τ and the starting load.
    pub fn rig(&self, run: &str, tau_s: f64, load_n: f64) -> Result<Box<dyn Rig + '_>, ExperimentError> {
        self.rigs.open(&RigReset {
            seed: self.run_seed(run),
            tau_s: Some(tau_s),
            load_n: Some(load_n),
        })
    }

    /// Runs `f` over `items` with up to the source's parallelism; results in input order.
    pub fn map_runs<T: Sync, R: Send>(
        &self,
        items: &[T],
        f: impl Fn(&T) -> Result<R, ExperimentError> + Sync + Send,
    ) -> Result<Vec<R>, ExperimentError> {
        use rayon::prelude::*;
        if self.rigs.parallelism() > 1 {
            items.par_iter().map(&f).collect()
        } else {
            items.iter().map(f).collect()
        }
    }
}

/// What an experiment produced, before it is committed.
#[derive(Debug)]
pub struct Outcome {
    /// The `results.json` document.
    pub results: Value,
    /// Rows for `summary.md`.
    pub summary: Vec<Comparison>,
    /// More markdown for `summary.md` (e.g. a whole table beside the paper's).
    pub notes: String,
}

/// Names accepted by [`run`], in the order `all` runs them.
pub const NAMES: [&str; 22] = [
    "bifurcation-open",
    "sensor-responses",
    "length-emulation",
    "narma2",
    "embed-sine",
    "embed-logistic",
    "embed-rossler",
    "bifurcation-closed-a",
    "bifurcation-closed-b",
    "bifurcation-closed-c",
    "bifurcation-closed-d",
    "embed-both-sides",
    "bifurcation-sensitivity",
    "ipc-table",
    "ipc-load",
    "ipc-conditions",
    "arm-limit-cycle",
    "arm-rossler",
    "arm-bifurcation",
    "online-drift",
    "all",
    "list",
];

/// Titles for `summary.md`.
fn title(name: &str) -> &'static str {
    match name {
        "bifurcation-open" => "Open-loop bifurcation of the resistance (Fig. 2)",
        "length-emulation" => "Length-sensor emulation (Fig. 5)",
        "narma2" => "NARMA2 (Supplement S3)",
        "embed-sine" => "Limit-cycle embedding (Fig. 6)",
        "embed-logistic" => "Logistic-map embedding (Fig. 6)",
        "embed-rossler" => "Rössler embedding (Fig. 6)",
        "bifurcation-closed-a" => "Closed-loop bifurcation A: sine at 100 N (Fig. 7A)",
        "bifurcation-closed-b" => "Closed-loop bifurcation B: sines at 100 N and 250 N (Fig. 7B)",
        "bifurcation-closed-c" => "Closed-loop bifurcation C: logistic a = 3.7 (Fig. 7C)",
        "bifurcation-closed-d" => "Closed-loop bifurcation D: logistic a = 3.55 (Fig. 7D)",
        "embed-both-sides" => "Chaos and a periodic orbit in the same weights (Supplementary Fig. S6)",
        "bifurcation-sensitivity" => "How the closed-loop switches depend on the readout settings (issue 25)",
        "sensor-responses" => "The four sensors' responses to the base sine (Fig. 1C)",
        "ipc-table" => "Information processing capacity of the sensors (Table 1)",
        "ipc-load" => "IPC against the load (Fig. 4)",
        "ipc-conditions" => {
            "IPC against input interval, input magnitude and equilibrium length (Supplementary Figs. S1–S3)"
        }
        "arm-limit-cycle" => "Arm: joint-angle limit cycle with both muscles in closed loop (issue 16, spec 8)",
        "arm-rossler" => "Rössler with 1, 2, 3 muscles and the arm (issue 16; paper Fig. 6 for one)",
        "arm-bifurcation" => "Arm: bifurcation of the joint angle under one muscle's load (issue 16)",
        "online-drift" => "Online learning on an ageing muscle: ridge once, RLS recalibration, FORCE (issue 26)",
        _ => "Experiment",
    }
}

fn closed(
    ctx: &Context<'_>,
    st: &Staging,
    p: bifurcation_closed::Protocol,
    opts: &Options,
) -> Result<Outcome, ExperimentError> {
    match ctx.server {
        Some(runner) => runner.run_closed(p, ctx, st, &opts.closed),
        None => bifurcation_closed::run_with(ctx, st, p, &opts.closed),
    }
}

fn run_one(name: &str, ctx: &Context<'_>, st: &Staging, opts: &Options) -> Result<Outcome, ExperimentError> {
    use bifurcation_closed::Protocol;
    match name {
        "bifurcation-open" => bifurcation_open::run(ctx, st),
        "sensor-responses" => sensor_responses::run(ctx, st),
        "length-emulation" => length_emulation::run(ctx, st),
        "narma2" => narma2::run(ctx, st),
        "embed-sine" => embed::run(ctx, st, embed::Target::Sine),
        "embed-logistic" => embed::run(ctx, st, embed::Target::Logistic),
        "embed-rossler" => embed::run(ctx, st, embed::Target::Rossler),
        "bifurcation-closed-a" => closed(ctx, st, Protocol::A, opts),
        "bifurcation-closed-b" => closed(ctx, st, Protocol::B, opts),
        "bifurcation-closed-c" => closed(ctx, st, Protocol::C, opts),
        "bifurcation-closed-d" => closed(ctx, st, Protocol::D, opts),
        "embed-both-sides" => closed(ctx, st, Protocol::BothSides, opts),
        "bifurcation-sensitivity" => sensitivity::run(ctx, st, &opts.closed, &opts.grid),
        "ipc-table" => ipc_table::run(ctx, st),
        "ipc-load" => ipc_load::run(ctx, st),
        "ipc-conditions" => ipc_conditions::run(ctx, st),
        "arm-limit-cycle" => arm::limit_cycle::run(ctx, st),
        "arm-rossler" => arm::rossler::run(ctx, st),
        "arm-bifurcation" => arm::bifurcation::run(ctx, st),
        "online-drift" => online_drift::run(ctx, st),
        other => Err(ExperimentError::Unknown(other.to_string())),
    }
}

/// Runs experiment `name` (or `all`) into `out`. Returns the `results.json` document.
/// `all` reports its fidelity figures at the context's seed alone; see [`run_with_seeds`].
pub fn run(name: &str, ctx: &Context<'_>, out: &Path) -> Result<Value, ExperimentError> {
    run_with_seeds(name, ctx, out, &[])
}

/// [`run`]; for `all`, the experiments behind the fidelity figures ([`fidelity::EXPERIMENTS`])
/// also run at each of `range_seeds` other than the context's (into `out/seeds/seedN/`), and
/// `summary.md` and `results.json` report the figures over all these seeds.
pub fn run_with_seeds(
    name: &str,
    ctx: &Context<'_>,
    out: &Path,
    range_seeds: &[u64],
) -> Result<Value, ExperimentError> {
    run_with_options(name, ctx, out, range_seeds, &Options::default())
}

/// [`run_with_seeds`] with the settings of `opts` (closed-loop readout and sweep, the
/// sensitivity grid, experiments `all` skips).
pub fn run_with_options(
    name: &str,
    ctx: &Context<'_>,
    out: &Path,
    range_seeds: &[u64],
    opts: &Options,
) -> Result<Value, ExperimentError> {
    if !NAMES.contains(&name) || name == "list" {
        return Err(ExperimentError::Unknown(name.to_string()));
    }
    if let Some(bad) = opts
        .skip
        .iter()
        .chain(&opts.with)
        .find(|s| !NAMES.contains(&s.as_str()) || matches!(s.as_str(), "all" | "list"))
    {
        return Err(ExperimentError::Unknown(bad.clone()));
    }
    if name == "all" {
        return run_all(ctx, out, range_seeds, opts);
    }
    let started = std::time::Instant::now();
    let st = Staging::new(out)?;
    let mut outcome = run_one(name, ctx, &st, opts)?;
    if let Value::Object(map) = &mut outcome.results {
        map.insert("experiment".into(), Value::from(name));
        map.insert("seed".into(), Value::from(ctx.seed));
        map.insert("rig".into(), Value::from(ctx.rigs.describe()));
        if let Some(p) = ctx.rigs.params() {
            map.insert(
                "params".into(),
                serde_json::to_value(p).map_err(|e| ExperimentError::Io {
                    path: "results.json".into(),
                    reason: format!("parameters as JSON: {e}"),
                })?,
            );
            map.insert("params_set".into(), params_set_json(p));
        }
        map.insert("elapsed_s".into(), Value::from(started.elapsed().as_secs_f64()));
    }
    let mut md = output::summary_markdown(title(name), &outcome.summary);
    md.push_str(&outcome.notes);
    st.write("summary.md", md.as_bytes())?;
    st.write_json("results.json", &outcome.results)?;
    st.commit()?;
    Ok(outcome.results)
}

/// The set the parameters are (name or `custom`) and their content hash, for `results.json`.
fn params_set_json(p: &PamParams) -> Value {
    let info = sets::identify(p);
    serde_json::json!({ "name": info.name, "sha256": info.sha256 })
}

fn run_all(ctx: &Context<'_>, out: &Path, range_seeds: &[u64], opts: &Options) -> Result<Value, ExperimentError> {
    let started = std::time::Instant::now();
    let mut index = serde_json::Map::new();
    let mut summary = String::from("# pamrc: the paper's experiments, measured\n\n");
    let set = ctx
        .rigs
        .params()
        .map(|p| {
            let info = sets::identify(p);
            format!(", parameters `{}` (sha256 {})", info.name, &info.sha256[..12])
        })
        .unwrap_or_default();
    summary.push_str(&format!(
        "Seed {}, rig `{}`{set}. Each section is the experiment's own `summary.md`.\n\n",
        ctx.seed,
        ctx.rigs.describe()
    ));
    let header_len = summary.len();
    let mut per_seed: std::collections::BTreeMap<u64, std::collections::BTreeMap<String, Value>> =
        std::collections::BTreeMap::new();
    // The sensitivity grid runs over the same seeds as the fidelity figures.
    let mut all_opts = opts.clone();
    if !range_seeds.is_empty() {
        all_opts.grid.seeds = range_seeds.to_vec();
    }
    let runs_in_all = |n: &&&str| {
        !matches!(**n, "all" | "list")
            && !opts.skip.iter().any(|s| s == **n)
            && (!OPT_IN.contains(*n) || opts.with.iter().any(|s| s == **n))
    };
    for name in NAMES.iter().filter(runs_in_all) {
        let dir = out.join(name);
        let results = run_with_options(name, ctx, &dir, &[], &all_opts)?;
        if fidelity::EXPERIMENTS.contains(name) {
            per_seed
                .entry(ctx.seed)
                .or_default()
                .insert((*name).to_string(), results.clone());
        }
        let elapsed = results.get("elapsed_s").and_then(Value::as_f64).unwrap_or(f64::NAN);
        index.insert(
            (*name).to_string(),
            serde_json::json!({ "dir": name, "elapsed_s": elapsed }),
        );
        let part = std::fs::read_to_string(dir.join("summary.md")).map_err(|e| ExperimentError::Io {
            path: dir.join("summary.md").display().to_string(),
            reason: e.to_string(),
        })?;
        summary.push_str(&part);
    }
    // The other seeds' runs are independent: in parallel (rayon) when the rigs allow.
    let others: Vec<u64> = range_seeds.iter().copied().filter(|s| *s != ctx.seed).collect();
    let at_seeds = ctx.map_runs(&others, |&seed| {
        let at_seed = Context { seed, ..*ctx };
        let mut runs = std::collections::BTreeMap::new();
        for name in fidelity::EXPERIMENTS
            .iter()
            .filter(|n| !opts.skip.iter().any(|s| s == *n))
        {
            let dir = out.join("seeds").join(format!("seed{seed}")).join(name);
            let results = run_with_options(name, &at_seed, &dir, &[], &all_opts)?;
            runs.insert(name.to_string(), results);
        }
        Ok((seed, runs))
    })?;
    for (seed, runs) in at_seeds {
        per_seed.entry(seed).or_default().extend(runs);
    }
    let (fidelity_doc, fidelity_md) = fidelity::report(&per_seed);
    // The figures first, after the header: they are what a reader of the twin's fidelity
    // looks for.
    summary.insert_str(header_len, &fidelity_md);
    let mut results = serde_json::json!({
        "fidelity": fidelity_doc,
        "experiment": "all",
        "seed": ctx.seed,
        "rig": ctx.rigs.describe(),
        "experiments": index,
        "elapsed_s": started.elapsed().as_secs_f64(),
    });
    if let (Some(p), Value::Object(map)) = (ctx.rigs.params(), &mut results) {
        map.insert("params_set".into(), params_set_json(p));
    }
    let st = Staging::new(out)?;
    st.write("summary.md", summary.as_bytes())?;
    st.write_json("results.json", &results)?;
    st.commit()?;
    Ok(results)
}
