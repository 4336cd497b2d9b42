//! [`RemoteRig`]: a rig on the network behind the synchronous [`Rig`] trait, for
//! experiments and servers running on blocking threads.
//!
//! It holds the rig's lease (renewed by a small background thread at a third of its ttl),
//! publishes commands (reliable, `CongestionControl::Block`) and waits for the matching
//! samples in a mailbox fed by zenoh callbacks. Every wait has a deadline, and the rig's
//! liveliness token is watched: when it goes, every pending and later call returns
//! [`RigError::Lost`] at once (zenoh drops the token when the rig's link closes, or after
//! the link lease, [`super::session::DEFAULT_LINK_LEASE_MS`], if the rig hangs).

use std::collections::VecDeque;
use std::sync::mpsc::{self, RecvTimeoutError, Sender};
use std::sync::{Arc, Condvar, Mutex, MutexGuard, PoisonError};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use prost::Message;
use zenoh::pubsub::{Publisher, Subscriber};
use zenoh::qos::{CongestionControl, Priority};
use zenoh::sample::SampleKind;
use zenoh::{Session, Wait};

use super::lease::{bounded_ttl, DEFAULT_TTL_MS};
use super::topics::{RigTopics, DEFAULT_PREFIX};
use super::{Rig, RigError, RigInfo, RigReset, StepCommand, StepSamples, StepStart, TimingMode};
use crate::wire::{self as proto, RigDescriptor};
use pamrc_proto::v1;

/// Samples (and rejections) kept for a controller that is not reading (oldest dropped
/// first).
pub const MAX_QUEUED_SAMPLES: usize = 1024;
/// Past the end of our own stale lease before acquiring again, ms: the rig's clock and
/// ours run apart by a query's transit time.
const STALE_LEASE_MARGIN_MS: u64 = 100;
/// Default deadline of a query (info, lease, reset).
pub const DEFAULT_QUERY_TIMEOUT: Duration = Duration::from_secs(1);
/// Default deadline of a lockstep step.
pub const DEFAULT_LOCKSTEP_TIMEOUT: Duration = Duration::from_secs(2);
/// Stack of the lease renewal thread.
const RENEWER_STACK_BYTES: usize = 64 * 1024;

/// How to reach and hold a rig.
#[derive(Debug, Clone, PartialEq)]
pub struct RemoteOptions {
    /// Key prefix.
    pub prefix: String,
    /// Who asks for the lease, shown to other controllers; unique per controller.
    pub holder: String,
    /// Lease ttl to ask for, ms.
    pub lease_ttl_ms: u32,
    /// Deadline of info, lease and reset queries.
    pub query_timeout: Duration,
    /// Deadline of one step; `None`: 2 s in lockstep, 2τ + 1 s in realtime.
    pub step_timeout: Option<Duration>,
}

impl Default for RemoteOptions {
    fn default() -> Self {
        Self {
            prefix: DEFAULT_PREFIX.to_string(),
            holder: default_holder(),
            lease_ttl_ms: DEFAULT_TTL_MS,
            query_timeout: DEFAULT_QUERY_TIMEOUT,
            step_timeout: None,
        }
    }
}

/// `pamrc@{host}/{pid}/{nonce}`: unique per controller instance.
pub fn default_holder() -> String {
    let host = std::env::var("HOSTNAME").unwrap_or_else(|_| "localhost".to_string());
    format!("pamrc@{host}/{}/{:08x}", std::process::id(), rand::random::<u32>())
}

/// When a step's samples arrived and when the rig says the step started: what a controller
/// needs to measure its own latency and how well several rigs' clocks agree.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct StepTiming {
    /// When the samples arrived, in the zenoh callback (before the controller's thread woke).
    pub arrived_at: Instant,
    /// The rig's wall-clock start of the step, ns since the Unix epoch
    /// (`StepSamples.start_unix_ns`); 0 = not reported (lockstep rigs).
    pub start_unix_ns: u64,
}

/// Samples as they arrived.
#[derive(Debug)]
struct Arrived {
    samples: StepSamples,
    timing: StepTiming,
}

