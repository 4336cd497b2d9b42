//! The `Rigs` service: the rigs the server sees, their telemetry, grants, loads, resets and
//! single steps.

use std::sync::Arc;

use tokio::sync::mpsc;
use tokio_stream::wrappers::ReceiverStream;
use tonic::{Request, Response, Status};

use super::streams::{self, Decimator};
use super::{Api, Target, STREAM_BUFFER};
use crate::base::error::ApiResult;
use crate::domain::app::blocking;
use crate::domain::rigs::{self as hub, TimedSamples};
use pamrc_proto::v1::{self, rigs_server};
use pamrc_rig::{RigReset, StepCommand};

impl Api {
    /// FAILED_PRECONDITION naming the booking when another principal's booking holds rig
    /// `rig` now (admins pass).
    fn check_booking(&self, acting: &crate::domain::Acting, rig: &str) -> ApiResult<()> {
        self.app
            .bookings
            .check_use(&[rig.to_string()], &acting.name, acting.principal.overrides_owners())
    }
}

#[tonic::async_trait]
impl rigs_server::Rigs for Api {
    async fn list_rigs(&self, req: Request<v1::ListRigsRequest>) -> Result<Response<v1::ListRigsResponse>, Status> {
        self.begin(&req, Target::Nothing)?;
        Ok(Response::new(v1::ListRigsResponse {
            rigs: self.app.rigs.list(),
            pools: self.app.pools.view(&self.app.rigs),
        }))
    }

    type WatchRigsStream = ReceiverStream<Result<v1::RigChange, Status>>;

    async fn watch_rigs(&self, req: Request<v1::WatchRigsRequest>) -> Result<Response<Self::WatchRigsStream>, Status> {
        let call = self.begin(&req, Target::Nothing)?;
        let held = self.stream_slot(&call)?;
        let (tx, rx) = mpsc::channel(STREAM_BUFFER);
        let changes = self.app.rigs.watch();
        for rig in self.app.rigs.list() {
            let _ = tx.try_send(Ok(v1::RigChange {
                kind: v1::RigChangeKind::Present as i32,
                rig: Some(rig),
                reason: String::new(),
            }));
        }
        streams::forward(
            changes,
            tx,
            self.app.shutdown.clone(),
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
        let call = self.begin(&req, Target::Nothing)?;
        let mut held = Some(self.stream_slot(&call)?);
        let ids = if req.get_ref().rig_ids.is_empty() {
            self.app.rigs.ids()
        } else {
            req.get_ref().rig_ids.clone()
        };
        let min = streams::min_interval(req.get_ref().max_rate_hz)?;
        let (tx, rx) = mpsc::channel(STREAM_BUFFER);
        for id in ids {
            let sub = self.app.rigs.samples(&id)?;
            let mut rate = Decimator::new(min);
            streams::forward(
                sub,
                tx.clone(),
                self.app.shutdown.clone(),
                None,
                held.take(),
                (self.metrics.clone(), "StreamSamples"),
                move |s: Arc<TimedSamples>, skipped| {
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
        let call = self.begin(&req, Target::Grant(&req.get_ref().rig_id))?;
        let r = req.get_ref();
        Ok(Response::new(v1::SetLoadResponse {
            from_seq: self.app.set_rig_load(&call.acting, &r.rig_id, r.load_n).await?,
        }))
    }

    async fn acquire_rig(&self, req: Request<v1::AcquireRigRequest>) -> Result<Response<v1::RigGrant>, Status> {
        let call = self.begin(&req, Target::Ids(&[&req.get_ref().rig_id]))?;
        let r = req.get_ref();
        self.check_booking(&call.acting, &r.rig_id)?;
        Ok(Response::new(self.app.rigs.acquire(
            &r.rig_id,
            &call.acting.name,
            r.ttl_ms,
        )?))
    }

    async fn renew_rig(&self, req: Request<v1::RenewRigRequest>) -> Result<Response<v1::RigGrant>, Status> {
        let call = self.begin(&req, Target::Grant(&req.get_ref().rig_id))?;
        let r = req.get_ref();
        Ok(Response::new(self.app.rigs.renew(
            &r.rig_id,
            &call.acting.name,
            r.ttl_ms,
        )?))
    }

    async fn release_rig(
        &self,
        req: Request<v1::ReleaseRigRequest>,
    ) -> Result<Response<v1::ReleaseRigResponse>, Status> {
        let call = self.begin(&req, Target::Grant(&req.get_ref().rig_id))?;
        let r = req.into_inner();
        let acting = call.acting;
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
        let rigs = self.app.rigs.clone();
        let client = acting.name;
        blocking(move || rigs.release_why(&r.rig_id, &client, reason)).await?;
        Ok(Response::new(v1::ReleaseRigResponse {}))
    }

    async fn reset_rig(&self, req: Request<v1::ResetRigRequest>) -> Result<Response<v1::ResetRigResponse>, Status> {
        let call = self.begin(&req, Target::Ids(&[&req.get_ref().rig_id]))?;
        let r = req.into_inner();
        self.check_booking(&call.acting, &r.rig_id)?;
        let reset = RigReset {
            seed: r.seed,
            tau_s: r.tau_s,
            load_n: r.load_n,
        };
        hub::check_reset(&reset)?;
        let (rigs, client) = (self.app.rigs.clone(), call.acting.name.clone());
        let d = self
            .app
            .jobs
            .run(&call.caller, "rig reset", move |_| {
                rigs.reset(&r.rig_id, &client, reset)
            })
            .await?;
        Ok(Response::new(v1::ResetRigResponse {
            info: Some(v1::RigInfo::from(&d)),
        }))
    }

    async fn step_rig(&self, req: Request<v1::StepRigRequest>) -> Result<Response<v1::StepRigResponse>, Status> {
        let call = self.begin(&req, Target::Ids(&[&req.get_ref().rig_id]))?;
        let r = req.into_inner();
        self.check_booking(&call.acting, &r.rig_id)?;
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
        let (rigs, client) = (self.app.rigs.clone(), call.acting.name);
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
