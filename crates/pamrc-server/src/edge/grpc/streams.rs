//! Server streams that end with the truth: a forwarder from a broadcast channel into a
//! client's bounded stream that ends, with a status saying why, when the server shuts down
//! (UNAVAILABLE) or when the thing streamed fails for good (a session whose rig is lost or
//! whose recording cannot be written: that error, within a step of it happening). Each
//! stream holds a slot of its caller's stream limit until it ends, and counts in `/metrics`
//! (open streams, skipped events) under its name.
//!
//! [`replay`]: the rate limit of `max_rate_hz` and `StreamSteps` from a recorded step.

use std::future::{pending, Future};
use std::pin::Pin;
use std::task::{Context, Poll};
use std::time::Duration;

use tokio::sync::{broadcast, mpsc, watch};
use tokio_stream::Stream;
use tokio_util::sync::CancellationToken;
use tonic::Status;

use crate::base::error::ApiError;
use crate::base::quota::Held;
use crate::edge::metrics::Metrics;
use std::sync::Arc;

pub mod replay;
pub use replay::{min_interval, replay_then_live, Decimator, StepFields};

/// How long a stream's closing status may wait for room in its buffer.
pub const FAREWELL: Duration = Duration::from_secs(1);

/// Resolves with the error once `ended` holds one; never if its sender goes away first.
async fn failure(ended: &mut Option<watch::Receiver<Option<ApiError>>>) -> ApiError {
    if let Some(rx) = ended.as_mut() {
        if let Ok(e) = rx.wait_for(Option::is_some).await {
            if let Some(e) = e.clone() {
                return e;
            }
        }
    }
    pending().await
}

/// Forwards `rx` into `tx` until either side ends, the server shuts down or `ended` says the
/// source failed; `map` gets the number of events skipped since the previous one (and may
/// drop an event: a decimated stream). `held` (the stream's slot of its caller's limit, if
/// this task keeps it) is released when the stream ends. `stream` names the stream in
/// `/metrics` (open streams, skipped events).
pub fn forward<T: Clone + Send + 'static, U: Send + 'static>(
    mut rx: broadcast::Receiver<T>,
    tx: mpsc::Sender<Result<U, Status>>,
    shutdown: CancellationToken,
    mut ended: Option<watch::Receiver<Option<ApiError>>>,
    held: Option<Held>,
    (metrics, stream): (Arc<Metrics>, &'static str),
    mut map: impl FnMut(T, u64) -> Option<U> + Send + 'static,
) {
    tokio::spawn(async move {
        let _held = held;
        let _open = metrics.open_stream(stream);
        let mut skipped = 0u64;
        loop {
            let next = tokio::select! {
                biased;
                () = shutdown.cancelled() => {
                    // Behind the events already queued; a client that reads nothing more does
                    // not hold the shutdown up.
                    let farewell = tx.send(Err(Status::unavailable("the server is shutting down")));
                    let _ = tokio::time::timeout(FAREWELL, farewell).await;
                    break;
                }
                e = failure(&mut ended) => {
                    // The events before the failure first, then why it ended.
                    while let Ok(item) = rx.try_recv() {
                        if let Some(out) = map(item, skipped) {
                            if tx.try_send(Ok(out)).is_err() {
                                break;
                            }
                            skipped = 0;
                        }
                    }
                    let _ = tokio::time::timeout(FAREWELL, tx.send(Err(Status::from(e)))).await;
                    break;
                }
                next = rx.recv() => next,
            };
            match next {
                Ok(item) => {
                    if let Some(out) = map(item, skipped) {
                        if tx.send(Ok(out)).await.is_err() {
                            break;
                        }
                        skipped = 0;
                    }
                }
                Err(broadcast::error::RecvError::Lagged(n)) => {
                    skipped += n;
                    metrics.skipped(stream, n);
                }
                Err(broadcast::error::RecvError::Closed) => break,
            }
        }
    });
}

/// A stream that holds a slot of its caller's stream limit while it is open.
pub struct HeldStream<S> {
    inner: S,
    _held: Held,
}

impl<S> HeldStream<S> {
    /// `inner`, holding `held` until dropped.
    pub fn new(inner: S, held: Held) -> Self {
        Self { inner, _held: held }
    }
}

impl<S: tokio_stream::Stream + Unpin> tokio_stream::Stream for HeldStream<S> {
    type Item = S::Item;

    fn poll_next(
        mut self: std::pin::Pin<&mut Self>,
        cx: &mut std::task::Context<'_>,
    ) -> std::task::Poll<Option<Self::Item>> {
        std::pin::Pin::new(&mut self.inner).poll_next(cx)
    }
}

type BoxFuture<T> = Pin<Box<dyn Future<Output = T> + Send + 'static>>;

pin_project_lite::pin_project! {
    /// A stream that ends with ABORTED once its session is taken over.
    pub struct EndOnTakeover<S> {
        #[pin]
        inner: S,
        end: BoxFuture<String>,
        done: bool,
    }
}

impl<S> EndOnTakeover<S> {
    /// `inner`, ended by the next message `rx` receives: a takeover announced before the
    /// stream opened (an admin stopped the session, and its owner watches it again) is
    /// not this stream's.
    pub fn new(inner: S, mut rx: watch::Receiver<Option<String>>) -> Self {
        rx.mark_unchanged();
        let end: BoxFuture<String> = Box::pin(async move {
            loop {
                if rx.changed().await.is_err() {
                    return std::future::pending().await;
                }
                if let Some(m) = rx.borrow_and_update().clone() {
                    return m;
                }
            }
        });
        Self {
            inner,
            end,
            done: false,
        }
    }
}

impl<S, T> Stream for EndOnTakeover<S>
where
    S: Stream<Item = Result<T, Status>>,
{
    type Item = Result<T, Status>;

    fn poll_next(self: Pin<&mut Self>, cx: &mut Context<'_>) -> Poll<Option<Self::Item>> {
        let this = self.project();
        if *this.done {
            return Poll::Ready(None);
        }
        if let Poll::Ready(m) = this.end.as_mut().poll(cx) {
            *this.done = true;
            return Poll::Ready(Some(Err(Status::aborted(m))));
        }
        match this.inner.poll_next(cx) {
            Poll::Ready(None) => {
                *this.done = true;
                Poll::Ready(None)
            }
            other => other,
        }
    }
}
