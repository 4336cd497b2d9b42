//! Connection budgets of the two listeners: how many connections each listener and each
//! peer address may hold ([`crate::base::limits::ConnectionLimits`], lowered to the
//! process's file-descriptor limit by [`ConnectionLimits::budget`]), and how long a
//! connection may take to say anything.
//!
//! A gRPC connection with no call in flight for the idle timeout is closed too
//! ([`crate::edge::idle`] tells which).
//!
//! A connection over its budget is accepted and closed at once (the dashboard's gets a 503
//! that says which limit), so the kernel's backlog never fills with it and the descriptor
//! is back immediately. Refusals are logged as one aggregate line per peer and interval,
//! never one line per connection. The gRPC listener's connections must send their first
//! bytes (the HTTP/2 preface, or a TLS ClientHello) within the header timeout; the
//! dashboard's request heads are timed by hyper itself (`edge::web::serve`).
//!
//! [`raise_fd_limit`] lifts the process's soft `RLIMIT_NOFILE` to its hard limit; `pamrc
//! serve` calls it first, and the budget is made from what it returns.

use std::collections::HashMap;
use std::future::Future;
use std::net::{IpAddr, SocketAddr};
use std::pin::Pin;
use std::sync::{Arc, Mutex, PoisonError};
use std::task::{Context, Poll};
use std::time::{Duration, Instant};

use tokio::io::{AsyncRead, AsyncWrite, ReadBuf};
use tokio::net::{TcpListener, TcpStream};

use prometheus_client::metrics::counter::Counter;
use prometheus_client::metrics::gauge::Gauge;

use crate::base::limits::ConnectionLimits;
use crate::edge::idle::{Connections, Registration};

/// Bytes a gRPC connection must have sent within the header timeout: the HTTP/2 client
/// preface (RFC 9113 §3.4) is 24, a TLS ClientHello more.
pub const FIRST_BYTES: usize = 24;
/// Idle time before the kernel probes a connection's peer (SO_KEEPALIVE).
pub const TCP_KEEPALIVE: Duration = Duration::from_secs(60);
/// How often refusals of one peer are logged (as one line with their count).
pub const REFUSAL_LOG_INTERVAL: Duration = Duration::from_secs(10);

/// Why a connection was refused.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Refusal {
    /// The listener holds its maximum.
    Listener {
        /// That maximum.
        max: usize,
    },
    /// The peer address holds its maximum on this listener.
    Peer {
        /// That maximum.
        max: usize,
    },
}

impl Refusal {
    /// What a refused client (or the log) is told.
    pub fn message(&self, listener: &str) -> String {
        match self {
            Self::Listener { max } => format!(
                "the {listener} listener holds its maximum of {max} open connections (max_{listener}_connections, lowered to the fd limit); try again shortly"
            ),
            Self::Peer { max } => format!(
                "your address holds {max} open connections to the {listener} listener, its maximum (max_connections_per_peer): close some first"
            ),
        }
    }
}

#[derive(Default)]
struct Counts {
    total: usize,
    per_peer: HashMap<IpAddr, usize>,
    /// Refusals not yet logged, per peer, and when that peer's last line went out.
    refused: HashMap<IpAddr, (u64, Option<Instant>)>,
    refused_total: u64,
}

/// The open connections of one listener, counted per peer address.
pub struct Budget {
    listener: &'static str,
    max_total: usize,
    max_per_peer: usize,
    counts: Mutex<Counts>,
    /// `pamrc_connections_open` and `pamrc_connections_refused_total` of this listener.
    open_gauge: Gauge,
    refused_counter: Counter,
}

/// One admitted connection's place in its [`Budget`]; freed when dropped.
pub struct Slot {
    budget: Arc<Budget>,
    peer: IpAddr,
}

impl Drop for Slot {
    fn drop(&mut self) {
        let mut c = self.budget.lock();
        c.total = c.total.saturating_sub(1);
        self.budget.open_gauge.dec();
        if let Some(n) = c.per_peer.get_mut(&self.peer) {
            *n -= 1;
            if *n == 0 {
                c.per_peer.remove(&self.peer);
            }
        }
    }
}

