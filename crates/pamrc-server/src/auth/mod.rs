//! Who is calling, and what they may do.
//!
//! Identity comes from a credential, never from what a client says about itself: an API key
//! sent as `authorization: Bearer pamrc_<id>_<secret>` metadata. One tower layer
//! ([`layer::AuthLayer`]) resolves it once per call into a [`Principal`] in the request's
//! extensions, checks the method's minimum [`Role`] ([`rules::RULES`]) and records every
//! mutating call in the audit log; handlers read the principal ([`principal`]), never a
//! header.
//!
//! # Modes
//!
//! - **keys** (a key was ever created in the state store): every call but health and
//!   reflection needs a live key.
//! - **single-user** (no key, loopback listen address): every local caller is an admin, as
//!   before keys existed; `x-pamrc-client` is the caller's display name, and commands on
//!   sessions and grants still belong to the name that made them (so two local scripts do
//!   not trample each other by accident; this is not security, and says so).
//! - **insecure** (no key, another address, `--insecure-no-auth`): the same as
//!   single-user, with a warning at start and in every `WhoAmI`. Without the flag such a
//!   server refuses to start ([`Auth::check_exposure`]).
//!
//! # Layout
//!
//! - [`keys`]: the key format (generate, parse, hash) and the in-memory [`keys::KeyCache`].
//! - [`rules`]: the table of every RPC with its minimum role and scope.
//! - [`layer`]: the tower layer, the audit of each call, the response guard that ends a
//!   stream whose key is revoked or expires.

pub mod keys;
pub mod layer;
pub mod rules;

use std::net::SocketAddr;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::Duration;

use http::HeaderMap;
use tokio_util::sync::CancellationToken;
use tonic::{Request, Status};

use crate::error::{ApiError, ApiResult};
use crate::store::keys::KeyRecord;
use crate::store::{StoreError, StoreHandle};
use keys::KeyCache;
pub use layer::{AuditNote, AuthLayer};

/// Metadata entry of the credential.
pub const AUTHORIZATION: &str = "authorization";
/// Metadata entry with a caller's display name (single-user mode: also its owner name).
pub const CLIENT_HEADER: &str = "x-pamrc-client";
/// Name of an unnamed local caller.
pub const ANONYMOUS: &str = "anonymous";
/// How often the server looks for keys changed by another process (`pamrc keys` beside a
/// running server): a revocation there ends the key's streams within this plus a step.
pub const KEY_POLL: Duration = Duration::from_millis(250);
/// How often the keys' last use is written to the store (it is kept in memory between).
pub const LAST_USED_FLUSH: Duration = Duration::from_secs(10);
/// Trailing metadata of a PERMISSION_DENIED for a role: the role needed.
pub const ROLE_NEEDED_HEADER: &str = "pamrc-role-needed";
/// Trailing metadata of a PERMISSION_DENIED for a role: the role held.
pub const ROLE_HELD_HEADER: &str = "pamrc-role-held";

/// What a principal may do (Bluesky's vocabulary); each role includes the ones below it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub enum Role {
    /// List, watch, stream, get, describe, export, analyse recordings.
    Observer,
    /// Also its own sessions, grants and readouts.
    Operator,
    /// Also anyone's sessions and grants, keys, the audit log.
    Admin,
}

/// Scopes, named as Bluesky's HTTP server names them. Each RPC needs one
/// ([`rules::RULES`]); each role holds a set ([`Role::scopes`]).
pub mod scope {
    /// Rigs, their status and samples.
    pub const READ_RIGS: &str = "read:rigs";
    /// Sessions, their info and steps.
    pub const READ_SESSIONS: &str = "read:sessions";
    /// Readout documents (one's own, or shared).
    pub const READ_READOUTS: &str = "read:readouts";
    /// Recordings (one's own, or shared) and their analysis.
    pub const READ_RECORDINGS: &str = "read:recordings";
    /// Who am I.
    pub const READ_STATUS: &str = "read:status";
    /// The experiment queue: its items, rigs and changes.
    pub const READ_QUEUE: &str = "read:queue";
    /// Submit protocols to the queue, cancel one's items.
    pub const WRITE_QUEUE: &str = "write:queue:edit";
    /// Reorder the queue, pause and resume rigs, cancel anyone's item.
    pub const ADMIN_QUEUE: &str = "admin:queue:control";
    /// Acquire, renew, release, reset, step, load a rig.
    pub const WRITE_RIGS: &str = "write:rigs:control";
    /// Create, run, steer, stop, delete one's sessions; put readouts.
    pub const WRITE_SESSIONS: &str = "write:sessions:edit";
    /// Share one's recordings and readouts.
    pub const WRITE_VISIBILITY: &str = "write:results:share";
    /// Act on anyone's session or grant.
    pub const ADMIN_TAKEOVER: &str = "admin:sessions:takeover";
    /// Create, list, revoke API keys.
    pub const ADMIN_KEYS: &str = "admin:apikeys";
    /// Read the audit log.
    pub const ADMIN_AUDIT: &str = "admin:audit:read";
}

