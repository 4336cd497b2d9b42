//! The tonic services: each handler validates its request at the edge, then calls the rig
//! hub, the session hub or the recording store; blocking work goes to `spawn_blocking`.

use std::pin::Pin;
use std::sync::Arc;

use tokio::sync::{broadcast, mpsc};
use tokio_stream::wrappers::ReceiverStream;
use tokio_stream::Stream;
use tokio_util::sync::CancellationToken;
use tonic::{Request, Response, Status};

use super::access::{self, Access, Visibility};
use super::analysis;
use super::auth::{self, AuditNote, Auth};
use super::convert;
use super::error::{ApiError, ApiResult};
use super::jobs::Jobs;
use super::limits::{caller_key, clip, Limits, PerCaller, RateLimiter};
use super::metrics::Metrics;
use super::recording::RecordingStore;
use super::rigs::RigHub;
use super::sessions::{SessionHub, SessionRequest};
use super::streams::{self, HeldStream};
use super::takeover::{self, EndOnTakeover, Takeovers};
use pamrc_core::reservoir::Readout;
use pamrc_core::session::{LoadSchedule, PhaseKind, PhaseSpec};
use pamrc_proto::v1::{self, analysis_server, readouts_server, recordings_server, rigs_server, sessions_server};
use pamrc_rig::{RigReset, StepCommand};

/// Metadata entry naming the client: a display label; it decides ownership only on a server
/// without keys (single-user mode), see [`auth`].
pub const CLIENT_HEADER: &str = "x-pamrc-client";
/// Client id when the header is absent.
pub const ANONYMOUS: &str = "anonymous";
/// Bytes per chunk of an exported recording.
pub const EXPORT_CHUNK: usize = 1 << 20;
/// Events buffered per server stream.
const STREAM_BUFFER: usize = 256;

/// The display label of a request (`x-pamrc-client`); identity is [`auth::principal`].
pub fn client_of<T>(req: &Request<T>) -> Result<String, Status> {
    match req.metadata().get(CLIENT_HEADER) {
        None => Ok(ANONYMOUS.to_string()),
        Some(v) => {
            let s = v
                .to_str()
                .map_err(|_| Status::invalid_argument(format!("{CLIENT_HEADER} must be ASCII text")))?;
            if s.is_empty() || s.len() > 128 {
                return Err(Status::invalid_argument(format!(
                    "{CLIENT_HEADER} must be 1 to 128 characters"
                )));
            }
            Ok(s.to_string())
        }
    }
}

async fn blocking<T: Send + 'static>(f: impl FnOnce() -> ApiResult<T> + Send + 'static) -> Result<T, Status> {
    tokio::task::spawn_blocking(f)
        .await
        .map_err(|e| Status::internal(format!("worker failed: {e}")))?
        .map_err(Status::from)
}

type BoxStream<T> = Pin<Box<dyn Stream<Item = Result<T, Status>> + Send + 'static>>;

/// The phases of a request for session `session`, converted and validated.
fn convert_phases(
    sessions: &SessionHub,
    session: &str,
    phases: &[v1::Phase],
) -> ApiResult<Vec<(PhaseSpec, Option<pamrc_core::reservoir::Lambda>)>> {
    let infos = sessions.rig_infos(session)?;
    phases
        .iter()
        .enumerate()
        .map(|(i, p)| convert::phase(p, i, &infos))
        .collect()
}

/// Shared state of every service.
#[derive(Clone)]
pub struct Api {
    /// Rigs.
    pub rigs: Arc<RigHub>,
    /// Sessions.
    pub sessions: Arc<SessionHub>,
    /// Recordings.
    pub store: RecordingStore,
    /// Cancelled when the server begins to shut down: every telemetry stream then ends.
    pub shutdown: CancellationToken,
    /// Counters of `/metrics`.
    pub metrics: Arc<Metrics>,
    /// Keys and modes.
    pub auth: Arc<Auth>,
    /// Who may see which recording and readout.
    pub access: Arc<Access>,
    /// Admin takeovers of sessions, announced to their streams.
    pub takeovers: Arc<Takeovers>,
    /// The cost limits.
    pub limits: Arc<Limits>,
    /// Request rate per caller.
    pub rate: Arc<RateLimiter>,
    /// The pool of long work.
    pub jobs: Arc<Jobs>,
    /// Open streams per caller.
    pub streams: Arc<PerCaller>,
    /// The experiment queue.
    pub queue: super::queue::QueueHandle,
}

#[tonic::async_trait]
impl rigs_server::Rigs for Api {
    async fn list_rigs(&self, _req: Request<v1::ListRigsRequest>) -> Result<Response<v1::ListRigsResponse>, Status> {
        self.admit(&_req)?;
        Ok(Response::new(v1::ListRigsResponse { rigs: self.rigs.list() }))
    }

