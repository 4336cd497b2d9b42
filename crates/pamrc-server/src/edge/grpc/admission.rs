//! Admission: the cost bound of every request, derived from its parameters before any work
//! starts. Each request type implements [`Admit`]: the lengths of its ids and labels, its
//! steps, phases, signal values and signal work, its IPC size; `Api::begin` runs it after
//! the caller's rate limit. Checks of values (finite, in range) stay in [`crate::domain::convert`]
//! and the science core; here is what a request would cost.

use crate::base::error::{ApiError, ApiResult};
use crate::base::limits::{clip, over, Limits};
use pamrc_core::reservoir::Signal;
use pamrc_proto::v1;

/// Most sensors a session may name (the twin has four).
const MAX_SENSORS: usize = 64;
/// Most rigs one telemetry stream may name.
const MAX_STREAM_RIGS: usize = 1024;
/// Characters of short keyword fields (distribution, threshold, max_delay).
const MAX_KEYWORD_LEN: usize = 256;

/// The cost bound of a request.
pub trait Admit {
    /// Counted against the caller's rig-step rate (`Rigs.StepRig`), not the request rate.
    const RIG_STEP: bool = false;
    /// Refuses the request if it would cost more than `limits` allow.
    fn admit(&self, limits: &Limits) -> ApiResult<()>;
}

fn chars(field: &str, value: &str, max: usize, name: &str) -> ApiResult<()> {
    let n = value.chars().count();
    if n > max {
        return Err(ApiError::InvalidArgument(format!(
            "{field} `{}` is {n} characters, more than the limit {name} = {max} (pamrc serve {})",
            clip(value),
            crate::base::limits::flag(name)
        )));
    }
    Ok(())
}

fn id(field: &str, value: &str, l: &Limits) -> ApiResult<()> {
    chars(field, value, l.max_id_len, "max_id_len")
}

fn label(field: &str, value: &str, l: &Limits) -> ApiResult<()> {
    chars(field, value, l.max_label_len, "max_label_len")
}

fn keyword(field: &str, value: &str) -> ApiResult<()> {
    let n = value.chars().count();
    if n > MAX_KEYWORD_LEN {
        return Err(ApiError::InvalidArgument(format!(
            "{field} `{}` is {n} characters; at most {MAX_KEYWORD_LEN}",
            clip(value)
        )));
    }
    Ok(())
}

fn ids(field: &str, values: &[String], max: usize, name: &str, l: &Limits) -> ApiResult<()> {
    if values.len() > max {
        return Err(over(&format!("{field}: count"), values.len(), name, max));
    }
    values.iter().try_for_each(|v| id(field, v, l))
}

/// The values a phase's signal `s` takes (the sequence, or what is generated: offset +
/// steps + 1), and the work of generating them; `None` when offset + steps overflows.
fn signal_cost(s: &v1::Signal, offset: u64, steps: u64) -> Option<(u64, u64)> {
    use v1::signal::Kind;
    let generated = offset.checked_add(steps)?.checked_add(1)?;
    Some(match &s.kind {
        Some(Kind::Sequence(x)) => (x.values_mpa.len() as u64, x.values_mpa.len() as u64),
        Some(Kind::Rossler(x)) => {
            let sig = Signal::Rossler {
                a: x.a,
                b: x.b,
                c: x.c,
                sample_interval: x.sample_interval,
                low_mpa: x.low_mpa,
                high_mpa: x.high_mpa,
            };
            let work = usize::try_from(generated).map(|n| sig.work(n)).unwrap_or(u128::MAX);
            (generated, u64::try_from(work).unwrap_or(u64::MAX))
        }
        Some(Kind::Logistic(_)) => (generated, generated.saturating_add(1000)),
        _ => (generated, generated),
    })
}

