//! `pamrc experiment NAME --out DIR [--seed N] [--params SET|F]`: runs one of the paper's
//! experiments (or `all`) on the in-process twin and writes `results.json`, figures and
//! `summary.md` into DIR.

use std::path::PathBuf;

use super::net::ZenohArgs;
use super::progress::Bars;
use super::remote::{ServerRig, ServerTarget};
use anyhow::Context as _;
use pamrc_core::pam::PamParams;
use pamrc_experiments::{self as experiments, ClosedLoopRunner, Context, Progress, RigSource, SharedRig, TwinSource};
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
    let started = std::time::Instant::now();
    // The seeds' range reruns experiments: only on the in-process twin (a rig elsewhere is
    // one rig, its time is booked).
    let range: &[u64] = if in_process { &args.range_seeds.0 } else { &[] };
    experiments::run_with_seeds(&args.name, &ctx, &args.out, range)
        .with_context(|| format!("experiment {}", args.name))?;
    bars.finish();
    super::print_stdout(&format!(
        "{} done in {:.1} s: {}",
        args.name,
        started.elapsed().as_secs_f64(),
        args.out.join("results.json").display()
    ))
}
