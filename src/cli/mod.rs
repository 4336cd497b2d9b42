//! Subcommands of the `pamrc` binary. Each submodule owns one subcommand's arguments and
//! its `run`; errors surface as one line on stderr and a non-zero exit code.

mod audit;
mod book;
mod calibrate;
mod certs;
mod config;
mod demo;
mod experiment;
mod ipc;
mod keys;
mod logging;
mod net;
mod npy;
mod params;
mod progress;
mod queue;
mod recording_input;
mod remote;
mod rig;
mod router;
mod serve;

use clap::{CommandFactory, FromArgMatches, Parser, Subcommand};
use std::process::ExitCode;
use std::time::Duration;

/// Parses a duration given in seconds: a finite number above zero (clap value parser).
fn parse_seconds(text: &str) -> Result<Duration, String> {
    let s: f64 = text
        .trim()
        .parse()
        .map_err(|_| format!("'{text}' is not a number of seconds"))?;
    if !(s.is_finite() && s > 0.0) {
        return Err(format!("give a finite number of seconds above 0, not {text}"));
    }
    Duration::try_from_secs_f64(s).map_err(|_| format!("{text} seconds is too long a duration"))
}

/// Physical reservoir computing on pneumatic artificial muscles.
#[derive(Debug, Parser)]
#[command(name = "pamrc", version, about, long_about = None)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Debug, Subcommand)]
#[allow(
    clippy::large_enum_variant,
    reason = "parsed once at start and moved into its handler; boxing would only obscure the clap derive"
)]
enum Command {
    /// The main job: an embedded server with simulated rigs runs the paper's experiment A through the gRPC API.
    Demo(demo::DemoArgs),
    /// Run one of the paper's experiments (or `all`) and write results.json, figures and summary.md.
    Experiment(experiment::ExperimentArgs),
    /// Print the twin's parameters as JSON (a named set, or a file laid over one); --list the sets.
    Params(params::ParamsArgs),
    /// Fit twin parameters to a rig's recording (Parquet, CSV, .npy) or to the paper's open-loop figures.
    Calibrate(calibrate::CalibrateArgs),
    /// Information processing capacity of recorded states (.npy) driven by a recorded input.
    Ipc(ipc::IpcArgs),
    /// The gRPC server over the rigs on zenoh (`--sim N`: N simulated rigs in process).
    Serve(serve::ServeArgs),
    /// Rig agents over the zenoh rig protocol (`pamrc rig sim`: simulated rigs).
    Rig(rig::RigArgs),
    /// A zenoh router linking rigs and controllers across hosts and sites.
    Router(router::RouterArgs),
    /// API keys of a server's data directory: add (prints the key once), list, revoke.
    Keys(keys::KeysArgs),
    /// The audit log of a server's data directory: every mutating call.
    Audit(audit::AuditArgs),
    /// The experiment queue of a server: submit a protocol file, list, watch, cancel.
    Queue(queue::QueueArgs),
    /// Bookings of a server's rigs and pools: book a window, list, cancel, approve.
    Book(book::BookArgs),
    /// The lab's certificate authority and node certificates for TLS and access control on the rig network.
    Certs(certs::CertsArgs),
}

impl Command {
    /// The log format the subcommand asks for.
    fn log_format(&self) -> logging::LogFormat {
        match self {
            Command::Serve(a) => a.log.log_format,
            Command::Rig(a) => a.log_format(),
            Command::Router(a) => a.log.log_format,
            _ => logging::LogFormat::Text,
        }
    }
}

/// Parses the command line; `pamrc serve --config F` merges F's keys under the flags.
fn parse() -> anyhow::Result<Cli> {
    let matches = Cli::command().get_matches();
    let mut cli = Cli::from_arg_matches(&matches).unwrap_or_else(|e| e.exit());
    if let (Command::Serve(args), Some(("serve", given))) = (&cli.command, matches.subcommand()) {
        if let Some(file) = &args.config {
            cli.command = Command::Serve(config::merge::<serve::ServeArgs>("pamrc serve", given, file)?);
        }
    }
    Ok(cli)
}

/// Entry point of the binary.
pub fn main() -> ExitCode {
    let cli = match parse() {
        Ok(cli) => cli,
        Err(e) => {
            eprintln!("error: {e:#}");
            return ExitCode::FAILURE;
        }
    };
    logging::init(cli.command.log_format());
    let result = match cli.command {
        Command::Demo(args) => demo::run(args),
        Command::Experiment(args) => experiment::run(args),
        Command::Params(args) => params::run(args),
        Command::Calibrate(args) => calibrate::run(args),
        Command::Ipc(args) => ipc::run(args),
        Command::Serve(args) => serve::run(args),
        Command::Rig(args) => rig::run(args),
        Command::Router(args) => router::run(args),
        Command::Keys(args) => keys::run(args),
        Command::Audit(args) => audit::run(args),
        Command::Queue(args) => queue::run(args),
        Command::Book(args) => book::run(args),
        Command::Certs(args) => certs::run(args),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e:#}");
            ExitCode::FAILURE
        }
    }
}

/// Writes `text` and a newline to stdout; a closed pipe (`pamrc ... | head`) is not an error.
pub fn print_stdout(text: &str) -> anyhow::Result<()> {
    use std::io::Write;
    let mut out = std::io::stdout().lock();
    match writeln!(out, "{text}").and_then(|()| out.flush()) {
        Err(e) if e.kind() == std::io::ErrorKind::BrokenPipe => Ok(()),
        other => Ok(other?),
    }
}
