//! The tower layer in front of every service.
//!
//! Per call, before any handler (and before the request body is decoded): resolve the
//! principal (`Auth::authenticate`), check the method's rule
//! ([`rules::rule`]), put the principal and an [`AuditNote`] into the request's
//! extensions. After the handler: append the call to the audit log if the method mutates
//! (with the target ids the handler noted and the outcome code). The response body of a
//! call made with a key is guarded: when the key is revoked or expires, the stream ends at
//! once with UNAUTHENTICATED.

use std::future::Future;
use std::pin::Pin;
use std::sync::{Arc, Mutex, PoisonError};
use std::task::{Context, Poll};

use bytes::Bytes;
use http::HeaderMap;
use http_body::{Body, Frame, SizeHint};
use tonic::metadata::{MetadataMap, MetadataValue};
use tonic::{Code, Request, Status};
use tower_layer::Layer;
use tower_service::Service;

use super::caller;
use super::rules::{self, Rule};
use crate::base::clock::{unix_now_ms, unix_now_s};
use crate::base::error::ApiError;
use crate::base::model::{AuthMode, Principal};
use crate::base::quota::FailureThrottle;
use crate::domain::auth::{how_to_get_a_key, Auth, ROLE_HELD_HEADER, ROLE_NEEDED_HEADER};
use crate::state::store::audit::AuditEntry;

/// Metadata entry of the credential.
pub const AUTHORIZATION: &str = "authorization";

/// Where a handler notes the ids its call acts on (rigs, sessions, recordings, keys), for
/// the audit log.
#[derive(Debug, Clone, Default)]
pub struct AuditNote(Arc<Mutex<Vec<String>>>);

impl AuditNote {
    /// The note of `req` (a detached one if the layer is not installed).
    pub fn of<T>(req: &Request<T>) -> Self {
        req.extensions().get::<AuditNote>().cloned().unwrap_or_default()
    }

    /// Notes target ids (empty ones are skipped).
    pub fn add<S: AsRef<str>>(&self, ids: impl IntoIterator<Item = S>) {
        let mut v = self.0.lock().unwrap_or_else(PoisonError::into_inner);
        for id in ids {
            let id = id.as_ref();
            if !id.is_empty() && !v.iter().any(|x| x == id) {
                v.push(id.to_string());
            }
        }
    }

    fn take(&self) -> Vec<String> {
        std::mem::take(&mut *self.0.lock().unwrap_or_else(PoisonError::into_inner))
    }
}

/// The layer.
#[derive(Clone, Debug)]
pub struct AuthLayer {
    auth: Arc<Auth>,
    failures: Arc<FailureThrottle>,
}

impl AuthLayer {
    /// A layer checking calls with `auth`.
    pub fn new(auth: Arc<Auth>) -> Self {
        Self {
            auth,
            failures: Arc::default(),
        }
    }
}

impl<S> Layer<S> for AuthLayer {
    type Service = AuthService<S>;

    fn layer(&self, inner: S) -> Self::Service {
        AuthService {
            inner,
            auth: self.auth.clone(),
            failures: self.failures.clone(),
        }
    }
}

/// The service the layer makes.
#[derive(Clone, Debug)]
pub struct AuthService<S> {
    inner: S,
    auth: Arc<Auth>,
    /// Failed authentications per peer address.
    failures: Arc<FailureThrottle>,
}

/// The peer address of a call (plaintext or TLS), as a string for the throttle.
fn peer_of<B>(req: &http::Request<B>) -> String {
    use tonic::transport::server::{TcpConnectInfo, TlsConnectInfo};
    let ext = req.extensions();
    ext.get::<TcpConnectInfo>()
        .and_then(TcpConnectInfo::remote_addr)
        .or_else(|| {
            ext.get::<TlsConnectInfo<TcpConnectInfo>>()
                .and_then(|c| c.get_ref().remote_addr())
        })
        .map_or_else(|| "unknown".to_string(), |a| a.ip().to_string())
}

type BoxFuture<T> = Pin<Box<dyn Future<Output = T> + Send + 'static>>;

