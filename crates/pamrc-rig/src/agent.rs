//! [`RigAgent`]: serves local [`Rig`]s over the zenoh rig protocol (see [`super::topics`]).
//!
//! Per rig: a liveliness token on `alive`, queryables on `info`, `lease` and `reset`, a
//! subscriber on `command`, publishers on `samples` (reliable, `CongestionControl::Block`)
//! and `status` (telemetry, may drop). The protocol state of each rig is one [`RigCore`]
//! behind a mutex. In lockstep the command callback steps the rig at once and publishes the
//! samples from zenoh's receive task: no thread hop, which is what keeps the round trip
//! within a few µs of a bare zenoh ping-pong. In realtime, clock threads own the step
//! boundaries (one thread per group of rigs, see [`AgentOptions::clock_threads`]); a
//! housekeeping thread expires leases and publishes heartbeats.

use std::sync::mpsc::{self, Receiver, RecvTimeoutError, Sender};
use std::sync::{Arc, Mutex, MutexGuard, PoisonError};
use std::thread::JoinHandle;
use std::time::{Duration, Instant, SystemTime};

use prost::Message;
use zenoh::liveliness::LivelinessToken;
use zenoh::pubsub::{Publisher, Subscriber};
use zenoh::qos::{CongestionControl, Priority};
use zenoh::query::{Query, Queryable};
use zenoh::{Session, Wait};

use super::core::{Outputs, RigCore, SafetyConfig};
use super::session::NetError;
use super::topics::{RigTopics, DEFAULT_PREFIX};
use super::{Rig, RigKind, TimingMode};
use crate::wire as proto;
use pamrc_proto::v1;

/// How often the housekeeping thread expires leases.
pub const HOUSEKEEPING_PERIOD: Duration = Duration::from_millis(50);
/// Default period of the `status` heartbeat.
pub const DEFAULT_HEARTBEAT: Duration = Duration::from_secs(1);
/// Stack of the agent's threads: they only run the rig and encode messages.
const THREAD_STACK_BYTES: usize = 256 * 1024;

/// How an agent serves its rigs.
#[derive(Debug, Clone, PartialEq)]
pub struct AgentOptions {
    /// Key prefix.
    pub prefix: String,
    /// Lockstep or realtime.
    pub timing: TimingMode,
    /// Clamp, watchdog and safe pressure.
    pub safety: SafetyConfig,
    /// Whether resets are accepted; `None`: simulated rigs yes, hardware no.
    pub reset_supported: Option<bool>,
    /// Period of the `status` heartbeat.
    pub heartbeat: Duration,
    /// Realtime: threads that run the step clocks (rigs are dealt round robin); 0 = one per
    /// core.
    pub clock_threads: usize,
    /// Realtime: SCHED_FIFO priority of the clock threads (1..=99), when permitted
    /// ([`crate::rtsched`]); `None`: normal threads.
    pub clock_rt_priority: Option<i32>,
}

impl Default for AgentOptions {
    fn default() -> Self {
        Self {
            prefix: DEFAULT_PREFIX.to_string(),
            timing: TimingMode::Lockstep,
            safety: SafetyConfig::default(),
            reset_supported: None,
            heartbeat: DEFAULT_HEARTBEAT,
            clock_threads: 0,
            clock_rt_priority: None,
        }
    }
}

/// One served rig: its state and its outgoing channels.
struct Served {
    core: Mutex<RigCore>,
    topics: RigTopics,
    samples: Publisher<'static>,
    /// Status events: rejections a controller waits for, lease changes, watchdog trips.
    /// Reliable, `CongestionControl::Block`.
    status: Publisher<'static>,
    /// Heartbeats on the same key: telemetry, `CongestionControl::Drop`.
    heartbeat: Publisher<'static>,
}

