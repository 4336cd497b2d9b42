//! Sessions: one owner thread per session runs its [`Engine`] over its leased rigs, fed by
//! a command channel (replies over oneshot). Steps go out on a broadcast channel (observers
//! that fall behind skip steps and are told how many; the loop never waits for them) and to
//! the recorder (bounded, blocking: never dropped).

pub mod changes;
pub mod live;
pub mod timing;

use std::collections::{BTreeMap, VecDeque};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::mpsc::{self, Receiver, RecvTimeoutError, Sender};
use std::sync::{Arc, Mutex, MutexGuard, PoisonError};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use tokio::sync::{broadcast, oneshot, watch};

use super::error::{ApiError, ApiResult};
use super::ids::SessionIds;
use super::jobs::{JobHandle, Jobs};
use super::limits::{exhausted, over, Limits};
use super::recording::{Layout, Recorder, RecordingStore, Row};
use super::rigs::{RigHub, SessionRigs};
use pamrc_core::pam::noise;
use pamrc_core::reservoir::metrics::nmse;
use pamrc_core::reservoir::{Lambda, Readout, PAPER_CLAMP_MPA};
use pamrc_core::session::{
    check_target_mix, Engine, EngineConfig, LoadSchedule, PhaseKind, PhaseSpec, RigSettings, StepOutcome, TrainReport,
    TrainingOutcome,
};
use pamrc_proto::v1;
use pamrc_rig::{Rig, RigInfo, RigReset};

/// Step events kept for observers that read slowly.
pub const STEP_BUFFER: usize = 4096;
/// Protocol events in flight to a RunProtocol client (steps beyond it are skipped).
pub const PROTOCOL_BUFFER: usize = 65_536;
/// Steps between progress events and session-info updates.
pub const PROGRESS_EVERY: u64 = 250;
/// Most sessions one server runs by default ([`Limits::max_sessions`] sets it).
pub const MAX_SESSIONS: usize = super::limits::MAX_SESSIONS;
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
/// The default sensors of a session: all four of the twin.
pub const DEFAULT_SENSORS: [&str; 4] = ["pressure", "length", "load", "resistance"];

/// A validated session request.
#[derive(Debug, Clone, PartialEq)]
pub struct SessionRequest {
    /// Rigs, in state order.
    pub rig_ids: Vec<String>,
    /// Sensors.
    pub sensors: Vec<String>,
    /// Clamp, MPa.
    pub clamp_mpa: [f64; 2],
    /// Ridge setting.
    pub lambda: Lambda,
    /// Record the steps.
    pub record: bool,
    /// Reset the rigs first: seed, τ, load.
    pub reset: Option<RigReset>,
    /// Per rig, in state order (empty: every rig takes the session's sensors and clamp).
    pub per_rig: Vec<RigSettings>,
}

/// A clamp range from its proto fields: both 0 = `default`; finite with min < max.
fn clamp_range(min_mpa: f64, max_mpa: f64, default: [f64; 2], what: &str) -> ApiResult<[f64; 2]> {
    let clamp_mpa = if min_mpa == 0.0 && max_mpa == 0.0 {
        default
    } else {
        [min_mpa, max_mpa]
    };
    let [lo, hi] = clamp_mpa;
    if !(lo.is_finite() && hi.is_finite() && lo < hi) {
        return Err(ApiError::InvalidArgument(format!(
            "{what}clamp range must be finite with min < max, got [{lo}, {hi}]"
        )));
    }
    Ok(clamp_mpa)
}

/// The per-rig settings of a proto request, in `rig_ids` order (empty when it names none).
fn per_rig_settings(r: &v1::CreateSessionRequest) -> ApiResult<Vec<RigSettings>> {
    if r.rig_settings.is_empty() {
        return Ok(Vec::new());
    }
    let mut per_rig = vec![RigSettings::default(); r.rig_ids.len()];
    let mut seen = vec![false; r.rig_ids.len()];
    for s in &r.rig_settings {
        let k = r.rig_ids.iter().position(|id| *id == s.rig_id).ok_or_else(|| {
            ApiError::InvalidArgument(format!(
                "rig_settings names rig `{}`, which is not one of the session's rig_ids; name one of {:?}",
                s.rig_id, r.rig_ids
            ))
        })?;
        if std::mem::replace(&mut seen[k], true) {
            return Err(ApiError::InvalidArgument(format!(
                "rig_settings names rig `{}` twice; give one entry per rig",
                s.rig_id
            )));
        }
        let what = format!("rig_settings of `{}`: ", s.rig_id);
        per_rig[k] = RigSettings {
            sensors: (!s.sensors.is_empty()).then(|| s.sensors.clone()),
            clamp_mpa: (s.clamp_min_mpa != 0.0 || s.clamp_max_mpa != 0.0)
                .then(|| clamp_range(s.clamp_min_mpa, s.clamp_max_mpa, PAPER_CLAMP_MPA, &what))
                .transpose()?,
        };
    }
    Ok(per_rig)
}