/// The phases of one request: count, steps per phase and in all, labels, and the values and
/// work of their signals.
pub fn phases(phases: &[v1::Phase], l: &Limits) -> ApiResult<()> {
    if phases.len() > l.max_phases {
        return Err(over("phases in the request", phases.len(), "max_phases", l.max_phases));
    }
    let mut steps_total: u64 = 0;
    let mut values_total: u64 = 0;
    let mut work_total: u64 = 0;
    for (i, p) in phases.iter().enumerate() {
        label(&format!("phase {i}: label"), &p.label, l)?;
        let train = p.kind == v1::PhaseKind::Train as i32;
        let steps = if train { 0 } else { p.steps };
        if steps > l.max_phase_steps {
            return Err(over(
                &format!("phase {i}: steps"),
                steps,
                "max_phase_steps",
                l.max_phase_steps,
            ));
        }
        steps_total = steps_total.saturating_add(steps);
        if steps_total > l.max_request_steps {
            return Err(over(
                &format!("steps of the request (up to phase {i})"),
                steps_total,
                "max_request_steps",
                l.max_request_steps,
            ));
        }
        if p.signals.len() > l.max_rigs_per_session {
            return Err(over(
                &format!("phase {i}: signals"),
                p.signals.len(),
                "max_rigs_per_session",
                l.max_rigs_per_session,
            ));
        }
        if let Some(t) = &p.target {
            id(&format!("phase {i}: target sensor"), &t.sensor, l)?;
        }
        rig_loads(&format!("phase {i}: rig_loads"), &p.rig_loads, l)?;
        for (k, s) in p.signals.iter().enumerate() {
            if let Some(v1::signal::Kind::Rossler(x)) = &s.kind {
                // NaN too: it is not within the limit.
                if x.sample_interval.is_nan() || x.sample_interval > l.max_rossler_sample_interval {
                    return Err(over(
                        &format!("phase {i}, signal {k}: Rössler sample_interval"),
                        x.sample_interval,
                        "max_rossler_sample_interval",
                        l.max_rossler_sample_interval,
                    ));
                }
            }
            let (values, work) = signal_cost(s, p.signal_offset, steps).ok_or_else(|| {
                ApiError::InvalidArgument(format!(
                    "phase {i}, signal {k}: signal_offset {} + {steps} steps overflows; use an offset within the signal",
                    p.signal_offset
                ))
            })?;
            values_total = values_total.saturating_add(values);
            work_total = work_total.saturating_add(work);
            if values_total > l.max_signal_values {
                return Err(over(
                    &format!("signal values of the request (up to phase {i}, signal {k}; a generated signal has offset + steps + 1)"),
                    values_total,
                    "max_signal_values",
                    l.max_signal_values,
                ));
            }
            if work_total > l.max_signal_work {
                return Err(over(
                    &format!("signal generation work of the request (up to phase {i}, signal {k})"),
                    work_total,
                    "max_signal_work",
                    l.max_signal_work,
                ));
            }
        }
    }
    Ok(())
}

/// Load schedules of single rigs: at most one per rig of a session, ids bounded.
fn rig_loads(field: &str, loads: &[v1::RigLoad], l: &Limits) -> ApiResult<()> {
    if loads.len() > l.max_rigs_per_session {
        return Err(over(
            &format!("{field}: count"),
            loads.len(),
            "max_rigs_per_session",
            l.max_rigs_per_session,
        ));
    }
    loads
        .iter()
        .try_for_each(|r| id(&format!("{field}: rig_id"), &r.rig_id, l))
}

/// A list of sensor names: at most [`MAX_SENSORS`], each an id.
fn sensors(field: &str, names: &[String], l: &Limits) -> ApiResult<()> {
    if names.len() > MAX_SENSORS {
        return Err(ApiError::InvalidArgument(format!(
            "{field} names {} channels; at most {MAX_SENSORS}",
            names.len()
        )));
    }
    names.iter().try_for_each(|s| id("sensor", s, l))
}

impl Admit for v1::SetSessionLoadRequest {
    fn admit(&self, l: &Limits) -> ApiResult<()> {
        id("session_id", &self.session_id, l)?;
        rig_loads("rig_loads", &self.rig_loads, l)
    }
}

impl Admit for v1::CreateSessionRequest {
    fn admit(&self, l: &Limits) -> ApiResult<()> {
        ids(
            "rig_ids",
            &self.rig_ids,
            l.max_rigs_per_session,
            "max_rigs_per_session",
            l,
        )?;
        sensors("sensors", &self.sensors, l)?;
        if self.rig_settings.len() > l.max_rigs_per_session {
            return Err(over(
                "rig_settings: count",
                self.rig_settings.len(),
                "max_rigs_per_session",
                l.max_rigs_per_session,
            ));
        }
        for r in &self.rig_settings {
            id("rig_settings: rig_id", &r.rig_id, l)?;
            sensors("rig_settings: sensors", &r.sensors, l)?;
        }
        if self.tau_s > l.max_tau_s {
            return Err(over("tau_s", self.tau_s, "max_tau_s", l.max_tau_s));
        }
        Ok(())
    }
}

impl Admit for v1::RunRequest {
    fn admit(&self, l: &Limits) -> ApiResult<()> {
        id("session_id", &self.session_id, l)?;
        phases(&self.phases, l)
    }
}

