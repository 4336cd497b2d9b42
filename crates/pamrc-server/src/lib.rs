//! # pamrc-server
//!
//! `pamrc serve`: the gRPC service (tonic) over every rig the server sees on zenoh.
//!
//! # Layout
//!
//! - [`rigs`]: discovery, live status, telemetry fan-out, control grants, leased handles.
//! - [`sessions`]: one owner thread per session running a [`pamrc_core::session::Engine`].
//! - [`recording`]: Parquet parts + manifest per recording; crash-safe.
//! - [`analysis`]: IPC and bifurcation diagrams of recordings.
//! - [`services`]: the tonic services (Rigs, Sessions, Readouts, Analysis, Recordings).
//! - [`convert`]: validated proto → domain conversions at the edge.
//! - [`error`]: the one mapping of errors to gRPC status codes.
//!
//! **Architecture invariant:** closed loop runs here, next to the rigs: clients start and
//! steer it, they are never in the loop. **Architecture invariant:** no request panics the
//! server; every request is validated at the edge.

pub mod analysis;
pub mod convert;
pub mod error;
pub mod recording;
pub mod rigs;
pub mod services;
pub mod sessions;

use std::path::PathBuf;
use std::time::Duration;

use tokio::net::TcpListener;
use tokio_stream::wrappers::TcpListenerStream;
use tokio_util::sync::CancellationToken;

pub use error::{ApiError, ApiResult};
use pamrc_core::pam::arm::ArmParams;
use pamrc_core::pam::{PamParams, PamTwin};
use pamrc_proto::v1;
use pamrc_rig::{topics::DEFAULT_PREFIX, AgentOptions, Rig, RigAgent, TimingMode, ZenohOptions};

/// How long the server waits for its embedded rigs to appear.
pub const EMBEDDED_RIGS_TIMEOUT: Duration = Duration::from_secs(10);
/// HTTP/2 keepalive of client connections.
pub const KEEPALIVE: Duration = Duration::from_secs(30);
/// Largest gRPC message accepted, bytes (uploads of states for IPC).
pub const MAX_MESSAGE_BYTES: usize = 256 << 20;
/// How long requests still open after the shutdown signal may take to finish (unary calls
/// in flight; streams end at once) before their connections are closed.
pub const SHUTDOWN_DRAIN: Duration = Duration::from_secs(5);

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
    /// Simulated antagonistic arms started in this process (`arm-0` …, each the two rigs
    /// `arm-i/flexor` and `arm-i/extensor`, spec 8), with the default arm parameters and
    /// `sim_params` for their muscles; lockstep only. Arm i gets seed sim_seed + sim_rigs + i.
    pub sim_arms: usize,
}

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
            sim_arms: 0,
        }
    }
}

/// The parts of a running server.
struct Parts {
    api: services::Api,
    _agent: Option<RigAgent>,
}

fn build(config: &ServerConfig) -> ApiResult<Parts> {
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
            ..AgentOptions::default()
        };
        Some(RigAgent::serve(&session, rigs, &options)?)
    } else {
        None
    };
    let holder = format!("pamrc-serve@{}", pamrc_rig::remote::default_holder());
    let rigs = rigs::RigHub::start(session, &config.prefix, &holder)?;
    if let Some(a) = &agent {
        let missing = rigs.wait_for(&a.ids(), EMBEDDED_RIGS_TIMEOUT);
        if !missing.is_empty() {
            return Err(ApiError::Unavailable(format!(
                "embedded rigs did not appear: {missing:?}"
            )));
        }
    }
    let store = recording::RecordingStore::open(&config.data_dir)?;
    let sessions = sessions::SessionHub::new(rigs.clone(), store.clone());
    Ok(Parts {
        api: services::Api {
            rigs,
            sessions,
            store,
            shutdown: CancellationToken::new(),
        },
        _agent: agent,
    })
}

/// A started server: rigs discovered, embedded rigs up, recordings opened; not yet serving.
pub struct Server {
    parts: Parts,
}

