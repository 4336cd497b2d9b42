//! The JSON shapes of the dashboard's API, built from the protobuf messages the hubs hand
//! out (non-finite numbers become `null`, as serde_json writes them).

use serde::Serialize;

use crate::base::model::{session_state_name, ItemState};
use crate::domain::sessions::live::{Diagram, LastWindow, Window};
use pamrc_core::reservoir::switch::SwitchReading;
use pamrc_proto::v1;

/// A sensor channel.
#[derive(Debug, Clone, Serialize)]
pub struct Sensor {
    /// Name.
    pub name: String,
    /// Unit.
    pub unit: String,
}

/// A rig with its live status.
#[derive(Debug, Clone, Serialize)]
pub struct Rig {
    /// Rig id.
    pub id: String,
    /// "simulated" or "hardware".
    pub kind: &'static str,
    /// "lockstep" or "realtime".
    pub timing: &'static str,
    /// Present now.
    pub online: bool,
    /// Grant holder; empty if free.
    pub holder: String,
    /// Session using it; empty if none.
    pub session_id: String,
    /// Load in effect, N (null before the first step).
    pub load_n: f64,
    /// Steps seen since the server found it.
    pub steps_seen: u64,
    /// Of those, late ones.
    pub late_steps: u64,
    /// Watchdog trips reported.
    pub watchdog_trips: u64,
    /// The watchdog holds the safe pressure now.
    pub watchdog_tripped: bool,
    /// τ, s.
    pub tau_s: f64,
    /// L.
    pub subsamples: u32,
    /// Sensor channels, in sample column order.
    pub sensors: Vec<Sensor>,
    /// [u_min, u_max], MPa.
    pub pressure_limits_mpa: [f64; 2],
    /// [F_min, F_max], N.
    pub load_limits_n: [f64; 2],
}

impl From<&v1::RigState> for Rig {
    fn from(r: &v1::RigState) -> Self {
        let info = r.info.clone().unwrap_or_default();
        Self {
            id: info.id.clone(),
            kind: match v1::RigKind::try_from(info.kind) {
                Ok(v1::RigKind::Hardware) => "hardware",
                Ok(v1::RigKind::Simulated) => "simulated",
                _ => "unknown",
            },
            timing: match v1::TimingMode::try_from(info.timing) {
                Ok(v1::TimingMode::Realtime) => "realtime",
                Ok(v1::TimingMode::Lockstep) => "lockstep",
                _ => "unknown",
            },
            online: r.online,
            holder: r.holder.clone(),
            session_id: r.session_id.clone(),
            load_n: r.load_n,
            steps_seen: r.steps_seen,
            late_steps: r.late_steps,
            watchdog_trips: r.watchdog_trips,
            watchdog_tripped: r.watchdog_tripped,
            tau_s: info.tau_s,
            subsamples: info.subsamples,
            sensors: info
                .sensors
                .iter()
                .map(|s| Sensor {
                    name: s.name.clone(),
                    unit: s.unit.clone(),
                })
                .collect(),
            pressure_limits_mpa: [info.pressure_min_mpa, info.pressure_max_mpa],
            load_limits_n: [info.load_min_n, info.load_max_n],
        }
    }
}

/// A readout fit.
#[derive(Debug, Clone, Serialize)]
pub struct Train {
    /// NMSE on the training rows, per output.
    pub train_nmse: Vec<f64>,
    /// NMSE on the validation block (validated λ only).
    pub validation_nmse: Option<f64>,
    /// λ.
    pub lambda: f64,
    /// Rows.
    pub rows: u64,
}

/// A session.
#[derive(Debug, Clone, Serialize)]
pub struct Session {
    /// Session id.
    pub id: String,
    /// Client that created it.
    pub owner: String,
    /// Rigs, in state order.
    pub rig_ids: Vec<String>,
    /// Sensors of the state.
    pub sensors: Vec<String>,
    /// "idle", "running", "failed", "deleted".
    pub state: &'static str,
    /// Steps taken.
    pub steps: u64,
    /// Steps per second over the last second (null until measured).
    pub steps_per_s: Option<f64>,
    /// Training rows collected.
    pub collected: u64,
    /// A readout is trained.
    pub has_readout: bool,
    /// "open" or "closed" loop.
    pub mode: &'static str,
    /// Running phase label; empty when idle.
    pub phase: String,
    /// Running phase kind ("washout", ...; empty when idle).
    pub phase_kind: &'static str,
    /// Phases queued or running.
    pub queued_phases: u32,
    /// Recording id; empty without one.
    pub recording_id: String,
    /// Why it failed.
    pub error: String,
    /// Eq. 6 clamp, MPa.
    pub clamp_mpa: [f64; 2],
    /// State dimension D.
    pub state_dim: u32,
    /// Outputs K.
    pub outputs: u32,
    /// The last fit.
    pub last_train: Option<Train>,
}

