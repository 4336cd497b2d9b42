//! Analysis of recordings and uploaded data: IPC (the [`pamrc_core::ipc`] engine) and
//! bifurcation diagrams per load (spec 1.9 minima, closed-loop extrema and values).
//!
//! Bounded before it starts: the IPC work (`IpcParams::work`) and the size of the state
//! matrix, the rows of a recording, the values of a reply ([`Limits`]). Recordings are
//! streamed ([`RecordingStore::scan`], the needed columns only): a bifurcation diagram
//! keeps one window of constant load at a time, at most [`WINDOW_ROWS`] rows of it, so its
//! memory does not grow with the recording. Both poll a [`Cancel`] flag.

use std::collections::VecDeque;

use arrow_array::{Array, BooleanArray, Float64Array, RecordBatch};
use faer::Mat;

use crate::base::error::{ApiError, ApiResult};
use crate::base::limits::{clip, over, Limits};
use crate::state::recording::{Manifest, RecordingStore};
use pamrc_core::cancel::Cancel;
use pamrc_core::ipc::{self, InputDistribution, IpcParams, ThresholdRule};
use pamrc_core::reservoir::metrics::{local_extrema, local_minima, welch, MinimaSettings};
use pamrc_core::reservoir::regime::{self, Attractor};
use pamrc_core::reservoir::switch::{self, SwitchRule};
use pamrc_proto::v1;

/// Largest uploaded state matrix, values (the server's own limit, `max_upload_values`, is
/// lower by default).
pub const MAX_UPLOAD: usize = 50_000_000;
/// Rows of one window of constant load a bifurcation diagram analyses: its last rows after
/// the discarded transient (200,000 steps are 5.5 hours at τ = 0.1 s; the paper's windows
/// are 2000 steps).
pub const WINDOW_ROWS: usize = 200_000;

/// The IPC parameters of a request, but the input law (which may depend on the input).
pub fn ipc_params(r: &v1::IpcRequest) -> ApiResult<IpcParams> {
    let mut p = IpcParams {
        washout: r.washout as usize,
        seed: r.seed,
        ..IpcParams::default()
    };
    if r.max_degree > 0 {
        p.max_degree = r.max_degree;
    }
    if !r.max_delay.is_empty() {
        p.max_delays = ipc::parse_max_delays(&r.max_delay).map_err(ApiError::InvalidArgument)?;
    }
    p.threshold = match r.threshold.as_str() {
        "" | "surrogate" => ThresholdRule::Surrogate {
            surrogates: if r.surrogates == 0 {
                ipc::DEFAULT_SURROGATES
            } else {
                r.surrogates as usize
            },
            factor: ipc::DEFAULT_SURROGATE_FACTOR,
        },
        "chi2" => ThresholdRule::chi_squared(),
        "none" => ThresholdRule::None,
        other => {
            return Err(ApiError::InvalidArgument(format!(
                "threshold `{}`: use surrogate, chi2 or none",
                clip(other)
            )))
        }
    };
    // The counts and the delays first: the work bound below needs them.
    p.check()?;
    Ok(p)
}

/// The input law of a request for `input`.
fn ipc_distribution(r: &v1::IpcRequest, input: &[f64]) -> ApiResult<InputDistribution> {
    Ok(match r.distribution.as_str() {
        "" | "uniform" => {
            if r.input_low == 0.0 && r.input_high == 0.0 {
                InputDistribution::Uniform { low: -1.0, high: 1.0 }
            } else {
                InputDistribution::Uniform {
                    low: r.input_low,
                    high: r.input_high,
                }
            }
        }
        "gaussian" => {
            let n = input.len() as f64;
            let mean = input.iter().sum::<f64>() / n;
            let std = (input.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / n).sqrt();
            InputDistribution::Gaussian { mean, std }
        }
        other => {
            return Err(ApiError::InvalidArgument(format!(
                "distribution `{}`: use uniform or gaussian",
                clip(other)
            )))
        }
    })
}

