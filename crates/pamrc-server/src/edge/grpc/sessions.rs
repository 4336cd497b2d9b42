//! The `Sessions` service: create, run, train, steer, stream, stop and delete sessions.

use std::sync::Arc;

use tokio::sync::{broadcast, mpsc};
use tokio_stream::wrappers::ReceiverStream;
use tonic::{Request, Response, Status};

use super::streams::{self, Decimator, EndOnTakeover, HeldStream, StepFields};
use super::{Api, BoxStream, Target, STREAM_BUFFER};
use crate::domain::convert;
use crate::domain::sessions::{changes, PROTOCOL_BUFFER};
use pamrc_core::session::{PhaseKind, PhaseSpec, RigLimits};
use pamrc_proto::v1::{self, sessions_server};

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
        let info = self.app.sessions.info(&r.session_id)?;
        if info.recording_id.is_empty() {
            return Err(Status::failed_precondition(format!(
                "session {} does not record, so its past steps cannot be replayed: create it with record = true, or leave from_step out for the live steps",
                r.session_id
            )));
        }
        streams::replay_then_live(
            self.app.recordings.clone(),
            info.recording_id,
            from,
            info.steps,
            StepFields {
                include_state: r.include_state,
                include_samples: r.include_samples,
            },
            live,
            tx,
            self.app.shutdown.clone(),
            self.metrics.clone(),
        );
        Ok(())
    }
}

#[tonic::async_trait]
impl sessions_server::Sessions for Api {
    async fn create_session(
        &self,
        req: Request<v1::CreateSessionRequest>,
    ) -> Result<Response<v1::SessionInfo>, Status> {
        let rigs: Vec<&str> = req.get_ref().rig_ids.iter().map(String::as_str).collect();
        let call = self.begin(&req, Target::Ids(&rigs))?;
        let admin = call.acting.principal.overrides_owners();
        let info = self
            .app
            .create_session(call.acting.name.clone(), admin, req.get_ref())
            .await?;
        call.note([&info.session_id, &info.recording_id]);
        Ok(Response::new(info))
    }

    async fn get_session(&self, req: Request<v1::GetSessionRequest>) -> Result<Response<v1::SessionInfo>, Status> {
        self.begin(&req, Target::Nothing)?;
        Ok(Response::new(self.app.sessions.info(&req.get_ref().session_id)?))
    }

    async fn list_sessions(
        &self,
        req: Request<v1::ListSessionsRequest>,
    ) -> Result<Response<v1::ListSessionsResponse>, Status> {
        self.begin(&req, Target::Nothing)?;
        Ok(Response::new(v1::ListSessionsResponse {
            sessions: self.app.sessions.list(),
        }))
    }

    async fn run(&self, req: Request<v1::RunRequest>) -> Result<Response<v1::RunResponse>, Status> {
        let call = self.begin(&req, Target::Session(&req.get_ref().session_id))?;
        let r = req.into_inner();
        let phases = self.app.session_phases(&call.caller, &r.session_id, r.phases).await?;
        let (first, results) = self
            .app
            .sessions
            .run(&r.session_id, &call.acting.name, phases, r.wait)
            .await?;
        Ok(Response::new(v1::RunResponse {
            first_step: first,
            session: Some(self.app.sessions.info(&r.session_id)?),
            results,
        }))
    }

    async fn train(&self, req: Request<v1::TrainRequest>) -> Result<Response<v1::TrainResponse>, Status> {
        let call = self.begin(&req, Target::Session(&req.get_ref().session_id))?;
        let r = req.into_inner();
        let lambda = r.ridge.as_ref().map(|x| convert::ridge(Some(x))).transpose()?;
        let phase = PhaseSpec::new(PhaseKind::Train, 0, "train");
        let (_, results) = self
            .app
            .sessions
            .run(&r.session_id, &call.acting.name, vec![(phase, lambda)], true)
            .await?;
        let train = results
            .into_iter()
            .find_map(|p| p.train)
            .ok_or_else(|| Status::internal("training returned no result"))?;
        Ok(Response::new(train))
    }

    async fn set_mode(&self, req: Request<v1::SetModeRequest>) -> Result<Response<v1::SetModeResponse>, Status> {
        let call = self.begin(&req, Target::Session(&req.get_ref().session_id))?;
        let r = req.get_ref();
        Ok(Response::new(v1::SetModeResponse {
            from_step: self
                .app
                .sessions
                .set_mode(&r.session_id, &call.acting.name, r.closed)
                .await?,
        }))
    }

