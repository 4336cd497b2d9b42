//! API keys: `pamrc_<id>_<secret>`, where `id` is 8 random base62 characters (public: it
//! finds the key's row) and `secret` is 32 random bytes (256 bits from the OS) in base62.
//! The store keeps only the SHA-256 of the whole key; a presented key is looked up by its
//! id and its hash compared in constant time.
//!
//! [`KeyCache`] serves every check from memory (no database read per call); it is
//! replaced whole when the keys change, and every change bumps a watch channel that open
//! streams wait on (a revoked key's streams end at once).

use std::collections::HashMap;
use std::sync::atomic::{AtomicI64, Ordering};
use std::sync::{Arc, PoisonError, RwLock};
use std::time::Duration;

use ring::digest;
use ring::rand::{SecureRandom, SystemRandom};
use subtle::ConstantTimeEq;
use thiserror::Error;
use tokio::sync::watch;

use super::how_to_get_a_key;
use crate::base::clock::unix_now_s;
use crate::base::model::{Principal, Role};
use crate::state::store::keys::KeyRecord;
use crate::state::store::{Store, StoreError, StoreResult};

/// Every key starts with this.
pub const KEY_PREFIX: &str = "pamrc_";
/// Characters of a key's id.
pub const ID_LEN: usize = 8;
/// Random bytes of a key's secret (256 bits).
pub const SECRET_BYTES: usize = 32;
/// Base62 digits of a 32-byte secret: ceil(256 / log2(62)).
pub const SECRET_LEN: usize = 43;
/// Longest principal name.
pub const MAX_NAME_LEN: usize = 64;
/// How many ids are drawn before giving up on a free one (62^8 ids: never reached).
const ID_ATTEMPTS: usize = 8;

const BASE62: &[u8; 62] = b"0123456789ABCDEFGHIJKLMNOPQRSTUVWXYZabcdefghijklmnopqrstuvwxyz";

/// `bytes` (big-endian) in base62, left-padded with `0` to `width` digits.
pub fn base62(bytes: &[u8], width: usize) -> String {
    let mut n: Vec<u8> = bytes.to_vec();
    let mut digits = Vec::new();
    while n.iter().any(|b| *b != 0) {
        let mut rem = 0u32;
        for b in n.iter_mut() {
            let cur = (rem << 8) | u32::from(*b);
            *b = (cur / 62) as u8;
            rem = cur % 62;
        }
        digits.push(BASE62[rem as usize]);
    }
    while digits.len() < width {
        digits.push(b'0');
    }
    digits.reverse();
    String::from_utf8(digits).unwrap_or_default()
}

fn random(n: usize) -> StoreResult<Vec<u8>> {
    let mut buf = vec![0u8; n];
    SystemRandom::new()
        .fill(&mut buf)
        .map_err(|_| StoreError::Invalid("the operating system's random source failed".into()))?;
    Ok(buf)
}

/// A fresh id: 8 base62 characters, uniform (rejection of bytes >= 248).
fn new_id() -> StoreResult<String> {
    let mut id = String::with_capacity(ID_LEN);
    while id.len() < ID_LEN {
        for b in random(ID_LEN * 2)? {
            if b < 248 && id.len() < ID_LEN {
                id.push(BASE62[usize::from(b % 62)] as char);
            }
        }
    }
    Ok(id)
}

/// SHA-256 of a whole key.
pub fn hash(key: &str) -> [u8; 32] {
    let d = digest::digest(&digest::SHA256, key.as_bytes());
    let mut out = [0u8; 32];
    out.copy_from_slice(d.as_ref());
    out
}

/// The id of a well-formed key.
pub fn parse(key: &str) -> Option<&str> {
    let rest = key.strip_prefix(KEY_PREFIX)?;
    let (id, secret) = rest.split_once('_')?;
    let ok = |s: &str| s.bytes().all(|b| b.is_ascii_alphanumeric());
    (id.len() == ID_LEN && secret.len() == SECRET_LEN && ok(id) && ok(secret)).then_some(id)
}

