//! The agent's state for one rig: any [`Rig`] behind its lease, the safety rules and the
//! step clock's bookkeeping. Pure logic over an explicit clock; the zenoh wiring is in
//! [`super::agent`]. Everything a network can send arrives here as a protobuf message and
//! leaves as protobuf messages to publish, so the rules hold for every kind of rig.
//!
//! Safety (design brief): every command is clamped to `[u_min, u_max]` (flagged), non-finite
//! values and out-of-range loads are rejected, commands without the current lease change
//! nothing (counted, reported), and in realtime a watchdog holds the safe pressure after
//! `watchdog_steps` steps without a fresh command.

use std::time::Instant;

use super::lease::{LeaseChange, LeaseRefusal, LeaseTable};
use super::{Rig, RigError, RigInfo, RigReset, StepCommand, StepSamples, StepStart, TimingMode};
use crate::wire::{self, RigDescriptor};
use pamrc_core::pam::PamTwin;
use pamrc_proto::v1;

/// Safety settings of an agent.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SafetyConfig {
    /// Pressure the watchdog drops to, MPa; `None` = u_min of the rig.
    pub safe_pressure_mpa: Option<f64>,
    /// Realtime: consecutive steps without a fresh command before the safe pressure; 0 = off.
    pub watchdog_steps: u32,
}

impl Default for SafetyConfig {
    fn default() -> Self {
        Self {
            safe_pressure_mpa: None,
            watchdog_steps: DEFAULT_WATCHDOG_STEPS,
        }
    }
}

/// Default watchdog: 5 steps (0.5 s at τ = 0.1 s).
pub const DEFAULT_WATCHDOG_STEPS: u32 = 5;

/// A leased, validated command waiting for its step (realtime).
#[derive(Debug, Clone, Copy, PartialEq)]
struct Pending {
    seq: u64,
    pressure_mpa: f64,
    clamped: bool,
    load_n: Option<f64>,
}

/// What the agent must publish after an event.
#[derive(Debug, Default, Clone, PartialEq)]
pub struct Outputs {
    /// Samples of a step just taken.
    pub samples: Option<v1::StepSamples>,
    /// Status messages, in order.
    pub status: Vec<v1::RigStatus>,
}

/// One rig served by an agent.
pub struct RigCore {
    rig: Box<dyn Rig>,
    descriptor: RigDescriptor,
    lease: LeaseTable,
    counters: v1::RigCounters,
    next_seq: u64,
    epoch: u64,
    pressure_mpa: f64,
    pending: Option<Pending>,
    /// A step begun on a rig that shares its clock with siblings, and whether it was late.
    awaiting: Option<(Pending, bool)>,
    missed_steps: u32,
    watchdog_tripped: bool,
    started: Instant,
    /// Realtime: when the clock took the last boundary (that of step `next_seq - 1`).
    last_boundary_at: Option<Instant>,
}

impl std::fmt::Debug for RigCore {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("RigCore")
            .field("descriptor", &self.descriptor)
            .field("next_seq", &self.next_seq)
            .field("epoch", &self.epoch)
            .finish_non_exhaustive()
    }
}

/// Why a rig cannot be served.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("cannot serve rig {rig}: {reason}")]
pub struct ServeError {
    /// Rig id.
    pub rig: String,
    /// What is wrong.
    pub reason: String,
}

impl RigCore {
    /// Serves `rig` with `timing` and `safety`. A rig of kind simulated accepts resets; a
    /// hardware rig only if `reset_supported`.
    pub fn new(
        rig: Box<dyn Rig>,
        timing: TimingMode,
        safety: SafetyConfig,
        reset_supported: bool,
    ) -> Result<Self, ServeError> {
        let mut info = rig.info().clone();
        info.timing = timing;
        let [u_min, u_max] = info.pressure_limits_mpa;
        let safe = safety.safe_pressure_mpa.unwrap_or(u_min);
        if !(safe.is_finite() && (u_min..=u_max).contains(&safe)) {
            return Err(ServeError {
                rig: info.id.clone(),
                reason: format!("safe pressure must lie within [{u_min}, {u_max}] MPa, got {safe}"),
            });
        }
        let descriptor = RigDescriptor {
            info,
            safe_pressure_mpa: safe,
            watchdog_steps: safety.watchdog_steps,
            reset_supported,
        };
        Ok(Self {
            rig,
            descriptor,
            lease: LeaseTable::new(),
            counters: v1::RigCounters::default(),
            next_seq: 0,
            epoch: 0,
            pressure_mpa: safe,
            pending: None,
            awaiting: None,
            missed_steps: 0,
            watchdog_tripped: false,
            started: Instant::now(),
            last_boundary_at: None,
        })
    }