/// Refuses IPC on `rows` x `cols` states that would exceed the limits.
fn check_ipc_size(p: &IpcParams, rows: u64, cols: u64, limits: &Limits) -> ApiResult<()> {
    let values = rows.saturating_mul(cols);
    if values > limits.max_upload_values {
        return Err(over(
            &format!("states of {rows} x {cols}: values"),
            values,
            "max_upload_values",
            limits.max_upload_values,
        ));
    }
    let work = p.work(rows as usize, cols as usize);
    if work > u128::from(limits.max_ipc_work) {
        return Err(over(
            &format!(
                "IPC work of {rows} x {cols} states, {} bases, this threshold (multiply-adds)",
                p.basis_count()
            ),
            work,
            "max_ipc_work",
            limits.max_ipc_work,
        ));
    }
    Ok(())
}

fn f64_values(b: &RecordBatch, i: usize, m: &Manifest, out: &mut Vec<f64>) -> ApiResult<()> {
    let col = b
        .column(i)
        .as_any()
        .downcast_ref::<Float64Array>()
        .ok_or_else(|| ApiError::Internal(format!("a column of recording {} is not float64", m.recording_id)))?;
    out.extend((0..col.len()).map(|j| if col.is_null(j) { f64::NAN } else { col.value(j) }));
    Ok(())
}

/// `Analysis.ComputeIpc` within `limits`, stopping when `cancel` is set.
pub fn ipc_bounded(
    store: &RecordingStore,
    limits: &Limits,
    r: &v1::IpcRequest,
    cancel: &Cancel,
) -> ApiResult<v1::IpcResponse> {
    let mut p = ipc_params(r)?;
    let (x, recorded_u) = match &r.source {
        Some(v1::ipc_request::Source::RecordingId(id)) => {
            let m = store.manifest_of(id)?;
            let names = m.state_columns();
            let n = names.len() as u64;
            check_ipc_size(&p, m.rows, n, limits)?;
            let mut wanted = names.clone();
            wanted.push("u_mpa[0]".into());
            let mut cols: Vec<Vec<f64>> = vec![Vec::new(); wanted.len()];
            store.scan(id, &wanted, cancel, |b| {
                for (i, c) in cols.iter_mut().enumerate() {
                    f64_values(b, i, &m, c)?;
                }
                let rows = cols[0].len() as u64;
                if rows.saturating_mul(n) > limits.max_upload_values {
                    return Err(over(
                        "states: values",
                        rows * n,
                        "max_upload_values",
                        limits.max_upload_values,
                    ));
                }
                Ok(())
            })?;
            let u = cols.pop().unwrap_or_default();
            let t = u.len();
            if t == 0 {
                return Err(ApiError::FailedPrecondition(format!(
                    "recording {} has no flushed rows yet (rows are flushed every second); try again shortly",
                    m.recording_id
                )));
            }
            (Mat::from_fn(t, cols.len(), |i, j| cols[j][i]), u)
        }
        Some(v1::ipc_request::Source::States(s)) => {
            let (rows, cols) = (s.rows as usize, s.cols as usize);
            if rows.checked_mul(cols) != Some(s.values.len()) || rows == 0 || cols == 0 {
                return Err(ApiError::InvalidArgument(format!(
                    "states: {} values do not make a {rows} x {cols} matrix",
                    s.values.len()
                )));
            }
            if s.values.len() > MAX_UPLOAD {
                return Err(ApiError::InvalidArgument(format!(
                    "states: at most {MAX_UPLOAD} values per request"
                )));
            }
            check_ipc_size(&p, rows as u64, cols as u64, limits)?;
            (Mat::from_fn(rows, cols, |i, j| s.values[i * cols + j]), Vec::new())
        }
        None => return Err(ApiError::InvalidArgument("give recording_id or states".into())),
    };
    let input = if r.input.is_empty() {
        recorded_u
    } else {
        r.input.clone()
    };
    if input.is_empty() {
        return Err(ApiError::InvalidArgument(
            "input is empty: uploaded states need their input u_n".into(),
        ));
    }
    p.distribution = ipc_distribution(r, &input)?;
    let report = ipc::compute_cancellable(x.as_ref(), &input, &p, cancel)?;
    let json = serde_json::to_string(&report).map_err(|e| ApiError::Internal(e.to_string()))?;
    Ok(v1::IpcResponse {
        json,
        total: report.total,
        rank: report.rank as u32,
    })
}

