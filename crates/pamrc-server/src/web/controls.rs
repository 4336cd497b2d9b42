//! Controls of the dashboard — stop a session, switch it between open and closed loop, set
//! a rig's load — and the checks in front of them.
//!
//! Every control goes through [`allow`], the one place that decides: it checks that the
//! request comes from the dashboard's own page (the `x-pamrc-csrf` token of `/api/whoami`,
//! which a page of another site cannot read, and a same-origin `Origin` when the browser
//! sends one), then finds the [`Principal`] and asks [`authorize`]. Today the only principal
//! is the single-user mode's local admin: a dashboard on a loopback address, where every
//! local caller is an admin (as the gRPC API's single-user mode has it). On any other
//! address the controls answer 403 until access control (API keys, roles) gives the
//! dashboard a login: that will put the principal of the session cookie here, and
//! [`authorize`] will check operators against their own sessions and granted rigs.
//!
//! [`check_host`] guards every route of a loopback dashboard against DNS rebinding: a
//! page of another site that resolves its own name to 127.0.0.1 gets 403.

use std::hash::{BuildHasher, Hasher};
use std::net::SocketAddr;
use std::sync::{Arc, OnceLock};

use axum::extract::{Path, Request, State};
use axum::http::{header, HeaderMap};
use axum::middleware::Next;
use axum::response::{IntoResponse, Response};
use axum::Json;
use serde::Deserialize;

use super::api::{session_dto, web_error, WebError};
use super::dto;
use super::WebState;
use pamrc_core::session::LoadSchedule;

/// Header carrying the page's token on every control request.
pub const CSRF_HEADER: &str = "x-pamrc-csrf";

/// Who may use the controls, and the page's token.
#[derive(Debug)]
pub struct Access {
    listen: OnceLock<SocketAddr>,
    token: String,
}

impl Access {
    /// Single-user mode (no API keys exist yet): controls on a loopback listen address.
    pub fn single_user() -> Self {
        // 128 bits from the standard library's per-process random SipHash keys.
        let mut token = String::new();
        for i in 0..2u64 {
            let mut h = std::collections::hash_map::RandomState::new().build_hasher();
            h.write_u64(i);
            token.push_str(&format!("{:016x}", h.finish()));
        }
        Self {
            listen: OnceLock::new(),
            token,
        }
    }

    /// The address the dashboard listens on (set once, when it binds).
    pub fn set_listen(&self, addr: SocketAddr) {
        let _ = self.listen.set(addr);
    }

    fn loopback(&self) -> bool {
        self.listen.get().is_some_and(|a| a.ip().is_loopback())
    }
}

/// Who asks.
#[derive(Debug, Clone, PartialEq, Eq)]
#[non_exhaustive]
pub enum Principal {
    /// Single-user mode: every local caller is an admin.
    LocalAdmin,
}

/// What a control does.
#[derive(Debug, Clone, PartialEq)]
#[non_exhaustive]
pub enum Control {
    /// Stop session `0`'s running phase and queue.
    StopSession(String),
    /// Switch session `0` to closed (`true`) or open loop.
    SetMode(String, bool),
    /// Set rig `0`'s load, N.
    SetRigLoad(String, f64),
}

/// Whether `who` may do `what`. The one decision; roles (observer, operator, admin) join it
/// with access control.
pub fn authorize(who: &Principal, what: &Control) -> Result<(), WebError> {
    match (who, what) {
        (Principal::LocalAdmin, _) => Ok(()),
    }
}

/// The principal of a request, if the dashboard knows one.
fn principal(state: &WebState, _headers: &HeaderMap) -> Result<Principal, WebError> {
    if state.access.loopback() {
        Ok(Principal::LocalAdmin)
    } else {
        Err(WebError::forbidden(
            "controls need a login, which this server does not offer yet: the dashboard is read-only on a non-loopback address (use the gRPC API with your client id)".into(),
        ))
    }
}

/// Checks the origin and token of a control request, then who asks and whether they may.
pub fn allow(state: &WebState, headers: &HeaderMap, what: &Control) -> Result<Principal, WebError> {
    let token = headers.get(CSRF_HEADER).and_then(|v| v.to_str().ok());
    if token != Some(state.access.token.as_str()) {
        return Err(WebError::forbidden(format!(
            "a control request must carry the page's {CSRF_HEADER} token (from /api/whoami); reload the page"
        )));
    }
    if let (Some(origin), Some(host)) = (
        headers.get(header::ORIGIN).and_then(|v| v.to_str().ok()),
        headers.get(header::HOST).and_then(|v| v.to_str().ok()),
    ) {
        let same = origin
            .strip_prefix("http://")
            .or_else(|| origin.strip_prefix("https://"))
            == Some(host);
        if !same {
            return Err(WebError::forbidden(format!(
                "a control request from {origin} is not from this dashboard ({host})"
            )));
        }
    }
    let who = principal(state, headers)?;
    authorize(&who, what)?;
    Ok(who)
}

