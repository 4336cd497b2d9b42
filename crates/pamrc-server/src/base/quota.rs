//! Per-caller quotas: token buckets of the request rate ([`RateLimiter`]) and counts of
//! what a caller holds at once ([`PerCaller`], e.g. open streams), keyed by the caller's
//! name. Who the caller is, is the edge's to say (`edge::grpc::caller_key`).

use std::collections::HashMap;
use std::sync::{Mutex, PoisonError};
use std::time::{Duration, Instant};

use super::error::ApiError;
use super::limits::{clip, exhausted, Limits};

/// Callers whose token buckets are remembered (idle full buckets are forgotten first).
const MAX_TRACKED_CALLERS: usize = 10_000;

/// A request refused by its caller's rate: RESOURCE_EXHAUSTED with this message, and how
/// long until the next token (the edge sends it as `retry-after-ms`).
#[derive(Debug, Clone, PartialEq)]
pub struct RateRefusal {
    /// What to tell the caller: the limit, its flag, when to retry.
    pub message: String,
    /// Milliseconds until the caller may retry.
    pub retry_after_ms: u64,
}

impl From<RateRefusal> for ApiError {
    fn from(r: RateRefusal) -> Self {
        ApiError::ResourceExhausted(r.message)
    }
}

#[derive(Debug, Clone, Copy)]
struct Bucket {
    tokens: f64,
    at: Instant,
}

/// Token buckets, one per caller, of one kind of request.
#[derive(Debug)]
struct Buckets {
    rate_per_s: f64,
    burst: f64,
    buckets: Mutex<HashMap<String, Bucket>>,
}

impl Buckets {
    fn new(rate_per_s: f64, burst: f64) -> Self {
        Self {
            rate_per_s,
            burst,
            buckets: Mutex::new(HashMap::new()),
        }
    }

    /// Takes a token of `caller` at `now`; `Err(delay)` until one is there.
    fn take(&self, caller: &str, now: Instant) -> Result<(), Duration> {
        let mut buckets = self.buckets.lock().unwrap_or_else(PoisonError::into_inner);
        if buckets.len() >= MAX_TRACKED_CALLERS && !buckets.contains_key(caller) {
            let (rate, burst) = (self.rate_per_s, self.burst);
            buckets.retain(|_, b| b.tokens + rate * now.saturating_duration_since(b.at).as_secs_f64() < burst);
        }
        let b = buckets.entry(caller.to_string()).or_insert(Bucket {
            tokens: self.burst,
            at: now,
        });
        let refill = self.rate_per_s * now.saturating_duration_since(b.at).as_secs_f64();
        b.tokens = (b.tokens + refill).min(self.burst);
        b.at = now;
        if b.tokens >= 1.0 {
            b.tokens -= 1.0;
            Ok(())
        } else {
            Err(Duration::from_secs_f64((1.0 - b.tokens) / self.rate_per_s))
        }
    }

    /// Takes a token of `caller` now, or the refusal naming the limit and when to retry.
    fn admit(&self, caller: &str, what: &str, limit: &str, flags: &str) -> Result<(), RateRefusal> {
        self.take(caller, Instant::now()).map_err(|delay| {
            let retry_after_ms = delay.as_millis().max(1) as u64;
            RateRefusal {
                message: format!(
                    "caller `{}` sent more than {} {what} per second (burst {}): the limit {limit} (pamrc serve {flags}); retry in {retry_after_ms} ms",
                    clip(caller),
                    self.rate_per_s,
                    self.burst,
                ),
                retry_after_ms,
            }
        })
    }
}

/// Token buckets, one per caller: `rate_per_s` tokens a second up to `rate_burst`; a request
/// takes one token or is refused with RESOURCE_EXHAUSTED and the delay until the next token.
/// `Rigs.StepRig` has buckets of its own ([`STEP_RATE_PER_S`]).
#[derive(Debug)]
pub struct RateLimiter {
    requests: Buckets,
    steps: Buckets,
}

impl RateLimiter {
    /// Buckets of `limits`.
    pub fn new(limits: &Limits) -> Self {
        Self {
            requests: Buckets::new(limits.rate_per_s, limits.rate_burst),
            steps: Buckets::new(limits.step_rate_per_s, limits.step_rate_per_s.max(1.0)),
        }
    }

    /// Takes a request token of `caller` at `now`; `Err(delay)` until one is there.
    #[cfg(test)]
    pub fn take(&self, caller: &str, now: Instant) -> Result<(), Duration> {
        self.requests.take(caller, now)
    }

