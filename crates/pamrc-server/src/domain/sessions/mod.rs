//! Sessions: one owner thread per session runs its [`Engine`] over its leased rigs, fed by
//! a command channel (replies over oneshot). Steps go out on a broadcast channel (observers
//! that fall behind skip steps and are told how many; the loop never waits for them) and to
//! the recorder (bounded, blocking: never dropped).
//!
//! # Layout
//!
//! - this file: the registry ([`SessionHub`]: create, find, command, delete sessions).
//! - `request`: a validated CreateSession request ([`SessionRequest`]).
//! - `command`: what the hub says to a session's thread.
//! - `actor`: the session thread (phases, steps, training, recording, expiry).
//! - `snapshots`: the readout versions a session keeps (GetReadout `version`).
//! - [`live`]: the live bifurcation diagram the thread feeds.
//! - [`timing`]: control latency and step-start spread in HDR histograms.
//! - [`changes`]: what `WatchSessions` streams.

mod actor;
pub mod changes;
mod command;
pub mod live;
mod request;
mod snapshots;
pub mod timing;

pub use request::SessionRequest;

use std::collections::{BTreeMap, VecDeque};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::mpsc::{self, Sender};
use std::sync::{Arc, Mutex, MutexGuard, PoisonError};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use tokio::sync::{broadcast, oneshot, watch};

use actor::Actor;
use command::{Command, Sink};
use snapshots::ReadoutVersions;

use crate::base::error::{ApiError, ApiResult};
use crate::base::ids::SessionIds;
use crate::base::limits::{exhausted, over, Limits};
use crate::domain::rigs::{RigHub, SessionRigs};
use crate::state::jobs::Jobs;
use crate::state::recording::{Layout, Recorder, RecordingStore};
use pamrc_core::pam::noise;
use pamrc_core::reservoir::{Lambda, Readout};
use pamrc_core::session::{Engine, EngineConfig, LoadSchedule, PhaseSpec};
use pamrc_proto::v1;
use pamrc_rig::{Rig, RigInfo, RigReset};

/// Step events kept for observers that read slowly.
pub const STEP_BUFFER: usize = 4096;
/// Last steps of a session kept for a page that opens it later (an idle session's page
/// shows where it stopped, issue 24): the steps without their reservoir state and sensor
/// samples, about 200 bytes each, 0.4 MB per session at most.
pub const RECENT_STEPS: usize = 2000;
/// The last [`RECENT_STEPS`] steps of a session, oldest first (state and samples empty).
pub(crate) type RecentSteps = Arc<Mutex<VecDeque<Arc<v1::StepEvent>>>>;
/// Protocol events in flight to a RunProtocol client (steps beyond it are skipped).
pub const PROTOCOL_BUFFER: usize = 65_536;
/// Steps between progress events and session-info updates.
pub const PROGRESS_EVERY: u64 = 250;
/// The session thread checks for commands at least this often when idle.
const IDLE_POLL: Duration = Duration::from_millis(200);
/// How often the session thread looks for the outcome of its training job (it answers
/// commands meanwhile).
const TRAINING_POLL: Duration = Duration::from_millis(5);

/// Counters of a running session, updated at every step and read by `GetSession` (the
/// published info is refreshed only at phase boundaries and progress events).
#[derive(Debug, Default)]
struct Live {
    steps: AtomicU64,
    collected: AtomicU64,
}
/// Expired sessions kept for their owners to read why (GetSession, ListSessions) until
/// they delete them; past this the oldest go.
pub const MAX_EXPIRED_KEPT: usize = 64;
/// Expiry notices in flight to the server's announcer.
const EXPIRY_BUFFER: usize = 64;
/// Step events of a session.
pub type StepReceiver = broadcast::Receiver<Arc<v1::StepEvent>>;
/// Why a session failed for good, once it has.
pub type EndReceiver = watch::Receiver<Option<ApiError>>;

/// A session as the hub knows it.
struct Handle {
    owner: String,
    rig_infos: Vec<RigInfo>,
    tx: Sender<Command>,
    info: watch::Receiver<v1::SessionInfo>,
    steps: broadcast::Sender<Arc<v1::StepEvent>>,
    recent: RecentSteps,
    thread: Option<JoinHandle<()>>,
    live: Arc<Live>,
    /// Why the session failed for good (rig lost, storage full, ...); every stream of it
    /// ends with this.
    ended: watch::Receiver<Option<ApiError>>,
    diagram: watch::Receiver<Arc<live::Diagram>>,
    /// The control timing the session's thread measures.
    control: timing::ControlStats,
}