    type WatchRigsStream = ReceiverStream<Result<v1::RigChange, Status>>;

    async fn watch_rigs(&self, _req: Request<v1::WatchRigsRequest>) -> Result<Response<Self::WatchRigsStream>, Status> {
        self.admit(&_req)?;
        let held = self.streams.take(&caller_key(&_req), "open streams")?;
        let (tx, rx) = mpsc::channel(STREAM_BUFFER);
        let changes = self.rigs.watch();
        for rig in self.rigs.list() {
            let _ = tx.try_send(Ok(v1::RigChange {
                kind: v1::RigChangeKind::Present as i32,
                rig: Some(rig),
                reason: String::new(),
            }));
        }
        streams::forward(
            changes,
            tx,
            self.shutdown.clone(),
            None,
            Some(held),
            (self.metrics.clone(), "WatchRigs"),
            |c, _| Some(c),
        );
        Ok(Response::new(ReceiverStream::new(rx)))
    }

    type StreamSamplesStream = ReceiverStream<Result<v1::RigSamples, Status>>;

    async fn stream_samples(
        &self,
        req: Request<v1::StreamSamplesRequest>,
    ) -> Result<Response<Self::StreamSamplesStream>, Status> {
        self.admit(&req)?;
        let mut held = Some(self.streams.take(&caller_key(&req), "open streams")?);
        let ids = if req.get_ref().rig_ids.is_empty() {
            self.rigs.ids()
        } else {
            req.get_ref().rig_ids.clone()
        };
        let min = super::streams::min_interval(req.get_ref().max_rate_hz)?;
        let (tx, rx) = mpsc::channel(STREAM_BUFFER);
        for id in ids {
            let sub = self.rigs.samples(&id)?;
            let mut rate = super::streams::Decimator::new(min);
            streams::forward(
                sub,
                tx.clone(),
                self.shutdown.clone(),
                None,
                held.take(),
                (self.metrics.clone(), "StreamSamples"),
                move |s: Arc<super::rigs::TimedSamples>, skipped| {
                    let decimated = rate.admit()?;
                    Some(v1::RigSamples {
                        rig_id: id.clone(),
                        samples: Some(s.samples.clone()),
                        skipped,
                        server_time_unix_ns: s.server_time_unix_ns,
                        decimated,
                    })
                },
            );
        }
        Ok(Response::new(ReceiverStream::new(rx)))
    }

    async fn set_load(&self, req: Request<v1::SetLoadRequest>) -> Result<Response<v1::SetLoadResponse>, Status> {
        self.admit(&req)?;
        auth::layer::note(&req, [&req.get_ref().rig_id]);
        let client = self.acting_on_grant(&req, &req.get_ref().rig_id)?.name;
        let r = req.into_inner();
        match self.rigs.set_load(&r.rig_id, &client, r.load_n)? {
            Some(session) => {
                // This rig alone: the session's other rigs keep their loads.
                let from = self
                    .sessions
                    .set_rig_load(&session, &client, &r.rig_id, LoadSchedule::constant(r.load_n))
                    .await?;
                Ok(Response::new(v1::SetLoadResponse { from_seq: from }))
            }
            None => Ok(Response::new(v1::SetLoadResponse {
                from_seq: self.rigs.next_seq(&r.rig_id),
            })),
        }
    }

    async fn acquire_rig(&self, req: Request<v1::AcquireRigRequest>) -> Result<Response<v1::RigGrant>, Status> {
        self.admit(&req)?;
        auth::layer::note(&req, [&req.get_ref().rig_id]);
        let client = self.acting_as_self(&req)?.name;
        let r = req.into_inner();
        Ok(Response::new(self.rigs.acquire(&r.rig_id, &client, r.ttl_ms)?))
    }

    async fn renew_rig(&self, req: Request<v1::RenewRigRequest>) -> Result<Response<v1::RigGrant>, Status> {
        self.admit(&req)?;
        auth::layer::note(&req, [&req.get_ref().rig_id]);
        let client = self.acting_on_grant(&req, &req.get_ref().rig_id)?.name;
        let r = req.into_inner();
        Ok(Response::new(self.rigs.renew(&r.rig_id, &client, r.ttl_ms)?))
    }

    async fn release_rig(
        &self,
        req: Request<v1::ReleaseRigRequest>,
    ) -> Result<Response<v1::ReleaseRigResponse>, Status> {
        self.admit(&req)?;
        auth::layer::note(&req, [&req.get_ref().rig_id]);
        let acting = self.acting_on_grant(&req, &req.get_ref().rig_id)?;
        let r = req.into_inner();
        let reason = match &acting.takeover_of {
            Some(holder) => format!(
                "the grant of rig {} held by `{holder}` was force-released by admin `{}` ({})",
                r.rig_id,
                acting.principal.name(),
                if r.reason.is_empty() {
                    "no reason given".to_string()
                } else {
                    format!("reason: {}", r.reason)
                }
            ),
            None => String::new(),
        };
        let rigs = self.rigs.clone();
        let client = acting.name;
        blocking(move || rigs.release_why(&r.rig_id, &client, reason)).await?;
        Ok(Response::new(v1::ReleaseRigResponse {}))
    }

