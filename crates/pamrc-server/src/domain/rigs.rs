//! The rigs a server sees: discovery over zenoh, live status and telemetry fan-out, control
//! grants (who may command a rig through this server), and the leased [`RemoteRig`]
//! handles that sessions and direct stepping use.
//!
//! One owner: [`RigHub`] holds all of it behind one lock that is never held across a
//! network call; blocking calls (connect, step, reset) run on the caller's blocking thread.

pub mod pools;
pub mod status;

use std::collections::BTreeMap;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Mutex, MutexGuard, PoisonError};
use std::time::{Duration, Instant};

use tokio::sync::broadcast;
use zenoh::pubsub::Subscriber;
use zenoh::{Session, Wait};

use crate::base::error::{ApiError, ApiResult};
use pamrc_proto::v1;
use pamrc_rig::remote::fetch_info;
use pamrc_rig::topics::RigTopics;
use pamrc_rig::wire::{self as proto, RigDescriptor};
use pamrc_rig::{RemoteOptions, RemoteRig, Rig, RigInfo, RigPresence, RigReset, RigWatcher, StepCommand, StepSamples};

/// Checks a rig reset's settings, the one rule for `Rigs.ResetRig` and a session's reset
/// (`CreateSessionRequest.reset_seed`): τ, when given, finite and > 0 s; the load, when
/// given, finite and >= 0 N (whether the rig takes it is the rig's own load range).
pub fn check_reset(reset: &RigReset) -> ApiResult<()> {
    if let Some(tau) = reset.tau_s {
        if !(tau.is_finite() && tau > 0.0) {
            return Err(ApiError::InvalidArgument(format!(
                "tau_s must be a finite number of seconds > 0, got {tau}"
            )));
        }
    }
    if let Some(load) = reset.load_n {
        if !(load.is_finite() && load >= 0.0) {
            return Err(ApiError::InvalidArgument(format!(
                "load_n must be a finite number of newtons >= 0, got {load}"
            )));
        }
    }
    Ok(())
}

/// Samples kept per rig for telemetry subscribers that fall behind (older ones are skipped).
pub const SAMPLES_BUFFER: usize = 1024;
/// Rig changes kept for slow watchers.
pub const CHANGES_BUFFER: usize = 256;
/// Default grant time to live.
pub const DEFAULT_GRANT_TTL_MS: u32 = 30_000;
/// Grant time to live bounds.
pub const GRANT_TTL_RANGE_MS: (u32, u32) = (100, 600_000);
/// Deadline of the `info` query of a rig that appeared.
const INFO_TIMEOUT: Duration = Duration::from_secs(2);
/// How often the discovery thread checks for shutdown.
const DISCOVERY_POLL: Duration = Duration::from_millis(100);

/// A rig's samples as the server received them.
#[derive(Debug, Clone, PartialEq)]
pub struct TimedSamples {
    /// What the rig sent.
    pub samples: v1::StepSamples,
    /// The server's wall-clock time of reception, ns since the Unix epoch.
    pub server_time_unix_ns: u64,
}

struct Telemetry {
    steps: AtomicU64,
    /// The rig's next step index (the last seen seq + 1; 0 after a reset).
    next_seq: AtomicU64,
    load_bits: AtomicU64,
    tx: broadcast::Sender<Arc<TimedSamples>>,
    /// Steps seen flagged late.
    late: AtomicU64,
    /// From the rig's status: watchdog trips so far, and whether it holds its safe pressure.
    watchdog_trips: AtomicU64,
    watchdog_tripped: AtomicBool,
    /// The rig's lease holder as the rig last reported it (`info`, `status`): any
    /// controller on the network, this server included.
    controller: Mutex<String>,
    /// Whether that holder is another controller than this server.
    foreign: AtomicBool,
}

impl Telemetry {
    fn controller(&self) -> String {
        self.controller.lock().unwrap_or_else(PoisonError::into_inner).clone()
    }

    fn set_controller(&self, holder: &str, ours: &str) {
        *self.controller.lock().unwrap_or_else(PoisonError::into_inner) = holder.to_string();
        self.foreign
            .store(!holder.is_empty() && holder != ours, Ordering::Relaxed);
    }
}

struct Grant {
    holder: String,
    ttl_ms: u32,
    expires: Instant,
    /// Taken implicitly by a session or a direct step on a free rig (not by AcquireRig):
    /// it ends with the session.
    implicit: bool,
}