/// The last rows of the current window of constant load.
struct Window {
    load_n: f64,
    /// Rows seen in the window.
    rows: usize,
    /// u_n of the last rows kept.
    u: VecDeque<f64>,
    /// MINIMA: the sensor's L sub-samples of the last rows kept, row-major.
    series: VecDeque<f64>,
}

/// `Analysis.Bifurcation` within `limits`: rows grouped by the load of rig 0, the first
/// `discard_steps` after each change dropped; streamed, stopping when `cancel` is set.
pub fn bifurcation_bounded(
    store: &RecordingStore,
    limits: &Limits,
    r: &v1::BifurcationRequest,
    cancel: &Cancel,
) -> ApiResult<v1::BifurcationResponse> {
    let (rule, trained) = switch_settings(r)?;
    let m = store.manifest_of(&r.recording_id)?;
    let kind = v1::BifurcationKind::try_from(r.kind).unwrap_or(v1::BifurcationKind::Unspecified);
    if kind == v1::BifurcationKind::Unspecified {
        return Err(ApiError::InvalidArgument("kind: use MINIMA, EXTREMA or VALUES".into()));
    }
    if m.rows > limits.max_analysis_rows {
        return Err(over(
            &format!("rows of recording {}", m.recording_id),
            m.rows,
            "max_analysis_rows",
            limits.max_analysis_rows,
        ));
    }
    let tau = m
        .session
        .get("rigs")
        .and_then(|v| v.get(0))
        .and_then(|v| v.get("tau_s"))
        .and_then(serde_json::Value::as_f64)
        .unwrap_or(0.1);
    // Closed-loop diagrams look at the closed-loop rows only (not the training before them).
    // (A recording without closed-loop rows is analysed whole.) A first pass over the
    // `closed` column says which.
    let mut any_closed = false;
    store.scan(&r.recording_id, &["closed".to_string()], cancel, |b| {
        let col = b
            .column(0)
            .as_any()
            .downcast_ref::<BooleanArray>()
            .ok_or_else(|| ApiError::Internal("closed column is not boolean".into()))?;
        any_closed |= col.true_count() > 0;
        Ok(())
    })?;
    let closed_only = matches!(kind, v1::BifurcationKind::Extrema | v1::BifurcationKind::Values) && any_closed;
    let sensor = if r.sensor.is_empty() {
        "resistance"
    } else {
        r.sensor.as_str()
    };
    let rig = m.layout.rigs.first().cloned().unwrap_or_default();
    let l = m.layout.subsamples.first().copied().unwrap_or(0);
    let mut wanted = vec!["closed".to_string(), "load_n[0]".to_string(), "u_mpa[0]".to_string()];
    if kind == v1::BifurcationKind::Minima {
        wanted.extend((0..l).map(|k| format!("{rig}.{sensor}[{k}]")));
    }
    let last = if r.last_steps == 0 {
        DEFAULT_LAST_STEPS
    } else {
        r.last_steps as usize
    };
    // VALUES shows the last rows of a window but classifies all of it (as EXTREMA does).
    let keep_rows = WINDOW_ROWS;
    let discard = r.discard_steps as usize;
    let mut loads = Vec::new();
    // Each classified window's attractor with its load (a window too short to classify has
    // none: the switch rules see the classified ones, in load order of the sweep).
    let mut attractors: Vec<(f64, Attractor)> = Vec::new();
    let mut values_out: u64 = 0;
    let mut window: Option<Window> = None;
    let mut finish = |w: Window, loads: &mut Vec<v1::LoadBranches>| -> ApiResult<()> {
        let entry = window_branches(kind, &w, discard, last, tau, l)?;
        if let Some((e, attractor)) = entry {
            attractors.extend(attractor.map(|a| (e.load_n, a)));
            values_out += e.values.len() as u64;
            if values_out > limits.max_analysis_values {
                return Err(over(
                    "values of the reply",
                    values_out,
                    "max_analysis_values",
                    limits.max_analysis_values,
                ));
            }
            loads.push(e);
        }
        Ok(())
    };
    let mut cols: Vec<Vec<f64>> = vec![Vec::new(); wanted.len()];
    store.scan(&r.recording_id, &wanted, cancel, |b| {
        let closed = b
            .column(0)
            .as_any()
            .downcast_ref::<BooleanArray>()
            .ok_or_else(|| ApiError::Internal("closed column is not boolean".into()))?;
        for (i, c) in cols.iter_mut().enumerate().skip(1) {
            c.clear();
            f64_values(b, i, &m, c)?;
        }
        for row in 0..b.num_rows() {
            if closed_only && !closed.value(row) {
                continue;
            }
            let f = cols[1][row];
            let same = window.as_ref().is_some_and(|w| w.load_n == f);
            if !same {
                if let Some(w) = window.take() {
                    finish(w, &mut loads)?;
                }
                window = Some(Window {
                    load_n: f,
                    rows: 0,
                    u: VecDeque::new(),
                    series: VecDeque::new(),
                });
            }
            if let Some(w) = window.as_mut() {
                w.rows += 1;
                w.u.push_back(cols[2][row]);
                if w.u.len() > keep_rows {
                    w.u.pop_front();
                }
                if kind == v1::BifurcationKind::Minima {
                    w.series.extend(cols[3..].iter().map(|c| c[row]));
                    while w.series.len() > keep_rows * l {
                        w.series.pop_front();
                    }
                }
            }
        }
        Ok(())
    })?;
    if let Some(w) = window.take() {
        finish(w, &mut loads)?;
    }
    // The switch, read by the request's rule (by default the first window whose attractor
    // differs from the first window's, the load the loop was closed at), with the functions
    // the experiments use.
    let (window_loads, windows): (Vec<f64>, Vec<Attractor>) = attractors.into_iter().unzip();
    let reading = switch::read(rule, &window_loads, &windows, trained);
    let switch_change = match &reading.detail {
        switch::SwitchDetail::FirstChange(c) => c.as_ref().map(ToString::to_string),
        switch::SwitchDetail::AbruptChange(a) => a.change.as_ref().map(ToString::to_string),
        _ => None,
    };
    Ok(v1::BifurcationResponse {
        switch_load_n: reading.load_n,
        switch_change: switch_change.unwrap_or_default(),
        switch_rule: rule.name().to_string(),
        switch_reason: reading.reason.clone(),
        switch_detail_json: serde_json::to_string(&reading.detail).map_err(|e| ApiError::Internal(e.to_string()))?,
        loads,
    })
}