    /// The group of rigs this one steps together with ([`Rig::coupling`]).
    pub fn coupling(&self) -> Option<&str> {
        self.rig.coupling()
    }

    /// What the rig advertises on `info`.
    pub fn descriptor(&self) -> &RigDescriptor {
        &self.descriptor
    }

    /// The `info` reply now: the descriptor and the lease (holder, time left), so that every
    /// controller on the network sees who commands the rig.
    pub fn info_message(&self, now: Instant) -> v1::RigInfo {
        let mut m = v1::RigInfo::from(&self.descriptor);
        if let Some(l) = self.lease.current(now) {
            m.lease_holder = l.holder.clone();
            m.lease_remaining_ms = self.lease.remaining_ms(now);
        }
        m
    }

    /// The rig's info.
    pub fn info(&self) -> &RigInfo {
        &self.descriptor.info
    }

    /// Counters since the agent started.
    pub fn counters(&self) -> &v1::RigCounters {
        &self.counters
    }

    /// Index of the next step.
    pub fn next_seq(&self) -> u64 {
        self.next_seq
    }

    fn status(&self, event: v1::RigEvent, event_seq: u64, detail: String, now: Instant) -> v1::RigStatus {
        v1::RigStatus {
            event: event as i32,
            event_seq,
            detail,
            lease_holder: self.lease.current(now).map(|l| l.holder.clone()).unwrap_or_default(),
            next_seq: self.next_seq,
            watchdog_tripped: self.watchdog_tripped,
            pressure_mpa: self.pressure_mpa,
            uptime_s: now.saturating_duration_since(self.started).as_secs_f64(),
            counters: Some(self.counters),
            event_lease_id: 0,
        }
    }

    fn lease_status(&self, change: LeaseChange, now: Instant) -> v1::RigStatus {
        let (event, detail) = match change {
            LeaseChange::Acquired(h) => (v1::RigEvent::LeaseAcquired, format!("lease acquired by {h}")),
            LeaseChange::Released(h) => (v1::RigEvent::LeaseReleased, format!("lease released by {h}")),
            LeaseChange::Expired(h, id) => {
                let mut s = self.status(v1::RigEvent::LeaseExpired, 0, format!("lease of {h} expired"), now);
                s.event_lease_id = id;
                return s;
            }
        };
        self.status(event, 0, detail, now)
    }

    /// Lets a lapsed lease go; reports it.
    pub fn tick(&mut self, now: Instant) -> Vec<v1::RigStatus> {
        self.lease
            .expire(now)
            .map(|c| self.lease_status(c, now))
            .into_iter()
            .collect()
    }

    /// A periodic status with the counters.
    pub fn heartbeat(&self, now: Instant) -> v1::RigStatus {
        self.status(v1::RigEvent::Heartbeat, 0, String::new(), now)
    }

