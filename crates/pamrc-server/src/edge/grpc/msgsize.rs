//! Message size per method, checked before the message is read: a tower layer in front of
//! every service reads the 5-byte gRPC frame header of the request body (compressed flag,
//! length) and answers RESOURCE_EXHAUSTED at once if the declared length exceeds the
//! method's limit ([`Limits::message_bytes`]: small for control calls, large only for the
//! calls that upload data). Nothing of an oversized message is buffered; the services'
//! own decoding limit (the largest of all) stays behind as a backstop.
//!
//! The same layer turns tonic's INTERNAL for a request it cannot decode (garbage, a body that
//! ends inside its frame) into INVALID_ARGUMENT: the bytes are the client's ([`malformed_request`]).

use std::pin::Pin;
use std::sync::Arc;
use std::task::{Context, Poll};

use bytes::{Buf, Bytes, BytesMut};
use http_body::{Body as HttpBody, Frame, SizeHint};
use http_body_util::BodyExt;
use tonic::body::Body;
use tonic::Status;
use tower::{Layer, Service};

use crate::base::limits::{flag, Limits};

/// Bytes of a gRPC message header: a compressed flag and a big-endian u32 length.
const GRPC_HEADER_BYTES: usize = 5;

/// The layer; see the module docs.
#[derive(Debug, Clone)]
pub struct MessageSizeLayer {
    limits: Arc<Limits>,
}

impl MessageSizeLayer {
    /// A layer enforcing `limits`.
    pub fn new(limits: Arc<Limits>) -> Self {
        Self { limits }
    }
}

impl<S> Layer<S> for MessageSizeLayer {
    type Service = MessageSize<S>;

    fn layer(&self, inner: S) -> Self::Service {
        MessageSize {
            inner,
            limits: self.limits.clone(),
        }
    }
}

/// The service of [`MessageSizeLayer`].
#[derive(Debug, Clone)]
pub struct MessageSize<S> {
    inner: S,
    limits: Arc<Limits>,
}

type BoxFuture<T> = Pin<Box<dyn std::future::Future<Output = T> + Send + 'static>>;

/// The name of limit that bounds messages of `path`, for the refusal.
fn limit_name(path: &str) -> &'static str {
    match path {
        "/pamrc.v1.Sessions/Run" | "/pamrc.v1.Sessions/RunProtocol" => "max_run_message_bytes",
        "/pamrc.v1.Analysis/ComputeIpc" => "max_upload_message_bytes",
        "/pamrc.v1.Readouts/PutReadout" => "max_readout_message_bytes",
        _ => "max_control_message_bytes",
    }
}

impl<S> Service<http::Request<Body>> for MessageSize<S>
where
    S: Service<http::Request<Body>, Response = http::Response<Body>> + Clone + Send + 'static,
    S::Future: Send + 'static,
    S::Error: Send + 'static,
{
    type Response = http::Response<Body>;
    type Error = S::Error;
    type Future = BoxFuture<Result<Self::Response, Self::Error>>;

    fn poll_ready(&mut self, cx: &mut Context<'_>) -> Poll<Result<(), Self::Error>> {
        self.inner.poll_ready(cx)
    }

    fn call(&mut self, req: http::Request<Body>) -> Self::Future {
        let path = req.uri().path().to_string();
        let limit = self.limits.message_bytes(&path);
        // The ready service goes into the future; a clone stays for the next call.
        let clone = self.inner.clone();
        let mut inner = std::mem::replace(&mut self.inner, clone);
        Box::pin(async move {
            let (parts, mut body) = req.into_parts();
            let mut head = BytesMut::new();
            let mut rest = Rest::default();
            while head.len() < GRPC_HEADER_BYTES {
                match body.frame().await {
                    Some(Ok(frame)) => match frame.into_data() {
                        Ok(data) => head.extend_from_slice(&data),
                        Err(frame) => {
                            rest.trailers = frame.into_trailers().ok();
                            rest.ended = true;
                            break;
                        }
                    },
                    Some(Err(e)) => {
                        rest.error = Some(e);
                        break;
                    }
                    None => {
                        rest.ended = true;
                        break;
                    }
                }
            }
            if head.len() >= GRPC_HEADER_BYTES {
                let declared = u32::from_be_bytes([head[1], head[2], head[3], head[4]]) as usize;
                if declared > limit {
                    let status = Status::resource_exhausted(format!(
                        "the request message of {path} is {declared} bytes, more than the limit {} = {limit} bytes for this method (pamrc serve {}); control calls carry no data, and data uploads have their own limit",
                        limit_name(&path),
                        flag(limit_name(&path))
                    ));
                    return Ok(status.into_http());
                }
            }
            let body = Body::new(Prefixed {
                head: (!head.is_empty()).then(|| head.freeze()),
                rest,
                inner: body,
            });
            let response = inner.call(http::Request::from_parts(parts, body)).await?;
            Ok(malformed_request(&path, response))
        })
    }
}

