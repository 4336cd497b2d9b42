//! Who looks at the dashboard: the [`Viewer`] of every request, and the login that makes
//! one on a server with API keys.
//!
//! The dashboard has the gRPC API's modes ([`crate::base::model::AuthMode`]):
//!
//! - **keys**: every page's data needs a login. `POST /api/login` with an API key (checked
//!   by the same in-memory [`crate::domain::auth::keys::KeyCache`] as every RPC) answers with an
//!   `HttpOnly; SameSite=Strict` session cookie — the key itself never reaches the page's
//!   JavaScript again, nor any other site's requests — and the login's own CSRF token,
//!   which every control must carry. A login lives [`LOGIN_TTL`] at most, never past its
//!   key's expiry, and ends with its key: a revoked key's next request gets 401 and its
//!   live streams end within a key-cache refresh.
//! - **single-user** (no keys, loopback) and **insecure** (`--insecure-no-auth`): no login;
//!   every viewer is the local admin, as every local gRPC caller is.
//!
//! [`require`] is the middleware in front of every data route: it puts the [`Viewer`] in the
//! request's extensions, so handlers never read a cookie.

use std::collections::HashMap;
use std::net::SocketAddr;
use std::sync::{Arc, Mutex, PoisonError};
use std::time::{Duration, Instant};

use axum::extract::{ConnectInfo, Request, State};
use axum::http::{header, HeaderMap, HeaderValue, StatusCode};
use axum::middleware::Next;
use axum::response::{IntoResponse, Response};
use axum::{Extension, Json};
use ring::rand::{SecureRandom, SystemRandom};
use serde::Deserialize;
use tokio_util::sync::CancellationToken;

use super::api::WebError;
use super::limits::{LOGIN_TTL, MAX_LOGINS};
use super::WebState;
use crate::base::clock::{unix_now_ms, unix_now_s};
use crate::base::model::{AuthMode, Principal, Role, Via};
use crate::base::quota::FailureThrottle;
use crate::domain::auth::keys::base62;
use crate::state::store::audit::AuditEntry;

/// Name of the session cookie.
pub const SESSION_COOKIE: &str = "pamrc_session";
/// Header carrying the page's CSRF token on every control request.
pub const CSRF_HEADER: &str = "x-pamrc-csrf";
/// Display name of the viewer of a keyless dashboard (the owner of nothing: it acts for
/// the owners, as the local admin).
pub const LOCAL_VIEWER: &str = "dashboard";
/// Audit-log method of a dashboard action `name` (beside the gRPC methods, e.g.
/// `/pamrc.dashboard/StopSession`; `pamrc audit --method StopSession` finds both).
pub fn audit_method(name: &str) -> String {
    format!("/pamrc.dashboard/{name}")
}

/// 256 random bits, base62.
fn random_token() -> Result<String, WebError> {
    let mut bytes = [0u8; 32];
    SystemRandom::new()
        .fill(&mut bytes)
        .map_err(|_| WebError::internal("the operating system's random source failed".into()))?;
    Ok(base62(&bytes, 43))
}

struct Login {
    principal: Arc<Principal>,
    csrf: String,
    expires: Instant,
}

/// The dashboard's logins (in memory: a restart logs everyone out), and the token of a
/// keyless dashboard's pages.
pub struct Logins {
    logins: Mutex<HashMap<String, Arc<Login>>>,
    local_csrf: String,
}

impl std::fmt::Debug for Logins {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Logins").finish_non_exhaustive()
    }
}

impl Logins {
    /// No logins yet.
    pub fn new() -> Result<Self, WebError> {
        Ok(Self {
            logins: Mutex::new(HashMap::new()),
            local_csrf: random_token()?,
        })
    }

    fn lock(&self) -> std::sync::MutexGuard<'_, HashMap<String, Arc<Login>>> {
        self.logins.lock().unwrap_or_else(PoisonError::into_inner)
    }
}

/// Who makes a request, as [`require`] established it.
#[derive(Debug, Clone)]
pub struct Viewer {
    /// The principal (a key's, or the local admin of a keyless dashboard).
    pub principal: Arc<Principal>,
    /// The token every control of this viewer must carry.
    pub csrf: String,
    login: Option<String>,
}

impl Viewer {
    /// Whether the viewer gets controls at all (operators and admins; observers see none).
    pub fn has_controls(&self) -> bool {
        self.principal.role() >= Role::Operator
    }

