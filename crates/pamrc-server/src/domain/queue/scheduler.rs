//! The queue's owner task: every change of the queue is a [`Msg`] to it, handled one at a
//! time; it writes the change to the state store, then tells the watchers, then answers.
//! After every message (and every [`RESCHEDULE_EVERY`]) it walks the queued items in order
//! and starts those whose rigs are free (the rule of the module doc, [`startable`]).

use std::collections::{BTreeMap, BTreeSet, HashMap};
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::{Arc, Mutex, PoisonError};
use std::time::Instant;

use prost::Message;
use tokio::sync::{broadcast, mpsc, oneshot};
use tokio_util::sync::CancellationToken;

use super::items::{encode_results, item_proto, transition_proto};
use super::messages::{Canceller, Msg, Outcome, Submission, Subscription};
use super::runner;
use super::{
    Host, QueueOptions, DEFAULT_LOCKSTEP_STEPS_PER_S, ESTIMATE_MARGIN, RESCHEDULE_EVERY, RETRY_AFTER, SCHEDULER_QUEUE,
    WATCH_BUFFER,
};
use crate::base::clock::unix_now_ms;
use crate::base::error::{ApiError, ApiResult};
use crate::base::model::{item_name, ItemState};
use crate::domain::rigs::pools::pool_name;
use crate::state::store::queue::{ItemChange, ItemRow, PausedRow, TransitionRow};
use crate::state::store::{Store, StoreHandle, StoreResult};
use pamrc_proto::v1;

/// A handle on the queue (cheap to clone).
#[derive(Clone)]
pub struct QueueHandle {
    tx: mpsc::Sender<Msg>,
    rx: Arc<Mutex<Option<mpsc::Receiver<Msg>>>>,
    events: broadcast::Sender<Arc<v1::QueueEvent>>,
    /// The queue as of the scheduler's last round (the dashboard's overview reads it
    /// without a round trip to the scheduler).
    latest: Arc<Mutex<Option<Arc<v1::QueueSnapshot>>>>,
    /// Items waiting (queued, not running) as of the scheduler's last round.
    queued: Arc<AtomicUsize>,
    store: StoreHandle,
    /// The limits.
    pub options: QueueOptions,
}

impl std::fmt::Debug for QueueHandle {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("QueueHandle").field("options", &self.options).finish()
    }
}

/// Marks every item left `running` by a previous process `interrupted` (blocking; at
/// start, before anything serves). Returns how many.
pub fn recover(store: &mut Store) -> StoreResult<usize> {
    let now = unix_now_ms();
    let running: Vec<ItemRow> = store
        .queue_active()?
        .into_iter()
        .filter(|i| i.state == ItemState::Running)
        .collect();
    for item in &running {
        let why = format!(
            "the server stopped while {} ran (found running at the next start); its recording {} keeps the rows flushed before",
            item_name(item.id),
            if item.recording_id.is_empty() { "(none yet)" } else { item.recording_id.as_str() }
        );
        store.queue_transition(
            item.id,
            &[ItemState::Running],
            ItemState::Interrupted,
            &ItemChange {
                finished_unix_ms: Some(now),
                error: Some(why.clone()),
                ..ItemChange::default()
            },
            &why,
            now,
        )?;
        tracing::warn!(item = %item_name(item.id), "{why}");
    }
    Ok(running.len())
}

impl QueueHandle {
    /// A queue over `store`; it runs once [`QueueHandle::spawn`] is called.
    pub fn new(store: StoreHandle, options: QueueOptions) -> Self {
        let (tx, rx) = mpsc::channel(SCHEDULER_QUEUE);
        let (events, _) = broadcast::channel(WATCH_BUFFER);
        Self {
            tx,
            rx: Arc::new(Mutex::new(Some(rx))),
            events,
            latest: Arc::new(Mutex::new(None)),
            queued: Arc::new(AtomicUsize::new(0)),
            store,
            options,
        }
    }

    /// The queued and running items and the rigs as of the scheduler's last round (none
    /// before it started): at most one scheduling round ([`super::RESCHEDULE_EVERY`]) old.
    pub fn latest(&self) -> Option<Arc<v1::QueueSnapshot>> {
        self.latest.lock().unwrap_or_else(PoisonError::into_inner).clone()
    }

    /// Items waiting (queued, not yet running) as of the scheduler's last round
    /// (`/metrics` `queue_length`).
    pub fn queued(&self) -> usize {
        self.queued.load(Ordering::Relaxed)
    }

    /// The store (for the service's reads).
    pub fn store(&self) -> &StoreHandle {
        &self.store
    }

    /// Starts the scheduler task over `host` (once; later calls do nothing). It ends when
    /// the host's shutdown token is cancelled.
    pub fn spawn<H: Host>(&self, host: H) {
        let Some(rx) = self.rx.lock().unwrap_or_else(PoisonError::into_inner).take() else {
            return;
        };
        let me = self.clone();
        tokio::spawn(async move {
            match Scheduler::load(me.clone(), host).await {
                Ok(s) => s.run(rx).await,
                Err(e) => tracing::error!("the queue could not start: {e}"),
            }
        });
    }

