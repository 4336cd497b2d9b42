//! # pamrc-server
//!
//! `pamrc serve`: the gRPC service (tonic) and the dashboard (axum) over every rig the
//! server sees on zenoh.
//!
//! # Layout: four layers, each importing only those below it
//!
//! ```text
//! edge    grpc (a file per service, admission, msgsize, auth layer, streams), web, metrics, tls
//!   |
//! domain  app (App: the state and the use cases both edges call), queue (behind its Host),
//!   |     readouts, takeover, access, auth, sessions, analysis, rigs, convert
//!   |
//! state   store (SQLite), recording (format, writer, catalog, replay), jobs
//!   |
//! base    error (one code, its gRPC and HTTP status), limits, quota, model, clock, files, ids
//! ```
//!
//! - [`base`]: what every layer shares; imports nothing of the crate.
//! - [`state`]: what the server keeps (the state store, recordings) and the job pool.
//! - [`domain`]: rigs, sessions, analysis, auth, access, takeovers, the queue, and
//!   [`domain::App`] with the use cases.
//! - [`edge`]: the gRPC services, the dashboard, `/metrics`, TLS.
//! - this file: the composition: [`Server::start`] builds the layers bottom up,
//!   [`Server::serve`] wires the edges onto a listener.
//!
//! `tests/layering.rs` reads every `use crate::…` of this crate and fails on an import
//! that points up a layer, on a circle between the modules of a layer, and on a tonic
//! service `impl` outside the gRPC edge.
//!
//! **Architecture invariant:** closed loop runs here, next to the rigs: clients start and
//! steer it, they are never in the loop. **Architecture invariant:** no request panics the
//! server; every request is validated at the edge. **Architecture invariant:** identity is
//! the principal the auth layer put in the request (from an API key); no handler reads an
//! identity header. **Architecture invariant:** every request has a cost bound checked
//! before work starts (the gRPC edge's admission and message sizes); long work runs on the
//! job pool, never on the gRPC executor or a session loop, and stops on cancel and on
//! shutdown.

mod base;
mod domain;
mod edge;
mod state;

use std::net::SocketAddr;
use std::path::PathBuf;
use std::sync::Arc;
use std::time::Duration;

use tokio::net::TcpListener;
use tokio_util::sync::CancellationToken;

use base::ids::SessionIds;
use domain::access::Access;
use domain::auth::Auth;
use domain::bookings::Bookings;
use domain::queue::QueueHandle;
use domain::rigs::pools::Pools;
use domain::rigs::RigHub;
use domain::sessions::SessionHub;
use domain::takeover::Takeovers;
use domain::App;
use edge::grpc::auth_layer::AuthLayer;
use edge::grpc::msgsize::MessageSizeLayer;
use edge::grpc::Api;
use edge::metrics::{Metrics, RateMeter, RpcMetricsLayer};
use edge::web::WebState;
use state::jobs::Jobs;
use state::recording::RecordingStore;
use state::store::{Store, StoreHandle};

// The crate's public surface: what `pamrc serve`, the CLI's offline commands (`pamrc keys`,
// `pamrc audit`), the benchmarks and the fuzz harness use. Everything else is private.
pub use base::clock::unix_now_s;
pub use base::error::{ApiError, ApiResult, ErrorCode, MAX_STATUS_MESSAGE_BYTES};
pub use base::limits::{self, ConnectionLimits, Limits, SHUTDOWN_DRAIN};
pub use base::model::{AuthMode, ItemState, Role};
pub use domain::auth::keys::{create_key, rfc3339};
pub use domain::auth::AuthOptions;
pub use domain::bookings::{
    Approval, BookingRules, DEFAULT_HORIZON_DAYS, DEFAULT_MAX_HOURS_PER_WEEK, DEFAULT_WARN_BEFORE,
};
pub use domain::queue::items::encode_results;
pub use domain::queue::{QueueOptions, DEFAULT_MAX_QUEUED_PER_PRINCIPAL, DEFAULT_MAX_STEPS_PER_ITEM};
pub use domain::rigs::pools::PoolSpec;
pub use edge::conn::raise_fd_limit;
pub use edge::grpc::code_name;
pub use edge::tls::TlsFiles;
pub use state::store::audit::AuditFilter;
pub use state::store::queue::{ItemChange, NewItem};
pub use state::store::Store as StateStore;

