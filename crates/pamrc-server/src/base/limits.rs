//! Every cost limit of the server, in one place: a named default with the reason beside it,
//! each overridable by a `pamrc serve` flag (the flag is the field name with dashes).
//!
//! The rule: every request has a cost bound derived from its parameters before any work
//! starts (the gRPC edge's admission checks each request type against these), long work
//! runs on the bounded job pool (`state::jobs`), and the message size of every method is
//! bounded before its body is read (the edge's message-size layer). A refusal names the
//! limit, the value and the flag; it never echoes more than [`ECHO_CHARS`] characters of
//! client input.
//!
//! Per-caller limits (request rate, concurrent jobs, open streams) count in
//! [`super::quota`], keyed by the caller's name.

use crate::base::error::ApiError;

/// How long requests still open after the shutdown signal may take to finish (unary calls
/// in flight, whose jobs are cancelled at the signal; streams end at once) before their
/// connections are closed; the queue waits as long for its running items' outcomes. With
/// the sessions' stop and the zenoh close, the process is gone within 2 s of SIGTERM.
pub const SHUTDOWN_DRAIN: std::time::Duration = std::time::Duration::from_millis(750);

/// Most characters of client input a message echoes ([`clip`]).
pub const ECHO_CHARS: usize = 100;

/// Steps of one phase: a day of a realtime rig at τ = 0.1 s. A phase's signals are generated
/// in full before it is queued (8 bytes per step and rig).
pub const MAX_PHASE_STEPS: u64 = 864_000;
/// Steps of one Run/RunProtocol request, all phases together: ~2.3 days at τ = 0.1 s (the
/// paper's longest protocol, the 100 → 250 N sweep, has ~70,000).
pub const MAX_REQUEST_STEPS: u64 = 2_000_000;
/// Phases of one request (the paper's protocols have fewer than 50).
pub const MAX_PHASES: usize = 256;
/// Steps queued in one session at once (running + queued): what `Run(wait = false)` can pile
/// up; each queued step holds its drive values in memory.
pub const MAX_QUEUED_STEPS: u64 = 4_000_000;
/// Longest τ of a rig reset, s: a simulated step integrates τ/dt sub-steps in one go (10⁵ at
/// dt = 1e-4 s, ~4 ms) and a realtime step holds its session thread for τ (the paper: 0.1 s).
pub const MAX_TAU_S: f64 = 10.0;
/// Largest Rössler sample interval, time units: 10³ RK4 steps per sample (spec 4 samples
/// every 0.5; the attractor's period is ~6). The science core refuses beyond 100.
pub const MAX_ROSSLER_SAMPLE_INTERVAL: f64 = 10.0;
/// Signal values generated or sent in one request, all phases and rigs together (8 bytes
/// each: 32 MB).
pub const MAX_SIGNAL_VALUES: u64 = 4_000_000;
/// Elementary iterations to generate the signals of one request (a value each, or a
/// Rössler RK4 step): ~1 s of CPU.
pub const MAX_SIGNAL_WORK: u64 = 50_000_000;
/// IPC work of one request, multiply-adds (T·N·(N + bases + surrogates·patterns), see
/// `IpcParams::work`): ~10-30 s on two cores. The paper's Table 1 case (10⁵ × 20 states,
/// 915 bases, 200 surrogates) is ~10¹⁰.
pub const MAX_IPC_WORK: u64 = 200_000_000_000;
/// Surrogates per degree pattern of one IPC request (Kubota uses 200).
pub const MAX_IPC_SURROGATES: u64 = 10_000;
/// Values of one uploaded state matrix or input series (8 bytes each: 32 MB; e.g. 200,000
/// steps of the paper's 20 state variables).
pub const MAX_UPLOAD_VALUES: u64 = 4_000_000;
/// Rows of a recording one analysis request may read (streamed; this bounds its time).
pub const MAX_ANALYSIS_ROWS: u64 = 10_000_000;
/// Values one analysis reply may carry (bifurcation branches; 8 MB).
pub const MAX_ANALYSIS_VALUES: u64 = 1_000_000;
/// Length of an id (session, rig, recording, sensor name), characters.
pub const MAX_ID_LEN: usize = 128;
/// Length of a label or any other free text field of a request, characters.
pub const MAX_LABEL_LEN: usize = 256;
/// Rigs of one session (multi-PAM arms have a handful).
pub const MAX_RIGS_PER_SESSION: usize = 16;
/// State dimension D of a session (sensors × L × rigs): each step updates D × D Gram
/// matrices and training solves D × D systems (512: 2 MB per matrix; the paper's D is 20).
pub const MAX_STATE_DIM: usize = 512;
/// Online readout learning (a phase's `online`), multiply-adds per second at the rigs'
/// nominal step rate 1/τ: one update's count ([`pamrc_core::reservoir::online::UpdateCost`],
/// O(D²) for RLS) divided by its every_steps and by τ. 5·10⁷ is a few per cent of one core
/// of the 2-core reference machine (benches/README.md, "Online learning"): RLS at every step
/// of a τ = 0.01 s session up to D ≈ 500, of the paper's τ = 0.1 s session at any D this
/// server admits.
pub const MAX_ONLINE_WORK_PER_S: f64 = 5e7;
/// Readout snapshots a session keeps (GetReadout `version`): the newest this many; each is
/// D × K + K values (at most 512 × 16 + 16: 66 KB).
pub const MAX_READOUT_SNAPSHOTS: usize = 64;
/// An online phase keeps a snapshot of the readout every this many steps (and at its end).
pub const READOUT_SNAPSHOT_EVERY_STEPS: u64 = 1_000;
/// Sessions of one server (each is a thread with its rigs' leases and, if recording, a
/// writer thread).
pub const MAX_SESSIONS: usize = 256;
/// Message size of control calls (everything that carries no data), bytes.
pub const MAX_CONTROL_MESSAGE_BYTES: usize = 64 << 10;
/// Message size of Run/RunProtocol and Queue.Submit (explicit sequences: up to
/// MAX_SIGNAL_VALUES doubles).
pub const MAX_RUN_MESSAGE_BYTES: usize = 40 << 20;
/// Message size of ComputeIpc (uploaded states and input: up to MAX_UPLOAD_VALUES doubles
/// each).
pub const MAX_UPLOAD_MESSAGE_BYTES: usize = 80 << 20;
/// Message size of PutReadout (a readout document of D × K weights as JSON).
pub const MAX_READOUT_MESSAGE_BYTES: usize = 4 << 20;
/// Requests per second of one caller (token bucket refill rate).
pub const RATE_PER_S: f64 = 200.0;
/// Requests one caller may make in a burst (token bucket size).
pub const RATE_BURST: f64 = 400.0;
/// `Rigs.StepRig` calls per second of one caller (their own bucket, a second of them its
/// burst): a lockstep experiment through the server (`pamrc experiment --server-rig`) steps
/// a held rig once per call, thousands of times a second, and each call costs one twin step
/// (~42 µs), so the request rate above would stall it; this bounds a flood at about one core
/// of twin steps.
pub const STEP_RATE_PER_S: f64 = 20_000.0;
/// Threads of the job pool for long work (IPC, analysis, export, resets, training); 0 = one
/// per core.
pub const JOB_THREADS: usize = 0;
/// Long jobs (running or waiting) of one caller.
pub const MAX_JOBS_PER_CALLER: usize = 2;
/// Long jobs (running or waiting) of the whole server.
pub const MAX_QUEUED_JOBS: usize = 64;
/// Open server streams (StreamSteps, StreamSamples, WatchRigs, RunProtocol, export) of one
/// caller; each holds a task and a bounded buffer.
pub const MAX_STREAMS_PER_CALLER: usize = 64;