    async fn ask<T>(&self, make: impl FnOnce(oneshot::Sender<T>) -> Msg) -> ApiResult<T> {
        let (reply, rx) = oneshot::channel();
        self.tx
            .send(make(reply))
            .await
            .map_err(|_| ApiError::Unavailable("the queue has stopped: the server is shutting down".into()))?;
        rx.await
            .map_err(|_| ApiError::Unavailable("the queue has stopped: the server is shutting down".into()))
    }

    /// Queues a submission; returns the item and its position.
    pub async fn submit(&self, submission: Submission) -> ApiResult<(v1::QueueItem, u32)> {
        let max_queued = self.options.max_queued_per_principal;
        self.ask(|reply| Msg::Submit {
            submission,
            max_queued,
            reply,
        })
        .await?
    }

    /// Cancels item `id`.
    pub async fn cancel(&self, id: i64, by: Canceller) -> ApiResult<v1::QueueItem> {
        self.ask(|reply| Msg::Cancel { id, by, reply }).await?
    }

    /// Moves queued item `id` to `position` among the queued items.
    pub async fn move_item(&self, id: i64, position: u32) -> ApiResult<v1::QueueItem> {
        self.ask(|reply| Msg::Move { id, position, reply }).await?
    }

    /// Pauses (`Some((by, reason))`) or resumes rig `rig`.
    pub async fn pause(&self, rig: &str, pause: Option<(String, String)>) -> ApiResult<v1::QueueRig> {
        let rig = rig.to_string();
        self.ask(|reply| Msg::Pause { rig, pause, reply }).await?
    }

    /// The queue now and every event after.
    pub async fn subscribe(&self) -> ApiResult<Subscription> {
        self.ask(|reply| Msg::Subscribe { reply }).await
    }

    /// Queued and running items (in order, with positions and progress) and the rigs.
    pub async fn active(&self) -> ApiResult<(Vec<v1::QueueItem>, Vec<v1::QueueRig>)> {
        self.ask(|reply| Msg::Active { reply }).await
    }
}

/// An item in the scheduler's memory (queued or running).
struct Active {
    row: ItemRow,
    done_steps: u64,
    /// Running: cancels its run.
    cancel: Option<CancellationToken>,
    /// A cancel asked for while it runs: by whom, why.
    cancelled: Option<Canceller>,
    /// Not to be tried again before this (it could not start).
    not_before: Option<Instant>,
    /// Running: when it started (its rigs' measured rate).
    started: Option<Instant>,
}

struct Scheduler<H> {
    handle: QueueHandle,
    host: H,
    /// Queued and running items, in queue order.
    active: Vec<Active>,
    paused: BTreeMap<String, PausedRow>,
    /// Steps per second measured on each lockstep rig by the items that ran there.
    rates: HashMap<String, f64>,
    seq: u64,
    /// Messages from the runners.
    own: mpsc::Sender<Msg>,
}

/// The rigs of the host by id, as the scheduler needs them.
fn rig_states<H: Host>(host: &H) -> HashMap<String, v1::RigState> {
    host.rigs()
        .into_iter()
        .filter_map(|r| r.info.as_ref().map(|i| i.id.clone()).map(|id| (id, r.clone())))
        .collect()
}

/// What keeps rig `id` from taking a new item, if anything (the queue's own items aside).
fn rig_blocker(rigs: &HashMap<String, v1::RigState>, id: &str) -> Option<String> {
    match rigs.get(id) {
        None => Some(format!("rig {id} is not known to the server (offline or never seen)")),
        Some(r) if !r.online => Some(format!("rig {id} is offline")),
        Some(r) if !r.session_id.is_empty() => Some(format!(
            "session {} of `{}` uses it (an idle session expires after --session-idle-timeout)",
            r.session_id, r.holder
        )),
        Some(r) if !r.holder.is_empty() => Some(format!("a grant of `{}` holds it", r.holder)),
        Some(_) => None,
    }
}

/// How a rig stands for one queued item.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Avail {
    /// It may start on it now.
    Free,
    /// Taken (a session, a grant, offline): the item waits for it and reserves it.
    Busy,
    /// Not for this item now (paused; another principal's booking): it neither starts on it
    /// nor reserves it.
    Barred,
}

