//! # The gRPC edge: the tonic services over [`App`]
//!
//! Every handler starts with one preamble ([`Api::begin`]): the caller's rate limit and the
//! request's cost bound (`admission`), the targets noted for the audit log, and on whose
//! behalf the call acts ([`Acting`]); then it calls a use case of [`App`] (or reads a hub)
//! and maps the [`ApiError`] it may return once ([`status_of`]).
//!
//! # Layout
//!
//! - one file per service: `rigs`, `sessions`, `readouts`, `analysis`, `recordings`,
//!   `admin`, `queue`, `bookings`.
//! - [`admission`]: the cost bound of each request type, checked before any work.
//! - [`msgsize`]: the message size of each method, checked before the body is read.
//! - [`auth_layer`]: the tower layer that authenticates, authorizes and audits every call,
//!   and ends the streams of a revoked key; [`rules`]: every RPC's minimum role and scope.
//! - [`caller`]: who a request comes from (the key of per-caller limits), its display name.
//! - [`streams`]: server streams that end with the truth; `StreamSteps` from a recorded step.
//!
//! **Architecture invariant:** `impl` of the tonic service traits lives here and nowhere
//! else (`tests/layering.rs`); the handlers only wire a request to a use case.

mod admin;
pub mod admission;
mod analysis;
pub mod auth_layer;
mod bookings;
pub mod caller;
pub mod msgsize;
mod queue;
mod readouts;
mod recordings;
mod rigs;
pub mod rules;
mod sessions;
pub mod streams;

use std::pin::Pin;
use std::sync::Arc;

use tokio_stream::Stream;
use tonic::metadata::MetadataValue;
use tonic::{Request, Status};

use crate::base::error::ApiError;
use crate::base::limits::Limits;
use crate::base::model::Principal;
use crate::base::quota::{Held, PerCaller, RateLimiter, RateRefusal};
use crate::domain::{Acting, App};
use crate::edge::metrics::Metrics;
use admission::Admit;
use auth_layer::AuditNote;

pub use admin::code_name;

/// Events buffered per server stream.
const STREAM_BUFFER: usize = 256;
/// Bytes per chunk of an exported recording.
pub const EXPORT_CHUNK: usize = 1 << 20;
/// Metadata entry of a rate refusal: milliseconds until the caller may retry.
pub const RETRY_AFTER_MS: &str = "retry-after-ms";

type BoxStream<T> = Pin<Box<dyn Stream<Item = Result<T, Status>> + Send + 'static>>;

/// The gRPC status of an error: its code's ([`crate::base::error::ErrorCode::grpc`]), with the
/// message cut to what a header carries. The one mapping of the gRPC edge.
pub fn status_of(e: ApiError) -> Status {
    Status::new(e.code().grpc(), e.message())
}

impl From<ApiError> for Status {
    fn from(e: ApiError) -> Self {
        status_of(e)
    }
}

/// RESOURCE_EXHAUSTED with `retry-after-ms`.
fn rate_status(r: RateRefusal) -> Status {
    let ms = r.retry_after_ms;
    let mut status = status_of(r.into());
    if let Ok(v) = MetadataValue::try_from(ms.to_string()) {
        status.metadata_mut().insert(RETRY_AFTER_MS, v);
    }
    status
}

/// The principal of a request (put there by the auth layer).
pub fn principal<T>(req: &Request<T>) -> Result<Arc<Principal>, Status> {
    req.extensions()
        .get::<Arc<Principal>>()
        .cloned()
        .ok_or_else(|| Status::internal("the request has no principal: the auth layer is not installed"))
}

/// What a call acts on: what the audit log notes, and whose behalf it acts on.
#[derive(Debug, Clone, Copy)]
pub enum Target<'a> {
    /// Nothing of anyone's (a read): the caller acts as itself, nothing is noted.
    Nothing,
    /// Session `id`: noted; an admin acts as its owner.
    Session(&'a str),
    /// The grant of rig `id`: noted; an admin acts as its holder.
    Grant(&'a str),
    /// These ids, noted; the caller acts as itself.
    Ids(&'a [&'a str]),
}

/// A call after its preamble.
pub struct Call {
    /// Who it comes from, for the per-caller limits (jobs, streams).
    pub caller: String,
    /// On whose behalf it acts.
    pub acting: Acting,
    note: AuditNote,
}

impl Call {
    /// The caller.
    pub fn principal(&self) -> &Arc<Principal> {
        &self.acting.principal
    }

    /// Notes more target ids for the audit log (ids the call made: a new session, ...).
    pub fn note<S: AsRef<str>>(&self, ids: impl IntoIterator<Item = S>) {
        self.note.add(ids);
    }
}

/// The state of every service: the domain's [`App`] and what only the gRPC edge counts.
#[derive(Clone)]
pub struct Api {
    /// The server's state and use cases.
    pub app: App,
    /// Counters of `/metrics`.
    pub metrics: Arc<Metrics>,
    /// Request rate per caller.
    rate: Arc<RateLimiter>,
    /// Open streams per caller.
    streams: Arc<PerCaller>,
}

impl Api {
    /// The services over `app`, counting into `metrics`.
    pub fn new(app: App, metrics: Arc<Metrics>) -> Self {
        let limits: &Limits = &app.limits;
        Self {
            rate: Arc::new(RateLimiter::new(limits)),
            streams: Arc::new(PerCaller::new("max_streams_per_caller", limits.max_streams_per_caller)),
            app,
            metrics,
        }
    }

    /// The preamble of every call: the caller's rate, the request's cost bound, the
    /// targets noted for the audit log, and on whose behalf it acts.
    #[allow(clippy::result_large_err, reason = "tonic's Status is the error of every handler")]
    pub fn begin<T: Admit>(&self, req: &Request<T>, target: Target<'_>) -> Result<Call, Status> {
        let caller = caller::caller_key(req);
        if T::RIG_STEP {
            self.rate.admit_step(&caller).map_err(rate_status)?;
        } else {
            self.rate.admit(&caller).map_err(rate_status)?;
        }
        req.get_ref().admit(&self.app.limits)?;
        let p = principal(req)?;
        let note = AuditNote::of(req);
        let acting = match target {
            Target::Nothing => Acting::of(p, None),
            Target::Session(id) => {
                note.add([id]);
                self.app.acting_on_session(p, id)
            }
            Target::Grant(rig) => {
                note.add([rig]);
                self.app.acting_on_grant(p, rig)
            }
            Target::Ids(ids) => {
                note.add(ids.iter().copied());
                Acting::of(p, None)
            }
        };
        Ok(Call { caller, acting, note })
    }

    /// A slot of the caller's open streams (`max_streams_per_caller`), held until the
    /// stream ends.
    fn stream_slot(&self, call: &Call) -> Result<Held, Status> {
        Ok(self.streams.take(&call.caller, "open streams")?)
    }
}
