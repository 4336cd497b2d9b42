//! The control lease of one rig: who may command it, until when. Pure logic over an
//! explicit clock (`Instant` passed in), so every rule is unit-tested without a network.
//!
//! Rules: one holder at a time; a lease expires `ttl` after it was granted or last renewed;
//! acquiring a held, unexpired lease is refused (even for the same holder name with another
//! lease id: two controllers can never hold one lease); renew and release need the lease id.

use std::time::{Duration, Instant};

/// Shortest lease a rig grants, ms.
pub const MIN_TTL_MS: u32 = 100;
/// Longest lease a rig grants, ms.
pub const MAX_TTL_MS: u32 = 60_000;
/// Lease a controller asks for when it does not say, ms.
pub const DEFAULT_TTL_MS: u32 = 5_000;

/// The current lease.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Lease {
    /// Id to put in every command.
    pub id: u64,
    /// Who holds it.
    pub holder: String,
    /// When it lapses unless renewed.
    pub expires: Instant,
    /// Granted time to live, ms.
    pub ttl_ms: u32,
}

/// Why a lease request was refused.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[non_exhaustive]
pub enum LeaseRefusal {
    /// Someone else holds the lease.
    #[error("lease held by {holder} for another {remaining_ms} ms")]
    Held {
        /// Current holder.
        holder: String,
        /// Time left on their lease, ms.
        remaining_ms: u32,
    },
    /// The lease id is not the current one (expired, released, or never granted).
    #[error("lease {0} is not the current lease (expired, released or never granted): acquire a new one")]
    NotCurrent(u64),
    /// The request is malformed.
    #[error("{0}")]
    Invalid(String),
}

/// What changed, for the rig's `status`.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum LeaseChange {
    /// `holder` took the lease.
    Acquired(String),
    /// `holder` gave it back.
    Released(String),
    /// `holder` did not renew lease `.1` in time.
    Expired(String, u64),
}

/// The lease slot of one rig.
#[derive(Debug)]
pub struct LeaseTable {
    current: Option<Lease>,
    nonce: u64,
}

impl Default for LeaseTable {
    fn default() -> Self {
        Self::new()
    }
}

pub(crate) fn bounded_ttl(ttl_ms: u32) -> u32 {
    if ttl_ms == 0 {
        DEFAULT_TTL_MS
    } else {
        ttl_ms.clamp(MIN_TTL_MS, MAX_TTL_MS)
    }
}

fn remaining_ms(lease: &Lease, now: Instant) -> u32 {
    u32::try_from(lease.expires.saturating_duration_since(now).as_millis()).unwrap_or(u32::MAX)
}

impl LeaseTable {
    /// A free lease slot. Lease ids are unpredictable 64-bit tokens (never 0), so a controller
    /// cannot guess another's id; they are not part of any reproducible random stream.
    pub fn new() -> Self {
        Self {
            current: None,
            nonce: rand::random(),
        }
    }

    fn next_id(&mut self) -> u64 {
        loop {
            self.nonce = self.nonce.wrapping_add(0x9e37_79b9_7f4a_7c15);
            let mut z = self.nonce;
            z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
            z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
            let id = z ^ (z >> 31);
            if id != 0 {
                return id;
            }
        }
    }

    /// Drops the lease if it lapsed by `now`; returns the change to report.
    pub fn expire(&mut self, now: Instant) -> Option<LeaseChange> {
        match &self.current {
            Some(l) if l.expires <= now => {
                let change = LeaseChange::Expired(l.holder.clone(), l.id);
                self.current = None;
                Some(change)
            }
            _ => None,
        }
    }

    /// The current, unexpired lease.
    pub fn current(&self, now: Instant) -> Option<&Lease> {
        self.current.as_ref().filter(|l| l.expires > now)
    }

    /// Whether `lease_id` is the current, unexpired lease.
    pub fn is_current(&self, lease_id: u64, now: Instant) -> bool {
        lease_id != 0 && self.current(now).is_some_and(|l| l.id == lease_id)
    }

    /// Takes the lease for `holder` for `ttl_ms` (0 = default, bounded to
    /// [`MIN_TTL_MS`, `MAX_TTL_MS`]). Refused while another lease is current.
    pub fn acquire(
        &mut self,
        holder: &str,
        ttl_ms: u32,
        now: Instant,
    ) -> Result<(Lease, Vec<LeaseChange>), LeaseRefusal> {
        if holder.is_empty() {
            return Err(LeaseRefusal::Invalid(
                "holder is empty: name the controller asking for the lease".to_string(),
            ));
        }
        let mut changes: Vec<LeaseChange> = self.expire(now).into_iter().collect();
        if let Some(l) = &self.current {
            return Err(LeaseRefusal::Held {
                holder: l.holder.clone(),
                remaining_ms: remaining_ms(l, now),
            });
        }
        let ttl_ms = bounded_ttl(ttl_ms);
        let lease = Lease {
            id: self.next_id(),
            holder: holder.to_string(),
            expires: now + Duration::from_millis(u64::from(ttl_ms)),
            ttl_ms,
        };
        self.current = Some(lease.clone());
        changes.push(LeaseChange::Acquired(holder.to_string()));
        Ok((lease, changes))
    }