/// `GET /api/whoami`: who the page acts as, whether it may use controls, and its token.
pub async fn whoami(State(state): State<Arc<WebState>>, headers: HeaderMap) -> Json<serde_json::Value> {
    let who = principal(&state, &headers).ok();
    Json(serde_json::json!({
        "principal": who.as_ref().map(|_| "local admin (single-user mode)"),
        "controls": who.is_some(),
        "csrf_token": who.as_ref().map(|_| state.access.token.clone()),
    }))
}

/// Refuses requests to a loopback dashboard that name another host (DNS rebinding).
pub async fn check_host(State(state): State<Arc<WebState>>, req: Request, next: Next) -> Response {
    if state.access.loopback() {
        let host = req
            .headers()
            .get(header::HOST)
            .and_then(|v| v.to_str().ok())
            .unwrap_or("");
        let name = host.rsplit_once(':').map_or(host, |(h, port)| {
            if port.chars().all(|c| c.is_ascii_digit()) {
                h
            } else {
                host
            }
        });
        let local = name == "localhost"
            || name == "[::1]"
            || name.parse::<std::net::Ipv4Addr>().is_ok_and(|ip| ip.is_loopback());
        if !local {
            return WebError::forbidden(format!(
                "this dashboard listens on a loopback address and answers only to localhost / 127.0.0.1, not `{host}`"
            ))
            .into_response();
        }
    }
    next.run(req).await
}

/// The owner of session `id` (an admin acts for the owner).
fn owner(state: &WebState, id: &str) -> Result<String, WebError> {
    Ok(state.api.sessions.info(id).map_err(web_error)?.owner)
}

/// `POST /api/sessions/{id}/stop`.
pub async fn stop_session(
    State(state): State<Arc<WebState>>,
    Path(id): Path<String>,
    headers: HeaderMap,
) -> Result<Json<dto::Session>, WebError> {
    allow(&state, &headers, &Control::StopSession(id.clone()))?;
    let owner = owner(&state, &id)?;
    let info = state.api.sessions.stop(&id, &owner).await.map_err(web_error)?;
    Ok(Json(session_dto(&state, &info)))
}

/// Body of `POST /api/sessions/{id}/mode`.
#[derive(Debug, Deserialize)]
pub struct ModeBody {
    /// Closed loop (`true`) or open.
    pub closed: bool,
}

/// `POST /api/sessions/{id}/mode` with `{"closed": true}`: from the next step.
pub async fn set_mode(
    State(state): State<Arc<WebState>>,
    Path(id): Path<String>,
    headers: HeaderMap,
    Json(body): Json<ModeBody>,
) -> Result<Json<serde_json::Value>, WebError> {
    allow(&state, &headers, &Control::SetMode(id.clone(), body.closed))?;
    let owner = owner(&state, &id)?;
    let from = state
        .api
        .sessions
        .set_mode(&id, &owner, body.closed)
        .await
        .map_err(web_error)?;
    Ok(Json(serde_json::json!({ "from_step": from })))
}

/// Body of `POST /api/rigs/{id}/load`.
#[derive(Debug, Deserialize)]
pub struct LoadBody {
    /// Load, N.
    pub load_n: f64,
}

/// `POST /api/rigs/{id}/load` with `{"load_n": 150}`: from the rig's next step (through its
/// session when one uses it).
pub async fn set_rig_load(
    State(state): State<Arc<WebState>>,
    Path(id): Path<String>,
    headers: HeaderMap,
    Json(body): Json<LoadBody>,
) -> Result<Json<serde_json::Value>, WebError> {
    allow(&state, &headers, &Control::SetRigLoad(id.clone(), body.load_n))?;
    let api = &state.api;
    let holder = api
        .rigs
        .list()
        .into_iter()
        .find(|r| r.info.as_ref().is_some_and(|i| i.id == id))
        .map(|r| r.holder)
        .ok_or_else(|| WebError::not_found(format!("no rig `{id}`")))?;
    if holder.is_empty() {
        return Err(WebError::conflict(format!(
            "rig {id} is free: nobody's experiment runs on it, so there is no load to steer (a session or a grant holder sets it)"
        )));
    }
    let from = match api.rigs.set_load(&id, &holder, body.load_n).map_err(web_error)? {
        Some(session) => {
            let owner = owner(&state, &session)?;
            api.sessions
                .set_load(&session, &owner, LoadSchedule::constant(body.load_n))
                .await
                .map_err(web_error)?
        }
        None => api.rigs.next_seq(&id),
    };
    Ok(Json(serde_json::json!({ "from_step": from })))
}
