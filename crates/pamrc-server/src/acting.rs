//! On whose behalf a handler acts: the caller itself, or, for an admin with a key acting on
//! another principal's session or grant, that owner (an admin takeover). The hubs check
//! ownership by name; a takeover passes them the owner's name and is announced.

use std::sync::Arc;

use tonic::{Request, Status};

use super::auth::{self, Principal};
use super::services::Api;

/// Who a call acts as.
#[derive(Debug, Clone)]
pub struct Acting {
    /// The caller.
    pub principal: Arc<Principal>,
    /// The name the hubs see (the caller's, or the owner's in a takeover).
    pub name: String,
    /// The owner acted for, when it is not the caller (an admin takeover).
    pub takeover_of: Option<String>,
}

impl Acting {
    fn of(principal: Arc<Principal>, owner: Option<String>) -> Self {
        match owner {
            Some(o) if principal.overrides_owners() && o != principal.name() && !o.is_empty() => Self {
                name: o.clone(),
                takeover_of: Some(o),
                principal,
            },
            _ => Self {
                name: principal.name().to_string(),
                takeover_of: None,
                principal,
            },
        }
    }
}

impl Api {
    /// The caller, acting as itself.
    pub fn acting_as_self<T>(&self, req: &Request<T>) -> Result<Acting, Status> {
        Ok(Acting::of(auth::principal(req)?, None))
    }

    /// The caller acting on session `session` (an admin acts as its owner).
    pub fn acting_on_session<T>(&self, req: &Request<T>, session: &str) -> Result<Acting, Status> {
        let p = auth::principal(req)?;
        let owner = if p.overrides_owners() {
            self.sessions.info(session).ok().map(|i| i.owner)
        } else {
            None
        };
        Ok(Acting::of(p, owner))
    }

    /// The caller acting on the grant of rig `rig` (an admin acts as its holder).
    pub fn acting_on_grant<T>(&self, req: &Request<T>, rig: &str) -> Result<Acting, Status> {
        let p = auth::principal(req)?;
        let holder = if p.overrides_owners() {
            self.rigs.holder(rig)
        } else {
            None
        };
        Ok(Acting::of(p, holder))
    }
}
