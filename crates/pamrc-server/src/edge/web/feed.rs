//! Shared feeds: while at least one page watches a session (or a rig), one task reads its
//! broadcast channel every [`FRAME_INTERVAL`] without blocking it (`try_recv`: no waiter is
//! registered, so the session's `send` wakes nobody), decimates the steps of that interval
//! to a few dozen points and serializes the frame once for every client. The feed ends
//! when its last client leaves or its source ends.

use std::collections::{BTreeMap, VecDeque};
use std::sync::{Arc, Mutex, PoisonError, Weak};

use serde::Serialize;
use tokio::sync::broadcast::{self, error::TryRecvError};
use tokio_util::sync::CancellationToken;

use super::limits::{
    FEED_BUFFER_FRAMES, FRAME_INTERVAL, HISTORY_FRAMES, RIG_STEPS_PER_FRAME, SESSION_POINTS_PER_FRAME,
};
use crate::base::error::ApiResult;
use crate::domain::rigs::{RigHub, TimedSamples};
use crate::domain::sessions::SessionHub;
use crate::edge::metrics::Metrics;
use pamrc_proto::v1;

/// One frame: the steps `first_n..=last_n` of a source (every one accounted for, a few of
/// them as points), serialized once.
#[derive(Debug)]
pub struct Frame {
    /// First step covered.
    pub first_n: u64,
    /// Last step covered.
    pub last_n: u64,
    /// The frame's JSON.
    pub json: String,
    /// The source has ended: no frame follows.
    pub end: bool,
}

/// A running feed; dropping the last handle stops its task.
#[derive(Debug)]
pub struct Feed {
    tx: broadcast::Sender<Arc<Frame>>,
    history: Mutex<VecDeque<Arc<Frame>>>,
    stop: CancellationToken,
}

impl Drop for Feed {
    fn drop(&mut self) {
        self.stop.cancel();
    }
}

impl Feed {
    /// Frames from now on, and the recent ones to start with.
    pub fn subscribe(&self) -> (broadcast::Receiver<Arc<Frame>>, Vec<Arc<Frame>>) {
        let history = self.history.lock().unwrap_or_else(PoisonError::into_inner);
        (self.tx.subscribe(), history.iter().cloned().collect())
    }

    fn publish(&self, frame: Frame) {
        let frame = Arc::new(frame);
        {
            let mut h = self.history.lock().unwrap_or_else(PoisonError::into_inner);
            if h.len() == HISTORY_FRAMES {
                h.pop_front();
            }
            h.push_back(frame.clone());
        }
        // No client between two frames is not an error.
        let _ = self.tx.send(frame);
    }
}

/// The feeds being watched, by session and by rig.
#[derive(Debug, Default)]
pub struct Feeds {
    sessions: Mutex<BTreeMap<String, Weak<Feed>>>,
    rigs: Mutex<BTreeMap<String, Weak<Feed>>>,
}

fn new_feed() -> Arc<Feed> {
    Arc::new(Feed {
        tx: broadcast::channel(FEED_BUFFER_FRAMES).0,
        history: Mutex::new(VecDeque::with_capacity(HISTORY_FRAMES)),
        stop: CancellationToken::new(),
    })
}

fn get_or_start(
    map: &Mutex<BTreeMap<String, Weak<Feed>>>,
    id: &str,
    start: impl FnOnce(Weak<Feed>, CancellationToken) -> ApiResult<()>,
) -> ApiResult<Arc<Feed>> {
    let mut map = map.lock().unwrap_or_else(PoisonError::into_inner);
    map.retain(|_, w| w.strong_count() > 0);
    if let Some(f) = map.get(id).and_then(Weak::upgrade) {
        return Ok(f);
    }
    let feed = new_feed();
    start(Arc::downgrade(&feed), feed.stop.clone())?;
    map.insert(id.to_string(), Arc::downgrade(&feed));
    Ok(feed)
}

impl Feeds {
    /// The feed of session `id` (started if nobody watches it yet).
    pub fn session(&self, sessions: &Arc<SessionHub>, id: &str, metrics: &Arc<Metrics>) -> ApiResult<Arc<Feed>> {
        get_or_start(&self.sessions, id, |feed, stop| {
            // A page opened on an idle session shows where it stopped: the feed starts with
            // the session's last steps as its history (frames of SEED_STEPS_PER_FRAME
            // steps), then goes on with the live ones after them.
            let (rx, recent) = sessions.subscribe_with_recent(id)?;
            let seeded = recent.last().map(|e| e.n);
            if let Some(f) = feed.upgrade() {
                for chunk in recent.chunks(SEED_STEPS_PER_FRAME) {
                    if let Some(frame) = steps_frame(chunk, false) {
                        f.publish(frame);
                    }
                }
            }
            tokio::spawn(session_feed(rx, feed, stop, metrics.clone(), seeded));
            Ok(())
        })
    }