impl Server {
    /// Builds everything but the gRPC listener (opens zenoh, starts embedded rigs and waits
    /// for them, scans the data directory).
    pub async fn start(config: ServerConfig) -> ApiResult<Self> {
        let parts = tokio::task::spawn_blocking(move || build(&config))
            .await
            .map_err(|e| ApiError::Internal(format!("server start failed: {e}")))??;
        Ok(Self { parts })
    }

    /// Ids of the rigs seen now.
    pub fn rig_ids(&self) -> Vec<String> {
        self.parts.api.rigs.ids()
    }

    /// Serves the API on `listener` until `shutdown` is cancelled; then stops every
    /// session (finishing recordings) and releases the rigs.
    pub async fn serve(self, listener: TcpListener, shutdown: CancellationToken) -> ApiResult<()> {
        let parts = self.parts;
        let api = parts.api.clone();
        let (health_reporter, health) = tonic_health::server::health_reporter();
        health_reporter
            .set_serving::<v1::sessions_server::SessionsServer<services::Api>>()
            .await;
        health_reporter
            .set_serving::<v1::rigs_server::RigsServer<services::Api>>()
            .await;
        health_reporter
            .set_serving::<v1::readouts_server::ReadoutsServer<services::Api>>()
            .await;
        health_reporter
            .set_serving::<v1::analysis_server::AnalysisServer<services::Api>>()
            .await;
        health_reporter
            .set_serving::<v1::recordings_server::RecordingsServer<services::Api>>()
            .await;
        let reflection = tonic_reflection::server::Builder::configure()
            .register_encoded_file_descriptor_set(pamrc_proto::FILE_DESCRIPTOR_SET)
            .register_encoded_file_descriptor_set(tonic_health::pb::FILE_DESCRIPTOR_SET)
            .build_v1()
            .map_err(|e| ApiError::Internal(format!("reflection: {e}")))?;
        // On shutdown, end the telemetry streams and stop every session (which finishes its
        // recording) at once, so that the graceful drain of the gRPC connections below does
        // not wait on streams that would never end.
        let stopping = {
            let (api, shutdown) = (api.clone(), shutdown.clone());
            tokio::spawn(async move {
                shutdown.cancelled().await;
                api.shutdown.cancel();
                let sessions = api.sessions.clone();
                tokio::task::spawn_blocking(move || sessions.shutdown()).await
            })
        };
        let max = MAX_MESSAGE_BYTES;
        let serving = tonic::transport::Server::builder()
            .http2_keepalive_interval(Some(KEEPALIVE))
            .add_service(health)
            .add_service(reflection)
            .add_service(v1::rigs_server::RigsServer::new(api.clone()).max_decoding_message_size(max))
            .add_service(v1::sessions_server::SessionsServer::new(api.clone()).max_decoding_message_size(max))
            .add_service(v1::readouts_server::ReadoutsServer::new(api.clone()).max_decoding_message_size(max))
            .add_service(v1::analysis_server::AnalysisServer::new(api.clone()).max_decoding_message_size(max))
            .add_service(v1::recordings_server::RecordingsServer::new(api.clone()).max_decoding_message_size(max))
            .serve_with_incoming_shutdown(TcpListenerStream::new(listener), shutdown.cancelled());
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
        let sessions = api.sessions.clone();
        let rigs = api.rigs.clone();
        tokio::task::spawn_blocking(move || {
            sessions.shutdown();
            rigs.shutdown();
            drop(parts);
        })
        .await
        .map_err(|e| ApiError::Internal(format!("shutdown failed: {e}")))?;
        result.map_err(|e| ApiError::Internal(format!("gRPC server: {e}")))
    }
}

/// [`Server::start`] then [`Server::serve`].
pub async fn run(listener: TcpListener, config: ServerConfig, shutdown: CancellationToken) -> ApiResult<()> {
    Server::start(config).await?.serve(listener, shutdown).await
}
