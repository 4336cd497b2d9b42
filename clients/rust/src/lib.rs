//! # pamrc-client
//!
//! Rust client of the pamrc gRPC API (`proto/pamrc/v1/service.proto`): an async [`Client`]
//! with typed helpers over the generated stubs, a [`Session`] handle, builders for signals
//! and phases ([`signal`], [`phase`]), and a [`blocking`] wrapper. The experiment queue is
//! [`Client::queue`] ([`queue`]), bookings [`Client::bookings`] ([`bookings`]); protocol
//! files (JSON) are read by [`protocol`].
//!
//! ```no_run
//! # async fn demo() -> Result<(), pamrc_client::Error> {
//! use pamrc_client::{phase, signal, Client, ClientConfig, SessionOptions};
//! // A local single-user server: no key needed.
//! let client = Client::connect("http://127.0.0.1:50051", "me").await?;
//! // A shared server over TLS, with a key (or PAMRC_API_KEY / PAMRC_CA_CERT).
//! let shared = Client::connect_with(
//!     ClientConfig::new("https://rig.lab.example:50051")
//!         .api_key("pamrc_ab12cd34_...")
//!         .ca_pem(std::fs::read("lab-ca.pem").unwrap()),
//! )
//! .await?;
//! let session = client.create_session(SessionOptions::new(&["sim-0"])).await?;
//! session.run(vec![phase::collect(signal::sine(0.2, 0.3, 1.2), 2000)], true).await?;
//! let fit = session.train().await?;
//! println!("train NMSE {:?}", fit.train_nmse);
//! # Ok(()) }
//! ```

pub mod blocking;
pub mod bookings;
mod config;
pub mod protocol;
pub mod queue;

pub use config::{ClientConfig, API_KEY_ENV, CA_CERT_ENV};
pub use queue::{Queue, QueueItem};

use std::time::Duration;

use tokio_stream::StreamExt;
use tonic::metadata::MetadataValue;
use tonic::service::interceptor::InterceptedService;
use tonic::transport::{Channel, Endpoint};
use tonic::{Request, Status, Streaming};

/// The generated messages and clients of package `pamrc.v1` (the workspace's one build of
/// `proto/`, crate `pamrc-proto`).
pub use pamrc_proto::v1 as proto;

use proto::{
    admin_client::AdminClient, analysis_client::AnalysisClient, bookings_client::BookingsClient,
    queue_client::QueueClient, readouts_client::ReadoutsClient, recordings_client::RecordingsClient,
    rigs_client::RigsClient, sessions_client::SessionsClient,
};

/// Metadata entry that names the client (a display label; a server with keys identifies the
/// caller by its key).
pub const CLIENT_HEADER: &str = "x-pamrc-client";
/// Metadata entry of the API key.
pub const AUTHORIZATION_HEADER: &str = "authorization";
/// Trailing metadata of a PERMISSION_DENIED for a role: the role needed.
pub const ROLE_NEEDED_HEADER: &str = "pamrc-role-needed";
/// Trailing metadata of a PERMISSION_DENIED for a role: the role held.
pub const ROLE_HELD_HEADER: &str = "pamrc-role-held";
/// Deadline of ordinary calls.
pub const DEFAULT_TIMEOUT: Duration = Duration::from_secs(30);
/// Deadline of calls that wait for phases to run (`Run { wait }`, `Train`).
pub const DEFAULT_WAIT_TIMEOUT: Duration = Duration::from_secs(600);
/// Deadline of connecting.
pub const CONNECT_TIMEOUT: Duration = Duration::from_secs(5);
/// HTTP/2 receive window per stream, bytes.
pub const STREAM_WINDOW_BYTES: u32 = 64 * 1024;
/// HTTP/2 receive window per connection, bytes.
pub const CONNECTION_WINDOW_BYTES: u32 = 4 << 20;
/// Largest message accepted from the server, bytes.
pub const MAX_MESSAGE_BYTES: usize = 256 << 20;

/// Errors of the client.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum Error {
    /// The server answered with an error status; the message is the server's.
    #[error("{}: {}", .0.code(), .0.message())]
    Status(Status),
    /// The server wants a valid API key (missing, unknown, expired or revoked); the message
    /// says how to get one.
    #[error("unauthenticated: {message}")]
    Unauthenticated {
        /// The server's message.
        message: String,
    },
    /// The caller's role is below the method's (the message names both).
    #[error("permission denied: {message}")]
    PermissionDenied {
        /// The server's message.
        message: String,
        /// The role the method needs.
        needed: String,
        /// The role the caller's key holds.
        held: String,
    },
    /// TLS failed: the server's certificate is not trusted, or it refused ours.
    #[error("TLS with {addr} failed: {reason}")]
    Tls {
        /// Address.
        addr: String,
        /// Why, and what to fix.
        reason: String,
    },
    /// The connection could not be made.
    #[error("cannot connect to {addr}: {reason}")]
    Connect {
        /// Address.
        addr: String,
        /// Why.
        reason: String,
    },
    /// A bad argument on the client side.
    #[error("{0}")]
    Invalid(String),
}