/// The queued items of `items` (queue order) that may start now, each with the rigs it
/// gets: its named rigs, and for each `pool:NAME` entry the first member of `members(NAME)`
/// that is [`Avail::Free`] for it and not reserved. Running items reserve their rigs;
/// every queued item that cannot start reserves its named rigs and every member of its
/// pools not barred to it (no later item overtakes it on any of them); an item with a
/// barred named rig steps aside and reserves nothing.
pub fn startable<'a>(
    items: impl IntoIterator<Item = (&'a [String], ItemState, bool)>,
    members: impl Fn(&str) -> Vec<String>,
    avail: impl Fn(usize, &str) -> Avail,
) -> Vec<(usize, Vec<String>)> {
    let items: Vec<_> = items.into_iter().collect();
    let mut reserved: BTreeSet<String> = BTreeSet::new();
    for (rigs, state, _) in &items {
        if *state == ItemState::Running {
            reserved.extend(rigs.iter().cloned());
        }
    }
    let mut out = Vec::new();
    for (i, (rigs, state, ready)) in items.iter().enumerate() {
        if *state != ItemState::Queued {
            continue;
        }
        let named: Vec<&String> = rigs.iter().filter(|r| pool_name(r).is_none()).collect();
        if named.iter().any(|r| avail(i, r) == Avail::Barred) {
            continue;
        }
        let mut assignment: Vec<String> = Vec::with_capacity(rigs.len());
        let mut complete = true;
        for entry in rigs.iter() {
            match pool_name(entry) {
                None => {
                    if reserved.contains(entry) || avail(i, entry) != Avail::Free {
                        complete = false;
                    }
                    assignment.push(entry.clone());
                }
                Some(pool) => {
                    let pick = members(pool).into_iter().find(|m| {
                        !reserved.contains(m)
                            && !rigs.contains(m)
                            && !assignment.contains(m)
                            && avail(i, m) == Avail::Free
                    });
                    match pick {
                        Some(m) => assignment.push(m),
                        None => complete = false,
                    }
                }
            }
        }
        if complete && *ready {
            reserved.extend(assignment.iter().cloned());
            out.push((i, assignment));
            continue;
        }
        reserved.extend(named.into_iter().cloned());
        for pool in rigs.iter().filter_map(|r| pool_name(r)) {
            reserved.extend(members(pool).into_iter().filter(|m| avail(i, m) != Avail::Barred));
        }
    }
    out
}

impl<H: Host> Scheduler<H> {
    async fn load(handle: QueueHandle, host: H) -> ApiResult<Self> {
        let (active, paused, seq) = handle
            .store
            .call(|s| Ok((s.queue_active()?, s.queue_paused()?, s.queue_last_seq()?)))
            .await?;
        let own = handle.tx.clone();
        Ok(Self {
            handle,
            host,
            active: active
                .into_iter()
                .map(|row| Active {
                    row,
                    done_steps: 0,
                    cancel: None,
                    cancelled: None,
                    not_before: None,
                    started: None,
                })
                .collect(),
            paused: paused.into_iter().map(|p| (p.rig_id.clone(), p)).collect(),
            rates: HashMap::new(),
            seq: seq as u64,
            own,
        })
    }