/// What every request goes through before work starts, for the fuzz harness and the
/// robustness tests: admission (cost bounds), the proto → domain conversions, the readout
/// document's check, and the bounded analysis entry points.
pub mod inputs {
    pub use crate::base::limits::MAX_PHASE_STEPS;
    pub use crate::domain::analysis::{bifurcation_bounded, ipc_bounded};
    pub use crate::domain::convert::{load_schedule, phase, ridge};
    pub use crate::domain::readouts::readout_from_json;
    pub use crate::domain::sessions::SessionRequest;
    pub use crate::edge::grpc::admission::{phases, Admit};
    pub use crate::state::recording::RecordingStore;
}

use pamrc_core::pam::arm::ArmParams;
use pamrc_core::pam::{PamParams, PamTwin};
use pamrc_proto::v1;
use pamrc_rig::{topics::DEFAULT_PREFIX, AgentOptions, Rig, RigAgent, TimingMode, ZenohOptions};

/// How long the server waits for its embedded rigs to appear.
pub const EMBEDDED_RIGS_TIMEOUT: Duration = Duration::from_secs(10);
/// HTTP/2 keepalive of client connections.
pub const KEEPALIVE: Duration = Duration::from_secs(30);
/// How long a keepalive ping may go unanswered before the connection is closed (a peer
/// gone without a FIN: its streams and slots are freed).
pub const KEEPALIVE_TIMEOUT: Duration = Duration::from_secs(20);
/// Largest gRPC message any build of the server accepts, bytes; the limits of each method
/// ([`Limits::message_bytes`]) are far lower by default.
pub const MAX_MESSAGE_BYTES: usize = 256 << 20;
/// How often the retention limits are applied to the data directory (and once at start).
pub const RETENTION_PERIOD: Duration = Duration::from_secs(60);

/// Retention of recordings: finished recordings older than `max_age`, and the oldest beyond
/// `max_bytes` in all, are deleted (never one still being written). `None`: no limit.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Retention {
    /// Largest age of a finished recording (since its last write).
    pub max_age: Option<Duration>,
    /// Largest size of all recordings, bytes.
    pub max_bytes: Option<u64>,
}

/// Configuration of a server.
#[derive(Debug, Clone)]
pub struct ServerConfig {
    /// Recordings go under `data_dir/recordings`.
    pub data_dir: PathBuf,
    /// The zenoh session.
    pub zenoh: ZenohOptions,
    /// Key prefix of the rig protocol.
    pub prefix: String,
    /// Simulated rigs started in this process (`sim-0` …), served on the same zenoh session.
    pub sim_rigs: usize,
    /// Their parameters.
    pub sim_params: PamParams,
    /// Seed of sim-0 (sim-i gets seed + i).
    pub sim_seed: u64,
    /// Their timing.
    pub sim_timing: TimingMode,
    /// Authentication options (`--insecure-no-auth`).
    pub auth: AuthOptions,
    /// TLS of the gRPC listener (none: plaintext).
    pub tls: Option<TlsFiles>,
    /// The cost limits of requests.
    pub limits: Limits,
    /// The connection budgets of both listeners.
    pub connections: ConnectionLimits,
    /// Retention of recordings.
    pub retention: Retention,
    /// Limits of the experiment queue.
    pub queue: QueueOptions,
    /// Interactive sessions with no step and no call for this long expire, freeing their
    /// rigs (`--session-idle-timeout`; none: never).
    pub session_idle_timeout: Option<Duration>,
    /// Simulated antagonistic arms started in this process (`arm-0` …, each the two rigs
    /// `arm-i/flexor` and `arm-i/extensor`, spec 8), with the default arm parameters and
    /// `sim_params` for their muscles; lockstep only. Arm i gets seed sim_seed + sim_rigs + i.
    pub sim_arms: usize,
    /// SCHED_FIFO priority of the session threads and of the embedded realtime sim rigs'
    /// clocks (`--session-rt-priority`, 1..=99; none: normal threads). Refused without the right: the thread logs it and runs as normal.
    pub session_rt_priority: Option<i32>,
    /// Pools of equivalent rigs (`--pool NAME=RIG,RIG`), checked at start.
    pub pools: Vec<PoolSpec>,
    /// How long the start waits for the pools' rigs to appear (`--pool-wait-s`).
    pub pool_wait: Duration,
    /// The booking rules (`--booking-*`).
    pub bookings: BookingRules,
}

/// Default of `--pool-wait-s`: rigs on the network announce themselves within a second or
/// two of starting.
pub const DEFAULT_POOL_WAIT: Duration = Duration::from_secs(10);