    async fn reset_rig(&self, req: Request<v1::ResetRigRequest>) -> Result<Response<v1::ResetRigResponse>, Status> {
        self.admit(&req)?;
        let caller = caller_key(&req);
        auth::layer::note(&req, [&req.get_ref().rig_id]);
        let client = self.acting_as_self(&req)?.name;
        let r = req.into_inner();
        for (name, v) in [("tau_s", r.tau_s), ("load_n", r.load_n)] {
            if let Some(v) = v {
                if !v.is_finite() || v <= 0.0 {
                    return Err(Status::invalid_argument(format!(
                        "{name} must be a finite number > 0, got {v}"
                    )));
                }
            }
        }
        let rigs = self.rigs.clone();
        let d = self
            .jobs
            .run(&caller, "rig reset", move |_| {
                rigs.reset(
                    &r.rig_id,
                    &client,
                    RigReset {
                        seed: r.seed,
                        tau_s: r.tau_s,
                        load_n: r.load_n,
                    },
                )
            })
            .await?;
        Ok(Response::new(v1::ResetRigResponse {
            info: Some(v1::RigInfo::from(&d)),
        }))
    }

    async fn step_rig(&self, req: Request<v1::StepRigRequest>) -> Result<Response<v1::StepRigResponse>, Status> {
        self.admit(&req)?;
        auth::layer::note(&req, [&req.get_ref().rig_id]);
        let client = self.acting_as_self(&req)?.name;
        let r = req.into_inner();
        if !r.pressure_mpa.is_finite() {
            return Err(Status::invalid_argument(format!(
                "pressure_mpa must be finite, got {}",
                r.pressure_mpa
            )));
        }
        if let Some(l) = r.load_n {
            if !l.is_finite() {
                return Err(Status::invalid_argument(format!("load_n must be finite, got {l}")));
            }
        }
        let rigs = self.rigs.clone();
        let s = blocking(move || {
            rigs.step(
                &r.rig_id,
                &client,
                StepCommand {
                    pressure_mpa: r.pressure_mpa,
                    load_n: r.load_n,
                },
            )
        })
        .await?;
        Ok(Response::new(v1::StepRigResponse {
            samples: Some(pamrc_rig::wire::samples_to_proto(&s)),
        }))
    }
}

impl Api {
    /// `StreamSteps` with `from_step`: the recording from there, then live.
    fn replay_steps(
        &self,
        r: &v1::StreamStepsRequest,
        from: u64,
        live: broadcast::Receiver<Arc<v1::StepEvent>>,
        tx: mpsc::Sender<Result<v1::StepEvent, Status>>,
    ) -> Result<(), Status> {
        if r.max_rate_hz.is_some_and(|h| h != 0.0) {
            return Err(Status::invalid_argument(
                "from_step streams every step without a gap: leave max_rate_hz out",
            ));
        }
        let info = self.sessions.info(&r.session_id)?;
        if info.recording_id.is_empty() {
            return Err(Status::failed_precondition(format!(
                "session {} does not record, so its past steps cannot be replayed: create it with record = true, or leave from_step out for the live steps",
                r.session_id
            )));
        }
        super::streams::replay_then_live(
            self.store.clone(),
            info.recording_id,
            from,
            info.steps,
            super::streams::StepFields {
                include_state: r.include_state,
                include_samples: r.include_samples,
            },
            live,
            tx,
            self.shutdown.clone(),
            self.metrics.clone(),
        );
        Ok(())
    }

    /// The phases of a request, converted on the job pool: generating the signals is bounded by the request's
    /// admission (max_signal_work) but may take a second.
    pub(crate) async fn phases_off_executor(
        &self,
        caller: &str,
        session: &str,
        phases: Vec<v1::Phase>,
    ) -> ApiResult<Vec<(PhaseSpec, Option<pamrc_core::reservoir::Lambda>)>> {
        let sessions = self.sessions.clone();
        let session = session.to_string();
        self.jobs
            .run(caller, "signal generation", move |_| {
                convert_phases(&sessions, &session, &phases)
            })
            .await
    }