impl Admit for v1::RunProtocolRequest {
    fn admit(&self, l: &Limits) -> ApiResult<()> {
        id("session_id", &self.session_id, l)?;
        if let Some(s) = &self.session {
            s.admit(l)?;
        }
        phases(&self.phases, l)
    }
}

/// A queue item's protocol costs what the same `RunProtocol` would (its session's settings
/// and phases), checked when it is submitted rather than when it starts hours later.
impl Admit for v1::SubmitRequest {
    fn admit(&self, l: &Limits) -> ApiResult<()> {
        ids(
            "rig_ids",
            &self.rig_ids,
            l.max_rigs_per_session,
            "max_rigs_per_session",
            l,
        )?;
        label("label", &self.label, l)?;
        if let Some(p) = &self.protocol {
            if let Some(s) = &p.session {
                s.admit(l)?;
            }
            label("protocol.label", &p.label, l)?;
            phases(&p.phases, l)?;
        }
        Ok(())
    }
}

impl Admit for v1::StepRigRequest {
    const RIG_STEP: bool = true;
    fn admit(&self, l: &Limits) -> ApiResult<()> {
        id("rig_id", &self.rig_id, l)
    }
}

impl Admit for v1::ResetRigRequest {
    fn admit(&self, l: &Limits) -> ApiResult<()> {
        id("rig_id", &self.rig_id, l)?;
        if let Some(tau) = self.tau_s {
            if tau > l.max_tau_s {
                return Err(over("tau_s", tau, "max_tau_s", l.max_tau_s));
            }
        }
        Ok(())
    }
}

impl Admit for v1::IpcRequest {
    fn admit(&self, l: &Limits) -> ApiResult<()> {
        match &self.source {
            Some(v1::ipc_request::Source::RecordingId(r)) => id("recording_id", r, l)?,
            Some(v1::ipc_request::Source::States(m)) => {
                let declared = u64::from(m.rows) * u64::from(m.cols);
                let n = declared.max(m.values.len() as u64);
                if n > l.max_upload_values {
                    return Err(over("states: values", n, "max_upload_values", l.max_upload_values));
                }
            }
            None => {}
        }
        if self.input.len() as u64 > l.max_upload_values {
            return Err(over(
                "input: values",
                self.input.len(),
                "max_upload_values",
                l.max_upload_values,
            ));
        }
        if u64::from(self.surrogates) > l.max_ipc_surrogates {
            return Err(over(
                "surrogates",
                self.surrogates,
                "max_ipc_surrogates",
                l.max_ipc_surrogates,
            ));
        }
        keyword("max_delay", &self.max_delay)?;
        keyword("distribution", &self.distribution)?;
        keyword("threshold", &self.threshold)
    }
}

impl Admit for v1::BifurcationRequest {
    fn admit(&self, l: &Limits) -> ApiResult<()> {
        id("recording_id", &self.recording_id, l)?;
        id("sensor", &self.sensor, l)?;
        crate::domain::analysis::switch_settings(self)?;
        if self.last_steps > l.max_analysis_values {
            return Err(over(
                "last_steps",
                self.last_steps,
                "max_analysis_values",
                l.max_analysis_values,
            ));
        }
        Ok(())
    }
}

impl Admit for v1::StreamSamplesRequest {
    fn admit(&self, l: &Limits) -> ApiResult<()> {
        if self.rig_ids.len() > MAX_STREAM_RIGS {
            return Err(ApiError::InvalidArgument(format!(
                "rig_ids names {} rigs; at most {MAX_STREAM_RIGS}",
                self.rig_ids.len()
            )));
        }
        self.rig_ids.iter().try_for_each(|r| id("rig_id", r, l))
    }
}

/// Requests whose cost is one id (or none): the id's length.
macro_rules! admit_ids {
    ($($t:ty => [$($field:ident),*]),* $(,)?) => {
        $(impl Admit for $t {
            #[allow(unused_variables, reason = "requests without ids check nothing")]
            fn admit(&self, l: &Limits) -> ApiResult<()> {
                $(id(stringify!($field), &self.$field, l)?;)*
                Ok(())
            }
        })*
    };
}