/// PERMISSION_DENIED for a principal whose role is below the rule's.
pub fn role_denied(rule: &Rule, p: &Principal) -> Status {
    let mut md = MetadataMap::new();
    md.insert(ROLE_NEEDED_HEADER, MetadataValue::from_static(rule.role.as_str()));
    md.insert(ROLE_HELD_HEADER, MetadataValue::from_static(p.role().as_str()));
    Status::with_metadata(
        Code::PermissionDenied,
        format!(
            "{} needs role {} (scope {}), but {} holds role {}: ask an admin for a key with role {} (`pamrc keys add {} --role {}`)",
            rules::short_name(rule.method),
            rule.role,
            rule.scope,
            p.describe(),
            p.role(),
            rule.role,
            p.name(),
            rule.role
        ),
        md,
    )
}

/// Longest `authorization` value looked at, bytes (`Bearer ` and a key are ~60). The
/// HTTP/2 header list itself may be much larger ([`crate::limits::MAX_HEADER_LIST_BYTES`]),
/// so that an oversized credential is this call's UNAUTHENTICATED, not the connection's
/// GOAWAY.
pub const MAX_CREDENTIAL_BYTES: usize = 1024;

/// The caller of a call with `headers`: in keys mode the principal of its
/// `authorization: Bearer <key>` (UNAUTHENTICATED without one, or with another form), else
/// the local caller its `x-pamrc-client` names.
pub fn authenticate(auth: &Auth, headers: &HeaderMap) -> Result<Arc<Principal>, ApiError> {
    if auth.mode() != AuthMode::Keys {
        let name = caller::client_name(&MetadataMap::from_headers(headers.clone()))?;
        return Ok(auth.local(&name));
    }
    let Some(value) = headers.get(AUTHORIZATION) else {
        return Err(auth.missing_key());
    };
    // Refused before it is parsed, compared or logged: an honest key is ~50 bytes.
    if value.len() > MAX_CREDENTIAL_BYTES {
        return Err(ApiError::Unauthenticated(format!(
            "the authorization metadata is {} bytes, more than any pamrc key ({MAX_CREDENTIAL_BYTES}): {}",
            value.len(),
            how_to_get_a_key()
        )));
    }
    let text = value.to_str().map_err(|_| {
        ApiError::Unauthenticated(format!(
            "the authorization metadata is not ASCII text: {}",
            how_to_get_a_key()
        ))
    })?;
    let key = text
        .strip_prefix("Bearer ")
        .or_else(|| text.strip_prefix("bearer "))
        .ok_or_else(|| {
            ApiError::Unauthenticated(format!(
                "the authorization metadata must be `Bearer <key>`: {}",
                how_to_get_a_key()
            ))
        })?;
    auth.check_key(key)
}

/// The principal of a call to `path` with `headers`, if it may make it.
fn admit(auth: &Auth, path: &str, rule: Option<&Rule>, headers: &HeaderMap) -> Result<Arc<Principal>, Status> {
    let p = authenticate(auth, headers)?;
    let Some(rule) = rule else {
        return Err(Status::unimplemented(format!("{path} is not a method of this server")));
    };
    if p.role() < rule.role {
        return Err(role_denied(rule, &p));
    }
    Ok(p)
}

fn code_of<B>(resp: &http::Response<B>) -> i32 {
    resp.headers()
        .get(Status::GRPC_STATUS)
        .and_then(|v| v.to_str().ok())
        .and_then(|s| s.parse().ok())
        .unwrap_or(0)
}