impl Served {
    fn core(&self) -> MutexGuard<'_, RigCore> {
        // A panic while stepping leaves the core as it was before the step: keep serving.
        self.core.lock().unwrap_or_else(PoisonError::into_inner)
    }

    fn publish_samples(&self, samples: &v1::StepSamples) {
        if let Err(e) = self.samples.put(samples.encode_to_vec()).wait() {
            tracing::warn!(rig = self.topics.rig(), "cannot publish samples: {e}");
        }
    }

    fn publish_status(&self, status: &[v1::RigStatus]) {
        for s in status {
            if s.event == v1::RigEvent::CommandLate as i32 {
                // What a lab reads first when a realtime loop misses: which step, how late.
                tracing::warn!(rig = self.topics.rig(), "{}", s.detail);
            }
            let publisher = if s.event == v1::RigEvent::Heartbeat as i32 {
                &self.heartbeat
            } else {
                &self.status
            };
            if let Err(e) = publisher.put(s.encode_to_vec()).wait() {
                tracing::warn!(rig = self.topics.rig(), "cannot publish status: {e}");
            }
        }
    }

    fn publish(&self, out: &Outputs) {
        self.publish_status(&out.status);
        if let Some(s) = &out.samples {
            self.publish_samples(s);
        }
    }
}

fn declare_err(what: String) -> impl FnOnce(zenoh::Error) -> NetError {
    move |e| NetError::Declare {
        what,
        reason: e.to_string(),
    }
}

fn reply(query: &Query, bytes: Vec<u8>) {
    if let Err(e) = query.reply(query.key_expr().clone(), bytes).wait() {
        tracing::warn!(key = %query.key_expr(), "cannot reply: {e}");
    }
}

fn query_payload<M: Message + Default>(query: &Query, name: &'static str) -> Result<M, proto::ProtoError> {
    let bytes = query.payload().map(|p| p.to_bytes().into_owned()).unwrap_or_default();
    proto::decode::<M>(name, &bytes)
}

/// The served rigs of one coupling group ([`super::Rig::coupling`]), polled together.
type Group = Arc<Mutex<Vec<Arc<Served>>>>;

/// The zenoh entities that keep one rig on the network; dropping them undeclares it.
struct Entities {
    _token: LivelinessToken,
    _info: Queryable<()>,
    _lease: Queryable<()>,
    _reset: Queryable<()>,
    _command: Subscriber<()>,
}

/// Serves rigs over zenoh until dropped (or [`RigAgent::shutdown`]).
pub struct RigAgent {
    served: Vec<Arc<Served>>,
    entities: Vec<Entities>,
    stop: Vec<Sender<()>>,
    threads: Vec<JoinHandle<()>>,
}

impl std::fmt::Debug for RigAgent {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("RigAgent")
            .field("rigs", &self.ids())
            .finish_non_exhaustive()
    }
}

impl RigAgent {
    /// Serves `rigs` on `session`. Each rig's id must be unique on the network.
    pub fn serve(session: &Session, rigs: Vec<Box<dyn Rig>>, options: &AgentOptions) -> Result<Self, NetError> {
        let mut served = Vec::with_capacity(rigs.len());
        let mut entities = Vec::with_capacity(rigs.len());
        let couplings: Vec<Option<String>> = rigs.iter().map(|r| r.coupling().map(str::to_string)).collect();
        if options.timing == TimingMode::Realtime {
            if let Some(rig) = rigs.iter().find(|r| r.coupling().is_some()) {
                return Err(NetError::Declare {
                    what: format!("rig {}", rig.info().id),
                    reason: "rigs that share a clock (the muscles of an arm) are served in lockstep only so far; serve them without realtime timing".into(),
                });
            }
        }
        let cores = rigs
            .into_iter()
            .map(|rig| {
                let reset_supported = options.reset_supported.unwrap_or(rig.info().kind == RigKind::Simulated);
                let topics = RigTopics::new(&options.prefix, &rig.info().id)?;
                let core = RigCore::new(rig, options.timing, options.safety, reset_supported)?;
                Ok((topics, core))
            })
            .collect::<Result<Vec<_>, NetError>>()?;
        // The rigs of one coupling group: after a command to one of them, all of them are
        // polled for the samples of a step their shared clock took.
        let groups: Vec<Group> = couplings.iter().map(|_| Arc::new(Mutex::new(Vec::new()))).collect();
        let mut group_of: Vec<Group> = Vec::with_capacity(couplings.len());
        for (i, c) in couplings.iter().enumerate() {
            let first = c
                .as_deref()
                .and_then(|c| couplings.iter().position(|o| o.as_deref() == Some(c)))
                .unwrap_or(i);
            group_of.push(groups[first].clone());
        }
        for ((topics, core), group) in cores.into_iter().zip(&group_of) {
            let (s, e) = Self::declare(session, topics, core, group.clone())?;
            if let Ok(mut g) = group.lock() {
                g.push(s.clone());
            }
            served.push(s);
            entities.push(e);
        }
        let mut agent = Self {
            served,
            entities,
            stop: Vec::new(),
            threads: Vec::new(),
        };
        agent.spawn_threads(options)?;
        Ok(agent)
    }