/// The request's switch rule (empty: `first_change`) and trained amplitude, MPa (0: none,
/// the first window's is taken), or an error that says what to send.
pub fn switch_settings(r: &v1::BifurcationRequest) -> ApiResult<(SwitchRule, Option<f64>)> {
    let a = r.trained_amplitude_mpa;
    if !(a.is_finite() && a >= 0.0) {
        return Err(ApiError::InvalidArgument(format!(
            "trained_amplitude_mpa = {a}: give the trained cycle's amplitude in MPa (>= 0; 0 for the first window's)"
        )));
    }
    Ok((switch_rule(&r.switch_rule)?, (a > 0.0).then_some(a)))
}

/// The switch rule named `name` (empty: `first_change`), or an error that lists them.
fn switch_rule(name: &str) -> ApiResult<SwitchRule> {
    if name.is_empty() {
        return Ok(SwitchRule::FirstChange);
    }
    SwitchRule::from_name(name).ok_or_else(|| {
        let names: Vec<&str> = SwitchRule::ALL.iter().map(|r| r.name()).collect();
        ApiError::InvalidArgument(format!(
            "switch_rule `{}`: use one of {} (empty for first_change)",
            clip(name),
            names.join(", ")
        ))
    })
}

/// The classifier's description of a window on its response entry.
fn set_attractor(entry: &mut v1::LoadBranches, a: &Attractor) {
    entry.regime = a.regime.to_string();
    entry.period_steps = a.period_steps;
    entry.period_s = a.period_s;
    entry.amplitude_mpa = a.amplitude_mpa;
    entry.rides_clamp = a.rides_clamp;
    entry.clamp_share = a.clamp_share;
    entry.spectral_concentration = a.spectral_concentration;
}