const OBSERVER_SCOPES: &[&str] = &[
    scope::READ_STATUS,
    scope::READ_QUEUE,
    scope::READ_RIGS,
    scope::READ_SESSIONS,
    scope::READ_READOUTS,
    scope::READ_RECORDINGS,
];
const OPERATOR_SCOPES: &[&str] = &[
    scope::READ_STATUS,
    scope::READ_QUEUE,
    scope::WRITE_QUEUE,
    scope::READ_RIGS,
    scope::READ_SESSIONS,
    scope::READ_READOUTS,
    scope::READ_RECORDINGS,
    scope::WRITE_RIGS,
    scope::WRITE_SESSIONS,
    scope::WRITE_VISIBILITY,
];
const ADMIN_SCOPES: &[&str] = &[
    scope::READ_STATUS,
    scope::READ_QUEUE,
    scope::WRITE_QUEUE,
    scope::ADMIN_QUEUE,
    scope::READ_RIGS,
    scope::READ_SESSIONS,
    scope::READ_READOUTS,
    scope::READ_RECORDINGS,
    scope::WRITE_RIGS,
    scope::WRITE_SESSIONS,
    scope::WRITE_VISIBILITY,
    scope::ADMIN_TAKEOVER,
    scope::ADMIN_KEYS,
    scope::ADMIN_AUDIT,
];

impl Role {
    /// Every role, lowest first.
    pub const ALL: [Role; 3] = [Role::Observer, Role::Operator, Role::Admin];

    /// `observer`, `operator`, `admin`.
    pub fn as_str(self) -> &'static str {
        match self {
            Role::Observer => "observer",
            Role::Operator => "operator",
            Role::Admin => "admin",
        }
    }

    /// The role named `s` (case-insensitive).
    pub fn parse(s: &str) -> Option<Role> {
        Role::ALL.into_iter().find(|r| r.as_str().eq_ignore_ascii_case(s))
    }

    /// The scopes the role holds.
    pub fn scopes(self) -> &'static [&'static str] {
        match self {
            Role::Observer => OBSERVER_SCOPES,
            Role::Operator => OPERATOR_SCOPES,
            Role::Admin => ADMIN_SCOPES,
        }
    }

    /// Whether the role holds `scope`.
    pub fn has(self, scope: &str) -> bool {
        self.scopes().contains(&scope)
    }

    /// The proto enum value.
    pub fn to_proto(self) -> pamrc_proto::v1::Role {
        match self {
            Role::Observer => pamrc_proto::v1::Role::Observer,
            Role::Operator => pamrc_proto::v1::Role::Operator,
            Role::Admin => pamrc_proto::v1::Role::Admin,
        }
    }

    /// From the proto enum value (UNSPECIFIED and unknown values: none).
    pub fn from_proto(v: i32) -> Option<Role> {
        match pamrc_proto::v1::Role::try_from(v).ok()? {
            pamrc_proto::v1::Role::Observer => Some(Role::Observer),
            pamrc_proto::v1::Role::Operator => Some(Role::Operator),
            pamrc_proto::v1::Role::Admin => Some(Role::Admin),
            pamrc_proto::v1::Role::Unspecified => None,
        }
    }
}

impl std::fmt::Display for Role {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.as_str())
    }
}

/// How the server authenticates, now.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum AuthMode {
    /// API keys.
    Keys,
    /// No keys, loopback: every local caller is an admin.
    SingleUser,
    /// No keys, exposed, `--insecure-no-auth`: every caller is an admin.
    Insecure,
}

impl AuthMode {
    /// The proto enum value.
    pub fn to_proto(self) -> pamrc_proto::v1::AuthMode {
        match self {
            AuthMode::Keys => pamrc_proto::v1::AuthMode::Keys,
            AuthMode::SingleUser => pamrc_proto::v1::AuthMode::SingleUser,
            AuthMode::Insecure => pamrc_proto::v1::AuthMode::Insecure,
        }
    }
}

/// How a principal was established.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Via {
    /// An API key.
    Key,
    /// A local caller of a single-user server (named by `x-pamrc-client`).
    SingleUser,
    /// A caller of a server run with `--insecure-no-auth` (named by `x-pamrc-client`).
    Insecure,
}

