//! The session thread: the one owner of a session's [`Engine`] and rigs. It takes commands
//! (runs of phases, mode and load changes, stop, readouts), steps the engine, sends every
//! step to the observers (who may skip) and to the recorder (never skipped), trains on the
//! job pool while it keeps answering, and expires when idle too long.

use std::collections::{BTreeMap, VecDeque};
use std::sync::atomic::Ordering;
use std::sync::mpsc::{Receiver, RecvTimeoutError};
use std::sync::Arc;
use std::time::{Duration, Instant};

use tokio::sync::{broadcast, watch};

use super::command::{Command, Sink};
use super::snapshots::{ReadoutSnapshot, Snapshots};
use super::{live, timing, Live, IDLE_POLL, PROGRESS_EVERY, TRAINING_POLL};
use crate::base::error::{ApiError, ApiResult};
use crate::base::limits::exhausted;
use crate::domain::rigs::{RigHub, SessionRigs};
use crate::state::jobs::{JobHandle, Jobs};
use crate::state::recording::{ReadoutRow, Recorder, Row};
use pamrc_core::reservoir::metrics::nmse;
use pamrc_core::reservoir::Lambda;
use pamrc_core::session::{check_target_mix, Engine, PhaseKind, PhaseSpec, StepOutcome, TrainReport, TrainingOutcome};
use pamrc_proto::v1;
use pamrc_rig::Rig;
pub(super) struct QueuedPhase {
    run: u64,
    index: u32,
    spec: PhaseSpec,
    lambda: Option<Lambda>,
}

pub(super) struct RunState {
    sink: Sink,
    results: Vec<v1::PhaseResult>,
    remaining: usize,
}

pub(super) struct Current {
    phase: QueuedPhase,
    step: u64,
    first_step: u64,
    label: Arc<str>,
    /// (ŷ, target) per output for the NMSE of an OPEN phase or of a CLOSED one that learns
    /// online (a priori: each ŷ before its step's update).
    pairs: Vec<(Vec<f64>, Vec<f64>)>,
    /// Online updates made in the phase.
    online_updates: u64,
}