    /// Extends lease `lease_id` to `ttl_ms` from `now`.
    pub fn renew(&mut self, lease_id: u64, ttl_ms: u32, now: Instant) -> Result<Lease, LeaseRefusal> {
        if !self.is_current(lease_id, now) {
            return Err(LeaseRefusal::NotCurrent(lease_id));
        }
        let ttl_ms = bounded_ttl(ttl_ms);
        let lease = self.current.as_mut().ok_or(LeaseRefusal::NotCurrent(lease_id))?;
        lease.expires = now + Duration::from_millis(u64::from(ttl_ms));
        lease.ttl_ms = ttl_ms;
        Ok(lease.clone())
    }

    /// Gives lease `lease_id` back.
    pub fn release(&mut self, lease_id: u64, now: Instant) -> Result<LeaseChange, LeaseRefusal> {
        if !self.is_current(lease_id, now) {
            return Err(LeaseRefusal::NotCurrent(lease_id));
        }
        let holder = self.current.take().map(|l| l.holder).unwrap_or_default();
        Ok(LeaseChange::Released(holder))
    }

    /// Time left on the current lease, ms (0 if none).
    pub fn remaining_ms(&self, now: Instant) -> u32 {
        self.current(now).map_or(0, |l| remaining_ms(l, now))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn two_controllers_cannot_hold_one_lease() {
        let t0 = Instant::now();
        let mut t = LeaseTable::new();
        let (a, _) = t.acquire("a", 1000, t0).unwrap();
        assert!(matches!(t.acquire("b", 1000, t0), Err(LeaseRefusal::Held { .. })));
        // The same name does not help: the lease is tied to its id, not its holder's name.
        assert!(t.acquire("a", 1000, t0).is_err());
        assert!(t.is_current(a.id, t0));
        assert!(!t.is_current(a.id ^ 1, t0));
        assert!(!t.is_current(0, t0));
    }

    #[test]
    fn a_lease_expires_unless_renewed() {
        let t0 = Instant::now();
        let mut t = LeaseTable::new();
        let (a, _) = t.acquire("a", 200, t0).unwrap();
        let t1 = t0 + Duration::from_millis(150);
        t.renew(a.id, 200, t1).unwrap();
        let t2 = t0 + Duration::from_millis(300);
        assert!(t.is_current(a.id, t2), "renewed at 150 ms for 200 ms");
        let t3 = t0 + Duration::from_millis(351);
        assert!(!t.is_current(a.id, t3));
        assert!(t.renew(a.id, 200, t3).is_err());
        assert_eq!(t.expire(t3), Some(LeaseChange::Expired("a".into(), a.id)));
        let (b, changes) = t.acquire("b", 200, t3).unwrap();
        assert_eq!(changes, vec![LeaseChange::Acquired("b".into())]);
        assert_ne!(a.id, b.id);
    }

    #[test]
    fn release_frees_the_lease_and_needs_its_id() {
        let t0 = Instant::now();
        let mut t = LeaseTable::new();
        let (a, _) = t.acquire("a", 1000, t0).unwrap();
        assert!(t.release(a.id + 1, t0).is_err());
        assert_eq!(t.release(a.id, t0), Ok(LeaseChange::Released("a".into())));
        assert!(t.current(t0).is_none());
        assert!(t.acquire("b", 1000, t0).is_ok());
    }

    #[test]
    fn ttl_is_bounded_and_holder_required() {
        let t0 = Instant::now();
        let mut t = LeaseTable::new();
        assert!(matches!(t.acquire("", 1000, t0), Err(LeaseRefusal::Invalid(_))));
        let (a, _) = t.acquire("a", 1, t0).unwrap();
        assert_eq!(a.ttl_ms, MIN_TTL_MS);
        let a = t.renew(a.id, u32::MAX, t0).unwrap();
        assert_eq!(a.ttl_ms, MAX_TTL_MS);
        let a = t.renew(a.id, 0, t0).unwrap();
        assert_eq!(a.ttl_ms, DEFAULT_TTL_MS);
    }
}
