//! The dashboard's JSON handlers and `/metrics`, `/healthz`. Thin: each reads a hub or the
//! recording store (blocking reads on `spawn_blocking`) and answers JSON; errors are one
//! [`WebError`] with the status and a message that says what to do.

use std::sync::Arc;

use axum::body::Body;
use axum::extract::{Path, Query, State};
use axum::http::{header, StatusCode};
use axum::response::{IntoResponse, Response};
use axum::{Extension, Json};
use serde::Deserialize;

use super::dto;
use super::limits::DEFAULT_DISCARD_STEPS;
use super::login::Viewer;
use super::WebState;
use crate::base::error::ApiError;
use pamrc_proto::v1;

/// An error answer: status and message (JSON `{"error": "..."}`).
#[derive(Debug)]
pub struct WebError {
    status: StatusCode,
    message: String,
}

impl WebError {
    /// 404.
    pub fn not_found(message: String) -> Self {
        Self {
            status: StatusCode::NOT_FOUND,
            message,
        }
    }

    /// 400.
    pub fn bad_request(message: String) -> Self {
        Self {
            status: StatusCode::BAD_REQUEST,
            message,
        }
    }

    /// 403.
    pub fn forbidden(message: String) -> Self {
        Self {
            status: StatusCode::FORBIDDEN,
            message,
        }
    }

    /// 409.
    pub fn conflict(message: String) -> Self {
        Self {
            status: StatusCode::CONFLICT,
            message,
        }
    }

    /// 401 (no login, or it ended).
    pub fn unauthorized(message: String) -> Self {
        Self {
            status: StatusCode::UNAUTHORIZED,
            message,
        }
    }

    /// 500.
    pub fn internal(message: String) -> Self {
        Self {
            status: StatusCode::INTERNAL_SERVER_ERROR,
            message,
        }
    }

    /// Its status.
    pub fn status(&self) -> StatusCode {
        self.status
    }

    /// Its message.
    pub fn message(&self) -> &str {
        &self.message
    }

    /// 429 (too many failed logins from the peer's address).
    pub fn too_many(message: String) -> Self {
        Self {
            status: StatusCode::TOO_MANY_REQUESTS,
            message,
        }
    }

    /// 503 (a limit of the dashboard).
    pub fn busy(message: String) -> Self {
        Self {
            status: StatusCode::SERVICE_UNAVAILABLE,
            message,
        }
    }
}

impl IntoResponse for WebError {
    fn into_response(self) -> Response {
        (self.status, Json(serde_json::json!({ "error": self.message }))).into_response()
    }
}

/// The HTTP answer of a server error: its code's status
/// ([`crate::base::error::ErrorCode::http`], the same code the gRPC edge sends), its message. The
/// one mapping of the dashboard.
pub fn web_error(e: ApiError) -> WebError {
    WebError {
        status: e.code().http(),
        message: e.message(),
    }
}

impl From<ApiError> for WebError {
    fn from(e: ApiError) -> Self {
        web_error(e)
    }
}

/// A session as the pages show it.
pub fn session_dto(state: &WebState, s: &v1::SessionInfo) -> dto::Session {
    dto::Session::of(s, state.rates.steps_per_s(&s.session_id))
}

/// The overview: rigs, sessions, the queue.
pub fn overview_of(state: &WebState) -> dto::Overview {
    dto::Overview {
        rigs: state.app.rigs.list().iter().map(dto::Rig::from).collect(),
        pools: state
            .app
            .pools
            .view(&state.app.rigs)
            .iter()
            .map(dto::Pool::from)
            .collect(),
        sessions: state
            .app
            .sessions
            .list()
            .iter()
            .map(|s| session_dto(state, s))
            .collect(),
        queue: state.app.queue.latest().map(|q| dto::Queue::of(&q)),
        uptime_s: state.started.elapsed().as_secs_f64(),
    }
}

/// `GET /api/overview`.
pub async fn overview(State(state): State<Arc<WebState>>) -> Json<dto::Overview> {
    Json(overview_of(&state))
}

