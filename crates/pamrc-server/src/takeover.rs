//! Admin takeovers: when an admin stops or deletes a session of another principal, that
//! session's open streams (`StreamSteps`, `RunProtocol`) end with ABORTED and a message
//! naming the admin, the action and the reason, instead of idling or ending unexplained.

use std::collections::HashMap;
use std::future::Future;
use std::pin::Pin;
use std::sync::{Mutex, PoisonError};
use std::task::{Context, Poll};

use tokio::sync::watch;
use tokio_stream::Stream;
use tonic::Status;

type BoxFuture<T> = Pin<Box<dyn Future<Output = T> + Send + 'static>>;

/// The takeover channels of the sessions being watched.
#[derive(Debug, Default)]
pub struct Takeovers {
    sessions: Mutex<HashMap<String, watch::Sender<Option<String>>>>,
}

impl Takeovers {
    /// A receiver that gets the takeover message of `session`.
    pub fn watch(&self, session: &str) -> watch::Receiver<Option<String>> {
        self.sessions
            .lock()
            .unwrap_or_else(PoisonError::into_inner)
            .entry(session.to_string())
            .or_insert_with(|| watch::channel(None).0)
            .subscribe()
    }

    /// Ends the streams of `session` with `message`.
    pub fn announce(&self, session: &str, message: String) {
        if let Some(tx) = self
            .sessions
            .lock()
            .unwrap_or_else(PoisonError::into_inner)
            .get(session)
        {
            tx.send_replace(Some(message));
        }
    }

    /// Drops the channel of a deleted session (after any announcement).
    pub fn forget(&self, session: &str) {
        self.sessions
            .lock()
            .unwrap_or_else(PoisonError::into_inner)
            .remove(session);
    }
}

/// The message of an admin's action on another principal's session.
pub fn message(session: &str, owner: &str, admin: &str, action: &str, reason: &str) -> String {
    let why = if reason.is_empty() {
        "no reason given".to_string()
    } else {
        format!("reason: {reason}")
    };
    format!("session {session} of `{owner}` was {action} by admin `{admin}` (admin takeover; {why})")
}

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
    /// `inner`, ended by the message `rx` receives.
    pub fn new(inner: S, mut rx: watch::Receiver<Option<String>>) -> Self {
        let end: BoxFuture<String> = Box::pin(async move {
            loop {
                if let Some(m) = rx.borrow_and_update().clone() {
                    return m;
                }
                if rx.changed().await.is_err() {
                    return std::future::pending().await;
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
