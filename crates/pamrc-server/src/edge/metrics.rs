//! `GET /metrics`: the server's counters in the Prometheus text format (the
//! `prometheus-client` crate).
//!
//! Two kinds of metric: event counters kept as things happen (RPCs by method and code with
//! their latency, skipped steps and open streams by stream kind), and values read from the
//! hubs at scrape time by [`HubCollector`] (session steps and states, rig steps, late steps,
//! watchdog trips), so a session's hot loop pays nothing for them. A 1 Hz [`RateMeter`]
//! turns session step counts into steps/s for the dashboard and for `/metrics`.
//!
//! Names (all prefixed `pamrc_`): `rpc_requests_total{method,code}`,
//! `rpc_duration_seconds{method}`, `stream_skipped_total{stream}`, `open_streams{stream}`,
//! `sessions{state}`, `session_steps_total{session}`, `session_steps_per_second{session}`,
//! `control_latency_seconds{session,quantile}`, `step_start_spread_seconds{session,quantile}`,
//! `session_late_steps_total{session,by}`,
//! `rig_online{rig}`, `rig_steps_seen_total{rig}`, `rig_late_steps_total{rig}`,
//! `rig_watchdog_trips_total{rig}`, `queue_length` (the experiment queue's waiting items as of its scheduler's last round,
//! read from its handle).

use std::collections::BTreeMap;
use std::future::Future;
use std::pin::Pin;
use std::sync::{Arc, Mutex, PoisonError, Weak};
use std::task::{Context, Poll};
use std::time::{Duration, Instant};

use prometheus_client::collector::Collector;
use prometheus_client::encoding::{DescriptorEncoder, EncodeMetric};
use prometheus_client::metrics::counter::{ConstCounter, Counter};
use prometheus_client::metrics::family::Family;
use prometheus_client::metrics::gauge::{ConstGauge, Gauge};
use prometheus_client::metrics::histogram::{exponential_buckets, Histogram};
use prometheus_client::metrics::MetricType;
use prometheus_client::registry::Registry;
use tokio_util::sync::CancellationToken;

use crate::base::model::session_state_name;
use crate::domain::queue::QueueHandle;
use crate::domain::rigs::RigHub;
use crate::domain::sessions::SessionHub;
use pamrc_proto::v1;

/// The stream kinds of `stream_skipped` and `open_streams`, present (at 0) from the start so
/// a dashboard of the metrics sees every series before its first event.
pub const STREAM_KINDS: &[&str] = &[
    "WatchRigs",
    "StreamSamples",
    "StreamSteps",
    "WatchSessions",
    "dashboard_feed",
    "dashboard_session",
    "dashboard_rig",
    "dashboard_overview",
];

/// How often the rate meter samples the sessions' step counts.
pub const RATE_INTERVAL: Duration = Duration::from_secs(1);

