//! The tonic services: each handler validates its request at the edge, then calls the rig
//! hub, the session hub or the recording store; blocking work goes to `spawn_blocking`.

use std::pin::Pin;
use std::sync::Arc;

use tokio::sync::{broadcast, mpsc};
use tokio_stream::wrappers::ReceiverStream;
use tokio_stream::Stream;
use tokio_util::sync::CancellationToken;
use tonic::{Request, Response, Status};

use super::analysis;
use super::convert;
use super::error::{ApiError, ApiResult};
use super::metrics::Metrics;
use super::recording::RecordingStore;
use super::rigs::RigHub;
use super::sessions::{SessionHub, SessionRequest};
use pamrc_core::reservoir::Readout;
use pamrc_core::session::{LoadSchedule, PhaseKind, PhaseSpec};
use pamrc_proto::v1::{self, analysis_server, readouts_server, recordings_server, rigs_server, sessions_server};
use pamrc_rig::{RigReset, StepCommand};

/// Metadata entry naming the client.
pub const CLIENT_HEADER: &str = "x-pamrc-client";
/// Client id when the header is absent.
pub const ANONYMOUS: &str = "anonymous";
/// Bytes per chunk of an exported recording.
pub const EXPORT_CHUNK: usize = 1 << 20;
/// Events buffered per server stream.
const STREAM_BUFFER: usize = 256;
/// How long a stream's closing UNAVAILABLE may wait for room in its buffer at shutdown.
const STREAM_FAREWELL: std::time::Duration = std::time::Duration::from_secs(1);

/// The client id of a request.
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
}