impl SessionRequest {
    /// Validates a proto request.
    pub fn from_proto(r: &v1::CreateSessionRequest) -> ApiResult<Self> {
        if r.rig_ids.is_empty() {
            return Err(ApiError::InvalidArgument(
                "rig_ids is empty: name at least one rig (Rigs.ListRigs)".into(),
            ));
        }
        let sensors: Vec<String> = if r.sensors.is_empty() {
            DEFAULT_SENSORS.iter().map(|s| s.to_string()).collect()
        } else {
            r.sensors.clone()
        };
        let clamp_mpa = clamp_range(r.clamp_min_mpa, r.clamp_max_mpa, PAPER_CLAMP_MPA, "")?;
        for (name, v) in [("tau_s", r.tau_s), ("load_n", r.load_n)] {
            if !v.is_finite() || v < 0.0 {
                return Err(ApiError::InvalidArgument(format!(
                    "{name} must be finite and >= 0 (0 keeps the rig's), got {v}"
                )));
            }
        }
        let reset = r.reset_seed.map(|seed| RigReset {
            seed,
            tau_s: (r.tau_s > 0.0).then_some(r.tau_s),
            load_n: (r.load_n > 0.0).then_some(r.load_n),
        });
        Ok(Self {
            rig_ids: r.rig_ids.clone(),
            sensors,
            clamp_mpa,
            lambda: super::convert::ridge(r.ridge.as_ref())?,
            record: r.record,
            reset,
            per_rig: per_rig_settings(r)?,
        })
    }
}

/// Where a run's outcome goes.
enum Sink {
    /// Nobody waits.
    None,
    /// `Run { wait }` / `Train`: the phase results when the run ends.
    Reply(oneshot::Sender<ApiResult<Vec<v1::PhaseResult>>>),
    /// `RunProtocol`: every event.
    Protocol {
        tx: tokio::sync::mpsc::Sender<Result<v1::ProtocolEvent, ApiError>>,
        steps: bool,
        state: bool,
        skipped: u64,
    },
}

enum Command {
    Run {
        phases: Vec<(PhaseSpec, Option<Lambda>)>,
        sink: Sink,
        reply: oneshot::Sender<ApiResult<u64>>,
    },
    SetMode {
        closed: bool,
        reply: oneshot::Sender<ApiResult<u64>>,
    },
    SetLoad {
        schedule: LoadSchedule,
        reply: oneshot::Sender<ApiResult<u64>>,
    },
    /// Schedules per rig (state order; `None`: the rig keeps its load), from one step.
    SetLoads {
        loads: Vec<Option<LoadSchedule>>,
        reply: oneshot::Sender<ApiResult<u64>>,
    },
    Stop {
        reply: oneshot::Sender<()>,
    },
    GetReadout {
        reply: oneshot::Sender<Option<Readout>>,
    },
    PutReadout {
        readout: Readout,
        reply: oneshot::Sender<ApiResult<()>>,
    },
    Shutdown {
        reply: Option<oneshot::Sender<()>>,
    },
}

/// Step events of a session.
pub type StepReceiver = broadcast::Receiver<Arc<v1::StepEvent>>;
/// Why a session failed for good, once it has.
pub type EndReceiver = watch::Receiver<Option<ApiError>>;