impl From<Status> for Error {
    fn from(s: Status) -> Self {
        match s.code() {
            tonic::Code::Unauthenticated => Error::Unauthenticated {
                message: s.message().to_string(),
            },
            tonic::Code::PermissionDenied if s.metadata().get(ROLE_NEEDED_HEADER).is_some() => {
                let get = |k: &str| {
                    s.metadata()
                        .get(k)
                        .and_then(|v| v.to_str().ok())
                        .unwrap_or_default()
                        .to_string()
                };
                Error::PermissionDenied {
                    message: s.message().to_string(),
                    needed: get(ROLE_NEEDED_HEADER),
                    held: get(ROLE_HELD_HEADER),
                }
            }
            _ => Error::Status(s),
        }
    }
}

impl Error {
    /// The gRPC code of an error the server sent.
    pub fn code(&self) -> Option<tonic::Code> {
        match self {
            Error::Status(s) => Some(s.code()),
            Error::Unauthenticated { .. } => Some(tonic::Code::Unauthenticated),
            Error::PermissionDenied { .. } => Some(tonic::Code::PermissionDenied),
            _ => None,
        }
    }
}

/// Result of the client.
pub type Result<T> = std::result::Result<T, Error>;

/// Adds the client id and the API key to every request.
#[derive(Debug, Clone)]
pub struct Identify {
    client: MetadataValue<tonic::metadata::Ascii>,
    key: Option<MetadataValue<tonic::metadata::Ascii>>,
}

impl tonic::service::Interceptor for Identify {
    fn call(&mut self, mut req: Request<()>) -> std::result::Result<Request<()>, Status> {
        req.metadata_mut().insert(CLIENT_HEADER, self.client.clone());
        if let Some(k) = &self.key {
            req.metadata_mut().insert(AUTHORIZATION_HEADER, k.clone());
        }
        Ok(req)
    }
}

type Svc = InterceptedService<Channel, Identify>;

/// An async client of one server.
#[derive(Debug, Clone)]
pub struct Client {
    rigs: RigsClient<Svc>,
    sessions: SessionsClient<Svc>,
    readouts: ReadoutsClient<Svc>,
    analysis: AnalysisClient<Svc>,
    recordings: RecordingsClient<Svc>,
    admin: AdminClient<Svc>,
    queue: QueueClient<Svc>,
    bookings: BookingsClient<Svc>,
    timeout: Duration,
    wait_timeout: Duration,
}

fn req<T>(msg: T, timeout: Duration) -> Request<T> {
    let mut r = Request::new(msg);
    r.set_timeout(timeout);
    r
}

/// Settings of a new session.
#[derive(Debug, Clone, Default)]
pub struct SessionOptions {
    /// The request sent.
    pub request: proto::CreateSessionRequest,
}

impl SessionOptions {
    /// A session on `rigs` with the defaults (all four sensors, clamp (0, 0.5) MPa, λ = 1e-4).
    pub fn new(rigs: &[&str]) -> Self {
        Self {
            request: proto::CreateSessionRequest {
                rig_ids: rigs.iter().map(|s| s.to_string()).collect(),
                ..Default::default()
            },
        }
    }

    /// Sensors of the state.
    pub fn sensors(mut self, sensors: &[&str]) -> Self {
        self.request.sensors = sensors.iter().map(|s| s.to_string()).collect();
        self
    }

    /// Record every step.
    pub fn record(mut self, on: bool) -> Self {
        self.request.record = on;
        self
    }

    /// Reset the (simulated) rigs first to `seed`, with τ (0 = keep) and load (0 = keep).
    pub fn reset(mut self, seed: u64, tau_s: f64, load_n: f64) -> Self {
        self.request.reset_seed = Some(seed);
        self.request.tau_s = tau_s;
        self.request.load_n = load_n;
        self
    }

    /// Fixed ridge λ.
    pub fn lambda(mut self, lambda: f64) -> Self {
        self.request.ridge = Some(proto::RidgeSettings {
            lambda,
            lambda_grid: Vec::new(),
        });
        self
    }

    /// Clamp range, MPa.
    pub fn clamp(mut self, min_mpa: f64, max_mpa: f64) -> Self {
        self.request.clamp_min_mpa = min_mpa;
        self.request.clamp_max_mpa = max_mpa;
        self
    }

    /// The sensors of rig `rig`'s part of the state, instead of the session's.
    pub fn rig_sensors(mut self, rig: &str, sensors: &[&str]) -> Self {
        self.rig_settings(rig).sensors = sensors.iter().map(|s| s.to_string()).collect();
        self
    }

    /// The Eq. 6 clamp range of rig `rig`'s command, MPa, instead of the session's.
    pub fn rig_clamp(mut self, rig: &str, min_mpa: f64, max_mpa: f64) -> Self {
        let s = self.rig_settings(rig);
        s.clamp_min_mpa = min_mpa;
        s.clamp_max_mpa = max_mpa;
        self
    }

    fn rig_settings(&mut self, rig: &str) -> &mut proto::RigSettings {
        let list = &mut self.request.rig_settings;
        let i = match list.iter().position(|s| s.rig_id == rig) {
            Some(i) => i,
            None => {
                list.push(proto::RigSettings {
                    rig_id: rig.to_string(),
                    ..Default::default()
                });
                list.len() - 1
            }
        };
        &mut list[i]
    }
}

