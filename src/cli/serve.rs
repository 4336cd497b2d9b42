//! `pamrc serve`: the gRPC server. Binds, prints the address it listens on, serves until
//! SIGINT/SIGTERM, then stops every session (recordings are flushed and finished).

use std::net::SocketAddr;
use std::path::PathBuf;

use anyhow::Context;
use pamrc_core::pam::PamParams;
use pamrc_rig::{TimingMode, ZenohMode, ZenohOptions};
use pamrc_server::{self as server, ServerConfig};
use tokio_util::sync::CancellationToken;

/// Arguments of `pamrc serve`.
#[derive(Debug, clap::Args)]
pub struct ServeArgs {
    /// gRPC address to listen on (port 0: any free port; the bound address is printed).
    #[arg(long, default_value = "127.0.0.1:50051")]
    grpc: SocketAddr,
    /// Simulated rigs to start in this process (`sim-0`, `sim-1`, ...): the embedded default.
    #[arg(long, default_value_t = 0)]
    sim: usize,
    /// Simulated antagonistic arms to start in this process (`arm-0`, ...): each is the two
    /// rigs `arm-i/flexor` and `arm-i/extensor` on one joint (lockstep only).
    #[arg(long = "sim-arm", default_value_t = 0)]
    sim_arm: usize,
    /// Seed of the embedded rigs' noise (sim-i gets seed + i, arm-i seed + sim + i).
    #[arg(long, default_value_t = 0)]
    sim_seed: u64,
    /// Timing of the embedded rigs.
    #[arg(long, value_enum, default_value_t = SimMode::Lockstep)]
    sim_mode: SimMode,
    /// Twin parameters of the embedded rigs (JSON).
    #[arg(long)]
    params: Option<PathBuf>,
    /// zenoh endpoint to listen on (rigs in other processes connect here).
    #[arg(long = "zenoh-listen", value_name = "ENDPOINT")]
    zenoh_listen: Vec<String>,
    /// zenoh endpoint to connect to (a rig process or a router).
    #[arg(long = "zenoh-connect", value_name = "ENDPOINT")]
    zenoh_connect: Vec<String>,
    /// Key prefix of the rig protocol.
    #[arg(long, default_value = pamrc_rig::topics::DEFAULT_PREFIX)]
    prefix: String,
    /// Data directory (recordings).
    #[arg(long, default_value = "pamrc-data")]
    data_dir: PathBuf,
}

/// Timing of embedded rigs.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
enum SimMode {
    Lockstep,
    Realtime,
}

/// The server configuration of `args`.
pub fn config(args: &ServeArgs) -> anyhow::Result<ServerConfig> {
    let sim_params = match &args.params {
        Some(p) => PamParams::from_json_file(p)?,
        None => PamParams::default(),
    };
    Ok(ServerConfig {
        data_dir: args.data_dir.clone(),
        zenoh: ZenohOptions {
            mode: ZenohMode::Peer,
            listen: args.zenoh_listen.clone(),
            connect: args.zenoh_connect.clone(),
            ..ZenohOptions::default()
        },
        prefix: args.prefix.clone(),
        sim_rigs: args.sim,
        sim_params,
        sim_seed: args.sim_seed,
        sim_timing: match args.sim_mode {
            SimMode::Lockstep => TimingMode::Lockstep,
            SimMode::Realtime => TimingMode::Realtime,
        },
        sim_arms: args.sim_arm,
    })
}

/// Cancels `token` on SIGINT or SIGTERM.
pub fn cancel_on_signals(token: CancellationToken) {
    tokio::spawn(async move {
        let ctrl_c = tokio::signal::ctrl_c();
        #[cfg(unix)]
        {
            let mut term = match tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate()) {
                Ok(s) => s,
                Err(e) => {
                    tracing::warn!("cannot listen for SIGTERM: {e}");
                    let _ = ctrl_c.await;
                    token.cancel();
                    return;
                }
            };
            tokio::select! {
                _ = ctrl_c => {}
                _ = term.recv() => {}
            }
        }
        #[cfg(not(unix))]
        let _ = ctrl_c.await;
        token.cancel();
    });
}

/// Runs the server.
pub fn run(args: ServeArgs) -> anyhow::Result<()> {
    let config = config(&args)?;
    let rt = tokio::runtime::Runtime::new().context("starting the async runtime")?;
    rt.block_on(async move {
        let listener = tokio::net::TcpListener::bind(args.grpc)
            .await
            .with_context(|| format!("cannot listen on {}", args.grpc))?;
        let addr = listener.local_addr()?;
        let shutdown = CancellationToken::new();
        cancel_on_signals(shutdown.clone());
        let server = server::Server::start(config).await?;
        let rigs = server.rig_ids();
        // Printed when the server is ready: tests and scripts wait for this line.
        super::print_stdout(&format!(
            "pamrc serve listening on {addr} (rigs: {})",
            if rigs.is_empty() {
                "none yet".into()
            } else {
                rigs.join(", ")
            }
        ))?;
        server.serve(listener, shutdown).await?;
        anyhow::Ok(())
    })
}
