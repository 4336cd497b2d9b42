//! Streams beyond plain forwarding: the rate limit of `max_rate_hz`
//! ([`Decimator`]) and `Sessions.StreamSteps` from a recorded step ([`replay_then_live`]):
//! the recorded steps first, then the live ones, without a gap or a duplicate.
//!
//! How the replay joins the live stream: it subscribes to the session's steps *before* it
//! reads the recording and keeps the newest live steps in a ring ([`REPLAY_LIVE_BUFFER`])
//! while it reads, so every step from then on is either in the ring or (if the reader fell
//! further behind) on disk by the time it is needed; it sends each step `n` exactly once, in
//! order, taking it from whichever holds it, and waits for the recorder (which flushes at
//! least every second) when neither does yet.

use std::collections::VecDeque;
use std::sync::Arc;
use std::time::{Duration, Instant};

use tokio::sync::{broadcast, mpsc};
use tokio_util::sync::CancellationToken;
use tonic::Status;

use crate::base::error::{ApiError, ApiResult};
use crate::edge::grpc::status_of;
use crate::edge::metrics::Metrics;
use crate::state::recording::{RecordingStore, ReplayCursor};
use pamrc_proto::v1;

/// How long a replay waits for the recording to hold steps it needs (the recorder flushes
/// at least every second) before it ends the stream with UNAVAILABLE.
pub const REPLAY_WAIT: Duration = Duration::from_secs(10);
/// Pause before the recording is read again for steps the live stream no longer holds.
pub const REPLAY_POLL: Duration = Duration::from_millis(100);
/// Live steps a replaying stream keeps while it reads the recording: 3 s of a session at
/// 20,000 steps/s, more than the recorder's flush interval (1 s), so the replay always
/// meets the live steps. The events are shared with every other stream (an `Arc` each).
pub const REPLAY_LIVE_BUFFER: usize = 65_536;

/// The least time between two events for `max_rate_hz` (absent or 0: no limit).
pub fn min_interval(max_rate_hz: Option<f64>) -> ApiResult<Option<Duration>> {
    match max_rate_hz {
        None => Ok(None),
        Some(0.0) => Ok(None),
        Some(r) if r.is_finite() && r > 0.0 => Ok(Duration::try_from_secs_f64(1.0 / r).ok()),
        Some(r) => Err(ApiError::InvalidArgument(format!(
            "max_rate_hz must be a finite number of events per second > 0 (or 0 for no limit), got {r}"
        ))),
    }
}

/// Lets through at most one event per interval, counting the others.
#[derive(Debug, Clone, Default)]
pub struct Decimator {
    min: Option<Duration>,
    last: Option<Instant>,
    left_out: u64,
}

impl Decimator {
    /// A decimator passing at most one event per `min` (`None`: every event).
    pub fn new(min: Option<Duration>) -> Self {
        Self {
            min,
            last: None,
            left_out: 0,
        }
    }

    /// Whether the event arriving now goes out; if so, with the number left out before it.
    pub fn admit(&mut self) -> Option<u64> {
        let Some(min) = self.min else { return Some(0) };
        let now = Instant::now();
        if self.last.is_some_and(|t| now.duration_since(t) < min) {
            self.left_out += 1;
            return None;
        }
        self.last = Some(now);
        Some(std::mem::take(&mut self.left_out))
    }
}

/// What a replayed or live step carries for this stream.
#[derive(Debug, Clone, Copy)]
pub struct StepFields {
    /// Keep x_n.
    pub include_state: bool,
    /// Keep the raw samples (live steps only: recordings do not keep all their fields).
    pub include_samples: bool,
}

impl StepFields {
    fn live(&self, e: &v1::StepEvent) -> v1::StepEvent {
        let mut e = e.clone();
        if !self.include_state {
            e.state.clear();
        }
        if !self.include_samples {
            e.samples.clear();
        }
        e.skipped = 0;
        e
    }
}