/// What tonic answers when it cannot decode a request message: INTERNAL (tonic-prost maps
/// prost's `DecodeError` so in both directions; a body that ends inside a frame, or has no
/// frame, likewise). On the server those bytes are the client's, so the answer is
/// INVALID_ARGUMENT, saying what to fix. Compression-flag errors stay INTERNAL, as the
/// gRPC compression spec requires.
fn is_malformed_request(message: &str) -> bool {
    message.starts_with("failed to decode Protobuf message")
        || message == "Unexpected EOF decoding stream."
        || message == "Missing request message."
}

/// `response`, or INVALID_ARGUMENT if it is tonic's refusal of an undecodable request.
fn malformed_request(path: &str, response: http::Response<Body>) -> http::Response<Body> {
    match Status::from_header_map(response.headers()) {
        Some(status) if status.code() == tonic::Code::Internal && is_malformed_request(status.message()) => {
            Status::invalid_argument(format!(
                "the request to {path} is not a valid message of its type ({}): send one complete gRPC frame holding a message encoded from pamrc's protos (crates/pamrc-proto/proto)",
                status.message()
            ))
            .into_http()
        }
        _ => response,
    }
}

/// What the header read saw after the data it kept.
#[derive(Default)]
struct Rest {
    trailers: Option<http::HeaderMap>,
    error: Option<Status>,
    ended: bool,
}

/// The request body again: the bytes read for the header, then the rest as it comes.
struct Prefixed {
    head: Option<Bytes>,
    rest: Rest,
    inner: Body,
}

impl HttpBody for Prefixed {
    type Data = Bytes;
    type Error = Status;

    fn poll_frame(mut self: Pin<&mut Self>, cx: &mut Context<'_>) -> Poll<Option<Result<Frame<Bytes>, Status>>> {
        if let Some(mut head) = self.head.take() {
            return Poll::Ready(Some(Ok(Frame::data(head.copy_to_bytes(head.remaining())))));
        }
        if let Some(e) = self.rest.error.take() {
            return Poll::Ready(Some(Err(e)));
        }
        if self.rest.ended {
            return Poll::Ready(self.rest.trailers.take().map(|t| Ok(Frame::trailers(t))));
        }
        Pin::new(&mut self.inner).poll_frame(cx)
    }

    fn is_end_stream(&self) -> bool {
        self.head.is_none() && self.rest.error.is_none() && self.rest.ended && self.rest.trailers.is_none()
    }

    fn size_hint(&self) -> SizeHint {
        SizeHint::default()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn undecodable_requests_become_invalid_argument_and_nothing_else_does() {
        let path = "/pamrc.v1.Sessions/GetSession";
        for m in [
            "failed to decode Protobuf message: buffer underflow",
            "Unexpected EOF decoding stream.",
            "Missing request message.",
        ] {
            let r = malformed_request(path, Status::internal(m).into_http());
            let st = Status::from_header_map(r.headers()).unwrap();
            assert_eq!(st.code(), tonic::Code::InvalidArgument, "{m}");
            assert!(
                st.message().contains(path) && st.message().contains(m),
                "{}",
                st.message()
            );
        }
        for st in [
            Status::internal(
                "protocol error: received message with compressed-flag but no grpc-encoding was specified",
            ),
            Status::internal("the store failed"),
            Status::not_found("failed to decode Protobuf message"),
        ] {
            let code = st.code();
            let r = malformed_request(path, st.into_http());
            assert_eq!(Status::from_header_map(r.headers()).unwrap().code(), code);
        }
        let ok = http::Response::new(Body::empty());
        assert!(Status::from_header_map(malformed_request(path, ok).headers()).is_none());
    }
}