/// Name of a phase kind (empty for none).
pub fn phase_kind_name(kind: i32) -> &'static str {
    match v1::PhaseKind::try_from(kind) {
        Ok(v1::PhaseKind::Washout) => "washout",
        Ok(v1::PhaseKind::Collect) => "collect",
        Ok(v1::PhaseKind::Train) => "train",
        Ok(v1::PhaseKind::Open) => "open",
        Ok(v1::PhaseKind::Closed) => "closed",
        _ => "",
    }
}

impl Session {
    /// From the hub's info and the measured rate.
    pub fn of(s: &v1::SessionInfo, steps_per_s: Option<f64>) -> Self {
        Self {
            id: s.session_id.clone(),
            owner: s.owner.clone(),
            rig_ids: s.rig_ids.clone(),
            sensors: s.sensors.clone(),
            state: session_state_name(s.state),
            steps: s.steps,
            steps_per_s,
            collected: s.collected,
            has_readout: s.has_readout,
            mode: if s.closed_loop { "closed" } else { "open" },
            phase: s.phase.clone(),
            phase_kind: phase_kind_name(s.phase_kind),
            queued_phases: s.queued_phases,
            recording_id: s.recording_id.clone(),
            error: s.error.clone(),
            clamp_mpa: [s.clamp_min_mpa, s.clamp_max_mpa],
            state_dim: s.state_dim,
            outputs: s.outputs,
            last_train: s.last_train.as_ref().map(|t| Train {
                train_nmse: t.train_nmse.clone(),
                validation_nmse: t.validation_nmse,
                lambda: t.lambda,
                rows: t.rows,
            }),
        }
    }
}

/// The overview page.
#[derive(Debug, Clone, Serialize)]
pub struct Overview {
    /// Every rig.
    pub rigs: Vec<Rig>,
    /// The pools of equivalent rigs.
    pub pools: Vec<Pool>,
    /// Every session.
    pub sessions: Vec<Session>,
    /// The experiment queue (queued and running items, the rigs' queues); `null` before the
    /// queue's scheduler has run its first round.
    pub queue: Option<Queue>,
    /// Seconds since the dashboard started.
    pub uptime_s: f64,
}

/// A pool of equivalent rigs.
#[derive(Debug, Clone, Serialize)]
pub struct Pool {
    /// Its name (`pool:NAME` asks for one of its rigs).
    pub name: String,
    /// Its rigs, in the order they are tried.
    pub members: Vec<PoolMember>,
    /// Members online, equivalent and free now.
    pub free: u32,
}

/// A rig of a pool.
#[derive(Debug, Clone, Serialize)]
pub struct PoolMember {
    /// The rig.
    pub rig_id: String,
    /// In the pool now (online and equivalent).
    pub compatible: bool,
    /// Why not, when it is not.
    pub excluded: String,
}

impl From<&v1::RigPool> for Pool {
    fn from(p: &v1::RigPool) -> Self {
        Self {
            name: p.name.clone(),
            members: p
                .members
                .iter()
                .map(|m| PoolMember {
                    rig_id: m.rig_id.clone(),
                    compatible: m.compatible,
                    excluded: m.excluded.clone(),
                })
                .collect(),
            free: p.free,
        }
    }
}

/// A recording.
#[derive(Debug, Clone, Serialize)]
pub struct Recording {
    /// Recording id.
    pub id: String,
    /// Its session.
    pub session_id: String,
    /// "recording", "complete", "interrupted".
    pub status: &'static str,
    /// Rows flushed.
    pub rows: u64,
    /// Unix time of creation, s.
    pub created_unix_s: Option<f64>,
    /// Unix time of the last update, s.
    pub updated_unix_s: Option<f64>,
    /// Rigs.
    pub rigs: Vec<String>,
    /// Parquet columns.
    pub columns: usize,
    /// Where its parts are on the server.
    pub path: String,
}