impl Client {
    /// Connects to `addr` (e.g. `http://127.0.0.1:50051`) as `client_id`, with the API key
    /// and CA of `PAMRC_API_KEY` / `PAMRC_CA_CERT` if they are set ([`ClientConfig`]).
    pub async fn connect(addr: &str, client_id: &str) -> Result<Self> {
        Self::connect_with(ClientConfig::new(addr).client_id(client_id)).await
    }

    /// Connects with `config` (API key, TLS). Checks the connection with one call
    /// (`Admin.WhoAmI`), so that a plaintext client of a TLS server, or a server whose
    /// certificate the CA did not sign, fails here with a message that says so.
    pub async fn connect_with(config: ClientConfig) -> Result<Self> {
        let resolved = config.resolve()?;
        let url = resolved.url.clone();
        let mut endpoint = Endpoint::from_shared(url.clone())
            .map_err(|e| Error::Connect {
                addr: url.clone(),
                reason: e.to_string(),
            })?
            .connect_timeout(CONNECT_TIMEOUT)
            .tcp_nodelay(true)
            // Bounded windows: a stream read slowly keeps at most 64 KiB of small step
            // messages buffered, well inside h2's small-frame budget for the connection.
            .initial_stream_window_size(STREAM_WINDOW_BYTES)
            .initial_connection_window_size(CONNECTION_WINDOW_BYTES)
            .http2_adaptive_window(false);
        if let Some(tls) = resolved.tls.clone() {
            endpoint = endpoint.tls_config(tls).map_err(|e| Error::Tls {
                addr: url.clone(),
                reason: config::chain(&e),
            })?;
        }
        let channel = tokio::time::timeout(CONNECT_TIMEOUT, endpoint.connect())
            .await
            .map_err(|_| Error::Connect {
                addr: url.clone(),
                reason: format!("no answer within {CONNECT_TIMEOUT:?}"),
            })?
            .map_err(|e| config::connect_error(&resolved, &e))?;
        let id = MetadataValue::try_from(resolved.client_id.as_str())
            .map_err(|_| Error::Invalid(format!("client id `{}` must be ASCII", resolved.client_id)))?;
        let key = match &resolved.api_key {
            Some(k) => {
                let mut v = MetadataValue::try_from(format!("Bearer {k}"))
                    .map_err(|_| Error::Invalid("the API key must be ASCII text".into()))?;
                v.set_sensitive(true);
                Some(v)
            }
            None => None,
        };
        let ident = Identify { client: id, key };
        let svc = InterceptedService::new(channel, ident);
        let client = Self {
            rigs: RigsClient::new(svc.clone()).max_decoding_message_size(MAX_MESSAGE_BYTES),
            sessions: SessionsClient::new(svc.clone()).max_decoding_message_size(MAX_MESSAGE_BYTES),
            readouts: ReadoutsClient::new(svc.clone()),
            analysis: AnalysisClient::new(svc.clone()).max_encoding_message_size(MAX_MESSAGE_BYTES),
            recordings: RecordingsClient::new(svc.clone()).max_decoding_message_size(MAX_MESSAGE_BYTES),
            queue: QueueClient::new(svc.clone())
                .max_decoding_message_size(MAX_MESSAGE_BYTES)
                .max_encoding_message_size(MAX_MESSAGE_BYTES),
            bookings: BookingsClient::new(svc.clone()),
            admin: AdminClient::new(svc),
            timeout: config.timeout,
            wait_timeout: config.wait_timeout,
        };
        // One call proves the transport: any answer of the server (even UNAUTHENTICATED or
        // UNIMPLEMENTED from an older server) will do; a broken handshake will not.
        match client
            .admin
            .clone()
            .who_am_i(req(proto::WhoAmIRequest {}, CONNECT_TIMEOUT))
            .await
        {
            Ok(_) => {}
            Err(s) if std::error::Error::source(&s).is_none() => {}
            Err(s) => return Err(config::transport_error(&resolved, &s).await),
        }
        Ok(client)
    }

    /// Deadlines of ordinary calls and of waiting calls.
    pub fn with_timeouts(mut self, call: Duration, wait: Duration) -> Self {
        self.timeout = call;
        self.wait_timeout = wait;
        self
    }

    /// Every rig the server sees.
    pub async fn rigs(&self) -> Result<Vec<proto::RigState>> {
        Ok(self.list_rigs().await?.rigs)
    }

    /// `Rigs.ListRigs`: the rigs and the pools.
    pub async fn list_rigs(&self) -> Result<proto::ListRigsResponse> {
        Ok(self
            .rigs
            .clone()
            .list_rigs(req(proto::ListRigsRequest {}, self.timeout))
            .await?
            .into_inner())
    }

    /// The server's pools of equivalent rigs (`pool:NAME` in rig ids runs on a free member).
    pub async fn pools(&self) -> Result<Vec<proto::RigPool>> {
        Ok(self.list_rigs().await?.pools)
    }