struct Entry {
    descriptor: RigDescriptor,
    online: bool,
    telemetry: Arc<Telemetry>,
    _samples: Option<Subscriber<()>>,
    _status: Option<Subscriber<()>>,
    grant: Option<Grant>,
    session_id: Option<String>,
    /// The leased handle, while no session has it.
    controller: Option<RemoteRig>,
    /// Set by `SetLoad` without a session: sent with the next direct step.
    pending_load: Option<f64>,
}

impl Entry {
    /// The grant holder, if the grant is live (a session keeps its grants alive).
    fn holder(&self, now: Instant) -> Option<&str> {
        self.grant
            .as_ref()
            .filter(|g| self.session_id.is_some() || g.expires > now)
            .map(|g| g.holder.as_str())
    }

    /// Why `client` cannot have rig `id` while `holder` holds it, and what frees it.
    fn held_by(&self, id: &str, holder: &str, now: Instant) -> ApiError {
        let why = match (&self.session_id, &self.grant) {
            (Some(session), _) => format!(
                "rig {id} is used by session {session} of client `{holder}`; it stays held until that session is deleted (Sessions.DeleteSession, by `{holder}`)"
            ),
            (None, Some(g)) => format!(
                "rig {id} is held by client `{holder}` for another {:.0} s unless renewed; wait for the grant to end or ask `{holder}` to release it",
                g.expires.saturating_duration_since(now).as_secs_f64()
            ),
            (None, None) => format!("rig {id} is held by client `{holder}`"),
        };
        ApiError::PermissionDenied(why)
    }

    fn state(&self, _id: &str, now: Instant) -> v1::RigState {
        let controller = self.telemetry.controller();
        // A rig leased by another controller shows that holder: it is not free here.
        let holder = match self.holder(now) {
            Some(h) => h.to_string(),
            None if self.telemetry.foreign.load(Ordering::Relaxed) => controller.clone(),
            None => String::new(),
        };
        let mut info = v1::RigInfo::from(&self.descriptor);
        info.lease_holder = controller.clone();
        v1::RigState {
            info: Some(info),
            online: self.online,
            load_n: f64::from_bits(self.telemetry.load_bits.load(Ordering::Relaxed)),
            holder,
            session_id: self.session_id.clone().unwrap_or_default(),
            steps_seen: self.telemetry.steps.load(Ordering::Relaxed),
            controller,
            late_steps: self.telemetry.late.load(Ordering::Relaxed),
            watchdog_trips: self.telemetry.watchdog_trips.load(Ordering::Relaxed),
            watchdog_tripped: self.telemetry.watchdog_tripped.load(Ordering::Relaxed),
        }
    }

    /// Refuses `client` a rig that another controller on the network leases (unless this
    /// server holds a grant of it, which means its own lease is the rig's).
    fn foreign_lease(&self, id: &str, now: Instant) -> ApiResult<()> {
        if self.holder(now).is_none() && self.telemetry.foreign.load(Ordering::Relaxed) {
            return Err(ApiError::PermissionDenied(format!(
                "rig {id} is leased by controller `{}` (another server or controller on the network); it is free once that lease is released or expires",
                self.telemetry.controller()
            )));
        }
        Ok(())
    }
}

/// What a session takes from the hub: the leased rigs, in the session's order.
pub type SessionRigs = Vec<RemoteRig>;

/// The server's view of the rigs.
pub struct RigHub {
    session: Session,
    prefix: String,
    holder: String,
    rigs: Mutex<BTreeMap<String, Entry>>,
    changes: broadcast::Sender<v1::RigChange>,
    stop: Arc<AtomicBool>,
}

impl RigHub {
    /// Starts discovery of the rigs under `prefix` on `session`; `holder` names this server
    /// in the rigs' leases.
    pub fn start(session: Session, prefix: &str, holder: &str) -> ApiResult<Arc<Self>> {
        let (changes, _) = broadcast::channel(CHANGES_BUFFER);
        let hub = Arc::new(Self {
            session,
            prefix: prefix.to_string(),
            holder: holder.to_string(),
            rigs: Mutex::new(BTreeMap::new()),
            changes,
            stop: Arc::new(AtomicBool::new(false)),
        });
        let watcher = RigWatcher::new(&hub.session, prefix)?;
        let weak = Arc::downgrade(&hub);
        let stop = hub.stop.clone();
        std::thread::Builder::new()
            .name("pamrc-discovery".into())
            .spawn(move || {
                while !stop.load(Ordering::Relaxed) {
                    let Some(event) = watcher.recv_timeout(DISCOVERY_POLL) else {
                        continue;
                    };
                    let Some(hub) = weak.upgrade() else { break };
                    match event {
                        RigPresence::Appeared(id) => hub.appeared(&id),
                        RigPresence::Vanished(id) => hub.vanished(&id),
                    }
                }
            })
            .map_err(|e| ApiError::Internal(format!("cannot start discovery: {e}")))?;
        Ok(hub)
    }