// ---- connection budgets (both listeners) ------------------------------------------------
// A connection costs a file descriptor and its buffers before any request is read, so the
// request limits above cannot bound it: these do, per listener and per peer address.

/// Open connections of the gRPC listener (each an fd and ~100 kB of HTTP/2 buffers; a lab
/// has tens of clients). The fd budget may lower it ([`ConnectionLimits::budget`]).
pub const MAX_GRPC_CONNECTIONS: usize = 4096;
/// Open connections of the dashboard listener (a browser opens up to 6 per origin: ~170
/// viewers). The fd budget may lower it.
pub const MAX_HTTP_CONNECTIONS: usize = 1024;
/// Open connections of one peer address on each listener: a browser holds up to 6, a
/// client process 1-2; a lab behind one NAT address may need more (raise it there).
pub const MAX_CONNECTIONS_PER_PEER: usize = 128;
/// A connection's request head (HTTP/1.1) or first bytes (the HTTP/2 preface, a TLS
/// ClientHello) must arrive within this, s; also how long an idle dashboard connection is
/// kept (hyper times both alike; browsers and Node close theirs sooner). A slowloris (a byte
/// every few seconds) is cut after it; hyper's own default, nginx's is 60 s.
pub const HEADER_TIMEOUT_S: f64 = 30.0;
/// A gRPC connection with no call in flight for this long is closed, s: a client that
/// opened connections and walked away gives their descriptors back (its channel reconnects
/// on its next call). The server's keepalive pings do not count as calls; grpc-go and
/// envoy offer the same (`MaxConnectionIdle`, `idle_timeout`), envoy's default is 1 h.
pub const GRPC_IDLE_TIMEOUT_S: f64 = 300.0;
/// Concurrent HTTP/2 streams of one gRPC connection (each a task; a client's open streams
/// are also bounded per caller by [`MAX_STREAMS_PER_CALLER`]).
pub const MAX_STREAMS_PER_CONNECTION: u32 = 256;
/// Bytes of request headers of one gRPC call (HTTP/2 header list): a key is 50 bytes, so
/// this admits any honest call and lets an oversized `authorization` reach the auth layer,
/// which refuses that one call (UNAUTHENTICATED) instead of hyper's 431 or GOAWAY.
pub const MAX_HEADER_LIST_BYTES: u32 = 256 << 10;
/// File descriptors kept out of the connection budget for everything else the process
/// opens: recordings, the state store, zenoh's sockets, logs (at most a quarter of the limit).
pub const RESERVED_FDS: u64 = 256;