pub(super) struct Actor {
    pub(super) id: String,
    pub(super) owner: String,
    pub(super) rig_ids: Vec<String>,
    pub(super) tau_s: f64,
    pub(super) engine: Engine,
    pub(super) rigs: SessionRigs,
    pub(super) recorder: Option<Recorder>,
    pub(super) info: watch::Sender<v1::SessionInfo>,
    pub(super) steps: broadcast::Sender<Arc<v1::StepEvent>>,
    /// The last steps, for a page opened later.
    pub(super) recent: super::RecentSteps,
    pub(super) queue: VecDeque<QueuedPhase>,
    pub(super) runs: BTreeMap<u64, RunState>,
    pub(super) next_run: u64,
    pub(super) current: Option<Current>,
    pub(super) error: String,
    /// Whether the last step ran closed loop.
    pub(super) closed: bool,
    pub(super) hub_rigs: Arc<RigHub>,
    pub(super) live: Arc<Live>,
    /// Why the session failed for good; set once, read by every stream of the session.
    pub(super) ended: watch::Sender<Option<ApiError>>,
    /// The same, for the refusal of later runs.
    pub(super) fatal: Option<ApiError>,
    pub(super) max_queued_steps: u64,
    /// Online learning, multiply-adds per second at the step rate 1/τ (admission).
    pub(super) max_online_work_per_s: f64,
    /// The readout versions kept for GetReadout.
    pub(super) snapshots: Snapshots,
    pub(super) jobs: Arc<Jobs>,
    /// The training of the running TRAIN phase, on the job pool.
    pub(super) training: Option<JobHandle<TrainingOutcome>>,
    /// Expire after this long without a step or a command (none: never).
    pub(super) idle_timeout: Option<Duration>,
    /// The last step or command.
    pub(super) last_activity: Instant,
    pub(super) expirations: broadcast::Sender<(String, String)>,
    pub(super) changes: broadcast::Sender<v1::SessionChange>,
    /// The closed-loop windows of the live bifurcation diagram.
    pub(super) windows: live::LiveWindows,
    pub(super) last_train: Option<v1::TrainResponse>,
    /// Control latency and step-start spread of every step (no allocation per step).
    pub(super) timer: Box<timing::StepTimer>,
    /// The notice on every step event and the info while it holds (a booking ahead).
    pub(super) notice: String,
    /// Set by [`Command::End`]: the session ends with this message after the command.
    pub(super) end_why: Option<String>,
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
    pub(super) fn publish_info(&self) {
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
            notice: self.notice.clone(),
        };
        self.info.send_replace(info);
    }

    pub(super) fn run(mut self, rx: Receiver<Command>) {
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
        if let Some(why) = self.end_why.take() {
            return self.end_with(why);
        }
        self.finish();
    }

    /// No step and no call for `timeout`: the session ends ([`Actor::end_with`]).
    fn expire(self, timeout: Duration) {
        let why = format!(
            "session {} of `{}` expired: no steps and no calls for {} (the server's --session-idle-timeout); its rigs were released and its recording finished",
            self.id,
            self.owner,
            humantime::format_duration(Duration::from_secs(timeout.as_secs().max(1)))
        );
        self.end_with(why);
    }

    /// The session ends for `why` (idle expiry, another's booking): the recording is
    /// finished, the rigs go back, the info says EXPIRED and why, and the owner's streams
    /// are told (through the server's announcer, [`SessionHub::expirations`]). The hub keeps
    /// the session's handle (and with it the step channel, so its streams end with the
    /// notice, not before it).
    fn end_with(mut self, why: String) {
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
            Command::Stop { why, reply } => {
                self.abort_all(ApiError::FailedPrecondition(format!("session {} was {why}", self.id)));
                self.announce(v1::SessionChangeKind::Stopped, None, why);
                let _ = reply.send(());
            }
            Command::GetReadout { version, reply } => {
                let current = self.engine.readout().map(|r| ReadoutSnapshot {
                    version: self.engine.readout_version(),
                    step: self.engine.steps(),
                    readout: r.clone(),
                });
                let _ = reply.send(self.snapshots.answer(&self.id, version, current));
            }
            Command::PutReadout { readout, reply } => {
                let r = self.engine.set_readout(readout).map_err(ApiError::from);
                self.keep_readout();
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
            Command::Notice { text } => {
                if text != self.notice {
                    self.notice = text;
                    if !self.notice.is_empty() {
                        for run in self.runs.values() {
                            if let Sink::Protocol { tx, .. } = &run.sink {
                                let _ = tx.try_send(Ok(v1::ProtocolEvent {
                                    event: Some(v1::protocol_event::Event::Notice(self.notice.clone())),
                                }));
                            }
                        }
                    }
                    self.publish_info();
                }
            }
            Command::End { why } => {
                self.abort_all(ApiError::Aborted(why.clone()));
                self.end_why = Some(why);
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
                online_updates: 0,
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
        let scored = cur.phase.spec.kind == PhaseKind::Open || cur.phase.spec.online.is_some();
        if out.online.is_some() {
            cur.online_updates += 1;
        }
        if scored && !out.y_hat.is_empty() && !out.target.is_empty() {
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
        if out.online.is_some() && self.snapshots.due(self.engine.steps()) {
            self.keep_readout();
        }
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
        // Online learning: its work per second at the rigs' rate, against the server's bound.
        for (p, _) in phases {
            let Some(o) = &p.online else { continue };
            let per_step = self.engine.online_multiply_adds_per_step(o);
            let per_s = per_step / self.tau_s;
            if per_s > self.max_online_work_per_s {
                let every = o.every_steps.max(1);
                let needed = (per_s * every as f64 / self.max_online_work_per_s).ceil() as u64;
                return Err(ApiError::InvalidArgument(format!(
                    "phase {}: online learning ({} on D = {} state values, {} outputs, every {every} steps at tau = {} s) would cost {per_s:.3e} multiply-adds per second, above the server's max_online_work_per_s = {:.3e}: set online.every_steps >= {needed}, use LMS (O(D) per update), or a smaller state (fewer sensors or sub-samples)",
                    p.label,
                    o.learner.name(),
                    self.engine.dim(),
                    self.engine.outputs(),
                    self.tau_s,
                    self.max_online_work_per_s
                )));
            }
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
        // Every step, for a page opened later: what its frames draw, nothing more (shared
        // with the ring; the full event below is built only for its receivers).
        let light = Arc::new(v1::StepEvent {
            n: out.n,
            phase: label.to_string(),
            phase_kind: phase_kind_proto(kind) as i32,
            closed: out.closed,
            u_mpa: out.u_mpa.clone(),
            y_hat: out.y_hat.clone(),
            target: out.target.clone(),
            load_n: out.load_n.clone(),
            state: Vec::new(),
            samples: Vec::new(),
            skipped: 0,
            server_time_unix_ns: crate::base::clock::unix_now_ns(),
            decimated: 0,
            replayed: false,
            readout_version: out.readout_version,
            weight_change_norm: out.online.as_ref().map(|u| u.weight_change_norm),
            notice: self.notice.clone(),
        });
        {
            let mut recent = self.recent.lock().unwrap_or_else(std::sync::PoisonError::into_inner);
            if recent.len() == super::RECENT_STEPS {
                recent.pop_front();
            }
            recent.push_back(light.clone());
        }
        if self.steps.receiver_count() > 0 || wants_protocol {
            let event = v1::StepEvent {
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
                ..(*light).clone()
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
            online_updates: cur.online_updates,
            readout_version: if cur.phase.spec.online.is_some() {
                self.engine.readout_version()
            } else {
                0
            },
        };
        // Every phase's last readout is kept (a TRAIN's fit, an online phase's last weights).
        self.keep_readout();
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

    /// Keeps a snapshot of the current readout (if it is a version not kept yet), and
    /// records it in the recording's weight trajectory.
    fn keep_readout(&mut self) {
        let Some(r) = self.engine.readout() else { return };
        let (version, step) = (self.engine.readout_version(), self.engine.steps());
        if !self.snapshots.keep(version, step, r) {
            return;
        }
        if let Some(rec) = &self.recorder {
            let row = ReadoutRow {
                n: step,
                version,
                dim: r.dim,
                weights: r.weights.clone(),
                bias: r.bias.clone(),
            };
            // A writer that failed fails the session at its next step's row, with the reason.
            if let Err(e) = rec.record_readout(row) {
                tracing::warn!(session = %self.id, "readout version {version} is not in the recording: {e}");
            }
        }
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
        // A caller told of the stop reads timing that includes the last step taken (the
        // timer hands its buffer over every FLUSH_EVERY steps, and at a phase's end).
        self.timer.flush_now();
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