/// Checks a principal name: 1 to [`MAX_NAME_LEN`] of `A-Z a-z 0-9 . _ @ -`.
/// A name begins with a letter or digit: the audit log writes `-` for a call without a key,
/// and a principal called `-` (or `.`, `@x`) could not be told from it but by its key id.
pub fn check_name(name: &str) -> StoreResult<()> {
    let ok = name.len() <= MAX_NAME_LEN
        && name.as_bytes().first().is_some_and(u8::is_ascii_alphanumeric)
        && name.bytes().all(|b| b.is_ascii_alphanumeric() || b"._@-".contains(&b));
    if ok {
        Ok(())
    } else {
        Err(StoreError::Invalid(format!(
            "`{name}` is not a principal name: use 1 to {MAX_NAME_LEN} of the characters A-Z a-z 0-9 . _ @ -, beginning with a letter or digit (the audit log writes `-` for calls without a key)"
        )))
    }
}

/// Creates a key for `name` with `role`, valid for `expires_in` (none: forever): draws the
/// secret, stores its hash, and returns the record and the key (the only time it exists
/// outside the caller's hands).
pub fn create_key(
    store: &mut Store,
    name: &str,
    role: Role,
    expires_in: Option<Duration>,
) -> StoreResult<(KeyRecord, String)> {
    check_name(name)?;
    let now = unix_now_s();
    let expires_unix_s = match expires_in {
        None => None,
        Some(d) if d.is_zero() => {
            return Err(StoreError::Invalid("a key's lifetime must be longer than 0 s".into()));
        }
        Some(d) => Some(now.saturating_add(i64::try_from(d.as_secs().max(1)).unwrap_or(i64::MAX))),
    };
    for _ in 0..ID_ATTEMPTS {
        let id = new_id()?;
        let secret = base62(&random(SECRET_BYTES)?, SECRET_LEN);
        let key = format!("{KEY_PREFIX}{id}_{secret}");
        let record = KeyRecord {
            id,
            name: name.to_string(),
            role,
            hash: hash(&key),
            created_unix_s: now,
            expires_unix_s,
            last_used_unix_s: None,
            revoked_unix_s: None,
        };
        match store.insert_key(&record) {
            Ok(()) => return Ok((record, key)),
            Err(StoreError::Invalid(_)) => continue,
            Err(e) => return Err(e),
        }
    }
    Err(StoreError::Invalid("no free key id after several draws".into()))
}

/// Why a key was refused (the message says how to get a key).
#[derive(Debug, Error, Clone, PartialEq, Eq)]
#[non_exhaustive]
pub enum KeyRefusal {
    /// Not of the form `pamrc_<id>_<secret>`.
    #[error("the API key is malformed (a key looks like pamrc_<8 characters>_<43 characters>): {hint}", hint = how_to_get_a_key())]
    Malformed,
    /// No key with this id and secret.
    #[error("API key pamrc_{id}_… is not known to this server: {hint}", hint = how_to_get_a_key())]
    Unknown {
        /// The id presented.
        id: String,
    },
    /// Revoked.
    #[error("API key {id} of `{name}` was revoked at {at}: {hint}", hint = how_to_get_a_key())]
    Revoked {
        /// Key id.
        id: String,
        /// Its principal.
        name: String,
        /// When (RFC 3339).
        at: String,
    },
    /// Past its expiry.
    #[error("API key {id} of `{name}` expired at {at}: {hint}", hint = how_to_get_a_key())]
    Expired {
        /// Key id.
        id: String,
        /// Its principal.
        name: String,
        /// When (RFC 3339).
        at: String,
    },
}

/// Unix seconds as RFC 3339 (UTC).
pub fn rfc3339(unix_s: i64) -> String {
    let t = std::time::UNIX_EPOCH + Duration::from_secs(u64::try_from(unix_s).unwrap_or(0));
    humantime::format_rfc3339_seconds(t).to_string()
}