/// The connection budgets of one server; [`ConnectionLimits::default`] is the constants above.
#[derive(Debug, Clone, PartialEq)]
pub struct ConnectionLimits {
    /// [`MAX_GRPC_CONNECTIONS`].
    pub max_grpc_connections: usize,
    /// [`MAX_HTTP_CONNECTIONS`].
    pub max_http_connections: usize,
    /// [`MAX_CONNECTIONS_PER_PEER`].
    pub max_connections_per_peer: usize,
    /// [`HEADER_TIMEOUT_S`].
    pub header_timeout_s: f64,
    /// [`MAX_STREAMS_PER_CONNECTION`].
    pub max_streams_per_connection: u32,
    /// [`GRPC_IDLE_TIMEOUT_S`].
    pub grpc_idle_timeout_s: f64,
}

impl Default for ConnectionLimits {
    fn default() -> Self {
        Self {
            max_grpc_connections: MAX_GRPC_CONNECTIONS,
            max_http_connections: MAX_HTTP_CONNECTIONS,
            max_connections_per_peer: MAX_CONNECTIONS_PER_PEER,
            header_timeout_s: HEADER_TIMEOUT_S,
            max_streams_per_connection: MAX_STREAMS_PER_CONNECTION,
            grpc_idle_timeout_s: GRPC_IDLE_TIMEOUT_S,
        }
    }
}

