//! On whose behalf a call acts: the caller itself, or, for an admin with a key acting on
//! another principal's session or grant, that owner (an admin takeover). The hubs check
//! ownership by name; a takeover passes them the owner's name and is announced.

use std::sync::Arc;

use super::App;
use crate::base::model::Principal;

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
    /// `principal` acting on something of `owner` (none: on its own).
    pub fn of(principal: Arc<Principal>, owner: Option<String>) -> Self {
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

impl App {
    /// `p` acting on session `session` (an admin acts as its owner).
    pub fn acting_on_session(&self, p: Arc<Principal>, session: &str) -> Acting {
        let owner = if p.overrides_owners() {
            self.sessions.info(session).ok().map(|i| i.owner)
        } else {
            None
        };
        Acting::of(p, owner)
    }

    /// `p` acting on the grant of rig `rig` (an admin acts as its holder).
    pub fn acting_on_grant(&self, p: Arc<Principal>, rig: &str) -> Acting {
        let holder = if p.overrides_owners() {
            self.rigs.holder(rig)
        } else {
            None
        };
        Acting::of(p, holder)
    }
}