    /// How the pages name the viewer.
    pub fn label(&self) -> String {
        match self.principal.via() {
            Via::Key => format!("{} ({})", self.principal.name(), self.principal.role()),
            Via::SingleUser => "local admin (single-user mode)".into(),
            Via::Insecure => "anyone (INSECURE: --insecure-no-auth)".into(),
        }
    }

    /// A token cancelled when the server stops or the viewer's key stops authenticating
    /// (revoked, expired): live streams end on it.
    pub fn ended(&self, state: &Arc<WebState>) -> CancellationToken {
        let token = state.stop.child_token();
        let Some(key) = self.principal.key_id().map(str::to_string) else {
            return token;
        };
        let (st, out) = (state.clone(), token.clone());
        let expires = self.principal.expires_unix_s();
        tokio::spawn(async move {
            let cache = st.app.auth.cache().clone();
            let mut changes = cache.subscribe();
            loop {
                if cache.still_live(&key, unix_now_s()).is_err() {
                    out.cancel();
                    return;
                }
                let until_expiry = expires.map(|at| Duration::from_secs(u64::try_from(at - unix_now_s()).unwrap_or(0)));
                tokio::select! {
                    () = out.cancelled() => return,
                    changed = changes.changed() => if changed.is_err() { return },
                    () = sleep_or_forever(until_expiry) => {}
                }
            }
        });
        token
    }
}

async fn sleep_or_forever(d: Option<Duration>) {
    match d {
        Some(d) => tokio::time::sleep(d).await,
        None => std::future::pending().await,
    }
}

fn cookie_of(headers: &HeaderMap) -> Option<&str> {
    headers
        .get_all(header::COOKIE)
        .iter()
        .filter_map(|v| v.to_str().ok())
        .flat_map(|v| v.split(';'))
        .find_map(|kv| kv.trim().strip_prefix(SESSION_COOKIE)?.strip_prefix('='))
}

/// The viewer of a request with `headers`; in keys mode without a live login, 401 with
/// what to do.
pub fn resolve(state: &WebState, headers: &HeaderMap) -> Result<Viewer, WebError> {
    let mode = state.app.auth.mode();
    let local = |via| Viewer {
        principal: Arc::new(Principal::local(LOCAL_VIEWER, via)),
        csrf: state.logins.local_csrf.clone(),
        login: None,
    };
    match mode {
        AuthMode::SingleUser => Ok(local(Via::SingleUser)),
        AuthMode::Insecure => Ok(local(Via::Insecure)),
        AuthMode::Keys => {
            let Some(id) = cookie_of(headers) else {
                return Err(WebError::unauthorized(
                    "this dashboard needs a login: log in with your API key (an admin of this server makes one with `pamrc keys add NAME --role observer|operator|admin`)".into(),
                ));
            };
            let login = state.logins.lock().get(id).cloned();
            let Some(login) = login.filter(|l| l.expires > Instant::now()) else {
                state.logins.lock().remove(id);
                return Err(WebError::unauthorized(
                    "your dashboard login has ended (it lasts at most 12 h, and not past a server restart): log in again with your API key".into(),
                ));
            };
            let key = login.principal.key_id().unwrap_or_default();
            if let Err(refusal) = state.app.auth.cache().still_live(key, unix_now_s()) {
                state.logins.lock().remove(id);
                return Err(WebError::unauthorized(format!("your login ended: {refusal}")));
            }
            Ok(Viewer {
                principal: login.principal.clone(),
                csrf: login.csrf.clone(),
                login: Some(id.to_string()),
            })
        }
    }
}

/// Middleware of every data route: the request's [`Viewer`] into its extensions, or 401.
pub async fn require(State(state): State<Arc<WebState>>, mut req: Request, next: Next) -> Response {
    match resolve(&state, req.headers()) {
        Ok(v) => {
            req.extensions_mut().insert(v);
            next.run(req).await
        }
        Err(e) => e.into_response(),
    }
}

/// Refuses a request another site's page could have made: it must carry the viewer's CSRF
/// token (which only this dashboard's pages can read, from `/api/whoami`), and its
/// `Origin`, when the browser sends one, must be this dashboard.
pub fn check_csrf(viewer: &Viewer, headers: &HeaderMap) -> Result<(), WebError> {
    let token = headers.get(CSRF_HEADER).and_then(|v| v.to_str().ok());
    let same: bool = token.is_some_and(|t| {
        use subtle::ConstantTimeEq;
        t.as_bytes().ct_eq(viewer.csrf.as_bytes()).into()
    });
    if !same {
        return Err(WebError::forbidden(format!(
            "a control request must carry the page's {CSRF_HEADER} token (from /api/whoami); reload the page"
        )));
    }
    check_origin(headers)
}