type Labels = Vec<(&'static str, String)>;

/// The server's metrics.
#[derive(Debug)]
pub struct Metrics {
    registry: Registry,
    rpc_requests: Family<Labels, Counter>,
    rpc_seconds: Family<Labels, Histogram>,
    stream_skipped: Family<Labels, Counter>,
    open_streams: Family<Labels, Gauge>,
    connections_open: Family<Labels, Gauge>,
    connections_refused: Family<Labels, Counter>,
}

fn rpc_histogram() -> Histogram {
    // 100 µs .. ~6.5 s by factors of 2 (unary calls, and the first message of streams).
    Histogram::new(exponential_buckets(1e-4, 2.0, 17))
}

impl Metrics {
    /// Metrics of a server with `sessions`, `rigs` and `queue`, whose steps/s come from
    /// `rates`.
    pub fn new(
        sessions: &Arc<SessionHub>,
        rigs: &Arc<RigHub>,
        rates: &Arc<RateMeter>,
        queue: &QueueHandle,
    ) -> Arc<Self> {
        let mut registry = Registry::with_prefix("pamrc");
        let rpc_requests = Family::<Labels, Counter>::default();
        let rpc_seconds = Family::<Labels, Histogram>::new_with_constructor(rpc_histogram as fn() -> Histogram);
        let stream_skipped = Family::<Labels, Counter>::default();
        let open_streams = Family::<Labels, Gauge>::default();
        registry.register(
            "rpc_requests",
            "gRPC calls by method and status code (the code of the response headers: a stream that fails later counts as OK)",
            rpc_requests.clone(),
        );
        registry.register(
            "rpc_duration_seconds",
            "Time from a gRPC request to its response headers (the whole call for unary methods), by method",
            rpc_seconds.clone(),
        );
        registry.register(
            "stream_skipped",
            "Steps or samples a stream's reader missed because it read too slowly, by stream kind",
            stream_skipped.clone(),
        );
        registry.register("open_streams", "Streams open now, by stream kind", open_streams.clone());
        let connections_open = Family::<Labels, Gauge>::default();
        let connections_refused = Family::<Labels, Counter>::default();
        registry.register(
            "connections_open",
            "Connections open now, by listener (grpc, http)",
            connections_open.clone(),
        );
        registry.register(
            "connections_refused",
            "Connections closed at accept because the listener or the peer address held its budget, by listener",
            connections_refused.clone(),
        );
        for kind in STREAM_KINDS {
            let labels = vec![("stream", kind.to_string())];
            let _ = stream_skipped.get_or_create(&labels);
            let _ = open_streams.get_or_create(&labels);
        }
        registry.register_collector(Box::new(HubCollector {
            sessions: Arc::downgrade(sessions),
            rigs: Arc::downgrade(rigs),
            rates: Arc::downgrade(rates),
            queue: queue.clone(),
        }));
        Arc::new(Self {
            registry,
            rpc_requests,
            rpc_seconds,
            stream_skipped,
            open_streams,
            connections_open,
            connections_refused,
        })
    }

    /// The open-connections gauge and refusals counter of `listener` (`grpc`, `http`).
    pub fn connections(&self, listener: &str) -> (Gauge, Counter) {
        let labels = vec![("listener", listener.to_string())];
        (
            self.connections_open.get_or_create(&labels).clone(),
            self.connections_refused.get_or_create(&labels).clone(),
        )
    }

    /// The text exposition of every metric.
    pub fn encode(&self) -> Result<String, std::fmt::Error> {
        let mut out = String::new();
        prometheus_client::encoding::text::encode(&mut out, &self.registry)?;
        Ok(out)
    }

    /// A gRPC call to `method` answered with `code` after `elapsed`.
    pub fn rpc(&self, method: &str, code: &str, elapsed: Duration) {
        self.rpc_requests
            .get_or_create(&vec![("method", method.to_string()), ("code", code.to_string())])
            .inc();
        self.rpc_seconds
            .get_or_create(&vec![("method", method.to_string())])
            .observe(elapsed.as_secs_f64());
    }

    /// A reader of a `stream` stream missed `n` items.
    pub fn skipped(&self, stream: &'static str, n: u64) {
        if n > 0 {
            self.stream_skipped
                .get_or_create(&vec![("stream", stream.to_string())])
                .inc_by(n);
        }
    }

    /// Counts an open `stream` stream until the guard is dropped.
    pub fn open_stream(self: &Arc<Self>, stream: &'static str) -> StreamGuard {
        self.open_streams
            .get_or_create(&vec![("stream", stream.to_string())])
            .inc();
        StreamGuard {
            metrics: self.clone(),
            stream,
        }
    }
}

/// Counts one open stream (see [`Metrics::open_stream`]).
#[derive(Debug)]
pub struct StreamGuard {
    metrics: Arc<Metrics>,
    stream: &'static str,
}

impl Drop for StreamGuard {
    fn drop(&mut self) {
        self.metrics
            .open_streams
            .get_or_create(&vec![("stream", self.stream.to_string())])
            .dec();
    }
}

/// Steps per second of every session, sampled every [`RATE_INTERVAL`].
#[derive(Debug, Default)]
pub struct RateMeter {
    rates: Mutex<BTreeMap<String, f64>>,
}

impl RateMeter {
    /// A meter of `sessions`, sampling until `stop` is cancelled (on the current runtime).
    pub fn start(sessions: Arc<SessionHub>, stop: CancellationToken) -> Arc<Self> {
        let meter = Arc::new(Self::default());
        let weak = Arc::downgrade(&meter);
        tokio::spawn(async move {
            let mut last: BTreeMap<String, (Instant, u64)> = BTreeMap::new();
            let mut tick = tokio::time::interval(RATE_INTERVAL);
            tick.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Delay);
            loop {
                tokio::select! {
                    _ = tick.tick() => {}
                    () = stop.cancelled() => break,
                }
                let Some(meter) = weak.upgrade() else { break };
                let now = Instant::now();
                let mut next = BTreeMap::new();
                let mut rates = BTreeMap::new();
                for s in sessions.list() {
                    if let Some((t, steps)) = last.get(&s.session_id) {
                        let dt = now.duration_since(*t).as_secs_f64();
                        if dt > 0.0 {
                            rates.insert(s.session_id.clone(), s.steps.saturating_sub(*steps) as f64 / dt);
                        }
                    }
                    next.insert(s.session_id, (now, s.steps));
                }
                last = next;
                *meter.rates.lock().unwrap_or_else(PoisonError::into_inner) = rates;
            }
        });
        meter
    }

    /// Steps/s of session `id` over the last interval (`None` before two samples).
    pub fn steps_per_s(&self, id: &str) -> Option<f64> {
        self.rates
            .lock()
            .unwrap_or_else(PoisonError::into_inner)
            .get(id)
            .copied()
    }
}