impl Handle {
    /// The published info with the live counters.
    fn info_now(&self) -> v1::SessionInfo {
        let mut info = self.info.borrow().clone();
        if info.state != v1::SessionStateKind::Deleted as i32 {
            info.steps = info.steps.max(self.live.steps.load(Ordering::Relaxed));
            info.collected = self.live.collected.load(Ordering::Relaxed);
        }
        info.control = self.control.summary();
        info
    }
}

/// Every session of the server.
pub struct SessionHub {
    rigs: Arc<RigHub>,
    store: RecordingStore,
    sessions: Mutex<BTreeMap<String, Handle>>,
    next: AtomicU64,
    limits: Arc<Limits>,
    jobs: Arc<Jobs>,
    ids: Option<SessionIds>,
    idle_timeout: Mutex<Option<Duration>>,
    /// SCHED_FIFO priority of the session threads created from now on (none: normal).
    realtime_priority: Mutex<Option<i32>>,
    expirations: broadcast::Sender<(String, String)>,
    changes: broadcast::Sender<v1::SessionChange>,
}

/// Whether a session's info says it expired.
fn is_expired(info: &v1::SessionInfo) -> bool {
    info.state == v1::SessionStateKind::Expired as i32
}

impl SessionHub {
    /// A hub with `limits`, training on `jobs`, its ids from `ids` (unique across restarts;
    /// `None`: `s1`, `s2`, ... from 1).
    pub fn with_limits(
        rigs: Arc<RigHub>,
        store: RecordingStore,
        limits: Arc<Limits>,
        jobs: Arc<Jobs>,
        ids: Option<SessionIds>,
    ) -> Arc<Self> {
        Arc::new(Self {
            rigs,
            store,
            sessions: Mutex::new(BTreeMap::new()),
            next: AtomicU64::new(1),
            limits,
            jobs,
            ids,
            idle_timeout: Mutex::new(None),
            realtime_priority: Mutex::new(None),
            expirations: broadcast::channel(EXPIRY_BUFFER).0,
            changes: broadcast::channel(changes::CHANGES_BUFFER).0,
        })
    }

    /// Sessions created from now on expire after `timeout` without a step or a call
    /// (none: never).
    pub fn set_idle_timeout(&self, timeout: Option<Duration>) {
        *self.idle_timeout.lock().unwrap_or_else(PoisonError::into_inner) = timeout;
    }

    /// Session threads created from now on ask for real-time scheduling (SCHED_FIFO at
    /// `priority`, 1..=99) so that nothing else on the host delays a step; where that is
    /// not permitted they log it once and run as normal threads (none: normal threads).
    pub fn set_realtime_priority(&self, priority: Option<i32>) {
        *self.realtime_priority.lock().unwrap_or_else(PoisonError::into_inner) = priority;
    }

    /// `(session id, message)` of every session that expires from now on.
    pub fn expirations(&self) -> broadcast::Receiver<(String, String)> {
        self.expirations.subscribe()
    }

