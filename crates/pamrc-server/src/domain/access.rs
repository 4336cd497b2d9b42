//! Who may see which results: recordings and readout documents belong to their owner
//! principal; others (admins aside) see them only when the owner shares them with the lab
//! (`Visibility::Lab`). Live telemetry (rigs, sessions, steps) is the lab's shared view and
//! open to every authenticated principal.
//!
//! Recording visibility is kept in the state store (it outlives sessions); a readout's in
//! memory with its session.

use std::collections::HashMap;
use std::sync::{Arc, Mutex, PoisonError};

use crate::base::error::{ApiError, ApiResult};
use crate::base::model::{Principal, Visibility};
use crate::state::store::StoreHandle;
use pamrc_proto::v1;

/// Whether `p` may see a result of `owner` shared as `v`. Results without an owner were
/// made before keys existed (by a single-user server) and stay visible to all.
pub fn may_see(p: &Principal, owner: &str, v: Visibility) -> bool {
    owner.is_empty() || owner == p.name() || v == Visibility::Lab || p.sees_everything()
}

/// PERMISSION_DENIED for a private result.
pub fn private_to(what: &str, owner: &str, p: &Principal) -> ApiError {
    ApiError::PermissionDenied(format!(
        "{what} is private to `{owner}`; {} may see it only once `{owner}` shares it with the lab (visibility LAB) or as an admin",
        p.describe()
    ))
}

/// The visibility of every recording and readout.
#[derive(Debug)]
pub struct Access {
    store: StoreHandle,
    recordings: Mutex<HashMap<String, Visibility>>,
    readouts: Mutex<HashMap<String, Visibility>>,
}

impl Access {
    /// With the recording visibilities read from the store.
    pub fn new(store: StoreHandle, recordings: HashMap<String, Visibility>) -> Arc<Self> {
        Arc::new(Self {
            store,
            recordings: Mutex::new(recordings),
            readouts: Mutex::new(HashMap::new()),
        })
    }

    /// Visibility of recording `id`.
    pub fn recording(&self, id: &str) -> Visibility {
        self.recordings
            .lock()
            .unwrap_or_else(PoisonError::into_inner)
            .get(id)
            .copied()
            .unwrap_or_default()
    }

    /// Sets the visibility of recording `id` (by principal `by`).
    pub async fn set_recording(&self, id: &str, v: Visibility, by: &str) -> ApiResult<()> {
        let (rid, who) = (id.to_string(), by.to_string());
        self.store
            .call(move |s| s.set_recording_visibility(&rid, v, &who, crate::base::clock::unix_now_s()))
            .await?;
        self.recordings
            .lock()
            .unwrap_or_else(PoisonError::into_inner)
            .insert(id.to_string(), v);
        Ok(())
    }

    /// Visibility of the readout of session `id`.
    pub fn readout(&self, session: &str) -> Visibility {
        self.readouts
            .lock()
            .unwrap_or_else(PoisonError::into_inner)
            .get(session)
            .copied()
            .unwrap_or_default()
    }

    /// Sets the visibility of the readout of session `id`.
    pub fn set_readout(&self, session: &str, v: Visibility) {
        self.readouts
            .lock()
            .unwrap_or_else(PoisonError::into_inner)
            .insert(session.to_string(), v);
    }

    /// Forgets a deleted session's readout.
    pub fn forget_session(&self, session: &str) {
        self.readouts
            .lock()
            .unwrap_or_else(PoisonError::into_inner)
            .remove(session);
    }

    /// Checks that `p` may read recording `info`; fills in its visibility. A recording `p`
    /// may not see is answered as one that does not exist (the same code and message): its
    /// existence, owner and state are not `p`'s to learn.
    pub fn check_recording(&self, p: &Principal, info: &mut v1::RecordingInfo) -> ApiResult<()> {
        let v = self.recording(&info.recording_id);
        info.visibility = v.to_proto() as i32;
        if may_see(p, &info.owner, v) {
            Ok(())
        } else {
            Err(crate::state::recording::not_found(&info.recording_id))
        }
    }
}