    /// Creates a session of `client` (as `Sessions.CreateSession` does).
    pub(crate) async fn create(&self, client: String, r: &v1::CreateSessionRequest) -> Result<v1::SessionInfo, Status> {
        let visibility = Visibility::from_proto(r.visibility)?;
        let req = SessionRequest::from_proto(r)?;
        let sessions = self.sessions.clone();
        let info = if req.reset.is_some() {
            // Resetting the rigs integrates their settling run: long work.
            let caller = client.clone();
            self.jobs
                .run(&caller, "session start (rig reset)", move |_| {
                    sessions.create(&client, req)
                })
                .await?
        } else {
            blocking(move || sessions.create(&client, req)).await?
        };
        self.access.set_readout(&info.session_id, visibility);
        if !info.recording_id.is_empty() && visibility != Visibility::Private {
            self.access
                .set_recording(&info.recording_id, visibility, &info.owner)
                .await?;
        }
        Ok(info)
    }
}

#[tonic::async_trait]
impl sessions_server::Sessions for Api {
    async fn create_session(
        &self,
        req: Request<v1::CreateSessionRequest>,
    ) -> Result<Response<v1::SessionInfo>, Status> {
        self.admit(&req)?;
        let note = AuditNote::of(&req);
        note.add(&req.get_ref().rig_ids);
        let client = self.acting_as_self(&req)?.name;
        let info = self.create(client, req.get_ref()).await?;
        note.add([&info.session_id, &info.recording_id]);
        Ok(Response::new(info))
    }

    async fn get_session(&self, req: Request<v1::GetSessionRequest>) -> Result<Response<v1::SessionInfo>, Status> {
        self.admit(&req)?;
        Ok(Response::new(self.sessions.info(&req.get_ref().session_id)?))
    }

    async fn list_sessions(
        &self,
        _req: Request<v1::ListSessionsRequest>,
    ) -> Result<Response<v1::ListSessionsResponse>, Status> {
        self.admit(&_req)?;
        Ok(Response::new(v1::ListSessionsResponse {
            sessions: self.sessions.list(),
        }))
    }

    async fn run(&self, req: Request<v1::RunRequest>) -> Result<Response<v1::RunResponse>, Status> {
        self.admit(&req)?;
        let caller = caller_key(&req);
        auth::layer::note(&req, [&req.get_ref().session_id]);
        let client = self.acting_on_session(&req, &req.get_ref().session_id)?.name;
        let r = req.into_inner();
        let phases = self
            .phases_off_executor(&caller, &r.session_id, r.phases.clone())
            .await?;
        let (first, results) = self.sessions.run(&r.session_id, &client, phases, r.wait).await?;
        Ok(Response::new(v1::RunResponse {
            first_step: first,
            session: Some(self.sessions.info(&r.session_id)?),
            results,
        }))
    }

    async fn train(&self, req: Request<v1::TrainRequest>) -> Result<Response<v1::TrainResponse>, Status> {
        self.admit(&req)?;
        auth::layer::note(&req, [&req.get_ref().session_id]);
        let client = self.acting_on_session(&req, &req.get_ref().session_id)?.name;
        let r = req.into_inner();
        let lambda = r.ridge.as_ref().map(|x| convert::ridge(Some(x))).transpose()?;
        let phase = PhaseSpec::new(PhaseKind::Train, 0, "train");
        let (_, results) = self
            .sessions
            .run(&r.session_id, &client, vec![(phase, lambda)], true)
            .await?;
        let train = results
            .into_iter()
            .find_map(|p| p.train)
            .ok_or_else(|| Status::internal("training returned no result"))?;
        Ok(Response::new(train))
    }

    async fn set_mode(&self, req: Request<v1::SetModeRequest>) -> Result<Response<v1::SetModeResponse>, Status> {
        self.admit(&req)?;
        auth::layer::note(&req, [&req.get_ref().session_id]);
        let client = self.acting_on_session(&req, &req.get_ref().session_id)?.name;
        let r = req.into_inner();
        Ok(Response::new(v1::SetModeResponse {
            from_step: self.sessions.set_mode(&r.session_id, &client, r.closed).await?,
        }))
    }

    async fn set_session_load(
        &self,
        req: Request<v1::SetSessionLoadRequest>,
    ) -> Result<Response<v1::SetSessionLoadResponse>, Status> {
        self.admit(&req)?;
        auth::layer::note(&req, [&req.get_ref().session_id]);
        let client = self.acting_on_session(&req, &req.get_ref().session_id)?.name;
        let r = req.into_inner();
        let infos = self.sessions.rig_infos(&r.session_id)?;
        if !r.rig_loads.is_empty() {
            if r.load.is_some() {
                return Err(Status::invalid_argument(
                    "give either load (every rig) or rig_loads (single rigs), not both",
                ));
            }
            let loads = convert::rig_loads(&r.rig_loads, &infos)?;
            return Ok(Response::new(v1::SetSessionLoadResponse {
                from_step: self.sessions.set_loads(&r.session_id, &client, loads).await?,
            }));
        }
        let limits = pamrc_core::session::RigLimits::of(&infos).load_n;
        let schedule = match r.load {
            Some(v1::set_session_load_request::Load::LoadN(l)) => convert::load_schedule(
                &v1::LoadSchedule {
                    start_n: l,
                    ..Default::default()
                },
                limits,
            )?,
            Some(v1::set_session_load_request::Load::Schedule(s)) => convert::load_schedule(&s, limits)?,
            None => {
                return Err(Status::invalid_argument(
                    "set load_n or schedule (every rig), or rig_loads (single rigs)",
                ))
            }
        };
        Ok(Response::new(v1::SetSessionLoadResponse {
            from_step: self.sessions.set_load(&r.session_id, &client, schedule).await?,
        }))
    }

