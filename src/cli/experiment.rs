//! `pamrc experiment NAME --out DIR [--seed N] [--params SET|F]`: runs one of the paper's
//! experiments (or `all`) on the in-process twin and writes `results.json`, figures and
//! `summary.md` into DIR. The closed-loop experiments take their readout settings (sensors,
//! λ) and sweep as flags; `bifurcation-sensitivity` takes its grid.

use std::path::PathBuf;

use super::net::ZenohArgs;
use super::progress::Bars;
use super::remote::{ServerRig, ServerTarget};
use anyhow::Context as _;
use pamrc_core::pam::PamParams;
use pamrc_experiments::bifurcation_closed::{ClosedOptions, Protocol};
use pamrc_experiments::lambda_rule::LambdaSetting;
use pamrc_experiments::protocol::SensorSet;
use pamrc_experiments::sensitivity::GridOptions;
use pamrc_experiments::{
    self as experiments, ClosedLoopRunner, Context, Options, Progress, RigSource, SharedRig, TwinSource,
};
use pamrc_rig::{RemoteOptions, RemoteRig, ZenohMode};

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
    /// Twin parameters: a named set (`paper-v1`, `paper-v2` the default; `pamrc params
    /// --list`) or a JSON file laid over one. In-process twin only.
    #[arg(long)]
    params: Option<String>,
    /// Which rig: `sim` (an in-process twin per run) or `zenoh:ID` (a rig over zenoh).
    #[arg(long, default_value = "sim")]
    rig: String,
    /// zenoh of `--rig zenoh:ID`: endpoints (e.g. --connect tcp/127.0.0.1:7447), a
    /// configuration file, mode and TLS.
    #[command(flatten)]
    zenoh: ZenohArgs,
    /// Run through a `pamrc serve` server at this address: closed-loop protocols run
    /// server-side, the other experiments step the server's rig.
    #[arg(long, value_name = "ADDR")]
    server: Option<String>,
    /// The server's rig to use with `--server`.
    #[arg(long, default_value = "sim-0")]
    server_rig: String,
    /// API key for `--server` (default: the PAMRC_API_KEY environment variable).
    #[arg(long, value_name = "KEY")]
    api_key: Option<String>,
    /// CA certificate (PEM) of a TLS `--server` (default: the file PAMRC_CA_CERT names).
    #[arg(long, value_name = "PEM")]
    ca_cert: Option<PathBuf>,
    /// With `all`: seeds the fidelity figures (Table 1, Fig. 2D, Fig. 7's switches) are
    /// reported over, median and range; their experiments rerun at each seed other than
    /// --seed (into OUT/seeds/seedN/). `none`: --seed alone.
    #[arg(long, value_name = "SEEDS", default_value = "7,8,9,10,11", value_parser = parse_seeds)]
    range_seeds: Seeds,
    /// Closed-loop experiments: the sensors of the state (`all`, `pressure+resistance`,
    /// `no-load`).
    #[arg(long, value_name = "SET", default_value = "all", value_parser = parse_sensor_set)]
    sensors: SensorSet,
    /// Closed-loop experiments: ridge λ' per row (λ = λ'·N on z-scored features) instead
    /// of the λ rule.
    #[arg(long, value_name = "L", conflicts_with = "lambda_abs", value_parser = parse_lambda)]
    lambda_per_row: Option<f64>,
    /// Closed-loop experiments: an absolute ridge λ (the experiments before issue 25 used
    /// 1e-4) instead of the λ rule.
    #[arg(long, value_name = "L", value_parser = parse_lambda)]
    lambda_abs: Option<f64>,
    /// The λ rule's candidates λ' per row (default: the decade grid 1e-8 … 1).
    #[arg(long, value_name = "L,L,...", value_parser = parse_lambdas)]
    lambda_candidates: Option<Lambdas>,
    /// Closed-loop experiments: the load sweep START:STOP:STEP, N.
    #[arg(long, value_name = "START:STOP:STEP", default_value = "100:250:5", value_parser = parse_sweep)]
    sweep: Sweep,
    /// Closed-loop experiments: no down-sweep after the up-sweep.
    #[arg(long)]
    no_down_sweep: bool,
    /// `bifurcation-sensitivity` (alone; `all` uses --range-seeds): its seeds.
    #[arg(long, value_name = "SEEDS", default_value = "7,8,9,10,11", value_parser = parse_seeds)]
    grid_seeds: Seeds,
    /// `bifurcation-sensitivity`: its sensor sets.
    #[arg(long, value_name = "SET,...", default_value = "all,pressure+resistance,no-load", value_parser = parse_sensor_sets)]
    grid_sensors: SensorSets,
    /// `bifurcation-sensitivity`: its λ' per row (default: the decade grid 1e-8 … 1).
    #[arg(long, value_name = "L,L,...", value_parser = parse_lambdas)]
    grid_lambdas: Option<Lambdas>,
    /// `bifurcation-sensitivity`: its protocols (letters, e.g. `A,D`).
    #[arg(long, value_name = "A,B,C,D", default_value = "A,B,C,D", value_parser = parse_protocols)]
    grid_protocols: Protocols,
    /// `bifurcation-sensitivity`: do not run the λ rule for every cell's seed and sensors.
    #[arg(long)]
    grid_no_rule: bool,
    /// With `all`: experiments to leave out.
    #[arg(long, value_name = "NAME,...", value_delimiter = ',')]
    skip: Vec<String>,
    /// With `all`: also run these (`bifurcation-sensitivity`, the grid, is left out of `all`
    /// unless named here: it takes most of an hour on two cores).
    #[arg(long, value_name = "NAME,...", value_delimiter = ',')]
    with: Vec<String>,
}

