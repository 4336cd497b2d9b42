//! The live streams of the pages, as server-sent events. Each client has one task and a
//! bounded queue ([`CLIENT_QUEUE`]) that the HTTP response drains; the task never waits on
//! the client: when the queue is full, the frame is dropped and the next frame delivered
//! says how many steps this client missed (`skipped`) and in all (`skipped_total`).
//!
//! Events: `steps` / `samples` (`{"skipped":K,"skipped_total":T,"frame":{...}}`), `info`
//! (the session or rig), `diagram` (the live bifurcation diagram's new windows), `overview`,
//! `end` (the session or rig is gone).

use std::convert::Infallible;
use std::sync::Arc;
use std::time::Instant;

use axum::extract::{Path, State};
use axum::response::sse::{Event, KeepAlive, Sse};
use axum::response::{IntoResponse, Response};
use axum::Extension;
use tokio::sync::{broadcast, mpsc, OwnedSemaphorePermit};
use tokio_stream::wrappers::ReceiverStream;
use tokio_stream::StreamExt;

use super::api::{overview_of, session_dto, web_error, WebError};
use super::dto::{self, DiagramUpdate};
use super::feed::{Feed, Frame};
use super::limits::{
    CLIENT_QUEUE, JOIN_TIMEOUT, KEEP_ALIVE, MAX_LIVE_CLIENTS, OVERVIEW_INTERVAL, OVERVIEW_MIN_INTERVAL,
};
use super::login::Viewer;
use super::WebState;
use crate::metrics::StreamGuard;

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
        let data = format!(
            r#"{{"skipped":{},"skipped_total":{},"frame":{}}}"#,
            self.skipped,
            self.skipped_total + self.skipped,
            f.json
        );
        match self.tx.try_send(Event::default().event(name).data(data)) {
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
                self.state.api.metrics.skipped(self.stream, missed);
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

fn sse(rx: mpsc::Receiver<Event>) -> Response {
    let stream = ReceiverStream::new(rx).map(Ok::<_, Infallible>);
    Sse::new(stream)
        .keep_alive(KeepAlive::new().interval(KEEP_ALIVE))
        .into_response()
}

fn json<T: serde::Serialize>(v: &T) -> String {
    serde_json::to_string(v).unwrap_or_else(|e| format!(r#"{{"error":"{e}"}}"#))
}

/// Hands a new client its snapshot and the feed's recent frames, waiting at most
/// [`JOIN_TIMEOUT`] for room.
async fn join(
    c: &mut Client,
    first: Vec<(&'static str, String)>,
    name: &'static str,
    history: Vec<Arc<Frame>>,
) -> bool {
    let deadline = tokio::time::Instant::now() + JOIN_TIMEOUT;
    for (event, data) in first {
        let sent = tokio::time::timeout_at(deadline, c.tx.send(Event::default().event(event).data(data))).await;
        if !matches!(sent, Ok(Ok(()))) {
            return false;
        }
    }
    for f in history {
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
) -> Result<Response, WebError> {
    let permit = permit(&state)?;
    let api = &state.api;
    let info = api.sessions.info(&id).map_err(web_error)?;
    let mut diagram = api.sessions.diagram(&id).map_err(web_error)?;
    let feed = state
        .feeds
        .session(&api.sessions, &id, &api.metrics)
        .map_err(web_error)?;
    let (tx, rx) = mpsc::channel(CLIENT_QUEUE);
    let guard = api.metrics.open_stream("dashboard_session");
    let st = state.clone();
    // Ends with the server, and with the viewer's key (revoked, expired).
    let ended = viewer.ended(&state);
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
        if !join(&mut c, first, "steps", history).await {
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
                if let Ok(now) = st.api.sessions.info(&id) {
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
    Ok(sse(rx))
}

/// `GET /api/rigs/{id}/events`: the rig's samples (decimated) and status.
pub async fn rig(
    State(state): State<Arc<WebState>>,
    Extension(viewer): Extension<Viewer>,
    Path(id): Path<String>,
) -> Result<Response, WebError> {
    let permit = permit(&state)?;
    let api = &state.api;
    let rig = rig_state(&state, &id)?;
    let feed: Arc<Feed> = state.feeds.rig(&api.rigs, &id, &api.metrics).map_err(web_error)?;
    let (tx, rx) = mpsc::channel(CLIENT_QUEUE);
    let guard: StreamGuard = api.metrics.open_stream("dashboard_rig");
    let st = state.clone();
    // Ends with the server, and with the viewer's key (revoked, expired).
    let ended = viewer.ended(&state);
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
        if !join(&mut c, vec![("info", json(&rig))], "samples", history).await {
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
    Ok(sse(rx))
}

/// The info is re-sent on the ticker while a rate is shown (steps/s moves without a change).
fn info_tick_due(s: &dto::Session) -> bool {
    s.steps_per_s.is_some_and(|r| r > 0.0) || s.state == "running"
}

fn rig_state(state: &WebState, id: &str) -> Result<dto::Rig, WebError> {
    state
        .api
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
    let guard = state.api.metrics.open_stream("dashboard_overview");
    let st = state.clone();
    // Ends with the server, and with the viewer's key (revoked, expired).
    let ended = viewer.ended(&state);
    tokio::spawn(async move {
        // The key watcher of `ended` goes with the stream.
        let _held = (permit, guard, ended.clone().drop_guard());
        let mut rigs = st.api.rigs.watch();
        let mut sessions = st.api.sessions.watch();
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
    Ok(sse(rx))
}