impl Budget {
    /// The budget of the listener called `listener` (`grpc`, `http`), counted in `counters`
    /// (open, refused: [`crate::edge::metrics::Metrics::connections`]).
    pub fn new(
        listener: &'static str,
        max_total: usize,
        max_per_peer: usize,
        (open_gauge, refused_counter): (Gauge, Counter),
    ) -> Arc<Self> {
        Arc::new(Self {
            listener,
            max_total,
            max_per_peer,
            counts: Mutex::new(Counts::default()),
            open_gauge,
            refused_counter,
        })
    }

    fn lock(&self) -> std::sync::MutexGuard<'_, Counts> {
        self.counts.lock().unwrap_or_else(PoisonError::into_inner)
    }

    /// A slot for a connection of `peer`, or why not (counted, and logged as an aggregate).
    pub fn admit(self: &Arc<Self>, peer: IpAddr) -> Result<Slot, Refusal> {
        let mut c = self.lock();
        let of_peer = c.per_peer.get(&peer).copied().unwrap_or(0);
        let refusal = if of_peer >= self.max_per_peer {
            Some(Refusal::Peer { max: self.max_per_peer })
        } else if c.total >= self.max_total {
            Some(Refusal::Listener { max: self.max_total })
        } else {
            None
        };
        if let Some(r) = refusal {
            c.refused_total += 1;
            self.refused_counter.inc();
            let now = Instant::now();
            let entry = c.refused.entry(peer).or_insert((0, None));
            entry.0 += 1;
            let due = entry.1.is_none_or(|at| now.duration_since(at) >= REFUSAL_LOG_INTERVAL);
            if due {
                let count = std::mem::take(&mut entry.0);
                entry.1 = Some(now);
                tracing::warn!(
                    listener = self.listener,
                    %peer,
                    refused = count,
                    "refused {count} connection(s) of {peer} since the last line: {}",
                    r.message(self.listener)
                );
            }
            // Forget quiet peers, so that the map stays small under many addresses.
            if c.refused.len() > 4096 {
                c.refused
                    .retain(|_, (n, at)| *n > 0 || at.is_some_and(|t| now.duration_since(t) < REFUSAL_LOG_INTERVAL));
            }
            return Err(r);
        }
        c.total += 1;
        *c.per_peer.entry(peer).or_insert(0) += 1;
        self.open_gauge.inc();
        Ok(Slot {
            budget: self.clone(),
            peer,
        })
    }

    /// Open connections now.
    #[cfg(test)]
    fn open(&self) -> usize {
        self.lock().total
    }

    /// Connections refused since start.
    #[cfg(test)]
    fn refused_total(&self) -> u64 {
        self.lock().refused_total
    }
}

/// A connection with its [`Slot`], which must send [`FIRST_BYTES`] within its deadline.
pub struct Budgeted {
    io: TcpStream,
    _slot: Slot,
    /// Bytes still owed before the deadline, and the deadline; none once they came.
    first: Option<(usize, Pin<Box<tokio::time::Sleep>>)>,
    /// The idle timeout (gRPC): the connection's activity and its timer.
    idle: Option<IdleWatch>,
}

struct IdleWatch {
    registration: Registration,
    timeout: Duration,
    sleep: Pin<Box<tokio::time::Sleep>>,
}

impl Budgeted {
    fn new(io: TcpStream, slot: Slot, first_bytes: Option<Duration>) -> Self {
        Self {
            io,
            _slot: slot,
            first: first_bytes.map(|d| (FIRST_BYTES, Box::pin(tokio::time::sleep(d)))),
            idle: None,
        }
    }

    /// Closes the connection once it had no call in flight for `timeout` (`registration`
    /// is where [`crate::edge::idle::IdleLayer`] counts its calls).
    fn with_idle_timeout(mut self, registration: Registration, timeout: Duration) -> Self {
        self.idle = Some(IdleWatch {
            registration,
            timeout,
            sleep: Box::pin(tokio::time::sleep(timeout)),
        });
        self
    }
}

impl Budgeted {
    /// The TCP stream underneath (socket options).
    pub fn tcp(&self) -> &TcpStream {
        &self.io
    }
}