    fn declare(
        session: &Session,
        topics: RigTopics,
        core: RigCore,
        group: Group,
    ) -> Result<(Arc<Served>, Entities), NetError> {
        let samples = session
            .declare_publisher(topics.samples())
            .congestion_control(CongestionControl::Block)
            .priority(Priority::DataHigh)
            .wait()
            .map_err(declare_err(format!("publisher {}", topics.samples())))?;
        let status = session
            .declare_publisher(topics.status())
            .congestion_control(CongestionControl::Block)
            .wait()
            .map_err(declare_err(format!("publisher {}", topics.status())))?;
        let heartbeat = session
            .declare_publisher(topics.status())
            .congestion_control(CongestionControl::Drop)
            .wait()
            .map_err(declare_err(format!("publisher {}", topics.status())))?;
        let served = Arc::new(Served {
            core: Mutex::new(core),
            topics: topics.clone(),
            samples,
            status,
            heartbeat,
        });

        let s = served.clone();
        let info = session
            .declare_queryable(topics.info())
            .callback(move |query| {
                let msg = s.core().info_message(Instant::now());
                reply(&query, msg.encode_to_vec());
            })
            .wait()
            .map_err(declare_err(format!("queryable {}", topics.info())))?;

        let s = served.clone();
        let lease = session
            .declare_queryable(topics.lease())
            .callback(move |query| {
                let (answer, status) = match query_payload::<v1::LeaseRequest>(&query, "LeaseRequest") {
                    Ok(req) => s.core().on_lease(&req, Instant::now()),
                    Err(e) => (
                        v1::LeaseReply {
                            granted: false,
                            reason: e.to_string(),
                            ..v1::LeaseReply::default()
                        },
                        Vec::new(),
                    ),
                };
                reply(&query, answer.encode_to_vec());
                s.publish_status(&status);
            })
            .wait()
            .map_err(declare_err(format!("queryable {}", topics.lease())))?;

        let s = served.clone();
        let reset = session
            .declare_queryable(topics.reset())
            .callback(move |query| {
                let (answer, status) = match query_payload::<v1::ResetRequest>(&query, "ResetRequest") {
                    Ok(req) => s.core().on_reset(&req, Instant::now()),
                    Err(e) => (
                        v1::ResetReply {
                            outcome: v1::ResetOutcome::Rejected as i32,
                            reason: e.to_string(),
                            ..v1::ResetReply::default()
                        },
                        Vec::new(),
                    ),
                };
                reply(&query, answer.encode_to_vec());
                s.publish_status(&status);
            })
            .wait()
            .map_err(declare_err(format!("queryable {}", topics.reset())))?;

        let s = served.clone();
        let command = session
            .declare_subscriber(topics.command())
            .callback(move |sample| {
                let bytes = sample.payload().to_bytes();
                match proto::decode::<v1::Command>("Command", &bytes) {
                    Ok(cmd) => {
                        let (out, awaiting) = {
                            let mut core = s.core();
                            let out = core.on_command(&cmd, Instant::now());
                            (out, core.is_awaiting())
                        };
                        s.publish(&out);
                        if awaiting {
                            poll_group(&group);
                        }
                    }
                    Err(e) => tracing::warn!(rig = s.topics.rig(), "dropping undecodable command: {e}"),
                }
            })
            .wait()
            .map_err(declare_err(format!("subscriber {}", topics.command())))?;

        // Last: once a controller sees the rig alive, everything above is declared.
        let token = session
            .liveliness()
            .declare_token(topics.alive())
            .wait()
            .map_err(declare_err(format!("liveliness token {}", topics.alive())))?;
        Ok((
            served,
            Entities {
                _token: token,
                _info: info,
                _lease: lease,
                _reset: reset,
                _command: command,
            },
        ))
    }