/// What zenoh callbacks deliver, read by the controller's thread.
#[derive(Debug, Default)]
struct Inbox {
    samples: VecDeque<Arrived>,
    /// Epoch of the samples in `samples`; older epochs are dropped on arrival.
    epoch: u64,
    /// Newest seq seen in the current epoch, and when it arrived.
    newest_seq: Option<u64>,
    newest_at: Option<Instant>,
    /// Commands the rig rejected or failed on: (seq, error).
    errors: VecDeque<(u64, RigError)>,
    last_status: Option<v1::RigStatus>,
    seen_alive: bool,
    lost: bool,
    lease_lost: Option<String>,
    /// Our lease, to recognise status events about it.
    lease_id: u64,
    dropped_samples: u64,
}

#[derive(Debug, Default)]
struct Mailbox {
    inbox: Mutex<Inbox>,
    changed: Condvar,
}

impl Mailbox {
    fn lock(&self) -> MutexGuard<'_, Inbox> {
        self.inbox.lock().unwrap_or_else(PoisonError::into_inner)
    }

    fn update(&self, f: impl FnOnce(&mut Inbox)) {
        f(&mut self.lock());
        self.changed.notify_all();
    }

    /// Waits for the next change, or returns `None` once `deadline` has passed.
    fn wait_until<'a>(&self, inbox: MutexGuard<'a, Inbox>, deadline: Instant) -> Option<MutexGuard<'a, Inbox>> {
        let left = deadline
            .checked_duration_since(Instant::now())
            .filter(|d| !d.is_zero())?;
        Some(
            self.changed
                .wait_timeout(inbox, left)
                .unwrap_or_else(PoisonError::into_inner)
                .0,
        )
    }
}

/// A rig over zenoh, leased by this controller.
pub struct RemoteRig {
    session: Session,
    topics: RigTopics,
    descriptor: RigDescriptor,
    options: RemoteOptions,
    lease_id: u64,
    next_seq: u64,
    /// Realtime: whether the controller has seen fresh samples since connecting (or a reset),
    /// so that its next command can make the coming step boundary.
    synced: bool,
    /// The seq of a step begun by [`Rig::begin_step`] whose samples are not yet taken.
    pending_seq: Option<u64>,
    /// Timing of the samples last returned, and when the last command was put.
    last_timing: Option<StepTiming>,
    last_put_at: Option<Instant>,
    mailbox: Arc<Mailbox>,
    command: Publisher<'static>,
    _samples: Subscriber<()>,
    _status: Subscriber<()>,
    _alive: Subscriber<()>,
    renewer: Option<(Sender<()>, JoinHandle<()>)>,
}

impl std::fmt::Debug for RemoteRig {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("RemoteRig")
            .field("rig", &self.topics.rig())
            .field("next_seq", &self.next_seq)
            .finish_non_exhaustive()
    }
}

/// No answer from `rig` within `timeout`.
fn timed_out(rig: &str, timeout: Duration) -> RigError {
    RigError::Timeout {
        rig: rig.to_string(),
        timeout_ms: u64::try_from(timeout.as_millis()).unwrap_or(u64::MAX),
    }
}

fn transport(rig: &str, reason: impl std::fmt::Display) -> RigError {
    RigError::Transport {
        rig: rig.to_string(),
        reason: reason.to_string(),
    }
}

/// Sends `payload` to queryable `key` and decodes the first reply as `M`, within `timeout`.
fn query<M: Message + Default>(
    session: &Session,
    key: &str,
    payload: Vec<u8>,
    timeout: Duration,
    rig: &str,
    name: &'static str,
) -> Result<M, RigError> {
    let replies = session
        .get(key)
        .payload(payload)
        .timeout(timeout)
        .wait()
        .map_err(|e| transport(rig, format!("query {key}: {e}")))?;
    // The query itself ends after `timeout`; the extra margin only covers scheduling.
    let reply = match replies.recv_timeout(timeout + Duration::from_millis(100)) {
        Ok(Some(reply)) => reply,
        Ok(None) => return Err(timed_out(rig, timeout)),
        // The query finished with no reply at all: nobody serves `key` (any more).
        Err(_) => return Err(transport(rig, format!("no reply to {key}: is the rig still there?"))),
    };
    let sample = reply.into_result().map_err(|e| {
        transport(
            rig,
            format!(
                "query {key} failed: {}",
                e.payload().try_to_string().unwrap_or_default()
            ),
        )
    })?;
    proto::decode::<M>(name, &sample.payload().to_bytes()).map_err(|e| transport(rig, e))
}