    /// A request of `caller`: a token, or the refusal.
    pub fn admit(&self, caller: &str) -> Result<(), RateRefusal> {
        self.requests
            .admit(caller, "requests", "rate_per_s", "--rate-per-s, --rate-burst")
    }

    /// The same for `Rigs.StepRig`, against the step buckets.
    pub fn admit_step(&self, caller: &str) -> Result<(), RateRefusal> {
        self.steps
            .admit(caller, "rig steps (StepRig)", "step_rate_per_s", "--step-rate-per-s")
    }
}

/// Counts of something held per caller (open streams), bounded by a limit; a [`Held`] gives
/// its slot back when dropped.
#[derive(Debug)]
pub struct PerCaller {
    name: &'static str,
    limit: usize,
    counts: std::sync::Arc<Mutex<HashMap<String, usize>>>,
}

/// A slot of a [`PerCaller`] count; released on drop.
#[derive(Debug)]
pub struct Held {
    caller: String,
    counts: std::sync::Arc<Mutex<HashMap<String, usize>>>,
}

impl Drop for Held {
    fn drop(&mut self) {
        let mut counts = self.counts.lock().unwrap_or_else(PoisonError::into_inner);
        if let Some(n) = counts.get_mut(&self.caller) {
            *n = n.saturating_sub(1);
            if *n == 0 {
                counts.remove(&self.caller);
            }
        }
    }
}

impl PerCaller {
    /// At most `limit` of limit `name` per caller.
    pub fn new(name: &'static str, limit: usize) -> Self {
        Self {
            name,
            limit,
            counts: Default::default(),
        }
    }

    /// Takes a slot of `caller`, or RESOURCE_EXHAUSTED naming the limit.
    pub fn take(&self, caller: &str, what: &str) -> Result<Held, ApiError> {
        let mut counts = self.counts.lock().unwrap_or_else(PoisonError::into_inner);
        let n = counts.entry(caller.to_string()).or_insert(0);
        if *n >= self.limit {
            return Err(exhausted(
                &format!("{what} of caller `{}`", clip(caller)),
                *n + 1,
                self.name,
                self.limit,
                "close one first",
            ));
        }
        *n += 1;
        Ok(Held {
            caller: caller.to_string(),
            counts: self.counts.clone(),
        })
    }

    /// What `caller` holds now.
    #[cfg(test)]
    pub fn held(&self, caller: &str) -> usize {
        self.counts
            .lock()
            .unwrap_or_else(PoisonError::into_inner)
            .get(caller)
            .copied()
            .unwrap_or(0)
    }
}

/// Failed authentications one peer address may make in a burst (then [`AUTH_FAILURES_PER_S`]).
pub const AUTH_FAILURE_BURST: f64 = 10.0;
/// Failed authentications per second a peer address is allowed after its burst: a person
/// mistyping a key is never held up; a key scan is held to 3,600 tries an hour.
pub const AUTH_FAILURES_PER_S: f64 = 1.0;
/// How often the throttled attempts of one peer are written as one aggregate line.
pub const THROTTLE_REPORT_INTERVAL: Duration = Duration::from_secs(10);

#[derive(Debug, Clone, Copy)]
struct FailureBucket {
    tokens: f64,
    at: Instant,
    /// Throttled attempts not yet reported, and when the last report went out.
    unreported: u64,
    reported: Option<Instant>,
}

/// Failed authentications per peer address (dashboard logins, gRPC calls with a bad key):
/// a token bucket of failures. While a peer's bucket is empty its credentials are not even
/// checked; its attempts are counted and reported as one aggregate per interval instead
/// of one audit row each.
#[derive(Debug)]
pub struct FailureThrottle {
    peers: Mutex<HashMap<String, FailureBucket>>,
}

impl Default for FailureThrottle {
    fn default() -> Self {
        Self {
            peers: Mutex::new(HashMap::new()),
        }
    }
}

impl FailureThrottle {
    fn refill(b: &mut FailureBucket, now: Instant) {
        let dt = now.saturating_duration_since(b.at).as_secs_f64();
        b.tokens = (b.tokens + dt * AUTH_FAILURES_PER_S).min(AUTH_FAILURE_BURST);
        b.at = now;
    }

    /// Whether `peer` may present a credential at `now`; `Err(wait)` while it must wait.
    pub fn admit(&self, peer: &str, now: Instant) -> Result<(), Duration> {
        let mut peers = self.peers.lock().unwrap_or_else(PoisonError::into_inner);
        let Some(b) = peers.get_mut(peer) else {
            return Ok(());
        };
        Self::refill(b, now);
        if b.tokens >= 1.0 {
            Ok(())
        } else {
            Err(Duration::from_secs_f64((1.0 - b.tokens) / AUTH_FAILURES_PER_S))
        }
    }