/// What the listeners may hold at once, after the process's file-descriptor limit.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ConnectionBudget {
    /// Open connections of the gRPC listener.
    pub grpc: usize,
    /// Open connections of the dashboard listener.
    pub http: usize,
    /// Open connections of one peer address, on each listener.
    pub per_peer: usize,
    /// The fd limit the budget was made for.
    pub fd_limit: u64,
}

impl ConnectionLimits {
    /// Checks the limits themselves.
    pub fn check(&self) -> Result<(), String> {
        for (name, v) in [
            ("max_grpc_connections", self.max_grpc_connections as u64),
            ("max_http_connections", self.max_http_connections as u64),
            ("max_connections_per_peer", self.max_connections_per_peer as u64),
            ("max_streams_per_connection", u64::from(self.max_streams_per_connection)),
        ] {
            if v == 0 {
                return Err(format!("limit {name} must be at least 1"));
            }
        }
        let t = self.header_timeout_s;
        if !(t.is_finite() && (0.1..=3600.0).contains(&t)) {
            return Err(format!(
                "limit header_timeout_s must be between 0.1 and 3600 s, got {t}"
            ));
        }
        let t = self.grpc_idle_timeout_s;
        if !(t.is_finite() && (0.1..=86_400.0).contains(&t)) {
            return Err(format!(
                "limit grpc_idle_timeout_s must be between 0.1 and 86400 s (a day), got {t}"
            ));
        }
        Ok(())
    }

    /// The gRPC idle timeout as a duration.
    pub fn grpc_idle_timeout(&self) -> std::time::Duration {
        std::time::Duration::from_secs_f64(self.grpc_idle_timeout_s)
    }

    /// The header timeout as a duration.
    pub fn header_timeout(&self) -> std::time::Duration {
        std::time::Duration::from_secs_f64(self.header_timeout_s)
    }

    /// The budget under a limit of `fd_limit` open files: [`RESERVED_FDS`] (at most a quarter
    /// of the limit) stay for the rest of the process; of the remainder, the dashboard gets at
    /// most a third and gRPC at most the other two thirds, so neither listener can take the
    /// descriptors the other needs, and both together cannot take the process's own.
    pub fn budget(&self, fd_limit: u64) -> ConnectionBudget {
        let reserve = RESERVED_FDS.min(fd_limit / 4);
        let free = fd_limit.saturating_sub(reserve);
        let share = |part: u64| usize::try_from(part).unwrap_or(usize::MAX).max(1);
        let http = self.max_http_connections.min(share(free / 3));
        let grpc = self.max_grpc_connections.min(share(free - free / 3));
        ConnectionBudget {
            grpc,
            http,
            per_peer: self.max_connections_per_peer,
            fd_limit,
        }
    }
}