/// Reads the `info` of rig `id` (without leasing it).
pub fn fetch_descriptor(
    session: &Session,
    prefix: &str,
    id: &str,
    timeout: Duration,
) -> Result<RigDescriptor, RigError> {
    fetch_info(session, prefix, id, timeout).map(|(d, _)| d)
}

/// The lease of a rig as its `info` reply reports it: who holds it now (empty: free) and
/// for how long.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct LeaseState {
    /// The controller holding the lease; empty if free.
    pub holder: String,
    /// Time left on the lease, ms.
    pub remaining_ms: u32,
}

/// Queries rig `id`'s info: its descriptor and its lease now.
pub fn fetch_info(
    session: &Session,
    prefix: &str,
    id: &str,
    timeout: Duration,
) -> Result<(RigDescriptor, LeaseState), RigError> {
    let topics = RigTopics::new(prefix, id).map_err(|e| transport(id, e))?;
    let msg: v1::RigInfo = query(session, &topics.info(), Vec::new(), timeout, id, "RigInfo")?;
    let lease = LeaseState {
        holder: msg.lease_holder.clone(),
        remaining_ms: msg.lease_remaining_ms,
    };
    let d = RigDescriptor::try_from(msg).map_err(|e| transport(id, e))?;
    if d.info.id != id {
        return Err(transport(id, format!("rig answered as {}", d.info.id)));
    }
    Ok((d, lease))
}