    /// A command arrived on `command`. Lockstep: steps at once if it is leased, valid and for
    /// the next step. Realtime: keeps it for its step boundary.
    pub fn on_command(&mut self, cmd: &v1::Command, now: Instant) -> Outputs {
        let mut out = Outputs {
            samples: None,
            status: self.tick(now),
        };
        if !self.lease.is_current(cmd.lease_id, now) {
            self.counters.unleased += 1;
            let detail = format!(
                "command seq {} ignored: lease {} is not the current lease; acquire the lease first",
                cmd.seq, cmd.lease_id
            );
            let mut status = self.status(v1::RigEvent::CommandUnleased, cmd.seq, detail, now);
            status.event_lease_id = cmd.lease_id;
            out.status.push(status);
            return out;
        }
        let (pressure_mpa, clamped) = match PamTwin::validate_command(self.info(), &wire::command_from_proto(cmd)) {
            Ok(v) => v,
            Err(reason) => {
                self.counters.rejected += 1;
                let detail = format!("command seq {} rejected: {reason}", cmd.seq);
                out.status
                    .push(self.status(v1::RigEvent::CommandRejected, cmd.seq, detail, now));
                return out;
            }
        };
        let pending = Pending {
            seq: cmd.seq,
            pressure_mpa,
            clamped,
            load_n: cmd.load_n,
        };
        match self.info().timing {
            TimingMode::Lockstep => {
                if cmd.seq != self.next_seq {
                    self.counters.rejected += 1;
                    let detail = format!(
                        "command seq {} rejected: lockstep expects seq {} next",
                        cmd.seq, self.next_seq
                    );
                    out.status
                        .push(self.status(v1::RigEvent::CommandRejected, cmd.seq, detail, now));
                    return out;
                }
                self.step(pending, false, now, &mut out);
            }
            TimingMode::Realtime => {
                if cmd.seq < self.next_seq {
                    self.counters.late_commands += 1;
                    // How late, when it is the command of the step just taken.
                    let by = self
                        .last_boundary_at
                        .filter(|_| cmd.seq + 1 == self.next_seq)
                        .and_then(|b| now.checked_duration_since(b))
                        .map(|d| format!(" by {:.3} ms", d.as_secs_f64() * 1e3))
                        .unwrap_or_default();
                    let detail = format!(
                        "command seq {} arrived after its step boundary{by} (next step is {}); dropped",
                        cmd.seq, self.next_seq
                    );
                    out.status
                        .push(self.status(v1::RigEvent::CommandLate, cmd.seq, detail, now));
                } else if self.pending.is_none_or(|p| p.seq <= cmd.seq) {
                    self.pending = Some(pending);
                }
            }
        }
        out
    }

    /// Realtime: the step boundary of step `next_seq` is now. Applies the command for this
    /// step if it arrived, else holds the previous pressure (flagged late when leased) and
    /// counts toward the watchdog.
    pub fn on_boundary(&mut self, now: Instant) -> Outputs {
        let mut out = Outputs {
            samples: None,
            status: self.tick(now),
        };
        let n = self.next_seq;
        self.last_boundary_at = Some(now);
        let fresh = match self.pending {
            Some(p) if p.seq == n => self.pending.take(),
            Some(p) if p.seq < n => {
                self.pending = None;
                None
            }
            _ => None,
        };
        let leased = self.lease.current(now).is_some();
        let (command, late) = match fresh {
            Some(p) => {
                self.missed_steps = 0;
                if self.watchdog_tripped {
                    self.watchdog_tripped = false;
                    out.status.push(self.status(
                        v1::RigEvent::WatchdogCleared,
                        n,
                        format!("fresh command for step {n}: following commands again"),
                        now,
                    ));
                }
                (p, false)
            }
            None => {
                self.missed_steps = self.missed_steps.saturating_add(1);
                if leased {
                    self.counters.late_steps += 1;
                }
                let k = self.descriptor.watchdog_steps;
                if k > 0 && self.missed_steps >= k && !self.watchdog_tripped {
                    self.watchdog_tripped = true;
                    self.counters.watchdog_trips += 1;
                    let detail = format!(
                        "no fresh command for {} steps: holding the safe pressure {} MPa",
                        self.missed_steps, self.descriptor.safe_pressure_mpa
                    );
                    // Reported with the safe pressure already in effect.
                    self.pressure_mpa = self.descriptor.safe_pressure_mpa;
                    out.status
                        .push(self.status(v1::RigEvent::WatchdogTripped, n, detail, now));
                }
                let u = if self.watchdog_tripped {
                    self.descriptor.safe_pressure_mpa
                } else {
                    self.pressure_mpa
                };
                (
                    Pending {
                        seq: n,
                        pressure_mpa: u,
                        clamped: false,
                        load_n: None,
                    },
                    leased,
                )
            }
        };
        self.step(command, late, now, &mut out);
        out
    }

    fn step(&mut self, p: Pending, late: bool, now: Instant, out: &mut Outputs) {
        let command = StepCommand {
            pressure_mpa: p.pressure_mpa,
            load_n: p.load_n,
        };
        match self.rig.begin_step(&command) {
            Ok(StepStart::Done(samples)) => self.finish(p, late, samples, out),
            Ok(StepStart::Pending) => {
                // A rig on a shared clock (a muscle of an arm): the step is taken once its
                // siblings have their commands; the agent polls for it.
                self.next_seq = p.seq + 1;
                self.awaiting = Some((p, late));
            }
            Err(e) => self.fail(p, e, now, out),
        }
    }