    type StreamStepsStream = BoxStream<v1::StepEvent>;

    async fn stream_steps(
        &self,
        req: Request<v1::StreamStepsRequest>,
    ) -> Result<Response<Self::StreamStepsStream>, Status> {
        self.admit(&req)?;
        let held = self.streams.take(&caller_key(&req), "open streams")?;
        let r = req.into_inner();
        let (sub, ended) = self.sessions.subscribe_with_end(&r.session_id)?;
        let takeover = self.takeovers.watch(&r.session_id);
        let (tx, rx) = mpsc::channel(STREAM_BUFFER);
        if let Some(from) = r.from_step {
            self.replay_steps(&r, from, sub, tx)?;
            return Ok(Response::new(Box::pin(EndOnTakeover::new(
                HeldStream::new(ReceiverStream::new(rx), held),
                takeover,
            ))));
        }
        let mut rate = super::streams::Decimator::new(super::streams::min_interval(r.max_rate_hz)?);
        streams::forward(
            sub,
            tx,
            self.shutdown.clone(),
            Some(ended),
            Some(held),
            (self.metrics.clone(), "StreamSteps"),
            move |e: Arc<v1::StepEvent>, skipped| {
                let decimated = rate.admit()?;
                let mut e = (*e).clone();
                e.decimated = decimated;
                if !r.include_state {
                    e.state.clear();
                }
                if !r.include_samples {
                    e.samples.clear();
                }
                e.skipped = skipped;
                Some(e)
            },
        );
        Ok(Response::new(Box::pin(EndOnTakeover::new(
            ReceiverStream::new(rx),
            takeover,
        ))))
    }

    type WatchSessionsStream = ReceiverStream<Result<v1::SessionChange, Status>>;

    async fn watch_sessions(
        &self,
        req: Request<v1::WatchSessionsRequest>,
    ) -> Result<Response<Self::WatchSessionsStream>, Status> {
        self.admit(&req)?;
        let held = self.streams.take(&caller_key(&req), "open streams")?;
        let (tx, rx) = mpsc::channel(STREAM_BUFFER);
        // Subscribed before the snapshot: a change in between shows twice, never not at all.
        let changes = self.sessions.watch();
        for info in self.sessions.list() {
            let _ = tx.try_send(Ok(super::sessions::changes::change(
                v1::SessionChangeKind::Present,
                info,
                None,
                String::new(),
            )));
        }
        streams::forward(
            changes,
            tx,
            self.shutdown.clone(),
            None,
            Some(held),
            (self.metrics.clone(), "WatchSessions"),
            |c, _| Some(c),
        );
        Ok(Response::new(ReceiverStream::new(rx)))
    }

    type RunProtocolStream = BoxStream<v1::ProtocolEvent>;

    async fn run_protocol(
        &self,
        req: Request<v1::RunProtocolRequest>,
    ) -> Result<Response<Self::RunProtocolStream>, Status> {
        self.admit(&req)?;
        let caller = caller_key(&req);
        let held = self.streams.take(&caller, "open streams")?;
        let note = AuditNote::of(&req);
        note.add([&req.get_ref().session_id]);
        let client = self.acting_on_session(&req, &req.get_ref().session_id)?.name;
        let r = req.into_inner();
        if r.phases.is_empty() {
            return Err(Status::invalid_argument("the protocol has no phases: add at least one"));
        }
        let session = if r.session_id.is_empty() {
            let create = r
                .session
                .clone()
                .ok_or_else(|| Status::invalid_argument("give session (settings of a new session) or session_id"))?;
            self.create(client.clone(), &create).await?.session_id
        } else {
            r.session_id.clone()
        };
        note.add([&session]);
        let phases = match self.phases_off_executor(&caller, &session, r.phases.clone()).await {
            Ok(p) => p,
            Err(e) => {
                if r.session_id.is_empty() {
                    let sessions = self.sessions.clone();
                    let (s, c) = (session.clone(), client.clone());
                    let _ = blocking(move || sessions.delete(&s, &c)).await;
                }
                return Err(e.into());
            }
        };
        let (tx, rx) = mpsc::channel(super::sessions::PROTOCOL_BUFFER);
        let takeover = self.takeovers.watch(&session);
        self.sessions
            .run_protocol(&session, &client, phases, tx, r.stream_steps, r.include_state)
            .await?;
        let stream = ReceiverStream::new(rx);
        let mapped = tokio_stream::StreamExt::map(stream, |e| e.map_err(Status::from));
        Ok(Response::new(Box::pin(EndOnTakeover::new(
            HeldStream::new(mapped, held),
            takeover,
        ))))
    }