impl RemoteRig {
    /// Finds rig `id` (it must be alive), reads its info and acquires its lease.
    pub fn connect(session: &Session, id: &str, options: &RemoteOptions) -> Result<Self, RigError> {
        let topics = RigTopics::new(&options.prefix, id).map_err(|e| transport(id, e))?;
        let mailbox = Arc::new(Mailbox::default());

        // Presence: the subscriber's history reports the token if the rig is alive now, and
        // its deletion later, whenever it happens.
        let m = mailbox.clone();
        let alive = session
            .liveliness()
            .declare_subscriber(topics.alive())
            .history(true)
            .callback(move |sample| match sample.kind() {
                SampleKind::Put => m.update(|i| i.seen_alive = true),
                SampleKind::Delete => m.update(|i| i.lost = true),
            })
            .wait()
            .map_err(|e| transport(id, format!("liveliness subscriber: {e}")))?;
        {
            let deadline = Instant::now() + options.query_timeout;
            let mut inbox = mailbox.lock();
            while !inbox.seen_alive && !inbox.lost {
                let left = deadline.saturating_duration_since(Instant::now());
                if left.is_zero() {
                    return Err(transport(
                        id,
                        format!("no rig {id} is alive under prefix {}", options.prefix),
                    ));
                }
                inbox = mailbox
                    .changed
                    .wait_timeout(inbox, left)
                    .unwrap_or_else(PoisonError::into_inner)
                    .0;
            }
            if inbox.lost {
                return Err(RigError::Lost(id.to_string()));
            }
        }

        let m = mailbox.clone();
        let rig_id = id.to_string();
        let samples = session
            .declare_subscriber(topics.samples())
            .callback(move |sample| {
                let msg = match proto::decode::<v1::StepSamples>("StepSamples", &sample.payload().to_bytes()) {
                    Ok(msg) => msg,
                    Err(e) => {
                        tracing::warn!(rig = rig_id, "dropping samples: {e}");
                        return;
                    }
                };
                let arrived_at = Instant::now();
                let epoch = msg.epoch;
                let start_unix_ns = msg.start_unix_ns;
                let s = match proto::samples_from_proto(msg) {
                    Ok(s) => s,
                    Err(e) => {
                        tracing::warn!(rig = rig_id, "dropping samples: {e}");
                        return;
                    }
                };
                m.update(|i| {
                    if epoch < i.epoch {
                        return;
                    }
                    if epoch > i.epoch {
                        i.epoch = epoch;
                        i.samples.clear();
                        i.newest_seq = None;
                        i.newest_at = None;
                    }
                    i.newest_seq = Some(i.newest_seq.map_or(s.seq, |n| n.max(s.seq)));
                    i.newest_at = Some(arrived_at);
                    if i.samples.len() == MAX_QUEUED_SAMPLES {
                        i.samples.pop_front();
                        i.dropped_samples += 1;
                    }
                    i.samples.push_back(Arrived {
                        samples: s,
                        timing: StepTiming {
                            arrived_at,
                            start_unix_ns,
                        },
                    });
                });
            })
            .wait()
            .map_err(|e| transport(id, format!("samples subscriber: {e}")))?;

        let m = mailbox.clone();
        let rig_id = id.to_string();
        let status = session
            .declare_subscriber(topics.status())
            .callback(move |sample| {
                let Ok(st) = proto::decode::<v1::RigStatus>("RigStatus", &sample.payload().to_bytes()) else {
                    return;
                };
                m.update(|i| {
                    if i.errors.len() == MAX_QUEUED_SAMPLES {
                        i.errors.pop_front();
                    }
                    let event = v1::RigEvent::try_from(st.event).unwrap_or(v1::RigEvent::Unspecified);
                    match event {
                        v1::RigEvent::CommandRejected => i.errors.push_back((
                            st.event_seq,
                            RigError::Rejected {
                                rig: rig_id.clone(),
                                reason: st.detail.clone(),
                            },
                        )),
                        v1::RigEvent::Fault => i.errors.push_back((
                            st.event_seq,
                            RigError::Transport {
                                rig: rig_id.clone(),
                                reason: st.detail.clone(),
                            },
                        )),
                        v1::RigEvent::CommandUnleased | v1::RigEvent::LeaseExpired
                            if st.event_lease_id != 0 && st.event_lease_id == i.lease_id =>
                        {
                            i.lease_lost.get_or_insert_with(|| st.detail.clone());
                        }
                        _ => {}
                    }
                    i.last_status = Some(st);
                });
            })
            .wait()
            .map_err(|e| transport(id, format!("status subscriber: {e}")))?;

        let command = session
            .declare_publisher(topics.command())
            .congestion_control(CongestionControl::Block)
            .priority(Priority::DataHigh)
            .wait()
            .map_err(|e| transport(id, format!("command publisher: {e}")))?;

        let descriptor = fetch_descriptor(session, &options.prefix, id, options.query_timeout)?;
        let req = v1::LeaseRequest {
            action: v1::LeaseAction::Acquire as i32,
            holder: options.holder.clone(),
            lease_id: 0,
            ttl_ms: options.lease_ttl_ms,
        };
        let mut reply: v1::LeaseReply = query(
            session,
            &topics.lease(),
            req.encode_to_vec(),
            options.query_timeout,
            id,
            "LeaseReply",
        )?;
        // Our own lease, left from a connection that was lost (the router restarted while we
        // held the rig): nobody can renew it any more, so it runs out within the TTL we asked
        // for. Wait for that once rather than refuse the caller until it does.
        if !reply.granted && reply.holder == options.holder && reply.ttl_ms <= bounded_ttl(options.lease_ttl_ms) {
            tracing::debug!(
                rig = id,
                left_ms = reply.ttl_ms,
                "waiting for our own stale lease to expire"
            );
            #[allow(
                clippy::disallowed_methods,
                reason = "connect blocks by contract; one wait, bounded by the TTL we asked for"
            )]
            std::thread::sleep(Duration::from_millis(u64::from(reply.ttl_ms) + STALE_LEASE_MARGIN_MS));
            reply = query(
                session,
                &topics.lease(),
                req.encode_to_vec(),
                options.query_timeout,
                id,
                "LeaseReply",
            )?;
        }
        if !reply.granted {
            return Err(RigError::Lease {
                rig: id.to_string(),
                reason: reply.reason,
            });
        }
        mailbox.update(|i| {
            i.epoch = reply.epoch;
            i.lease_id = reply.lease_id;
        });
        let mut rig = Self {
            session: session.clone(),
            topics,
            descriptor,
            options: options.clone(),
            lease_id: reply.lease_id,
            next_seq: reply.next_seq,
            synced: false,
            pending_seq: None,
            last_timing: None,
            last_put_at: None,
            mailbox,
            command,
            _samples: samples,
            _status: status,
            _alive: alive,
            renewer: None,
        };
        rig.spawn_renewer(reply.ttl_ms)?;
        Ok(rig)
    }

    fn spawn_renewer(&mut self, ttl_ms: u32) -> Result<(), RigError> {
        let (tx, rx) = mpsc::channel::<()>();
        let session = self.session.clone();
        let key = self.topics.lease();
        let rig = self.topics.rig().to_string();
        let mailbox = self.mailbox.clone();
        let timeout = self.options.query_timeout;
        let req = v1::LeaseRequest {
            action: v1::LeaseAction::Renew as i32,
            holder: self.options.holder.clone(),
            lease_id: self.lease_id,
            ttl_ms,
        };
        let period = Duration::from_millis(u64::from(ttl_ms) / 3);
        let handle = std::thread::Builder::new()
            .name(format!("lease-{rig}"))
            .stack_size(RENEWER_STACK_BYTES)
            .spawn(move || loop {
                match rx.recv_timeout(period) {
                    Err(RecvTimeoutError::Timeout) => {}
                    _ => return,
                }
                match query::<v1::LeaseReply>(&session, &key, req.encode_to_vec(), timeout, &rig, "LeaseReply") {
                    Ok(r) if r.granted => {}
                    Ok(r) => {
                        mailbox.update(|i| i.lease_lost = Some(r.reason));
                        return;
                    }
                    // A missed renewal is retried; the rig's loss is reported by liveliness.
                    Err(e) => tracing::warn!(rig, "lease renewal: {e}"),
                }
            })
            .map_err(|e| transport(self.topics.rig(), format!("lease thread: {e}")))?;
        self.renewer = Some((tx, handle));
        Ok(())
    }

    /// What the rig advertised: info plus its safety settings.
    pub fn descriptor(&self) -> &RigDescriptor {
        &self.descriptor
    }

    /// The lease id commands are sent under.
    pub fn lease_id(&self) -> u64 {
        self.lease_id
    }

    /// The last `status` message received, if any.
    pub fn last_status(&self) -> Option<v1::RigStatus> {
        self.mailbox.lock().last_status.clone()
    }

    /// When the samples last returned (by a step, [`RemoteRig::wait_samples`] or
    /// [`RemoteRig::next_samples`]) arrived, and when the rig says their step started.
    pub fn last_timing(&self) -> Option<StepTiming> {
        self.last_timing
    }

    /// When the last command was put (the zenoh put returned).
    pub fn last_put_at(&self) -> Option<Instant> {
        self.last_put_at
    }

    /// Samples dropped because the controller did not read them in time.
    pub fn dropped_samples(&self) -> u64 {
        self.mailbox.lock().dropped_samples
    }

    fn default_step_timeout(&self) -> Duration {
        self.options.step_timeout.unwrap_or(match self.descriptor.info.timing {
            TimingMode::Lockstep => DEFAULT_LOCKSTEP_TIMEOUT,
            TimingMode::Realtime => Duration::from_secs_f64(2.0 * self.descriptor.info.tau_s + 1.0),
        })
    }

    fn check_health(&self, inbox: &Inbox) -> Result<(), RigError> {
        if inbox.lost {
            return Err(RigError::Lost(self.topics.rig().to_string()));
        }
        if let Some(reason) = &inbox.lease_lost {
            return Err(RigError::Lease {
                rig: self.topics.rig().to_string(),
                reason: format!("lease lost: {reason}"),
            });
        }
        Ok(())
    }

    /// Realtime: waits for the next samples the rig publishes (newer than any seen so far)
    /// and returns them. Right after them the controller has τ/L to command the next step.
    pub fn next_samples(&mut self, timeout: Duration) -> Result<StepSamples, RigError> {
        let deadline = Instant::now() + timeout;
        let mailbox = self.mailbox.clone();
        let mut inbox = mailbox.lock();
        let seen = inbox.newest_seq;
        loop {
            self.check_health(&inbox)?;
            if inbox.newest_seq != seen {
                let newest = inbox.samples.pop_back();
                inbox.samples.clear();
                if let Some(a) = newest {
                    self.synced = true;
                    self.last_timing = Some(a.timing);
                    return Ok(a.samples);
                }
            }
            inbox = mailbox
                .wait_until(inbox, deadline)
                .ok_or_else(|| timed_out(self.topics.rig(), timeout))?;
        }
    }

    /// Sends `command` for the next step and returns its seq, without waiting. Lockstep: the
    /// step after the last one sent. Realtime: the first step that has not started; the
    /// first command after connecting (or a reset) first waits for fresh samples, so that
    /// it does not race the rig's clock.
    pub fn submit(&mut self, command: &StepCommand) -> Result<u64, RigError> {
        if !command.pressure_mpa.is_finite() {
            return Err(RigError::Rejected {
                rig: self.topics.rig().to_string(),
                reason: format!("pressure must be a finite number of MPa, got {}", command.pressure_mpa),
            });
        }
        if self.descriptor.info.timing == TimingMode::Realtime && !self.synced {
            // Samples that arrived within the first half of the τ/L command window mean the
            // next boundary is still ahead; otherwise wait for the next samples.
            let info = &self.descriptor.info;
            let window = Duration::from_secs_f64(info.tau_s / info.subsamples as f64 / 2.0);
            let fresh = self.mailbox.lock().newest_at.is_some_and(|t| t.elapsed() < window);
            if fresh {
                self.synced = true;
            } else {
                let timeout = self.default_step_timeout();
                self.next_samples(timeout)?;
            }
        }
        let rig = self.topics.rig();
        let seq = {
            let inbox = self.mailbox.lock();
            self.check_health(&inbox)?;
            match self.descriptor.info.timing {
                TimingMode::Lockstep => self.next_seq,
                TimingMode::Realtime => inbox.newest_seq.map_or(self.next_seq, |n| self.next_seq.max(n + 1)),
            }
        };
        // Errors queued for this seq or later are from earlier attempts.
        self.mailbox.lock().errors.retain(|(s, _)| *s < seq);
        let msg = proto::command_to_proto(seq, self.lease_id, command);
        self.command
            .put(msg.encode_to_vec())
            .wait()
            .map_err(|e| transport(rig, format!("publish command: {e}")))?;
        self.last_put_at = Some(Instant::now());
        self.next_seq = seq + 1;
        Ok(seq)
    }

    /// Waits for the samples of step `seq`, or the rig's rejection of it, until `timeout`.
    /// Older samples still queued are discarded.
    pub fn wait_samples(&mut self, seq: u64, timeout: Duration) -> Result<StepSamples, RigError> {
        let deadline = Instant::now() + timeout;
        let mailbox = self.mailbox.clone();
        let mut inbox = mailbox.lock();
        loop {
            self.check_health(&inbox)?;
            while let Some(pos) = inbox.errors.iter().position(|(s, _)| *s <= seq) {
                if let Some((s, e)) = inbox.errors.remove(pos) {
                    if s == seq {
                        if self.descriptor.info.timing == TimingMode::Lockstep {
                            // The rig did not take the step: the seq is free again.
                            self.next_seq = seq;
                        }
                        return Err(e);
                    }
                }
            }
            while let Some(front) = inbox.samples.front() {
                if front.samples.seq > seq {
                    return Err(transport(
                        self.topics.rig(),
                        format!(
                            "step {seq} was skipped by the rig (next samples are for step {})",
                            front.samples.seq
                        ),
                    ));
                }
                let a = inbox.samples.pop_front();
                if let Some(a) = a.filter(|a| a.samples.seq == seq) {
                    self.last_timing = Some(a.timing);
                    return Ok(a.samples);
                }
            }
            inbox = mailbox
                .wait_until(inbox, deadline)
                .ok_or_else(|| timed_out(self.topics.rig(), timeout))?;
        }
    }

    /// Gives the lease back and stops renewing it.
    pub fn release(mut self) -> Result<(), RigError> {
        self.release_lease()
    }

    fn release_lease(&mut self) -> Result<(), RigError> {
        if let Some((stop, handle)) = self.renewer.take() {
            drop(stop);
            let _ = handle.join();
        }
        if self.lease_id == 0 || self.mailbox.lock().lost {
            return Ok(());
        }
        let req = v1::LeaseRequest {
            action: v1::LeaseAction::Release as i32,
            holder: self.options.holder.clone(),
            lease_id: std::mem::take(&mut self.lease_id),
            ttl_ms: 0,
        };
        let reply: v1::LeaseReply = query(
            &self.session,
            &self.topics.lease(),
            req.encode_to_vec(),
            self.options.query_timeout,
            self.topics.rig(),
            "LeaseReply",
        )?;
        if reply.granted {
            Ok(())
        } else {
            Err(RigError::Lease {
                rig: self.topics.rig().to_string(),
                reason: reply.reason,
            })
        }
    }
}