    /// Rigs appearing, disappearing and changing hands (the current set first).
    pub async fn watch_rigs(&self) -> Result<Streaming<proto::RigChange>> {
        Ok(self
            .rigs
            .clone()
            .watch_rigs(proto::WatchRigsRequest {})
            .await?
            .into_inner())
    }

    /// Live samples of `rigs` (empty: all).
    pub async fn stream_samples(&self, rigs: &[&str]) -> Result<Streaming<proto::RigSamples>> {
        self.stream_samples_at(rigs, None).await
    }

    /// Live samples of `rigs` (empty: all), at most `max_rate_hz` per second and rig (the
    /// server leaves the others out and counts them in `RigSamples::decimated`).
    pub async fn stream_samples_at(
        &self,
        rigs: &[&str],
        max_rate_hz: Option<f64>,
    ) -> Result<Streaming<proto::RigSamples>> {
        let r = proto::StreamSamplesRequest {
            rig_ids: rigs.iter().map(|s| s.to_string()).collect(),
            max_rate_hz,
        };
        Ok(self.rigs.clone().stream_samples(r).await?.into_inner())
    }

    /// Session changes: the current sessions first (`PRESENT`), then every creation, phase
    /// start and end, mode switch, stop, failure and deletion.
    pub async fn watch_sessions(&self) -> Result<Streaming<proto::SessionChange>> {
        Ok(self
            .sessions
            .clone()
            .watch_sessions(proto::WatchSessionsRequest {})
            .await?
            .into_inner())
    }

    /// Acquires the grant of `rig` for `ttl_ms` (0 = the server's default).
    pub async fn acquire(&self, rig: &str, ttl_ms: u32) -> Result<proto::RigGrant> {
        Ok(self
            .rigs
            .clone()
            .acquire_rig(req(
                proto::AcquireRigRequest {
                    rig_id: rig.into(),
                    ttl_ms,
                },
                self.timeout,
            ))
            .await?
            .into_inner())
    }

    /// Renews the grant of `rig`.
    pub async fn renew(&self, rig: &str, ttl_ms: u32) -> Result<proto::RigGrant> {
        Ok(self
            .rigs
            .clone()
            .renew_rig(req(
                proto::RenewRigRequest {
                    rig_id: rig.into(),
                    ttl_ms,
                },
                self.timeout,
            ))
            .await?
            .into_inner())
    }

    /// Releases the grant of `rig`.
    pub async fn release(&self, rig: &str) -> Result<()> {
        self.rigs
            .clone()
            .release_rig(req(
                proto::ReleaseRigRequest {
                    rig_id: rig.into(),
                    reason: String::new(),
                },
                self.timeout,
            ))
            .await?;
        Ok(())
    }

    /// Sets the load of `rig` from its next step.
    pub async fn set_load(&self, rig: &str, load_n: f64) -> Result<u64> {
        let r = proto::SetLoadRequest {
            rig_id: rig.into(),
            load_n,
        };
        Ok(self
            .rigs
            .clone()
            .set_load(req(r, self.timeout))
            .await?
            .into_inner()
            .from_seq)
    }

    /// Resets a simulated rig.
    pub async fn reset_rig(
        &self,
        rig: &str,
        seed: u64,
        tau_s: Option<f64>,
        load_n: Option<f64>,
    ) -> Result<proto::RigInfo> {
        let r = proto::ResetRigRequest {
            rig_id: rig.into(),
            seed,
            tau_s,
            load_n,
        };
        self.rigs
            .clone()
            .reset_rig(req(r, self.timeout))
            .await?
            .into_inner()
            .info
            .ok_or_else(|| Error::Invalid("reset reply without info".into()))
    }

    /// One direct lockstep step of a granted rig.
    pub async fn step_rig(&self, rig: &str, pressure_mpa: f64, load_n: Option<f64>) -> Result<proto::StepSamples> {
        let r = proto::StepRigRequest {
            rig_id: rig.into(),
            pressure_mpa,
            load_n,
        };
        self.rigs
            .clone()
            .step_rig(req(r, self.timeout))
            .await?
            .into_inner()
            .samples
            .ok_or_else(|| Error::Invalid("step reply without samples".into()))
    }

    /// Creates a session.
    pub async fn create_session(&self, options: SessionOptions) -> Result<Session> {
        let info = self
            .sessions
            .clone()
            .create_session(req(options.request, self.wait_timeout))
            .await?
            .into_inner();
        Ok(Session {
            client: self.clone(),
            id: info.session_id.clone(),
            info,
        })
    }

    /// A handle to existing session `id`.
    pub async fn session(&self, id: &str) -> Result<Session> {
        let info = self
            .sessions
            .clone()
            .get_session(req(proto::GetSessionRequest { session_id: id.into() }, self.timeout))
            .await?
            .into_inner();
        Ok(Session {
            client: self.clone(),
            id: id.into(),
            info,
        })
    }

    /// Every session.
    pub async fn sessions(&self) -> Result<Vec<proto::SessionInfo>> {
        Ok(self
            .sessions
            .clone()
            .list_sessions(req(proto::ListSessionsRequest {}, self.timeout))
            .await?
            .into_inner()
            .sessions)
    }

