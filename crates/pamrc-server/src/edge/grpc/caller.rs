//! Who a gRPC request comes from: the key of the per-caller limits (rate, jobs, streams)
//! and, on a server without keys, the caller's display name (`x-pamrc-client`). The one
//! place that says either.

use std::sync::Arc;

use tonic::metadata::MetadataMap;
use tonic::Request;

use crate::base::error::{ApiError, ApiResult};
use crate::base::limits::MAX_ID_LEN;
use crate::base::model::Principal;
use crate::domain::auth::ANONYMOUS;

/// Metadata entry naming the client: a display label; it decides ownership only on a server
/// without keys (single-user mode), as the caller's name.
pub const CLIENT_HEADER: &str = "x-pamrc-client";
/// Longest display name, characters.
const MAX_CLIENT_NAME: usize = 128;

/// The display name a caller gives itself (`x-pamrc-client`; absent: `anonymous`).
pub fn client_name(metadata: &MetadataMap) -> ApiResult<String> {
    match metadata.get(CLIENT_HEADER) {
        None => Ok(ANONYMOUS.to_string()),
        Some(v) => {
            let s = v
                .to_str()
                .map_err(|_| ApiError::InvalidArgument(format!("{CLIENT_HEADER} must be ASCII text")))?;
            if s.is_empty() || s.len() > MAX_CLIENT_NAME {
                return Err(ApiError::InvalidArgument(format!(
                    "{CLIENT_HEADER} must be 1 to {MAX_CLIENT_NAME} characters"
                )));
            }
            Ok(s.to_string())
        }
    }
}

/// Who a request comes from, for the per-caller limits (rate, jobs, streams): the
/// principal the auth layer resolved (from its API key; in single-user and
/// `--insecure-no-auth` modes the name in `x-pamrc-client`), else — a request that did not
/// pass the auth layer, as in unit tests — the `x-pamrc-client` entry if it is valid, the
/// peer's IP address, or `anonymous`.
pub fn caller_key<T>(req: &Request<T>) -> String {
    if let Some(p) = req.extensions().get::<Arc<Principal>>() {
        return p.name().to_string();
    }
    if let Some(c) = req
        .metadata()
        .get(CLIENT_HEADER)
        .and_then(|v| v.to_str().ok())
        .filter(|s| !s.is_empty() && s.len() <= MAX_ID_LEN)
    {
        return c.to_string();
    }
    match req.remote_addr() {
        Some(a) => format!("peer:{}", a.ip()),
        None => ANONYMOUS.to_string(),
    }
}
