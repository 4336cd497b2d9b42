//! The dashboard of `pamrc serve --http ADDR`: a small static app (HTML, CSS, JS and the
//! vendored uPlot, embedded in the binary) over a JSON API and server-sent events, served
//! by axum on the server's own runtime from the same hubs and broadcast channels as the
//! gRPC API — no second copy of the data, no extra process.
//!
//! # Layout
//!
//! - this file: [`WebState`], [`router`] (every route in one place), [`serve`].
//! - [`limits`]: every limit of the dashboard, with the reason beside it.
//! - [`assets`]: the embedded pages and assets.
//! - [`api`]: JSON handlers (overview, rig, session, recordings, bifurcation, download) and
//!   `/metrics`, `/healthz`.
//! - [`feed`]: one shared feed per watched session or rig: 50 ms frames, decimated, each
//!   serialized once for all its clients.
//! - [`live`]: the per-client SSE streams; a client that does not keep up skips frames and
//!   is told how many steps it missed; nothing it does reaches a session.
//! - [`login`]: who looks ([`login::Viewer`]): the API-key login and its HttpOnly,
//!   SameSite=Strict session cookie on a server with keys, the local admin without; the
//!   middleware in front of every data route; CSRF and origin checks; the audit of
//!   dashboard actions.
//! - [`controls`]: stop a session, switch open/closed, set a granted rig's load — through
//!   one authorization function (observers none; operators their own; admins all).
//! - [`dto`]: the JSON shapes.
//! - [`calendar`]: the bookings as JSON and as an iCalendar feed (`/api/bookings.ics`).
//!
//! **Architecture invariant:** nothing here waits on a session or a rig: feeds read
//! broadcast channels without blocking them (`try_recv` on a timer, so a session's `send`
//! never wakes a dashboard task), and every client has a bounded queue that drops frames
//! when full.

pub mod api;
pub mod assets;
pub mod calendar;
pub mod controls;
pub mod dto;
pub mod feed;
pub mod limits;
pub mod live;
pub mod login;

use std::net::SocketAddr;
use std::sync::Arc;
use std::time::Instant;

use axum::routing::{get, post};
use axum::Router;
use tokio::net::TcpListener;
use tokio::sync::Semaphore;
use tokio_util::sync::CancellationToken;

use crate::base::limits::ConnectionLimits;
use crate::domain::App;
use crate::edge::conn::{self, Budget};
use crate::edge::metrics::{Metrics, RateMeter};

/// Everything a handler reaches, behind one `Arc`.
pub struct WebState {
    /// The server's state and use cases, shared with the gRPC services.
    pub app: App,
    /// Counters of `/metrics`, shared with the gRPC services.
    pub metrics: Arc<Metrics>,
    /// Steps/s of every session.
    pub rates: Arc<RateMeter>,
    /// Shared feeds of the sessions and rigs being watched.
    pub feeds: feed::Feeds,
    /// Live streams open at once ([`limits::MAX_LIVE_CLIENTS`]).
    pub clients: Arc<Semaphore>,
    /// When the dashboard started.
    pub started: Instant,
    /// The address the dashboard listens on.
    pub listen: controls::Listen,
    /// Logins of a server with API keys.
    pub logins: login::Logins,
    /// Failed logins per peer address.
    pub login_failures: crate::base::quota::FailureThrottle,
    /// Ends every live stream (server shutdown).
    pub stop: CancellationToken,
}

impl WebState {
    /// The state of a dashboard over `app` (not yet listening).
    pub fn new(app: App, metrics: Arc<Metrics>, rates: Arc<RateMeter>) -> Result<Arc<Self>, api::WebError> {
        Ok(Arc::new(Self {
            app,
            metrics,
            rates,
            feeds: feed::Feeds::default(),
            clients: Arc::new(Semaphore::new(limits::MAX_LIVE_CLIENTS)),
            started: Instant::now(),
            listen: controls::Listen::default(),
            logins: login::Logins::new()?,
            login_failures: crate::base::quota::FailureThrottle::default(),
            stop: CancellationToken::new(),
        }))
    }
}