    fn spawn(&mut self, name: String, body: impl FnOnce(Receiver<()>) + Send + 'static) -> Result<(), NetError> {
        let (tx, rx) = mpsc::channel();
        let handle = std::thread::Builder::new()
            .name(name.clone())
            .stack_size(THREAD_STACK_BYTES)
            .spawn(move || body(rx))
            .map_err(|e| NetError::Declare {
                what: format!("thread {name}"),
                reason: e.to_string(),
            })?;
        self.stop.push(tx);
        self.threads.push(handle);
        Ok(())
    }

    fn spawn_threads(&mut self, options: &AgentOptions) -> Result<(), NetError> {
        let all = self.served.clone();
        let heartbeat = options.heartbeat;
        self.spawn("rig-housekeeping".into(), move |stop| {
            housekeeping(&all, heartbeat, &stop)
        })?;
        if options.timing == TimingMode::Realtime && !self.served.is_empty() {
            let threads = match options.clock_threads {
                0 => std::thread::available_parallelism().map_or(1, |n| n.get()),
                n => n,
            }
            .min(self.served.len());
            for t in 0..threads {
                let group: Vec<_> = self.served.iter().skip(t).step_by(threads).cloned().collect();
                let priority = options.clock_rt_priority;
                self.spawn(format!("rig-clock-{t}"), move |stop| {
                    if let Some(p) = priority {
                        crate::rtsched::raise_this_thread(p, &format!("rig clock {t}"));
                    }
                    clock(group, &stop)
                })?;
            }
        }
        Ok(())
    }

    /// Ids of the served rigs.
    pub fn ids(&self) -> Vec<String> {
        self.served.iter().map(|s| s.topics.rig().to_string()).collect()
    }

    /// Counters of rig `id` (steps, clamped, rejected, unleased, late, watchdog trips).
    pub fn counters(&self, id: &str) -> Option<v1::RigCounters> {
        self.served
            .iter()
            .find(|s| s.topics.rig() == id)
            .map(|s| *s.core().counters())
    }

    /// Counters summed over every served rig.
    pub fn total_counters(&self) -> v1::RigCounters {
        let mut t = v1::RigCounters::default();
        for s in &self.served {
            let c = *s.core().counters();
            t.steps += c.steps;
            t.clamped += c.clamped;
            t.rejected += c.rejected;
            t.unleased += c.unleased;
            t.late_commands += c.late_commands;
            t.late_steps += c.late_steps;
            t.watchdog_trips += c.watchdog_trips;
            t.faults += c.faults;
        }
        t
    }

    /// Takes the rigs off the network and stops the threads.
    pub fn shutdown(mut self) {
        self.stop_all();
    }

    fn stop_all(&mut self) {
        // Tokens first: controllers see the rigs go before anything else stops answering.
        self.entities.clear();
        self.stop.clear();
        for t in self.threads.drain(..) {
            if t.join().is_err() {
                tracing::error!("a rig agent thread panicked");
            }
        }
    }
}

impl Drop for RigAgent {
    fn drop(&mut self) {
        self.stop_all();
    }
}

/// Publishes the samples of every rig of a coupling group whose shared clock has taken the
/// step it waited for. Each core is locked on its own, never two at once.
fn poll_group(group: &Mutex<Vec<Arc<Served>>>) {
    let members = group.lock().unwrap_or_else(PoisonError::into_inner).clone();
    for m in members {
        let out = m.core().poll(Instant::now());
        m.publish(&out);
    }
}

/// Waits until `deadline` or a stop; true if stopped.
fn stopped_before(stop: &Receiver<()>, deadline: Instant) -> bool {
    let wait = deadline.saturating_duration_since(Instant::now());
    !matches!(stop.recv_timeout(wait), Err(RecvTimeoutError::Timeout))
}

