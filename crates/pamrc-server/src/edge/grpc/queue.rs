//! The `Queue` service: requests are validated here (the protocol against its rigs,
//! exactly as `Sessions.RunProtocol` would validate it, and the limits), then go to the
//! scheduler; reads of finished items go to the store.

use std::collections::BTreeSet;
use std::sync::Arc;

use prost::Message;
use tokio::sync::{broadcast, mpsc};
use tokio_stream::wrappers::ReceiverStream;
use tonic::{Request, Response, Status};

use super::streams::FAREWELL;
use super::{Api, Target};
use crate::base::error::{ApiError, ApiResult};
use crate::base::model::{item_name, parse_item_id, ItemState, Visibility};
use crate::base::quota::Held;
use crate::domain::convert;
use crate::domain::queue::items::{item_proto, transition_proto};
use crate::domain::queue::{Canceller, Submission, DEFAULT_LIST_LIMIT};
use crate::domain::rigs::pools::pool_name;
use crate::domain::sessions::SessionRequest;
use crate::state::store::queue::{FinishedFilter, NewItem, MAX_PAGE};
use crate::state::store::StoreHandle;
use pamrc_proto::v1::{self, queue_server};

/// Events buffered per Watch stream.
const WATCH_STREAM_BUFFER: usize = 256;
/// Longest item label, characters.
pub const MAX_LABEL_CHARS: usize = 200;

fn item_id(s: &str) -> ApiResult<i64> {
    parse_item_id(s).ok_or_else(|| {
        ApiError::InvalidArgument(format!(
            "`{s}` is not a queue item id (like q12; Queue.List lists them)"
        ))
    })
}

impl Api {
    /// Validates a submission into what the scheduler stores. Converting the phases
    /// generates their signals (bounded by admission, but up to a second of work), so it runs
    /// on the job pool, as RunProtocol's conversion does, not on the executor.
    async fn submission(&self, owner: &str, r: v1::SubmitRequest) -> ApiResult<Submission> {
        let mut protocol = r
            .protocol
            .ok_or_else(|| ApiError::InvalidArgument("protocol is missing: give the protocol to queue".into()))?;
        let mut settings = protocol.session.clone().unwrap_or_default();
        let rigs = if r.rig_ids.is_empty() {
            settings.rig_ids.clone()
        } else {
            r.rig_ids.clone()
        };
        if rigs.is_empty() {
            return Err(ApiError::InvalidArgument(
                "no rigs: name the rigs of the item (rig_ids, `--rig sim-0`; Rigs.ListRigs lists them)".into(),
            ));
        }
        let named: Vec<&String> = rigs.iter().filter(|r| pool_name(r).is_none()).collect();
        let distinct: BTreeSet<&String> = named.iter().copied().collect();
        if distinct.len() != named.len() {
            return Err(ApiError::InvalidArgument(format!("rig_ids {rigs:?} name a rig twice")));
        }
        for pool in rigs.iter().filter_map(|r| pool_name(r)).collect::<BTreeSet<_>>() {
            let wanted = rigs.iter().filter(|r| pool_name(r) == Some(pool)).count();
            let members = self.app.pools.all_members(pool)?;
            let left = members.iter().filter(|m| !named.contains(m)).count();
            if wanted > left {
                return Err(ApiError::InvalidArgument(format!(
                    "rig_ids ask for {wanted} rigs of pool `{pool}`, which has {left} to give ({}): ask for fewer",
                    members.join(", ")
                )));
            }
        }
        // A pool entry stands for the pool's reference rig: its members are equivalent.
        let infos = rigs
            .iter()
            .map(|id| match pool_name(id) {
                Some(pool) => self.app.pools.info(pool),
                None => self.app.rigs.info(id),
            })
            .collect::<ApiResult<Vec<_>>>()?;
        settings.rig_ids = rigs.clone();
        settings.record = true;
        let request = SessionRequest::from_proto(&settings)?;
        // Everything the session would refuse when the item runs, refused now: sensors the
        // rigs do not have, a clamp beyond their limits, a state dimension over the limit.
        self.app.sessions.engine_for(&request, &infos)?;
        Visibility::from_proto(settings.visibility)?;
        if protocol.phases.is_empty() {
            return Err(ApiError::InvalidArgument(
                "the protocol has no phases: add at least one".into(),
            ));
        }
        let phases = protocol.phases.clone();
        self.app
            .jobs
            .run(owner, "protocol check (signal generation)", move |_| {
                phases
                    .iter()
                    .enumerate()
                    .try_for_each(|(i, p)| convert::phase(p, i, &infos).map(|_| ()))
            })
            .await?;
        let total_steps = protocol
            .phases
            .iter()
            .filter(|p| p.kind != v1::PhaseKind::Train as i32)
            .try_fold(0u64, |acc, p| acc.checked_add(p.steps))
            .unwrap_or(u64::MAX);
        let max = self.app.queue.options.max_steps_per_item;
        if total_steps > max {
            return Err(ApiError::ResourceExhausted(format!(
                "the protocol takes {total_steps} steps, more than the limit of steps per item (--queue-max-steps {max}): split it into several items"
            )));
        }
        let label = [r.label.as_str(), protocol.label.as_str()]
            .into_iter()
            .find(|l| !l.is_empty())
            .map_or_else(|| format!("{} phases", protocol.phases.len()), str::to_string);
        if label.chars().count() > MAX_LABEL_CHARS {
            return Err(ApiError::InvalidArgument(format!(
                "the label has {} characters, more than {MAX_LABEL_CHARS}",
                label.chars().count()
            )));
        }
        protocol.session = Some(settings);
        Ok(Submission {
            item: NewItem {
                owner: owner.to_string(),
                rigs,
                label,
                protocol: protocol.encode_to_vec(),
                total_steps,
            },
        })
    }
}

