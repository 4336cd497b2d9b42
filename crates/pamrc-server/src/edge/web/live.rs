//! The live streams of the pages, as server-sent events. Each client has one task and a
//! bounded queue ([`CLIENT_QUEUE`]) that the HTTP response drains; the task never waits on
//! the client: when the queue is full, the frame is dropped and the next frame delivered
//! says how many steps this client missed (`skipped`) and in all (`skipped_total`).
//!
//! Events: `steps` / `samples`
//! (`{"skipped":K,"skipped_total":T,"last_n":N,"sent_unix_ms":S,"frame":{...}}`, with the
//! frame's last step N as the event's id), `info` (the session or rig), `diagram` (the live
//! bifurcation diagram's new windows), `overview`, `end` (the session or rig is gone).
//!
//! A client picks up where it left off: a browser's EventSource that reconnects by itself
//! sends the last id it saw (`Last-Event-ID`), and a page that fell behind by more than its
//! buffers could hide (a tab paused in the debugger, a machine that slept: the browser and
//! the kernel may hold a minute of frames, so the server's queue never fills) drops its
//! backlog and reconnects with `?since=N`. Either way the first frame it gets counts the
//! steps after N that it never had as skipped. `sent_unix_ms` (when the frame was queued
//! for this client) is how a page tells how far behind it is.

use std::convert::Infallible;
use std::sync::Arc;
use std::time::Instant;

use axum::extract::{Path, RawQuery, State};
use axum::http::HeaderMap;
use axum::response::sse::{Event, KeepAlive, Sse};
use axum::response::{IntoResponse, Response};
use axum::Extension;
use tokio::sync::{broadcast, mpsc, OwnedSemaphorePermit};
use tokio_stream::wrappers::ReceiverStream;
use tokio_stream::StreamExt;
use tokio_util::sync::CancellationToken;

use super::api::{overview_of, session_dto, web_error, WebError};
use super::dto::{self, DiagramUpdate};
use super::feed::{Feed, Frame};
use super::limits::{
    CLIENT_QUEUE, JOIN_TIMEOUT, KEEP_ALIVE, MAX_LIVE_CLIENTS, OVERVIEW_INTERVAL, OVERVIEW_MIN_INTERVAL,
};
use super::login::Viewer;
use super::WebState;
use crate::base::clock::unix_now_ms;
use crate::edge::metrics::StreamGuard;

/// A client's queue and what it has been told.
struct Client {
    tx: mpsc::Sender<Event>,
    /// Last step delivered, to count the steps of the frames it did not get.
    last_n: Option<u64>,
    /// Steps missed since the last delivered frame.
    skipped: u64,
    skipped_total: u64,
    stream: &'static str,
    state: Arc<WebState>,
}

enum Sent {
    Delivered,
    Dropped,
    Gone,
}

impl Client {
    /// Queues a frame (dropping it if the client is behind).
    fn frame(&mut self, name: &'static str, f: &Frame) -> Sent {
        // Steps between the last delivered frame and this one were missed (by this client,
        // or by the feed itself); a rig reset restarts its seq, which is no gap.
        if let Some(last) = self.last_n {
            if f.first_n > last + 1 {
                self.skipped += f.first_n - last - 1;
            }
        }
        let sent_unix_ms = unix_now_ms();
        let data = format!(
            r#"{{"skipped":{},"skipped_total":{},"last_n":{},"sent_unix_ms":{sent_unix_ms},"frame":{}}}"#,
            self.skipped,
            self.skipped_total + self.skipped,
            f.last_n,
            f.json
        );
        let event = Event::default().event(name).id(f.last_n.to_string()).data(data);
        match self.tx.try_send(event) {
            Ok(()) => {
                self.skipped_total += self.skipped;
                self.skipped = 0;
                self.last_n = Some(f.last_n);
                Sent::Delivered
            }
            Err(mpsc::error::TrySendError::Full(_)) => {
                let missed = f.last_n.saturating_sub(f.first_n) + 1;
                self.skipped += missed;
                self.last_n = Some(f.last_n);
                self.state.metrics.skipped(self.stream, missed);
                Sent::Dropped
            }
            Err(mpsc::error::TrySendError::Closed(_)) => Sent::Gone,
        }
    }