/// `GET /api/rigs/{id}`.
pub async fn rig(State(state): State<Arc<WebState>>, Path(id): Path<String>) -> Result<Json<dto::Rig>, WebError> {
    state
        .app
        .rigs
        .list()
        .iter()
        .find(|r| r.info.as_ref().is_some_and(|i| i.id == id))
        .map(|r| Json(dto::Rig::from(r)))
        .ok_or_else(|| WebError::not_found(format!("no rig `{id}`; the overview lists the rigs this server sees")))
}

/// `GET /api/sessions/{id}`.
pub async fn session(
    State(state): State<Arc<WebState>>,
    Path(id): Path<String>,
) -> Result<Json<dto::Session>, WebError> {
    let info = state.app.sessions.info(&id).map_err(web_error)?;
    Ok(Json(session_dto(&state, &info)))
}

/// `GET /api/recordings`: newest first.
/// Recordings are their owner's: others see one only once it is shared with the lab (as
/// `Recordings.ListRecordings` answers the same principal).
pub async fn recordings(
    State(state): State<Arc<WebState>>,
    Extension(viewer): Extension<Viewer>,
) -> Result<Json<Vec<dto::Recording>>, WebError> {
    let mut list: Vec<dto::Recording> = state
        .app
        .recordings_for(&viewer.principal)
        .await?
        .iter()
        .map(dto::Recording::from)
        .collect();
    list.sort_by(|a, b| {
        b.created_unix_s
            .unwrap_or(0.0)
            .total_cmp(&a.created_unix_s.unwrap_or(0.0))
    });
    Ok(Json(list))
}

/// Query of the recordings page's diagram.
#[derive(Debug, Deserialize)]
pub struct DiagramQuery {
    /// "extrema" (default), "values" or "minima".
    kind: Option<String>,
    /// Steps discarded after each load change (default: the live diagram's).
    discard_steps: Option<u64>,
    /// VALUES: last steps per load.
    last_steps: Option<u64>,
    /// MINIMA: the sensor.
    sensor: Option<String>,
    /// How the switch is read (`Analysis.Bifurcation`'s `switch_rule`; default first_change).
    rule: Option<String>,
    /// frequency_interpolation: the trained cycle's amplitude, MPa.
    trained_amplitude_mpa: Option<f64>,
}

/// `GET /api/recordings/{id}/bifurcation?kind=extrema&discard_steps=1000&rule=abrupt_change`:
/// exactly what `Analysis.Bifurcation` answers.
pub async fn bifurcation(
    State(state): State<Arc<WebState>>,
    Extension(viewer): Extension<Viewer>,
    Path(id): Path<String>,
    Query(q): Query<DiagramQuery>,
) -> Result<Json<serde_json::Value>, WebError> {
    let kind = match q.kind.as_deref().unwrap_or("extrema") {
        "extrema" => v1::BifurcationKind::Extrema,
        "values" => v1::BifurcationKind::Values,
        "minima" => v1::BifurcationKind::Minima,
        other => {
            return Err(WebError::bad_request(format!(
                "kind `{other}`: use extrema, values or minima"
            )))
        }
    };
    let discard = q.discard_steps.unwrap_or(DEFAULT_DISCARD_STEPS);
    let req = v1::BifurcationRequest {
        recording_id: id,
        kind: kind as i32,
        sensor: q.sensor.unwrap_or_default(),
        discard_steps: discard,
        last_steps: q.last_steps.unwrap_or(0),
        switch_rule: q.rule.unwrap_or_default(),
        trained_amplitude_mpa: q.trained_amplitude_mpa.unwrap_or(0.0),
    };
    let r = state
        .app
        .recording_bifurcation(&viewer.principal, viewer.principal.name(), req)
        .await?;
    let loads: Vec<dto::Branches> = r.loads.iter().map(Into::into).collect();
    Ok(Json(serde_json::json!({
        "kind": q.kind.unwrap_or_else(|| "extrema".into()),
        "discard_steps": discard,
        "loads": loads,
        "switch_load_n": r.switch_load_n,
        "switch_change": if r.switch_change.is_empty() { None } else { Some(r.switch_change) },
        "switch_rule": r.switch_rule,
        "switch_reason": r.switch_reason,
        "switch_detail": serde_json::from_str::<serde_json::Value>(&r.switch_detail_json).unwrap_or(serde_json::Value::Null),
    })))
}

