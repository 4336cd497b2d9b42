//! `pamrc serve`: the gRPC server. Binds, prints the address it listens on, serves until
//! SIGINT/SIGTERM, then stops every session (recordings are flushed and finished).

use std::net::SocketAddr;
use std::path::PathBuf;

use super::logging::LogArgs;
use super::net::TlsArgs;
use anyhow::Context;
use pamrc_core::pam::PamParams;
use pamrc_rig::{TimingMode, ZenohMode, ZenohOptions};
use pamrc_server::limits::{self as lim, Limits};
use pamrc_server::{self as server, Retention, ServerConfig};
use tokio_util::sync::CancellationToken;

/// Arguments of `pamrc serve`. Every long flag is also a key of `--config FILE` (TOML,
/// `src/cli/config.rs`); flags override the file.
#[derive(Debug, clap::Args)]
pub struct ServeArgs {
    /// A TOML file of settings: every flag of `pamrc serve` is a key (`sim-seed = 3`,
    /// `zenoh-connect = ["tls/router.lab:7447"]`); flags given here override it. Sample:
    /// deploy/serve.toml.
    #[arg(long, value_name = "FILE")]
    pub config: Option<PathBuf>,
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
    /// Twin parameters of the embedded rigs: a named set (see `pamrc params`) or a JSON file.
    #[arg(long)]
    params: Option<String>,
    /// zenoh endpoint to listen on (rigs in other processes connect here).
    #[arg(long = "zenoh-listen", value_name = "ENDPOINT")]
    zenoh_listen: Vec<String>,
    /// zenoh endpoint to connect to (a rig process or a router; tls/HOST:PORT for TLS).
    #[arg(long = "zenoh-connect", value_name = "ENDPOINT")]
    zenoh_connect: Vec<String>,
    /// Zenoh role of the server: peer (default; rigs on this host) or client (through a
    /// router, between hosts).
    #[arg(long, value_enum, default_value_t = ZenohMode::Peer)]
    zenoh_mode: ZenohMode,
    /// A zenoh JSON5 configuration file under the zenoh flags.
    #[arg(long, value_name = "FILE")]
    zenoh_config: Option<PathBuf>,
    #[command(flatten)]
    zenoh_tls: TlsArgs,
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
    /// Retention: delete finished recordings older than this many hours (0 = keep).
    #[arg(long, default_value_t = 0.0, value_name = "HOURS")]
    retention_max_age_h: f64,
    /// Retention: delete the oldest finished recordings while all of them take more than
    /// this many bytes (0 = no limit).
    #[arg(long, default_value_t = 0, value_name = "BYTES")]
    retention_max_bytes: u64,
    /// Interactive sessions with no step and no call for this long expire and free their
    /// rigs (e.g. 30m, 90s; 0 = never).
    #[arg(long, value_name = "DURATION", default_value = "30m", value_parser = parse_idle)]
    session_idle_timeout: IdleTimeout,
    /// Run each session's thread at real-time priority (SCHED_FIFO, 1..=99) so that
    /// observers, recording and gRPC traffic on the same host cannot delay a step of a
    /// realtime rig (and the clocks of embedded `--sim-mode realtime` rigs); needs root or CAP_SYS_NICE (without it the thread logs that and runs
    /// as a normal thread). Default: normal threads.
    #[arg(long, value_name = "PRIORITY", value_parser = clap::value_parser!(i32).range(1..=99))]
    session_rt_priority: Option<i32>,
    /// Queued items one principal may have at once in the experiment queue.
    #[arg(long, value_name = "N", default_value_t = server::DEFAULT_MAX_QUEUED_PER_PRINCIPAL,
          value_parser = clap::value_parser!(u32).range(1..))]
    queue_max_queued: u32,
    /// Steps one queue item may take (the sum over its phases).
    #[arg(long, value_name = "STEPS", default_value_t = server::DEFAULT_MAX_STEPS_PER_ITEM,
          value_parser = clap::value_parser!(u64).range(1..))]
    queue_max_steps: u64,
    /// A pool of equivalent rigs, NAME=RIG,RIG,... (repeat for several): sessions, protocols
    /// and queue items may ask for `pool:NAME` and run on its first free rig. Its rigs must
    /// have the same sensors, L, tau, timing and limits (checked at start: a mismatch is
    /// refused, naming what differs).
    #[arg(long = "pool", value_name = "NAME=RIG,RIG", value_parser = parse_pool)]
    pools: Vec<server::PoolSpec>,
    /// How long the start waits for the pools' rigs to appear, s.
    #[arg(long, value_name = "S", default_value_t = server::DEFAULT_POOL_WAIT.as_secs_f64())]
    pool_wait_s: f64,
    /// Hours one principal may book per calendar week (Monday 00:00 UTC on); admins are not
    /// bound.
    #[arg(long, value_name = "H", default_value_t = server::DEFAULT_MAX_HOURS_PER_WEEK)]
    booking_max_hours_per_week: f64,
    /// How far ahead a booking may begin, days.
    #[arg(long, value_name = "DAYS", default_value_t = server::DEFAULT_HORIZON_DAYS)]
    booking_horizon_days: f64,
    /// Who approves a booking: auto (approved at once within the rules) or admin (pending
    /// until an admin runs `pamrc book approve`).
    #[arg(long, value_name = "WHO", default_value = "auto", value_parser = parse_approval)]
    booking_approval: server::Approval,
    /// Sessions of others on a booked rig are warned this long before the booking begins
    /// (and ended at its start), s.
    #[arg(long, value_name = "S", default_value_t = server::DEFAULT_WARN_BEFORE.as_secs_f64())]
    booking_warn_s: f64,
    #[command(flatten)]
    pub log: LogArgs,
    #[command(flatten)]
    limits: LimitArgs,
    #[command(flatten)]
    connections: ConnectionArgs,
}