fn forward_watch(
    api: &Api,
    mut events: broadcast::Receiver<Arc<v1::QueueEvent>>,
    mut last: u64,
    tx: mpsc::Sender<Result<v1::QueueEvent, Status>>,
    held: Held,
) {
    let store = api.app.queue.store().clone();
    let shutdown = api.app.shutdown.clone();
    tokio::spawn(async move {
        // The caller's stream slot, released when the stream ends.
        let _held = held;
        loop {
            let next = tokio::select! {
                e = events.recv() => e,
                () = shutdown.cancelled() => {
                    // Bounded: a client that reads nothing more does not hold the shutdown up.
                    let farewell = tx.send(Err(Status::unavailable("the server is shutting down")));
                    let _ = tokio::time::timeout(FAREWELL, farewell).await;
                    return;
                }
            };
            match next {
                Ok(e) => {
                    if let Some(v1::queue_event::Event::Transition(t)) = &e.event {
                        if t.seq <= last {
                            continue;
                        }
                        last = t.seq;
                    }
                    if tx.send(Ok((*e).clone())).await.is_err() {
                        return;
                    }
                }
                Err(broadcast::error::RecvError::Lagged(_)) => {
                    // Transitions are never skipped: read the ones missed from the store.
                    match replay(&store, last, u64::MAX).await {
                        Ok(ts) => {
                            for t in ts {
                                last = t.seq;
                                let e = v1::QueueEvent {
                                    event: Some(v1::queue_event::Event::Transition(t)),
                                };
                                if tx.send(Ok(e)).await.is_err() {
                                    return;
                                }
                            }
                        }
                        Err(e) => {
                            let _ = tx.send(Err(Status::from(e))).await;
                            return;
                        }
                    }
                }
                Err(broadcast::error::RecvError::Closed) => return,
            }
        }
    });
}

/// Stored transitions with `after < seq <= until`, each with its item as it is now.
async fn replay(store: &StoreHandle, after: u64, until: u64) -> ApiResult<Vec<v1::QueueTransition>> {
    let mut out = Vec::new();
    let mut from = after as i64;
    loop {
        let page = store
            .call(move |s| {
                let ts = s.queue_transitions_after(from, MAX_PAGE)?;
                let mut v = Vec::with_capacity(ts.len());
                for t in ts {
                    let item = s.queue_get(t.item_id)?.map(|(row, _)| item_proto(&row, 0, 0));
                    v.push((t, item));
                }
                Ok(v)
            })
            .await?;
        let n = page.len();
        for (t, item) in page {
            if t.seq as u64 > until {
                return Ok(out);
            }
            from = t.seq;
            out.push(transition_proto(&t, item.unwrap_or_default()));
        }
        if n < MAX_PAGE as usize {
            return Ok(out);
        }
    }
}

#[tonic::async_trait]
impl queue_server::Queue for Api {
    async fn submit(&self, req: Request<v1::SubmitRequest>) -> Result<Response<v1::SubmitResponse>, Status> {
        let rigs: Vec<&str> = req.get_ref().rig_ids.iter().map(String::as_str).collect();
        let call = self.begin(&req, Target::Ids(&rigs))?;
        let submission = self.submission(call.principal().name(), req.into_inner()).await?;
        let (item, position) = self.app.queue.submit(submission).await?;
        call.note([&item.item_id]);
        Ok(Response::new(v1::SubmitResponse {
            item: Some(item),
            position,
        }))
    }

    async fn list(&self, req: Request<v1::ListQueueRequest>) -> Result<Response<v1::ListQueueResponse>, Status> {
        self.begin(&req, Target::Nothing)?;
        let r = req.into_inner();
        let mut states = Vec::new();
        for s in &r.states {
            states.push(ItemState::from_proto(*s).ok_or_else(|| {
                Status::invalid_argument(format!(
                    "states: {s} is not a QueueItemState (1 queued .. 6 interrupted)"
                ))
            })?);
        }
        let wants = |s: ItemState| states.is_empty() || states.contains(&s);
        let (active, rigs) = self.app.queue.active().await?;
        let rig = (!r.rig_id.is_empty()).then(|| r.rig_id.clone());
        let owner = (!r.owner.is_empty()).then(|| r.owner.clone());
        let mut items: Vec<v1::QueueItem> = active
            .into_iter()
            .filter(|i| ItemState::from_proto(i.state).is_some_and(wants))
            .filter(|i| rig.as_ref().is_none_or(|x| i.rig_ids.contains(x)))
            .filter(|i| owner.as_ref().is_none_or(|x| &i.owner == x))
            .collect();
        if states.is_empty() || states.iter().any(|s| s.is_finished()) {
            let filter = FinishedFilter {
                states: states.iter().copied().filter(|s| s.is_finished()).collect(),
                rig_id: rig,
                owner,
                before_id: if r.before_item_id.is_empty() {
                    None
                } else {
                    Some(item_id(&r.before_item_id)?)
                },
                limit: if r.limit == 0 {
                    DEFAULT_LIST_LIMIT
                } else {
                    r.limit.min(MAX_PAGE)
                },
            };
            let rows = self
                .app
                .queue
                .store()
                .call(move |s| s.queue_finished(&filter))
                .await
                .map_err(ApiError::from)?;
            items.extend(rows.iter().map(|row| item_proto(row, 0, 0)));
        }
        Ok(Response::new(v1::ListQueueResponse { items, rigs }))
    }