impl Rig for RemoteRig {
    fn info(&self) -> &RigInfo {
        &self.descriptor.info
    }

    fn step(&mut self, command: &StepCommand) -> Result<StepSamples, RigError> {
        let seq = self.submit(command)?;
        let timeout = self.default_step_timeout();
        self.wait_samples(seq, timeout)
    }

    /// Publishes the command and returns at once: K rigs of a session are commanded
    /// before any is waited for, so they step in parallel (and the muscles of an arm get
    /// their commands of a step together).
    fn begin_step(&mut self, command: &StepCommand) -> Result<StepStart, RigError> {
        if self.pending_seq.is_some() {
            return Err(RigError::Rejected {
                rig: self.topics.rig().to_string(),
                reason: "a step is already pending; finish it first".into(),
            });
        }
        self.pending_seq = Some(self.submit(command)?);
        Ok(StepStart::Pending)
    }

    fn finish_step(&mut self) -> Result<StepSamples, RigError> {
        let seq = self.pending_seq.take().ok_or_else(|| RigError::Unsupported {
            rig: self.topics.rig().to_string(),
            what: "finish_step without a pending step (call begin_step first)".into(),
        })?;
        let timeout = self.default_step_timeout();
        self.wait_samples(seq, timeout)
    }

    fn reset(&mut self, reset: &RigReset) -> Result<(), RigError> {
        let rig = self.topics.rig().to_string();
        self.check_health(&self.mailbox.lock())?;
        let req = v1::ResetRequest {
            lease_id: self.lease_id,
            seed: reset.seed,
            tau_s: reset.tau_s,
            load_n: reset.load_n,
        };
        let reply: v1::ResetReply = query(
            &self.session,
            &self.topics.reset(),
            req.encode_to_vec(),
            self.options.query_timeout,
            &rig,
            "ResetReply",
        )?;
        match v1::ResetOutcome::try_from(reply.outcome) {
            Ok(v1::ResetOutcome::Done) => {
                if let Some(info) = reply.info {
                    self.descriptor = RigDescriptor::try_from(info).map_err(|e| transport(&rig, e))?;
                }
                self.next_seq = reply.next_seq;
                self.synced = false;
                self.pending_seq = None;
                self.mailbox.update(|i| {
                    i.epoch = reply.epoch;
                    i.samples.clear();
                    i.errors.clear();
                    i.newest_seq = None;
                    i.newest_at = None;
                });
                Ok(())
            }
            Ok(v1::ResetOutcome::Unsupported) => Err(RigError::Unsupported {
                rig,
                what: "reset".into(),
            }),
            Ok(v1::ResetOutcome::NotLeased) => Err(RigError::Lease {
                rig,
                reason: reply.reason,
            }),
            _ => Err(RigError::Rejected {
                rig,
                reason: reply.reason,
            }),
        }
    }
}

impl Drop for RemoteRig {
    fn drop(&mut self) {
        if let Err(e) = self.release_lease() {
            tracing::debug!(rig = self.topics.rig(), "releasing the lease on drop: {e}");
        }
    }
}