/// The connection budgets of both listeners (pamrc_server::limits has the reason of each
/// default). The process raises its open-file limit to the hard limit at start; the
/// listeners' maxima are lowered to fit it (a third of what is not reserved for the
/// dashboard, two thirds for gRPC).
#[derive(Debug, clap::Args)]
#[command(next_help_heading = "Connection budgets")]
pub struct ConnectionArgs {
    /// Open connections of the gRPC listener.
    #[arg(long, default_value_t = lim::MAX_GRPC_CONNECTIONS)]
    max_grpc_connections: usize,
    /// Open connections of the dashboard listener (--http).
    #[arg(long, default_value_t = lim::MAX_HTTP_CONNECTIONS)]
    max_http_connections: usize,
    /// Open connections of one peer address, on each listener.
    #[arg(long, default_value_t = lim::MAX_CONNECTIONS_PER_PEER)]
    max_connections_per_peer: usize,
    /// Seconds a connection has to send its request head (dashboard) or first bytes
    /// (gRPC); also how long an idle dashboard connection stays open.
    #[arg(long, default_value_t = lim::HEADER_TIMEOUT_S)]
    header_timeout_s: f64,
    /// Concurrent HTTP/2 streams of one gRPC connection.
    #[arg(long, default_value_t = lim::MAX_STREAMS_PER_CONNECTION)]
    max_streams_per_connection: u32,
    /// Seconds a gRPC connection with no call in flight stays open (keepalive pings are
    /// not calls).
    #[arg(long, default_value_t = lim::GRPC_IDLE_TIMEOUT_S)]
    grpc_idle_timeout_s: f64,
}

impl ConnectionArgs {
    fn limits(&self) -> lim::ConnectionLimits {
        lim::ConnectionLimits {
            max_grpc_connections: self.max_grpc_connections,
            max_http_connections: self.max_http_connections,
            max_connections_per_peer: self.max_connections_per_peer,
            header_timeout_s: self.header_timeout_s,
            max_streams_per_connection: self.max_streams_per_connection,
            grpc_idle_timeout_s: self.grpc_idle_timeout_s,
        }
    }
}

