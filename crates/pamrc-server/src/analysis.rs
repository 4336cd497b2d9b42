//! Analysis of recordings and uploaded data: IPC (the [`pamrc_core::ipc`] engine) and
//! bifurcation diagrams per load (spec 1.9 minima, closed-loop extrema and values).

use arrow_array::{Array, Float64Array, RecordBatch};
use faer::Mat;

use super::error::{ApiError, ApiResult};
use super::recording::{Manifest, RecordingStore};
use super::sessions::SessionHub;
use pamrc_core::ipc::{self, InputDistribution, IpcParams, ThresholdRule};
use pamrc_core::reservoir::metrics::{local_extrema, local_minima, welch, MinimaSettings};
use pamrc_core::reservoir::regime::{classify_map, classify_oscillation};
use pamrc_proto::v1;

/// Largest uploaded state matrix, values.
pub const MAX_UPLOAD: usize = 50_000_000;

fn column(m: &Manifest, batches: &[RecordBatch], name: &str) -> ApiResult<Vec<f64>> {
    let idx = m
        .columns
        .iter()
        .position(|c| c == name)
        .ok_or_else(|| ApiError::InvalidArgument(format!("recording {} has no column `{name}`", m.recording_id)))?;
    let mut out = Vec::new();
    for b in batches {
        let col = b.column(idx).as_any().downcast_ref::<Float64Array>().ok_or_else(|| {
            ApiError::Internal(format!("column {name} of recording {} is not float64", m.recording_id))
        })?;
        out.extend((0..col.len()).map(|i| if col.is_null(i) { f64::NAN } else { col.value(i) }));
    }
    Ok(out)
}

/// Whether each row ran closed loop.
fn closed_rows(m: &Manifest, batches: &[RecordBatch]) -> ApiResult<Vec<bool>> {
    let idx = m
        .columns
        .iter()
        .position(|c| c == "closed")
        .ok_or_else(|| ApiError::Internal("no closed column".into()))?;
    let mut out = Vec::new();
    for b in batches {
        let col = b
            .column(idx)
            .as_any()
            .downcast_ref::<arrow_array::BooleanArray>()
            .ok_or_else(|| ApiError::Internal("closed column is not boolean".into()))?;
        out.extend((0..col.len()).map(|i| col.value(i)));
    }
    Ok(out)
}

/// The session's state x_n of every recorded row (its sensors x L per rig, in order).
fn states(m: &Manifest, batches: &[RecordBatch]) -> ApiResult<(Mat<f64>, Vec<f64>)> {
    let sensors: Vec<String> = m
        .session
        .get("sensors")
        .and_then(|v| serde_json::from_value(v.clone()).ok())
        .unwrap_or_default();
    let mut cols = Vec::new();
    for (r, rig) in m.layout.rigs.iter().enumerate() {
        for k in 0..m.layout.subsamples[r] {
            for s in &sensors {
                cols.push(column(m, batches, &format!("{rig}.{s}[{k}]"))?);
            }
        }
    }
    let u = column(m, batches, "u_mpa[0]")?;
    let t = u.len();
    if t == 0 {
        return Err(ApiError::FailedPrecondition(format!(
            "recording {} has no flushed rows yet (rows are flushed every second); try again shortly",
            m.recording_id
        )));
    }
    Ok((Mat::from_fn(t, cols.len(), |i, j| cols[j][i]), u))
}

/// `Analysis.ComputeIpc`.
pub fn ipc(store: &RecordingStore, _sessions: &SessionHub, r: &v1::IpcRequest) -> ApiResult<v1::IpcResponse> {
    let (x, recorded_u) = match &r.source {
        Some(v1::ipc_request::Source::RecordingId(id)) => {
            let (m, batches) = store.read(id)?;
            states(&m, &batches)?
        }
        Some(v1::ipc_request::Source::States(s)) => {
            let (rows, cols) = (s.rows as usize, s.cols as usize);
            if rows * cols != s.values.len() || rows == 0 || cols == 0 {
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
    p.distribution = match r.distribution.as_str() {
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
                "distribution `{other}`: use uniform or gaussian"
            )))
        }
    };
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
                "threshold `{other}`: use surrogate, chi2 or none"
            )))
        }
    };
    let report = ipc::compute(x.as_ref(), &input, &p)?;
    let json = serde_json::to_string(&report).map_err(|e| ApiError::Internal(e.to_string()))?;
    Ok(v1::IpcResponse {
        json,
        total: report.total,
        rank: report.rank as u32,
    })
}