fn housekeeping(served: &[Arc<Served>], heartbeat: Duration, stop: &Receiver<()>) {
    let mut next_heartbeat = Instant::now();
    let mut next = Instant::now();
    loop {
        next += HOUSEKEEPING_PERIOD;
        if stopped_before(stop, next) {
            return;
        }
        let now = Instant::now();
        let beat = now >= next_heartbeat;
        if beat {
            next_heartbeat = now + heartbeat;
        }
        for s in served {
            let (mut status, hb) = {
                let mut core = s.core();
                (core.tick(now), beat.then(|| core.heartbeat(now)))
            };
            status.extend(hb);
            s.publish_status(&status);
        }
        if next < now {
            next = now;
        }
    }
}

/// The host's wall clock (`CLOCK_REALTIME`) read once against the monotonic clock, so that
/// step boundaries are scheduled on `Instant`s (immune to clock steps while the agent runs)
/// yet fall on the wall clock's grid.
#[derive(Debug, Clone, Copy)]
pub struct WallClock {
    instant: Instant,
    unix_ns: u64,
}

impl WallClock {
    /// Reads both clocks now.
    pub fn now() -> Self {
        let instant = Instant::now();
        let unix_ns = SystemTime::now()
            .duration_since(SystemTime::UNIX_EPOCH)
            .map_or(0, |d| u64::try_from(d.as_nanos()).unwrap_or(u64::MAX));
        Self { instant, unix_ns }
    }

    /// Wall-clock time of `at`, ns since the Unix epoch.
    pub fn unix_ns(&self, at: Instant) -> u64 {
        match at.checked_duration_since(self.instant) {
            Some(d) => self
                .unix_ns
                .saturating_add(u64::try_from(d.as_nanos()).unwrap_or(u64::MAX)),
            None => self
                .unix_ns
                .saturating_sub(u64::try_from((self.instant - at).as_nanos()).unwrap_or(u64::MAX)),
        }
    }

    /// The first step boundary at or after `after` on the grid of multiples of `tau` since
    /// the Unix epoch.
    ///
    /// Why a grid rather than an epoch told at session start: every realtime rig of every
    /// process (and of every host whose clock is synchronised, by NTP to ~1 ms or PTP to
    /// ~1 µs) then starts step boundaries at the same instants without any message, whoever
    /// leases it and whenever it started; a rig's clock never jumps when a session begins
    /// (no shortened or stretched step in a recording); and an agent in any language
    /// implements it with one line (`ceil(now / tau) * tau`).
    pub fn next_boundary(&self, after: Instant, tau: Duration) -> Instant {
        let tau_ns = u64::try_from(tau.as_nanos()).unwrap_or(u64::MAX).max(1);
        let t = self.unix_ns(after);
        let next = t.div_ceil(tau_ns).saturating_mul(tau_ns);
        after + Duration::from_nanos(next.saturating_sub(t))
    }
}

/// One rig's place on a clock thread.
struct Slot {
    served: Arc<Served>,
    boundary: Instant,
    /// The τ its boundaries are on (a reset may change the rig's).
    tau: Duration,
    /// The rig's sub-samples per step L (the controller's command window is τ/L).
    subsamples: usize,
    publish: Option<(Instant, v1::StepSamples)>,
}

/// Logs a clock thread that reached its time for `what` on `slot` `lag` late, when that is more than
/// half the controller's command window τ/L: the host did not run the thread in time (a
/// stalled virtual CPU, a thread of higher priority, a page fault), which makes a late step
/// however fast the controller is. This is how a lab tells such steps from a slow server
/// (whose own delay `SessionInfo.control` reports).
fn overrun(slot: &Slot, what: &str, lag: Duration) {
    let half_window = slot.tau.div_f64(2.0 * slot.subsamples.max(1) as f64);
    if lag > half_window {
        tracing::warn!(
            rig = slot.served.topics.rig(),
            "the rig's clock thread was {:.3} ms late to {what} (more than half the command window of {:.3} ms): the host stalled it",
            lag.as_secs_f64() * 1e3,
            2.0 * half_window.as_secs_f64() * 1e3,
        );
    }
}