impl AsyncRead for Budgeted {
    fn poll_read(mut self: Pin<&mut Self>, cx: &mut Context<'_>, buf: &mut ReadBuf<'_>) -> Poll<std::io::Result<()>> {
        let this = &mut *self;
        let before = buf.filled().len();
        let r = Pin::new(&mut this.io).poll_read(cx, buf);
        let got = buf.filled().len() - before;
        if let Some((owed, deadline)) = &mut this.first {
            *owed = owed.saturating_sub(got);
            if *owed == 0 {
                this.first = None;
            } else if r.is_pending() && deadline.as_mut().poll(cx).is_ready() {
                return Poll::Ready(Err(std::io::Error::new(
                    std::io::ErrorKind::TimedOut,
                    "the connection sent too little within the header timeout (a slow client, or a slowloris): closed",
                )));
            }
        }
        if let Some(w) = &mut this.idle {
            let activity = w.registration.activity();
            if got > 0 {
                activity.read();
            }
            if r.is_pending() {
                activity.register_reader(cx);
                if let Some(at) = activity.idle_deadline(w.timeout) {
                    let at = tokio::time::Instant::from_std(at);
                    if w.sleep.deadline() != at {
                        w.sleep.as_mut().reset(at);
                    }
                    if w.sleep.as_mut().poll(cx).is_ready() {
                        return Poll::Ready(Err(std::io::Error::new(
                            std::io::ErrorKind::TimedOut,
                            "no call on the connection for the idle timeout (grpc_idle_timeout_s): closed",
                        )));
                    }
                }
            }
        }
        r
    }
}