/// The limits of one server; [`Limits::default`] is the constants above.
#[derive(Debug, Clone, PartialEq)]
pub struct Limits {
    /// [`MAX_PHASE_STEPS`].
    pub max_phase_steps: u64,
    /// [`MAX_REQUEST_STEPS`].
    pub max_request_steps: u64,
    /// [`MAX_PHASES`].
    pub max_phases: usize,
    /// [`MAX_QUEUED_STEPS`].
    pub max_queued_steps: u64,
    /// [`MAX_TAU_S`].
    pub max_tau_s: f64,
    /// [`MAX_ROSSLER_SAMPLE_INTERVAL`].
    pub max_rossler_sample_interval: f64,
    /// [`MAX_SIGNAL_VALUES`].
    pub max_signal_values: u64,
    /// [`MAX_SIGNAL_WORK`].
    pub max_signal_work: u64,
    /// [`MAX_IPC_WORK`].
    pub max_ipc_work: u64,
    /// [`MAX_IPC_SURROGATES`].
    pub max_ipc_surrogates: u64,
    /// [`MAX_UPLOAD_VALUES`].
    pub max_upload_values: u64,
    /// [`MAX_ANALYSIS_ROWS`].
    pub max_analysis_rows: u64,
    /// [`MAX_ANALYSIS_VALUES`].
    pub max_analysis_values: u64,
    /// [`MAX_ID_LEN`].
    pub max_id_len: usize,
    /// [`MAX_LABEL_LEN`].
    pub max_label_len: usize,
    /// [`MAX_RIGS_PER_SESSION`].
    pub max_rigs_per_session: usize,
    /// [`MAX_STATE_DIM`].
    pub max_state_dim: usize,
    /// [`MAX_ONLINE_WORK_PER_S`].
    pub max_online_work_per_s: f64,
    /// [`MAX_READOUT_SNAPSHOTS`].
    pub max_readout_snapshots: usize,
    /// [`READOUT_SNAPSHOT_EVERY_STEPS`].
    pub readout_snapshot_every_steps: u64,
    /// [`MAX_SESSIONS`].
    pub max_sessions: usize,
    /// [`MAX_CONTROL_MESSAGE_BYTES`].
    pub max_control_message_bytes: usize,
    /// [`MAX_RUN_MESSAGE_BYTES`].
    pub max_run_message_bytes: usize,
    /// [`MAX_UPLOAD_MESSAGE_BYTES`].
    pub max_upload_message_bytes: usize,
    /// [`MAX_READOUT_MESSAGE_BYTES`].
    pub max_readout_message_bytes: usize,
    /// [`RATE_PER_S`].
    pub rate_per_s: f64,
    /// [`RATE_BURST`].
    pub rate_burst: f64,
    /// [`STEP_RATE_PER_S`].
    pub step_rate_per_s: f64,
    /// [`JOB_THREADS`].
    pub job_threads: usize,
    /// [`MAX_JOBS_PER_CALLER`].
    pub max_jobs_per_caller: usize,
    /// [`MAX_QUEUED_JOBS`].
    pub max_queued_jobs: usize,
    /// [`MAX_STREAMS_PER_CALLER`].
    pub max_streams_per_caller: usize,
}

impl Default for Limits {
    fn default() -> Self {
        Self {
            max_phase_steps: MAX_PHASE_STEPS,
            max_request_steps: MAX_REQUEST_STEPS,
            max_phases: MAX_PHASES,
            max_queued_steps: MAX_QUEUED_STEPS,
            max_tau_s: MAX_TAU_S,
            max_rossler_sample_interval: MAX_ROSSLER_SAMPLE_INTERVAL,
            max_signal_values: MAX_SIGNAL_VALUES,
            max_signal_work: MAX_SIGNAL_WORK,
            max_ipc_work: MAX_IPC_WORK,
            max_ipc_surrogates: MAX_IPC_SURROGATES,
            max_upload_values: MAX_UPLOAD_VALUES,
            max_analysis_rows: MAX_ANALYSIS_ROWS,
            max_analysis_values: MAX_ANALYSIS_VALUES,
            max_id_len: MAX_ID_LEN,
            max_label_len: MAX_LABEL_LEN,
            max_rigs_per_session: MAX_RIGS_PER_SESSION,
            max_state_dim: MAX_STATE_DIM,
            max_online_work_per_s: MAX_ONLINE_WORK_PER_S,
            max_readout_snapshots: MAX_READOUT_SNAPSHOTS,
            readout_snapshot_every_steps: READOUT_SNAPSHOT_EVERY_STEPS,
            max_sessions: MAX_SESSIONS,
            max_control_message_bytes: MAX_CONTROL_MESSAGE_BYTES,
            max_run_message_bytes: MAX_RUN_MESSAGE_BYTES,
            max_upload_message_bytes: MAX_UPLOAD_MESSAGE_BYTES,
            max_readout_message_bytes: MAX_READOUT_MESSAGE_BYTES,
            rate_per_s: RATE_PER_S,
            rate_burst: RATE_BURST,
            step_rate_per_s: STEP_RATE_PER_S,
            job_threads: JOB_THREADS,
            max_jobs_per_caller: MAX_JOBS_PER_CALLER,
            max_queued_jobs: MAX_QUEUED_JOBS,
            max_streams_per_caller: MAX_STREAMS_PER_CALLER,
        }
    }
}

