//! The control timing of a session: per step, the control latency (the last sample of step
//! n arriving in its zenoh callback → the last command of step n+1 put) and the spread of
//! the step start times its rigs report, in HDR histograms; and of the steps the rigs
//! flagged late, those of the server's making (its latency for that step exceeded half the
//! command window τ/L, or was not measured) — the others were lost outside the server, to a
//! rig's clock that published late or to the network, which the rigs log.
//!
//! The session's thread writes, readers (GetSession, `/metrics`) compute quantiles, and
//! neither can hold the other up: the thread appends to a fixed local buffer (no allocation,
//! no lock) and hands it over every [`FLUSH_EVERY`] steps with `try_lock`, keeping it for
//! the next step when a reader holds the histograms. The `hdrhistogram` crate (the Rust port
//! maintained by the HdrHistogram project) was chosen over a hand-made log-bucket array:
//! its histograms are preallocated for a fixed range, record without allocating and give
//! quantiles with a bounded relative error (3 significant digits here), which is what a
//! p99.9 needs.

use std::sync::{Arc, Mutex, PoisonError, TryLockError};
use std::time::Instant;

use hdrhistogram::Histogram;
use pamrc_proto::v1;
use pamrc_rig::{RemoteRig, Rig};

/// Highest latency or spread a histogram holds, ns (10 s; longer values count as 10 s).
const MAX_NS: u64 = 10_000_000_000;
/// Significant digits of the histograms (relative error 0.1 %).
const SIGNIFICANT_DIGITS: u8 = 3;
/// Steps between hand-overs of the local buffer to the shared histograms.
pub const FLUSH_EVERY: usize = 64;
/// Steps the local buffer holds while readers keep the histograms locked; past it the thread
/// waits for the lock (a reader holds it for microseconds, so this takes ~1000 refusals).
const LOCAL_CAPACITY: usize = 1024;

#[derive(Debug)]
struct Histograms {
    latency_ns: Histogram<u64>,
    spread_ns: Histogram<u64>,
    late_steps: u64,
    late_steps_server: u64,
}

fn histogram() -> Histogram<u64> {
    // The bounds are constants within what the crate accepts.
    #[allow(clippy::expect_used, reason = "constant, valid bounds")]
    Histogram::new_with_bounds(1, MAX_NS, SIGNIFICANT_DIGITS).expect("valid histogram bounds")
}

/// What readers of a session's timing hold.
#[derive(Debug, Clone)]
pub struct ControlStats(Arc<Mutex<Histograms>>);

impl ControlStats {
    /// The summary now; `None` before the first measured step.
    pub fn summary(&self) -> Option<v1::ControlTiming> {
        let h = self.0.lock().unwrap_or_else(PoisonError::into_inner);
        if h.latency_ns.is_empty() && h.spread_ns.is_empty() {
            return None;
        }
        let s = |ns: u64| ns as f64 * 1e-9;
        let lat = &h.latency_ns;
        let spread = &h.spread_ns;
        Some(v1::ControlTiming {
            steps: lat.len(),
            latency_p50_s: s(lat.value_at_quantile(0.5)),
            latency_p99_s: s(lat.value_at_quantile(0.99)),
            latency_p999_s: s(lat.value_at_quantile(0.999)),
            latency_max_s: s(lat.max()),
            start_spread_p50_s: s(spread.value_at_quantile(0.5)),
            start_spread_p99_s: s(spread.value_at_quantile(0.99)),
            start_spread_max_s: s(spread.max()),
            late_steps: h.late_steps,
            late_steps_server: h.late_steps_server,
        })
    }
}

/// The session thread's side: measures each step and records it without allocating.
#[derive(Debug)]
pub struct StepTimer {
    shared: Arc<Mutex<Histograms>>,
    latency_ns: [u64; LOCAL_CAPACITY],
    latencies: usize,
    spread_ns: [u64; LOCAL_CAPACITY],
    spreads: usize,
    late_steps: u64,
    late_steps_server: u64,
    /// The last arrival of the previous step's samples, while steps follow each other.
    prev_arrival: Option<Instant>,
}

impl StepTimer {
    /// A timer and the handle its readers use.
    pub fn new() -> (Box<Self>, ControlStats) {
        let shared = Arc::new(Mutex::new(Histograms {
            latency_ns: histogram(),
            spread_ns: histogram(),
            late_steps: 0,
            late_steps_server: 0,
        }));
        // Boxed: 16 KiB of buffers, kept off the stack and moved once.
        let timer = Box::new(Self {
            shared: shared.clone(),
            latency_ns: [0; LOCAL_CAPACITY],
            latencies: 0,
            spread_ns: [0; LOCAL_CAPACITY],
            spreads: 0,
            late_steps: 0,
            late_steps_server: 0,
            prev_arrival: None,
        });
        (timer, ControlStats(shared))
    }

    /// The session stops stepping (idle, training, a failed step): the next step's latency
    /// is not measured against this one.
    pub fn gap(&mut self) {
        self.prev_arrival = None;
    }