/// Default of `--session-idle-timeout`: a lab's coffee break, not a night.
pub const DEFAULT_SESSION_IDLE_TIMEOUT: Duration = Duration::from_secs(30 * 60);

impl Default for ServerConfig {
    fn default() -> Self {
        Self {
            data_dir: PathBuf::from("pamrc-data"),
            zenoh: ZenohOptions::default(),
            prefix: DEFAULT_PREFIX.to_string(),
            sim_rigs: 0,
            sim_params: PamParams::default(),
            sim_seed: 0,
            sim_timing: TimingMode::Lockstep,
            auth: AuthOptions::default(),
            tls: None,
            limits: Limits::default(),
            connections: ConnectionLimits::default(),
            retention: Retention::default(),
            queue: QueueOptions::default(),
            session_idle_timeout: Some(DEFAULT_SESSION_IDLE_TIMEOUT),
            sim_arms: 0,
            session_rt_priority: None,
            pools: Vec::new(),
            pool_wait: DEFAULT_POOL_WAIT,
            bookings: BookingRules::default(),
        }
    }
}

/// The parts of a running server.
struct Parts {
    api: Api,
    rates: Arc<RateMeter>,
    tls: Option<TlsFiles>,
    _agent: Option<RigAgent>,
    retention: Retention,
    connections: ConnectionLimits,
}

fn build(config: &ServerConfig) -> ApiResult<Parts> {
    config.limits.check().map_err(ApiError::InvalidArgument)?;
    config.connections.check().map_err(ApiError::InvalidArgument)?;
    config.bookings.check().map_err(ApiError::InvalidArgument)?;
    let pools = Arc::new(Pools::new(config.pools.clone()).map_err(ApiError::InvalidArgument)?);
    let session = config.zenoh.open()?;
    if config.sim_arms > 0 && config.sim_timing == TimingMode::Realtime {
        return Err(ApiError::InvalidArgument(
            "embedded arms run in lockstep only so far; start them without realtime sim timing".into(),
        ));
    }
    let agent = if config.sim_rigs + config.sim_arms > 0 {
        let mut rigs: Vec<Box<dyn Rig>> = Vec::with_capacity(config.sim_rigs + 2 * config.sim_arms);
        for i in 0..config.sim_rigs {
            let twin = PamTwin::new(
                &format!("sim-{i}"),
                config.sim_params.clone(),
                config.sim_seed.wrapping_add(i as u64),
            )
            .map_err(|e| ApiError::InvalidArgument(e.to_string()))?;
            rigs.push(Box::new(twin));
        }
        for i in 0..config.sim_arms {
            let defaults = ArmParams::default();
            let params = ArmParams {
                muscle: PamParams {
                    load_min_n: defaults.muscle.load_min_n,
                    load_max_n: defaults.muscle.load_max_n,
                    initial_load_n: defaults.muscle.initial_load_n,
                    ..config.sim_params.clone()
                },
                ..defaults
            };
            let seed = config.sim_seed.wrapping_add((config.sim_rigs + i) as u64);
            let muscles = pamrc_core::pam::arm::antagonistic(&format!("arm-{i}"), params, seed)
                .map_err(|e| ApiError::InvalidArgument(e.to_string()))?;
            for m in muscles {
                rigs.push(Box::new(m));
            }
        }
        let options = AgentOptions {
            prefix: config.prefix.clone(),
            timing: config.sim_timing,
            clock_rt_priority: config.session_rt_priority,
            ..AgentOptions::default()
        };
        Some(RigAgent::serve(&session, rigs, &options)?)
    } else {
        None
    };
    let holder = format!("pamrc-serve@{}", pamrc_rig::remote::default_holder());
    let rigs = RigHub::start(session, &config.prefix, &holder)?;
    if let Some(a) = &agent {
        let missing = rigs.wait_for(&a.ids(), EMBEDDED_RIGS_TIMEOUT);
        if !missing.is_empty() {
            return Err(ApiError::Unavailable(format!(
                "embedded rigs did not appear: {missing:?}"
            )));
        }
    }
    pools
        .check_at_start(&rigs, config.pool_wait)
        .map_err(|e| ApiError::InvalidArgument(format!("the server's pools are refused:\n{e}")))?;
    let recordings = RecordingStore::open(&config.data_dir)?;
    let limits = Arc::new(config.limits.clone());
    let jobs = Jobs::new(&limits)?;
    let ids = SessionIds::open(&config.data_dir)?;
    let sessions = SessionHub::with_limits(
        rigs.clone(),
        recordings.clone(),
        limits.clone(),
        jobs.clone(),
        Some(ids),
    );
    sessions.set_idle_timeout(config.session_idle_timeout);
    sessions.set_realtime_priority(config.session_rt_priority);
    let mut state = Store::open(&config.data_dir)?;
    let interrupted = domain::queue::scheduler::recover(&mut state)?;
    if interrupted > 0 {
        tracing::warn!(
            interrupted,
            "queue items that ran when the server stopped are now interrupted"
        );
    }
    let keys = state.keys()?;
    let visibility = state.recording_visibilities()?;
    let live_bookings = Bookings::live_in(&state)?;
    let state = StoreHandle::spawn(state)?;
    let bookings = Arc::new(Bookings::new(state.clone(), config.bookings, live_bookings));
    let auth = Auth::load(state.clone(), keys, config.auth);
    let queue = QueueHandle::new(state.clone(), config.queue);
    let shutdown = CancellationToken::new();
    let rates = RateMeter::start(sessions.clone(), shutdown.clone());
    let metrics = Metrics::new(&sessions, &rigs, &rates, &queue);
    let app = App {
        rigs,
        sessions,
        recordings,
        shutdown,
        auth,
        access: Access::new(state, visibility),
        takeovers: Arc::new(Takeovers::default()),
        limits,
        jobs,
        queue,
        pools,
        bookings,
    };
    Ok(Parts {
        api: Api::new(app, metrics),
        rates,
        tls: config.tls.clone(),
        _agent: agent,
        retention: config.retention.clone(),
        connections: config.connections.clone(),
    })
}