    /// Stops discovery.
    pub fn shutdown(&self) {
        self.stop.store(true, Ordering::Relaxed);
    }

    fn lock(&self) -> MutexGuard<'_, BTreeMap<String, Entry>> {
        self.rigs.lock().unwrap_or_else(PoisonError::into_inner)
    }

    fn announce(&self, kind: v1::RigChangeKind, state: v1::RigState) {
        self.announce_why(kind, state, String::new());
    }

    fn announce_why(&self, kind: v1::RigChangeKind, state: v1::RigState, reason: String) {
        // No watcher is not an error.
        let _ = self.changes.send(v1::RigChange {
            kind: kind as i32,
            rig: Some(state),
            reason,
        });
    }

    fn appeared(&self, id: &str) {
        let (descriptor, lease) = match fetch_info(&self.session, &self.prefix, id, INFO_TIMEOUT) {
            Ok(d) => d,
            Err(e) => {
                tracing::warn!(rig = id, "rig appeared but its info failed: {e}");
                return;
            }
        };
        let known = self.lock().get(id).map(|e| e.telemetry.clone());
        let telemetry = known.unwrap_or_else(|| {
            Arc::new(Telemetry {
                steps: AtomicU64::new(0),
                next_seq: AtomicU64::new(0),
                load_bits: AtomicU64::new(f64::NAN.to_bits()),
                tx: broadcast::channel(SAMPLES_BUFFER).0,
                controller: Mutex::new(String::new()),
                foreign: AtomicBool::new(false),
                late: AtomicU64::new(0),
                watchdog_trips: AtomicU64::new(0),
                watchdog_tripped: AtomicBool::new(false),
            })
        });
        telemetry.set_controller(&lease.holder, &self.holder);
        let status = match self.subscribe_status_zenoh(id, telemetry.clone()) {
            Ok(s) => Some(s),
            Err(e) => {
                tracing::warn!(rig = id, "cannot subscribe to status: {e}");
                None
            }
        };
        let subscriber = match self.subscribe_samples_zenoh(id, telemetry.clone()) {
            Ok(s) => Some(s),
            Err(e) => {
                tracing::warn!(rig = id, "cannot subscribe to samples: {e}");
                None
            }
        };
        let now = Instant::now();
        let state = {
            let mut rigs = self.lock();
            let entry = rigs.entry(id.to_string()).or_insert_with(|| Entry {
                descriptor: descriptor.clone(),
                online: true,
                telemetry,
                _samples: None,
                _status: None,
                grant: None,
                session_id: None,
                controller: None,
                pending_load: None,
            });
            entry.descriptor = descriptor;
            entry.online = true;
            entry._samples = subscriber;
            entry._status = status;
            entry.state(id, now)
        };
        tracing::info!(rig = id, "rig appeared");
        self.announce(v1::RigChangeKind::Appeared, state);
    }

    fn vanished(&self, id: &str) {
        let now = Instant::now();
        let state = {
            let mut rigs = self.lock();
            let Some(entry) = rigs.get_mut(id) else { return };
            entry.online = false;
            entry._samples = None;
            entry._status = None;
            entry.telemetry.set_controller("", &self.holder);
            // The lease is gone with the rig.
            entry.controller = None;
            entry.state(id, now)
        };
        tracing::info!(rig = id, "rig vanished");
        self.announce(v1::RigChangeKind::Disappeared, state);
    }

    fn subscribe_samples_zenoh(&self, id: &str, t: Arc<Telemetry>) -> ApiResult<Subscriber<()>> {
        let topics = RigTopics::new(&self.prefix, id).map_err(|e| ApiError::InvalidArgument(e.to_string()))?;
        self.session
            .declare_subscriber(topics.samples())
            .callback(move |sample| {
                let Ok(msg) = proto::decode::<v1::StepSamples>("StepSamples", &sample.payload().to_bytes()) else {
                    return;
                };
                let server_time_unix_ns = crate::base::clock::unix_now_ns();
                t.steps.fetch_add(1, Ordering::Relaxed);
                if msg.late {
                    t.late.fetch_add(1, Ordering::Relaxed);
                }
                t.next_seq.store(msg.seq + 1, Ordering::Relaxed);
                t.load_bits.store(msg.load_n.to_bits(), Ordering::Relaxed);
                let _ = t.tx.send(Arc::new(TimedSamples {
                    samples: msg,
                    server_time_unix_ns,
                }));
            })
            .wait()
            .map_err(|e| ApiError::Unavailable(format!("samples subscriber for {id}: {e}")))
    }

    /// Waits up to `timeout` for every rig of `ids` to be online; returns those still missing.
    pub fn wait_for(&self, ids: &[String], timeout: Duration) -> Vec<String> {
        let deadline = Instant::now() + timeout;
        loop {
            let missing: Vec<String> = {
                let rigs = self.lock();
                ids.iter()
                    .filter(|id| !rigs.get(*id).is_some_and(|e| e.online))
                    .cloned()
                    .collect()
            };
            if missing.is_empty() || Instant::now() >= deadline {
                return missing;
            }
            #[allow(
                clippy::disallowed_methods,
                reason = "a polling pause on a blocking thread, not async code"
            )]
            std::thread::sleep(Duration::from_millis(20));
        }
    }

    /// Every rig with its live status.
    pub fn list(&self) -> Vec<v1::RigState> {
        let now = Instant::now();
        self.lock().iter().map(|(id, e)| e.state(id, now)).collect()
    }

    /// Rig changes from now on.
    pub fn watch(&self) -> broadcast::Receiver<v1::RigChange> {
        self.changes.subscribe()
    }

    /// The samples of rig `id` from now on.
    pub fn samples(&self, id: &str) -> ApiResult<broadcast::Receiver<Arc<TimedSamples>>> {
        self.lock()
            .get(id)
            .map(|e| e.telemetry.tx.subscribe())
            .ok_or_else(|| not_found(id))
    }

    /// Info of rig `id`.
    pub fn info(&self, id: &str) -> ApiResult<RigInfo> {
        self.lock()
            .get(id)
            .map(|e| e.descriptor.info.clone())
            .ok_or_else(|| not_found(id))
    }

    /// Known rig ids.
    pub fn ids(&self) -> Vec<String> {
        self.lock().keys().cloned().collect()
    }

    /// Grants rig `id` to `client` if free, expired or already theirs.
    pub fn acquire(&self, id: &str, client: &str, ttl_ms: u32) -> ApiResult<v1::RigGrant> {
        let ttl = grant_ttl(ttl_ms)?;
        let now = Instant::now();
        let state = {
            let mut rigs = self.lock();
            let e = rigs.get_mut(id).ok_or_else(|| not_found(id))?;
            if !e.online {
                return Err(ApiError::Unavailable(format!("rig {id} is offline")));
            }
            if let Some(h) = e.holder(now) {
                if h != client {
                    return Err(e.held_by(id, h, now));
                }
            }
            e.foreign_lease(id, now)?;
            e.grant = Some(Grant {
                holder: client.to_string(),
                ttl_ms: ttl,
                expires: now + Duration::from_millis(ttl.into()),
                implicit: false,
            });
            e.state(id, now)
        };
        self.announce(v1::RigChangeKind::Granted, state);
        Ok(v1::RigGrant {
            rig_id: id.to_string(),
            holder: client.to_string(),
            ttl_ms: ttl,
        })
    }

    /// Extends `client`'s grant of rig `id`.
    pub fn renew(&self, id: &str, client: &str, ttl_ms: u32) -> ApiResult<v1::RigGrant> {
        let ttl = grant_ttl(ttl_ms)?;
        let now = Instant::now();
        let mut rigs = self.lock();
        let e = rigs.get_mut(id).ok_or_else(|| not_found(id))?;
        match e.holder(now) {
            Some(h) if h == client => {
                let implicit = e.grant.as_ref().is_some_and(|g| g.implicit);
                e.grant = Some(Grant {
                    holder: client.into(),
                    ttl_ms: ttl,
                    expires: now + Duration::from_millis(ttl.into()),
                    implicit,
                });
                Ok(v1::RigGrant {
                    rig_id: id.into(),
                    holder: client.into(),
                    ttl_ms: ttl,
                })
            }
            Some(h) => Err(ApiError::PermissionDenied(format!(
                "rig {id} is held by {h}, not {client}"
            ))),
            None => Err(ApiError::FailedPrecondition(format!(
                "{client} holds no grant of rig {id} (expired?); acquire it again"
            ))),
        }
    }

    /// Ends `client`'s grant of rig `id` (and the server's lease on the rig, unless a
    /// session uses it), with the reason watchers are told (an admin's force-release).
    pub fn release_why(&self, id: &str, client: &str, reason: String) -> ApiResult<()> {
        let now = Instant::now();
        let (state, controller) = {
            let mut rigs = self.lock();
            let e = rigs.get_mut(id).ok_or_else(|| not_found(id))?;
            match e.holder(now) {
                Some(h) if h == client => {}
                Some(h) => {
                    return Err(ApiError::PermissionDenied(format!(
                        "rig {id} is held by {h}, not {client}"
                    )))
                }
                None => return Ok(()),
            }
            if let Some(s) = &e.session_id {
                return Err(ApiError::FailedPrecondition(format!(
                    "rig {id} is used by session {s}; delete the session first"
                )));
            }
            e.grant = None;
            (e.state(id, now), e.controller.take())
        };
        drop(controller);
        self.announce_why(v1::RigChangeKind::Released, state, reason);
        Ok(())
    }

    /// Checks that `client` may command rig `id` (holding its grant, or it being free, in
    /// which case it is granted now).
    fn claim(&self, rigs: &mut BTreeMap<String, Entry>, id: &str, client: &str, now: Instant) -> ApiResult<bool> {
        let e = rigs.get_mut(id).ok_or_else(|| not_found(id))?;
        if !e.online {
            return Err(ApiError::Unavailable(format!("rig {id} is offline")));
        }
        match e.holder(now) {
            Some(h) if h == client => Ok(false),
            Some(h) => Err(e.held_by(id, h, now)),
            None => {
                e.foreign_lease(id, now)?;
                e.grant = Some(Grant {
                    holder: client.to_string(),
                    ttl_ms: DEFAULT_GRANT_TTL_MS,
                    expires: now + Duration::from_millis(DEFAULT_GRANT_TTL_MS.into()),
                    implicit: true,
                });
                Ok(true)
            }
        }
    }

    fn connect(&self, id: &str) -> ApiResult<RemoteRig> {
        let options = RemoteOptions {
            prefix: self.prefix.clone(),
            holder: self.holder.clone(),
            ..RemoteOptions::default()
        };
        Ok(RemoteRig::connect(&self.session, id, &options)?)
    }

    /// Hands the rigs `ids` to session `session_id` of `client` (blocking: may connect).
    pub fn take_for_session(&self, ids: &[String], client: &str, session_id: &str) -> ApiResult<SessionRigs> {
        let now = Instant::now();
        let mut taken: Vec<(String, Option<RemoteRig>)> = Vec::with_capacity(ids.len());
        {
            let mut rigs = self.lock();
            for (i, id) in ids.iter().enumerate() {
                if ids[..i].contains(id) {
                    return Err(ApiError::InvalidArgument(format!("rig {id} is listed twice")));
                }
                self.claim(&mut rigs, id, client, now)?;
                if let Some(s) = rigs.get(id).and_then(|e| e.session_id.clone()) {
                    return Err(ApiError::FailedPrecondition(format!(
                        "rig {id} is used by session {s}; delete it first"
                    )));
                }
            }
            for id in ids {
                if let Some(e) = rigs.get_mut(id) {
                    e.session_id = Some(session_id.to_string());
                    taken.push((id.clone(), e.controller.take()));
                }
            }
        }
        let mut out = Vec::with_capacity(ids.len());
        for (id, controller) in taken {
            match controller.map(Ok).unwrap_or_else(|| self.connect(&id)) {
                Ok(r) => out.push(r),
                Err(e) => {
                    self.return_from_session(ids, out);
                    return Err(e);
                }
            }
        }
        Ok(out)
    }

    /// Takes back the rigs of a session that ends.
    pub fn return_from_session(&self, ids: &[String], rigs_back: SessionRigs) {
        let mut released = Vec::new();
        let mut rigs = self.lock();
        let mut back = rigs_back.into_iter();
        for id in ids {
            if let Some(e) = rigs.get_mut(id) {
                e.session_id = None;
                let handle = back.next();
                // A grant the session took on its own ends with it; an acquired one runs on.
                if e.grant.as_ref().is_some_and(|g| g.implicit) {
                    e.grant = None;
                    e.controller = None;
                    released.extend(handle);
                } else {
                    if let Some(g) = e.grant.as_mut() {
                        g.expires = Instant::now() + Duration::from_millis(g.ttl_ms.into());
                    }
                    e.controller = handle.filter(|_| e.online);
                }
            }
        }
        drop(rigs);
        // Releasing a lease is a network call: never under the lock.
        drop(released);
    }

    /// Runs `f` on the leased handle of rig `id` for `client` when no session uses it
    /// (blocking: may connect).
    fn with_controller<T>(
        &self,
        id: &str,
        client: &str,
        f: impl FnOnce(&mut RemoteRig, Option<f64>) -> ApiResult<T>,
    ) -> ApiResult<T> {
        let now = Instant::now();
        let (controller, pending) = {
            let mut rigs = self.lock();
            self.claim(&mut rigs, id, client, now)?;
            let e = rigs.get_mut(id).ok_or_else(|| not_found(id))?;
            if let Some(s) = &e.session_id {
                return Err(ApiError::FailedPrecondition(format!(
                    "rig {id} is used by session {s}; drive it through the session or delete the session"
                )));
            }
            (e.controller.take(), e.pending_load.take())
        };
        let mut rig = match controller {
            Some(r) => r,
            None => self.connect(id)?,
        };
        let result = f(&mut rig, pending);
        let mut rigs = self.lock();
        if let Some(e) = rigs.get_mut(id) {
            if e.online && e.session_id.is_none() && e.controller.is_none() {
                e.controller = Some(rig);
            }
            if result.is_err() && pending.is_some() && e.pending_load.is_none() {
                e.pending_load = pending;
            }
        }
        result
    }

    /// One direct lockstep step of rig `id` by `client`.
    pub fn step(&self, id: &str, client: &str, command: StepCommand) -> ApiResult<StepSamples> {
        self.with_controller(id, client, |rig, pending| {
            let cmd = StepCommand {
                load_n: command.load_n.or(pending),
                ..command
            };
            Ok(rig.step(&cmd)?)
        })
    }

    /// Resets rig `id` for `client`.
    pub fn reset(&self, id: &str, client: &str, reset: RigReset) -> ApiResult<RigDescriptor> {
        let info = self.with_controller(id, client, |rig, _| {
            rig.reset(&reset)?;
            Ok(rig.info().clone())
        })?;
        let mut rigs = self.lock();
        let e = rigs.get_mut(id).ok_or_else(|| not_found(id))?;
        e.descriptor.info = info;
        e.telemetry.next_seq.store(0, Ordering::Relaxed);
        Ok(e.descriptor.clone())
    }

    /// `SetLoad` on rig `id`: returns the session that must apply it, or stores it for the
    /// next direct step.
    pub fn set_load(&self, id: &str, client: &str, load_n: f64) -> ApiResult<Option<String>> {
        let now = Instant::now();
        let mut rigs = self.lock();
        self.claim(&mut rigs, id, client, now)?;
        let e = rigs.get_mut(id).ok_or_else(|| not_found(id))?;
        let [lo, hi] = e.descriptor.info.load_limits_n;
        if !(load_n.is_finite() && load_n >= lo && load_n <= hi) {
            return Err(ApiError::InvalidArgument(format!(
                "load must be a finite number of N within [{lo}, {hi}], got {load_n}"
            )));
        }
        if let Some(s) = &e.session_id {
            return Ok(Some(s.clone()));
        }
        e.pending_load = Some(load_n);
        Ok(None)
    }

    /// The holder of rig `id`'s grant, if it is live.
    pub fn holder(&self, id: &str) -> Option<String> {
        let now = Instant::now();
        self.lock().get(id).and_then(|e| e.holder(now).map(str::to_string))
    }

    /// The next step index of rig `id` as last seen on its samples (0 after a reset).
    pub fn next_seq(&self, id: &str) -> u64 {
        self.lock()
            .get(id)
            .map_or(0, |e| e.telemetry.next_seq.load(Ordering::Relaxed))
    }
}

fn not_found(id: &str) -> ApiError {
    ApiError::NotFound(format!("no rig `{id}`; Rigs.ListRigs shows the rigs this server sees"))
}

fn grant_ttl(ttl_ms: u32) -> ApiResult<u32> {
    let ttl = if ttl_ms == 0 { DEFAULT_GRANT_TTL_MS } else { ttl_ms };
    let (lo, hi) = GRANT_TTL_RANGE_MS;
    if !(lo..=hi).contains(&ttl) {
        return Err(ApiError::InvalidArgument(format!(
            "ttl_ms must be within {lo}..={hi} (0 = {DEFAULT_GRANT_TTL_MS}), got {ttl_ms}"
        )));
    }
    Ok(ttl)
}
