//! Idle gRPC connections: one with no call in flight for the idle timeout
//! ([`crate::base::limits::ConnectionLimits::grpc_idle_timeout_s`]) is closed, so a client
//! that opened connections and walked away gives their descriptors back.
//!
//! A connection is idle while no call of it is in flight and its peer sent nothing for a
//! moment ([`READ_GRACE`]): the server's HTTP/2 keepalive pings (every
//! [`crate::KEEPALIVE`]) are answered by any live client, so bytes alone cannot tell an idle
//! connection from a busy one, and calls alone would race a call whose first bytes were just
//! read but whose service was not yet called. Calls are counted by [`IdleLayer`], outermost
//! of the gRPC stack, from the call to the end of its response body; the connection
//! ([`crate::edge::conn::Budgeted`]) finds its [`Activity`] by its peer's address (unique per
//! open TCP connection of a listener) in the listener's [`Connections`].
//!
//! Closing drops the TCP connection without a GOAWAY (the IO layer under hyper cannot send
//! one): no call is in flight, so none is lost, and gRPC clients reconnect on their next call.

use std::collections::HashMap;
use std::future::Future;
use std::net::SocketAddr;
use std::pin::Pin;
use std::sync::atomic::{AtomicU64, AtomicUsize, Ordering};
use std::sync::{Arc, Mutex, OnceLock, PoisonError};
use std::task::{Context, Poll};
use std::time::{Duration, Instant};

use bytes::Bytes;
use futures::task::AtomicWaker;
use http_body::{Body, Frame, SizeHint};
use tonic::transport::server::{TcpConnectInfo, TlsConnectInfo};

/// How long after its peer's last bytes a connection is not closed as idle, whatever its
/// calls: a call's first bytes are read before its service is called and counted.
pub const READ_GRACE: Duration = Duration::from_secs(5);

fn epoch() -> Instant {
    static EPOCH: OnceLock<Instant> = OnceLock::new();
    *EPOCH.get_or_init(Instant::now)
}

fn now_ns() -> u64 {
    u64::try_from(epoch().elapsed().as_nanos()).unwrap_or(u64::MAX)
}

fn at(ns: u64) -> Instant {
    epoch() + Duration::from_nanos(ns)
}

/// What one connection is doing: its calls in flight, when it last had none, when its peer
/// last sent bytes.
#[derive(Debug)]
pub struct Activity {
    in_flight: AtomicUsize,
    idle_since_ns: AtomicU64,
    last_read_ns: AtomicU64,
    /// The connection's reader, woken when its last call ends (so the idle deadline is set
    /// then, not at the next keepalive ping).
    reader: AtomicWaker,
}

impl Activity {
    fn new() -> Self {
        let now = now_ns();
        Self {
            in_flight: AtomicUsize::new(0),
            idle_since_ns: AtomicU64::new(now),
            last_read_ns: AtomicU64::new(now),
            reader: AtomicWaker::new(),
        }
    }

    /// The peer sent bytes.
    pub fn read(&self) {
        self.last_read_ns.store(now_ns(), Ordering::Relaxed);
    }

    /// When the connection becomes idle under `timeout`, or none while a call is in flight.
    pub fn idle_deadline(&self, timeout: Duration) -> Option<Instant> {
        if self.in_flight.load(Ordering::Acquire) > 0 {
            return None;
        }
        let idle = at(self.idle_since_ns.load(Ordering::Acquire)) + timeout;
        let read = at(self.last_read_ns.load(Ordering::Relaxed)) + READ_GRACE;
        Some(idle.max(read))
    }

    /// Registers the connection's reader to be woken when its last call ends.
    pub fn register_reader(&self, cx: &Context<'_>) {
        self.reader.register(cx.waker());
    }

    fn call(self: &Arc<Self>) -> CallGuard {
        self.in_flight.fetch_add(1, Ordering::AcqRel);
        CallGuard(Arc::clone(self))
    }
}

/// One call in flight on its connection, until dropped.
#[derive(Debug)]
pub struct CallGuard(Arc<Activity>);

impl Drop for CallGuard {
    fn drop(&mut self) {
        self.0.idle_since_ns.store(now_ns(), Ordering::Release);
        if self.0.in_flight.fetch_sub(1, Ordering::AcqRel) == 1 {
            self.0.reader.wake();
        }
    }
}

/// The open connections of one listener by their peer's address.
#[derive(Debug, Default)]
pub struct Connections {
    by_peer: Mutex<HashMap<SocketAddr, Arc<Activity>>>,
}

impl Connections {
    /// An empty registry.
    pub fn new() -> Arc<Self> {
        Arc::default()
    }

    fn lock(&self) -> std::sync::MutexGuard<'_, HashMap<SocketAddr, Arc<Activity>>> {
        self.by_peer.lock().unwrap_or_else(PoisonError::into_inner)
    }

    /// The activity of a new connection of `peer`, in the registry until the registration
    /// is dropped.
    pub fn open(self: &Arc<Self>, peer: SocketAddr) -> Registration {
        let activity = Arc::new(Activity::new());
        self.lock().insert(peer, Arc::clone(&activity));
        Registration {
            connections: Arc::clone(self),
            peer,
            activity,
        }
    }

    fn get(&self, peer: SocketAddr) -> Option<Arc<Activity>> {
        self.lock().get(&peer).cloned()
    }

    /// How many connections are registered.
    #[cfg(test)]
    fn len(&self) -> usize {
        self.lock().len()
    }

    /// Whether none is.
    #[cfg(test)]
    fn is_empty(&self) -> bool {
        self.len() == 0
    }
}