impl<S, B> Service<http::Request<tonic::body::Body>> for AuthService<S>
where
    S: Service<http::Request<tonic::body::Body>, Response = http::Response<B>> + Clone + Send + 'static,
    S::Future: Send + 'static,
    S::Error: Send + 'static,
    B: Body<Data = Bytes> + Send + 'static,
{
    type Response = http::Response<AuthBody<B>>;
    type Error = S::Error;
    type Future = BoxFuture<Result<Self::Response, S::Error>>;

    fn poll_ready(&mut self, cx: &mut Context<'_>) -> Poll<Result<(), Self::Error>> {
        self.inner.poll_ready(cx)
    }

    fn call(&mut self, mut req: http::Request<tonic::body::Body>) -> Self::Future {
        // The clone polled ready is the one called (tower's usual swap).
        let clone = self.inner.clone();
        let mut inner = std::mem::replace(&mut self.inner, clone);
        let path = req.uri().path().to_string();
        if rules::is_open(&path) {
            return Box::pin(async move { Ok(inner.call(req).await?.map(AuthBody::open)) });
        }
        let auth = self.auth.clone();
        let rule = rules::rule(&path);
        let mutates = rule.is_some_and(|r| r.mutates);
        // A peer with too many failed authentications: refused before its key is looked
        // at, and audited as one aggregate row per interval, not a row per call.
        let (peer, now) = (peer_of(&req), std::time::Instant::now());
        if auth.mode() == AuthMode::Keys {
            if let Err(wait) = self.failures.admit(&peer, now) {
                let report = self.failures.throttled(&peer, now);
                return Box::pin(async move {
                    let status = Status::unauthenticated(FailureThrottle::message(wait));
                    if let Some(n) = report {
                        tracing::warn!(%peer, throttled = n, "{n} call(s) of {peer} refused unchecked after too many failed authentications");
                        auth.store()
                            .audit(AuditEntry {
                                time_unix_ms: unix_now_ms(),
                                principal: "-".into(),
                                key_id: None,
                                method: path,
                                targets: vec![format!("{n} throttled call(s) from {peer}")],
                                code: Code::Unauthenticated as i32,
                            })
                            .await;
                    }
                    Ok(status.into_http::<tonic::body::Body>().map(|_| AuthBody::empty()))
                });
            }
        }
        let principal = match admit(&auth, &path, rule, req.headers()) {
            Ok(p) => p,
            Err(status) => {
                // A wrong credential counts; a missing one is no guess.
                if status.code() == Code::Unauthenticated && req.headers().contains_key(AUTHORIZATION) {
                    self.failures.failed(&peer, now);
                }
                return Box::pin(async move {
                    if mutates {
                        let p = authenticate(&auth, req.headers()).ok();
                        auth.store()
                            .audit(AuditEntry {
                                time_unix_ms: unix_now_ms(),
                                principal: p.as_ref().map_or("-", |p| p.name()).to_string(),
                                key_id: p.as_ref().and_then(|p| p.key_id().map(str::to_string)),
                                method: path,
                                targets: Vec::new(),
                                code: status.code() as i32,
                            })
                            .await;
                    }
                    Ok(status.into_http::<tonic::body::Body>().map(|_| AuthBody::empty()))
                });
            }
        };
        let note = AuditNote::default();
        req.extensions_mut().insert(principal.clone());
        req.extensions_mut().insert(note.clone());
        Box::pin(async move {
            let time_unix_ms = unix_now_ms();
            let resp = inner.call(req).await?;
            if mutates {
                auth.store()
                    .audit(AuditEntry {
                        time_unix_ms,
                        principal: principal.name().to_string(),
                        key_id: principal.key_id().map(str::to_string),
                        method: path,
                        targets: note.take(),
                        code: code_of(&resp),
                    })
                    .await;
            }
            let guard = principal.key_id().map(|id| KeyGuard {
                auth: auth.clone(),
                key_id: id.to_string(),
                waiting: None,
            });
            Ok(resp.map(|b| AuthBody::guarded(b, guard)))
        })
    }
}

/// Ends a response when its key stops authenticating.
struct KeyGuard {
    auth: Arc<Auth>,
    key_id: String,
    waiting: Option<BoxFuture<Status>>,
}

impl KeyGuard {
    fn refused(&self) -> Option<Status> {
        self.auth
            .cache()
            .still_live(&self.key_id, unix_now_s())
            .err()
            .map(|r| Status::unauthenticated(format!("the stream ended: {r}")))
    }