/// A started server: rigs discovered, embedded rigs up, recordings opened; not yet serving.
pub struct Server {
    parts: Parts,
    http: Option<TcpListener>,
}

impl Server {
    /// Builds everything but the gRPC listener (opens zenoh, starts embedded rigs and waits
    /// for them, scans the data directory).
    pub async fn start(config: ServerConfig) -> ApiResult<Self> {
        let parts = tokio::task::spawn_blocking(move || build(&config))
            .await
            .map_err(|e| ApiError::Internal(format!("server start failed: {e}")))??;
        Ok(Self { parts, http: None })
    }

    /// Also serves the dashboard, `/metrics` and `/healthz` on `listener` (HTTP/1.1), on
    /// the same runtime and from the same hubs as the gRPC API.
    pub fn with_http(mut self, listener: TcpListener) -> Self {
        self.http = Some(listener);
        self
    }

    /// Ids of the rigs seen now.
    pub fn rig_ids(&self) -> Vec<String> {
        self.parts.api.app.rigs.ids()
    }

    /// Checks that the server may listen on `addr`: a non-loopback address needs API keys
    /// (or `--insecure-no-auth`). [`Server::serve`] checks it too; call it first to refuse
    /// before announcing the address.
    pub fn check_listener(&self, addr: SocketAddr) -> ApiResult<()> {
        self.parts.api.app.auth.check_exposure(addr, self.parts.tls.is_some())
    }

    /// Checks that the dashboard may listen on `addr` (as [`Server::check_listener`]).
    pub fn check_http_listener(&self, addr: SocketAddr) -> ApiResult<()> {
        self.parts.api.app.auth.check_http_exposure(addr)
    }

    /// How the server authenticates now.
    pub fn auth_mode(&self) -> AuthMode {
        self.parts.api.app.auth.mode()
    }