/// Reads the hubs at scrape time.
#[derive(Debug)]
struct HubCollector {
    sessions: Weak<SessionHub>,
    rigs: Weak<RigHub>,
    rates: Weak<RateMeter>,
    queue: QueueHandle,
}

impl Collector for HubCollector {
    fn encode(&self, mut encoder: DescriptorEncoder<'_>) -> Result<(), std::fmt::Error> {
        let m = encoder.encode_descriptor(
            "queue_length",
            "Protocols waiting in the experiment queue (queued, not yet running)",
            None,
            MetricType::Gauge,
        )?;
        ConstGauge::new(i64::try_from(self.queue.queued()).unwrap_or(i64::MAX)).encode(m)?;
        if let Some(sessions) = self.sessions.upgrade() {
            let list = sessions.list();
            let mut states: BTreeMap<&'static str, i64> =
                ["idle", "running", "failed"].into_iter().map(|s| (s, 0)).collect();
            for s in &list {
                *states.entry(session_state_name(s.state)).or_default() += 1;
            }
            let mut m = encoder.encode_descriptor("sessions", "Sessions by state", None, MetricType::Gauge)?;
            for (state, n) in &states {
                ConstGauge::new(*n).encode(m.encode_family(&[("state", *state)])?)?;
            }
            let mut m = encoder.encode_descriptor(
                "session_steps",
                "Steps a session has taken (SessionInfo.steps)",
                None,
                MetricType::Counter,
            )?;
            for s in &list {
                ConstCounter::new(s.steps).encode(m.encode_family(&[("session", s.session_id.as_str())])?)?;
            }
            // Quantiles as the session's thread measured them (SessionInfo.control).
            let timed: Vec<(&str, v1::ControlTiming)> = list
                .iter()
                .filter_map(|s| s.control.map(|c| (s.session_id.as_str(), c)))
                .collect();
            if !timed.is_empty() {
                let mut m = encoder.encode_descriptor(
                    "control_latency_seconds",
                    "Control latency of a session: last sample of step n arrived to the last command of step n+1 put, by quantile (1 = max)",
                    None,
                    MetricType::Gauge,
                )?;
                for (id, c) in &timed {
                    for (q, v) in [
                        ("0.5", c.latency_p50_s),
                        ("0.99", c.latency_p99_s),
                        ("0.999", c.latency_p999_s),
                        ("1", c.latency_max_s),
                    ] {
                        ConstGauge::new(v).encode(m.encode_family(&[("session", *id), ("quantile", q)])?)?;
                    }
                }
                let mut m = encoder.encode_descriptor(
                    "step_start_spread_seconds",
                    "Spread of the step start times a session's rigs reported for one step, by quantile (1 = max)",
                    None,
                    MetricType::Gauge,
                )?;
                for (id, c) in &timed {
                    for (q, v) in [
                        ("0.5", c.start_spread_p50_s),
                        ("0.99", c.start_spread_p99_s),
                        ("1", c.start_spread_max_s),
                    ] {
                        ConstGauge::new(v).encode(m.encode_family(&[("session", *id), ("quantile", q)])?)?;
                    }
                }
                let mut m = encoder.encode_descriptor(
                    "session_late_steps",
                    "Steps of a session its rigs flagged late, by whose making: the server's (it answered later than half the command window) or outside it (a stalled rig host, the network)",
                    None,
                    MetricType::Counter,
                )?;
                for (id, c) in &timed {
                    let server = c.late_steps_server.min(c.late_steps);
                    for (by, v) in [("server", server), ("outside", c.late_steps - server)] {
                        ConstCounter::new(v).encode(m.encode_family(&[("session", *id), ("by", by)])?)?;
                    }
                }
            }
            if let Some(rates) = self.rates.upgrade() {
                let mut m = encoder.encode_descriptor(
                    "session_steps_per_second",
                    "A session's steps per second over the last second",
                    None,
                    MetricType::Gauge,
                )?;
                for s in &list {
                    if let Some(r) = rates.steps_per_s(&s.session_id) {
                        ConstGauge::new(r).encode(m.encode_family(&[("session", s.session_id.as_str())])?)?;
                    }
                }
            }
        }
        if let Some(rigs) = self.rigs.upgrade() {
            let list = rigs.list();
            let id = |r: &v1::RigState| r.info.as_ref().map(|i| i.id.clone()).unwrap_or_default();
            let mut m =
                encoder.encode_descriptor("rig_online", "1 while the rig is present", None, MetricType::Gauge)?;
            for r in &list {
                ConstGauge::new(i64::from(r.online)).encode(m.encode_family(&[("rig", id(r))])?)?;
            }
            type Pick = fn(&v1::RigState) -> u64;
            let counters: [(&str, &str, Pick); 3] = [
                (
                    "rig_steps_seen",
                    "Steps seen on the rig's samples since the server found it",
                    |r| r.steps_seen,
                ),
                ("rig_late_steps", "Of those, steps flagged late", |r| r.late_steps),
                (
                    "rig_watchdog_trips",
                    "Watchdog trips the rig reported since its agent started",
                    |r| r.watchdog_trips,
                ),
            ];
            for (name, help, pick) in counters {
                let mut m = encoder.encode_descriptor(name, help, None, MetricType::Counter)?;
                for r in &list {
                    ConstCounter::new(pick(r)).encode(m.encode_family(&[("rig", id(r))])?)?;
                }
            }
        }
        Ok(())
    }
}