impl Limits {
    /// Checks the limits themselves (a flag of 0 where that makes no sense).
    pub fn check(&self) -> Result<(), String> {
        let positive = [
            ("max_phase_steps", self.max_phase_steps),
            ("max_request_steps", self.max_request_steps),
            ("max_phases", self.max_phases as u64),
            ("max_queued_steps", self.max_queued_steps),
            ("max_signal_values", self.max_signal_values),
            ("max_signal_work", self.max_signal_work),
            ("max_ipc_work", self.max_ipc_work),
            ("max_ipc_surrogates", self.max_ipc_surrogates),
            ("max_upload_values", self.max_upload_values),
            ("max_analysis_rows", self.max_analysis_rows),
            ("max_analysis_values", self.max_analysis_values),
            ("max_id_len", self.max_id_len as u64),
            ("max_label_len", self.max_label_len as u64),
            ("max_rigs_per_session", self.max_rigs_per_session as u64),
            ("max_state_dim", self.max_state_dim as u64),
            ("max_readout_snapshots", self.max_readout_snapshots as u64),
            ("readout_snapshot_every_steps", self.readout_snapshot_every_steps),
            ("max_sessions", self.max_sessions as u64),
            ("max_control_message_bytes", self.max_control_message_bytes as u64),
            ("max_run_message_bytes", self.max_run_message_bytes as u64),
            ("max_upload_message_bytes", self.max_upload_message_bytes as u64),
            ("max_readout_message_bytes", self.max_readout_message_bytes as u64),
            ("max_jobs_per_caller", self.max_jobs_per_caller as u64),
            ("max_queued_jobs", self.max_queued_jobs as u64),
            ("max_streams_per_caller", self.max_streams_per_caller as u64),
        ];
        if let Some((name, _)) = positive.iter().find(|(_, v)| *v == 0) {
            return Err(format!("limit {name} must be at least 1"));
        }
        for (name, v) in [
            ("max_tau_s", self.max_tau_s),
            ("max_rossler_sample_interval", self.max_rossler_sample_interval),
            ("rate_per_s", self.rate_per_s),
            ("rate_burst", self.rate_burst),
            ("step_rate_per_s", self.step_rate_per_s),
            ("max_online_work_per_s", self.max_online_work_per_s),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return Err(format!("limit {name} must be a finite number > 0, got {v}"));
            }
        }
        if self.rate_burst < 1.0 {
            return Err("limit rate_burst must be at least 1 (one request)".into());
        }
        Ok(())
    }

    /// The message size limit of gRPC method `path` (`/pamrc.v1.Service/Method`), bytes.
    pub fn message_bytes(&self, path: &str) -> usize {
        match path {
            // A queued protocol carries what RunProtocol does (explicit sequences as long as
            // the step limits allow); its cost is bounded by the same admission.
            "/pamrc.v1.Sessions/Run" | "/pamrc.v1.Sessions/RunProtocol" | "/pamrc.v1.Queue/Submit" => {
                self.max_run_message_bytes
            }
            "/pamrc.v1.Analysis/ComputeIpc" => self.max_upload_message_bytes,
            "/pamrc.v1.Readouts/PutReadout" => self.max_readout_message_bytes,
            _ => self.max_control_message_bytes,
        }
    }

    /// The largest message any method takes (the services' decoding limit behind the
    /// per-method check).
    pub fn largest_message_bytes(&self) -> usize {
        self.max_control_message_bytes
            .max(self.max_run_message_bytes)
            .max(self.max_upload_message_bytes)
            .max(self.max_readout_message_bytes)
    }
}

/// `s`, cut to [`ECHO_CHARS`] characters (`…` and the full length after a cut): what an
/// error message may quote of client input.
pub fn clip(s: &str) -> String {
    match s.char_indices().nth(ECHO_CHARS) {
        None => s.to_string(),
        Some((cut, _)) => format!("{}… ({} characters)", &s[..cut], s.chars().count()),
    }
}