    fn lock(&self) -> MutexGuard<'_, BTreeMap<String, Handle>> {
        self.sessions.lock().unwrap_or_else(PoisonError::into_inner)
    }

    /// Creates a session for `client` (blocking: leases and resets rigs).
    pub fn create(&self, client: &str, req: SessionRequest) -> ApiResult<v1::SessionInfo> {
        self.forget_expired_beyond(MAX_EXPIRED_KEPT);
        let max_sessions = self.limits.max_sessions;
        let running = self.lock().values().filter(|h| !is_expired(&h.info.borrow())).count();
        if running >= max_sessions {
            return Err(exhausted(
                "sessions of the server",
                running + 1,
                "max_sessions",
                max_sessions,
                "delete one (Sessions.DeleteSession)",
            ));
        }
        let id = match &self.ids {
            Some(ids) => ids.next()?,
            None => format!("s{}", self.next.fetch_add(1, Ordering::Relaxed)),
        };
        let mut rigs = self.rigs.take_for_session(&req.rig_ids, client, &id)?;
        match self.start(client, &id, &req, &mut rigs) {
            Ok((engine, recorder, infos)) => {
                let (info_tx, info_rx) = watch::channel(v1::SessionInfo::default());
                let (steps, _) = broadcast::channel(STEP_BUFFER);
                let recent: RecentSteps = Arc::new(Mutex::new(VecDeque::with_capacity(RECENT_STEPS)));
                let (tx, rx) = mpsc::channel();
                let live = Arc::new(Live::default());
                let (ended_tx, ended) = watch::channel(None);
                let (windows, diagram) = live::LiveWindows::new(infos[0].tau_s);
                let (timer, control) = timing::StepTimer::new();
                let priority = *self.realtime_priority.lock().unwrap_or_else(PoisonError::into_inner);
                let actor = Actor {
                    id: id.clone(),
                    owner: client.to_string(),
                    rig_ids: req.rig_ids.clone(),
                    tau_s: infos[0].tau_s,
                    engine,
                    rigs,
                    recorder,
                    info: info_tx,
                    steps: steps.clone(),
                    recent: recent.clone(),
                    queue: VecDeque::new(),
                    runs: BTreeMap::new(),
                    next_run: 0,
                    current: None,
                    error: String::new(),
                    closed: false,
                    hub_rigs: self.rigs.clone(),
                    live: live.clone(),
                    ended: ended_tx,
                    fatal: None,
                    max_queued_steps: self.limits.max_queued_steps,
                    max_online_work_per_s: self.limits.max_online_work_per_s,
                    snapshots: snapshots::Snapshots::new(
                        self.limits.max_readout_snapshots,
                        self.limits.readout_snapshot_every_steps,
                    ),
                    jobs: self.jobs.clone(),
                    training: None,
                    idle_timeout: *self.idle_timeout.lock().unwrap_or_else(PoisonError::into_inner),
                    last_activity: Instant::now(),
                    expirations: self.expirations.clone(),
                    changes: self.changes.clone(),
                    windows,
                    last_train: None,
                    timer,
                    notice: String::new(),
                    end_why: None,
                };
                actor.publish_info();
                let info = actor.info.borrow().clone();
                let thread = std::thread::Builder::new()
                    .name(format!("pamrc-session-{id}"))
                    .spawn(move || {
                        if let Some(p) = priority {
                            pamrc_rig::rtsched::raise_this_thread(p, &format!("session {}", actor.id));
                        }
                        actor.run(rx)
                    })
                    .map_err(|e| ApiError::Internal(format!("cannot start the session thread: {e}")))?;
                self.lock().insert(
                    id,
                    Handle {
                        owner: client.to_string(),
                        rig_infos: infos,
                        tx,
                        info: info_rx,
                        steps,
                        recent,
                        thread: Some(thread),
                        live,
                        ended,
                        diagram,
                        control,
                    },
                );
                let _ = self.changes.send(changes::change(
                    v1::SessionChangeKind::Created,
                    info.clone(),
                    None,
                    String::new(),
                ));
                Ok(info)
            }
            Err(e) => {
                self.rigs.return_from_session(&req.rig_ids, rigs);
                Err(e)
            }
        }
    }

    /// The engine a session of `req` on rigs `infos` gets, and its sensors: what a session
    /// checks of its settings against its rigs (sensors each rig has, clamp within their
    /// limits, the state dimension), also what `Queue.Submit` checks before an item waits.
    pub fn engine_for(&self, req: &SessionRequest, infos: &[RigInfo]) -> ApiResult<(Engine, Vec<String>)> {
        // No sensors named: the rigs' own (those of the first rig that every rig has), so
        // that a rig without, say, a resistance sensor runs with what it has.
        let sensors = if req.sensors.is_empty() {
            request::common_sensors(infos)
        } else {
            req.sensors.clone()
        };
        let engine = Engine::new(
            infos,
            EngineConfig {
                sensors: sensors.clone(),
                clamp_mpa: req.clamp_mpa,
                lambda: req.lambda.clone(),
                per_rig: req.per_rig.clone(),
            },
        )?;
        if engine.dim() > self.limits.max_state_dim {
            return Err(over(
                "state dimension (sensors x L x rigs)",
                engine.dim(),
                "max_state_dim",
                self.limits.max_state_dim,
            ));
        }
        Ok((engine, sensors))
    }

    fn start(
        &self,
        client: &str,
        id: &str,
        req: &SessionRequest,
        rigs: &mut SessionRigs,
    ) -> ApiResult<(Engine, Option<Recorder>, Vec<RigInfo>)> {
        if let Some(reset) = &req.reset {
            for (r, rig) in rigs.iter_mut().enumerate() {
                // Rig 0 gets the seed itself, so a one-rig session reproduces an in-process run.
                let seed = if r == 0 {
                    reset.seed
                } else {
                    noise::stream_seed(reset.seed, &format!("session-rig/{r}"))
                };
                rig.reset(&RigReset { seed, ..*reset })?;
            }
        }
        let infos: Vec<RigInfo> = rigs.iter().map(|r| r.info().clone()).collect();
        let (engine, sensors) = self.engine_for(req, &infos)?;
        let recorder = if req.record {
            let layout = Layout {
                rigs: req.rig_ids.clone(),
                sensors: infos
                    .iter()
                    .map(|i| i.sensors.iter().map(|s| s.name.clone()).collect())
                    .collect(),
                subsamples: infos.iter().map(|i| i.subsamples).collect(),
                outputs: infos.len(),
            };
            let settings = serde_json::json!({
                "owner": client,
                "rigs": infos,
                "sensors": sensors,
                "clamp_mpa": req.clamp_mpa,
                "rig_settings": (0..infos.len()).map(|k| serde_json::json!({
                    "rig": req.rig_ids[k],
                    "sensors": engine.config().sensors_of(k),
                    "clamp_mpa": engine.config().clamp_of(k),
                })).collect::<Vec<_>>(),
                "lambda": req.lambda,
                "reset": req.reset.map(|r| serde_json::json!({ "seed": r.seed, "tau_s": r.tau_s, "load_n": r.load_n })),
            });
            Some(self.store.start(id, layout, settings)?)
        } else {
            None
        };
        Ok((engine, recorder, infos))
    }

    fn with<T>(&self, id: &str, client: Option<&str>, f: impl FnOnce(&Handle) -> ApiResult<T>) -> ApiResult<T> {
        let sessions = self.lock();
        let h = sessions
            .get(id)
            .ok_or_else(|| ApiError::NotFound(format!("no session `{id}`; Sessions.ListSessions lists them")))?;
        if let Some(c) = client {
            if h.owner != c {
                return Err(ApiError::PermissionDenied(format!(
                    "session {id} belongs to {}, not {c}",
                    h.owner
                )));
            }
        }
        f(h)
    }

    fn send(&self, id: &str, client: &str, cmd: Command) -> ApiResult<()> {
        self.with(id, Some(client), |h| {
            let info = h.info.borrow();
            if is_expired(&info) {
                return Err(ApiError::FailedPrecondition(format!(
                    "{}; create a new session (and DeleteSession {id} to remove this one)",
                    info.error
                )));
            }
            drop(info);
            h.tx.send(cmd)
                .map_err(|_| ApiError::Unavailable(format!("session {id} has stopped")))
        })
    }

    /// Info of session `id`.
    pub fn info(&self, id: &str) -> ApiResult<v1::SessionInfo> {
        self.with(id, None, |h| Ok(h.info_now()))
    }

    /// Every session.
    pub fn list(&self) -> Vec<v1::SessionInfo> {
        self.lock().values().map(Handle::info_now).collect()
    }

    /// Step events of session `id`, and the watch that says why it failed for good (its
    /// streams end with that status).
    pub fn subscribe_with_end(&self, id: &str) -> ApiResult<(StepReceiver, EndReceiver)> {
        self.with(id, None, |h| Ok((h.steps.subscribe(), h.ended.clone())))
    }

    /// Whether a session records into `recording_id` now.
    pub fn records_into(&self, recording_id: &str) -> bool {
        self.lock()
            .values()
            .any(|h| h.info.borrow().recording_id == recording_id)
    }

    /// The rigs of session `id`.
    pub fn rig_infos(&self, id: &str) -> ApiResult<Vec<RigInfo>> {
        self.with(id, None, |h| Ok(h.rig_infos.clone()))
    }

    /// Session changes from now on (`Sessions.WatchSessions`).
    pub fn watch(&self) -> broadcast::Receiver<v1::SessionChange> {
        self.changes.subscribe()
    }

    /// The live closed-loop bifurcation diagram of session `id`.
    pub fn diagram(&self, id: &str) -> ApiResult<watch::Receiver<Arc<live::Diagram>>> {
        self.with(id, None, |h| Ok(h.diagram.clone()))
    }

    /// Step events of session `id` from now on, and its last [`RECENT_STEPS`] steps (without
    /// state and samples) before them; a step may be in both (subscribed first, so none is
    /// in neither): the receiver's events up to the last recent step's `n` are repeats.
    pub fn subscribe_with_recent(&self, id: &str) -> ApiResult<(StepReceiver, Vec<Arc<v1::StepEvent>>)> {
        self.with(id, None, |h| {
            let rx = h.steps.subscribe();
            let recent = h.recent.lock().unwrap_or_else(PoisonError::into_inner);
            Ok((rx, recent.iter().cloned().collect()))
        })
    }

    /// Queues phases; returns the first step index once queued.
    pub async fn run(
        &self,
        id: &str,
        client: &str,
        phases: Vec<(PhaseSpec, Option<Lambda>)>,
        wait: bool,
    ) -> ApiResult<(u64, Vec<v1::PhaseResult>)> {
        if phases.is_empty() {
            return Err(ApiError::InvalidArgument("no phases given: add at least one".into()));
        }
        let (reply, queued) = oneshot::channel();
        let (sink, done) = if wait {
            let (tx, rx) = oneshot::channel();
            (Sink::Reply(tx), Some(rx))
        } else {
            (Sink::None, None)
        };
        self.send(id, client, Command::Run { phases, sink, reply })?;
        let first = queued.await.map_err(|_| stopped(id))??;
        let results = match done {
            Some(rx) => rx.await.map_err(|_| stopped(id))??,
            None => Vec::new(),
        };
        Ok((first, results))
    }

    /// Queues a protocol whose events go to `tx`.
    pub async fn run_protocol(
        &self,
        id: &str,
        client: &str,
        phases: Vec<(PhaseSpec, Option<Lambda>)>,
        tx: tokio::sync::mpsc::Sender<Result<v1::ProtocolEvent, ApiError>>,
        steps: bool,
        state: bool,
    ) -> ApiResult<u64> {
        if phases.is_empty() {
            return Err(ApiError::InvalidArgument(
                "the protocol has no phases: add at least one".into(),
            ));
        }
        let (reply, queued) = oneshot::channel();
        self.send(
            id,
            client,
            Command::Run {
                phases,
                sink: Sink::Protocol {
                    tx,
                    steps,
                    state,
                    skipped: 0,
                },
                reply,
            },
        )?;
        queued.await.map_err(|_| stopped(id))?
    }

    /// Switches open/closed from the next step.
    pub async fn set_mode(&self, id: &str, client: &str, closed: bool) -> ApiResult<u64> {
        let (reply, rx) = oneshot::channel();
        self.send(id, client, Command::SetMode { closed, reply })?;
        rx.await.map_err(|_| stopped(id))?
    }

    /// Sets or schedules the load from the next step.
    pub async fn set_load(&self, id: &str, client: &str, schedule: LoadSchedule) -> ApiResult<u64> {
        let (reply, rx) = oneshot::channel();
        self.send(id, client, Command::SetLoad { schedule, reply })?;
        rx.await.map_err(|_| stopped(id))?
    }

    /// Sets or schedules the load of single rigs from the next step, all at one step: one
    /// entry per rig of the session (state order; `None`: that rig keeps its load).
    pub async fn set_loads(&self, id: &str, client: &str, loads: Vec<Option<LoadSchedule>>) -> ApiResult<u64> {
        let (reply, rx) = oneshot::channel();
        self.send(id, client, Command::SetLoads { loads, reply })?;
        rx.await.map_err(|_| stopped(id))?
    }

    /// Sets or schedules the load of rig `rig_id` of session `id` alone (`Rigs.SetLoad` on
    /// a rig of a session, the dashboard's load control); the session's other rigs keep
    /// theirs.
    pub async fn set_rig_load(&self, id: &str, client: &str, rig_id: &str, schedule: LoadSchedule) -> ApiResult<u64> {
        let infos = self.rig_infos(id)?;
        let k = infos
            .iter()
            .position(|r| r.id == rig_id)
            .ok_or_else(|| ApiError::InvalidArgument(format!("rig {rig_id} is not one of session {id}'s rigs")))?;
        let mut loads = vec![None; infos.len()];
        loads[k] = Some(schedule);
        self.set_loads(id, client, loads).await
    }

    /// Stops the running phase and the queue; `why` (who stopped it, e.g. `stopped by
    /// `ana``) is what WatchSessions and the session's callers are told.
    pub async fn stop(&self, id: &str, client: &str, why: String) -> ApiResult<v1::SessionInfo> {
        let (reply, rx) = oneshot::channel();
        self.send(id, client, Command::Stop { why, reply })?;
        rx.await.map_err(|_| stopped(id))?;
        self.info(id)
    }

    /// The readout of session `id`, current (`version` None) or a kept snapshot, with the
    /// versions the session keeps (`Ok(None)`: it has no readout yet).
    pub async fn readout(&self, id: &str, version: Option<u64>) -> ApiResult<Option<ReadoutVersions>> {
        let (reply, rx) = oneshot::channel();
        self.with(id, None, |h| {
            h.tx.send(Command::GetReadout { version, reply })
                .map_err(|_| stopped(id))
        })?;
        rx.await.map_err(|_| stopped(id))?
    }

    /// Sets the notice of session `id` for its watchers (empty: none), whoever owns it.
    pub fn notify(&self, id: &str, text: String) -> ApiResult<()> {
        self.with(id, None, |h| {
            h.tx.send(Command::Notice { text })
                .map_err(|_| ApiError::Unavailable(format!("session {id} has stopped")))
        })
    }

    /// Ends session `id` (whoever owns it) as an idle expiry does, for `why`: its runs are
    /// aborted with it, its recording finished, its rigs released; its streams end with it.
    pub fn end(&self, id: &str, why: String) -> ApiResult<()> {
        self.with(id, None, |h| {
            h.tx.send(Command::End { why })
                .map_err(|_| ApiError::Unavailable(format!("session {id} has stopped")))
        })
    }

    /// Replaces the readout of session `id`.
    pub async fn put_readout(&self, id: &str, client: &str, readout: Readout) -> ApiResult<()> {
        let (reply, rx) = oneshot::channel();
        self.send(id, client, Command::PutReadout { readout, reply })?;
        rx.await.map_err(|_| stopped(id))?
    }

    /// Stops and removes session `id`; its rigs go back, its recording is finished
    /// (blocking: joins the thread).
    pub fn delete(&self, id: &str, client: &str) -> ApiResult<()> {
        let handle = {
            let mut sessions = self.lock();
            let h = sessions
                .get(id)
                .ok_or_else(|| ApiError::NotFound(format!("no session `{id}`")))?;
            if h.owner != client {
                return Err(ApiError::PermissionDenied(format!(
                    "session {id} belongs to {}, not {client}",
                    h.owner
                )));
            }
            sessions.remove(id)
        };
        if let Some(mut h) = handle {
            let _ = h.tx.send(Command::Shutdown { reply: None });
            if let Some(t) = h.thread.take() {
                let _ = t.join();
            }
        }
        Ok(())
    }

    /// Stops every session (server shutdown): recordings are finished, rigs released.
    pub fn shutdown(&self) {
        let handles: Vec<Handle> = std::mem::take(&mut *self.lock()).into_values().collect();
        for mut h in handles {
            let _ = h.tx.send(Command::Shutdown { reply: None });
            if let Some(t) = h.thread.take() {
                let _ = t.join();
            }
        }
    }
}

impl SessionHub {
    /// Drops expired sessions past the `keep` most recent (their owners did not delete them).
    fn forget_expired_beyond(&self, keep: usize) {
        let mut sessions = self.lock();
        let mut expired: Vec<(u64, String)> = sessions
            .iter()
            .filter(|(_, h)| is_expired(&h.info.borrow()))
            .map(|(id, _)| (id.trim_start_matches('s').parse().unwrap_or(0), id.clone()))
            .collect();
        if expired.len() <= keep {
            return;
        }
        expired.sort();
        let drop_n = expired.len() - keep;
        for (_, id) in expired.into_iter().take(drop_n) {
            if let Some(mut h) = sessions.remove(&id) {
                if let Some(t) = h.thread.take() {
                    // The thread has ended (it expired); joining does not block.
                    let _ = t.join();
                }
            }
        }
    }
}

fn stopped(id: &str) -> ApiError {
    ApiError::Unavailable(format!("session {id} stopped while handling the request"))
}