    /// The feed of rig `id` (started if nobody watches it yet).
    pub fn rig(&self, rigs: &Arc<RigHub>, id: &str, metrics: &Arc<Metrics>) -> ApiResult<Arc<Feed>> {
        get_or_start(&self.rigs, id, |feed, stop| {
            let rx = rigs.samples(id)?;
            tokio::spawn(rig_feed(rx, feed, stop, metrics.clone()));
            Ok(())
        })
    }
}

/// Indices of at most `max` of `len` items, evenly spread, the last one always among them.
pub fn spread(len: usize, max: usize) -> Vec<usize> {
    if len <= max {
        return (0..len).collect();
    }
    if max == 0 {
        return Vec::new();
    }
    // i * (len - 1) / (max - 1) for i in 0..max: first and last included.
    if max == 1 {
        return vec![len - 1];
    }
    (0..max).map(|i| i * (len - 1) / (max - 1)).collect()
}

/// Drains what is buffered now; `lost` counts steps the feed itself fell behind on.
fn drain<T: Clone>(rx: &mut broadcast::Receiver<T>, lost: &mut u64) -> (Vec<T>, bool) {
    let mut out = Vec::new();
    loop {
        match rx.try_recv() {
            Ok(x) => out.push(x),
            Err(TryRecvError::Lagged(n)) => *lost += n,
            Err(TryRecvError::Empty) => return (out, false),
            Err(TryRecvError::Closed) => return (out, true),
        }
    }
}

/// A session frame.
#[derive(Serialize)]
struct StepsFrame<'a> {
    first_n: u64,
    last_n: u64,
    /// Steps received this interval (the others of first_n..=last_n the feed missed).
    steps: usize,
    /// Server time of the first step, ns since the Unix epoch (for latency).
    t0_ns: u64,
    /// Server time of the last one.
    t1_ns: u64,
    phase: &'a str,
    closed: bool,
    n: Vec<u64>,
    /// Per rig.
    u: Vec<Vec<f64>>,
    load: Vec<Vec<f64>>,
    /// Per output (empty arrays without a readout / target).
    y: Vec<Vec<Option<f64>>>,
    target: Vec<Vec<Option<f64>>>,
    closed_at: Vec<bool>,
    end: bool,
}

fn column<F: Fn(&v1::StepEvent) -> &[f64]>(
    picked: &[&Arc<v1::StepEvent>],
    width: usize,
    f: F,
) -> Vec<Vec<Option<f64>>> {
    (0..width)
        .map(|i| {
            picked
                .iter()
                .map(|e| f(e).get(i).copied().filter(|v| v.is_finite()))
                .collect()
        })
        .collect()
}

fn steps_frame(events: &[Arc<v1::StepEvent>], end: bool) -> Option<Frame> {
    let (first, last) = (events.first()?, events.last()?);
    let picked: Vec<&Arc<v1::StepEvent>> = spread(events.len(), SESSION_POINTS_PER_FRAME)
        .into_iter()
        .map(|i| &events[i])
        .collect();
    let rigs = last.u_mpa.len();
    let outputs = picked
        .iter()
        .map(|e| e.y_hat.len().max(e.target.len()))
        .max()
        .unwrap_or(0);
    let frame = StepsFrame {
        first_n: first.n,
        last_n: last.n,
        steps: events.len(),
        t0_ns: first.server_time_unix_ns,
        t1_ns: last.server_time_unix_ns,
        phase: &last.phase,
        closed: last.closed,
        n: picked.iter().map(|e| e.n).collect(),
        u: (0..rigs)
            .map(|r| {
                picked
                    .iter()
                    .map(|e| e.u_mpa.get(r).copied().unwrap_or(f64::NAN))
                    .collect()
            })
            .collect(),
        load: (0..rigs)
            .map(|r| {
                picked
                    .iter()
                    .map(|e| e.load_n.get(r).copied().unwrap_or(f64::NAN))
                    .collect()
            })
            .collect(),
        y: column(&picked, outputs, |e| &e.y_hat),
        target: column(&picked, outputs, |e| &e.target),
        closed_at: picked.iter().map(|e| e.closed).collect(),
        end,
    };
    Some(Frame {
        first_n: first.n,
        last_n: last.n,
        json: serde_json::to_string(&frame).ok()?,
        end,
    })
}

/// Steps per frame of a feed's first history (a session's recent steps): each frame is
/// drawn whole ([`SESSION_POINTS_PER_FRAME`] points at most), so the recent steps show at
/// full resolution, as many frames as [`HISTORY_FRAMES`] keeps.
const SEED_STEPS_PER_FRAME: usize = SESSION_POINTS_PER_FRAME;