/// The caller of a request, as the auth layer established it.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Principal {
    name: String,
    role: Role,
    key_id: Option<String>,
    expires_unix_s: Option<i64>,
    via: Via,
}

impl Principal {
    /// The principal of an API key.
    pub fn of_key(k: &KeyRecord) -> Self {
        Self {
            name: k.name.clone(),
            role: k.role,
            key_id: Some(k.id.clone()),
            expires_unix_s: k.expires_unix_s,
            via: Via::Key,
        }
    }

    /// A caller without a credential (single-user or insecure mode): an admin named `name`.
    pub fn local(name: &str, via: Via) -> Self {
        Self {
            name: name.to_string(),
            role: Role::Admin,
            key_id: None,
            expires_unix_s: None,
            via,
        }
    }

    /// A stable id of the principal (its name: the owner of its sessions, grants and
    /// results, the key of per-caller limits).
    pub fn id(&self) -> &str {
        &self.name
    }

    /// Its name.
    pub fn name(&self) -> &str {
        &self.name
    }

    /// Its role.
    pub fn role(&self) -> Role {
        self.role
    }

    /// The key it called with.
    pub fn key_id(&self) -> Option<&str> {
        self.key_id.as_deref()
    }

    /// When its key expires, Unix s.
    pub fn expires_unix_s(&self) -> Option<i64> {
        self.expires_unix_s
    }

    /// How it was established.
    pub fn via(&self) -> Via {
        self.via
    }

    /// Whether it may act on sessions and grants of others (an admin with a key; callers of
    /// a keyless server are told apart by name only, so none overrides another).
    pub fn overrides_owners(&self) -> bool {
        self.via == Via::Key && self.role.has(scope::ADMIN_TAKEOVER)
    }

    /// Whether it sees every recording and readout, shared or not (admins, and every
    /// caller of a keyless server, as before keys existed).
    pub fn sees_everything(&self) -> bool {
        self.role == Role::Admin
    }

    /// `` `alice` (key ab12cd34, operator) ``.
    pub fn describe(&self) -> String {
        match &self.key_id {
            Some(k) => format!("`{}` (key {k}, {})", self.name, self.role),
            None => format!("`{}` (no key, {})", self.name, self.role),
        }
    }
}

/// The principal of a request (put there by [`AuthLayer`]).
pub fn principal<T>(req: &Request<T>) -> Result<Arc<Principal>, Status> {
    req.extensions()
        .get::<Arc<Principal>>()
        .cloned()
        .ok_or_else(|| Status::internal("the request has no principal: the auth layer is not installed"))
}

/// What an unauthenticated caller is told.
pub fn how_to_get_a_key() -> &'static str {
    "get a key from an admin of this server (`pamrc keys add NAME --role observer|operator|admin --data-dir DIR` on the server, or Admin.CreateKey) and send it as `authorization: Bearer <key>` (Rust ClientConfig::api_key, Python Client(api_key=...), the CLI's --api-key, or PAMRC_API_KEY for all three)"
}

/// Options of authentication.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct AuthOptions {
    /// Serve a non-loopback address without keys (every caller an admin).
    pub insecure_no_auth: bool,
}

/// Authentication of one server: the key cache, the mode and the store they come from.
pub struct Auth {
    cache: Arc<KeyCache>,
    store: StoreHandle,
    options: AuthOptions,
    loopback: AtomicBool,
    http_loopback: AtomicBool,
    tls: AtomicBool,
}

impl std::fmt::Debug for Auth {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Auth")
            .field("mode", &self.mode())
            .finish_non_exhaustive()
    }
}

impl From<StoreError> for ApiError {
    fn from(e: StoreError) -> Self {
        match e {
            StoreError::Invalid(m) => ApiError::InvalidArgument(m),
            StoreError::NotFound(m) => ApiError::NotFound(m),
            StoreError::Closed => {
                ApiError::Unavailable("the state store is closed: the server is shutting down".into())
            }
            other => ApiError::Internal(other.to_string()),
        }
    }
}

impl Auth {
    /// Loads the keys of `store` (blocking: call off the executor).
    pub fn load(store: StoreHandle, keys: Vec<KeyRecord>, options: AuthOptions) -> Arc<Self> {
        let cache = Arc::new(KeyCache::new());
        cache.replace(keys);
        Arc::new(Self {
            cache,
            store,
            options,
            loopback: AtomicBool::new(true),
            http_loopback: AtomicBool::new(true),
            tls: AtomicBool::new(false),
        })
    }