/// λ values.
#[derive(Debug, Clone)]
struct Lambdas(Vec<f64>);

fn parse_lambda(s: &str) -> Result<f64, String> {
    let v: f64 = s
        .trim()
        .parse()
        .map_err(|_| format!("`{s}` is not a number (e.g. 1e-2)"))?;
    if !(v.is_finite() && v >= 0.0) {
        return Err(format!("λ must be finite and >= 0, got {s}"));
    }
    Ok(v)
}

fn parse_lambdas(s: &str) -> Result<Lambdas, String> {
    let v: Vec<f64> = s.split(',').map(parse_lambda).collect::<Result<_, _>>()?;
    if v.is_empty() {
        return Err("give at least one λ".into());
    }
    Ok(Lambdas(v))
}

fn parse_sensor_set(s: &str) -> Result<SensorSet, String> {
    SensorSet::from_name(s.trim()).ok_or_else(|| {
        format!(
            "`{s}` is no sensor set; use one of {}",
            SensorSet::ALL_SETS.map(SensorSet::name).join(", ")
        )
    })
}

/// Sensor sets.
#[derive(Debug, Clone)]
struct SensorSets(Vec<SensorSet>);

fn parse_sensor_sets(s: &str) -> Result<SensorSets, String> {
    Ok(SensorSets(
        s.split(',').map(parse_sensor_set).collect::<Result<_, _>>()?,
    ))
}

/// Protocols of the grid.
#[derive(Debug, Clone)]
struct Protocols(Vec<Protocol>);

fn parse_protocols(s: &str) -> Result<Protocols, String> {
    let v = s
        .split(',')
        .map(|x| {
            Protocol::FIG7
                .into_iter()
                .find(|p| p.letter().eq_ignore_ascii_case(x.trim()))
                .ok_or_else(|| format!("`{x}` is no protocol; use letters of A, B, C, D"))
        })
        .collect::<Result<Vec<_>, _>>()?;
    Ok(Protocols(v))
}

/// A load sweep.
#[derive(Debug, Clone)]
struct Sweep(Vec<f64>);

/// Most windows a sweep may have (the paper's has 31).
const MAX_SWEEP_WINDOWS: usize = 1000;

fn parse_sweep(s: &str) -> Result<Sweep, String> {
    let bad = || format!("`{s}` is not START:STOP:STEP in N (e.g. 100:250:5)");
    let parts: Vec<f64> = s
        .split(':')
        .map(|x| x.trim().parse::<f64>().map_err(|_| bad()))
        .collect::<Result<_, _>>()?;
    let [start, stop, step] = parts[..] else {
        return Err(bad());
    };
    if !(start.is_finite() && stop.is_finite() && step.is_finite() && step > 0.0 && stop > start) {
        return Err(format!("{s}: give START < STOP and a STEP > 0, finite"));
    }
    let n = ((stop - start) / step).round() as usize + 1;
    if n > MAX_SWEEP_WINDOWS {
        return Err(format!("{s}: {n} windows, at most {MAX_SWEEP_WINDOWS}"));
    }
    Ok(Sweep(pamrc_experiments::bifurcation_open::loads(start, stop, step)))
}

/// A list of seeds (`7,8,9`, `7-11`, or `none`).
#[derive(Debug, Clone)]
struct Seeds(Vec<u64>);

fn parse_seeds(s: &str) -> Result<Seeds, String> {
    if s.trim() == "none" {
        return Ok(Seeds(Vec::new()));
    }
    let mut out = Vec::new();
    for part in s.split(',') {
        let part = part.trim();
        let bad = || format!("`{part}` is not a seed or a range like 7-11");
        match part.split_once('-') {
            Some((a, b)) => {
                let (a, b): (u64, u64) = (
                    a.trim().parse().map_err(|_| bad())?,
                    b.trim().parse().map_err(|_| bad())?,
                );
                if b < a || b - a > 100 {
                    return Err(format!("range {part}: give a low-high range of at most 100 seeds"));
                }
                out.extend(a..=b);
            }
            None => out.push(part.parse().map_err(|_| bad())?),
        }
    }
    out.sort_unstable();
    out.dedup();
    Ok(Seeds(out))
}

