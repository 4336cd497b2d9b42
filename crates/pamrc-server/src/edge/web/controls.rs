//! Controls of the dashboard — stop a session, switch it between open and closed loop, set
//! a granted rig's load — and the one decision in front of them.
//!
//! Every control first passes [`login::check_csrf`] (the viewer's token and a same-site
//! `Origin`), then [`authorize`]: observers have no controls; operators control their own
//! sessions and the rigs they hold; admins (with a key) every session and rig, as the
//! owner — an admin's stop of another's session is announced to its streams as the gRPC
//! API's takeover is. On a keyless server (single-user loopback mode, or
//! `--insecure-no-auth`) the viewer is the local admin and acts for the owner. Every
//! control, allowed or not, is written to the audit log.
//!
//! [`check_host`] guards every route of a loopback dashboard against DNS rebinding: a
//! page of another site that resolves its own name to 127.0.0.1 gets 403.

use std::net::SocketAddr;
use std::sync::{Arc, OnceLock};

use axum::extract::{Path, Request, State};
use axum::http::{header, HeaderMap, StatusCode};
use axum::middleware::Next;
use axum::response::{IntoResponse, Response};
use axum::{Extension, Json};
use serde::Deserialize;

use super::api::{session_dto, web_error, WebError};
use super::dto;
use super::login::{self, Viewer};
use super::WebState;
use crate::base::model::{Principal, Role, Via};
use crate::domain::Acting;

/// The address the dashboard listens on (set once, when it binds).
#[derive(Debug, Default)]
pub struct Listen(OnceLock<SocketAddr>);

impl Listen {
    /// Remembers `addr`.
    pub fn set(&self, addr: SocketAddr) {
        let _ = self.0.set(addr);
    }

    fn loopback(&self) -> bool {
        self.0.get().is_some_and(|a| a.ip().is_loopback())
    }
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

impl Control {
    fn action(&self) -> &'static str {
        match self {
            Control::StopSession(_) => "StopSession",
            Control::SetMode(..) => "SetMode",
            Control::SetRigLoad(..) => "SetRigLoad",
        }
    }

    fn target(&self) -> &str {
        match self {
            Control::StopSession(id) | Control::SetMode(id, _) | Control::SetRigLoad(id, _) => id,
        }
    }

    fn what(&self) -> String {
        match self {
            Control::StopSession(id) | Control::SetMode(id, _) => format!("session {id}"),
            Control::SetRigLoad(id, _) => format!("rig {id}"),
        }
    }
}

/// Whether `who` may do `what` to a session or rig of `owner` (the session's owner, the
/// rig's holder). `Ok(Some(owner))`: allowed as an admin's takeover of another's.
pub fn authorize(who: &Principal, what: &Control, owner: &str) -> Result<Option<String>, WebError> {
    if who.role() < Role::Operator {
        return Err(WebError::forbidden(format!(
            "{} is an observer: observers have no controls (an operator controls its own sessions and the rigs it holds, an admin every one)",
            who.describe()
        )));
    }
    if who.via() != Via::Key {
        // A keyless server's local admin: acts for the owner, as before keys existed.
        return Ok(None);
    }
    if owner == who.name() {
        return Ok(None);
    }
    if who.overrides_owners() {
        return Ok(Some(owner.to_string()));
    }
    Err(WebError::forbidden(format!(
        "{} belongs to `{owner}`: operator {} controls only its own sessions and the rigs it holds (an admin can act on anyone's)",
        what.what(),
        who.describe()
    )))
}

/// Checks the token and origin, then whether the viewer may do `what` to `owner`'s;
/// writes refusals to the audit log. Allowed, the viewer acts as `owner` (an admin's
/// takeover of another's names it).
async fn allow(
    state: &WebState,
    viewer: &Viewer,
    headers: &HeaderMap,
    what: &Control,
    owner: &str,
) -> Result<Acting, WebError> {
    let decided = login::check_csrf(viewer, headers).and_then(|()| authorize(&viewer.principal, what, owner));
    match decided {
        Ok(takeover_of) => Ok(Acting {
            principal: viewer.principal.clone(),
            name: owner.to_string(),
            takeover_of,
        }),
        Err(e) => {
            audit(state, viewer, what, e.status()).await;
            Err(e)
        }
    }
}