impl AsyncWrite for Budgeted {
    fn poll_write(mut self: Pin<&mut Self>, cx: &mut Context<'_>, buf: &[u8]) -> Poll<std::io::Result<usize>> {
        Pin::new(&mut self.io).poll_write(cx, buf)
    }
    fn poll_flush(mut self: Pin<&mut Self>, cx: &mut Context<'_>) -> Poll<std::io::Result<()>> {
        Pin::new(&mut self.io).poll_flush(cx)
    }
    fn poll_shutdown(mut self: Pin<&mut Self>, cx: &mut Context<'_>) -> Poll<std::io::Result<()>> {
        Pin::new(&mut self.io).poll_shutdown(cx)
    }
    fn poll_write_vectored(
        mut self: Pin<&mut Self>,
        cx: &mut Context<'_>,
        bufs: &[std::io::IoSlice<'_>],
    ) -> Poll<std::io::Result<usize>> {
        Pin::new(&mut self.io).poll_write_vectored(cx, bufs)
    }
    fn is_write_vectored(&self) -> bool {
        self.io.is_write_vectored()
    }
}

impl tonic::transport::server::Connected for Budgeted {
    type ConnectInfo = tonic::transport::server::TcpConnectInfo;
    fn connect_info(&self) -> Self::ConnectInfo {
        self.io.connect_info()
    }
}

/// Accepts the next connection of `listener` that fits `budget`, closing those that do not
/// (after `refuse` wrote its answer to them, if any). An accept error (out of descriptors
/// despite the budget, a connection reset before accept) waits a little and goes on.
pub async fn accept(
    listener: &TcpListener,
    budget: &Arc<Budget>,
    first_bytes: Option<Duration>,
    refuse: impl Fn(TcpStream, Refusal),
) -> (Budgeted, SocketAddr) {
    loop {
        match listener.accept().await {
            Ok((tcp, peer)) => match budget.admit(peer.ip()) {
                Ok(slot) => {
                    let _ = tcp.set_nodelay(true);
                    // A peer gone without a FIN is noticed by the kernel too.
                    let keepalive = socket2::TcpKeepalive::new().with_time(TCP_KEEPALIVE);
                    let _ = socket2::SockRef::from(&tcp).set_tcp_keepalive(&keepalive);
                    return (Budgeted::new(tcp, slot, first_bytes), peer);
                }
                Err(r) => refuse(tcp, r),
            },
            Err(e) => {
                // EMFILE/ENFILE: the budget should prevent it; back off so the loop does
                // not spin while descriptors are short.
                tracing::warn!("{} listener: accept failed: {e}", budget.listener);
                tokio::time::sleep(Duration::from_millis(50)).await;
            }
        }
    }
}

/// The incoming connections of the gRPC listener, within `budget`, each owing its first
/// bytes within the header timeout of `limits` and closed after its idle timeout without a
/// call (counted in `connections` by [`crate::edge::idle::IdleLayer`]).
pub fn grpc_incoming(
    listener: TcpListener,
    budget: Arc<Budget>,
    connections: Arc<Connections>,
    limits: &ConnectionLimits,
) -> impl futures::Stream<Item = std::io::Result<Budgeted>> {
    let first = limits.header_timeout();
    let idle_timeout = limits.grpc_idle_timeout();
    futures::stream::unfold((listener, budget), move |(listener, budget)| {
        let connections = Arc::clone(&connections);
        async move {
            let (io, peer) = accept(&listener, &budget, Some(first), |tcp, _| drop(tcp)).await;
            let io = io.with_idle_timeout(connections.open(peer), idle_timeout);
            Some((Ok(io), (listener, budget)))
        }
    })
}

/// The open-file limits (soft, hard) of the process, if they can be read.
#[cfg(unix)]
fn nofile() -> Option<libc::rlimit> {
    let mut lim = libc::rlimit {
        rlim_cur: 0,
        rlim_max: 0,
    };
    // SAFETY: getrlimit writes one rlimit struct we own.
    (unsafe { libc::getrlimit(libc::RLIMIT_NOFILE, &mut lim) } == 0).then_some(lim)
}

/// Raises the soft limit of open files to the hard limit; returns the soft limit now in
/// force (what the connection budget is made for). Never fails: when the limit cannot be
/// read it returns 1024 (the common default), and a refusal to raise leaves it as it was.
pub fn raise_fd_limit() -> u64 {
    #[cfg(unix)]
    {
        let Some(mut lim) = nofile() else {
            return 1024;
        };
        if lim.rlim_cur < lim.rlim_max {
            let raised = libc::rlimit {
                rlim_cur: lim.rlim_max,
                rlim_max: lim.rlim_max,
            };
            // SAFETY: setrlimit reads one rlimit struct we own.
            if unsafe { libc::setrlimit(libc::RLIMIT_NOFILE, &raised) } == 0 {
                lim.rlim_cur = lim.rlim_max;
            } else {
                tracing::warn!(
                    "cannot raise the open-file limit from {} to its hard limit {}: {}",
                    lim.rlim_cur,
                    lim.rlim_max,
                    std::io::Error::last_os_error()
                );
            }
        }
        lim.rlim_cur
    }
    #[cfg(not(unix))]
    {
        1024
    }
}

/// The soft limit of open files now in force (1024 when it cannot be read).
pub fn fd_limit() -> u64 {
    #[cfg(unix)]
    {
        nofile().map_or(1024, |l| l.rlim_cur)
    }
    #[cfg(not(unix))]
    {
        1024
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_peer_gets_its_share_and_the_listener_its_total() {
        let (open, refused) = (Gauge::default(), Counter::default());
        let b = Budget::new("http", 3, 2, (open.clone(), refused.clone()));
        let (a, c) = ("10.0.0.1".parse().unwrap(), "10.0.0.2".parse().unwrap());
        let s1 = b.admit(a).unwrap();
        let _s2 = b.admit(a).unwrap();
        assert_eq!(b.admit(a).err(), Some(Refusal::Peer { max: 2 }));
        let _s3 = b.admit(c).unwrap();
        assert_eq!(b.admit(c).err(), Some(Refusal::Listener { max: 3 }));
        assert_eq!((b.open(), b.refused_total()), (3, 2));
        assert_eq!((open.get(), refused.get()), (3, 2));
        drop(s1);
        assert_eq!(open.get(), 2);
        let _s4 = b.admit(a).unwrap();
        assert!(Refusal::Peer { max: 2 }
            .message("http")
            .contains("max_connections_per_peer"));
    }

    #[test]
    fn the_fd_limit_is_raised_to_the_hard_limit() {
        let now = raise_fd_limit();
        assert_eq!(now, fd_limit());
        assert!(now >= 64, "{now}");
    }
}