/// Sends `item` unless the server shuts down first; false when the stream is over. While
/// the client's buffer is full, the live steps go on into the ring (a slow reader must not
/// make the ring miss the live steps it is to join, or it never catches up with a fast
/// session).
async fn send(
    tx: &mpsc::Sender<Result<v1::StepEvent, Status>>,
    item: v1::StepEvent,
    stop: &CancellationToken,
    live: &mut LiveRing,
) -> bool {
    loop {
        tokio::select! {
            biased;
            () = stop.cancelled() => return false,
            permit = tx.reserve() => {
                return match permit {
                    Ok(p) => {
                        p.send(Ok(item));
                        true
                    }
                    Err(_) => false,
                };
            }
            e = live.recv(), if !live.closed => {
                if let Some(e) = e {
                    live.push(e);
                }
            }
        }
    }
}

/// The live steps a replay holds while it reads the recording.
struct LiveRing {
    rx: broadcast::Receiver<Arc<v1::StepEvent>>,
    ring: VecDeque<Arc<v1::StepEvent>>,
    /// The session has ended: no live step will come.
    closed: bool,
}

impl LiveRing {
    fn push(&mut self, e: Arc<v1::StepEvent>) {
        if self.ring.len() == REPLAY_LIVE_BUFFER {
            self.ring.pop_front();
        }
        self.ring.push_back(e);
    }

    /// Takes in every live step buffered now.
    fn drain(&mut self) {
        while !self.closed {
            match self.rx.try_recv() {
                Ok(e) => self.push(e),
                // Missed steps are read from the recording.
                Err(broadcast::error::TryRecvError::Lagged(_)) => {}
                Err(broadcast::error::TryRecvError::Empty) => return,
                Err(broadcast::error::TryRecvError::Closed) => self.closed = true,
            }
        }
    }

    /// Waits for the next live step (None once the session has ended).
    async fn recv(&mut self) -> Option<Arc<v1::StepEvent>> {
        loop {
            if self.closed {
                return None;
            }
            match self.rx.recv().await {
                Ok(e) => return Some(e),
                Err(broadcast::error::RecvError::Lagged(_)) => {}
                Err(broadcast::error::RecvError::Closed) => self.closed = true,
            }
        }
    }
}