/// Forwards a broadcast receiver into a bounded channel until either side ends or the
/// server shuts down (the client then gets UNAVAILABLE); `map` gets the number of events
/// skipped since the previous one. `stream` names the stream in `/metrics` (open streams,
/// skipped events).
fn forward<T: Clone + Send + 'static, U: Send + 'static>(
    mut rx: broadcast::Receiver<T>,
    tx: mpsc::Sender<Result<U, Status>>,
    shutdown: CancellationToken,
    (metrics, stream): (Arc<Metrics>, &'static str),
    mut map: impl FnMut(T, u64) -> Option<U> + Send + 'static,
) {
    tokio::spawn(async move {
        let _open = metrics.open_stream(stream);
        let mut skipped = 0u64;
        loop {
            let next = tokio::select! {
                next = rx.recv() => next,
                () = shutdown.cancelled() => {
                    // Behind the events already queued; a client that reads nothing more
                    // does not hold the shutdown up.
                    let farewell = tx.send(Err(Status::unavailable("the server is shutting down")));
                    let _ = tokio::time::timeout(STREAM_FAREWELL, farewell).await;
                    break;
                }
            };
            match next {
                Ok(item) => {
                    if let Some(out) = map(item, skipped) {
                        if tx.send(Ok(out)).await.is_err() {
                            break;
                        }
                        skipped = 0;
                    }
                }
                Err(broadcast::error::RecvError::Lagged(n)) => {
                    skipped += n;
                    metrics.skipped(stream, n);
                }
                Err(broadcast::error::RecvError::Closed) => break,
            }
        }
    });
}

#[tonic::async_trait]
impl rigs_server::Rigs for Api {
    async fn list_rigs(&self, _req: Request<v1::ListRigsRequest>) -> Result<Response<v1::ListRigsResponse>, Status> {
        Ok(Response::new(v1::ListRigsResponse { rigs: self.rigs.list() }))
    }

    type WatchRigsStream = ReceiverStream<Result<v1::RigChange, Status>>;

    async fn watch_rigs(&self, _req: Request<v1::WatchRigsRequest>) -> Result<Response<Self::WatchRigsStream>, Status> {
        let (tx, rx) = mpsc::channel(STREAM_BUFFER);
        let changes = self.rigs.watch();
        for rig in self.rigs.list() {
            let _ = tx.try_send(Ok(v1::RigChange {
                kind: v1::RigChangeKind::Present as i32,
                rig: Some(rig),
            }));
        }
        forward(
            changes,
            tx,
            self.shutdown.clone(),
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
            forward(
                sub,
                tx.clone(),
                self.shutdown.clone(),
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
        let client = client_of(&req)?;
        let r = req.into_inner();
        match self.rigs.set_load(&r.rig_id, &client, r.load_n)? {
            Some(session) => {
                let from = self
                    .sessions
                    .set_load(&session, &client, LoadSchedule::constant(r.load_n))
                    .await?;
                Ok(Response::new(v1::SetLoadResponse { from_seq: from }))
            }
            None => Ok(Response::new(v1::SetLoadResponse {
                from_seq: self.rigs.next_seq(&r.rig_id),
            })),
        }
    }

    async fn acquire_rig(&self, req: Request<v1::AcquireRigRequest>) -> Result<Response<v1::RigGrant>, Status> {
        let client = client_of(&req)?;
        let r = req.into_inner();
        Ok(Response::new(self.rigs.acquire(&r.rig_id, &client, r.ttl_ms)?))
    }

    async fn renew_rig(&self, req: Request<v1::RenewRigRequest>) -> Result<Response<v1::RigGrant>, Status> {
        let client = client_of(&req)?;
        let r = req.into_inner();
        Ok(Response::new(self.rigs.renew(&r.rig_id, &client, r.ttl_ms)?))
    }

    async fn release_rig(
        &self,
        req: Request<v1::ReleaseRigRequest>,
    ) -> Result<Response<v1::ReleaseRigResponse>, Status> {
        let client = client_of(&req)?;
        let r = req.into_inner();
        let rigs = self.rigs.clone();
        blocking(move || rigs.release(&r.rig_id, &client)).await?;
        Ok(Response::new(v1::ReleaseRigResponse {}))
    }

    async fn reset_rig(&self, req: Request<v1::ResetRigRequest>) -> Result<Response<v1::ResetRigResponse>, Status> {
        let client = client_of(&req)?;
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
        let d = blocking(move || {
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
        let client = client_of(&req)?;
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

    fn phases(
        &self,
        session: &str,
        phases: &[v1::Phase],
    ) -> ApiResult<Vec<(PhaseSpec, Option<pamrc_core::reservoir::Lambda>)>> {
        let infos = self.sessions.rig_infos(session)?;
        phases
            .iter()
            .enumerate()
            .map(|(i, p)| convert::phase(p, i, &infos))
            .collect()
    }

    async fn create(&self, client: String, r: &v1::CreateSessionRequest) -> Result<v1::SessionInfo, Status> {
        let req = SessionRequest::from_proto(r)?;
        let sessions = self.sessions.clone();
        blocking(move || sessions.create(&client, req)).await
    }
}

#[tonic::async_trait]
impl sessions_server::Sessions for Api {
    async fn create_session(
        &self,
        req: Request<v1::CreateSessionRequest>,
    ) -> Result<Response<v1::SessionInfo>, Status> {
        let client = client_of(&req)?;
        Ok(Response::new(self.create(client, req.get_ref()).await?))
    }

    async fn get_session(&self, req: Request<v1::GetSessionRequest>) -> Result<Response<v1::SessionInfo>, Status> {
        Ok(Response::new(self.sessions.info(&req.get_ref().session_id)?))
    }

    async fn list_sessions(
        &self,
        _req: Request<v1::ListSessionsRequest>,
    ) -> Result<Response<v1::ListSessionsResponse>, Status> {
        Ok(Response::new(v1::ListSessionsResponse {
            sessions: self.sessions.list(),
        }))
    }

    async fn run(&self, req: Request<v1::RunRequest>) -> Result<Response<v1::RunResponse>, Status> {
        let client = client_of(&req)?;
        let r = req.into_inner();
        let phases = self.phases(&r.session_id, &r.phases)?;
        let (first, results) = self.sessions.run(&r.session_id, &client, phases, r.wait).await?;
        Ok(Response::new(v1::RunResponse {
            first_step: first,
            session: Some(self.sessions.info(&r.session_id)?),
            results,
        }))
    }

    async fn train(&self, req: Request<v1::TrainRequest>) -> Result<Response<v1::TrainResponse>, Status> {
        let client = client_of(&req)?;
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
        let client = client_of(&req)?;
        let r = req.into_inner();
        Ok(Response::new(v1::SetModeResponse {
            from_step: self.sessions.set_mode(&r.session_id, &client, r.closed).await?,
        }))
    }

    async fn set_session_load(
        &self,
        req: Request<v1::SetSessionLoadRequest>,
    ) -> Result<Response<v1::SetSessionLoadResponse>, Status> {
        let client = client_of(&req)?;
        let r = req.into_inner();
        let infos = self.sessions.rig_infos(&r.session_id)?;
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
            None => return Err(Status::invalid_argument("set load_n or schedule")),
        };
        Ok(Response::new(v1::SetSessionLoadResponse {
            from_step: self.sessions.set_load(&r.session_id, &client, schedule).await?,
        }))
    }

    type StreamStepsStream = ReceiverStream<Result<v1::StepEvent, Status>>;

    async fn stream_steps(
        &self,
        req: Request<v1::StreamStepsRequest>,
    ) -> Result<Response<Self::StreamStepsStream>, Status> {
        let r = req.into_inner();
        let sub = self.sessions.subscribe(&r.session_id)?;
        let (tx, rx) = mpsc::channel(STREAM_BUFFER);
        if let Some(from) = r.from_step {
            self.replay_steps(&r, from, sub, tx)?;
            return Ok(Response::new(ReceiverStream::new(rx)));
        }
        let mut rate = super::streams::Decimator::new(super::streams::min_interval(r.max_rate_hz)?);
        let metrics = (self.metrics.clone(), "StreamSteps");
        forward(
            sub,
            tx,
            self.shutdown.clone(),
            metrics,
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
        Ok(Response::new(ReceiverStream::new(rx)))
    }

    type WatchSessionsStream = ReceiverStream<Result<v1::SessionChange, Status>>;

    async fn watch_sessions(
        &self,
        _req: Request<v1::WatchSessionsRequest>,
    ) -> Result<Response<Self::WatchSessionsStream>, Status> {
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
        forward(
            changes,
            tx,
            self.shutdown.clone(),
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
        let client = client_of(&req)?;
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
        let phases = match self.phases(&session, &r.phases) {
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
        self.sessions
            .run_protocol(&session, &client, phases, tx, r.stream_steps, r.include_state)
            .await?;
        let stream = ReceiverStream::new(rx);
        let mapped = tokio_stream::StreamExt::map(stream, |e| e.map_err(Status::from));
        Ok(Response::new(Box::pin(mapped)))
    }

    async fn stop_session(&self, req: Request<v1::StopSessionRequest>) -> Result<Response<v1::SessionInfo>, Status> {
        let client = client_of(&req)?;
        Ok(Response::new(
            self.sessions.stop(&req.get_ref().session_id, &client).await?,
        ))
    }

    async fn delete_session(
        &self,
        req: Request<v1::DeleteSessionRequest>,
    ) -> Result<Response<v1::DeleteSessionResponse>, Status> {
        let client = client_of(&req)?;
        let id = req.into_inner().session_id;
        let sessions = self.sessions.clone();
        blocking(move || sessions.delete(&id, &client)).await?;
        Ok(Response::new(v1::DeleteSessionResponse {}))
    }
}

/// The JSON document of a session's readout.
#[derive(serde::Serialize, serde::Deserialize)]
struct ReadoutDoc {
    format: String,
    readout: Readout,
    rigs: Vec<String>,
    sensors: Vec<String>,
    subsamples: usize,
    clamp_mpa: [f64; 2],
}

/// Format tag of readout documents.
const READOUT_FORMAT: &str = "pamrc.readout.v1";

#[tonic::async_trait]
impl readouts_server::Readouts for Api {
    async fn get_readout(&self, req: Request<v1::GetReadoutRequest>) -> Result<Response<v1::ReadoutDocument>, Status> {
        let id = req.into_inner().session_id;
        let info = self.sessions.info(&id)?;
        let infos = self.sessions.rig_infos(&id)?;
        let readout = self.sessions.readout(&id).await?.ok_or_else(|| {
            Status::failed_precondition(format!("session {id} has no readout yet: collect and train first"))
        })?;
        let doc = ReadoutDoc {
            format: READOUT_FORMAT.into(),
            rigs: info.rig_ids.clone(),
            sensors: info.sensors.clone(),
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
        }))
    }

    async fn put_readout(&self, req: Request<v1::PutReadoutRequest>) -> Result<Response<v1::ReadoutDocument>, Status> {
        let client = client_of(&req)?;
        let r = req.into_inner();
        let doc: ReadoutDoc = serde_json::from_str(&r.json).map_err(|e| {
            Status::invalid_argument(format!(
                "the readout document is not valid JSON of {READOUT_FORMAT}: {e}"
            ))
        })?;
        if doc.format != READOUT_FORMAT {
            return Err(Status::invalid_argument(format!(
                "readout format `{}` is not {READOUT_FORMAT}",
                doc.format
            )));
        }
        let info = self.sessions.info(&r.session_id)?;
        if doc.sensors != info.sensors {
            return Err(Status::invalid_argument(format!(
                "the readout was trained on sensors {:?} but the session uses {:?}",
                doc.sensors, info.sensors
            )));
        }
        let ro = Readout::from_weights(doc.readout.dim, doc.readout.weights.clone(), doc.readout.bias.clone())
            .map_err(ApiError::from)?;
        let ro = Readout {
            lambda: doc.readout.lambda,
            n_train: doc.readout.n_train,
            ..ro
        };
        self.sessions.put_readout(&r.session_id, &client, ro.clone()).await?;
        Ok(Response::new(v1::ReadoutDocument {
            json: r.json,
            state_dim: ro.dim as u32,
            outputs: ro.outputs as u32,
            lambda: ro.lambda,
        }))
    }
}

#[tonic::async_trait]
impl analysis_server::Analysis for Api {
    async fn compute_ipc(&self, req: Request<v1::IpcRequest>) -> Result<Response<v1::IpcResponse>, Status> {
        let r = req.into_inner();
        let store = self.store.clone();
        let sessions = self.sessions.clone();
        Ok(Response::new(
            blocking(move || analysis::ipc(&store, &sessions, &r)).await?,
        ))
    }

    async fn bifurcation(
        &self,
        req: Request<v1::BifurcationRequest>,
    ) -> Result<Response<v1::BifurcationResponse>, Status> {
        let r = req.into_inner();
        let store = self.store.clone();
        Ok(Response::new(
            blocking(move || analysis::bifurcation(&store, &r)).await?,
        ))
    }
}

#[tonic::async_trait]
impl recordings_server::Recordings for Api {
    async fn list_recordings(
        &self,
        _req: Request<v1::ListRecordingsRequest>,
    ) -> Result<Response<v1::ListRecordingsResponse>, Status> {
        let store = self.store.clone();
        Ok(Response::new(v1::ListRecordingsResponse {
            recordings: blocking(move || store.list()).await?,
        }))
    }

    async fn describe_recording(
        &self,
        req: Request<v1::DescribeRecordingRequest>,
    ) -> Result<Response<v1::RecordingInfo>, Status> {
        let store = self.store.clone();
        let id = req.into_inner().recording_id;
        Ok(Response::new(blocking(move || store.describe(&id)).await?))
    }

    type ExportRecordingStream = ReceiverStream<Result<v1::RecordingChunk, Status>>;

    async fn export_recording(
        &self,
        req: Request<v1::ExportRecordingRequest>,
    ) -> Result<Response<Self::ExportRecordingStream>, Status> {
        let store = self.store.clone();
        let id = req.into_inner().recording_id;
        let bytes = blocking(move || store.export(&id)).await?;
        let (tx, rx) = mpsc::channel(4);
        tokio::spawn(async move {
            let total = bytes.len() as u64;
            for (i, chunk) in bytes.chunks(EXPORT_CHUNK).enumerate() {
                let msg = v1::RecordingChunk {
                    data: chunk.to_vec(),
                    offset: (i * EXPORT_CHUNK) as u64,
                    total,
                };
                if tx.send(Ok(msg)).await.is_err() {
                    break;
                }
            }
        });
        Ok(Response::new(ReceiverStream::new(rx)))
    }
}