/// A tower layer counting every gRPC call of the server in [`Metrics`].
#[derive(Debug, Clone)]
pub struct RpcMetricsLayer(pub Arc<Metrics>);

impl<S> tower_layer::Layer<S> for RpcMetricsLayer {
    type Service = RpcMetrics<S>;

    fn layer(&self, inner: S) -> Self::Service {
        RpcMetrics {
            inner,
            metrics: self.0.clone(),
        }
    }
}

/// The service of [`RpcMetricsLayer`].
#[derive(Debug, Clone)]
pub struct RpcMetrics<S> {
    inner: S,
    metrics: Arc<Metrics>,
}

type BoxFuture<T> = Pin<Box<dyn Future<Output = T> + Send + 'static>>;

impl<S, B, R> tower_service::Service<http::Request<B>> for RpcMetrics<S>
where
    S: tower_service::Service<http::Request<B>, Response = http::Response<R>>,
    S::Future: Send + 'static,
{
    type Response = S::Response;
    type Error = S::Error;
    type Future = BoxFuture<Result<S::Response, S::Error>>;

    fn poll_ready(&mut self, cx: &mut Context<'_>) -> Poll<Result<(), Self::Error>> {
        self.inner.poll_ready(cx)
    }

    fn call(&mut self, req: http::Request<B>) -> Self::Future {
        let method = req.uri().path().to_string();
        let metrics = self.metrics.clone();
        let started = Instant::now();
        let fut = self.inner.call(req);
        Box::pin(async move {
            let result = fut.await;
            let code = match &result {
                // A trailers-only answer (an error, or an empty stream) has the status in its
                // headers; otherwise it comes in the trailers, after the body: OK so far.
                Ok(resp) => resp
                    .headers()
                    .get("grpc-status")
                    .and_then(|v| v.to_str().ok())
                    .and_then(|v| v.parse::<i32>().ok())
                    .map_or("OK", |c| code_name(tonic::Code::from_i32(c))),
                Err(_) => "TRANSPORT_ERROR",
            };
            metrics.rpc(&method, code, started.elapsed());
            result
        })
    }
}

fn code_name(code: tonic::Code) -> &'static str {
    use tonic::Code as C;
    match code {
        C::Ok => "OK",
        C::Cancelled => "CANCELLED",
        C::Unknown => "UNKNOWN",
        C::InvalidArgument => "INVALID_ARGUMENT",
        C::DeadlineExceeded => "DEADLINE_EXCEEDED",
        C::NotFound => "NOT_FOUND",
        C::AlreadyExists => "ALREADY_EXISTS",
        C::PermissionDenied => "PERMISSION_DENIED",
        C::ResourceExhausted => "RESOURCE_EXHAUSTED",
        C::FailedPrecondition => "FAILED_PRECONDITION",
        C::Aborted => "ABORTED",
        C::OutOfRange => "OUT_OF_RANGE",
        C::Unimplemented => "UNIMPLEMENTED",
        C::Internal => "INTERNAL",
        C::Unavailable => "UNAVAILABLE",
        C::DataLoss => "DATA_LOSS",
        C::Unauthenticated => "UNAUTHENTICATED",
    }
}