/// Streams the steps `n >= from` of a session recorded as `recording_id`: those already on
/// disk from the recording, then the live ones from `live` (subscribed before this call),
/// each exactly once and in order. `steps_taken` is how many steps the session had taken
/// when `live` subscribed (a lower bound will do): steps below it are read from the
/// recording even when the session is idle and no live step will come. Ends when the session ends and its recording is read to
/// the end, when the client leaves, or at shutdown (UNAVAILABLE).
#[allow(clippy::too_many_arguments)]
pub fn replay_then_live(
    store: RecordingStore,
    recording_id: String,
    from: u64,
    steps_taken: u64,
    fields: StepFields,
    live: broadcast::Receiver<Arc<v1::StepEvent>>,
    tx: mpsc::Sender<Result<v1::StepEvent, Status>>,
    shutdown: CancellationToken,
    metrics: Arc<Metrics>,
) {
    tokio::spawn(async move {
        let _open = metrics.open_stream("StreamSteps");
        let mut live = LiveRing {
            rx: live,
            ring: VecDeque::new(),
            closed: false,
        };
        let mut next = from;
        let mut cursor = ReplayCursor::default();
        let mut stalled_since: Option<Instant> = None;
        loop {
            let before = next;
            // 1. What the recording holds from `next` on, read while the live steps are
            //    kept in the ring.
            let (s, id, c) = (store.clone(), recording_id.clone(), cursor.clone());
            let mut read = tokio::task::spawn_blocking(move || {
                let mut c = c;
                s.replay(&id, next, fields.include_state, &mut c).map(|r| (r, c))
            });
            let read = loop {
                tokio::select! {
                    r = &mut read => break r,
                    e = live.recv(), if !live.closed => if let Some(e) = e { live.push(e) },
                    () = shutdown.cancelled() => return farewell(&tx, &shutdown).await,
                }
            };
            let replayed = match read {
                Ok(Ok((r, c))) => {
                    cursor = c;
                    r
                }
                Ok(Err(e)) => {
                    let _ = tx.send(Err(e.into())).await;
                    return;
                }
                Err(e) => {
                    let _ = tx
                        .send(Err(status_of(ApiError::Internal(format!(
                            "reading the recording failed: {e}"
                        )))))
                        .await;
                    return;
                }
            };
            for (i, e) in replayed.events.into_iter().enumerate() {
                if e.n < next {
                    continue;
                }
                next = e.n + 1;
                if !send(&tx, e, &shutdown, &mut live).await {
                    return farewell(&tx, &shutdown).await;
                }
                if i % 256 == 0 {
                    live.drain();
                }
            }
            if replayed.finished {
                // The session is over and its recording read to the end.
                return;
            }
            // 2. The live steps from `next` on: the ring's, then new ones, while they follow
            //    on without a gap.
            live.drain();
            let mut gap = false;
            loop {
                let e = match live.ring.pop_front() {
                    Some(e) => e,
                    None if next < steps_taken => {
                        // The session took this step before the stream subscribed (it may
                        // be idle now, with no live step to come): it is the recorder's,
                        // which flushes within a second.
                        gap = true;
                        break;
                    }
                    None => {
                        let e = tokio::select! {
                            e = live.recv() => e,
                            () = shutdown.cancelled() => return farewell(&tx, &shutdown).await,
                        };
                        match e {
                            Some(e) => e,
                            None => break,
                        }
                    }
                };
                if e.n < next {
                    continue;
                }
                if e.n > next {
                    // Steps between are not on disk yet: keep this one and read again.
                    live.ring.push_front(e);
                    gap = true;
                    break;
                }
                next += 1;
                if !send(&tx, fields.live(&e), &shutdown, &mut live).await {
                    return farewell(&tx, &shutdown).await;
                }
                if live.ring.is_empty() {
                    live.drain();
                }
            }
            // 3. Wait for the recorder, within bounds (the session ended, or a gap).
            if next > before || !gap {
                stalled_since = None;
            } else if stalled_since.get_or_insert_with(Instant::now).elapsed() > REPLAY_WAIT {
                let _ = tx
                    .send(Err(Status::unavailable(format!(
                        "step {next} of the session reached neither the live stream nor the recording within {REPLAY_WAIT:?}"
                    ))))
                    .await;
                return;
            }
            let pause = tokio::time::sleep(REPLAY_POLL);
            tokio::pin!(pause);
            loop {
                tokio::select! {
                    () = &mut pause => break,
                    e = live.recv(), if !live.closed => if let Some(e) = e { live.push(e) },
                    () = shutdown.cancelled() => return farewell(&tx, &shutdown).await,
                }
            }
        }
    });
}

/// Ends the stream with UNAVAILABLE at shutdown (within a second; nothing if the client left).
async fn farewell(tx: &mpsc::Sender<Result<v1::StepEvent, Status>>, shutdown: &CancellationToken) {
    if shutdown.is_cancelled() {
        let bye = tx.send(Err(Status::unavailable("the server is shutting down")));
        let _ = tokio::time::timeout(Duration::from_secs(1), bye).await;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn max_rate_is_validated_and_zero_means_no_limit() {
        assert_eq!(min_interval(None).unwrap(), None);
        assert_eq!(min_interval(Some(0.0)).unwrap(), None);
        assert_eq!(min_interval(Some(4.0)).unwrap(), Some(Duration::from_millis(250)));
        for bad in [-1.0, f64::NAN, f64::INFINITY] {
            let e = min_interval(Some(bad)).unwrap_err().to_string();
            assert!(e.contains("max_rate_hz"), "{e}");
        }
    }

    #[test]
    fn a_decimator_counts_what_it_leaves_out() {
        let mut d = Decimator::new(Some(Duration::from_secs(3600)));
        assert_eq!(d.admit(), Some(0));
        assert_eq!(d.admit(), None);
        assert_eq!(d.admit(), None);
        d.last = Some(Instant::now() - Duration::from_secs(3601));
        assert_eq!(d.admit(), Some(2));
        let mut all = Decimator::new(None);
        assert!((0..10).all(|_| all.admit() == Some(0)));
    }
}
