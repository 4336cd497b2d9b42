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

    /// What a session's watchers are told of a stop by this caller: who stopped it (an
    /// admin's stop of another's session names the admin and the owner), and the reason
    /// given, if any.
    pub fn stopped_by(&self, reason: &str) -> String {
        let who = match &self.takeover_of {
            Some(owner) => format!(
                "stopped by admin `{}` (the session is `{owner}`'s)",
                self.principal.name()
            ),
            None => format!("stopped by `{}`", self.principal.name()),
        };
        if reason.trim().is_empty() {
            who
        } else {
            format!("{who}: {}", reason.trim())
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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::base::model::Role;

    #[test]
    fn a_stop_names_who_stopped_it() {
        let ana = Arc::new(Principal::of_key("ana", Role::Operator, "k1", None));
        let ops = Arc::new(Principal::of_key("ops", Role::Admin, "k2", None));
        assert_eq!(Acting::of(ana.clone(), None).stopped_by(""), "stopped by `ana`");
        assert_eq!(
            Acting::of(ops, Some("ana".into())).stopped_by(" rig maintenance "),
            "stopped by admin `ops` (the session is `ana`'s): rig maintenance"
        );
        assert_eq!(Acting::of(ana, Some("ana".into())).stopped_by(""), "stopped by `ana`");
    }
}
