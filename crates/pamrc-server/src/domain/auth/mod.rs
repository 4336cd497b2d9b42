//! Who is calling, and what they may do.
//!
//! Identity comes from a credential, never from what a client says about itself: an API key
//! sent as `authorization: Bearer pamrc_<id>_<secret>` metadata. The gRPC edge's auth layer
//! and the dashboard's login resolve it with [`Auth::check_key`] (from the in-memory
//! [`keys::KeyCache`]) into a [`Principal`]; the use cases take that principal, never a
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
//!
//! The table of every RPC with its minimum role, the tower layer and the stream guard of a
//! revoked key are the gRPC edge's (`edge::grpc::rules`, `edge::grpc::auth_layer`).

pub mod keys;

use std::net::SocketAddr;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::Duration;

use tokio_util::sync::CancellationToken;

use crate::base::clock::unix_now_s;
use crate::base::error::{ApiError, ApiResult};
use crate::base::model::{AuthMode, Principal, Role, Via};
use crate::state::store::keys::KeyRecord;
use crate::state::store::StoreHandle;
use keys::KeyCache;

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

    /// The principal of API key `key` (keys mode), or UNAUTHENTICATED saying why not.
    pub fn check_key(&self, key: &str) -> ApiResult<Arc<Principal>> {
        self.cache
            .check(key.trim(), unix_now_s())
            .map_err(|refusal| ApiError::Unauthenticated(refusal.to_string()))
    }

    /// UNAUTHENTICATED for a call without a key to a server with keys.
    pub fn missing_key(&self) -> ApiError {
        ApiError::Unauthenticated(format!(
            "this server requires an API key and the call carried none: {}",
            how_to_get_a_key()
        ))
    }

    /// The principal of a local caller named `name` (single-user or insecure mode: an
    /// admin, told apart from other local callers by name only).
    pub fn local(&self, name: &str) -> Arc<Principal> {
        let via = if self.mode() == AuthMode::SingleUser {
            Via::SingleUser
        } else {
            Via::Insecure
        };
        Arc::new(Principal::local(name, via))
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
        let revoked = self.store.call(move |s| s.revoke_keys(&which, unix_now_s())).await?;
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
