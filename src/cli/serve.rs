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
    /// Also serve the web dashboard, `/metrics` and `/healthz` on this address (HTTP; port
    /// 0: any free port; the URL is printed).
    #[arg(long, value_name = "ADDR")]
    http: Option<SocketAddr>,
    /// Simulated rigs to start in this process (`sim-0`, `sim-1`, ...): the embedded default.
    #[arg(long, default_value_t = 0)]
    sim: usize,
    /// Seed of the embedded rigs' noise (sim-i gets seed + i).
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
    /// Data directory (recordings, and the state store: API keys, audit log).
    #[arg(long, default_value = "pamrc-data")]
    data_dir: PathBuf,
    /// Serve a non-loopback address without API keys: every caller is an admin. Only for
    /// closed networks; prefer `pamrc keys add`.
    #[arg(long)]
    insecure_no_auth: bool,
    /// TLS certificate chain of the gRPC listener (PEM); needs --tls-key.
    #[arg(long, value_name = "PEM", requires = "tls_key")]
    tls_cert: Option<PathBuf>,
    /// TLS private key of the gRPC listener (PEM); needs --tls-cert.
    #[arg(long, value_name = "PEM", requires = "tls_cert")]
    tls_key: Option<PathBuf>,
    /// CA of client certificates (PEM): mutual TLS, clients without a certificate it signed
    /// are refused. Needs --tls-cert.
    #[arg(long, value_name = "PEM", requires = "tls_cert")]
    tls_client_ca: Option<PathBuf>,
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
    let tls = match (&args.tls_cert, &args.tls_key) {
        (Some(cert), Some(key)) => Some(server::tls::TlsFiles::load(cert, key, args.tls_client_ca.as_deref())?),
        _ => None,
    };
    Ok(ServerConfig {
        auth: server::auth::AuthOptions {
            insecure_no_auth: args.insecure_no_auth,
        },
        tls,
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
        let shutdown = CancellationToken::new();
        cancel_on_signals(shutdown.clone());
        let server = server::Server::start(config).await?;
        // Before binding: an exposed address without keys is refused without ever opening it.
        server.check_listener(args.grpc)?;
        let listener = tokio::net::TcpListener::bind(args.grpc)
            .await
            .with_context(|| format!("cannot listen on {}", args.grpc))?;
        let addr = listener.local_addr()?;
        let http = match args.http {
            Some(a) => {
                // The dashboard's address counts for the mode too: an exposed dashboard
                // without keys is refused like an exposed gRPC address.
                server.check_http_listener(a)?;
                Some(
                    tokio::net::TcpListener::bind(a)
                        .await
                        .with_context(|| format!("cannot listen on {a} for the dashboard (--http)"))?,
                )
            }
            None => None,
        };
        let dashboard = match &http {
            Some(l) => format!(", dashboard on http://{}/", l.local_addr()?),
            None => String::new(),
        };
        let mut server = server;
        if let Some(l) = http {
            server = server.with_http(l);
        }
        let rigs = server.rig_ids();
        let mode = match server.auth_mode() {
            server::auth::AuthMode::Keys => "API keys",
            server::auth::AuthMode::SingleUser => "single-user: no keys, every local caller is an admin",
            server::auth::AuthMode::Insecure => "INSECURE: no keys, every caller is an admin (--insecure-no-auth)",
        };
        // Printed when the server is ready: tests and scripts wait for this line.
        super::print_stdout(&format!(
            "pamrc serve listening on {addr} (rigs: {}; auth: {mode}; {}){dashboard}",
            if rigs.is_empty() {
                "none yet".into()
            } else {
                rigs.join(", ")
            },
            if args.tls_cert.is_some() { "TLS" } else { "plaintext" }
        ))?;
        server.serve(listener, shutdown).await?;
        anyhow::Ok(())
    })
}