/// How long `--rig zenoh:ID` waits for the rig to answer.
const ZENOH_RIG_WAIT: std::time::Duration = std::time::Duration::from_secs(10);

fn zenoh_rig(id: &str, zenoh: &ZenohArgs) -> anyhow::Result<RemoteRig> {
    let session = zenoh.open(ZenohMode::Peer)?;
    let deadline = std::time::Instant::now() + ZENOH_RIG_WAIT;
    loop {
        match RemoteRig::connect(&session, id, &RemoteOptions::default()) {
            Ok(rig) => return Ok(rig),
            Err(e) if std::time::Instant::now() < deadline => {
                tracing::debug!("rig {id} not reachable yet: {e}");
                #[allow(
                    clippy::disallowed_methods,
                    reason = "a retry pause on a plain thread, not async code"
                )]
                std::thread::sleep(std::time::Duration::from_millis(200));
            }
            Err(e) => return Err(anyhow::anyhow!("rig {id} over zenoh: {e}")),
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
    let in_process = args.server.is_none() && args.rig == "sim";
    if args.params.is_some() && !in_process {
        anyhow::bail!(
            "--params sets the in-process twin's parameters; a rig over zenoh or a server's rig has its own (start it with --params instead)"
        );
    }
    if args.zenoh.is_given() && !args.rig.starts_with("zenoh:") {
        anyhow::bail!(
            "the zenoh flags (--connect, --listen, --zenoh-*) are for --rig zenoh:ID; with --rig {} they would be ignored",
            args.rig
        );
    }
    let params = match &args.params {
        Some(path) => PamParams::load(path)?,
        None => PamParams::default(),
    };
    let bars = Bars::new("steps", 22);
    if args.server.is_none() && (args.api_key.is_some() || args.ca_cert.is_some()) {
        anyhow::bail!("--api-key and --ca-cert are for --server ADDR");
    }
    let ca_pem = match &args.ca_cert {
        Some(p) => Some(std::fs::read(p).with_context(|| format!("--ca-cert {}", p.display()))?),
        None => None,
    };
    let target = args.server.as_ref().map(|addr| ServerTarget {
        addr: addr.clone(),
        rig: args.server_rig.clone(),
        api_key: args.api_key.clone(),
        ca_pem: ca_pem.clone(),
    });
    let source: Box<dyn RigSource> = match (&target, args.rig.as_str()) {
        (Some(t), "sim") => {
            let rig = ServerRig::connect(t.config(), &t.rig)?;
            Box::new(SharedRig::new(rig, &format!("server:{}/{}", t.addr, t.rig)))
        }
        (Some(_), other) => {
            anyhow::bail!("--server and --rig {other} exclude each other: the server chooses the rig (--server-rig)")
        }
        (None, "sim") => Box::new(TwinSource::new(params)?),
        (None, other) => match other.strip_prefix("zenoh:") {
            Some(id) if !id.is_empty() => Box::new(SharedRig::new(zenoh_rig(id, &args.zenoh)?, other)),
            _ => anyhow::bail!("--rig must be `sim` or `zenoh:ID`, got `{other}`"),
        },
    };
    let ctx = Context {
        seed: args.seed,
        rigs: source.as_ref(),
        progress: &bars,
        server: target.as_ref().map(|t| t as &dyn ClosedLoopRunner),
    };
    let defaults = ClosedOptions::default();
    let closed = ClosedOptions {
        sensors: args.sensors,
        lambda: match (args.lambda_per_row, args.lambda_abs) {
            (Some(l), _) => LambdaSetting::PerRow(l),
            (None, Some(l)) => LambdaSetting::Absolute(l),
            (None, None) => LambdaSetting::Rule,
        },
        candidates: args.lambda_candidates.map_or(defaults.candidates, |l| l.0),
        sweep_n: args.sweep.0,
        down_sweep: !args.no_down_sweep,
    };
    let grid_defaults = GridOptions::default();
    let opts = Options {
        closed,
        grid: GridOptions {
            seeds: args.grid_seeds.0,
            sensor_sets: args.grid_sensors.0,
            lambdas: args.grid_lambdas.map_or(grid_defaults.lambdas, |l| l.0),
            protocols: args.grid_protocols.0,
            rule: !args.grid_no_rule,
        },
        skip: args.skip,
        with: args.with,
    };
    let started = std::time::Instant::now();
    // The seeds' range reruns experiments: only on the in-process twin (a rig elsewhere is
    // one rig, its time is booked).
    let range: &[u64] = if in_process { &args.range_seeds.0 } else { &[] };
    experiments::run_with_options(&args.name, &ctx, &args.out, range, &opts)
        .with_context(|| format!("experiment {}", args.name))?;
    bars.finish();
    super::print_stdout(&format!(
        "{} done in {:.1} s: {}",
        args.name,
        started.elapsed().as_secs_f64(),
        args.out.join("results.json").display()
    ))
}