    /// Whether a step waits for the rig's siblings ([`RigCore::poll`] finishes it).
    pub fn is_awaiting(&self) -> bool {
        self.awaiting.is_some()
    }

    /// Finishes a step that waited for the rig's siblings, once its samples are ready.
    pub fn poll(&mut self, now: Instant) -> Outputs {
        let mut out = Outputs::default();
        let Some((p, late)) = self.awaiting else {
            return out;
        };
        match self.rig.poll_step() {
            Ok(Some(samples)) => {
                self.awaiting = None;
                self.finish(p, late, samples, &mut out);
            }
            Ok(None) => {}
            Err(e) => {
                self.awaiting = None;
                self.fail(p, e, now, &mut out);
            }
        }
        out
    }

    fn finish(&mut self, p: Pending, late: bool, samples: StepSamples, out: &mut Outputs) {
        let mut m = wire::samples_to_proto(&samples);
        m.seq = p.seq;
        m.clamped |= p.clamped;
        m.late |= late;
        m.epoch = self.epoch;
        self.pressure_mpa = samples.applied_pressure_mpa;
        self.next_seq = p.seq + 1;
        self.counters.steps += 1;
        if m.clamped {
            self.counters.clamped += 1;
        }
        out.samples = Some(m);
    }

    fn fail(&mut self, p: Pending, e: RigError, now: Instant, out: &mut Outputs) {
        self.counters.faults += 1;
        // A failed realtime step still consumes its slot on the clock; a failed lockstep
        // step leaves its seq free.
        self.next_seq = match self.info().timing {
            TimingMode::Realtime => p.seq + 1,
            TimingMode::Lockstep => p.seq,
        };
        out.status
            .push(self.status(v1::RigEvent::Fault, p.seq, format!("step {} failed: {e}", p.seq), now));
    }

    /// A lease request arrived on `lease`.
    pub fn on_lease(&mut self, req: &v1::LeaseRequest, now: Instant) -> (v1::LeaseReply, Vec<v1::RigStatus>) {
        let mut status = self.tick(now);
        let result = match v1::LeaseAction::try_from(req.action) {
            Ok(v1::LeaseAction::Acquire) => self
                .lease
                .acquire(&req.holder, req.ttl_ms, now)
                .map(|(lease, changes)| {
                    status.extend(changes.into_iter().map(|c| self.lease_status(c, now)));
                    Some(lease)
                }),
            Ok(v1::LeaseAction::Renew) => self.lease.renew(req.lease_id, req.ttl_ms, now).map(Some),
            Ok(v1::LeaseAction::Release) => self.lease.release(req.lease_id, now).map(|c| {
                status.push(self.lease_status(c, now));
                None
            }),
            _ => Err(LeaseRefusal::Invalid(format!(
                "action must be ACQUIRE, RENEW or RELEASE, got {}",
                req.action
            ))),
        };
        let holder = self.lease.current(now).map(|l| l.holder.clone()).unwrap_or_default();
        let reply = match result {
            Ok(lease) => v1::LeaseReply {
                granted: true,
                lease_id: lease.as_ref().map_or(0, |l| l.id),
                holder,
                ttl_ms: lease.as_ref().map_or(0, |l| l.ttl_ms),
                next_seq: self.next_seq,
                reason: String::new(),
                epoch: self.epoch,
            },
            Err(refusal) => v1::LeaseReply {
                granted: false,
                lease_id: 0,
                holder,
                ttl_ms: self.lease.remaining_ms(now),
                next_seq: self.next_seq,
                reason: refusal.to_string(),
                epoch: self.epoch,
            },
        };
        (reply, status)
    }