/// The cost limits of requests (pamrc_server::limits has the reason of each default).
#[derive(Debug, clap::Args)]
#[command(next_help_heading = "Request limits")]
pub struct LimitArgs {
    /// Steps of one phase.
    #[arg(long, default_value_t = lim::MAX_PHASE_STEPS)]
    max_phase_steps: u64,
    /// Steps of one Run/RunProtocol request, all phases together.
    #[arg(long, default_value_t = lim::MAX_REQUEST_STEPS)]
    max_request_steps: u64,
    /// Phases of one request.
    #[arg(long, default_value_t = lim::MAX_PHASES)]
    max_phases: usize,
    /// Steps queued in one session at once (running and queued).
    #[arg(long, default_value_t = lim::MAX_QUEUED_STEPS)]
    max_queued_steps: u64,
    /// Longest tau of a rig reset, s (a simulated step integrates tau/dt sub-steps).
    #[arg(long, default_value_t = lim::MAX_TAU_S)]
    max_tau_s: f64,
    /// Largest Rössler sample interval, time units.
    #[arg(long, default_value_t = lim::MAX_ROSSLER_SAMPLE_INTERVAL)]
    max_rossler_sample_interval: f64,
    /// Signal values generated or sent in one request.
    #[arg(long, default_value_t = lim::MAX_SIGNAL_VALUES)]
    max_signal_values: u64,
    /// Iterations to generate the signals of one request (values, Rössler RK4 steps).
    #[arg(long, default_value_t = lim::MAX_SIGNAL_WORK)]
    max_signal_work: u64,
    /// IPC work of one request, multiply-adds (T x N x (N + bases + surrogates x patterns)).
    #[arg(long, default_value_t = lim::MAX_IPC_WORK)]
    max_ipc_work: u64,
    /// Surrogates per degree pattern of one IPC request.
    #[arg(long, default_value_t = lim::MAX_IPC_SURROGATES)]
    max_ipc_surrogates: u64,
    /// Values of one state matrix or input (uploaded, or read from a recording for IPC).
    #[arg(long, default_value_t = lim::MAX_UPLOAD_VALUES)]
    max_upload_values: u64,
    /// Rows of a recording one analysis request may read.
    #[arg(long, default_value_t = lim::MAX_ANALYSIS_ROWS)]
    max_analysis_rows: u64,
    /// Values one analysis reply may carry.
    #[arg(long, default_value_t = lim::MAX_ANALYSIS_VALUES)]
    max_analysis_values: u64,
    /// Length of an id (session, rig, recording, sensor), characters.
    #[arg(long, default_value_t = lim::MAX_ID_LEN)]
    max_id_len: usize,
    /// Length of a label or other text field, characters.
    #[arg(long, default_value_t = lim::MAX_LABEL_LEN)]
    max_label_len: usize,
    /// Rigs of one session.
    #[arg(long, default_value_t = lim::MAX_RIGS_PER_SESSION)]
    max_rigs_per_session: usize,
    /// State dimension of a session (sensors x L x rigs).
    #[arg(long, default_value_t = lim::MAX_STATE_DIM)]
    max_state_dim: usize,
    /// Online readout learning of a phase, multiply-adds per second at the rigs' step rate
    /// 1/tau (an RLS update costs O(D^2)).
    #[arg(long, default_value_t = lim::MAX_ONLINE_WORK_PER_S)]
    max_online_work_per_s: f64,
    /// Readout snapshots a session keeps (GetReadout version).
    #[arg(long, default_value_t = lim::MAX_READOUT_SNAPSHOTS)]
    max_readout_snapshots: usize,
    /// An online phase keeps a readout snapshot every this many steps.
    #[arg(long, default_value_t = lim::READOUT_SNAPSHOT_EVERY_STEPS)]
    readout_snapshot_every_steps: u64,
    /// Sessions of the server.
    #[arg(long, default_value_t = lim::MAX_SESSIONS)]
    max_sessions: usize,
    /// Message size of control calls, bytes.
    #[arg(long, default_value_t = lim::MAX_CONTROL_MESSAGE_BYTES)]
    max_control_message_bytes: usize,
    /// Message size of Run/RunProtocol and Queue.Submit, bytes.
    #[arg(long, default_value_t = lim::MAX_RUN_MESSAGE_BYTES)]
    max_run_message_bytes: usize,
    /// Message size of ComputeIpc (uploads), bytes.
    #[arg(long, default_value_t = lim::MAX_UPLOAD_MESSAGE_BYTES)]
    max_upload_message_bytes: usize,
    /// Message size of PutReadout, bytes.
    #[arg(long, default_value_t = lim::MAX_READOUT_MESSAGE_BYTES)]
    max_readout_message_bytes: usize,
    /// Requests per second of one caller (token bucket rate).
    #[arg(long, default_value_t = lim::RATE_PER_S)]
    rate_per_s: f64,
    /// Requests of one caller in a burst (token bucket size).
    #[arg(long, default_value_t = lim::RATE_BURST)]
    rate_burst: f64,
    /// Rigs.StepRig calls per second of one caller (their own bucket: lockstep experiments
    /// through the server step once per call).
    #[arg(long, default_value_t = lim::STEP_RATE_PER_S)]
    step_rate_per_s: f64,
    /// Threads of the pool for long work (0 = one per core).
    #[arg(long, default_value_t = lim::JOB_THREADS)]
    job_threads: usize,
    /// Long jobs (running or waiting) of one caller.
    #[arg(long, default_value_t = lim::MAX_JOBS_PER_CALLER)]
    max_jobs_per_caller: usize,
    /// Long jobs (running or waiting) of the server.
    #[arg(long, default_value_t = lim::MAX_QUEUED_JOBS)]
    max_queued_jobs: usize,
    /// Open server streams of one caller.
    #[arg(long, default_value_t = lim::MAX_STREAMS_PER_CALLER)]
    max_streams_per_caller: usize,
}