/// `GET /recordings/{id}/download`: the recording as one Parquet file, merged on the job
/// pool (as `Recordings.ExportRecording`) and streamed from the data directory's temporary
/// file, so memory does not grow with the recording.
pub async fn download(
    State(state): State<Arc<WebState>>,
    Extension(viewer): Extension<Viewer>,
    Path(id): Path<String>,
) -> Result<Response, WebError> {
    let file = state
        .app
        .export_recording(&viewer.principal, viewer.principal.name(), &id)
        .await?;
    let length = file.as_file().metadata().map_or(0, |m| m.len());
    let reopened = file
        .reopen()
        .map_err(|e| WebError::internal(format!("reading the export: {e}")))?;
    // The temporary file is unlinked when `file` drops; the open handle keeps its data.
    drop(file);
    let body = Body::from_stream(tokio_util::io::ReaderStream::new(tokio::fs::File::from_std(reopened)));
    Ok((
        [
            (header::CONTENT_TYPE, "application/vnd.apache.parquet".to_string()),
            (header::CONTENT_LENGTH, length.to_string()),
            (
                header::CONTENT_DISPOSITION,
                format!("attachment; filename=\"{id}.parquet\""),
            ),
        ],
        body,
    )
        .into_response())
}

/// `GET /metrics`: Prometheus text format.
pub async fn metrics(State(state): State<Arc<WebState>>) -> Response {
    match state.metrics.encode() {
        Ok(text) => (
            [(
                header::CONTENT_TYPE,
                "application/openmetrics-text; version=1.0.0; charset=utf-8",
            )],
            text,
        )
            .into_response(),
        Err(e) => (
            StatusCode::INTERNAL_SERVER_ERROR,
            format!("encoding the metrics failed: {e}"),
        )
            .into_response(),
    }
}

/// `GET /healthz`: 200 with the rigs online and sessions, or 503 while shutting down.
pub async fn healthz(State(state): State<Arc<WebState>>) -> Response {
    let rigs = state.app.rigs.list();
    let body = serde_json::json!({
        "status": if state.app.shutdown.is_cancelled() { "shutting down" } else { "ok" },
        "rigs_online": rigs.iter().filter(|r| r.online).count(),
        "rigs": rigs.len(),
        "sessions": state.app.sessions.list().len(),
        "uptime_s": state.started.elapsed().as_secs_f64(),
    });
    let status = if state.app.shutdown.is_cancelled() {
        StatusCode::SERVICE_UNAVAILABLE
    } else {
        StatusCode::OK
    };
    (status, Json(body)).into_response()
}

/// Anything else.
pub async fn not_found() -> WebError {
    WebError::not_found("no such page: the dashboard starts at /".into())
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The dashboard once answered RESOURCE_EXHAUSTED and CANCELLED with 500 (its own map
    /// disagreed with gRPC's); it now answers each error with its code's HTTP status.
    #[test]
    fn the_dashboard_answers_each_error_with_its_codes_status() {
        for (e, status) in [
            (ApiError::ResourceExhausted("a limit".into()), 429),
            (ApiError::Cancelled("gone".into()), 499),
            (ApiError::Unauthenticated("no key".into()), 401),
            (ApiError::FailedPrecondition("busy".into()), 409),
            (ApiError::InvalidArgument("bad".into()), 400),
        ] {
            let message = e.to_string();
            let w = web_error(e);
            assert_eq!(w.status().as_u16(), status, "{message}");
            assert_eq!(w.message(), message);
        }
    }
}