    /// A reset request arrived on `reset`. Only the lease holder may reset; hardware may
    /// refuse.
    pub fn on_reset(&mut self, req: &v1::ResetRequest, now: Instant) -> (v1::ResetReply, Vec<v1::RigStatus>) {
        let mut status = self.tick(now);
        let reply = |core: &Self, outcome: v1::ResetOutcome, reason: String| v1::ResetReply {
            outcome: outcome as i32,
            reason,
            info: Some(core.info_message(now)),
            next_seq: core.next_seq,
            epoch: core.epoch,
        };
        if !self.lease.is_current(req.lease_id, now) {
            let reason = format!(
                "lease {} is not the current lease: acquire the lease first",
                req.lease_id
            );
            return (reply(self, v1::ResetOutcome::NotLeased, reason), status);
        }
        if !self.descriptor.reset_supported {
            let reason = format!("rig {} does not support resets", self.info().id);
            return (reply(self, v1::ResetOutcome::Unsupported, reason), status);
        }
        let reset = RigReset {
            seed: req.seed,
            tau_s: req.tau_s,
            load_n: req.load_n,
        };
        match self.rig.reset(&reset) {
            Ok(()) => {
                let timing = self.descriptor.info.timing;
                self.descriptor.info = self.rig.info().clone();
                self.descriptor.info.timing = timing;
                self.next_seq = 0;
                self.epoch += 1;
                self.pending = None;
                self.awaiting = None;
                self.missed_steps = 0;
                let detail = format!("reset to seed {} (epoch {})", req.seed, self.epoch);
                status.push(self.status(v1::RigEvent::Reset, 0, detail, now));
                (reply(self, v1::ResetOutcome::Done, String::new()), status)
            }
            Err(RigError::Unsupported { what, .. }) => {
                let reason = format!("rig {} does not support {what}", self.info().id);
                (reply(self, v1::ResetOutcome::Unsupported, reason), status)
            }
            Err(e) => (reply(self, v1::ResetOutcome::Rejected, e.to_string()), status),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use pamrc_core::pam::PamTwin;
    use std::time::Duration;

    fn core(timing: TimingMode, watchdog_steps: u32) -> RigCore {
        RigCore::new(
            Box::new(PamTwin::with_defaults(5)),
            timing,
            SafetyConfig {
                safe_pressure_mpa: Some(0.05),
                watchdog_steps,
            },
            true,
        )
        .unwrap()
    }

    fn acquire(c: &mut RigCore, holder: &str, now: Instant) -> u64 {
        let req = v1::LeaseRequest {
            action: v1::LeaseAction::Acquire as i32,
            holder: holder.into(),
            lease_id: 0,
            ttl_ms: 1000,
        };
        let (reply, _) = c.on_lease(&req, now);
        assert!(reply.granted, "{}", reply.reason);
        reply.lease_id
    }

    fn cmd(seq: u64, u: f64, lease_id: u64) -> v1::Command {
        v1::Command {
            seq,
            pressure_mpa: u,
            load_n: None,
            lease_id,
        }
    }

    #[test]
    fn lockstep_matches_the_bare_twin_and_clamps_with_a_flag() {
        let now = Instant::now();
        let mut c = core(TimingMode::Lockstep, 0);
        let lease = acquire(&mut c, "ctl", now);
        let mut twin = PamTwin::with_defaults(5);
        for (n, u) in [0.3, 0.9, -1.0, 0.45].into_iter().enumerate() {
            let out = c.on_command(&cmd(n as u64, u, lease), now);
            let got = out.samples.unwrap();
            let want = twin.step(&StepCommand::pressure(u)).unwrap();
            assert_eq!(got.values, want.values);
            assert_eq!(got.clamped, want.flags.clamped, "step {n}");
            assert_eq!(got.seq, n as u64);
        }
        assert_eq!(c.counters().clamped, 2);
    }

    #[test]
    fn unleased_nonfinite_and_out_of_sequence_commands_change_nothing() {
        let now = Instant::now();
        let mut c = core(TimingMode::Lockstep, 0);
        let out = c.on_command(&cmd(0, 0.3, 12345), now);
        assert!(out.samples.is_none());
        assert_eq!(out.status[0].event, v1::RigEvent::CommandUnleased as i32);
        let lease = acquire(&mut c, "ctl", now);
        for bad in [f64::NAN, f64::INFINITY, f64::NEG_INFINITY] {
            let out = c.on_command(&cmd(0, bad, lease), now);
            assert!(out.samples.is_none());
            assert_eq!(out.status[0].event, v1::RigEvent::CommandRejected as i32);
        }
        let bad_load = v1::Command {
            load_n: Some(-3.0),
            ..cmd(0, 0.3, lease)
        };
        assert!(c.on_command(&bad_load, now).samples.is_none());
        assert!(c.on_command(&cmd(3, 0.3, lease), now).samples.is_none());
        assert_eq!(c.next_seq(), 0);
        assert_eq!(c.counters().unleased, 1);
        assert_eq!(c.counters().rejected, 5);
        // The rig is untouched: the first real step equals a fresh twin's first step.
        let got = c.on_command(&cmd(0, 0.3, lease), now).samples.unwrap();
        let want = PamTwin::with_defaults(5).step(&StepCommand::pressure(0.3)).unwrap();
        assert_eq!(got.values, want.values);
    }

    #[test]
    fn realtime_holds_the_previous_pressure_when_late_and_trips_the_watchdog() {
        let t0 = Instant::now();
        let mut c = core(TimingMode::Realtime, 3);
        let lease = acquire(&mut c, "ctl", t0);
        c.on_command(&cmd(0, 0.5, lease), t0);
        let s0 = c.on_boundary(t0).samples.unwrap();
        assert!(!s0.late);
        assert_eq!(s0.applied_pressure_mpa, 0.5);
        // Steps 1 and 2 get no command: previous pressure held, flagged late.
        for n in 1..3 {
            let s = c.on_boundary(t0).samples.unwrap();
            assert!(s.late);
            assert_eq!(s.seq, n);
            assert_eq!(s.applied_pressure_mpa, 0.5);
        }
        // Step 3 is the third miss: the watchdog trips to the safe pressure.
        let out = c.on_boundary(t0);
        assert_eq!(out.status[0].event, v1::RigEvent::WatchdogTripped as i32);
        assert!(out.status[0].watchdog_tripped);
        assert_eq!(out.samples.unwrap().applied_pressure_mpa, 0.05);
        // A command for a step that already started is late and dropped.
        let out = c.on_command(&cmd(3, 0.4, lease), t0);
        assert_eq!(out.status[0].event, v1::RigEvent::CommandLate as i32);
        assert_eq!(c.counters().late_commands, 1);
        // A fresh command clears the watchdog.
        c.on_command(&cmd(4, 0.4, lease), t0);
        let out = c.on_boundary(t0);
        assert_eq!(out.status[0].event, v1::RigEvent::WatchdogCleared as i32);
        assert_eq!(out.samples.unwrap().applied_pressure_mpa, 0.4);
        assert_eq!(c.counters().late_steps, 3);
        assert_eq!(c.counters().watchdog_trips, 1);
    }

    #[test]
    fn reset_needs_the_lease_and_restarts_the_sequence() {
        let t0 = Instant::now();
        let mut c = core(TimingMode::Lockstep, 0);
        let req = v1::ResetRequest {
            lease_id: 1,
            seed: 5,
            tau_s: None,
            load_n: None,
        };
        assert_eq!(c.on_reset(&req, t0).0.outcome, v1::ResetOutcome::NotLeased as i32);
        let lease = acquire(&mut c, "ctl", t0);
        let first = c.on_command(&cmd(0, 0.4, lease), t0).samples.unwrap();
        let (reply, _) = c.on_reset(&v1::ResetRequest { lease_id: lease, ..req }, t0);
        assert_eq!(reply.outcome, v1::ResetOutcome::Done as i32);
        assert_eq!((reply.next_seq, reply.epoch), (0, 1));
        let again = c.on_command(&cmd(0, 0.4, lease), t0).samples.unwrap();
        assert_eq!(first.values, again.values);
        assert_eq!(again.epoch, 1);
        let bad = v1::ResetRequest {
            lease_id: lease,
            seed: 1,
            tau_s: Some(-1.0),
            load_n: None,
        };
        assert_eq!(c.on_reset(&bad, t0).0.outcome, v1::ResetOutcome::Rejected as i32);
    }

    #[test]
    fn an_expired_lease_stops_commanding() {
        let t0 = Instant::now();
        let mut c = core(TimingMode::Lockstep, 0);
        let lease = acquire(&mut c, "ctl", t0);
        let later = t0 + Duration::from_millis(1001);
        let out = c.on_command(&cmd(0, 0.3, lease), later);
        assert!(out.samples.is_none());
        assert_eq!(out.status[0].event, v1::RigEvent::LeaseExpired as i32);
        assert_eq!(out.status[1].event, v1::RigEvent::CommandUnleased as i32);
    }
}