admit_ids! {
    v1::ListRigsRequest => [],
    v1::WatchRigsRequest => [],
    v1::SetLoadRequest => [rig_id],
    v1::AcquireRigRequest => [rig_id],
    v1::RenewRigRequest => [rig_id],
    v1::ReleaseRigRequest => [rig_id],
    v1::GetSessionRequest => [session_id],
    v1::ListSessionsRequest => [],
    v1::TrainRequest => [session_id],
    v1::SetModeRequest => [session_id],
    v1::StreamStepsRequest => [session_id],
    v1::StopSessionRequest => [session_id],
    v1::DeleteSessionRequest => [session_id],
    v1::GetReadoutRequest => [session_id],
    v1::PutReadoutRequest => [session_id],
    v1::ListRecordingsRequest => [],
    v1::DescribeRecordingRequest => [recording_id],
    v1::ExportRecordingRequest => [recording_id],
    v1::DeleteRecordingRequest => [recording_id],
    v1::WatchSessionsRequest => [],
    v1::ListQueueRequest => [rig_id, owner, before_item_id],
    v1::GetQueueItemRequest => [item_id],
    v1::CancelQueueItemRequest => [item_id],
    v1::MoveQueueItemRequest => [item_id],
    v1::PauseQueueRequest => [rig_id],
    v1::ResumeQueueRequest => [rig_id],
    v1::WatchQueueRequest => [],
    v1::SetReadoutVisibilityRequest => [session_id],
    v1::SetRecordingVisibilityRequest => [recording_id],
    v1::WhoAmIRequest => [],
    v1::CreateKeyRequest => [name],
    v1::ListKeysRequest => [],
    v1::RevokeKeyRequest => [key],
    v1::ListAuditRequest => [principal, target, method],
    v1::AddBookingRequest => [target],
    v1::ListBookingsRequest => [principal, rig_id],
    v1::CancelBookingRequest => [booking_id],
    v1::DecideBookingRequest => [booking_id],
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sine() -> v1::Signal {
        v1::Signal {
            kind: Some(v1::signal::Kind::Sine(v1::SineSignal {
                amplitude_mpa: 0.2,
                offset_mpa: 0.3,
                period_s: 1.2,
            })),
            seed: 0,
        }
    }

    /// The paper's Rössler signal at `sample_interval`.
    fn rossler(sample_interval: f64) -> v1::Signal {
        v1::Signal {
            kind: Some(v1::signal::Kind::Rossler(v1::RosslerSignal {
                a: 0.2,
                b: 0.2,
                c: 5.7,
                sample_interval,
                low_mpa: 0.1,
                high_mpa: 0.5,
            })),
            seed: 0,
        }
    }

    fn collect(steps: u64) -> v1::Phase {
        v1::Phase {
            kind: v1::PhaseKind::Collect as i32,
            steps,
            signals: vec![sine()],
            ..Default::default()
        }
    }

    #[test]
    fn every_cost_limit_is_named_in_its_refusal() {
        let l = Limits::default();
        let cases: Vec<(ApiResult<()>, &str)> = vec![
            (phases(&vec![collect(864_000); 100], &l), "max_request_steps"),
            (phases(&[collect(900_000)], &l), "max_phase_steps"),
            (phases(&vec![collect(1); 300], &l), "max_phases"),
            (
                phases(
                    &[v1::Phase {
                        signal_offset: u64::MAX,
                        ..collect(10)
                    }],
                    &l,
                ),
                "overflows",
            ),
            (
                phases(
                    &[v1::Phase {
                        signal_offset: 5_000_000,
                        ..collect(10)
                    }],
                    &l,
                ),
                "max_signal_values",
            ),
            (
                phases(
                    &[v1::Phase {
                        signals: vec![rossler(1e12)],
                        ..collect(10)
                    }],
                    &l,
                ),
                "max_rossler_sample_interval",
            ),
            (
                phases(
                    &[v1::Phase {
                        signals: vec![rossler(10.0)],
                        ..collect(800_000)
                    }],
                    &l,
                ),
                "max_signal_work",
            ),
            (
                v1::GetSessionRequest {
                    session_id: "x".repeat(20_000),
                }
                .admit(&l),
                "max_id_len",
            ),
            (
                v1::IpcRequest {
                    surrogates: u32::MAX,
                    ..Default::default()
                }
                .admit(&l),
                "max_ipc_surrogates",
            ),
            (
                v1::CreateSessionRequest {
                    tau_s: 1e12,
                    ..Default::default()
                }
                .admit(&l),
                "max_tau_s",
            ),
        ];
        for (r, needle) in cases {
            let e = r.unwrap_err().to_string();
            assert!(e.contains(needle), "`{e}` should name {needle}");
            assert!(e.len() < 400, "{e}");
        }
        assert!(phases(&[collect(1000)], &l).is_ok());
    }
}
