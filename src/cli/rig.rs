//! `pamrc rig sim`: simulated rig agents. Serves one digital twin (or `--count N` twins
//! `ID-0..ID-{N-1}`) over the zenoh rig protocol until interrupted; with `--arm
//! antagonistic`, an arm of two muscles on one joint instead (rigs `ID/flexor`,
//! `ID/extensor`, stepped together on one clock, spec 8).

use std::path::Path;
use std::time::Duration;

use super::logging::{LogArgs, LogFormat};
use super::net::ZenohArgs;
use anyhow::Context;
use pamrc_core::pam::arm::{self, ArmParams};
use pamrc_core::pam::{PamParams, PamTwin};
use pamrc_rig::{AgentOptions, Rig, RigAgent, SafetyConfig, TimingMode, ZenohMode};

/// Arguments of `pamrc rig`.
#[derive(Debug, clap::Args)]
pub struct RigArgs {
    #[command(subcommand)]
    command: RigCommand,
}

#[derive(Debug, clap::Subcommand)]
enum RigCommand {
    /// Serve simulated rigs (digital twins) over zenoh.
    Sim(SimArgs),
}

impl RigArgs {
    /// The log format the subcommand asks for.
    pub fn log_format(&self) -> LogFormat {
        match &self.command {
            RigCommand::Sim(s) => s.log.log_format,
        }
    }
}

/// Timing mode on the command line.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
enum Mode {
    /// Step n is integrated when command seq = n arrives (deterministic, as fast as the CPU).
    Lockstep,
    /// The rig advances every τ on its own clock and applies the newest command.
    Realtime,
}

/// Arms on the command line.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
enum ArmKind {
    /// Two muscles (flexor, extensor) pulling on one revolute joint through a pulley.
    Antagonistic,
}

/// Arguments of `pamrc rig sim`.
#[derive(Debug, clap::Args)]
struct SimArgs {
    /// Rig id (with --count N: the ids are ID-0 .. ID-{N-1}).
    #[arg(long, default_value = "sim")]
    id: String,
    #[command(flatten)]
    zenoh: ZenohArgs,
    /// Timing mode.
    #[arg(long, value_enum, default_value_t = Mode::Lockstep)]
    mode: Mode,
    /// Master seed of the twin's noise streams (rig i of --count gets seed + i).
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Twin parameters: a named set (`pamrc params --list`) or a JSON file laid over one.
    /// With --arm: a JSON file of the arm's parameters (pulley, joint, tendons, and `muscle`:
    /// the twin's, laid over the default set).
    #[arg(long)]
    params: Option<String>,
    /// Serve an arm instead of lone muscles: its muscles are the rigs ID/flexor and
    /// ID/extensor (with --count N: arms ID-0 .. ID-{N-1}). Lockstep only so far.
    #[arg(long, value_enum)]
    arm: Option<ArmKind>,
    /// Realtime watchdog: steps without a fresh command before the safe pressure (0 = off).
    #[arg(long, default_value_t = pamrc_rig::core::DEFAULT_WATCHDOG_STEPS)]
    watchdog_steps: u32,
    /// Pressure the watchdog drops to, MPa (default: the rig's u_min).
    #[arg(long)]
    safe_pressure_mpa: Option<f64>,
    /// Number of twins served by this process.
    #[arg(long)]
    count: Option<usize>,
    /// Key prefix.
    #[arg(long, default_value = pamrc_rig::topics::DEFAULT_PREFIX)]
    prefix: String,
    /// Period of the status heartbeat, ms.
    #[arg(long, default_value_t = 1000)]
    heartbeat_ms: u64,
    /// Realtime: threads running the step clocks (0 = one per core).
    #[arg(long, default_value_t = 0)]
    clock_threads: usize,
    /// Realtime: run the step clocks at real-time priority (SCHED_FIFO, 1..=99) and lock the
    /// process's memory (mlockall), so a step waits neither for a core nor for a page
    /// fault; needs root or CAP_SYS_NICE and CAP_IPC_LOCK (without them it logs that and
    /// runs normally). Default: normal threads.
    #[arg(long, value_name = "PRIORITY", value_parser = clap::value_parser!(i32).range(1..=99))]
    rt_priority: Option<i32>,
    /// Stop after this many seconds (default: run until interrupted).
    #[arg(long, value_parser = super::parse_seconds)]
    duration_s: Option<Duration>,
    #[command(flatten)]
    log: LogArgs,
}

/// Runs `pamrc rig ...`.
pub fn run(args: RigArgs) -> anyhow::Result<()> {
    match args.command {
        RigCommand::Sim(sim) => run_sim(sim),
    }
}