/// A session as the hub knows it.
struct Handle {
    owner: String,
    rig_ids: Vec<String>,
    rig_infos: Vec<RigInfo>,
    tx: Sender<Command>,
    info: watch::Receiver<v1::SessionInfo>,
    steps: broadcast::Sender<Arc<v1::StepEvent>>,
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
    /// An empty hub over `rigs`, recording into `store`.
    pub fn new(rigs: Arc<RigHub>, store: RecordingStore) -> Arc<Self> {
        let limits = Arc::new(Limits::default());
        // A pool of one thread cannot fail to start but for an exhausted process.
        #[allow(clippy::expect_used, reason = "startup of a one-thread pool")]
        let jobs = Jobs::new(&Limits {
            job_threads: 1,
            ..Limits::default()
        })
        .expect("a one-thread job pool starts");
        Self::with_limits(rigs, store, limits, jobs, None)
    }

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
                    jobs: self.jobs.clone(),
                    training: None,
                    idle_timeout: *self.idle_timeout.lock().unwrap_or_else(PoisonError::into_inner),
                    last_activity: Instant::now(),
                    expirations: self.expirations.clone(),
                    changes: self.changes.clone(),
                    windows,
                    last_train: None,
                    timer,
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
                        rig_ids: req.rig_ids,
                        rig_infos: infos,
                        tx,
                        info: info_rx,
                        steps,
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
        let engine = Engine::new(
            &infos,
            EngineConfig {
                sensors: req.sensors.clone(),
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
                "sensors": req.sensors,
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

    /// The owner of session `id`.
    pub fn owner(&self, id: &str) -> ApiResult<String> {
        self.with(id, None, |h| Ok(h.owner.clone()))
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

    /// Step events of session `id`.
    pub fn subscribe(&self, id: &str) -> ApiResult<broadcast::Receiver<Arc<v1::StepEvent>>> {
        self.with(id, None, |h| Ok(h.steps.subscribe()))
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

    /// Stops the running phase and the queue.
    pub async fn stop(&self, id: &str, client: &str) -> ApiResult<v1::SessionInfo> {
        let (reply, rx) = oneshot::channel();
        self.send(id, client, Command::Stop { reply })?;
        rx.await.map_err(|_| stopped(id))?;
        self.info(id)
    }

    /// The readout of session `id`.
    pub async fn readout(&self, id: &str) -> ApiResult<Option<Readout>> {
        let (reply, rx) = oneshot::channel();
        self.with(id, None, |h| {
            h.tx.send(Command::GetReadout { reply }).map_err(|_| stopped(id))
        })?;
        rx.await.map_err(|_| stopped(id))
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

    /// The session using rig `rig`, if any, with its owner.
    pub fn session_of_rig(&self, rig: &str) -> Option<(String, String)> {
        self.lock()
            .iter()
            .find(|(_, h)| h.rig_ids.iter().any(|r| r == rig) && !is_expired(&h.info.borrow()))
            .map(|(id, h)| (id.clone(), h.owner.clone()))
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

struct QueuedPhase {
    run: u64,
    index: u32,
    spec: PhaseSpec,
    lambda: Option<Lambda>,
}

struct RunState {
    sink: Sink,
    results: Vec<v1::PhaseResult>,
    remaining: usize,
}

struct Current {
    phase: QueuedPhase,
    step: u64,
    first_step: u64,
    label: Arc<str>,
    /// (ŷ, target) per output for the OPEN-phase NMSE.
    pairs: Vec<(Vec<f64>, Vec<f64>)>,
}

struct Actor {
    id: String,
    owner: String,
    rig_ids: Vec<String>,
    tau_s: f64,
    engine: Engine,
    rigs: SessionRigs,
    recorder: Option<Recorder>,
    info: watch::Sender<v1::SessionInfo>,
    steps: broadcast::Sender<Arc<v1::StepEvent>>,
    queue: VecDeque<QueuedPhase>,
    runs: BTreeMap<u64, RunState>,
    next_run: u64,
    current: Option<Current>,
    error: String,
    /// Whether the last step ran closed loop.
    closed: bool,
    hub_rigs: Arc<RigHub>,
    live: Arc<Live>,
    /// Why the session failed for good; set once, read by every stream of the session.
    ended: watch::Sender<Option<ApiError>>,
    /// The same, for the refusal of later runs.
    fatal: Option<ApiError>,
    max_queued_steps: u64,
    jobs: Arc<Jobs>,
    /// The training of the running TRAIN phase, on the job pool.
    training: Option<JobHandle<TrainingOutcome>>,
    /// Expire after this long without a step or a command (none: never).
    idle_timeout: Option<Duration>,
    /// The last step or command.
    last_activity: Instant,
    expirations: broadcast::Sender<(String, String)>,
    changes: broadcast::Sender<v1::SessionChange>,
    /// The closed-loop windows of the live bifurcation diagram.
    windows: live::LiveWindows,
    last_train: Option<v1::TrainResponse>,
    /// Control latency and step-start spread of every step (no allocation per step).
    timer: Box<timing::StepTimer>,
}

fn phase_kind_proto(k: PhaseKind) -> v1::PhaseKind {
    match k {
        PhaseKind::Washout => v1::PhaseKind::Washout,
        PhaseKind::Collect => v1::PhaseKind::Collect,
        PhaseKind::Train => v1::PhaseKind::Train,
        PhaseKind::Open => v1::PhaseKind::Open,
        PhaseKind::Closed => v1::PhaseKind::Closed,
    }
}

fn phase_kind_name(k: PhaseKind) -> &'static str {
    match k {
        PhaseKind::Washout => "washout",
        PhaseKind::Collect => "collect",
        PhaseKind::Train => "train",
        PhaseKind::Open => "open",
        PhaseKind::Closed => "closed",
    }
}

fn train_proto(r: &TrainReport) -> v1::TrainResponse {
    v1::TrainResponse {
        train_nmse: r.train_nmse.clone(),
        validation_nmse: r.validation_nmse,
        lambda: r.lambda,
        rows: r.rows,
    }
}

impl Actor {
    fn publish_info(&self) {
        let busy = self.current.is_some() || !self.queue.is_empty();
        let state = if self.fatal.is_some() || (!self.error.is_empty() && !busy) {
            v1::SessionStateKind::Failed
        } else if busy {
            v1::SessionStateKind::Running
        } else {
            v1::SessionStateKind::Idle
        };
        let cfg = self.engine.config();
        let info = v1::SessionInfo {
            session_id: self.id.clone(),
            owner: self.owner.clone(),
            rig_ids: self.rig_ids.clone(),
            sensors: cfg.sensors.clone(),
            state_dim: self.engine.dim() as u32,
            outputs: self.engine.outputs() as u32,
            state: state as i32,
            steps: self.engine.steps(),
            collected: self.engine.collected(),
            has_readout: self.engine.readout().is_some(),
            closed_loop: self.closed,
            recording_id: self.recorder.as_ref().map(|r| r.id().to_string()).unwrap_or_default(),
            error: self.error.clone(),
            queued_phases: (self.queue.len() + usize::from(self.current.is_some())) as u32,
            clamp_min_mpa: cfg.clamp_mpa[0],
            clamp_max_mpa: cfg.clamp_mpa[1],
            phase: self.current.as_ref().map(|c| c.label.to_string()).unwrap_or_default(),
            phase_kind: self
                .current
                .as_ref()
                .map_or(v1::PhaseKind::Unspecified, |c| phase_kind_proto(c.phase.spec.kind))
                as i32,
            last_train: self.last_train.clone(),
            rig_settings: self
                .rig_ids
                .iter()
                .enumerate()
                .map(|(k, rig_id)| {
                    let [lo, hi] = cfg.clamp_of(k);
                    v1::RigSettings {
                        rig_id: rig_id.clone(),
                        sensors: cfg.sensors_of(k).to_vec(),
                        clamp_min_mpa: lo,
                        clamp_max_mpa: hi,
                    }
                })
                .collect(),
            // Filled by the hub when read (Handle::info_now), from the timer's histograms.
            control: None,
        };
        self.info.send_replace(info);
    }

    fn run(mut self, rx: Receiver<Command>) {
        loop {
            // Commands first: between any two steps.
            let idle = self.current.is_none() && self.queue.is_empty();
            if idle {
                self.timer.gap();
            }
            let cmd = if idle {
                match rx.recv_timeout(IDLE_POLL) {
                    Ok(c) => Some(c),
                    Err(RecvTimeoutError::Timeout) => {
                        if let Some(t) = self.idle_timeout.filter(|t| self.last_activity.elapsed() >= *t) {
                            return self.expire(t);
                        }
                        None
                    }
                    Err(RecvTimeoutError::Disconnected) => break,
                }
            } else if self.training.is_some() {
                match rx.recv_timeout(TRAINING_POLL) {
                    Ok(c) => Some(c),
                    Err(RecvTimeoutError::Timeout) => None,
                    Err(RecvTimeoutError::Disconnected) => break,
                }
            } else {
                rx.try_recv().ok()
            };
            if let Some(cmd) = cmd {
                self.last_activity = Instant::now();
                if !self.handle(cmd) {
                    break;
                }
                continue;
            }
            if !idle {
                self.last_activity = Instant::now();
            }
            if let Err(e) = self.advance() {
                self.timer.gap();
                self.fail_current(e);
            }
        }
        self.timer.flush_now();
        self.finish();
    }

    /// No step and no call for `timeout`: the recording is finished, the rigs go back, the
    /// info says EXPIRED and why, and the owner's streams are told (through the server's
    /// announcer, [`SessionHub::expirations`]). The hub keeps the session's handle (and
    /// with it the step channel, so its streams end with the notice, not before it).
    fn expire(mut self, timeout: Duration) {
        let why = format!(
            "session {} of `{}` expired: no steps and no calls for {} (the server's --session-idle-timeout); its rigs were released and its recording finished",
            self.id,
            self.owner,
            humantime::format_duration(Duration::from_secs(timeout.as_secs().max(1)))
        );
        tracing::info!(session = %self.id, "{why}");
        if let Some(rec) = self.recorder.take() {
            if let Err(e) = rec.finish() {
                tracing::error!(session = %self.id, "finishing the recording failed: {e}");
            }
        }
        let rigs = std::mem::take(&mut self.rigs);
        self.hub_rigs.return_from_session(&self.rig_ids, rigs);
        let mut info = self.info.borrow().clone();
        info.state = v1::SessionStateKind::Expired as i32;
        info.error = why.clone();
        self.info.send_replace(info);
        let _ = self.expirations.send((self.id.clone(), why));
    }

    /// Handles one command; false = shut down.
    fn handle(&mut self, cmd: Command) -> bool {
        match cmd {
            Command::Run { phases, sink, reply } => {
                if let Err(e) = self.accept(&phases) {
                    let _ = reply.send(Err(e));
                    return true;
                }
                let run = self.next_run;
                self.next_run += 1;
                let n = phases.len();
                for (index, (spec, lambda)) in phases.into_iter().enumerate() {
                    self.queue.push_back(QueuedPhase {
                        run,
                        index: index as u32,
                        spec,
                        lambda,
                    });
                }
                if let Sink::Protocol { tx, .. } = &sink {
                    let _ = tx.try_send(Ok(v1::ProtocolEvent {
                        event: Some(v1::protocol_event::Event::Started(self.info.borrow().clone())),
                    }));
                }
                self.runs.insert(
                    run,
                    RunState {
                        sink,
                        results: Vec::new(),
                        remaining: n,
                    },
                );
                self.error.clear();
                // Info first: the caller reads it as soon as it hears back.
                self.publish_info();
                let _ = reply.send(Ok(self.engine.steps()));
            }
            Command::SetMode { closed, reply } => {
                let r = if self
                    .current
                    .as_ref()
                    .is_some_and(|c| c.phase.spec.kind != PhaseKind::Train)
                {
                    self.engine.set_mode(closed).map_err(ApiError::from)
                } else {
                    Err(ApiError::FailedPrecondition(
                        "no phase is running: run an OPEN or CLOSED phase (Sessions.Run) and switch during it".into(),
                    ))
                };
                let _ = reply.send(r);
            }
            Command::SetLoad { schedule, reply } => {
                let _ = reply.send(self.engine.set_load(schedule).map_err(ApiError::from));
            }
            Command::SetLoads { loads, reply } => {
                let _ = reply.send(self.engine.set_loads(&loads).map_err(ApiError::from));
            }
            Command::Stop { reply } => {
                self.abort_all(ApiError::FailedPrecondition(format!("session {} was stopped", self.id)));
                self.announce(v1::SessionChangeKind::Stopped, None, "stopped by StopSession".into());
                let _ = reply.send(());
            }
            Command::GetReadout { reply } => {
                let _ = reply.send(self.engine.readout().cloned());
            }
            Command::PutReadout { readout, reply } => {
                let r = self.engine.set_readout(readout).map_err(ApiError::from);
                self.publish_info();
                let _ = reply.send(r);
            }
            Command::Shutdown { reply } => {
                self.abort_all(ApiError::Unavailable(format!("session {} was deleted", self.id)));
                if let Some(r) = reply {
                    let _ = r.send(());
                }
                return false;
            }
        }
        true
    }

    /// Runs the next step (or the whole train phase) of the queue.
    fn advance(&mut self) -> ApiResult<()> {
        if self.current.is_none() {
            let Some(next) = self.queue.pop_front() else {
                return Ok(());
            };
            if let Err(e) = self.engine.begin_phase(&next.spec) {
                self.fail_run(next.run, e.into());
                return Ok(());
            }
            let label: Arc<str> = Arc::from(next.spec.label.as_str());
            self.current = Some(Current {
                first_step: self.engine.steps(),
                phase: next,
                step: 0,
                label,
                pairs: Vec::new(),
            });
            self.publish_info();
            self.announce(v1::SessionChangeKind::PhaseStarted, None, String::new());
        }
        if self
            .current
            .as_ref()
            .is_some_and(|c| c.phase.spec.kind == PhaseKind::Train)
        {
            return self.advance_training();
        }
        let Some(cur) = self.current.as_mut() else {
            return Ok(());
        };
        if cur.step >= cur.phase.spec.steps {
            return self.end_phase(None);
        }
        let i = cur.step;
        let mut refs: Vec<&mut dyn Rig> = self.rigs.iter_mut().map(|r| r as &mut dyn Rig).collect();
        let out = self.engine.step(&mut refs, &cur.phase.spec, i)?;
        let late = out.samples.iter().filter(|s| s.flags.late).count() as u64;
        self.timer.after_step(&self.rigs, late);
        let switched = out.closed != self.closed;
        self.closed = out.closed;
        cur.step += 1;
        if cur.phase.spec.kind == PhaseKind::Open && !out.y_hat.is_empty() && !out.target.is_empty() {
            let outputs = out.y_hat.len().min(out.target.len());
            cur.pairs.resize_with(outputs, Default::default);
            for (k, (y, t)) in cur.pairs.iter_mut().enumerate() {
                y.push(out.y_hat[k]);
                t.push(out.target[k]);
            }
        }
        let kind = cur.phase.spec.kind;
        let label = cur.label.clone();
        let (run, index, done, total) = (cur.phase.run, cur.phase.index, cur.step, cur.phase.spec.steps);
        self.emit(&out, kind, &label, run)?;
        self.live.steps.store(self.engine.steps(), Ordering::Relaxed);
        self.live.collected.store(self.engine.collected(), Ordering::Relaxed);
        if switched {
            self.publish_info();
            self.announce(v1::SessionChangeKind::ModeSwitched, None, String::new());
        }
        if done % PROGRESS_EVERY == 0 || done == total {
            if let Some(RunState {
                sink: Sink::Protocol { tx, .. },
                ..
            }) = self.runs.get(&run)
            {
                let p = v1::Progress {
                    phase_index: index,
                    label: label.to_string(),
                    done_steps: done,
                    total_steps: total,
                };
                let _ = tx.try_send(Ok(v1::ProtocolEvent {
                    event: Some(v1::protocol_event::Event::Progress(p)),
                }));
            }
            self.publish_info();
        }
        if done == total {
            self.end_phase(None)?;
        }
        Ok(())
    }

    /// Refuses a run that the session cannot take: it failed for good, the steps queued
    /// would pass `max_queued_steps`, or a COLLECT would mix training targets.
    fn accept(&self, phases: &[(PhaseSpec, Option<Lambda>)]) -> ApiResult<()> {
        if let Some(f) = &self.fatal {
            return Err(ApiError::FailedPrecondition(format!(
                "session {} failed: {f}; delete it (Sessions.DeleteSession) and create a new one",
                self.id
            )));
        }
        let running = self
            .current
            .as_ref()
            .map_or(0, |c| c.phase.spec.steps.saturating_sub(c.step));
        let queued = self.queue.iter().fold(running, |n, q| n.saturating_add(q.spec.steps));
        let asked = phases.iter().fold(0u64, |n, (p, _)| n.saturating_add(p.steps));
        if queued.saturating_add(asked) > self.max_queued_steps {
            return Err(exhausted(
                &format!("steps queued in session {} ({queued} already, {asked} asked)", self.id),
                queued.saturating_add(asked),
                "max_queued_steps",
                self.max_queued_steps,
                "wait for the queued phases to run, or stop them (Sessions.StopSession)",
            ));
        }
        // The training target after everything queued so far, then each new COLLECT.
        let mut target = self.engine.training_target();
        let mut rows = self.engine.collected();
        let earlier = self
            .current
            .iter()
            .map(|c| &c.phase.spec)
            .chain(self.queue.iter().map(|q| &q.spec));
        for p in earlier.filter(|p| p.kind == PhaseKind::Collect) {
            rows = if p.new_training_set { p.steps } else { rows + p.steps };
            target = Some(p.target);
        }
        for (p, _) in phases.iter().filter(|(p, _)| p.kind == PhaseKind::Collect) {
            check_target_mix(target, rows, p)?;
            rows = if p.new_training_set { p.steps } else { rows + p.steps };
            target = Some(p.target);
        }
        Ok(())
    }

    /// The TRAIN phase: its fit runs on the job pool while this thread answers commands.
    fn advance_training(&mut self) -> ApiResult<()> {
        // No commands while the readout is fitted: the next step is not measured against
        // the last one before it.
        self.timer.gap();
        match self.training.as_mut() {
            None => {
                let lambda = self.current.as_ref().and_then(|c| c.phase.lambda.clone());
                let job = self.engine.training(lambda.as_ref());
                match self.jobs.submit(&self.owner, "training", move |cancel| {
                    job.run(cancel).map_err(ApiError::from)
                }) {
                    Ok(h) => self.training = Some(h),
                    Err(e) => {
                        // Not the session's fault: the run ends, the session goes on.
                        if let Some(run) = self.current.take().map(|c| c.phase.run) {
                            self.fail_run(run, e);
                        }
                    }
                }
                Ok(())
            }
            Some(h) => match h.try_take() {
                None => Ok(()),
                Some(outcome) => {
                    self.training = None;
                    match outcome.and_then(|o| self.engine.finish_training(o).map_err(ApiError::from)) {
                        Ok(report) => self.end_phase(Some(train_proto(&report))),
                        Err(e) => {
                            if let Some(run) = self.current.take().map(|c| c.phase.run) {
                                self.fail_run(run, e);
                            }
                            Ok(())
                        }
                    }
                }
            },
        }
    }

    fn emit(&mut self, out: &StepOutcome, kind: PhaseKind, label: &Arc<str>, run: u64) -> ApiResult<()> {
        let wants_protocol = matches!(
            self.runs.get(&run),
            Some(RunState {
                sink: Sink::Protocol { steps: true, .. },
                ..
            })
        );
        if self.steps.receiver_count() > 0 || wants_protocol {
            let event = v1::StepEvent {
                n: out.n,
                phase: label.to_string(),
                phase_kind: phase_kind_proto(kind) as i32,
                closed: out.closed,
                u_mpa: out.u_mpa.clone(),
                y_hat: out.y_hat.clone(),
                target: out.target.clone(),
                load_n: out.load_n.clone(),
                state: out.state.clone(),
                samples: out
                    .samples
                    .iter()
                    .zip(&self.rigs)
                    .map(|(s, rig)| {
                        let mut m = pamrc_rig::wire::samples_to_proto(s);
                        m.start_unix_ns = rig.last_timing().map_or(0, |t| t.start_unix_ns);
                        m
                    })
                    .collect(),
                skipped: 0,
                server_time_unix_ns: changes::unix_now_ns(),
                decimated: 0,
                replayed: false,
            };
            if let Some(RunState {
                sink:
                    Sink::Protocol {
                        tx,
                        steps: true,
                        state,
                        skipped,
                    },
                ..
            }) = self.runs.get_mut(&run)
            {
                let mut e = event.clone();
                if !*state {
                    e.state.clear();
                    e.samples.clear();
                }
                e.skipped = *skipped;
                match tx.try_send(Ok(v1::ProtocolEvent {
                    event: Some(v1::protocol_event::Event::Step(e)),
                })) {
                    Ok(()) => *skipped = 0,
                    Err(_) => *skipped += 1,
                }
            }
            if self.steps.receiver_count() > 0 {
                let _ = self.steps.send(Arc::new(event));
            }
        }
        if let (Some(u), Some(load)) = (out.u_mpa.first(), out.load_n.first()) {
            self.windows.push(out.n, out.closed, *u, *load);
        }
        if let Some(rec) = &self.recorder {
            let k = self.engine.outputs();
            rec.record(Row {
                n: out.n,
                t_s: out.n as f64 * self.tau_s,
                phase: label.clone(),
                phase_kind: phase_kind_name(kind),
                closed: out.closed,
                u_mpa: out.u_mpa.clone(),
                load_n: out.load_n.clone(),
                y_hat: (0..k).map(|i| out.y_hat.get(i).copied()).collect(),
                target: (0..k).map(|i| out.target.get(i).copied()).collect(),
                samples: out.samples.iter().map(|s| s.values.clone()).collect(),
            })?;
        }
        Ok(())
    }

    fn end_phase(&mut self, train: Option<v1::TrainResponse>) -> ApiResult<()> {
        let Some(cur) = self.current.take() else { return Ok(()) };
        // A caller told of the phase's end reads timing that includes its last step.
        self.timer.flush_now();
        // NMSE per output (paper Eq. 8), and their mean for the single-value field.
        let output_nmse: Vec<f64> = cur
            .pairs
            .iter()
            .filter(|(y, _)| y.len() > 1)
            .map(|(y, t)| nmse(y, t))
            .collect();
        let nmse_open = (!output_nmse.is_empty() && output_nmse.iter().all(|v| v.is_finite()))
            .then(|| output_nmse.iter().sum::<f64>() / output_nmse.len() as f64);
        let output_nmse = if nmse_open.is_some() { output_nmse } else { Vec::new() };
        let result = v1::PhaseResult {
            index: cur.phase.index,
            label: cur.label.to_string(),
            kind: phase_kind_proto(cur.phase.spec.kind) as i32,
            first_step: cur.first_step,
            steps: self.engine.steps() - cur.first_step,
            train,
            nmse: nmse_open,
            output_nmse,
        };
        if result.train.is_some() {
            self.last_train = result.train.clone();
        }
        let announced = result.clone();
        let run = cur.phase.run;
        if let Some(state) = self.runs.get_mut(&run) {
            if let Sink::Protocol { tx, .. } = &state.sink {
                let _ = tx.blocking_send(Ok(v1::ProtocolEvent {
                    event: Some(v1::protocol_event::Event::PhaseDone(result.clone())),
                }));
            }
            state.results.push(result);
            state.remaining -= 1;
        }
        // The info goes out before the waiter hears of the end, so a GetSession right after
        // a Run(wait) or a protocol's `finished` sees the phase over.
        self.publish_info();
        self.announce(v1::SessionChangeKind::PhaseEnded, Some(announced), String::new());
        if self.runs.get(&run).is_some_and(|s| s.remaining == 0) {
            if let Some(state) = self.runs.remove(&run) {
                self.complete_run(state, Ok(()));
            }
        }
        Ok(())
    }

    fn complete_run(&self, state: RunState, outcome: Result<(), ApiError>) {
        match state.sink {
            Sink::None => {}
            Sink::Reply(tx) => {
                let _ = tx.send(outcome.map(|()| state.results));
            }
            Sink::Protocol { tx, .. } => {
                let event = match outcome {
                    Ok(()) => Ok(v1::ProtocolEvent {
                        event: Some(v1::protocol_event::Event::Finished(self.info.borrow().clone())),
                    }),
                    Err(e) => Err(e),
                };
                let _ = tx.blocking_send(event);
            }
        }
    }

    /// The running phase failed: its run ends with the error, its queued phases are dropped.
    fn fail_current(&mut self, e: ApiError) {
        let run = self
            .current
            .take()
            .map(|c| c.phase.run)
            .or_else(|| self.queue.front().map(|q| q.run));
        match run {
            Some(run) => self.fail_run(run, e.clone()),
            None => {
                tracing::warn!(session = %self.id, "step failed: {e}");
                self.error = e.to_string();
                self.publish_info();
                self.announce(v1::SessionChangeKind::Failed, None, e.to_string());
            }
        }
        if let Some(t) = self.training.take() {
            t.cancel.cancel();
        }
        // A lost rig, a recording that cannot be written, a server fault: the session cannot
        // go on. Every queued run ends, every stream of the session ends with the reason, and
        // later runs are refused.
        if matches!(
            e,
            ApiError::Unavailable(_) | ApiError::Internal(_) | ApiError::ResourceExhausted(_)
        ) {
            tracing::warn!(session = %self.id, "session failed: {e}");
            self.fatal = Some(e.clone());
            self.abort_all(e.clone());
            // The info says FAILED before any stream hears why.
            self.publish_info();
            self.ended.send_replace(Some(e));
        }
        self.publish_info();
    }

    /// Run `run` ends with `e`: its queued phases are dropped and its waiter told.
    fn fail_run(&mut self, run: u64, e: ApiError) {
        tracing::warn!(session = %self.id, "phase failed: {e}");
        self.error = e.to_string();
        self.queue.retain(|q| q.run != run);
        let detail = e.to_string();
        if let Some(state) = self.runs.remove(&run) {
            self.complete_run(state, Err(e));
        }
        self.publish_info();
        self.announce(v1::SessionChangeKind::Failed, None, detail);
    }

    fn abort_all(&mut self, e: ApiError) {
        if let Some(t) = self.training.take() {
            t.cancel.cancel();
        }
        self.current = None;
        self.queue.clear();
        for (_, state) in std::mem::take(&mut self.runs) {
            self.complete_run(state, Err(e.clone()));
        }
        self.publish_info();
    }

    fn finish(mut self) {
        if let Some(rec) = self.recorder.take() {
            if let Err(e) = rec.finish() {
                tracing::error!(session = %self.id, "finishing the recording failed: {e}");
            }
        }
        let rigs = std::mem::take(&mut self.rigs);
        self.hub_rigs.return_from_session(&self.rig_ids, rigs);
        let mut info = self.info.borrow().clone();
        info.state = v1::SessionStateKind::Deleted as i32;
        self.info.send_replace(info);
        self.announce(v1::SessionChangeKind::Deleted, None, String::new());
    }
}