    /// Runs a protocol server-side in a new session made from `options`; returns the event
    /// stream (started, progress, phase results, optionally steps, finished).
    pub async fn run_protocol(
        &self,
        options: SessionOptions,
        phases: Vec<proto::Phase>,
        stream_steps: bool,
    ) -> Result<Streaming<proto::ProtocolEvent>> {
        let r = proto::RunProtocolRequest {
            session: Some(options.request),
            session_id: String::new(),
            phases,
            stream_steps,
            include_state: false,
        };
        Ok(self.sessions.clone().run_protocol(r).await?.into_inner())
    }

    /// Every recording.
    pub async fn recordings(&self) -> Result<Vec<proto::RecordingInfo>> {
        Ok(self
            .recordings
            .clone()
            .list_recordings(req(proto::ListRecordingsRequest {}, self.timeout))
            .await?
            .into_inner()
            .recordings)
    }

    /// One recording.
    pub async fn recording(&self, id: &str) -> Result<proto::RecordingInfo> {
        let r = proto::DescribeRecordingRequest {
            recording_id: id.into(),
        };
        Ok(self
            .recordings
            .clone()
            .describe_recording(req(r, self.timeout))
            .await?
            .into_inner())
    }

    /// A recording as the bytes of one Parquet file.
    pub async fn export_recording(&self, id: &str) -> Result<Vec<u8>> {
        let r = proto::ExportRecordingRequest {
            recording_id: id.into(),
        };
        let mut stream = self
            .recordings
            .clone()
            .export_recording(req(r, self.wait_timeout))
            .await?
            .into_inner();
        let mut out = Vec::new();
        while let Some(chunk) = stream.next().await {
            let c = chunk?;
            if c.offset as usize != out.len() {
                return Err(Error::Invalid(format!(
                    "recording chunk at {} arrived after {} bytes",
                    c.offset,
                    out.len()
                )));
            }
            out.extend_from_slice(&c.data);
        }
        Ok(out)
    }

    /// Deletes a finished recording (its owner, or an admin).
    pub async fn delete_recording(&self, id: &str) -> Result<()> {
        let r = proto::DeleteRecordingRequest {
            recording_id: id.into(),
        };
        self.recordings.clone().delete_recording(req(r, self.timeout)).await?;
        Ok(())
    }

    /// IPC (Analysis.ComputeIpc); the reply carries the `results.json` document.
    pub async fn ipc(&self, request: proto::IpcRequest) -> Result<proto::IpcResponse> {
        Ok(self
            .analysis
            .clone()
            .compute_ipc(req(request, self.wait_timeout))
            .await?
            .into_inner())
    }

    /// Who this client is to the server (Admin.WhoAmI): principal, role, scopes, mode.
    pub async fn who_am_i(&self) -> Result<proto::WhoAmIResponse> {
        Ok(self
            .admin
            .clone()
            .who_am_i(req(proto::WhoAmIRequest {}, self.timeout))
            .await?
            .into_inner())
    }

    /// Creates an API key (Admin.CreateKey, admin); the reply's `secret` is shown once.
    pub async fn create_key(
        &self,
        name: &str,
        role: proto::Role,
        expires_in: Option<Duration>,
    ) -> Result<proto::CreateKeyResponse> {
        let r = proto::CreateKeyRequest {
            name: name.into(),
            role: role as i32,
            expires_in_s: expires_in.map_or(0, |d| d.as_secs().max(1)),
        };
        Ok(self.admin.clone().create_key(req(r, self.timeout)).await?.into_inner())
    }

    /// Every API key (Admin.ListKeys, admin).
    pub async fn keys(&self) -> Result<Vec<proto::KeyInfo>> {
        Ok(self
            .admin
            .clone()
            .list_keys(req(proto::ListKeysRequest {}, self.timeout))
            .await?
            .into_inner()
            .keys)
    }

    /// Revokes a key by id, or every live key of a principal by name (Admin.RevokeKey, admin).
    pub async fn revoke_key(&self, key: &str) -> Result<Vec<proto::KeyInfo>> {
        Ok(self
            .admin
            .clone()
            .revoke_key(req(proto::RevokeKeyRequest { key: key.into() }, self.timeout))
            .await?
            .into_inner()
            .revoked)
    }

    /// The audit log (Admin.ListAudit, admin).
    pub async fn audit(&self, filter: proto::ListAuditRequest) -> Result<Vec<proto::AuditEntry>> {
        Ok(self
            .admin
            .clone()
            .list_audit(req(filter, self.timeout))
            .await?
            .into_inner()
            .entries)
    }

    /// Shares recording `id` with the lab, or makes it private (Recordings.SetRecordingVisibility).
    pub async fn set_recording_visibility(
        &self,
        id: &str,
        visibility: proto::Visibility,
    ) -> Result<proto::RecordingInfo> {
        let r = proto::SetRecordingVisibilityRequest {
            recording_id: id.into(),
            visibility: visibility as i32,
        };
        Ok(self
            .recordings
            .clone()
            .set_recording_visibility(req(r, self.timeout))
            .await?
            .into_inner())
    }