    /// The key cache.
    pub fn cache(&self) -> &Arc<KeyCache> {
        &self.cache
    }

    /// The state store.
    pub fn store(&self) -> &StoreHandle {
        &self.store
    }

    /// The mode now (keys from the moment the first key exists).
    pub fn mode(&self) -> AuthMode {
        if self.cache.any_keys() {
            AuthMode::Keys
        } else if self.loopback.load(Ordering::Relaxed) && self.http_loopback.load(Ordering::Relaxed) {
            AuthMode::SingleUser
        } else {
            AuthMode::Insecure
        }
    }

    /// Whether the listener speaks TLS.
    pub fn tls(&self) -> bool {
        self.tls.load(Ordering::Relaxed)
    }

    /// Checks that the server may listen on `addr` (a non-loopback address needs keys or
    /// `--insecure-no-auth`), and remembers it for the mode.
    pub fn check_exposure(&self, addr: SocketAddr, tls: bool) -> ApiResult<()> {
        self.loopback.store(addr.ip().is_loopback(), Ordering::Relaxed);
        self.tls.store(tls, Ordering::Relaxed);
        self.refuse_exposed_without_keys(addr)
    }

    /// The same check for the dashboard's HTTP address (`pamrc serve --http`): an exposed
    /// dashboard without keys would let anyone who reaches it steer the rigs, so it counts
    /// for the mode like the gRPC address.
    pub fn check_http_exposure(&self, addr: SocketAddr) -> ApiResult<()> {
        self.http_loopback.store(addr.ip().is_loopback(), Ordering::Relaxed);
        self.refuse_exposed_without_keys(addr)
    }

    fn refuse_exposed_without_keys(&self, addr: SocketAddr) -> ApiResult<()> {
        if !addr.ip().is_loopback() && !self.cache.any_keys() {
            if self.options.insecure_no_auth {
                tracing::warn!(
                    "INSECURE: serving {addr} without authentication (--insecure-no-auth): anyone who reaches this address is an admin; create keys with `pamrc keys add NAME --role ROLE`"
                );
            } else {
                return Err(ApiError::FailedPrecondition(format!(
                    "refusing to serve {addr} without API keys: anyone who reaches it could command the rigs. Create a key first (`pamrc keys add NAME --role admin --data-dir DIR`, with the server's data directory), listen on a loopback address (127.0.0.1) for single-user mode, or pass --insecure-no-auth to serve it open anyway"
                )));
            }
        }
        Ok(())
    }