/// Every route of the dashboard.
pub fn router(state: Arc<WebState>) -> Router {
    // Behind a login on a server with keys (the viewer in the request's extensions).
    let viewed = Router::new()
        // Data.
        .route("/api/overview", get(api::overview))
        .route("/api/rigs/{id}", get(api::rig))
        .route("/api/sessions/{id}", get(api::session))
        .route("/api/recordings", get(api::recordings))
        .route("/api/recordings/{id}/bifurcation", get(api::bifurcation))
        .route("/api/bookings", get(calendar::bookings))
        .route("/recordings/{id}/download", get(api::download))
        // Live streams (server-sent events).
        .route("/api/overview/events", get(live::overview))
        .route("/api/rigs/{id}/events", get(live::rig))
        .route("/api/sessions/{id}/events", get(live::session))
        // Controls (CSRF token, then the viewer's role and ownership).
        .route("/api/sessions/{id}/stop", post(controls::stop_session))
        .route("/api/sessions/{id}/mode", post(controls::set_mode))
        .route("/api/rigs/{id}/load", post(controls::set_rig_load))
        .route("/api/logout", post(login::logout))
        .route_layer(axum::middleware::from_fn_with_state(state.clone(), login::require));
    Router::new()
        // Pages: one shell, the app renders the page of the path (or the login).
        .route("/", get(assets::page))
        .route("/rigs/{id}", get(assets::page))
        .route("/sessions/{id}", get(assets::page))
        .route("/recordings", get(assets::page))
        .route("/recordings/{id}", get(assets::page))
        .route("/bookings", get(assets::page))
        // Its own authentication: the login cookie or a Bearer API key (calendar apps).
        .route("/api/bookings.ics", get(calendar::bookings_ics))
        .route("/assets/{file}", get(assets::asset))
        .route("/api/whoami", get(login::whoami))
        .route(
            "/api/login",
            post(login::login).layer(axum::extract::DefaultBodyLimit::max(limits::LOGIN_BODY_BYTES)),
        )
        .merge(viewed)
        // Operations (open: a Prometheus scraper and a load balancer have no login).
        .route("/metrics", get(api::metrics))
        .route("/healthz", get(api::healthz))
        .fallback(api::not_found)
        .layer(axum::middleware::from_fn_with_state(
            state.clone(),
            controls::check_host,
        ))
        .with_state(state)
}

/// Serves the dashboard on `listener` until `shutdown` is cancelled; live streams end at
/// once then, and open requests get [`limits::HTTP_DRAIN`] to finish.
///
/// Its own accept loop (not `axum::serve`): every connection takes a slot of `budget` (one
/// over it gets a 503 that names the limit, and is closed), and its request heads must
/// arrive within the header timeout of `conns` (hyper's timer: a slowloris, or an idle
/// keep-alive connection, is closed after it).
pub async fn serve(
    listener: TcpListener,
    state: Arc<WebState>,
    budget: Arc<Budget>,
    conns: ConnectionLimits,
    shutdown: CancellationToken,
) -> std::io::Result<()> {
    let local: SocketAddr = listener.local_addr()?;
    state.listen.set(local);
    let app = router(state.clone());
    let mut http = hyper::server::conn::http1::Builder::new();
    http.timer(hyper_util::rt::TokioTimer::new())
        .header_read_timeout(conns.header_timeout())
        .max_buf_size(limits::MAX_REQUEST_HEAD_BYTES);
    let graceful = hyper_util::server::graceful::GracefulShutdown::new();
    loop {
        let (io, peer) = tokio::select! {
            () = shutdown.cancelled() => break,
            accepted = conn::accept(&listener, &budget, None, refuse) => accepted,
        };
        // Small socket buffers: a client that stops reading fills them in well under a
        // second, so its stream notices and skips instead of piling up megabytes of stale
        // frames in the kernel.
        if let Err(e) = socket2::SockRef::from(io.tcp()).set_send_buffer_size(limits::SEND_BUFFER_BYTES) {
            tracing::debug!("dashboard: cannot set the send buffer: {e}");
        }
        let app = app.clone();
        let service = hyper::service::service_fn(move |mut req: hyper::Request<hyper::body::Incoming>| {
            // The peer's address for the handlers (login throttling).
            req.extensions_mut().insert(axum::extract::ConnectInfo(peer));
            tower::ServiceExt::oneshot(app.clone(), req.map(axum::body::Body::new))
        });
        let connection = http.serve_connection(hyper_util::rt::TokioIo::new(io), service);
        let connection = graceful.watch(connection);
        tokio::spawn(async move {
            if let Err(e) = connection.await {
                tracing::debug!("dashboard connection of {peer}: {e}");
            }
        });
    }
    // Stop accepting (the listener goes), end the live streams, and let open requests finish.
    drop(listener);
    state.stop.cancel();
    tokio::select! {
        () = graceful.shutdown() => {}
        () = tokio::time::sleep(limits::HTTP_DRAIN) => {
            tracing::warn!("dashboard requests still open {:?} after the shutdown signal; closing them", limits::HTTP_DRAIN);
        }
    }
    Ok(())
}

/// Answers a connection over the budget with a 503 that says which limit, then closes it;
/// the write never waits (the socket's buffer takes it or the answer is dropped).
fn refuse(tcp: tokio::net::TcpStream, why: conn::Refusal) {
    let body = why.message("http");
    let answer = format!(
        "HTTP/1.1 503 Service Unavailable\r\ncontent-type: text/plain; charset=utf-8\r\nretry-after: 5\r\nconnection: close\r\ncontent-length: {}\r\n\r\n{body}",
        body.len()
    );
    let _ = tcp.try_write(answer.as_bytes());
}