impl From<&v1::RecordingInfo> for Recording {
    fn from(r: &v1::RecordingInfo) -> Self {
        let manifest: serde_json::Value = serde_json::from_str(&r.manifest_json).unwrap_or_default();
        Self {
            id: r.recording_id.clone(),
            session_id: r.session_id.clone(),
            status: match v1::RecordingStatus::try_from(r.status) {
                Ok(v1::RecordingStatus::Recording) => "recording",
                Ok(v1::RecordingStatus::Complete) => "complete",
                Ok(v1::RecordingStatus::Interrupted) => "interrupted",
                _ => "unknown",
            },
            rows: r.rows,
            created_unix_s: manifest.get("created_unix_s").and_then(serde_json::Value::as_f64),
            updated_unix_s: manifest.get("updated_unix_s").and_then(serde_json::Value::as_f64),
            rigs: manifest
                .pointer("/layout/rigs")
                .and_then(|v| serde_json::from_value(v.clone()).ok())
                .unwrap_or_default(),
            columns: r.columns.len(),
            path: r.path.clone(),
        }
    }
}

/// The branches of one load.
#[derive(Debug, Clone, Serialize)]
pub struct Branches {
    /// Load, N.
    pub load_n: f64,
    /// Diagram values at this load, MPa (or the sensor's unit for MINIMA).
    pub values: Vec<f64>,
    /// "static", "periodic:K", "chaotic" (EXTREMA, VALUES).
    pub regime: String,
    /// Dominant period, s (EXTREMA).
    pub dominant_period_s: Option<f64>,
    /// The attractor's period in steps and seconds (EXTREMA, VALUES; none when static).
    pub period_steps: Option<f64>,
    /// The same in seconds.
    pub period_s: Option<f64>,
    /// Half the 5-95 % spread of u, MPa.
    pub amplitude_mpa: f64,
    /// u rides the clamp (a plateau at its highest or lowest value).
    pub rides_clamp: bool,
}

impl From<&v1::LoadBranches> for Branches {
    fn from(b: &v1::LoadBranches) -> Self {
        Self {
            load_n: b.load_n,
            values: b.values.clone(),
            regime: b.regime.clone(),
            dominant_period_s: b.dominant_period_s,
            period_steps: b.period_steps,
            period_s: b.period_s,
            amplitude_mpa: b.amplitude_mpa,
            rides_clamp: b.rides_clamp,
        }
    }
}

/// A column of the live diagram.
#[derive(Debug, Clone, Serialize)]
pub struct DiagramWindow {
    /// Index among all windows of the session.
    pub index: usize,
    /// Load, N.
    pub load_n: f64,
    /// First closed-loop step.
    pub first_step: u64,
    /// Closed-loop steps (before the discard).
    pub steps: usize,
    /// The load has moved on.
    pub complete: bool,
    /// Local extrema of u (paper Fig. 7 A, B).
    pub extrema: Branches,
    /// Last values of u (Fig. 7 C, D).
    pub values: Branches,
}

impl DiagramWindow {
    fn of(index: usize, w: &Window) -> Self {
        Self {
            index,
            load_n: w.load_n,
            first_step: w.first_step,
            steps: w.steps,
            complete: w.complete,
            extrema: (&w.extrema).into(),
            values: (&w.values).into(),
        }
    }
}

/// Spectrum and signal of the latest window.
#[derive(Debug, Clone, Serialize)]
pub struct LastWindowDto {
    /// Load, N.
    pub load_n: f64,
    /// u_n after the discard, MPa (the return map pairs neighbours).
    pub u_mpa: Vec<f64>,
    /// Welch frequencies, Hz.
    pub frequency_hz: Vec<f64>,
    /// Power spectral density, MPa² Hz⁻¹.
    pub power: Vec<f64>,
}

impl From<&LastWindow> for LastWindowDto {
    fn from(l: &LastWindow) -> Self {
        Self {
            load_n: l.load_n,
            u_mpa: l.u_mpa.clone(),
            frequency_hz: l.spectrum.frequency_hz.clone(),
            power: l.spectrum.power.clone(),
        }
    }
}

/// The live diagram, or the part of it a client has not had yet.
#[derive(Debug, Clone, Serialize)]
pub struct DiagramUpdate {
    /// Snapshot revision.
    pub revision: u64,
    /// Discarded steps per window.
    pub discard_steps: usize,
    /// Complete windows from index `windows[0].index` on.
    pub windows: Vec<DiagramWindow>,
    /// Total complete windows so far.
    pub total: usize,
    /// The window being filled as of the last phase end.
    pub open: Option<DiagramWindow>,
    /// Spectrum and signal of the latest analysed window.
    pub last: Option<LastWindowDto>,
    /// The first complete window whose attractor differs from the first one's, N (as
    /// `Analysis.Bifurcation`'s `switch_load_n`).
    pub switch_load_n: Option<f64>,
    /// What changed there: kind, branches, period, amplitude or clamp.
    pub switch_change: Option<String>,
    /// The windows read by each of the paper's switch rules (Fig. 7A-D), first_change first.
    pub switches: Vec<SwitchDto>,
}