    async fn stop_session(&self, req: Request<v1::StopSessionRequest>) -> Result<Response<v1::SessionInfo>, Status> {
        self.admit(&req)?;
        auth::layer::note(&req, [&req.get_ref().session_id]);
        let acting = self.acting_on_session(&req, &req.get_ref().session_id)?;
        self.announce_takeover(&acting, &req.get_ref().session_id, "stopped", &req.get_ref().reason);
        let client = acting.name;
        Ok(Response::new(
            self.sessions.stop(&req.get_ref().session_id, &client).await?,
        ))
    }

    async fn delete_session(
        &self,
        req: Request<v1::DeleteSessionRequest>,
    ) -> Result<Response<v1::DeleteSessionResponse>, Status> {
        self.admit(&req)?;
        auth::layer::note(&req, [&req.get_ref().session_id]);
        let acting = self.acting_on_session(&req, &req.get_ref().session_id)?;
        self.announce_takeover(&acting, &req.get_ref().session_id, "deleted", &req.get_ref().reason);
        let client = acting.name;
        let id = req.into_inner().session_id;
        let sessions = self.sessions.clone();
        let deleted = id.clone();
        blocking(move || sessions.delete(&id, &client)).await?;
        self.takeovers.forget(&deleted);
        self.access.forget_session(&deleted);
        Ok(Response::new(v1::DeleteSessionResponse {}))
    }
}

/// The JSON document of a session's readout.
#[derive(serde::Serialize, serde::Deserialize)]
struct ReadoutDoc {
    format: String,
    /// The principal that owns the readout (the session's owner).
    #[serde(default)]
    owner: String,
    readout: Readout,
    rigs: Vec<String>,
    sensors: Vec<String>,
    /// Each rig's sensors, when some rig's differ from `sensors` (per-rig settings).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    rig_sensors: Vec<Vec<String>>,
    subsamples: usize,
    clamp_mpa: [f64; 2],
}

/// Each rig's sensors of a session whose rigs do not all use the session's sensors; empty
/// when they all do.
fn rig_sensors_of(info: &v1::SessionInfo) -> Vec<Vec<String>> {
    if info.rig_settings.iter().all(|r| r.sensors == info.sensors) {
        Vec::new()
    } else {
        info.rig_settings.iter().map(|r| r.sensors.clone()).collect()
    }
}

/// Format tag of readout documents.
const READOUT_FORMAT: &str = "pamrc.readout.v1";

/// The readout of a `PutReadout` document for a session on `sensors`, validated.
pub fn readout_from_json(json: &str, sensors: &[String]) -> ApiResult<Readout> {
    readout_for_rigs(json, sensors, &[])
}

/// The readout of a `PutReadout` document for a session on `sensors` whose rigs use
/// `rig_sensors` each (empty: every rig the session's `sensors`), validated.
pub fn readout_for_rigs(json: &str, sensors: &[String], rig_sensors: &[Vec<String>]) -> ApiResult<Readout> {
    let doc: ReadoutDoc = serde_json::from_str(json).map_err(|e| {
        ApiError::InvalidArgument(format!(
            "the readout document is not valid JSON of {READOUT_FORMAT}: {e}"
        ))
    })?;
    if doc.format != READOUT_FORMAT {
        return Err(ApiError::InvalidArgument(format!(
            "readout format `{}` is not {READOUT_FORMAT}",
            clip(&doc.format)
        )));
    }
    if doc.sensors != sensors {
        return Err(ApiError::InvalidArgument(format!(
            "the readout was trained on sensors {} but the session uses {:?}",
            clip(&format!("{:?}", doc.sensors)),
            sensors
        )));
    }
    if doc.rig_sensors != rig_sensors {
        return Err(ApiError::InvalidArgument(format!(
            "the readout was trained on per-rig sensors {} but the session's rigs use {:?}",
            clip(&format!("{:?}", doc.rig_sensors)),
            rig_sensors
        )));
    }
    let ro = Readout::from_weights(doc.readout.dim, doc.readout.weights.clone(), doc.readout.bias.clone())?;
    Ok(Readout {
        lambda: doc.readout.lambda,
        n_train: doc.readout.n_train,
        ..ro
    })
}