    /// Serves the API on `listener` until `shutdown` is cancelled; then stops every
    /// session (finishing recordings) and releases the rigs.
    pub async fn serve(self, listener: TcpListener, shutdown: CancellationToken) -> ApiResult<()> {
        let addr = listener
            .local_addr()
            .map_err(|e| ApiError::Internal(format!("the listener has no address: {e}")))?;
        self.check_listener(addr)?;
        let parts = self.parts;
        let api = parts.api.clone();
        let app = api.app.clone();
        // Connections are bounded before any request is read: per listener (within the
        // open-file limit, so that neither listener can starve the other) and per peer.
        let budget = parts.connections.budget(edge::conn::fd_limit());
        tracing::info!(
            "connection budget: {} gRPC, {} dashboard, {} per peer address on each (open-file limit {})",
            budget.grpc,
            budget.http,
            budget.per_peer,
            budget.fd_limit
        );
        let grpc_budget =
            edge::conn::Budget::new("grpc", budget.grpc, budget.per_peer, api.metrics.connections("grpc"));
        app.auth.spawn_refresh(shutdown.clone());
        app.queue.spawn(app.clone());
        app.spawn_expiry_notices();
        app.spawn_booking_guard();
        // The dashboard stops with the server, or when the gRPC server ends by itself.
        let web_stop = shutdown.child_token();
        let web = match self.http {
            Some(listener) => {
                let state = WebState::new(app.clone(), api.metrics.clone(), parts.rates.clone())
                    .map_err(|e| ApiError::Internal(format!("the dashboard cannot start: {}", e.message())))?;
                let http_budget =
                    edge::conn::Budget::new("http", budget.http, budget.per_peer, api.metrics.connections("http"));
                let limits = parts.connections.clone();
                Some(tokio::spawn(edge::web::serve(
                    listener,
                    state,
                    http_budget,
                    limits,
                    web_stop.clone(),
                )))
            }
            None => None,
        };
        let (health_reporter, health) = tonic_health::server::health_reporter();
        health_reporter
            .set_serving::<v1::sessions_server::SessionsServer<Api>>()
            .await;
        health_reporter.set_serving::<v1::rigs_server::RigsServer<Api>>().await;
        health_reporter
            .set_serving::<v1::readouts_server::ReadoutsServer<Api>>()
            .await;
        health_reporter
            .set_serving::<v1::analysis_server::AnalysisServer<Api>>()
            .await;
        health_reporter
            .set_serving::<v1::recordings_server::RecordingsServer<Api>>()
            .await;
        health_reporter
            .set_serving::<v1::admin_server::AdminServer<Api>>()
            .await;
        health_reporter
            .set_serving::<v1::bookings_server::BookingsServer<Api>>()
            .await;
        health_reporter
            .set_serving::<v1::queue_server::QueueServer<Api>>()
            .await;
        let reflection = tonic_reflection::server::Builder::configure()
            .register_encoded_file_descriptor_set(pamrc_proto::FILE_DESCRIPTOR_SET)
            .register_encoded_file_descriptor_set(tonic_health::pb::FILE_DESCRIPTOR_SET)
            .build_v1()
            .map_err(|e| ApiError::Internal(format!("reflection: {e}")))?;
        // v1alpha beside v1: Python's grpcio-reflection and older grpcurl speak only it.
        let reflection_v1alpha = tonic_reflection::server::Builder::configure()
            .register_encoded_file_descriptor_set(pamrc_proto::FILE_DESCRIPTOR_SET)
            .register_encoded_file_descriptor_set(tonic_health::pb::FILE_DESCRIPTOR_SET)
            .build_v1alpha()
            .map_err(|e| ApiError::Internal(format!("reflection: {e}")))?;
        // On shutdown, end the telemetry streams and stop every session (which finishes its
        // recording) at once, so that the graceful drain of the gRPC connections below does
        // not wait on streams that would never end.
        let stopping = {
            let (app, shutdown) = (app.clone(), shutdown.clone());
            tokio::spawn(async move {
                shutdown.cancelled().await;
                app.shutdown.cancel();
                app.jobs.shutdown();
                let sessions = app.sessions.clone();
                tokio::task::spawn_blocking(move || sessions.shutdown()).await
            })
        };
        let retention = spawn_retention(&app, parts.retention.clone(), shutdown.clone());
        // The per-method limits are checked before a body is read (msgsize); the services'
        // decoding limit is the largest of them, as a backstop.
        let max = app.limits.largest_message_bytes().min(MAX_MESSAGE_BYTES);
        let mut builder = tonic::transport::Server::builder();
        if let Some(files) = &parts.tls {
            builder = builder
                // A TLS handshake is bounded like an HTTP/2 preface.
                .tls_config(files.server_config().timeout(parts.connections.header_timeout()))
                .map_err(|e| ApiError::InvalidArgument(format!("TLS: {e}")))?;
        }
        // Outermost first: a caller is authenticated before its message size is looked at.
        let conns = &parts.connections;
        let idle_connections = edge::idle::Connections::new();
        let serving = builder
            .http2_keepalive_interval(Some(KEEPALIVE))
            .http2_keepalive_timeout(Some(KEEPALIVE_TIMEOUT))
            .max_concurrent_streams(conns.max_streams_per_connection)
            .http2_max_header_list_size(limits::MAX_HEADER_LIST_BYTES)
            .layer(edge::idle::IdleLayer(idle_connections.clone()))
            .layer(RpcMetricsLayer(api.metrics.clone()))
            .layer(AuthLayer::new(app.auth.clone()))
            .layer(MessageSizeLayer::new(app.limits.clone()))
            .add_service(health)
            .add_service(reflection)
            .add_service(reflection_v1alpha)
            .add_service(v1::admin_server::AdminServer::new(api.clone()))
            .add_service(v1::queue_server::QueueServer::new(api.clone()).max_decoding_message_size(max))
            .add_service(v1::rigs_server::RigsServer::new(api.clone()).max_decoding_message_size(max))
            .add_service(v1::sessions_server::SessionsServer::new(api.clone()).max_decoding_message_size(max))
            .add_service(v1::readouts_server::ReadoutsServer::new(api.clone()).max_decoding_message_size(max))
            .add_service(v1::analysis_server::AnalysisServer::new(api.clone()).max_decoding_message_size(max))
            .add_service(v1::recordings_server::RecordingsServer::new(api.clone()).max_decoding_message_size(max))
            .add_service(v1::bookings_server::BookingsServer::new(api.clone()))
            .serve_with_incoming_shutdown(
                edge::conn::grpc_incoming(listener, grpc_budget, idle_connections, conns),
                shutdown.cancelled(),
            );
        tokio::pin!(serving);
        let drain_deadline = async {
            shutdown.cancelled().await;
            tokio::time::sleep(SHUTDOWN_DRAIN).await;
        };
        let result = tokio::select! {
            result = &mut serving => result,
            () = drain_deadline => {
                tracing::warn!("requests still open {SHUTDOWN_DRAIN:?} after the shutdown signal; closing their connections");
                Ok(())
            }
        };
        if shutdown.is_cancelled() {
            if let Err(e) = stopping.await {
                tracing::warn!("stopping the sessions: {e}");
            }
        } else {
            // The server ended by itself (a transport error): nothing will cancel the
            // token, so the waiting task goes; the sessions stop below.
            stopping.abort();
        }
        app.jobs.shutdown();
        retention.abort();
        web_stop.cancel();
        if let Some(web) = web {
            // Its streams end on the token; its own drain is bounded.
            match web.await {
                Ok(Err(e)) => tracing::warn!("dashboard: {e}"),
                Err(e) => tracing::warn!("dashboard task: {e}"),
                Ok(Ok(())) => {}
            }
        }
        let sessions = app.sessions.clone();
        let rigs = app.rigs.clone();
        tokio::task::spawn_blocking(move || {
            sessions.shutdown();
            rigs.shutdown();
            drop(parts);
        })
        .await
        .map_err(|e| ApiError::Internal(format!("shutdown failed: {e}")))?;
        if let Err(e) = app.auth.store().flush().await {
            tracing::warn!("flushing the audit log: {e}");
        }
        result.map_err(|e| ApiError::Internal(format!("gRPC server: {e}")))
    }
}