    /// Ready with the status once the key is revoked, removed or expired. Registers a
    /// waker only when `wait` (the body has nothing to send now): a unary answer that is
    /// ready at once never builds the waiting future.
    fn poll_ended(&mut self, cx: &mut Context<'_>, wait: bool) -> Poll<Status> {
        if let Some(f) = self.waiting.as_mut() {
            return f.as_mut().poll(cx);
        }
        if let Some(s) = self.refused() {
            return Poll::Ready(s);
        }
        if !wait {
            return Poll::Pending;
        }
        let auth = self.auth.clone();
        let id = self.key_id.clone();
        let mut changes = auth.cache().subscribe();
        let mut f: BoxFuture<Status> = Box::pin(async move {
            loop {
                let expires = match auth.cache().still_live(&id, unix_now_s()) {
                    Err(r) => return Status::unauthenticated(format!("the stream ended: {r}")),
                    Ok(e) => e,
                };
                let until_expiry = async {
                    match expires {
                        Some(at) => tokio::time::sleep(until_unix_s(at)).await,
                        None => std::future::pending().await,
                    }
                };
                tokio::select! {
                    changed = changes.changed() => {
                        if changed.is_err() {
                            std::future::pending::<()>().await;
                        }
                    }
                    () = until_expiry => {}
                }
            }
        });
        let poll = f.as_mut().poll(cx);
        self.waiting = Some(f);
        poll
    }
}

fn until_unix_s(at: i64) -> std::time::Duration {
    let now_ms = unix_now_ms();
    std::time::Duration::from_millis(u64::try_from(at.saturating_mul(1000) - now_ms).unwrap_or(0))
}

pin_project_lite::pin_project! {
    /// A response body, ended early with UNAUTHENTICATED when its key stops authenticating.
    pub struct AuthBody<B> {
        #[pin]
        inner: Option<B>,
        guard: Option<KeyGuard>,
        ended: bool,
    }
}

impl<B> AuthBody<B> {
    fn open(inner: B) -> Self {
        Self {
            inner: Some(inner),
            guard: None,
            ended: false,
        }
    }

    fn guarded(inner: B, guard: Option<KeyGuard>) -> Self {
        Self {
            inner: Some(inner),
            guard,
            ended: false,
        }
    }

    fn empty() -> Self {
        Self {
            inner: None,
            guard: None,
            ended: false,
        }
    }
}

impl<B: Body<Data = Bytes>> Body for AuthBody<B> {
    type Data = Bytes;
    type Error = B::Error;

    fn poll_frame(self: Pin<&mut Self>, cx: &mut Context<'_>) -> Poll<Option<Result<Frame<Bytes>, B::Error>>> {
        let mut this = self.project();
        if *this.ended {
            return Poll::Ready(None);
        }
        let Some(inner) = this.inner.as_mut().as_pin_mut() else {
            return Poll::Ready(None);
        };
        if let Some(g) = this.guard.as_mut() {
            if let Poll::Ready(status) = g.poll_ended(cx, false) {
                *this.ended = true;
                return Poll::Ready(Some(Ok(Frame::trailers(trailers(&status)))));
            }
        }
        match inner.poll_frame(cx) {
            Poll::Pending => {
                if let Some(g) = this.guard.as_mut() {
                    if let Poll::Ready(status) = g.poll_ended(cx, true) {
                        *this.ended = true;
                        return Poll::Ready(Some(Ok(Frame::trailers(trailers(&status)))));
                    }
                }
                Poll::Pending
            }
            other => other,
        }
    }

    fn is_end_stream(&self) -> bool {
        self.ended || self.inner.as_ref().is_none_or(|b| b.is_end_stream())
    }

    fn size_hint(&self) -> SizeHint {
        self.inner
            .as_ref()
            .map_or_else(|| SizeHint::with_exact(0), |b| b.size_hint())
    }
}