impl LimitArgs {
    /// The limits these flags give.
    fn limits(&self) -> Limits {
        Limits {
            max_phase_steps: self.max_phase_steps,
            max_request_steps: self.max_request_steps,
            max_phases: self.max_phases,
            max_queued_steps: self.max_queued_steps,
            max_tau_s: self.max_tau_s,
            max_rossler_sample_interval: self.max_rossler_sample_interval,
            max_signal_values: self.max_signal_values,
            max_signal_work: self.max_signal_work,
            max_ipc_work: self.max_ipc_work,
            max_ipc_surrogates: self.max_ipc_surrogates,
            max_upload_values: self.max_upload_values,
            max_analysis_rows: self.max_analysis_rows,
            max_analysis_values: self.max_analysis_values,
            max_id_len: self.max_id_len,
            max_label_len: self.max_label_len,
            max_rigs_per_session: self.max_rigs_per_session,
            max_state_dim: self.max_state_dim,
            max_online_work_per_s: self.max_online_work_per_s,
            max_readout_snapshots: self.max_readout_snapshots,
            readout_snapshot_every_steps: self.readout_snapshot_every_steps,
            max_sessions: self.max_sessions,
            max_control_message_bytes: self.max_control_message_bytes,
            max_run_message_bytes: self.max_run_message_bytes,
            max_upload_message_bytes: self.max_upload_message_bytes,
            max_readout_message_bytes: self.max_readout_message_bytes,
            rate_per_s: self.rate_per_s,
            rate_burst: self.rate_burst,
            step_rate_per_s: self.step_rate_per_s,
            job_threads: self.job_threads,
            max_jobs_per_caller: self.max_jobs_per_caller,
            max_queued_jobs: self.max_queued_jobs,
            max_streams_per_caller: self.max_streams_per_caller,
        }
    }
}

/// `--session-idle-timeout`: a duration, or 0 for never.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
struct IdleTimeout(Option<std::time::Duration>);