    /// The warning a caller should see, if any.
    pub fn warning(&self) -> Option<&'static str> {
        match self.mode() {
            AuthMode::Insecure => Some(
                "INSECURE: this server runs with --insecure-no-auth on a non-loopback address: every caller is an admin and identities are self-declared; create API keys (`pamrc keys add`) and restart without the flag",
            ),
            AuthMode::SingleUser => None,
            AuthMode::Keys => None,
        }
    }

    /// Resolves the caller of a request with `headers`.
    pub fn authenticate(&self, headers: &HeaderMap) -> Result<Arc<Principal>, Status> {
        match self.mode() {
            AuthMode::Keys => {
                let Some(value) = headers.get(AUTHORIZATION) else {
                    return Err(Status::unauthenticated(format!(
                        "this server requires an API key and the call carried none: {}",
                        how_to_get_a_key()
                    )));
                };
                let text = value.to_str().map_err(|_| {
                    Status::unauthenticated(format!(
                        "the authorization metadata is not ASCII text: {}",
                        how_to_get_a_key()
                    ))
                })?;
                let key = text
                    .strip_prefix("Bearer ")
                    .or_else(|| text.strip_prefix("bearer "))
                    .ok_or_else(|| {
                        Status::unauthenticated(format!(
                            "the authorization metadata must be `Bearer <key>`: {}",
                            how_to_get_a_key()
                        ))
                    })?;
                self.cache
                    .check(key.trim(), crate::store::unix_now_s())
                    .map_err(|refusal| Status::unauthenticated(refusal.to_string()))
            }
            mode => {
                let name = match headers.get(CLIENT_HEADER) {
                    None => ANONYMOUS,
                    Some(v) => {
                        let s = v
                            .to_str()
                            .map_err(|_| Status::invalid_argument(format!("{CLIENT_HEADER} must be ASCII text")))?;
                        if s.is_empty() || s.len() > 128 {
                            return Err(Status::invalid_argument(format!(
                                "{CLIENT_HEADER} must be 1 to 128 characters"
                            )));
                        }
                        s
                    }
                };
                let via = if mode == AuthMode::SingleUser {
                    Via::SingleUser
                } else {
                    Via::Insecure
                };
                Ok(Arc::new(Principal::local(name, via)))
            }
        }
    }

    /// Reloads the keys from the store now.
    pub async fn reload(&self) -> ApiResult<()> {
        let keys = self.store.call(|s| s.keys()).await?;
        self.cache.replace(keys);
        Ok(())
    }

    /// Creates a key for `name` with `role`, valid for `expires_in` (none: forever);
    /// returns its record and the secret (shown once).
    pub async fn create_key(
        &self,
        name: &str,
        role: Role,
        expires_in: Option<Duration>,
    ) -> ApiResult<(KeyRecord, String)> {
        let name = name.to_string();
        let made = self
            .store
            .call(move |s| keys::create_key(s, &name, role, expires_in))
            .await?;
        self.reload().await?;
        Ok(made)
    }

    /// Revokes the key with id `which`, or every live key of principal `which`.
    pub async fn revoke(&self, which: &str) -> ApiResult<Vec<KeyRecord>> {
        let which = which.to_string();
        let revoked = self
            .store
            .call(move |s| s.revoke_keys(&which, crate::store::unix_now_s()))
            .await?;
        self.reload().await?;
        Ok(revoked)
    }

    /// Every key (with its last use as seen in memory).
    pub async fn keys(&self) -> ApiResult<Vec<KeyRecord>> {
        self.flush_last_used().await;
        Ok(self.store.call(|s| s.keys()).await?)
    }

    async fn flush_last_used(&self) {
        let uses = self.cache.take_uses();
        if !uses.is_empty() {
            if let Err(e) = self.store.call(move |s| s.touch_keys(&uses)).await {
                tracing::warn!("recording the keys' last use failed: {e}");
            }
        }
    }

    /// Keeps the cache in step with the store until `stop`: picks up keys written by
    /// another process (every [`KEY_POLL`]) and writes the keys' last use (every
    /// [`LAST_USED_FLUSH`]).
    pub fn spawn_refresh(self: &Arc<Self>, stop: CancellationToken) {
        let auth = self.clone();
        tokio::spawn(async move {
            let mut seen = auth.store.call(|s| s.data_version()).await.ok();
            let mut poll = tokio::time::interval(KEY_POLL);
            poll.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Delay);
            let mut flush = tokio::time::interval(LAST_USED_FLUSH);
            flush.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Delay);
            loop {
                tokio::select! {
                    () = stop.cancelled() => break,
                    _ = poll.tick() => {
                        let now = auth.store.call(|s| s.data_version()).await.ok();
                        if now.is_some() && now != seen {
                            seen = now;
                            if let Err(e) = auth.reload().await {
                                tracing::warn!("reloading the keys failed: {e}");
                            }
                        }
                    }
                    _ = flush.tick() => auth.flush_last_used().await,
                }
            }
            auth.flush_last_used().await;
        });
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::store::Store;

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
        let p = a.authenticate(&headers(&[(CLIENT_HEADER, "alice")])).unwrap();
        assert_eq!((p.name(), p.role(), p.via()), ("alice", Role::Admin, Via::SingleUser));
        assert!(!p.overrides_owners() && p.sees_everything());
        assert_eq!(a.authenticate(&HeaderMap::new()).unwrap().name(), ANONYMOUS);

        let dir = tempfile::tempdir().unwrap();
        let insecure = auth(dir.path(), AuthOptions { insecure_no_auth: true }, Vec::new());
        insecure.check_exposure(exposed, false).unwrap();
        assert_eq!(insecure.mode(), AuthMode::Insecure);
        assert!(insecure.warning().is_some_and(|w| w.contains("INSECURE")));
        assert_eq!(insecure.authenticate(&HeaderMap::new()).unwrap().via(), Via::Insecure);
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
        let none = a.authenticate(&headers(&[(CLIENT_HEADER, "root")])).unwrap_err();
        assert_eq!(none.code(), tonic::Code::Unauthenticated);
        assert!(none.message().contains("pamrc keys add"), "{}", none.message());
        let bearer = format!("Bearer {key}");
        let p = a
            .authenticate(&headers(&[(AUTHORIZATION, &bearer), (CLIENT_HEADER, "root")]))
            .unwrap();
        assert_eq!((p.name(), p.role(), p.via()), ("lab-a", Role::Operator, Via::Key));
        let basic = a.authenticate(&headers(&[(AUTHORIZATION, "Basic abc")])).unwrap_err();
        assert!(basic.message().contains("Bearer"), "{}", basic.message());
    }
}