#[tonic::async_trait]
impl readouts_server::Readouts for Api {
    async fn get_readout(&self, req: Request<v1::GetReadoutRequest>) -> Result<Response<v1::ReadoutDocument>, Status> {
        self.admit(&req)?;
        let p = auth::principal(&req)?;
        let id = req.into_inner().session_id;
        let info = self.sessions.info(&id)?;
        let visibility = self.access.readout(&id);
        if !access::may_see(&p, &info.owner, visibility) {
            return Err(access::private_to(&format!("the readout of session {id}"), &info.owner, &p).into());
        }
        let infos = self.sessions.rig_infos(&id)?;
        let readout = self.sessions.readout(&id).await?.ok_or_else(|| {
            Status::failed_precondition(format!("session {id} has no readout yet: collect and train first"))
        })?;
        let doc = ReadoutDoc {
            format: READOUT_FORMAT.into(),
            owner: info.owner.clone(),
            rigs: info.rig_ids.clone(),
            sensors: info.sensors.clone(),
            rig_sensors: rig_sensors_of(&info),
            subsamples: infos.first().map_or(0, |i| i.subsamples),
            clamp_mpa: [info.clamp_min_mpa, info.clamp_max_mpa],
            readout: readout.clone(),
        };
        let json = serde_json::to_string_pretty(&doc).map_err(|e| Status::internal(e.to_string()))?;
        Ok(Response::new(v1::ReadoutDocument {
            json,
            state_dim: readout.dim as u32,
            outputs: readout.outputs as u32,
            lambda: readout.lambda,
            owner: info.owner,
            visibility: visibility.to_proto() as i32,
        }))
    }

    async fn put_readout(&self, req: Request<v1::PutReadoutRequest>) -> Result<Response<v1::ReadoutDocument>, Status> {
        self.admit(&req)?;
        auth::layer::note(&req, [&req.get_ref().session_id]);
        let client = self.acting_on_session(&req, &req.get_ref().session_id)?.name;
        // Ownership before the document is parsed: someone else's session is refused as
        // such, whatever the document holds.
        self.check_owner(&req.get_ref().session_id, &client)?;
        let r = req.into_inner();
        let info = self.sessions.info(&r.session_id)?;
        let ro = readout_for_rigs(&r.json, &info.sensors, &rig_sensors_of(&info))?;
        self.sessions.put_readout(&r.session_id, &client, ro.clone()).await?;
        Ok(Response::new(v1::ReadoutDocument {
            json: r.json,
            state_dim: ro.dim as u32,
            outputs: ro.outputs as u32,
            lambda: ro.lambda,
            owner: info.owner,
            visibility: self.access.readout(&r.session_id).to_proto() as i32,
        }))
    }

    async fn set_readout_visibility(
        &self,
        req: Request<v1::SetReadoutVisibilityRequest>,
    ) -> Result<Response<v1::SetReadoutVisibilityResponse>, Status> {
        auth::layer::note(&req, [&req.get_ref().session_id]);
        let client = self.acting_on_session(&req, &req.get_ref().session_id)?.name;
        let r = req.into_inner();
        let v = Visibility::from_proto(r.visibility)?;
        self.check_owner(&r.session_id, &client)?;
        self.access.set_readout(&r.session_id, v);
        Ok(Response::new(v1::SetReadoutVisibilityResponse {
            visibility: v.to_proto() as i32,
        }))
    }
}

#[tonic::async_trait]
impl analysis_server::Analysis for Api {
    async fn compute_ipc(&self, req: Request<v1::IpcRequest>) -> Result<Response<v1::IpcResponse>, Status> {
        self.admit(&req)?;
        let caller = caller_key(&req);
        if let Some(v1::ipc_request::Source::RecordingId(id)) = &req.get_ref().source {
            self.readable_recording(&req, id).await?;
        }
        let r = req.into_inner();
        let store = self.store.clone();
        let limits = self.limits.clone();
        Ok(Response::new(
            self.jobs
                .run(&caller, "IPC", move |cancel| {
                    analysis::ipc_bounded(&store, &limits, &r, cancel)
                })
                .await?,
        ))
    }

    async fn bifurcation(
        &self,
        req: Request<v1::BifurcationRequest>,
    ) -> Result<Response<v1::BifurcationResponse>, Status> {
        self.admit(&req)?;
        let caller = caller_key(&req);
        self.readable_recording(&req, &req.get_ref().recording_id).await?;
        let r = req.into_inner();
        let store = self.store.clone();
        let limits = self.limits.clone();
        Ok(Response::new(
            self.jobs
                .run(&caller, "bifurcation analysis", move |cancel| {
                    analysis::bifurcation_bounded(&store, &limits, &r, cancel)
                })
                .await?,
        ))
    }
}

#[tonic::async_trait]
impl recordings_server::Recordings for Api {
    async fn list_recordings(
        &self,
        req: Request<v1::ListRecordingsRequest>,
    ) -> Result<Response<v1::ListRecordingsResponse>, Status> {
        self.admit(&req)?;
        let p = auth::principal(&req)?;
        let store = self.store.clone();
        let mut recordings = blocking(move || store.list()).await?;
        recordings.retain_mut(|info| self.access.check_recording(&p, info).is_ok());
        Ok(Response::new(v1::ListRecordingsResponse { recordings }))
    }