    /// After a step over `rigs` that `late` of them flagged late: records the latency of
    /// this step's commands (from the previous step's last arrival) and the spread of this
    /// step's start times.
    pub fn after_step(&mut self, rigs: &[RemoteRig], late: u64) {
        let mut put: Option<Instant> = None;
        let mut arrival: Option<Instant> = None;
        let (mut first_ns, mut last_ns, mut stamped) = (u64::MAX, 0u64, 0usize);
        for rig in rigs {
            put = put.max(rig.last_put_at());
            if let Some(t) = rig.last_timing() {
                arrival = arrival.max(Some(t.arrived_at));
                if t.start_unix_ns != 0 {
                    first_ns = first_ns.min(t.start_unix_ns);
                    last_ns = last_ns.max(t.start_unix_ns);
                    stamped += 1;
                }
            }
        }
        let mut latency_ns = None;
        if let (Some(prev), Some(put)) = (self.prev_arrival, put) {
            if let Some(d) = put.checked_duration_since(prev) {
                let ns = u64::try_from(d.as_nanos()).unwrap_or(u64::MAX);
                self.push_latency(ns);
                latency_ns = Some(ns);
            }
        }
        if late > 0 {
            // Half the narrowest command window τ/L of the rigs, read only for a late step.
            let half_window_ns = rigs
                .iter()
                .map(|r| {
                    let info = r.info();
                    info.tau_s / info.subsamples.max(1) as f64 / 2.0 * 1e9
                })
                .fold(f64::INFINITY, f64::min);
            self.late_steps_server += of_the_servers_making(late, latency_ns, half_window_ns);
        }
        if stamped == rigs.len() && stamped > 0 {
            self.push_spread(last_ns - first_ns);
        }
        self.late_steps += late;
        self.prev_arrival = arrival;
        if self.latencies.max(self.spreads) >= FLUSH_EVERY {
            self.flush(false);
        }
    }

    fn push_latency(&mut self, ns: u64) {
        if self.latencies == LOCAL_CAPACITY {
            self.flush(true);
        }
        self.latency_ns[self.latencies] = ns;
        self.latencies += 1;
    }

    fn push_spread(&mut self, ns: u64) {
        if self.spreads == LOCAL_CAPACITY {
            self.flush(true);
        }
        self.spread_ns[self.spreads] = ns;
        self.spreads += 1;
    }

    /// Hands the local buffer to the shared histograms; unless `wait`, only if no reader
    /// holds them now.
    fn flush(&mut self, wait: bool) {
        let mut h = match self.shared.try_lock() {
            Ok(h) => h,
            Err(TryLockError::Poisoned(p)) => p.into_inner(),
            Err(TryLockError::WouldBlock) if !wait => return,
            Err(TryLockError::WouldBlock) => self.shared.lock().unwrap_or_else(PoisonError::into_inner),
        };
        for &ns in &self.latency_ns[..self.latencies] {
            h.latency_ns.saturating_record(ns.clamp(1, MAX_NS));
        }
        for &ns in &self.spread_ns[..self.spreads] {
            h.spread_ns.saturating_record(ns.clamp(1, MAX_NS));
        }
        h.late_steps += std::mem::take(&mut self.late_steps);
        h.late_steps_server += std::mem::take(&mut self.late_steps_server);
        self.latencies = 0;
        self.spreads = 0;
    }

    /// Hands over whatever is buffered (between phases and when the session ends).
    pub fn flush_now(&mut self) {
        self.flush(true);
    }
}

/// Of `late` rig-steps flagged late, those of the server's making: all of them unless the
/// server put the step's commands within half the command window (`half_window_ns`) of the
/// previous step's last sample — then the command had half the window left for the network,
/// and the step was lost outside the server. Unmeasured latency counts against the server.
fn of_the_servers_making(late: u64, latency_ns: Option<u64>, half_window_ns: f64) -> u64 {
    if latency_ns.is_some_and(|ns| ns as f64 <= half_window_ns) {
        0
    } else {
        late
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn late_steps_are_the_servers_unless_it_answered_within_half_the_window() {
        // τ = 0.1 s, L = 5: the window is 20 ms, half of it 10 ms.
        let half = 10e6;
        assert_eq!(of_the_servers_making(2, Some(900_000), half), 0);
        assert_eq!(of_the_servers_making(2, Some(10_000_000), half), 0);
        assert_eq!(of_the_servers_making(2, Some(10_000_001), half), 2);
        assert_eq!(of_the_servers_making(1, None, half), 1);
        assert_eq!(of_the_servers_making(0, Some(50_000_000), half), 0);
    }

    #[test]
    fn quantiles_of_recorded_values_within_the_histogram_precision() {
        let (mut t, stats) = StepTimer::new();
        assert!(stats.summary().is_none());
        for i in 1..=1000u64 {
            t.push_latency(i * 1_000);
            t.push_spread(i * 10);
        }
        t.late_steps = 3;
        t.flush_now();
        let s = stats.summary().unwrap();
        assert_eq!((s.steps, s.late_steps), (1000, 3));
        // 3 significant digits: 0.1 % relative error.
        assert!((s.latency_p50_s - 500e-6).abs() <= 1e-6, "{}", s.latency_p50_s);
        assert!((s.latency_p99_s - 990e-6).abs() <= 1e-6, "{}", s.latency_p99_s);
        assert!((s.latency_p999_s - 999e-6).abs() <= 1e-6, "{}", s.latency_p999_s);
        assert!((s.latency_max_s - 1000e-6).abs() <= 1e-6, "{}", s.latency_max_s);
        assert!((s.start_spread_max_s - 10e-6).abs() <= 1e-8, "{}", s.start_spread_max_s);
    }

    #[test]
    fn a_reader_holding_the_lock_defers_the_flush_without_losing_values() {
        let (mut t, stats) = StepTimer::new();
        let held = stats.0.lock().unwrap();
        for _ in 0..FLUSH_EVERY + 5 {
            t.push_latency(2_000);
        }
        t.flush(false);
        assert_eq!(t.latencies, FLUSH_EVERY + 5, "kept for later");
        drop(held);
        t.flush(false);
        assert_eq!(stats.summary().unwrap().steps, (FLUSH_EVERY + 5) as u64);
    }
}