    async fn set_session_load(
        &self,
        req: Request<v1::SetSessionLoadRequest>,
    ) -> Result<Response<v1::SetSessionLoadResponse>, Status> {
        let call = self.begin(&req, Target::Session(&req.get_ref().session_id))?;
        let client = &call.acting.name;
        let r = req.into_inner();
        let sessions = &self.app.sessions;
        let infos = sessions.rig_infos(&r.session_id)?;
        if !r.rig_loads.is_empty() {
            if r.load.is_some() {
                return Err(Status::invalid_argument(
                    "give either load (every rig) or rig_loads (single rigs), not both",
                ));
            }
            let loads = convert::rig_loads(&r.rig_loads, &infos)?;
            return Ok(Response::new(v1::SetSessionLoadResponse {
                from_step: sessions.set_loads(&r.session_id, client, loads).await?,
            }));
        }
        let limits = RigLimits::of(&infos).load_n;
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
            from_step: sessions.set_load(&r.session_id, client, schedule).await?,
        }))
    }

    type StreamStepsStream = BoxStream<v1::StepEvent>;

    async fn stream_steps(
        &self,
        req: Request<v1::StreamStepsRequest>,
    ) -> Result<Response<Self::StreamStepsStream>, Status> {
        let call = self.begin(&req, Target::Nothing)?;
        let held = self.stream_slot(&call)?;
        let r = req.into_inner();
        let (sub, ended) = self.app.sessions.subscribe_with_end(&r.session_id)?;
        let takeover = self.app.takeovers.watch(&r.session_id);
        let (tx, rx) = mpsc::channel(STREAM_BUFFER);
        if let Some(from) = r.from_step {
            self.replay_steps(&r, from, sub, tx)?;
            return Ok(Response::new(Box::pin(EndOnTakeover::new(
                HeldStream::new(ReceiverStream::new(rx), held),
                takeover,
            ))));
        }
        let mut rate = Decimator::new(streams::min_interval(r.max_rate_hz)?);
        streams::forward(
            sub,
            tx,
            self.app.shutdown.clone(),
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
        let call = self.begin(&req, Target::Nothing)?;
        let held = self.stream_slot(&call)?;
        let (tx, rx) = mpsc::channel(STREAM_BUFFER);
        // Subscribed before the snapshot: a change in between shows twice, never not at all.
        let changes = self.app.sessions.watch();
        for info in self.app.sessions.list() {
            let _ = tx.try_send(Ok(changes::change(
                v1::SessionChangeKind::Present,
                info,
                None,
                String::new(),
            )));
        }
        streams::forward(
            changes,
            tx,
            self.app.shutdown.clone(),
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
        let call = self.begin(&req, Target::Session(&req.get_ref().session_id))?;
        let held = self.stream_slot(&call)?;
        let client = call.acting.name.clone();
        let r = req.into_inner();
        if r.phases.is_empty() {
            return Err(Status::invalid_argument("the protocol has no phases: add at least one"));
        }
        let session = if r.session_id.is_empty() {
            let create = r
                .session
                .clone()
                .ok_or_else(|| Status::invalid_argument("give session (settings of a new session) or session_id"))?;
            self.app
                .create_session(client.clone(), call.acting.principal.overrides_owners(), &create)
                .await?
                .session_id
        } else {
            r.session_id.clone()
        };
        call.note([&session]);
        let phases = match self.app.session_phases(&call.caller, &session, r.phases.clone()).await {
            Ok(p) => p,
            Err(e) => {
                if r.session_id.is_empty() {
                    let _ = self.app.end_session(&client, &session).await;
                }
                return Err(e.into());
            }
        };
        let (tx, rx) = mpsc::channel(PROTOCOL_BUFFER);
        let takeover = self.app.takeovers.watch(&session);
        self.app
            .sessions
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
        let call = self.begin(&req, Target::Session(&req.get_ref().session_id))?;
        let r = req.get_ref();
        Ok(Response::new(
            self.app.stop_session(&call.acting, &r.session_id, &r.reason).await?,
        ))
    }

    async fn delete_session(
        &self,
        req: Request<v1::DeleteSessionRequest>,
    ) -> Result<Response<v1::DeleteSessionResponse>, Status> {
        let call = self.begin(&req, Target::Session(&req.get_ref().session_id))?;
        let r = req.get_ref();
        self.app.delete_session(&call.acting, &r.session_id, &r.reason).await?;
        Ok(Response::new(v1::DeleteSessionResponse {}))
    }
}