/// One switch rule's reading of the windows (`pamrc_core::reservoir::switch::read`).
#[derive(Debug, Clone, Serialize)]
pub struct SwitchDto {
    /// The rule's name (`abrupt_change`, ...), as `Analysis.Bifurcation`'s `switch_rule`.
    pub rule: &'static str,
    /// The paper's sentence the rule implements.
    pub paper: &'static str,
    /// Its switching load, N.
    pub load_n: Option<f64>,
    /// What changed into what, or what the rule found.
    pub reason: String,
}

impl From<&SwitchReading> for SwitchDto {
    fn from(r: &SwitchReading) -> Self {
        Self {
            rule: r.rule.name(),
            paper: r.rule.paper_sentence(),
            load_n: r.load_n,
            reason: r.reason.clone(),
        }
    }
}

impl DiagramUpdate {
    /// The windows of `d` from absolute index `from` on (and the rest of the snapshot).
    pub fn of(d: &Diagram, from: usize) -> Self {
        let start = from.saturating_sub(d.dropped).min(d.windows.len());
        let total = d.dropped + d.windows.len();
        Self {
            revision: d.revision,
            discard_steps: crate::domain::sessions::live::LIVE_DISCARD_STEPS,
            windows: d.windows[start..]
                .iter()
                .enumerate()
                .map(|(i, w)| DiagramWindow::of(d.dropped + start + i, w))
                .collect(),
            total,
            open: d.open.as_ref().map(|w| DiagramWindow::of(total, w)),
            last: d.last.as_deref().map(LastWindowDto::from),
            switch_load_n: d.switch.map(|(load_n, _)| load_n),
            switch_change: d.switch.map(|(_, change)| change.to_string()),
            switches: d.readings.iter().map(SwitchDto::from).collect(),
        }
    }
}

/// The experiment queue as the overview shows it.
#[derive(Debug, Clone, Serialize)]
pub struct Queue {
    /// Queued and running items, in queue order.
    pub items: Vec<QueueItem>,
    /// Each rig with a queue: paused, running item, items waiting, what blocks it.
    pub rigs: Vec<QueueRig>,
}

/// One queued or running item.
#[derive(Debug, Clone, Serialize)]
pub struct QueueItem {
    /// Item id (`q17`).
    pub id: String,
    /// Its submitter.
    pub owner: String,
    /// Its label.
    pub label: String,
    /// Its rigs.
    pub rig_ids: Vec<String>,
    /// "queued" or "running".
    pub state: &'static str,
    /// 1 + the queued items before it on its rigs (0 once running).
    pub position: u32,
    /// Steps done and in all.
    pub done_steps: u64,
    /// Steps in all.
    pub total_steps: u64,
    /// Its session once it runs.
    pub session_id: String,
}

/// A rig's queue.
#[derive(Debug, Clone, Serialize)]
pub struct QueueRig {
    /// Rig id.
    pub rig_id: String,
    /// Paused by an admin.
    pub paused: bool,
    /// The item running on it, if any.
    pub running_item_id: String,
    /// Items waiting for it.
    pub queued: u32,
    /// What keeps its next item from starting (a session, a grant), if anything.
    pub blocked_by: String,
}

impl Queue {
    /// From the scheduler's snapshot.
    pub fn of(s: &v1::QueueSnapshot) -> Self {
        Self {
            items: s
                .items
                .iter()
                .map(|i| QueueItem {
                    id: i.item_id.clone(),
                    owner: i.owner.clone(),
                    label: i.label.clone(),
                    rig_ids: i.rig_ids.clone(),
                    state: ItemState::from_proto(i.state).map_or("unknown", ItemState::as_str),
                    position: i.position,
                    done_steps: i.done_steps,
                    total_steps: i.total_steps,
                    session_id: i.session_id.clone(),
                })
                .collect(),
            rigs: s
                .rigs
                .iter()
                .map(|r| QueueRig {
                    rig_id: r.rig_id.clone(),
                    paused: r.paused,
                    running_item_id: r.running_item_id.clone(),
                    queued: r.queued,
                    blocked_by: r.blocked_by.clone(),
                })
                .collect(),
        }
    }
}