/// Refuses a request whose `Origin` names another site than its `Host`.
pub fn check_origin(headers: &HeaderMap) -> Result<(), WebError> {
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
                "a request from {origin} is not from this dashboard ({host})"
            )));
        }
    }
    Ok(())
}

/// Writes a dashboard action to the audit log (as the gRPC layer does for every mutating
/// call): who, which action, on what, and the outcome as a gRPC code.
pub async fn audit(state: &WebState, who: Option<&Principal>, action: &str, targets: Vec<String>, status: StatusCode) {
    let code = match status {
        s if s.is_success() => tonic::Code::Ok,
        StatusCode::BAD_REQUEST => tonic::Code::InvalidArgument,
        StatusCode::UNAUTHORIZED => tonic::Code::Unauthenticated,
        StatusCode::FORBIDDEN => tonic::Code::PermissionDenied,
        StatusCode::NOT_FOUND => tonic::Code::NotFound,
        StatusCode::CONFLICT => tonic::Code::FailedPrecondition,
        StatusCode::SERVICE_UNAVAILABLE => tonic::Code::Unavailable,
        StatusCode::TOO_MANY_REQUESTS => tonic::Code::ResourceExhausted,
        _ => tonic::Code::Internal,
    };
    state
        .app
        .auth
        .store()
        .audit(AuditEntry {
            time_unix_ms: unix_now_ms(),
            principal: who.map_or("-", |p| p.name()).to_string(),
            key_id: who.and_then(|p| p.key_id().map(str::to_string)),
            method: audit_method(action),
            targets,
            code: code as i32,
        })
        .await;
}

/// `GET /api/whoami`: the mode, who the page acts as, whether it gets controls, its token.
pub async fn whoami(State(state): State<Arc<WebState>>, headers: HeaderMap) -> Json<serde_json::Value> {
    let mode = state.app.auth.mode();
    let mode_name = match mode {
        AuthMode::Keys => "keys",
        AuthMode::SingleUser => "single-user",
        AuthMode::Insecure => "insecure",
    };
    let viewer = resolve(&state, &headers);
    Json(match viewer {
        Ok(v) => serde_json::json!({
            "mode": mode_name,
            "logged_in": v.login.is_some(),
            "login_required": mode == AuthMode::Keys,
            "principal": v.label(),
            "name": v.principal.name(),
            "role": v.principal.role().as_str(),
            "controls": v.has_controls(),
            "csrf_token": v.csrf.clone(),
            "key_expires_unix_s": v.principal.expires_unix_s(),
            "warning": state.app.auth.warning(),
        }),
        Err(e) => serde_json::json!({
            "mode": mode_name,
            "logged_in": false,
            "login_required": true,
            "principal": null,
            "controls": false,
            "csrf_token": null,
            "reason": e.message(),
        }),
    })
}

/// Body of `POST /api/login`.
#[derive(Debug, Deserialize)]
pub struct LoginBody {
    /// The API key (`pamrc_<id>_<secret>`).
    pub api_key: String,
}

fn set_cookie(value: &str, max_age_s: u64) -> Result<HeaderValue, WebError> {
    // No `Secure`: the dashboard speaks plain HTTP (loopback, or behind a TLS proxy).
    HeaderValue::from_str(&format!(
        "{SESSION_COOKIE}={value}; HttpOnly; SameSite=Strict; Path=/; Max-Age={max_age_s}"
    ))
    .map_err(|e| WebError::internal(format!("cookie: {e}")))
}