    /// A failed authentication of `peer` at `now`.
    pub fn failed(&self, peer: &str, now: Instant) {
        let mut peers = self.peers.lock().unwrap_or_else(PoisonError::into_inner);
        if peers.len() >= MAX_TRACKED_CALLERS && !peers.contains_key(peer) {
            peers.retain(|_, b| {
                Self::refill(b, now);
                b.tokens < AUTH_FAILURE_BURST || b.unreported > 0
            });
        }
        let b = peers.entry(peer.to_string()).or_insert(FailureBucket {
            tokens: AUTH_FAILURE_BURST,
            at: now,
            unreported: 0,
            reported: None,
        });
        Self::refill(b, now);
        b.tokens = (b.tokens - 1.0).max(0.0);
    }

    /// Counts a throttled attempt of `peer`; `Some(count)` of those not yet reported when a
    /// report is due (the first at once, then at most one per [`THROTTLE_REPORT_INTERVAL`]).
    pub fn throttled(&self, peer: &str, now: Instant) -> Option<u64> {
        let mut peers = self.peers.lock().unwrap_or_else(PoisonError::into_inner);
        let b = peers.get_mut(peer)?;
        b.unreported += 1;
        let due = b
            .reported
            .is_none_or(|at| now.saturating_duration_since(at) >= THROTTLE_REPORT_INTERVAL);
        due.then(|| {
            b.reported = Some(now);
            std::mem::take(&mut b.unreported)
        })
    }

    /// What a throttled peer is told.
    pub fn message(wait: Duration) -> String {
        format!(
            "too many failed authentications from your address ({AUTH_FAILURE_BURST} in a burst, then {AUTH_FAILURES_PER_S} per second): retry in {:.1} s with a valid key",
            wait.as_secs_f64().max(0.1)
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_bucket_refills_at_its_rate_and_says_when() {
        let l = RateLimiter::new(&Limits {
            rate_per_s: 10.0,
            rate_burst: 3.0,
            ..Limits::default()
        });
        let t0 = Instant::now();
        for _ in 0..3 {
            l.take("a", t0).unwrap();
        }
        let wait = l.take("a", t0).unwrap_err();
        assert!((wait.as_secs_f64() - 0.1).abs() < 1e-9, "{wait:?}");
        l.take("b", t0).unwrap();
        l.take("a", t0 + Duration::from_millis(100)).unwrap();
        assert!(l.take("a", t0 + Duration::from_millis(100)).is_err());
    }

    #[test]
    fn per_caller_slots_come_back_on_drop() {
        let p = PerCaller::new("max_streams_per_caller", 2);
        let a = p.take("x", "open streams").unwrap();
        let _b = p.take("x", "open streams").unwrap();
        let e = p.take("x", "open streams").unwrap_err().to_string();
        assert!(
            e.contains("max_streams_per_caller = 2") && e.contains("--max-streams-per-caller"),
            "{e}"
        );
        drop(a);
        assert!(p.take("x", "open streams").is_ok());
        assert_eq!(p.held("y"), 0);
    }

    #[test]
    fn failed_authentications_are_throttled_per_peer_and_reported_in_aggregate() {
        let t = FailureThrottle::default();
        let t0 = Instant::now();
        for _ in 0..10 {
            assert!(t.admit("10.0.0.1", t0).is_ok());
            t.failed("10.0.0.1", t0);
        }
        let wait = t.admit("10.0.0.1", t0).unwrap_err();
        assert!(
            wait > Duration::from_millis(900) && wait <= Duration::from_secs(1),
            "{wait:?}"
        );
        // Another peer is not held up.
        assert!(t.admit("10.0.0.2", t0).is_ok());
        // The first throttled attempt is reported, the next ones only after the interval.
        assert_eq!(t.throttled("10.0.0.1", t0), Some(1));
        assert_eq!(t.throttled("10.0.0.1", t0), None);
        assert_eq!(t.throttled("10.0.0.1", t0 + Duration::from_millis(10)), None);
        assert_eq!(t.throttled("10.0.0.1", t0 + THROTTLE_REPORT_INTERVAL), Some(3));
        // A second later, one more try.
        assert!(t.admit("10.0.0.1", t0 + Duration::from_secs(1)).is_ok());
        assert!(FailureThrottle::message(wait).contains("retry in"));
    }
}