fn parse_idle(text: &str) -> Result<IdleTimeout, String> {
    let t = text.trim();
    if t == "0" {
        return Ok(IdleTimeout(None));
    }
    let d = humantime::parse_duration(t)
        .map_err(|e| format!("'{text}' is not a duration such as 30m, 90s or 1h (0 = never): {e}"))?;
    if d.is_zero() {
        return Ok(IdleTimeout(None));
    }
    Ok(IdleTimeout(Some(d)))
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
        Some(p) => PamParams::load(p)?,
        None => PamParams::default(),
    };
    let tls = match (&args.tls_cert, &args.tls_key) {
        (Some(cert), Some(key)) => Some(server::TlsFiles::load(cert, key, args.tls_client_ca.as_deref())?),
        _ => None,
    };
    let limits = args.limits.limits();
    limits.check().map_err(|e| anyhow::anyhow!("{e}"))?;
    let connections = args.connections.limits();
    connections.check().map_err(|e| anyhow::anyhow!("{e}"))?;
    fn seconds(flag: &str, s: f64) -> anyhow::Result<std::time::Duration> {
        if !(s.is_finite() && (0.0..=1e7).contains(&s)) {
            anyhow::bail!("{flag} must be a number of seconds in [0, 1e7], got {s}");
        }
        Ok(std::time::Duration::from_secs_f64(s))
    }
    let hours = args.retention_max_age_h;
    if !(hours.is_finite() && hours >= 0.0) {
        anyhow::bail!("--retention-max-age-h must be a finite number of hours >= 0, got {hours}");
    }
    let retention = Retention {
        max_age: (hours > 0.0).then(|| std::time::Duration::from_secs_f64(hours * 3600.0)),
        max_bytes: (args.retention_max_bytes > 0).then_some(args.retention_max_bytes),
    };
    Ok(ServerConfig {
        auth: server::AuthOptions {
            insecure_no_auth: args.insecure_no_auth,
        },
        tls,
        data_dir: args.data_dir.clone(),
        zenoh: ZenohOptions {
            mode: args.zenoh_mode,
            listen: args.zenoh_listen.clone(),
            connect: args.zenoh_connect.clone(),
            tls: args.zenoh_tls.options()?,
            config_file: args.zenoh_config.clone(),
            ..ZenohOptions::default()
        },
        prefix: args.prefix.clone(),
        queue: server::QueueOptions {
            max_queued_per_principal: args.queue_max_queued,
            max_steps_per_item: args.queue_max_steps,
        },
        session_idle_timeout: args.session_idle_timeout.0,
        session_rt_priority: args.session_rt_priority,
        sim_rigs: args.sim,
        sim_params,
        sim_seed: args.sim_seed,
        sim_timing: match args.sim_mode {
            SimMode::Lockstep => TimingMode::Lockstep,
            SimMode::Realtime => TimingMode::Realtime,
        },
        limits,
        connections,
        retention,
        sim_arms: args.sim_arm,
        pools: args.pools.clone(),
        pool_wait: seconds("--pool-wait-s", args.pool_wait_s)?,
        bookings: server::BookingRules {
            max_hours_per_week: args.booking_max_hours_per_week,
            horizon_days: args.booking_horizon_days,
            approval: args.booking_approval,
            warn_before: seconds("--booking-warn-s", args.booking_warn_s)?,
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
    // Before anything opens a file: the connection budget is made from this limit.
    server::raise_fd_limit();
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
            server::AuthMode::Keys => "API keys",
            server::AuthMode::SingleUser => "single-user: no keys, every local caller is an admin",
            server::AuthMode::Insecure => "INSECURE: no keys, every caller is an admin (--insecure-no-auth)",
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
    })?;
    // Work still on a blocking thread (a rig that does not answer) must not hold the exit.
    rt.shutdown_timeout(RUNTIME_SHUTDOWN);
    Ok(())
}

/// How long the runtime waits for blocking threads at exit.
const RUNTIME_SHUTDOWN: std::time::Duration = std::time::Duration::from_millis(250);

fn parse_pool(s: &str) -> Result<server::PoolSpec, String> {
    server::PoolSpec::parse(s)
}

fn parse_approval(s: &str) -> Result<server::Approval, String> {
    server::Approval::parse(s)
}