    async fn get(&self, req: Request<v1::GetQueueItemRequest>) -> Result<Response<v1::QueueItem>, Status> {
        self.begin(&req, Target::Nothing)?;
        let id = item_id(&req.get_ref().item_id)?;
        let stored = self
            .app
            .queue
            .store()
            .call(move |s| s.queue_get(id))
            .await
            .map_err(ApiError::from)?;
        let Some((row, protocol)) = stored else {
            return Err(Status::not_found(format!(
                "no queue item {} (Queue.List lists them)",
                item_name(id)
            )));
        };
        let mut item = if row.state.is_finished() {
            item_proto(&row, 0, 0)
        } else {
            let (active, _) = self.app.queue.active().await?;
            active
                .into_iter()
                .find(|i| i.item_id == item_name(id))
                .unwrap_or_else(|| item_proto(&row, 0, 0))
        };
        item.protocol = v1::Protocol::decode(protocol.as_slice()).ok();
        Ok(Response::new(item))
    }

    async fn cancel(&self, req: Request<v1::CancelQueueItemRequest>) -> Result<Response<v1::QueueItem>, Status> {
        let call = self.begin(&req, Target::Ids(&[&req.get_ref().item_id]))?;
        let p = call.principal();
        let r = req.into_inner();
        let id = item_id(&r.item_id)?;
        let by = Canceller {
            name: p.name().to_string(),
            overrides_owners: p.overrides_owners(),
            reason: r.reason,
        };
        Ok(Response::new(self.app.queue.cancel(id, by).await?))
    }

    async fn r#move(&self, req: Request<v1::MoveQueueItemRequest>) -> Result<Response<v1::QueueItem>, Status> {
        self.begin(&req, Target::Ids(&[&req.get_ref().item_id]))?;
        let r = req.into_inner();
        let id = item_id(&r.item_id)?;
        Ok(Response::new(self.app.queue.move_item(id, r.position).await?))
    }

    async fn pause(&self, req: Request<v1::PauseQueueRequest>) -> Result<Response<v1::QueueRig>, Status> {
        let call = self.begin(&req, Target::Ids(&[&req.get_ref().rig_id]))?;
        let r = req.into_inner();
        self.app.rigs.info(&r.rig_id)?;
        Ok(Response::new(
            self.app
                .queue
                .pause(&r.rig_id, Some((call.principal().name().to_string(), r.reason)))
                .await?,
        ))
    }

    async fn resume(&self, req: Request<v1::ResumeQueueRequest>) -> Result<Response<v1::QueueRig>, Status> {
        self.begin(&req, Target::Ids(&[&req.get_ref().rig_id]))?;
        let r = req.into_inner();
        self.app.rigs.info(&r.rig_id)?;
        Ok(Response::new(self.app.queue.pause(&r.rig_id, None).await?))
    }

    type WatchStream = ReceiverStream<Result<v1::QueueEvent, Status>>;

    async fn watch(&self, req: Request<v1::WatchQueueRequest>) -> Result<Response<Self::WatchStream>, Status> {
        let call = self.begin(&req, Target::Nothing)?;
        let held = self.stream_slot(&call)?;
        let after = req.get_ref().after_seq;
        let sub = self.app.queue.subscribe().await?;
        let (tx, rx) = mpsc::channel(WATCH_STREAM_BUFFER);
        let last = sub.snapshot.seq;
        let missed = if after > 0 && after < last {
            replay(self.app.queue.store(), after, last).await?
        } else {
            Vec::new()
        };
        let _ = tx.try_send(Ok(v1::QueueEvent {
            event: Some(v1::queue_event::Event::Snapshot(sub.snapshot)),
        }));
        // The replay may exceed the buffer: send it from the forwarding task's side.
        let api = self.clone();
        tokio::spawn(async move {
            for t in missed {
                let e = v1::QueueEvent {
                    event: Some(v1::queue_event::Event::Transition(t)),
                };
                if tx.send(Ok(e)).await.is_err() {
                    return;
                }
            }
            forward_watch(&api, sub.events, last, tx, held);
        });
        Ok(Response::new(ReceiverStream::new(rx)))
    }
}