    async fn describe_recording(
        &self,
        req: Request<v1::DescribeRecordingRequest>,
    ) -> Result<Response<v1::RecordingInfo>, Status> {
        self.admit(&req)?;
        let id = req.get_ref().recording_id.clone();
        Ok(Response::new(self.readable_recording(&req, &id).await?))
    }

    type ExportRecordingStream = ReceiverStream<Result<v1::RecordingChunk, Status>>;

    async fn export_recording(
        &self,
        req: Request<v1::ExportRecordingRequest>,
    ) -> Result<Response<Self::ExportRecordingStream>, Status> {
        self.admit(&req)?;
        let caller = caller_key(&req);
        let held = self.streams.take(&caller, "open streams")?;
        self.readable_recording(&req, &req.get_ref().recording_id).await?;
        let store = self.store.clone();
        let id = req.into_inner().recording_id;
        // The merged file is written to a temporary file of the data directory on the job
        // pool (memory independent of the recording's length), then streamed from it.
        let file = self
            .jobs
            .run(&caller, "recording export", move |cancel| {
                store.export_to_file(&id, cancel)
            })
            .await?;
        let (tx, rx) = mpsc::channel(4);
        tokio::task::spawn_blocking(move || {
            let _held = held;
            super::recording::stream_file(file, EXPORT_CHUNK, |msg| {
                tx.blocking_send(msg.map_err(Status::from)).is_ok()
            });
        });
        Ok(Response::new(ReceiverStream::new(rx)))
    }

    async fn set_recording_visibility(
        &self,
        req: Request<v1::SetRecordingVisibilityRequest>,
    ) -> Result<Response<v1::RecordingInfo>, Status> {
        auth::layer::note(&req, [&req.get_ref().recording_id]);
        let p = auth::principal(&req)?;
        let r = req.into_inner();
        let v = Visibility::from_proto(r.visibility)?;
        let store = self.store.clone();
        let id = r.recording_id.clone();
        let mut info = blocking(move || store.describe(&id)).await?;
        let mine = info.owner == p.name() || (info.owner.is_empty() && p.sees_everything());
        if !mine && !p.overrides_owners() {
            return Err(ApiError::PermissionDenied(format!(
                "recording {} belongs to `{}`, not {}: only its owner (or an admin) shares it",
                r.recording_id,
                info.owner,
                p.describe()
            ))
            .into());
        }
        self.access.set_recording(&r.recording_id, v, p.name()).await?;
        info.visibility = v.to_proto() as i32;
        Ok(Response::new(info))
    }

    async fn delete_recording(
        &self,
        req: Request<v1::DeleteRecordingRequest>,
    ) -> Result<Response<v1::DeleteRecordingResponse>, Status> {
        self.admit(&req)?;
        auth::layer::note(&req, [&req.get_ref().recording_id]);
        let client = auth::principal(&req)?.name().to_string();
        let admin = super::limits::is_admin(&req);
        let id = req.into_inner().recording_id;
        if self.sessions.records_into(&id) {
            return Err(Status::failed_precondition(format!(
                "recording {id} is being written by its session; delete the session first (Sessions.DeleteSession)"
            )));
        }
        let store = self.store.clone();
        blocking(move || store.delete(&id, &client, admin)).await?;
        Ok(Response::new(v1::DeleteRecordingResponse {}))
    }
}

impl Api {
    /// Recording `id`, if `req`'s principal may read it.
    async fn readable_recording<T>(&self, req: &Request<T>, id: &str) -> Result<v1::RecordingInfo, Status> {
        let p = auth::principal(req)?;
        let store = self.store.clone();
        let rid = id.to_string();
        let mut info = blocking(move || store.describe(&rid)).await?;
        self.access.check_recording(&p, &mut info)?;
        Ok(info)
    }

    /// PERMISSION_DENIED unless session `id` is `client`'s (NOT_FOUND if there is none).
    fn check_owner(&self, id: &str, client: &str) -> Result<(), Status> {
        let owner = self.sessions.info(id)?.owner;
        if owner != client {
            return Err(Status::permission_denied(format!(
                "session {id} belongs to {owner}, not {client}"
            )));
        }
        Ok(())
    }

    /// Tells the streams of session `id` that an admin took it over (no-op otherwise).
    fn announce_takeover(&self, acting: &super::acting::Acting, id: &str, action: &str, reason: &str) {
        if let Some(owner) = &acting.takeover_of {
            let m = takeover::message(id, owner, acting.principal.name(), action, reason);
            tracing::warn!("{m}");
            self.takeovers.announce(id, m);
        }
    }
}