/// The branches of one window of constant load and, for EXTREMA and VALUES, its
/// attractor (None when fewer than 3 rows remain after the discarded transient).
fn window_branches(
    kind: v1::BifurcationKind,
    w: &Window,
    discard: usize,
    last: usize,
    tau: f64,
    l: usize,
) -> ApiResult<Option<(v1::LoadBranches, Option<Attractor>)>> {
    let (start, end) = (discard.min(w.rows), w.rows);
    if end - start < 3 {
        return Ok(None);
    }
    // The rows kept are the window's last `w.u.len()`: of those, the ones after the discard.
    let kept = w.u.len().min(end - start);
    let mut u: Vec<f64> = w.u.iter().copied().collect();
    let u = u.split_off(u.len() - kept);
    Ok(Some(match kind {
        v1::BifurcationKind::Minima => {
            let series: Vec<f64> = w.series.iter().copied().collect();
            let series = &series[series.len() - kept * l..];
            let values = local_minima(series, &MinimaSettings::default())
                .iter()
                .map(|x| x.value)
                .collect();
            let entry = v1::LoadBranches {
                load_n: w.load_n,
                values,
                ..Default::default()
            };
            (entry, None)
        }
        v1::BifurcationKind::Extrema => {
            let a = regime::classify(&u, tau);
            (extrema_branches(w.load_n, &u, tau, &a), Some(a))
        }
        v1::BifurcationKind::Values => {
            let a = regime::classify(&u, tau);
            (values_branches(w.load_n, &u, last as u64, &a), Some(a))
        }
        v1::BifurcationKind::Unspecified => {
            return Err(ApiError::InvalidArgument("kind: use MINIMA, EXTREMA or VALUES".into()));
        }
    }))
}

/// Steps of a window a VALUES diagram shows when the request leaves `last_steps` at 0.
pub const DEFAULT_LAST_STEPS: usize = 500;

/// EXTREMA branches of one window of constant load `load_n` (its discarded steps already
/// dropped): the local maxima then minima of the commands `u`, the window's attractor `a`
/// (`regime::classify(u, tau_s)`) and the dominant period of its Welch spectrum (spec 4) at
/// step `tau_s`. The dashboard's live diagram uses this too, so it equals
/// `Analysis.Bifurcation`.
pub fn extrema_branches(load_n: f64, u: &[f64], tau_s: f64, a: &Attractor) -> v1::LoadBranches {
    let (mx, mn) = local_extrema(u);
    let mut entry = v1::LoadBranches {
        load_n,
        values: mx.into_iter().chain(mn).collect(),
        dominant_period_s: welch(u, tau_s).dominant_period_s(),
        ..Default::default()
    };
    set_attractor(&mut entry, a);
    entry
}

/// VALUES branches of one window (discarded steps already dropped): its last `last_steps`
/// commands (0 = [`DEFAULT_LAST_STEPS`]) and the attractor `a` of the whole window (as the
/// experiments classify it).
pub fn values_branches(load_n: f64, u: &[f64], last_steps: u64, a: &Attractor) -> v1::LoadBranches {
    let last = if last_steps == 0 {
        DEFAULT_LAST_STEPS
    } else {
        usize::try_from(last_steps).unwrap_or(usize::MAX)
    };
    let mut entry = v1::LoadBranches {
        load_n,
        values: u[u.len().saturating_sub(last)..].to_vec(),
        ..Default::default()
    };
    set_attractor(&mut entry, a);
    entry
}