    /// Force-releases (as an admin) or releases the grant of `rig`, telling watchers `reason`.
    pub async fn release_with_reason(&self, rig: &str, reason: &str) -> Result<()> {
        self.rigs
            .clone()
            .release_rig(req(
                proto::ReleaseRigRequest {
                    rig_id: rig.into(),
                    reason: reason.into(),
                },
                self.timeout,
            ))
            .await?;
        Ok(())
    }

    /// Bifurcation diagram of a recording.
    pub async fn bifurcation(&self, request: proto::BifurcationRequest) -> Result<proto::BifurcationResponse> {
        Ok(self
            .analysis
            .clone()
            .bifurcation(req(request, self.wait_timeout))
            .await?
            .into_inner())
    }
}

/// A session on the server.
#[derive(Debug, Clone)]
pub struct Session {
    client: Client,
    id: String,
    /// The session as created.
    pub info: proto::SessionInfo,
}

impl Session {
    /// Session id.
    pub fn id(&self) -> &str {
        &self.id
    }

    /// Current info.
    pub async fn refresh(&self) -> Result<proto::SessionInfo> {
        let r = proto::GetSessionRequest {
            session_id: self.id.clone(),
        };
        Ok(self
            .client
            .sessions
            .clone()
            .get_session(req(r, self.client.timeout))
            .await?
            .into_inner())
    }

    /// Queues `phases`; with `wait`, returns when they have run.
    pub async fn run(&self, phases: Vec<proto::Phase>, wait: bool) -> Result<proto::RunResponse> {
        let r = proto::RunRequest {
            session_id: self.id.clone(),
            phases,
            wait,
        };
        let t = if wait {
            self.client.wait_timeout
        } else {
            self.client.timeout
        };
        Ok(self.client.sessions.clone().run(req(r, t)).await?.into_inner())
    }

    /// Trains the readout with the session's ridge settings.
    pub async fn train(&self) -> Result<proto::TrainResponse> {
        let r = proto::TrainRequest {
            session_id: self.id.clone(),
            ridge: None,
        };
        Ok(self
            .client
            .sessions
            .clone()
            .train(req(r, self.client.wait_timeout))
            .await?
            .into_inner())
    }

    /// Switches the running phase to closed (`true`) or open loop from the next step.
    pub async fn set_mode(&self, closed: bool) -> Result<u64> {
        let r = proto::SetModeRequest {
            session_id: self.id.clone(),
            closed,
        };
        Ok(self
            .client
            .sessions
            .clone()
            .set_mode(req(r, self.client.timeout))
            .await?
            .into_inner()
            .from_step)
    }

    /// Sets every rig's load from the next step.
    pub async fn set_load(&self, load_n: f64) -> Result<u64> {
        self.set_session_load(proto::set_session_load_request::Load::LoadN(load_n))
            .await
    }

    /// Schedules the load from the next step.
    pub async fn schedule_load(&self, schedule: proto::LoadSchedule) -> Result<u64> {
        self.set_session_load(proto::set_session_load_request::Load::Schedule(schedule))
            .await
    }

    /// Sets the load of rig `rig` of the session alone from the next step; the other rigs
    /// keep theirs.
    pub async fn set_rig_load(&self, rig: &str, load_n: f64) -> Result<u64> {
        self.schedule_rig_loads(vec![(rig.to_string(), phase::constant_load(load_n))])
            .await
    }

    /// Schedules the loads of single rigs, all from the next step; the rigs not named keep
    /// theirs.
    pub async fn schedule_rig_loads(&self, loads: Vec<(String, proto::LoadSchedule)>) -> Result<u64> {
        let r = proto::SetSessionLoadRequest {
            session_id: self.id.clone(),
            load: None,
            rig_loads: loads
                .into_iter()
                .map(|(rig_id, schedule)| proto::RigLoad {
                    rig_id,
                    schedule: Some(schedule),
                })
                .collect(),
        };
        self.send_session_load(r).await
    }

    async fn set_session_load(&self, load: proto::set_session_load_request::Load) -> Result<u64> {
        let r = proto::SetSessionLoadRequest {
            session_id: self.id.clone(),
            load: Some(load),
            rig_loads: Vec::new(),
        };
        self.send_session_load(r).await
    }

    async fn send_session_load(&self, r: proto::SetSessionLoadRequest) -> Result<u64> {
        Ok(self
            .client
            .sessions
            .clone()
            .set_session_load(req(r, self.client.timeout))
            .await?
            .into_inner()
            .from_step)
    }

    /// Every step from now on.
    pub async fn steps(&self, include_state: bool) -> Result<Streaming<proto::StepEvent>> {
        self.steps_with(StepsOptions {
            include_state,
            ..StepsOptions::default()
        })
        .await
    }

    /// The session's steps as `options` ask: from a recorded step on (replayed, then live,
    /// without a gap or a duplicate), or live at a bounded rate.
    pub async fn steps_with(&self, options: StepsOptions) -> Result<Streaming<proto::StepEvent>> {
        let r = proto::StreamStepsRequest {
            session_id: self.id.clone(),
            include_state: options.include_state,
            include_samples: options.include_samples,
            from_step: options.from_step,
            max_rate_hz: options.max_rate_hz,
        };
        Ok(self.client.sessions.clone().stream_steps(r).await?.into_inner())
    }