fn trailers(status: &Status) -> HeaderMap {
    let mut h = HeaderMap::new();
    if status.add_header(&mut h).is_err() {
        h.insert(
            Status::GRPC_STATUS,
            http::HeaderValue::from(Code::Unauthenticated as i32),
        );
    }
    h
}

#[cfg(test)]
mod tests {
    use super::caller::CLIENT_HEADER;
    use super::*;
    use crate::base::model::{Role, Via};
    use crate::domain::auth::{keys, AuthOptions, ANONYMOUS};
    use crate::state::store::keys::KeyRecord;
    use crate::state::store::{Store, StoreHandle};
    use std::net::SocketAddr;

    fn auth(dir: &std::path::Path, options: AuthOptions, keys: Vec<KeyRecord>) -> Arc<Auth> {
        let store = StoreHandle::spawn(Store::open(dir).unwrap()).unwrap();
        Auth::load(store, keys, options)
    }

    fn headers(pairs: &[(&'static str, &str)]) -> HeaderMap {
        let mut h = HeaderMap::new();
        for (k, v) in pairs {
            h.insert(*k, v.parse().unwrap());
        }
        h
    }

    #[test]
    fn an_exposed_server_without_keys_is_refused_unless_insecure_and_then_warns() {
        let dir = tempfile::tempdir().unwrap();
        let exposed: SocketAddr = "0.0.0.0:50051".parse().unwrap();
        let loopback: SocketAddr = "127.0.0.1:50051".parse().unwrap();

        let a = auth(dir.path(), AuthOptions::default(), Vec::new());
        let e = a.check_exposure(exposed, false).unwrap_err();
        assert!(
            e.to_string().contains("pamrc keys add") && e.to_string().contains("--insecure-no-auth"),
            "{e}"
        );
        a.check_exposure(loopback, false).unwrap();
        assert_eq!(a.mode(), AuthMode::SingleUser);
        assert!(a.warning().is_none());
        let p = authenticate(&a, &headers(&[(CLIENT_HEADER, "alice")])).unwrap();
        assert_eq!((p.name(), p.role(), p.via()), ("alice", Role::Admin, Via::SingleUser));
        assert!(!p.overrides_owners() && p.sees_everything());
        assert_eq!(authenticate(&a, &HeaderMap::new()).unwrap().name(), ANONYMOUS);

        let dir = tempfile::tempdir().unwrap();
        let insecure = auth(dir.path(), AuthOptions { insecure_no_auth: true }, Vec::new());
        insecure.check_exposure(exposed, false).unwrap();
        assert_eq!(insecure.mode(), AuthMode::Insecure);
        assert!(insecure.warning().is_some_and(|w| w.contains("INSECURE")));
        assert_eq!(authenticate(&insecure, &HeaderMap::new()).unwrap().via(), Via::Insecure);
    }

    #[test]
    fn with_keys_every_call_needs_one_and_headers_name_nobody() {
        let dir = tempfile::tempdir().unwrap();
        let mut s = Store::open(dir.path()).unwrap();
        let (_, key) = keys::create_key(&mut s, "lab-a", Role::Operator, None).unwrap();
        let a = auth(dir.path(), AuthOptions::default(), s.keys().unwrap());
        a.check_exposure("0.0.0.0:1".parse().unwrap(), true).unwrap();
        assert_eq!(a.mode(), AuthMode::Keys);
        assert!(a.tls());
        let none = authenticate(&a, &headers(&[(CLIENT_HEADER, "root")])).unwrap_err();
        assert_eq!(none.code(), crate::base::error::ErrorCode::Unauthenticated);
        assert!(none.message().contains("pamrc keys add"), "{none}");
        let bearer = format!("Bearer {key}");
        let p = authenticate(&a, &headers(&[(AUTHORIZATION, &bearer), (CLIENT_HEADER, "root")])).unwrap();
        assert_eq!((p.name(), p.role(), p.via()), ("lab-a", Role::Operator, Via::Key));
        let basic = authenticate(&a, &headers(&[(AUTHORIZATION, "Basic abc")])).unwrap_err();
        assert!(basic.message().contains("Bearer"), "{basic}");
    }
}