/// `POST /api/login` with `{"api_key": "pamrc_..."}`: a session cookie for the key's
/// principal.
///
/// Failed logins are throttled per peer address ([`FailureThrottle`]): past the burst, a
/// peer's attempts get 429 without their key being looked at, and are audited as one
/// aggregate row per interval, not one row each.
pub async fn login(
    State(state): State<Arc<WebState>>,
    peer: Option<Extension<ConnectInfo<SocketAddr>>>,
    headers: HeaderMap,
    body: axum::body::Bytes,
) -> Response {
    let peer = peer.map_or_else(|| "unknown".to_string(), |Extension(ConnectInfo(a))| a.ip().to_string());
    let now = Instant::now();
    if let Err(wait) = state.login_failures.admit(&peer, now) {
        if let Some(n) = state.login_failures.throttled(&peer, now) {
            tracing::warn!(%peer, throttled = n, "dashboard: {n} login attempt(s) of {peer} refused unchecked after too many failed logins");
            let note = vec![format!("{n} throttled login attempt(s) from {peer}")];
            audit(&state, None, "Login", note, StatusCode::TOO_MANY_REQUESTS).await;
        }
        let mut r = WebError::too_many(FailureThrottle::message(wait)).into_response();
        let secs = wait.as_secs().max(1).to_string();
        if let Ok(v) = HeaderValue::from_str(&secs) {
            r.headers_mut().insert(header::RETRY_AFTER, v);
        }
        return r;
    }
    match login_inner(&state, &headers, &body).await {
        Ok(r) => r,
        Err((who, e)) => {
            if e.status() == StatusCode::UNAUTHORIZED {
                state.login_failures.failed(&peer, now);
            }
            audit(&state, who.as_deref(), "Login", Vec::new(), e.status()).await;
            e.into_response()
        }
    }
}

type LoginFailure = (Option<Arc<Principal>>, WebError);

async fn login_inner(state: &WebState, headers: &HeaderMap, body: &[u8]) -> Result<Response, LoginFailure> {
    // A login forced on a victim by another site (login CSRF) is refused by its origin.
    check_origin(headers).map_err(|e| (None, e))?;
    if state.app.auth.mode() != AuthMode::Keys {
        return Err((
            None,
            WebError::conflict(
                "this server has no API keys: the dashboard needs no login (every local viewer is the admin)".into(),
            ),
        ));
    }
    let body: LoginBody = serde_json::from_slice(body).map_err(|e| {
        (
            None,
            WebError::bad_request(format!(r#"the login must be JSON {{"api_key": "pamrc_..."}}: {e}"#)),
        )
    })?;
    let principal = state
        .app
        .auth
        .cache()
        .check(body.api_key.trim(), unix_now_s())
        .map_err(|refusal| (None, WebError::unauthorized(refusal.to_string())))?;
    let now = Instant::now();
    let mut ttl = LOGIN_TTL;
    if let Some(at) = principal.expires_unix_s() {
        ttl = ttl.min(Duration::from_secs(u64::try_from(at - unix_now_s()).unwrap_or(0)));
    }
    let id = random_token().map_err(|e| (Some(principal.clone()), e))?;
    let csrf = random_token().map_err(|e| (Some(principal.clone()), e))?;
    {
        let mut logins = state.logins.lock();
        logins.retain(|_, l| l.expires > now);
        if logins.len() >= MAX_LOGINS {
            return Err((
                Some(principal.clone()),
                WebError::busy(format!(
                    "the dashboard holds at most {MAX_LOGINS} logins at once; try again when some have ended"
                )),
            ));
        }
        logins.insert(
            id.clone(),
            Arc::new(Login {
                principal: principal.clone(),
                csrf: csrf.clone(),
                expires: now + ttl,
            }),
        );
    }
    audit(state, Some(&principal), "Login", Vec::new(), StatusCode::OK).await;
    let cookie = set_cookie(&id, ttl.as_secs()).map_err(|e| (Some(principal.clone()), e))?;
    let viewer = Viewer {
        principal: principal.clone(),
        csrf,
        login: Some(id),
    };
    let body = serde_json::json!({
        "principal": viewer.label(),
        "name": principal.name(),
        "role": principal.role().as_str(),
        "controls": viewer.has_controls(),
        "csrf_token": viewer.csrf.clone(),
    });
    Ok(([(header::SET_COOKIE, cookie)], Json(body)).into_response())
}

/// `POST /api/logout`: ends the login (its CSRF token required).
pub async fn logout(
    State(state): State<Arc<WebState>>,
    axum::Extension(viewer): axum::Extension<Viewer>,
    headers: HeaderMap,
) -> Result<Response, WebError> {
    check_csrf(&viewer, &headers)?;
    if let Some(id) = &viewer.login {
        state.logins.lock().remove(id);
        audit(&state, Some(&viewer.principal), "Logout", Vec::new(), StatusCode::OK).await;
    }
    Ok((
        [(header::SET_COOKIE, set_cookie("", 0)?)],
        Json(serde_json::json!({ "logged_out": true })),
    )
        .into_response())
}