/// Frames of the session's steps after `seeded` (the last step its history already has).
async fn session_feed(
    mut rx: broadcast::Receiver<Arc<v1::StepEvent>>,
    feed: Weak<Feed>,
    stop: CancellationToken,
    metrics: Arc<Metrics>,
    seeded: Option<u64>,
) {
    let mut tick = tokio::time::interval(FRAME_INTERVAL);
    tick.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Delay);
    loop {
        tokio::select! {
            _ = tick.tick() => {}
            () = stop.cancelled() => return,
        }
        let mut lost = 0;
        let (mut events, closed) = drain(&mut rx, &mut lost);
        if let Some(last) = seeded {
            events.retain(|e| e.n > last);
        }
        metrics.skipped("dashboard_feed", lost);
        let Some(feed) = feed.upgrade() else { return };
        if let Some(frame) = steps_frame(&events, closed) {
            feed.publish(frame);
        } else if closed {
            feed.publish(Frame {
                first_n: 0,
                last_n: 0,
                json: r#"{"end":true,"steps":0,"n":[]}"#.into(),
                end: true,
            });
        }
        if closed {
            return;
        }
    }
}

/// One step of a rig, as its page draws it.
#[derive(Serialize)]
struct RigStep {
    seq: u64,
    /// Step start time since the rig's last reset, s.
    t_s: f64,
    applied_pressure_mpa: f64,
    load_n: f64,
    /// L x M, sub-sample major.
    values: Vec<f64>,
    late: bool,
    clamped: bool,
    epoch: u64,
}

#[derive(Serialize)]
struct RigFrame {
    first_n: u64,
    last_n: u64,
    steps: usize,
    t0_ns: u64,
    t1_ns: u64,
    samples: Vec<RigStep>,
    end: bool,
}

fn rig_frame(items: &[Arc<TimedSamples>], end: bool) -> Option<Frame> {
    let (first, last) = (items.first()?, items.last()?);
    let samples = spread(items.len(), RIG_STEPS_PER_FRAME)
        .into_iter()
        .map(|i| {
            let s = &items[i].samples;
            RigStep {
                seq: s.seq,
                t_s: s.t_s,
                applied_pressure_mpa: s.applied_pressure_mpa,
                load_n: s.load_n,
                values: s.values.clone(),
                late: s.late,
                clamped: s.clamped,
                epoch: s.epoch,
            }
        })
        .collect();
    let frame = RigFrame {
        first_n: first.samples.seq,
        last_n: last.samples.seq,
        steps: items.len(),
        t0_ns: first.server_time_unix_ns,
        t1_ns: last.server_time_unix_ns,
        samples,
        end,
    };
    Some(Frame {
        first_n: first.samples.seq,
        last_n: last.samples.seq,
        json: serde_json::to_string(&frame).ok()?,
        end,
    })
}

async fn rig_feed(
    mut rx: broadcast::Receiver<Arc<TimedSamples>>,
    feed: Weak<Feed>,
    stop: CancellationToken,
    metrics: Arc<Metrics>,
) {
    let mut tick = tokio::time::interval(FRAME_INTERVAL);
    tick.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Delay);
    loop {
        tokio::select! {
            _ = tick.tick() => {}
            () = stop.cancelled() => return,
        }
        let mut lost = 0;
        let (items, closed) = drain(&mut rx, &mut lost);
        metrics.skipped("dashboard_feed", lost);
        let Some(feed) = feed.upgrade() else { return };
        if let Some(frame) = rig_frame(&items, closed) {
            feed.publish(frame);
        }
        if closed {
            return;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn spread_keeps_first_and_last_and_at_most_max() {
        assert_eq!(spread(3, 5), vec![0, 1, 2]);
        assert_eq!(spread(11, 3), vec![0, 5, 10]);
        assert_eq!(spread(1000, 50).len(), 50);
        assert_eq!(*spread(1000, 50).last().unwrap(), 999);
        assert_eq!(spread(10, 1), vec![9]);
        assert!(spread(10, 0).is_empty());
    }

    #[test]
    fn a_frame_accounts_for_every_step_and_decimates_the_points() {
        let events: Vec<Arc<v1::StepEvent>> = (100..1100)
            .map(|n| {
                Arc::new(v1::StepEvent {
                    n,
                    u_mpa: vec![0.3],
                    load_n: vec![100.0],
                    y_hat: vec![0.31],
                    closed: true,
                    server_time_unix_ns: n * 1000,
                    ..Default::default()
                })
            })
            .collect();
        let f = steps_frame(&events, false).unwrap();
        assert_eq!((f.first_n, f.last_n), (100, 1099));
        let v: serde_json::Value = serde_json::from_str(&f.json).unwrap();
        assert_eq!(v["steps"], 1000);
        assert_eq!(v["n"].as_array().unwrap().len(), SESSION_POINTS_PER_FRAME);
        assert_eq!(v["t0_ns"], 100_000);
        assert_eq!(v["target"][0].as_array().unwrap()[0], serde_json::Value::Null);
    }
}