/// The flag of limit `name` (`max_phase_steps` → `--max-phase-steps`).
pub fn flag(name: &str) -> String {
    format!("--{}", name.replace('_', "-"))
}

/// INVALID_ARGUMENT: `what` = `value` exceeds limit `name` = `limit`.
pub fn over(what: &str, value: impl std::fmt::Display, name: &str, limit: impl std::fmt::Display) -> ApiError {
    ApiError::InvalidArgument(format!(
        "{what} = {value} exceeds the limit {name} = {limit} (pamrc serve {})",
        flag(name)
    ))
}

/// RESOURCE_EXHAUSTED: `what` = `value` exceeds limit `name` = `limit`; `hint` says what to do.
pub fn exhausted(
    what: &str,
    value: impl std::fmt::Display,
    name: &str,
    limit: impl std::fmt::Display,
    hint: &str,
) -> ApiError {
    ApiError::ResourceExhausted(format!(
        "{what} = {value} exceeds the limit {name} = {limit} (pamrc serve {}); {hint}",
        flag(name)
    ))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn clip_keeps_a_hundred_characters() {
        assert_eq!(clip("abc"), "abc");
        let long = "é".repeat(20_000);
        let c = clip(&long);
        assert!(
            c.starts_with(&"é".repeat(100)) && c.ends_with("(20000 characters)"),
            "{c}"
        );
        assert!(c.chars().count() < 130);
    }

    #[test]
    fn defaults_are_valid_and_every_method_has_a_size() {
        let l = Limits::default();
        l.check().unwrap();
        assert_eq!(
            l.message_bytes("/pamrc.v1.Sessions/GetSession"),
            MAX_CONTROL_MESSAGE_BYTES
        );
        assert_eq!(
            l.message_bytes("/pamrc.v1.Analysis/ComputeIpc"),
            MAX_UPLOAD_MESSAGE_BYTES
        );
        assert!(l.largest_message_bytes() >= MAX_RUN_MESSAGE_BYTES);
        assert!(Limits {
            max_phases: 0,
            ..l.clone()
        }
        .check()
        .is_err());
        assert!(Limits {
            rate_per_s: f64::NAN,
            ..l
        }
        .check()
        .is_err());
    }

    #[test]
    fn the_fd_budget_keeps_a_reserve_and_never_lets_one_listener_take_the_other_s_share() {
        let l = ConnectionLimits::default();
        l.check().unwrap();
        // The systemd default soft limit: 256 reserved, 256 for HTTP, 512 for gRPC.
        let b = l.budget(1024);
        assert_eq!((b.grpc, b.http, b.per_peer), (512, 256, MAX_CONNECTIONS_PER_PEER));
        assert!(b.grpc + b.http + 256 <= 1024);
        // A large limit: the configured maxima.
        let b = l.budget(1 << 20);
        assert_eq!((b.grpc, b.http), (MAX_GRPC_CONNECTIONS, MAX_HTTP_CONNECTIONS));
        // A tiny one: a quarter reserved, still at least one each.
        let b = l.budget(8);
        assert_eq!((b.grpc, b.http), (4, 2));
        assert_eq!(l.budget(0).grpc, 1);
        for bad in [0.0, f64::NAN, 1e9] {
            let e = ConnectionLimits {
                header_timeout_s: bad,
                ..l.clone()
            }
            .check()
            .unwrap_err();
            assert!(e.contains("header_timeout_s"), "{e}");
            let e = ConnectionLimits {
                grpc_idle_timeout_s: bad,
                ..l.clone()
            }
            .check()
            .unwrap_err();
            assert!(e.contains("grpc_idle_timeout_s"), "{e}");
        }
        let e = ConnectionLimits {
            max_connections_per_peer: 0,
            ..l
        }
        .check()
        .unwrap_err();
        assert!(e.contains("max_connections_per_peer"), "{e}");
    }
}