    /// Runs `phases` on this session, streaming events.
    pub async fn run_protocol(
        &self,
        phases: Vec<proto::Phase>,
        stream_steps: bool,
    ) -> Result<Streaming<proto::ProtocolEvent>> {
        let r = proto::RunProtocolRequest {
            session: None,
            session_id: self.id.clone(),
            phases,
            stream_steps,
            include_state: false,
        };
        Ok(self.client.sessions.clone().run_protocol(r).await?.into_inner())
    }

    /// The readout document (JSON), current: its `version`, the `step` it was taken after
    /// and the `kept_versions` (a readout learning online changes at every update).
    pub async fn readout(&self) -> Result<proto::ReadoutDocument> {
        self.readout_version(None).await
    }

    /// The readout document of a kept version (`None`: the current one; see
    /// [`Session::readout`]).
    pub async fn readout_version(&self, version: Option<u64>) -> Result<proto::ReadoutDocument> {
        let r = proto::GetReadoutRequest {
            session_id: self.id.clone(),
            version,
        };
        Ok(self
            .client
            .readouts
            .clone()
            .get_readout(req(r, self.client.timeout))
            .await?
            .into_inner())
    }

    /// Shares the readout with the lab, or makes it private (Readouts.SetReadoutVisibility).
    pub async fn set_readout_visibility(&self, visibility: proto::Visibility) -> Result<proto::Visibility> {
        let r = proto::SetReadoutVisibilityRequest {
            session_id: self.id.clone(),
            visibility: visibility as i32,
        };
        let v = self
            .client
            .readouts
            .clone()
            .set_readout_visibility(req(r, self.client.timeout))
            .await?
            .into_inner()
            .visibility;
        Ok(proto::Visibility::try_from(v).unwrap_or(proto::Visibility::Private))
    }

    /// Replaces the readout with a document from [`Session::readout`].
    pub async fn put_readout(&self, json: &str) -> Result<proto::ReadoutDocument> {
        let r = proto::PutReadoutRequest {
            session_id: self.id.clone(),
            json: json.into(),
        };
        Ok(self
            .client
            .readouts
            .clone()
            .put_readout(req(r, self.client.timeout))
            .await?
            .into_inner())
    }

    /// Stops the running phase and the queue.
    pub async fn stop(&self) -> Result<proto::SessionInfo> {
        self.stop_with_reason("").await
    }

    /// Stops the running phase and the queue; an admin stopping another's session gives
    /// the owner `reason`.
    pub async fn stop_with_reason(&self, reason: &str) -> Result<proto::SessionInfo> {
        let r = proto::StopSessionRequest {
            session_id: self.id.clone(),
            reason: reason.into(),
        };
        Ok(self
            .client
            .sessions
            .clone()
            .stop_session(req(r, self.client.timeout))
            .await?
            .into_inner())
    }

    /// Deletes the session (its recording is finished, its rigs released).
    pub async fn delete(self) -> Result<()> {
        self.delete_with_reason("").await
    }

    /// Deletes the session; an admin deleting another's session gives the owner `reason`.
    pub async fn delete_with_reason(self, reason: &str) -> Result<()> {
        let r = proto::DeleteSessionRequest {
            session_id: self.id.clone(),
            reason: reason.into(),
        };
        self.client
            .sessions
            .clone()
            .delete_session(req(r, self.client.wait_timeout))
            .await?;
        Ok(())
    }
}

/// What [`Session::steps_with`] streams.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct StepsOptions {
    /// Include x_n.
    pub include_state: bool,
    /// Include each rig's raw samples (live steps only).
    pub include_samples: bool,
    /// Start at this step: the recording from there, then live (the session must record).
    pub from_step: Option<u64>,
    /// At most this many live events per second (not with `from_step`).
    pub max_rate_hz: Option<f64>,
}

/// Signal builders.
pub mod signal {
    use super::proto::{self, signal::Kind};

    fn of(kind: Kind) -> proto::Signal {
        proto::Signal {
            kind: Some(kind),
            seed: 0,
        }
    }

    /// Paper Eq. 1-2: offset + amplitude sin(2π τ n / T).
    pub fn sine(amplitude_mpa: f64, offset_mpa: f64, period_s: f64) -> proto::Signal {
        of(Kind::Sine(proto::SineSignal {
            amplitude_mpa,
            offset_mpa,
            period_s,
        }))
    }

    /// i.i.d. U[low, high] from `seed`.
    pub fn uniform(low_mpa: f64, high_mpa: f64, seed: u64) -> proto::Signal {
        proto::Signal {
            seed,
            ..of(Kind::Uniform(proto::UniformSignal { low_mpa, high_mpa }))
        }
    }

    /// The logistic map, mapped to [low, high].
    pub fn logistic(a: f64, y0: f64, low_mpa: f64, high_mpa: f64) -> proto::Signal {
        of(Kind::Logistic(proto::LogisticSignal {
            a,
            y0,
            low_mpa,
            high_mpa,
        }))
    }