/// Realtime step clock of a group of rigs. At each rig's boundary t_n (on the wall clock's
/// grid of multiples of τ, [`WallClock::next_boundary`]) it applies the newest command and
/// takes the step, stamped with its wall-clock start; the samples are published at
/// t_n + (L−1)τ/L, when the last sub-sample is read, which leaves the controller τ/L to
/// answer with command n+1.
fn clock(group: Vec<Arc<Served>>, stop: &Receiver<()>) {
    let wall = WallClock::now();
    let start = Instant::now();
    let mut slots: Vec<Slot> = group
        .into_iter()
        .map(|served| {
            let (tau_s, subsamples) = {
                let core = served.core();
                (core.info().tau_s, core.info().subsamples)
            };
            let tau = Duration::from_secs_f64(tau_s);
            Slot {
                served,
                boundary: wall.next_boundary(start, tau),
                tau,
                subsamples,
                publish: None,
            }
        })
        .collect();
    loop {
        let now = Instant::now();
        for slot in &mut slots {
            if let Some((at, _)) = &slot.publish {
                if *at <= now {
                    overrun(slot, "publish the samples", now - *at);
                    if let Some((_, samples)) = slot.publish.take() {
                        slot.served.publish_samples(&samples);
                    }
                }
            }
            if slot.boundary <= now {
                overrun(slot, "take the step boundary", now - slot.boundary);
                let (out, tau_s, subsamples) = {
                    let mut core = slot.served.core();
                    let out = core.on_boundary(now);
                    (out, core.info().tau_s, core.info().subsamples)
                };
                slot.served.publish_status(&out.status);
                let last_read =
                    Duration::from_secs_f64(tau_s * (subsamples.saturating_sub(1)) as f64 / subsamples as f64);
                if let Some(mut samples) = out.samples {
                    samples.start_unix_ns = wall.unix_ns(now);
                    // A previous step's samples still waiting go out first.
                    if let Some((_, old)) = slot.publish.take() {
                        slot.served.publish_samples(&old);
                    }
                    slot.publish = Some((slot.boundary + last_read, samples));
                }
                let tau = Duration::from_secs_f64(tau_s);
                slot.subsamples = subsamples;
                if tau == slot.tau {
                    slot.boundary += tau;
                } else {
                    // A reset changed τ: the next boundary on the new grid.
                    slot.tau = tau;
                    slot.boundary = wall.next_boundary(slot.boundary + tau / 2, tau);
                }
                if slot.boundary + tau < now {
                    tracing::warn!(
                        rig = slot.served.topics.rig(),
                        "clock fell more than one step behind; resyncing"
                    );
                    slot.boundary = wall.next_boundary(now, tau);
                }
            }
        }
        let next = slots
            .iter()
            .map(|s| s.publish.as_ref().map_or(s.boundary, |(at, _)| (*at).min(s.boundary)))
            .min()
            .unwrap_or(now + HOUSEKEEPING_PERIOD);
        if stopped_before(stop, next) {
            return;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn boundaries_fall_on_the_wall_clocks_grid_of_tau() {
        let wall = WallClock::now();
        let tau = Duration::from_millis(100);
        let now = Instant::now();
        let b = wall.next_boundary(now, tau);
        assert!(b >= now && b - now <= tau, "within one τ ahead");
        assert_eq!(
            wall.unix_ns(b) % 100_000_000,
            0,
            "on a multiple of τ since the Unix epoch"
        );
        // A boundary is its own next boundary; the following one is τ later.
        assert_eq!(wall.next_boundary(b, tau), b);
        assert_eq!(wall.next_boundary(b + Duration::from_nanos(1), tau), b + tau);
        // Two processes' clocks read at different times agree on the grid (up to the ns
        // their readings of the two clocks are apart).
        let other = WallClock::now();
        let d = other.next_boundary(now, tau);
        let apart_ns = wall.unix_ns(b).abs_diff(other.unix_ns(d));
        assert!(apart_ns < 1_000_000, "{apart_ns} ns");
    }
}