    /// Queues a state event; `false` if it had to be dropped (send it again later).
    fn event(&self, name: &'static str, data: String) -> Result<bool, ()> {
        match self.tx.try_send(Event::default().event(name).data(data)) {
            Ok(()) => Ok(true),
            Err(mpsc::error::TrySendError::Full(_)) => Ok(false),
            Err(mpsc::error::TrySendError::Closed(_)) => Err(()),
        }
    }
}

fn permit(state: &WebState) -> Result<OwnedSemaphorePermit, WebError> {
    state.clients.clone().try_acquire_owned().map_err(|_| {
        WebError::busy(format!(
            "the dashboard serves at most {MAX_LIVE_CLIENTS} live streams at once; close a tab and reload"
        ))
    })
}

/// The response of a live stream: the events of `rx`, until `ended` (the server stops, the
/// viewer's key is revoked or expires). The response itself ends on `ended`, whatever the
/// task that feeds `rx` is waiting on, so a revoked viewer's stream closes at once.
fn sse(rx: mpsc::Receiver<Event>, ended: CancellationToken) -> Response {
    let stream = futures::StreamExt::take_until(
        ReceiverStream::new(rx).map(Ok::<_, Infallible>),
        ended.cancelled_owned(),
    );
    Sse::new(stream)
        .keep_alive(KeepAlive::new().interval(KEEP_ALIVE))
        .into_response()
}