    /// An explicit sequence, MPa.
    pub fn sequence(values_mpa: Vec<f64>) -> proto::Signal {
        of(Kind::Sequence(proto::SequenceSignal { values_mpa }))
    }

    /// A constant pressure.
    pub fn constant(pressure_mpa: f64) -> proto::Signal {
        of(Kind::Constant(proto::ConstantSignal { pressure_mpa }))
    }
}

/// Phase builders.
pub mod phase {
    use super::proto;

    fn of(kind: proto::PhaseKind, steps: u64, signal: Option<proto::Signal>) -> proto::Phase {
        proto::Phase {
            kind: kind as i32,
            steps,
            signals: signal.into_iter().collect(),
            ..Default::default()
        }
    }

    /// Open loop, nothing collected.
    pub fn washout(signal: proto::Signal, steps: u64) -> proto::Phase {
        of(proto::PhaseKind::Washout, steps, Some(signal))
    }

    /// Open loop, teacher-forced rows collected (target: the next input).
    pub fn collect(signal: proto::Signal, steps: u64) -> proto::Phase {
        of(proto::PhaseKind::Collect, steps, Some(signal))
    }

    /// Fit the readout.
    pub fn train() -> proto::Phase {
        of(proto::PhaseKind::Train, 0, None)
    }

    /// Open loop with outputs.
    pub fn open(signal: proto::Signal, steps: u64) -> proto::Phase {
        of(proto::PhaseKind::Open, steps, Some(signal))
    }

    /// Closed loop.
    pub fn closed(steps: u64) -> proto::Phase {
        of(proto::PhaseKind::Closed, steps, None)
    }

    /// Closed loop compared with `signal` (the target cycle; it drives nothing), for
    /// FORCE learning ([`online`]) or an NMSE against a reference.
    pub fn closed_with(signal: proto::Signal, steps: u64) -> proto::Phase {
        of(proto::PhaseKind::Closed, steps, Some(signal))
    }

    /// Learns the readout online during an OPEN (RLS, LMS) or CLOSED (FORCE) phase; see
    /// [`rls`], [`lms`], [`force`] for the settings (every update is a new readout version).
    pub fn online(mut p: proto::Phase, online: proto::OnlineLearning) -> proto::Phase {
        p.online = Some(online);
        p
    }

    /// RLS with forgetting factor λ_f ∈ (0, 1] and P₀ = I/α (teacher forced: OPEN phases).
    pub fn rls(forgetting_factor: f64, alpha: f64) -> proto::OnlineLearning {
        proto::OnlineLearning {
            learner: proto::OnlineLearnerKind::Rls as i32,
            forgetting_factor: Some(forgetting_factor),
            alpha: Some(alpha),
            ..Default::default()
        }
    }

    /// FORCE (Sussillo & Abbott 2009): the RLS rule while the loop is closed on the
    /// readout's output (CLOSED phases).
    pub fn force(forgetting_factor: f64, alpha: f64) -> proto::OnlineLearning {
        proto::OnlineLearning {
            learner: proto::OnlineLearnerKind::Force as i32,
            ..rls(forgetting_factor, alpha)
        }
    }

    /// Normalised LMS with rate μ ∈ (0, 2) (OPEN phases).
    pub fn lms(learning_rate: f64) -> proto::OnlineLearning {
        proto::OnlineLearning {
            learner: proto::OnlineLearnerKind::Lms as i32,
            learning_rate: Some(learning_rate),
            ..Default::default()
        }
    }

    /// Reads the signal from index `offset` (continue a signal across phases).
    pub fn offset(mut p: proto::Phase, offset: u64) -> proto::Phase {
        p.signal_offset = offset;
        p
    }

    /// A constant load schedule.
    pub fn constant_load(load_n: f64) -> proto::LoadSchedule {
        proto::LoadSchedule {
            start_n: load_n,
            stop_n: load_n,
            step_n: 0.0,
            every_steps: 0,
        }
    }

    /// With a constant load.
    pub fn at_load(mut p: proto::Phase, load_n: f64) -> proto::Phase {
        p.load = Some(constant_load(load_n));
        p
    }

    /// With a load schedule of rig `rig` alone (the other rigs follow the phase's load):
    /// e.g. a sweep on one muscle of a pair.
    pub fn rig_load(mut p: proto::Phase, rig: &str, schedule: proto::LoadSchedule) -> proto::Phase {
        p.rig_loads.retain(|l| l.rig_id != rig);
        p.rig_loads.push(proto::RigLoad {
            rig_id: rig.to_string(),
            schedule: Some(schedule),
        });
        p
    }

    /// With a load ramp: start, +step every `every` steps, never past stop.
    pub fn ramp(mut p: proto::Phase, start_n: f64, stop_n: f64, step_n: f64, every: u64) -> proto::Phase {
        p.load = Some(proto::LoadSchedule {
            start_n,
            stop_n,
            step_n,
            every_steps: every,
        });
        p
    }

    /// With a label.
    pub fn label(mut p: proto::Phase, label: &str) -> proto::Phase {
        p.label = label.into();
        p
    }
}