/// Applies `retention` at start and every [`RETENTION_PERIOD`] until `shutdown`.
fn spawn_retention(app: &App, retention: Retention, shutdown: CancellationToken) -> tokio::task::JoinHandle<()> {
    let (store, sessions) = (app.recordings.clone(), app.sessions.clone());
    tokio::spawn(async move {
        if retention.max_age.is_none() && retention.max_bytes.is_none() {
            return;
        }
        loop {
            let (store, sessions, r) = (store.clone(), sessions.clone(), retention.clone());
            let pass = tokio::task::spawn_blocking(move || {
                store.enforce_retention(r.max_age, r.max_bytes, &|id| sessions.records_into(id))
            });
            match pass.await {
                Ok(Ok(deleted)) if !deleted.is_empty() => {
                    tracing::info!(count = deleted.len(), "retention deleted recordings: {deleted:?}");
                }
                Ok(Err(e)) => tracing::warn!("retention: {e}"),
                _ => {}
            }
            tokio::select! {
                () = shutdown.cancelled() => return,
                () = tokio::time::sleep(RETENTION_PERIOD) => {}
            }
        }
    })
}

/// [`Server::start`] then [`Server::serve`].
pub async fn run(listener: TcpListener, config: ServerConfig, shutdown: CancellationToken) -> ApiResult<()> {
    Server::start(config).await?.serve(listener, shutdown).await
}