/// `Analysis.Bifurcation`: rows grouped by the load of rig 0, the first `discard_steps`
/// after each change dropped.
pub fn bifurcation(store: &RecordingStore, r: &v1::BifurcationRequest) -> ApiResult<v1::BifurcationResponse> {
    let (m, batches) = store.read(&r.recording_id)?;
    let kind = v1::BifurcationKind::try_from(r.kind).unwrap_or(v1::BifurcationKind::Unspecified);
    // Closed-loop diagrams look at the closed-loop rows only (not the training before them).
    // (A recording without closed-loop rows is analysed whole.)
    let closed = closed_rows(&m, &batches)?;
    let closed_only =
        matches!(kind, v1::BifurcationKind::Extrema | v1::BifurcationKind::Values) && closed.iter().any(|c| *c);
    let keep = |i: usize| !closed_only || closed[i];
    let load_all = column(&m, &batches, "load_n[0]")?;
    let u_all = column(&m, &batches, "u_mpa[0]")?;
    let rows: Vec<usize> = (0..load_all.len()).filter(|&i| keep(i)).collect();
    let load: Vec<f64> = rows.iter().map(|&i| load_all[i]).collect();
    let u: Vec<f64> = rows.iter().map(|&i| u_all[i]).collect();
    let tau = m
        .session
        .get("rigs")
        .and_then(|v| v.get(0))
        .and_then(|v| v.get("tau_s"))
        .and_then(serde_json::Value::as_f64)
        .unwrap_or(0.1);
    // Windows of constant load.
    let mut windows: Vec<(f64, usize, usize)> = Vec::new();
    for (i, &f) in load.iter().enumerate() {
        match windows.last_mut() {
            Some((g, _, end)) if *g == f => *end = i + 1,
            _ => windows.push((f, i, i + 1)),
        }
    }
    let discard = r.discard_steps as usize;
    let mut loads = Vec::new();
    for (f, start, end) in windows {
        let s = (start + discard).min(end);
        if end - s < 3 {
            continue;
        }
        let mut entry = v1::LoadBranches {
            load_n: f,
            ..Default::default()
        };
        match kind {
            v1::BifurcationKind::Minima => {
                let sensor = if r.sensor.is_empty() {
                    "resistance"
                } else {
                    r.sensor.as_str()
                };
                let rig = &m.layout.rigs[0];
                let l = m.layout.subsamples[0];
                let cols: Vec<Vec<f64>> = (0..l)
                    .map(|k| column(&m, &batches, &format!("{rig}.{sensor}[{k}]")))
                    .collect::<Result<_, _>>()?;
                let rows = &rows;
                let series: Vec<f64> = (s..end).flat_map(|n| cols.iter().map(move |c| c[rows[n]])).collect();
                entry.values = local_minima(&series, &MinimaSettings::default())
                    .iter()
                    .map(|x| x.value)
                    .collect();
            }
            v1::BifurcationKind::Extrema => {
                entry = extrema_branches(f, &u[s..end], tau);
            }
            v1::BifurcationKind::Values => {
                entry = values_branches(f, &u[s..end], r.last_steps);
            }
            v1::BifurcationKind::Unspecified => {
                return Err(ApiError::InvalidArgument("kind: use MINIMA, EXTREMA or VALUES".into()));
            }
        }
        loads.push(entry);
    }
    Ok(v1::BifurcationResponse { loads })
}

/// Steps of a window a VALUES diagram shows when the request leaves `last_steps` at 0.
pub const DEFAULT_LAST_STEPS: usize = 500;

/// EXTREMA branches of one window of constant load `load_n` (its discarded steps already
/// dropped): the local maxima then minima of the commands `u`, the regime of the
/// oscillation and the dominant period of its Welch spectrum (spec 4) at step `tau_s`.
/// The dashboard's live diagram uses this too, so it equals `Analysis.Bifurcation`.
pub fn extrema_branches(load_n: f64, u: &[f64], tau_s: f64) -> v1::LoadBranches {
    let (mx, mn) = local_extrema(u);
    v1::LoadBranches {
        load_n,
        values: mx.into_iter().chain(mn).collect(),
        regime: classify_oscillation(u).to_string(),
        dominant_period_s: welch(u, tau_s).dominant_period_s(),
    }
}

/// VALUES branches of one window (discarded steps already dropped): its last `last_steps`
/// commands (0 = [`DEFAULT_LAST_STEPS`]) and the regime of that map orbit.
pub fn values_branches(load_n: f64, u: &[f64], last_steps: u64) -> v1::LoadBranches {
    let last = if last_steps == 0 {
        DEFAULT_LAST_STEPS
    } else {
        usize::try_from(last_steps).unwrap_or(usize::MAX)
    };
    let w = &u[u.len().saturating_sub(last)..];
    v1::LoadBranches {
        load_n,
        values: w.to_vec(),
        regime: classify_map(w).to_string(),
        dominant_period_s: None,
    }
}