fn json<T: serde::Serialize>(v: &T) -> String {
    serde_json::to_string(v).unwrap_or_else(|e| format!(r#"{{"error":"{e}"}}"#))
}

/// The last step a client already has, if it says so: `Last-Event-ID` (sent by the browser
/// itself when its EventSource reconnects) before `?since=N` (sent by a page that dropped
/// its backlog; after such a page's own reconnect the header is the newer of the two).
fn resume_point(headers: &HeaderMap, query: Option<&str>) -> Result<Option<u64>, WebError> {
    let step = |v: &str, what: &str| {
        v.trim().parse::<u64>().map(Some).map_err(|_| {
            WebError::bad_request(format!(
                "{what} `{v}` is not a step number: give the last step the client has (a whole number), or leave it out to start from the recent frames"
            ))
        })
    };
    if let Some(id) = headers.get("last-event-id") {
        let id = id.to_str().map_err(|_| {
            WebError::bad_request("Last-Event-ID is not text: send the id of the last event received".into())
        })?;
        if !id.trim().is_empty() {
            return step(id, "Last-Event-ID");
        }
    }
    let mut since = None;
    for pair in query.unwrap_or("").split('&').filter(|p| !p.is_empty()) {
        match pair.split_once('=') {
            Some(("since", v)) => since = step(v, "since")?,
            _ => {
                return Err(WebError::bad_request(format!(
                    "`{pair}`: a live stream takes only since=<the last step the client has>"
                )))
            }
        }
    }
    Ok(since)
}

/// What a client that already has the steps up to `since` is sent of the feed's recent
/// frames: those after it, and the last step it has (the gap after it is counted as skipped
/// by its first frame). A `since` past every recent frame belongs to an earlier sequence (a
/// rig's reset restarts its count) and is forgotten.
fn resume(since: Option<u64>, history: Vec<Arc<Frame>>) -> (Option<u64>, Vec<Arc<Frame>>) {
    match since {
        Some(since) if history.last().is_none_or(|f| f.last_n >= since) => {
            (Some(since), history.into_iter().filter(|f| f.first_n > since).collect())
        }
        _ => (None, history),
    }
}

/// Hands a new client its snapshot and the feed's recent frames, waiting at most
/// [`JOIN_TIMEOUT`] for room.
async fn join(
    c: &mut Client,
    first: Vec<(&'static str, String)>,
    name: &'static str,
    since: Option<u64>,
    feed_history: Vec<Arc<Frame>>,
) -> bool {
    let history;
    (c.last_n, history) = resume(since, feed_history);
    let deadline = tokio::time::Instant::now() + JOIN_TIMEOUT;
    for (event, data) in first {
        let sent = tokio::time::timeout_at(deadline, c.tx.send(Event::default().event(event).data(data))).await;
        if !matches!(sent, Ok(Ok(()))) {
            return false;
        }
    }
    for f in history {
        // Room for the frame, while the deadline lasts (this task is the queue's only
        // sender, so the room is still there for `frame`); after it, frames the client has
        // no room for are skipped and counted like live ones.
        if let Ok(room) = tokio::time::timeout_at(deadline, c.tx.reserve()).await {
            match room {
                Ok(permit) => drop(permit),
                Err(_) => return false,
            }
        }
        if matches!(c.frame(name, &f), Sent::Gone) {
            return false;
        }
    }
    true
}

/// `GET /api/sessions/{id}/events`: the session's steps, info and live diagram.
pub async fn session(
    State(state): State<Arc<WebState>>,
    Extension(viewer): Extension<Viewer>,
    Path(id): Path<String>,
    headers: HeaderMap,
    RawQuery(query): RawQuery,
) -> Result<Response, WebError> {
    let since = resume_point(&headers, query.as_deref())?;
    let permit = permit(&state)?;
    let app = &state.app;
    let info = app.sessions.info(&id).map_err(web_error)?;
    let mut diagram = app.sessions.diagram(&id).map_err(web_error)?;
    let feed = state
        .feeds
        .session(&app.sessions, &id, &state.metrics)
        .map_err(web_error)?;
    let (tx, rx) = mpsc::channel(CLIENT_QUEUE);
    let guard = state.metrics.open_stream("dashboard_session");
    let st = state.clone();
    // Ends with the server, and with the viewer's key (revoked, expired).
    let ended = viewer.ended(&state);
    let ended_response = ended.clone();
    tokio::spawn(async move {
        // The key watcher of `ended` goes with the stream.
        let _held = (permit, guard, ended.clone().drop_guard());
        let (mut frames, history) = feed.subscribe();
        let mut c = Client {
            tx,
            last_n: None,
            skipped: 0,
            skipped_total: 0,
            stream: "dashboard_session",
            state: st.clone(),
        };
        let snapshot = diagram.borrow_and_update().clone();
        let mut sent_windows = snapshot.dropped + snapshot.windows.len();
        let mut sent_revision = snapshot.revision;
        let first = vec![
            ("info", json(&session_dto(&st, &info))),
            ("diagram", json(&DiagramUpdate::of(&snapshot, 0))),
        ];
        if !join(&mut c, first, "steps", since, history).await {
            return;
        }
        let mut info_rev = info;
        let mut diagram_pending = false;
        // The info (state, steps, phase, steps/s) goes out when it changes, checked with
        // every frame and at least every second while the session is idle.
        let mut info_tick = tokio::time::interval(OVERVIEW_INTERVAL);
        loop {
            let (mut check_info, mut ticked) = (false, false);
            tokio::select! {
                _ = info_tick.tick() => (check_info, ticked) = (true, true),
                f = frames.recv() => match f {
                    Ok(f) => {
                        if matches!(c.frame("steps", &f), Sent::Gone) {
                            return;
                        }
                        check_info = true;
                        if f.end {
                            let _ = c.event("end", r#"{"reason":"the session was deleted"}"#.into());
                            return;
                        }
                    }
                    Err(broadcast::error::RecvError::Lagged(_)) => {}
                    Err(broadcast::error::RecvError::Closed) => return,
                },
                changed = diagram.changed(), if !diagram_pending => {
                    if changed.is_err() {
                        // The session is gone.
                        let _ = c.event("end", r#"{"reason":"the session was deleted"}"#.into());
                        return;
                    }
                    diagram_pending = true;
                }
                () = c.tx.closed() => return,
                () = ended.cancelled() => return,
            }
            if check_info {
                if let Ok(now) = st.app.sessions.info(&id) {
                    let dto = session_dto(&st, &now);
                    if (now != info_rev || (ticked && info_tick_due(&dto))) && c.event("info", json(&dto)) == Ok(true) {
                        info_rev = now;
                    }
                }
            }
            if diagram_pending {
                let d = diagram.borrow_and_update().clone();
                if d.revision != sent_revision {
                    match c.event("diagram", json(&DiagramUpdate::of(&d, sent_windows))) {
                        Ok(true) => {
                            sent_windows = d.dropped + d.windows.len();
                            sent_revision = d.revision;
                            diagram_pending = false;
                        }
                        // Full: the next frame's turn tries again.
                        Ok(false) => {}
                        Err(()) => return,
                    }
                } else {
                    diagram_pending = false;
                }
            }
        }
    });
    Ok(sse(rx, ended_response))
}

/// `GET /api/rigs/{id}/events`: the rig's samples (decimated) and status.
pub async fn rig(
    State(state): State<Arc<WebState>>,
    Extension(viewer): Extension<Viewer>,
    Path(id): Path<String>,
    headers: HeaderMap,
    RawQuery(query): RawQuery,
) -> Result<Response, WebError> {
    let since = resume_point(&headers, query.as_deref())?;
    let permit = permit(&state)?;
    let app = &state.app;
    let rig = rig_state(&state, &id)?;
    let feed: Arc<Feed> = state.feeds.rig(&app.rigs, &id, &state.metrics).map_err(web_error)?;
    let (tx, rx) = mpsc::channel(CLIENT_QUEUE);
    let guard: StreamGuard = state.metrics.open_stream("dashboard_rig");
    let st = state.clone();
    // Ends with the server, and with the viewer's key (revoked, expired).
    let ended = viewer.ended(&state);
    let ended_response = ended.clone();
    tokio::spawn(async move {
        // The key watcher of `ended` goes with the stream.
        let _held = (permit, guard, ended.clone().drop_guard());
        let (mut frames, history) = feed.subscribe();
        let mut c = Client {
            tx,
            last_n: None,
            skipped: 0,
            skipped_total: 0,
            stream: "dashboard_rig",
            state: st.clone(),
        };
        if !join(&mut c, vec![("info", json(&rig))], "samples", since, history).await {
            return;
        }
        let mut last_info = Instant::now();
        loop {
            tokio::select! {
                f = frames.recv() => match f {
                    Ok(f) => {
                        if matches!(c.frame("samples", &f), Sent::Gone) {
                            return;
                        }
                    }
                    Err(broadcast::error::RecvError::Lagged(_)) => {}
                    Err(broadcast::error::RecvError::Closed) => return,
                },
                () = tokio::time::sleep(OVERVIEW_INTERVAL) => {}
                () = c.tx.closed() => return,
                () = ended.cancelled() => return,
            }
            if last_info.elapsed() >= OVERVIEW_INTERVAL {
                last_info = Instant::now();
                if let Ok(r) = rig_state(&st, &id) {
                    if c.event("info", json(&r)).is_err() {
                        return;
                    }
                }
            }
        }
    });
    Ok(sse(rx, ended_response))
}

/// The info is re-sent on the ticker while a rate is shown (steps/s moves without a change).
fn info_tick_due(s: &dto::Session) -> bool {
    s.steps_per_s.is_some_and(|r| r > 0.0) || s.state == "running"
}

fn rig_state(state: &WebState, id: &str) -> Result<dto::Rig, WebError> {
    state
        .app
        .rigs
        .list()
        .iter()
        .find(|r| r.info.as_ref().is_some_and(|i| i.id == id))
        .map(dto::Rig::from)
        .ok_or_else(|| WebError::not_found(format!("no rig `{id}`; the overview lists the rigs this server sees")))
}

/// `GET /api/overview/events`: the overview, at least every second and soon after a rig or
/// session changes.
pub async fn overview(
    State(state): State<Arc<WebState>>,
    Extension(viewer): Extension<Viewer>,
) -> Result<Response, WebError> {
    let permit = permit(&state)?;
    let (tx, rx) = mpsc::channel(CLIENT_QUEUE);
    let guard = state.metrics.open_stream("dashboard_overview");
    let st = state.clone();
    // Ends with the server, and with the viewer's key (revoked, expired).
    let ended = viewer.ended(&state);
    let ended_response = ended.clone();
    tokio::spawn(async move {
        // The key watcher of `ended` goes with the stream.
        let _held = (permit, guard, ended.clone().drop_guard());
        let mut rigs = st.app.rigs.watch();
        let mut sessions = st.app.sessions.watch();
        let mut tick = tokio::time::interval(OVERVIEW_MIN_INTERVAL);
        let mut last = None::<Instant>;
        let mut dirty = true;
        let (mut rigs_open, mut sessions_open) = (true, true);
        loop {
            if dirty || last.is_none_or(|t| t.elapsed() >= OVERVIEW_INTERVAL) {
                let data = json(&overview_of(&st));
                match tx.try_send(Event::default().event("overview").data(data)) {
                    Ok(()) => {
                        dirty = false;
                        last = Some(Instant::now());
                    }
                    // A snapshot: the next one replaces it.
                    Err(mpsc::error::TrySendError::Full(_)) => {}
                    Err(mpsc::error::TrySendError::Closed(_)) => return,
                }
            }
            tokio::select! {
                _ = tick.tick() => {}
                r = rigs.recv(), if rigs_open => {
                    rigs_open = !matches!(r, Err(broadcast::error::RecvError::Closed));
                    dirty = true;
                }
                r = sessions.recv(), if sessions_open => {
                    sessions_open = !matches!(r, Err(broadcast::error::RecvError::Closed));
                    dirty = true;
                }
                () = tx.closed() => return,
                () = ended.cancelled() => return,
            }
        }
    });
    Ok(sse(rx, ended_response))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn frames(ranges: &[(u64, u64)]) -> Vec<Arc<Frame>> {
        ranges
            .iter()
            .map(|&(first_n, last_n)| {
                Arc::new(Frame {
                    first_n,
                    last_n,
                    json: "{}".into(),
                    end: false,
                })
            })
            .collect()
    }

    fn ranges(fs: &[Arc<Frame>]) -> Vec<(u64, u64)> {
        fs.iter().map(|f| (f.first_n, f.last_n)).collect()
    }

    #[test]
    fn a_client_resumes_after_the_last_step_it_has() {
        let h = frames(&[(1, 10), (11, 20), (21, 30)]);
        // Nothing said: every recent frame, no gap counted.
        let (last, sent) = resume(None, h.clone());
        assert_eq!((last, ranges(&sent)), (None, vec![(1, 10), (11, 20), (21, 30)]));
        // Has up to 20: only the frame after it.
        let (last, sent) = resume(Some(20), h.clone());
        assert_eq!((last, ranges(&sent)), (Some(20), vec![(21, 30)]));
        // Has up to 30: nothing to resend; the next live frame follows on.
        let (last, sent) = resume(Some(30), h.clone());
        assert_eq!((last, ranges(&sent)), (Some(30), vec![]));
        // Has only step 0, long before the recent frames: all of them, the gap to be counted.
        let (last, sent) = resume(Some(0), frames(&[(101, 110)]));
        assert_eq!((last, ranges(&sent)), (Some(0), vec![(101, 110)]));
        // A step past every recent frame is of an earlier sequence (the rig was reset).
        let (last, sent) = resume(Some(500), h);
        assert_eq!((last, ranges(&sent)), (None, vec![(1, 10), (11, 20), (21, 30)]));
        // No frame yet: the first live one counts the gap.
        assert_eq!(resume(Some(7), Vec::new()).0, Some(7));
    }

    #[test]
    fn the_resume_point_comes_from_last_event_id_before_since_and_bad_values_say_what_to_fix() {
        let mut h = HeaderMap::new();
        assert_eq!(resume_point(&h, None).ok(), Some(None));
        assert_eq!(resume_point(&h, Some("since=42")).ok(), Some(Some(42)));
        h.insert("last-event-id", "57".parse().unwrap());
        assert_eq!(resume_point(&h, Some("since=42")).ok(), Some(Some(57)));
        h.insert("last-event-id", "".parse().unwrap());
        assert_eq!(resume_point(&h, Some("since=42")).ok(), Some(Some(42)));
        let message = |h: &HeaderMap, q| {
            resume_point(h, q)
                .err()
                .map(|e| e.message().to_owned())
                .unwrap_or_default()
        };
        assert!(message(&h, Some("since=-1")).contains("since `-1` is not a step number"));
        assert!(message(&h, Some("from=3")).contains("takes only since="));
        h.insert("last-event-id", "abc".parse().unwrap());
        assert!(message(&h, None).contains("Last-Event-ID `abc` is not a step number"));
    }
}