/// A connection's place in its listener's [`Connections`]; removed when dropped.
#[derive(Debug)]
pub struct Registration {
    connections: Arc<Connections>,
    peer: SocketAddr,
    activity: Arc<Activity>,
}

impl Registration {
    /// The connection's activity.
    pub fn activity(&self) -> &Activity {
        &self.activity
    }
}

impl Drop for Registration {
    fn drop(&mut self) {
        let mut map = self.connections.lock();
        // The address may already be a newer connection's (a port reused after close).
        if map.get(&self.peer).is_some_and(|a| Arc::ptr_eq(a, &self.activity)) {
            map.remove(&self.peer);
        }
    }
}

/// The tower layer that counts each gRPC call on its connection, from the call to the end
/// of its response body (outermost, so refused calls count too).
#[derive(Debug, Clone)]
pub struct IdleLayer(pub Arc<Connections>);

impl<S> tower_layer::Layer<S> for IdleLayer {
    type Service = Idle<S>;

    fn layer(&self, inner: S) -> Self::Service {
        Idle {
            inner,
            connections: Arc::clone(&self.0),
        }
    }
}

/// The service of [`IdleLayer`].
#[derive(Debug, Clone)]
pub struct Idle<S> {
    inner: S,
    connections: Arc<Connections>,
}

type BoxFuture<T> = Pin<Box<dyn Future<Output = T> + Send + 'static>>;

/// The peer address tonic put on a request (plain TCP or TLS over it).
fn peer_of<B>(req: &http::Request<B>) -> Option<SocketAddr> {
    let ext = req.extensions();
    ext.get::<TcpConnectInfo>()
        .and_then(TcpConnectInfo::remote_addr)
        .or_else(|| {
            ext.get::<TlsConnectInfo<TcpConnectInfo>>()
                .and_then(|t| t.get_ref().remote_addr())
        })
}

impl<S, B, R> tower_service::Service<http::Request<B>> for Idle<S>
where
    S: tower_service::Service<http::Request<B>, Response = http::Response<R>>,
    S::Future: Send + 'static,
{
    type Response = http::Response<CountedBody<R>>;
    type Error = S::Error;
    type Future = BoxFuture<Result<Self::Response, S::Error>>;

    fn poll_ready(&mut self, cx: &mut Context<'_>) -> Poll<Result<(), Self::Error>> {
        self.inner.poll_ready(cx)
    }

    fn call(&mut self, req: http::Request<B>) -> Self::Future {
        let guard = peer_of(&req).and_then(|p| self.connections.get(p)).map(|a| a.call());
        let fut = self.inner.call(req);
        Box::pin(async move {
            let resp = fut.await?;
            Ok(resp.map(|inner| CountedBody { inner, _guard: guard }))
        })
    }
}

pin_project_lite::pin_project! {
    /// A response body that holds its call's [`CallGuard`] until it is dropped.
    pub struct CountedBody<B> {
        #[pin]
        inner: B,
        _guard: Option<CallGuard>,
    }
}

impl<B: Body<Data = Bytes>> Body for CountedBody<B> {
    type Data = Bytes;
    type Error = B::Error;

    fn poll_frame(self: Pin<&mut Self>, cx: &mut Context<'_>) -> Poll<Option<Result<Frame<Bytes>, B::Error>>> {
        self.project().inner.poll_frame(cx)
    }

    fn is_end_stream(&self) -> bool {
        self.inner.is_end_stream()
    }

    fn size_hint(&self) -> SizeHint {
        self.inner.size_hint()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_connection_is_idle_only_without_calls_and_after_its_last_bytes() {
        let connections = Connections::new();
        let peer: SocketAddr = "127.0.0.1:40000".parse().unwrap();
        let reg = connections.open(peer);
        let timeout = Duration::from_secs(60);
        let a = connections.get(peer).expect("registered");
        let idle_at = a.idle_deadline(timeout).expect("no call: a deadline");
        assert!(idle_at >= Instant::now() + timeout - Duration::from_secs(1));
        let call = a.call();
        assert_eq!(a.idle_deadline(timeout), None, "a call in flight: never idle");
        let second = a.call();
        drop(call);
        assert_eq!(a.idle_deadline(timeout), None, "one call still in flight");
        drop(second);
        let after = a.idle_deadline(timeout).expect("the last call ended");
        assert!(after >= idle_at, "the idle time counts from the last call's end");
        // Bytes from the peer hold it for the read grace, even under a shorter timeout.
        a.read();
        let short = a.idle_deadline(Duration::from_millis(1)).unwrap();
        assert!(short >= Instant::now() + READ_GRACE - Duration::from_secs(1));
        assert_eq!(connections.len(), 1);
        drop(reg);
        assert!(connections.is_empty(), "a closed connection leaves the registry");
    }

    #[test]
    fn a_reused_address_keeps_the_newer_connection() {
        let connections = Connections::new();
        let peer: SocketAddr = "127.0.0.1:40001".parse().unwrap();
        let old = connections.open(peer);
        let new = connections.open(peer);
        drop(old);
        assert_eq!(connections.len(), 1, "the newer connection stays");
        assert!(Arc::ptr_eq(&connections.get(peer).unwrap(), &new.activity));
    }
}