struct Cached {
    record: KeyRecord,
    principal: Arc<Principal>,
    used_unix_s: AtomicI64,
    flushed_unix_s: AtomicI64,
}

#[derive(Default)]
struct Keys {
    by_id: HashMap<String, Arc<Cached>>,
    any: bool,
}

/// The keys, in memory.
pub struct KeyCache {
    keys: RwLock<Keys>,
    generation: watch::Sender<u64>,
}

impl Default for KeyCache {
    fn default() -> Self {
        Self::new()
    }
}

impl KeyCache {
    /// An empty cache.
    pub fn new() -> Self {
        Self {
            keys: RwLock::new(Keys::default()),
            generation: watch::channel(0).0,
        }
    }

    /// Replaces every key (keeping the last uses seen in memory) and tells the watchers.
    pub fn replace(&self, records: Vec<KeyRecord>) {
        let mut keys = self.keys.write().unwrap_or_else(PoisonError::into_inner);
        let mut by_id = HashMap::with_capacity(records.len());
        for r in records {
            let used = keys
                .by_id
                .get(&r.id)
                .map_or(0, |c| c.used_unix_s.load(Ordering::Relaxed))
                .max(r.last_used_unix_s.unwrap_or(0));
            let flushed = r.last_used_unix_s.unwrap_or(0);
            by_id.insert(
                r.id.clone(),
                Arc::new(Cached {
                    principal: Arc::new(r.principal()),
                    record: r,
                    used_unix_s: AtomicI64::new(used),
                    flushed_unix_s: AtomicI64::new(flushed),
                }),
            );
        }
        keys.any = !by_id.is_empty();
        keys.by_id = by_id;
        drop(keys);
        self.generation.send_modify(|g| *g += 1);
    }

    /// Whether any key exists (revoked ones too).
    pub fn any_keys(&self) -> bool {
        self.keys.read().unwrap_or_else(PoisonError::into_inner).any
    }

    /// The principal of `key` at `now_unix_s`.
    pub fn check(&self, key: &str, now_unix_s: i64) -> Result<Arc<Principal>, KeyRefusal> {
        let id = parse(key).ok_or(KeyRefusal::Malformed)?;
        let cached = self
            .keys
            .read()
            .unwrap_or_else(PoisonError::into_inner)
            .by_id
            .get(id)
            .cloned();
        let presented = hash(key);
        // Compare even when the id is unknown, so that timing does not tell ids apart.
        let stored = cached.as_ref().map_or([0u8; 32], |c| c.record.hash);
        let matches: bool = presented.ct_eq(&stored).into();
        let Some(c) = cached.filter(|_| matches) else {
            return Err(KeyRefusal::Unknown { id: id.to_string() });
        };
        Self::live(&c.record, now_unix_s)?;
        c.used_unix_s.fetch_max(now_unix_s, Ordering::Relaxed);
        Ok(c.principal.clone())
    }

    fn live(r: &KeyRecord, now_unix_s: i64) -> Result<(), KeyRefusal> {
        if let Some(at) = r.revoked_unix_s {
            return Err(KeyRefusal::Revoked {
                id: r.id.clone(),
                name: r.name.clone(),
                at: rfc3339(at),
            });
        }
        match r.expires_unix_s {
            Some(at) if now_unix_s >= at => Err(KeyRefusal::Expired {
                id: r.id.clone(),
                name: r.name.clone(),
                at: rfc3339(at),
            }),
            _ => Ok(()),
        }
    }

    /// Whether key `id` still authenticates at `now_unix_s` (a removed key does not);
    /// if so, when it expires (Unix s).
    pub fn still_live(&self, id: &str, now_unix_s: i64) -> Result<Option<i64>, KeyRefusal> {
        let keys = self.keys.read().unwrap_or_else(PoisonError::into_inner);
        match keys.by_id.get(id) {
            Some(c) => Self::live(&c.record, now_unix_s).map(|()| c.record.expires_unix_s),
            None => Err(KeyRefusal::Unknown { id: id.to_string() }),
        }
    }