async fn audit(state: &WebState, viewer: &Viewer, what: &Control, status: StatusCode) {
    login::audit(
        state,
        Some(&viewer.principal),
        what.action(),
        vec![what.target().to_string()],
        status,
    )
    .await;
}

/// Audits the outcome of an allowed control and answers it.
async fn done<T: serde::Serialize>(
    state: &WebState,
    viewer: &Viewer,
    what: &Control,
    r: Result<T, WebError>,
) -> Result<Json<T>, WebError> {
    let status = r.as_ref().map_or_else(WebError::status, |_| StatusCode::OK);
    audit(state, viewer, what, status).await;
    r.map(Json)
}

/// Refuses requests to a loopback dashboard that name another host (DNS rebinding).
pub async fn check_host(State(state): State<Arc<WebState>>, req: Request, next: Next) -> Response {
    if state.listen.loopback() {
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

/// The owner of session `id`.
fn owner(state: &WebState, id: &str) -> Result<String, WebError> {
    Ok(state.app.sessions.info(id).map_err(web_error)?.owner)
}

/// `POST /api/sessions/{id}/stop`.
pub async fn stop_session(
    State(state): State<Arc<WebState>>,
    Extension(viewer): Extension<Viewer>,
    Path(id): Path<String>,
    headers: HeaderMap,
) -> Result<Json<dto::Session>, WebError> {
    let what = Control::StopSession(id.clone());
    let owner = owner(&state, &id)?;
    let acting = allow(&state, &viewer, &headers, &what, &owner).await?;
    let r = match state.app.stop_session(&acting, &id, "from the dashboard").await {
        Ok(info) => Ok(session_dto(&state, &info)),
        Err(e) => Err(web_error(e)),
    };
    done(&state, &viewer, &what, r).await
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
    Extension(viewer): Extension<Viewer>,
    Path(id): Path<String>,
    headers: HeaderMap,
    Json(body): Json<ModeBody>,
) -> Result<Json<serde_json::Value>, WebError> {
    let what = Control::SetMode(id.clone(), body.closed);
    let owner = owner(&state, &id)?;
    let acting = allow(&state, &viewer, &headers, &what, &owner).await?;
    let r = match state.app.sessions.set_mode(&id, &acting.name, body.closed).await {
        Ok(from) => Ok(serde_json::json!({ "from_step": from })),
        Err(e) => Err(web_error(e)),
    };
    done(&state, &viewer, &what, r).await
}

/// Body of `POST /api/rigs/{id}/load`.
#[derive(Debug, Deserialize)]
pub struct LoadBody {
    /// Load, N.
    pub load_n: f64,
}

/// `POST /api/rigs/{id}/load` with `{"load_n": 150}`: from the rig's next step (through its
/// session when one uses it). Only a granted rig has a load to steer.
pub async fn set_rig_load(
    State(state): State<Arc<WebState>>,
    Extension(viewer): Extension<Viewer>,
    Path(id): Path<String>,
    headers: HeaderMap,
    Json(body): Json<LoadBody>,
) -> Result<Json<serde_json::Value>, WebError> {
    let what = Control::SetRigLoad(id.clone(), body.load_n);
    let app = &state.app;
    let holder = app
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
    let acting = allow(&state, &viewer, &headers, &what, &holder).await?;
    let r = app
        .set_rig_load(&acting, &id, body.load_n)
        .await
        .map(|from| serde_json::json!({ "from_step": from }))
        .map_err(web_error);
    done(&state, &viewer, &what, r).await
}
