//! The wall clock, in the units the server stores and sends: the one place that reads
//! `SystemTime` (a clock set before 1970 reads as 0).

use std::time::{SystemTime, UNIX_EPOCH};

fn since_epoch() -> std::time::Duration {
    SystemTime::now().duration_since(UNIX_EPOCH).unwrap_or_default()
}

/// Seconds since the Unix epoch, now (the state store's times).
pub fn unix_now_s() -> i64 {
    since_epoch().as_secs() as i64
}

/// Milliseconds since the Unix epoch, now (the audit log, queue transitions, SSE frames).
pub fn unix_now_ms() -> i64 {
    since_epoch().as_millis() as i64
}

/// Nanoseconds since the Unix epoch, now (step and sample timestamps on the wire).
pub fn unix_now_ns() -> u64 {
    since_epoch().as_nanos() as u64
}

/// Seconds since the Unix epoch with their fraction, now (recording manifests).
pub fn unix_now_secs_f64() -> f64 {
    since_epoch().as_secs_f64()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_units_agree() {
        let (s, ms, ns, f) = (unix_now_s(), unix_now_ms(), unix_now_ns(), unix_now_secs_f64());
        assert!(s > 1_600_000_000, "{s}");
        assert!((ms / 1000 - s).abs() <= 1 && ((ns / 1_000_000_000) as i64 - s).abs() <= 1);
        assert!((f - s as f64).abs() <= 1.0);
    }
}