    async fn run(mut self, mut rx: mpsc::Receiver<Msg>) {
        self.publish();
        let mut rigs = self.host.rig_changes();
        let mut bookings = self.host.booking_changes();
        let mut bookings_open = true;
        let mut tick = tokio::time::interval(RESCHEDULE_EVERY);
        tick.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Delay);
        let shutdown = self.host.shutdown().clone();
        let mut rigs_open = true;
        loop {
            tokio::select! {
                () = shutdown.cancelled() => break,
                msg = rx.recv() => match msg {
                    Some(m) => self.handle(m).await,
                    None => break,
                },
                r = rigs.recv(), if rigs_open => {
                    // A rig changed hands or appeared: look again (the tick covers the rest).
                    rigs_open = !matches!(r, Err(broadcast::error::RecvError::Closed));
                }
                b = bookings.recv(), if bookings_open => {
                    bookings_open = !matches!(b, Err(broadcast::error::RecvError::Closed));
                }
                _ = tick.tick() => {}
            }
            if !shutdown.is_cancelled() {
                self.schedule().await;
            }
            self.publish();
        }
        // Shutdown: the sessions are being stopped by the server; the runners' outcomes
        // (interrupted) are written if they arrive in time, otherwise at the next start.
        let deadline = tokio::time::sleep(crate::base::limits::SHUTDOWN_DRAIN);
        tokio::pin!(deadline);
        while self.active.iter().any(|a| a.row.state == ItemState::Running) {
            tokio::select! {
                () = &mut deadline => break,
                msg = rx.recv() => match msg {
                    Some(m @ (Msg::Ended { .. } | Msg::Started { .. })) => self.handle(m).await,
                    Some(_) => {}
                    None => break,
                },
            }
        }
    }

    /// What others read without asking the scheduler: `/metrics` `queue_length` (the items
    /// waiting: queued, not running) and the snapshot of the dashboard's overview.
    fn publish(&self) {
        let queued = self.active.iter().filter(|a| a.row.state == ItemState::Queued).count();
        self.handle.queued.store(queued, Ordering::Relaxed);
        let snapshot = Arc::new(self.snapshot());
        *self.handle.latest.lock().unwrap_or_else(PoisonError::into_inner) = Some(snapshot);
    }

    fn send(&self, event: v1::queue_event::Event) {
        let _ = self.handle.events.send(Arc::new(v1::QueueEvent { event: Some(event) }));
    }

    /// The members of every pool the active items name, one look at the host each.
    fn pool_members(&self) -> HashMap<String, Vec<String>> {
        let mut out: HashMap<String, Vec<String>> = HashMap::new();
        for pool in self
            .active
            .iter()
            .flat_map(|a| a.row.rigs.iter().filter_map(|r| pool_name(r)))
        {
            if !out.contains_key(pool) {
                out.insert(pool.to_string(), self.host.pool_members(pool));
            }
        }
        out
    }

    /// Per active item, the rigs its entries may run on: its named rigs and every member
    /// of its pools (and the pool entries themselves).
    fn covers(&self) -> Vec<BTreeSet<String>> {
        let pools = self.pool_members();
        self.active
            .iter()
            .map(|a| {
                let mut out: BTreeSet<String> = a.row.rigs.iter().cloned().collect();
                for p in a.row.rigs.iter().filter_map(|r| pool_name(r)) {
                    out.extend(pools.get(p).into_iter().flatten().cloned());
                }
                out
            })
            .collect()
    }

    /// 1 + queued items before index `i` sharing a rig with it (0 if not queued), given
    /// every item's [`Scheduler::covers`].
    fn position(&self, i: usize, covers: &[BTreeSet<String>]) -> u32 {
        if self.active[i].row.state != ItemState::Queued {
            return 0;
        }
        let ahead = (0..i)
            .filter(|k| self.active[*k].row.state == ItemState::Queued && !covers[*k].is_disjoint(&covers[i]))
            .count();
        1 + ahead as u32
    }

    fn proto_with(&self, i: usize, covers: &[BTreeSet<String>]) -> v1::QueueItem {
        item_proto(&self.active[i].row, self.position(i, covers), self.active[i].done_steps)
    }

    fn proto_at(&self, i: usize) -> v1::QueueItem {
        self.proto_with(i, &self.covers())
    }

    fn index(&self, id: i64) -> Option<usize> {
        self.active.iter().position(|a| a.row.id == id)
    }

    fn rigs(&self) -> Vec<v1::QueueRig> {
        let states = rig_states(&self.host);
        let mut ids: BTreeSet<String> = states.keys().cloned().collect();
        ids.extend(self.paused.keys().cloned());
        for a in &self.active {
            ids.extend(a.row.rigs.iter().cloned());
        }
        ids.into_iter()
            .map(|id| {
                let running = self
                    .active
                    .iter()
                    .find(|a| a.row.state == ItemState::Running && a.row.rigs.contains(&id));
                let queued = self
                    .active
                    .iter()
                    .filter(|a| a.row.state == ItemState::Queued && a.row.rigs.contains(&id))
                    .count() as u32;
                let paused = self.paused.get(&id);
                let blocked_by = match (running, paused, pool_name(&id)) {
                    (Some(_), _, _) => String::new(),
                    (None, Some(p), _) => format!("paused by `{}`", p.paused_by),
                    (None, None, Some(pool)) => format!("waits for a free rig of pool `{pool}`"),
                    (None, None, None) => rig_blocker(&states, &id).unwrap_or_default(),
                };
                v1::QueueRig {
                    rig_id: id.clone(),
                    paused: paused.is_some(),
                    running_item_id: running.map(|a| item_name(a.row.id)).unwrap_or_default(),
                    queued,
                    blocked_by,
                    paused_by: paused
                        .map(|p| {
                            if p.reason.is_empty() {
                                p.paused_by.clone()
                            } else {
                                format!("{} ({})", p.paused_by, p.reason)
                            }
                        })
                        .unwrap_or_default(),
                }
            })
            .collect()
    }

    fn snapshot(&self) -> v1::QueueSnapshot {
        v1::QueueSnapshot {
            items: {
                let covers = self.covers();
                (0..self.active.len()).map(|i| self.proto_with(i, &covers)).collect()
            },
            rigs: self.rigs(),
            seq: self.seq,
        }
    }

    /// Announces a committed transition.
    fn announce(&mut self, t: &TransitionRow, item: v1::QueueItem) {
        self.seq = t.seq as u64;
        self.send(v1::queue_event::Event::Transition(transition_proto(t, item)));
    }

    /// Commits a transition of active item `id`, updates memory and announces it; a
    /// finished item leaves the active list.
    async fn transition(
        &mut self,
        id: i64,
        expect: &'static [ItemState],
        to: ItemState,
        change: ItemChange,
        reason: String,
    ) -> ApiResult<v1::QueueItem> {
        let now = unix_now_ms();
        let why = reason.clone();
        let (row, t) = self
            .handle
            .store
            .call(move |s| s.queue_transition(id, expect, to, &change, &why, now))
            .await?;
        let item = match self.index(id) {
            Some(i) => {
                self.active[i].row = row.clone();
                let item = self.proto_at(i);
                if to.is_finished() {
                    self.active.remove(i);
                }
                item
            }
            None => item_proto(&row, 0, 0),
        };
        self.announce(&t, item.clone());
        Ok(item)
    }

    async fn handle(&mut self, msg: Msg) {
        match msg {
            Msg::Submit {
                submission,
                max_queued,
                reply,
            } => {
                let _ = reply.send(self.submit(submission, max_queued).await);
            }
            Msg::Cancel { id, by, reply } => {
                let _ = reply.send(self.cancel(id, by).await);
            }
            Msg::Move { id, position, reply } => {
                let _ = reply.send(self.move_item(id, position).await);
            }
            Msg::Pause { rig, pause, reply } => {
                let _ = reply.send(self.pause(rig, pause).await);
            }
            Msg::Subscribe { reply } => {
                let events = self.handle.events.subscribe();
                let _ = reply.send(Subscription {
                    snapshot: self.snapshot(),
                    events,
                });
            }
            Msg::Active { reply } => {
                let s = self.snapshot();
                let _ = reply.send((s.items, s.rigs));
            }
            Msg::Started {
                id,
                session_id,
                recording_id,
            } => {
                let (s, r) = (session_id.clone(), recording_id.clone());
                if let Err(e) = self.handle.store.call(move |st| st.queue_set_session(id, &s, &r)).await {
                    tracing::error!(item = %item_name(id), "recording the item's session failed: {e}");
                }
                if let Some(i) = self.index(id) {
                    self.active[i].row.session_id = session_id;
                    self.active[i].row.recording_id = recording_id;
                }
            }
            Msg::Progress {
                id,
                progress,
                done_steps,
            } => {
                if let Some(i) = self.index(id) {
                    self.active[i].done_steps = done_steps;
                    self.measure(i);
                    let total_steps = self.active[i].row.total_steps;
                    self.send(v1::queue_event::Event::Progress(v1::QueueProgress {
                        item_id: item_name(id),
                        progress: Some(progress),
                        done_steps,
                        total_steps,
                    }));
                }
            }
            Msg::Ended { id, outcome } => self.ended(id, outcome).await,
        }
    }

    async fn submit(&mut self, s: Submission, max_queued: u32) -> ApiResult<(v1::QueueItem, u32)> {
        let owner = s.item.owner.clone();
        let queued = self
            .active
            .iter()
            .filter(|a| a.row.owner == owner && a.row.state == ItemState::Queued)
            .count() as u32;
        if queued >= max_queued {
            return Err(ApiError::ResourceExhausted(format!(
                "`{owner}` has {queued} queued items, the limit of queued items per principal (--queue-max-queued {max_queued}): wait for some to run or cancel one"
            )));
        }
        let now = unix_now_ms();
        let new = s.item;
        let (row, t) = self.handle.store.call(move |st| st.queue_insert(&new, now)).await?;
        self.active.push(Active {
            row,
            done_steps: 0,
            cancel: None,
            cancelled: None,
            not_before: None,
            started: None,
        });
        let i = self.active.len() - 1;
        let item = self.proto_at(i);
        self.announce(&t, item.clone());
        let position = item.position;
        Ok((item, position))
    }

    async fn cancel(&mut self, id: i64, by: Canceller) -> ApiResult<v1::QueueItem> {
        let Some(i) = self.index(id) else {
            let row = self.handle.store.call(move |s| s.queue_get(id)).await?;
            return Err(match row {
                Some((r, _)) => ApiError::FailedPrecondition(format!(
                    "{} is {} already: only queued or running items can be cancelled",
                    item_name(id),
                    r.state.as_str()
                )),
                None => ApiError::NotFound(format!("no queue item {} (Queue.List lists them)", item_name(id))),
            });
        };
        let owner = self.active[i].row.owner.clone();
        if owner != by.name && !by.overrides_owners {
            return Err(ApiError::PermissionDenied(format!(
                "{} belongs to `{owner}`, not `{}`: only its owner or an admin may cancel it",
                item_name(id),
                by.name
            )));
        }
        let why = if owner == by.name {
            format!("cancelled by its owner `{}`", by.name)
        } else {
            format!(
                "cancelled by admin `{}` ({})",
                by.name,
                if by.reason.is_empty() {
                    "no reason given".to_string()
                } else {
                    format!("reason: {}", by.reason)
                }
            )
        };
        if self.active[i].row.state == ItemState::Running {
            // Its runner stops the session and reports Cancelled; the transition is then.
            let a = &mut self.active[i];
            a.cancelled = Some(Canceller { reason: why, ..by });
            if let Some(c) = &a.cancel {
                c.cancel();
            }
            return Ok(self.proto_at(i));
        }
        let change = ItemChange {
            finished_unix_ms: Some(unix_now_ms()),
            error: Some(why.clone()),
            cancelled_by: Some(by.name.clone()),
            ..ItemChange::default()
        };
        self.transition(id, &[ItemState::Queued], ItemState::Cancelled, change, why)
            .await
    }

    async fn move_item(&mut self, id: i64, position: u32) -> ApiResult<v1::QueueItem> {
        let Some(i) = self
            .index(id)
            .filter(|i| self.active[*i].row.state == ItemState::Queued)
        else {
            // One code per condition, as Get and Cancel: an unknown item is NOT_FOUND.
            let known = self.index(id).is_some() || self.handle.store.call(move |s| s.queue_get(id)).await?.is_some();
            if !known {
                return Err(ApiError::NotFound(format!(
                    "no queue item {} (Queue.List lists them)",
                    item_name(id)
                )));
            }
            return Err(ApiError::FailedPrecondition(format!(
                "{} is not queued: only queued items can be moved (Queue.List shows their states)",
                item_name(id)
            )));
        };
        let moving = self.active.remove(i);
        // Running items stay where they are; `position` counts queued items only.
        let queued_at: Vec<usize> = (0..self.active.len())
            .filter(|k| self.active[*k].row.state == ItemState::Queued)
            .collect();
        let at = queued_at.get(position as usize).copied().unwrap_or(self.active.len());
        self.active.insert(at, moving);
        let ids: Vec<i64> = self.active.iter().map(|a| a.row.id).collect();
        if let Err(e) = self.handle.store.call(move |s| s.queue_reorder(&ids)).await {
            // Memory must say what the store says: reload the order.
            tracing::error!("reordering the queue failed: {e}");
            return Err(e.into());
        }
        let snapshot = self.snapshot();
        self.send(v1::queue_event::Event::Reordered(snapshot));
        let k = self.index(id).unwrap_or(at);
        Ok(self.proto_at(k))
    }

    async fn pause(&mut self, rig: String, pause: Option<(String, String)>) -> ApiResult<v1::QueueRig> {
        let now = unix_now_ms();
        let (r, p) = (rig.clone(), pause.clone());
        self.handle
            .store
            .call(move |s| s.queue_set_paused(&r, p.as_ref().map(|(b, w)| (b.as_str(), w.as_str())), now))
            .await?;
        match pause {
            Some((by, reason)) => {
                self.paused.insert(
                    rig.clone(),
                    PausedRow {
                        rig_id: rig.clone(),
                        paused_by: by,
                        reason,
                    },
                );
            }
            None => {
                self.paused.remove(&rig);
            }
        }
        let state = self.rigs().into_iter().find(|r| r.rig_id == rig).unwrap_or_default();
        self.send(v1::queue_event::Event::Rig(state.clone()));
        Ok(state)
    }

    /// How long item `a` is expected to run on rig `rig`, ms (realtime: steps × τ;
    /// lockstep: steps at the rate measured there), with the margin.
    fn estimate_ms(&self, a: &Active, rig: &str, states: &HashMap<String, v1::RigState>) -> i64 {
        let steps = a.row.total_steps.saturating_sub(a.done_steps) as f64;
        let s = match states.get(rig).and_then(|s| s.info.as_ref()) {
            Some(i) if i.timing == v1::TimingMode::Realtime as i32 => steps * i.tau_s,
            _ => steps / self.rates.get(rig).copied().unwrap_or(DEFAULT_LOCKSTEP_STEPS_PER_S),
        };
        ((s + ESTIMATE_MARGIN.as_secs_f64()) * 1e3).min(i64::MAX as f64 / 4.0) as i64
    }

    /// Starts every item the rule allows now.
    async fn schedule(&mut self) {
        let states = rig_states(&self.host);
        let pools = self.pool_members();
        let now = Instant::now();
        let now_ms = unix_now_ms();
        let avail = |i: usize, r: &str| -> Avail {
            if self.paused.contains_key(r) {
                return Avail::Barred;
            }
            let a = &self.active[i];
            let end = now_ms + self.estimate_ms(a, r, &states);
            if self.host.booked(r, &a.row.owner, now_ms, end).is_some() {
                return Avail::Barred;
            }
            if rig_blocker(&states, r).is_some() {
                Avail::Busy
            } else {
                Avail::Free
            }
        };
        let starts = startable(
            self.active.iter().map(|a| {
                (
                    a.row.rigs.as_slice(),
                    a.row.state,
                    a.not_before.is_none_or(|t| t <= now),
                )
            }),
            |pool| pools.get(pool).cloned().unwrap_or_default(),
            avail,
        );
        let starts: Vec<(i64, Vec<String>)> = starts
            .into_iter()
            .map(|(i, rigs)| (self.active[i].row.id, rigs))
            .collect();
        for (id, rigs) in starts {
            if let Err(e) = self.start(id, rigs).await {
                tracing::error!(item = %item_name(id), "starting the item failed: {e}");
            }
        }
    }

    async fn start(&mut self, id: i64, rigs: Vec<String>) -> ApiResult<()> {
        let stored = self.handle.store.call(move |s| s.queue_get(id)).await?;
        let Some((_, bytes)) = stored else {
            return Err(ApiError::Internal(format!("{} vanished from the store", item_name(id))));
        };
        let protocol = match v1::Protocol::decode(bytes.as_slice()) {
            Ok(p) => p,
            Err(e) => {
                let why = format!("its stored protocol does not decode: {e}");
                let change = ItemChange {
                    finished_unix_ms: Some(unix_now_ms()),
                    error: Some(why.clone()),
                    ..ItemChange::default()
                };
                self.transition(id, &[ItemState::Queued], ItemState::Failed, change, why)
                    .await?;
                return Ok(());
            }
        };
        // On disk before the session exists: a crash from here on finds it running, on the
        // rigs it got.
        let change = ItemChange {
            started_unix_ms: Some(unix_now_ms()),
            rigs: Some(rigs),
            ..ItemChange::default()
        };
        self.transition(id, &[ItemState::Queued], ItemState::Running, change, String::new())
            .await?;
        let cancel = CancellationToken::new();
        let Some(i) = self.index(id) else { return Ok(()) };
        self.active[i].cancel = Some(cancel.clone());
        self.active[i].not_before = None;
        self.active[i].started = Some(Instant::now());
        let row = self.active[i].row.clone();
        let host = self.host.clone();
        let own = self.own.clone();
        tokio::spawn(async move {
            let reporter = runner::Reporter::new(id, own.clone());
            let outcome = runner::run(&host, &row, protocol, cancel, &reporter).await;
            let _ = own.send(Msg::Ended { id, outcome }).await;
        });
        Ok(())
    }

    /// The rate of running item `i` so far, as its rigs' rate (after a second of running).
    fn measure(&mut self, i: usize) {
        let a = &self.active[i];
        let Some(started) = a.started else { return };
        let elapsed_s = started.elapsed().as_secs_f64();
        if elapsed_s < 1.0 || a.done_steps == 0 {
            return;
        }
        let rate = a.done_steps as f64 / elapsed_s;
        for r in a.row.rigs.clone() {
            self.rates.insert(r, rate);
        }
    }

    async fn ended(&mut self, id: i64, outcome: Outcome) {
        let cancelled = self.index(id).and_then(|i| self.active[i].cancelled.clone());
        let now = unix_now_ms();
        let (to, change, reason) = match outcome {
            Outcome::NotStarted(e) => {
                // The rig was taken between the check and the session (or the session hub
                // is full): back in its place, tried again after a pause.
                let why = format!("could not start, waits again: {e}");
                let requested = self.index(id).map(|i| {
                    self.active[i].not_before = Some(Instant::now() + RETRY_AFTER);
                    self.active[i].cancel = None;
                    self.active[i].started = None;
                    self.active[i].row.requested.clone()
                });
                (
                    ItemState::Queued,
                    ItemChange {
                        rigs: requested,
                        ..ItemChange::default()
                    },
                    why,
                )
            }
            Outcome::Done { results } => (
                ItemState::Done,
                ItemChange {
                    finished_unix_ms: Some(now),
                    results: Some(encode_results(&results)),
                    ..ItemChange::default()
                },
                String::new(),
            ),
            Outcome::Failed { results, error } => match cancelled {
                Some(by) => (
                    ItemState::Cancelled,
                    ItemChange {
                        finished_unix_ms: Some(now),
                        results: Some(encode_results(&results)),
                        error: Some(by.reason.clone()),
                        cancelled_by: Some(by.name.clone()),
                        ..ItemChange::default()
                    },
                    by.reason,
                ),
                None => (
                    ItemState::Failed,
                    ItemChange {
                        finished_unix_ms: Some(now),
                        results: Some(encode_results(&results)),
                        error: Some(error.clone()),
                        ..ItemChange::default()
                    },
                    error,
                ),
            },
            Outcome::Interrupted { results, why } => (
                ItemState::Interrupted,
                ItemChange {
                    finished_unix_ms: Some(now),
                    results: Some(encode_results(&results)),
                    error: Some(why.clone()),
                    ..ItemChange::default()
                },
                why,
            ),
        };
        if let Err(e) = self.transition(id, &[ItemState::Running], to, change, reason).await {
            tracing::error!(item = %item_name(id), "recording the item's end failed: {e}");
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn rigs(r: &[&str]) -> Vec<String> {
        r.iter().map(|s| s.to_string()).collect()
    }

    fn none(_: &str) -> Vec<String> {
        Vec::new()
    }

    /// `free` rigs are Free, `paused` ones Barred, the rest Busy (for every item).
    fn avail<'a>(free: &'a [&str], paused: &'a [&str]) -> impl Fn(usize, &str) -> Avail + 'a {
        move |_, r| {
            if paused.contains(&r) {
                Avail::Barred
            } else if free.contains(&r) {
                Avail::Free
            } else {
                Avail::Busy
            }
        }
    }

    fn indexes(v: Vec<(usize, Vec<String>)>) -> Vec<usize> {
        v.into_iter().map(|(i, _)| i).collect()
    }

    #[test]
    fn a_multi_rig_item_reserves_its_rigs_so_later_items_cannot_overtake_it() {
        // X runs on sim-0; Y needs sim-0 and sim-1; Z needs sim-1 only and came after Y.
        let (x, y, z) = (rigs(&["sim-0"]), rigs(&["sim-0", "sim-1"]), rigs(&["sim-1"]));
        let items = [
            (x.as_slice(), ItemState::Running, true),
            (y.as_slice(), ItemState::Queued, true),
            (z.as_slice(), ItemState::Queued, true),
        ];
        // sim-1 is free, but Y waits for it: Z must not start.
        assert!(startable(items, none, avail(&["sim-1"], &[])).is_empty());
        // Without the reservation Z would take sim-1; with Y gone it may.
        let items = [
            (x.as_slice(), ItemState::Running, true),
            (z.as_slice(), ItemState::Queued, true),
        ];
        assert_eq!(
            startable(items, none, avail(&["sim-1"], &[])),
            vec![(1, rigs(&["sim-1"]))]
        );
    }

    #[test]
    fn fifo_per_rig_independent_rigs_in_parallel_and_paused_rigs_reserve_nothing() {
        let (a, b) = (rigs(&["sim-0"]), rigs(&["sim-1"]));
        let all = ["sim-0", "sim-1"];
        let items = [
            (a.as_slice(), ItemState::Queued, true),
            (a.as_slice(), ItemState::Queued, true),
            (b.as_slice(), ItemState::Queued, true),
        ];
        assert_eq!(indexes(startable(items, none, avail(&all, &[]))), vec![0, 2]);
        let ab = rigs(&["sim-0", "sim-1"]);
        let items = [
            (ab.as_slice(), ItemState::Queued, true),
            (b.as_slice(), ItemState::Queued, true),
        ];
        // sim-0 paused: the two-rig item steps aside, sim-1 serves the next.
        assert_eq!(indexes(startable(items, none, avail(&all, &["sim-0"]))), vec![1]);
        // An item that is not ready yet (retry pause) still holds its place.
        let items = [
            (a.as_slice(), ItemState::Queued, false),
            (a.as_slice(), ItemState::Queued, true),
        ];
        assert!(startable(items, none, avail(&all, &[])).is_empty());
    }

    #[test]
    fn pool_items_take_the_first_free_members_in_order_and_nothing_overtakes_them() {
        let pool = |_: &str| rigs(&["sim-0", "sim-1"]);
        let p = rigs(&["pool:std"]);
        let p2 = rigs(&["pool:std", "pool:std"]);
        let one = rigs(&["sim-1"]);
        // Three one-rig items on a free pool of two: the first two start, on sim-0 then
        // sim-1; the third waits.
        let items = [
            (p.as_slice(), ItemState::Queued, true),
            (p.as_slice(), ItemState::Queued, true),
            (p.as_slice(), ItemState::Queued, true),
        ];
        assert_eq!(
            startable(items, pool, avail(&["sim-0", "sim-1"], &[])),
            vec![(0, rigs(&["sim-0"])), (1, rigs(&["sim-1"]))]
        );
        // sim-0 runs an item: the next pool item takes sim-1.
        let running = rigs(&["sim-0"]);
        let items = [
            (running.as_slice(), ItemState::Running, true),
            (p.as_slice(), ItemState::Queued, true),
        ];
        assert_eq!(
            startable(items, pool, avail(&["sim-0", "sim-1"], &[])),
            vec![(1, rigs(&["sim-1"]))]
        );
        // An item wanting two rigs of the pool waits for both and reserves them: a later
        // item on sim-1 alone does not overtake it.
        let items = [
            (running.as_slice(), ItemState::Running, true),
            (p2.as_slice(), ItemState::Queued, true),
            (one.as_slice(), ItemState::Queued, true),
        ];
        assert!(startable(items, pool, avail(&["sim-0", "sim-1"], &[])).is_empty());
        // With both free it starts on both, in order.
        let items = [(p2.as_slice(), ItemState::Queued, true)];
        assert_eq!(
            startable(items, pool, avail(&["sim-0", "sim-1"], &[])),
            vec![(0, rigs(&["sim-0", "sim-1"]))]
        );
    }

    #[test]
    fn a_rig_barred_to_an_item_by_a_booking_is_neither_used_nor_reserved_by_it() {
        let pool = |_: &str| rigs(&["sim-0", "sim-1"]);
        let p = rigs(&["pool:std"]);
        let s0 = rigs(&["sim-0"]);
        // Item 0 (alice) is barred from sim-0 by bob's booking and sim-1 is busy; item 1 (bob)
        // wants sim-0: it starts, since item 0 reserves nothing it is barred from.
        let booked = |i: usize, r: &str| match (i, r) {
            (0, "sim-0") => Avail::Barred,
            (_, "sim-1") => Avail::Busy,
            _ => Avail::Free,
        };
        let items = [
            (p.as_slice(), ItemState::Queued, true),
            (s0.as_slice(), ItemState::Queued, true),
        ];
        assert_eq!(startable(items, pool, booked), vec![(1, rigs(&["sim-0"]))]);
        // A named rig barred by a booking: the item steps aside for later ones.
        let items = [
            (s0.as_slice(), ItemState::Queued, true),
            (s0.as_slice(), ItemState::Queued, true),
        ];
        let barred_first = |i: usize, _: &str| if i == 0 { Avail::Barred } else { Avail::Free };
        assert_eq!(indexes(startable(items, none, barred_first)), vec![1]);
    }
}