    /// Changes of the keys (the value counts them).
    pub fn subscribe(&self) -> watch::Receiver<u64> {
        self.generation.subscribe()
    }

    /// The uses not yet written to the store: (key id, Unix s).
    pub fn take_uses(&self) -> Vec<(String, i64)> {
        let keys = self.keys.read().unwrap_or_else(PoisonError::into_inner);
        keys.by_id
            .values()
            .filter_map(|c| {
                let used = c.used_unix_s.load(Ordering::Relaxed);
                let before = c.flushed_unix_s.swap(used, Ordering::Relaxed);
                (used > before).then(|| (c.record.id.clone(), used))
            })
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn base62_of_known_values() {
        assert_eq!(base62(&[0], 1), "0");
        assert_eq!(base62(&[61], 1), "z");
        assert_eq!(base62(&[62], 1), "10");
        assert_eq!(base62(&[0xff; 32], 0).len(), SECRET_LEN, "2^256 - 1 needs 43 digits");
        assert_eq!(base62(&[1, 0], 3), "048", "256 = 4 * 62 + 8");
    }

    #[test]
    fn a_created_key_checks_and_only_its_hash_is_stored() {
        let dir = tempfile::tempdir().unwrap();
        let mut s = Store::open(dir.path()).unwrap();
        let (rec, key) = create_key(&mut s, "alice", Role::Operator, None).unwrap();
        assert_eq!(parse(&key), Some(rec.id.as_str()));
        assert_eq!(key.len(), KEY_PREFIX.len() + ID_LEN + 1 + SECRET_LEN);
        assert_eq!(rec.hash, hash(&key));
        let cache = KeyCache::new();
        cache.replace(s.keys().unwrap());
        let p = cache.check(&key, unix_now_s()).unwrap();
        assert_eq!(
            (p.name(), p.role(), p.key_id()),
            ("alice", Role::Operator, Some(rec.id.as_str()))
        );
        // a wrong secret with the right id, an unknown id, garbage
        let mut wrong = key.clone();
        wrong.pop();
        wrong.push(if key.ends_with('0') { '1' } else { '0' });
        assert!(matches!(cache.check(&wrong, 0), Err(KeyRefusal::Unknown { .. })));
        assert!(matches!(
            cache.check(&key.replace(&rec.id, "zzzzzzzz"), 0),
            Err(KeyRefusal::Unknown { .. })
        ));
        assert_eq!(cache.check("hello", 0), Err(KeyRefusal::Malformed));
        assert!(check_name("a b").is_err() && check_name("").is_err() && check_name("lab-a@host.x").is_ok());
        // What the audit log writes for a call without a key is nobody's name.
        for name in ["-", ".", "@lab", "-x", "_"] {
            let e = check_name(name).unwrap_err().to_string();
            assert!(e.contains("beginning with a letter or digit"), "{name}: {e}");
        }
        assert!(check_name("7lab").is_ok());
    }

    #[test]
    fn expired_and_revoked_keys_are_refused_and_watchers_are_told() {
        let dir = tempfile::tempdir().unwrap();
        let mut s = Store::open(dir.path()).unwrap();
        let (rec, key) = create_key(&mut s, "bob", Role::Observer, Some(Duration::from_secs(60))).unwrap();
        let cache = KeyCache::new();
        cache.replace(s.keys().unwrap());
        let now = unix_now_s();
        assert!(cache.check(&key, now).is_ok());
        assert!(matches!(cache.check(&key, now + 61), Err(KeyRefusal::Expired { .. })));
        let rx = cache.subscribe();
        s.revoke_keys("bob", now).unwrap();
        cache.replace(s.keys().unwrap());
        assert!(rx.has_changed().unwrap());
        let e = cache.check(&key, now).unwrap_err();
        assert!(matches!(e, KeyRefusal::Revoked { .. }), "{e}");
        assert!(e.to_string().contains("pamrc keys add"), "{e}");
        assert!(cache.still_live(&rec.id, now).is_err());
        assert!(cache.any_keys());
    }
}