fn run_sim(args: SimArgs) -> anyhow::Result<()> {
    let names: Vec<String> = match args.count {
        None => vec![args.id.clone()],
        Some(0) => anyhow::bail!("--count must be at least 1"),
        Some(n) => (0..n).map(|i| format!("{}-{i}", args.id)).collect(),
    };
    if args.rt_priority.is_some() && args.mode != Mode::Realtime {
        anyhow::bail!("--rt-priority raises the realtime step clocks: add --mode realtime, or drop --rt-priority");
    }
    if args.arm.is_some() && args.mode == Mode::Realtime {
        anyhow::bail!("--arm runs in lockstep only so far (a realtime arm is issue 16, part 4); drop --mode realtime");
    }
    let mut rigs: Vec<Box<dyn Rig>> = Vec::new();
    for (i, name) in names.iter().enumerate() {
        let seed = args.seed.wrapping_add(i as u64);
        match args.arm {
            None => {
                let params = match &args.params {
                    Some(name_or_path) => PamParams::load(name_or_path)?,
                    None => PamParams::default(),
                };
                rigs.push(Box::new(PamTwin::new(name, params, seed)?));
            }
            Some(ArmKind::Antagonistic) => {
                let params = match &args.params {
                    Some(path) => ArmParams::from_json_file(Path::new(path))?,
                    None => ArmParams::default(),
                };
                for muscle in arm::antagonistic(name, params, seed)? {
                    rigs.push(Box::new(muscle));
                }
            }
        }
    }
    let ids: Vec<String> = rigs.iter().map(|r| r.info().id.clone()).collect();
    let options = AgentOptions {
        prefix: args.prefix.clone(),
        timing: match args.mode {
            Mode::Lockstep => TimingMode::Lockstep,
            Mode::Realtime => TimingMode::Realtime,
        },
        safety: SafetyConfig {
            safe_pressure_mpa: args.safe_pressure_mpa,
            watchdog_steps: args.watchdog_steps,
        },
        reset_supported: None,
        heartbeat: Duration::from_millis(args.heartbeat_ms.max(10)),
        clock_threads: args.clock_threads,
        clock_rt_priority: args.rt_priority,
    };
    if args.rt_priority.is_some() {
        pamrc_rig::rtsched::lock_memory();
    }
    let shutdown = Shutdown::install()?;
    let session = args.zenoh.open(ZenohMode::Peer)?;
    let agent = RigAgent::serve(&session, rigs, &options).context("serving the rigs")?;
    tracing::info!(rigs = ids.len(), mode = ?args.mode, "rig agent ready");
    eprintln!(
        "pamrc rig sim: serving {} rig(s) ({}{}) in {:?} mode",
        ids.len(),
        ids[0],
        if ids.len() > 1 { ", ..." } else { "" },
        args.mode
    );
    shutdown.wait(args.duration_s);
    let totals = agent.total_counters();
    agent.shutdown();
    let summary = serde_json::json!({
        "rigs": ids.len(),
        "steps": totals.steps,
        "clamped": totals.clamped,
        "rejected": totals.rejected,
        "unleased": totals.unleased,
        "late_commands": totals.late_commands,
        "late_steps": totals.late_steps,
        "watchdog_trips": totals.watchdog_trips,
        "faults": totals.faults,
    });
    super::print_stdout(&summary.to_string())?;
    if let Err(e) = zenoh::Wait::wait(session.close()) {
        tracing::debug!("closing the zenoh session: {e}");
    }
    Ok(())
}

/// SIGINT / SIGTERM handlers, installed before a process announces itself on the network,
/// so that a signal arriving right after start-up is not fatal (the default action) but a
/// clean shutdown.
pub struct Shutdown {
    rt: tokio::runtime::Runtime,
    interrupt: tokio::signal::unix::Signal,
    terminate: tokio::signal::unix::Signal,
}

impl Shutdown {
    /// Installs the handlers.
    pub fn install() -> anyhow::Result<Self> {
        use tokio::signal::unix::{signal, SignalKind};
        let rt = tokio::runtime::Builder::new_current_thread().enable_all().build()?;
        let (interrupt, terminate) = {
            let _guard = rt.enter();
            (signal(SignalKind::interrupt())?, signal(SignalKind::terminate())?)
        };
        Ok(Self {
            rt,
            interrupt,
            terminate,
        })
    }

    /// Blocks until SIGINT, SIGTERM, or `duration` elapsed.
    pub fn wait(mut self, duration: Option<Duration>) {
        self.rt.block_on(async {
            let limit = async {
                match duration {
                    Some(d) => tokio::time::sleep(d).await,
                    None => std::future::pending().await,
                }
            };
            tokio::select! {
                _ = self.interrupt.recv() => {}
                _ = self.terminate.recv() => {}
                () = limit => {}
            }
        });
    }
}
