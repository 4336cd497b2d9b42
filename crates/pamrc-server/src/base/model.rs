//! The model types every layer shares: who a caller is ([`Principal`], its [`Role`] and
//! [`scope`]s, how the server authenticates, [`AuthMode`]), who may see a result
//! ([`Visibility`]), the state of a queue item ([`ItemState`]) and the names of the
//! session states. They sit at the bottom so the state store and the edges can both use
//! them without importing each other.

use pamrc_proto::v1;

use super::error::{ApiError, ApiResult};

/// What a principal may do (Bluesky's vocabulary); each role includes the ones below it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub enum Role {
    /// List, watch, stream, get, describe, export, analyse recordings.
    Observer,
    /// Also its own sessions, grants and readouts.
    Operator,
    /// Also anyone's sessions and grants, keys, the audit log.
    Admin,
}

/// Scopes, named as Bluesky's HTTP server names them. Each RPC needs one
/// ([`rules::RULES`]); each role holds a set ([`Role::scopes`]).
pub mod scope {
    /// Rigs, their status and samples.
    pub const READ_RIGS: &str = "read:rigs";
    /// Sessions, their info and steps.
    pub const READ_SESSIONS: &str = "read:sessions";
    /// Readout documents (one's own, or shared).
    pub const READ_READOUTS: &str = "read:readouts";
    /// Recordings (one's own, or shared) and their analysis.
    pub const READ_RECORDINGS: &str = "read:recordings";
    /// Who am I.
    pub const READ_STATUS: &str = "read:status";
    /// The experiment queue: its items, rigs and changes.
    pub const READ_QUEUE: &str = "read:queue";
    /// Submit protocols to the queue, cancel one's items.
    pub const WRITE_QUEUE: &str = "write:queue:edit";
    /// Reorder the queue, pause and resume rigs, cancel anyone's item.
    pub const ADMIN_QUEUE: &str = "admin:queue:control";
    /// Acquire, renew, release, reset, step, load a rig.
    pub const WRITE_RIGS: &str = "write:rigs:control";
    /// Create, run, steer, stop, delete one's sessions; put readouts.
    pub const WRITE_SESSIONS: &str = "write:sessions:edit";
    /// Share one's recordings and readouts.
    pub const WRITE_VISIBILITY: &str = "write:results:share";
    /// Act on anyone's session or grant.
    pub const ADMIN_TAKEOVER: &str = "admin:sessions:takeover";
    /// Create, list, revoke API keys.
    pub const ADMIN_KEYS: &str = "admin:apikeys";
    /// Read the audit log.
    pub const ADMIN_AUDIT: &str = "admin:audit:read";
    /// The bookings of rigs and pools.
    pub const READ_BOOKINGS: &str = "read:bookings";
    /// Book rigs and pools, cancel one's bookings.
    pub const WRITE_BOOKINGS: &str = "write:bookings:edit";
    /// Approve or reject bookings, cancel anyone's.
    pub const ADMIN_BOOKINGS: &str = "admin:bookings:decide";
}

const OBSERVER_SCOPES: &[&str] = &[
    scope::READ_STATUS,
    scope::READ_QUEUE,
    scope::READ_RIGS,
    scope::READ_SESSIONS,
    scope::READ_READOUTS,
    scope::READ_RECORDINGS,
    scope::READ_BOOKINGS,
];
const OPERATOR_SCOPES: &[&str] = &[
    scope::READ_STATUS,
    scope::READ_QUEUE,
    scope::WRITE_QUEUE,
    scope::READ_RIGS,
    scope::READ_SESSIONS,
    scope::READ_READOUTS,
    scope::READ_RECORDINGS,
    scope::WRITE_RIGS,
    scope::WRITE_SESSIONS,
    scope::WRITE_VISIBILITY,
    scope::READ_BOOKINGS,
    scope::WRITE_BOOKINGS,
];
const ADMIN_SCOPES: &[&str] = &[
    scope::READ_STATUS,
    scope::READ_QUEUE,
    scope::WRITE_QUEUE,
    scope::ADMIN_QUEUE,
    scope::READ_RIGS,
    scope::READ_SESSIONS,
    scope::READ_READOUTS,
    scope::READ_RECORDINGS,
    scope::WRITE_RIGS,
    scope::WRITE_SESSIONS,
    scope::WRITE_VISIBILITY,
    scope::ADMIN_TAKEOVER,
    scope::ADMIN_KEYS,
    scope::ADMIN_AUDIT,
    scope::READ_BOOKINGS,
    scope::WRITE_BOOKINGS,
    scope::ADMIN_BOOKINGS,
];

impl Role {
    /// Every role, lowest first.
    pub const ALL: [Role; 3] = [Role::Observer, Role::Operator, Role::Admin];

    /// `observer`, `operator`, `admin`.
    pub fn as_str(self) -> &'static str {
        match self {
            Role::Observer => "observer",
            Role::Operator => "operator",
            Role::Admin => "admin",
        }
    }

    /// The role named `s` (case-insensitive).
    pub fn parse(s: &str) -> Option<Role> {
        Role::ALL.into_iter().find(|r| r.as_str().eq_ignore_ascii_case(s))
    }

    /// The scopes the role holds.
    pub fn scopes(self) -> &'static [&'static str] {
        match self {
            Role::Observer => OBSERVER_SCOPES,
            Role::Operator => OPERATOR_SCOPES,
            Role::Admin => ADMIN_SCOPES,
        }
    }

    /// Whether the role holds `scope`.
    pub fn has(self, scope: &str) -> bool {
        self.scopes().contains(&scope)
    }

    /// The proto enum value.
    pub fn to_proto(self) -> v1::Role {
        match self {
            Role::Observer => v1::Role::Observer,
            Role::Operator => v1::Role::Operator,
            Role::Admin => v1::Role::Admin,
        }
    }

    /// From the proto enum value (UNSPECIFIED and unknown values: none).
    pub fn from_proto(v: i32) -> Option<Role> {
        match v1::Role::try_from(v).ok()? {
            v1::Role::Observer => Some(Role::Observer),
            v1::Role::Operator => Some(Role::Operator),
            v1::Role::Admin => Some(Role::Admin),
            v1::Role::Unspecified => None,
        }
    }
}

impl std::fmt::Display for Role {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.as_str())
    }
}

/// How the server authenticates, now.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum AuthMode {
    /// API keys.
    Keys,
    /// No keys, loopback: every local caller is an admin.
    SingleUser,
    /// No keys, exposed, `--insecure-no-auth`: every caller is an admin.
    Insecure,
}

impl AuthMode {
    /// The proto enum value.
    pub fn to_proto(self) -> v1::AuthMode {
        match self {
            AuthMode::Keys => v1::AuthMode::Keys,
            AuthMode::SingleUser => v1::AuthMode::SingleUser,
            AuthMode::Insecure => v1::AuthMode::Insecure,
        }
    }
}

/// How a principal was established.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Via {
    /// An API key.
    Key,
    /// A local caller of a single-user server (named by `x-pamrc-client`).
    SingleUser,
    /// A caller of a server run with `--insecure-no-auth` (named by `x-pamrc-client`).
    Insecure,
}

/// The caller of a request, as the auth layer established it.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Principal {
    name: String,
    role: Role,
    key_id: Option<String>,
    expires_unix_s: Option<i64>,
    via: Via,
}

impl Principal {
    /// The principal of API key `key_id`, held by `name` with `role`, valid until
    /// `expires_unix_s` (none: forever).
    pub fn of_key(name: &str, role: Role, key_id: &str, expires_unix_s: Option<i64>) -> Self {
        Self {
            name: name.to_string(),
            role,
            key_id: Some(key_id.to_string()),
            expires_unix_s,
            via: Via::Key,
        }
    }

    /// A caller without a credential (single-user or insecure mode): an admin named `name`.
    pub fn local(name: &str, via: Via) -> Self {
        Self {
            name: name.to_string(),
            role: Role::Admin,
            key_id: None,
            expires_unix_s: None,
            via,
        }
    }

    /// A stable id of the principal (its name: the owner of its sessions, grants and
    /// results, the key of per-caller limits).
    pub fn id(&self) -> &str {
        &self.name
    }

    /// Its name.
    pub fn name(&self) -> &str {
        &self.name
    }

    /// Its role.
    pub fn role(&self) -> Role {
        self.role
    }

    /// The key it called with.
    pub fn key_id(&self) -> Option<&str> {
        self.key_id.as_deref()
    }

    /// When its key expires, Unix s.
    pub fn expires_unix_s(&self) -> Option<i64> {
        self.expires_unix_s
    }

    /// How it was established.
    pub fn via(&self) -> Via {
        self.via
    }

    /// Whether it may act on sessions and grants of others (an admin with a key; callers of
    /// a keyless server are told apart by name only, so none overrides another).
    pub fn overrides_owners(&self) -> bool {
        self.via == Via::Key && self.role.has(scope::ADMIN_TAKEOVER)
    }

    /// Whether it sees every recording and readout, shared or not (admins, and every
    /// caller of a keyless server, as before keys existed).
    pub fn sees_everything(&self) -> bool {
        self.role == Role::Admin
    }

    /// `` `alice` (key ab12cd34, operator) ``.
    pub fn describe(&self) -> String {
        match &self.key_id {
            Some(k) => format!("`{}` (key {k}, {})", self.name, self.role),
            None => format!("`{}` (no key, {})", self.name, self.role),
        }
    }
}

/// Who may see a result besides its owner and the admins.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
pub enum Visibility {
    /// Nobody (the default).
    #[default]
    Private,
    /// Every authenticated principal of the server.
    Lab,
}

impl Visibility {
    /// `private` or `lab`.
    pub fn as_str(self) -> &'static str {
        match self {
            Visibility::Private => "private",
            Visibility::Lab => "lab",
        }
    }

    /// From its name.
    pub fn parse(s: &str) -> Option<Self> {
        match s {
            "private" => Some(Visibility::Private),
            "lab" => Some(Visibility::Lab),
            _ => None,
        }
    }

    /// The proto value.
    pub fn to_proto(self) -> v1::Visibility {
        match self {
            Visibility::Private => v1::Visibility::Private,
            Visibility::Lab => v1::Visibility::Lab,
        }
    }

    /// From a request field: UNSPECIFIED is private; unknown values are refused.
    pub fn from_proto(v: i32) -> ApiResult<Self> {
        match v1::Visibility::try_from(v) {
            Ok(v1::Visibility::Unspecified | v1::Visibility::Private) => Ok(Visibility::Private),
            Ok(v1::Visibility::Lab) => Ok(Visibility::Lab),
            Err(_) => Err(ApiError::InvalidArgument(format!(
                "visibility {v} is not one of VISIBILITY_PRIVATE (1) or VISIBILITY_LAB (2)"
            ))),
        }
    }
}

/// The state of a queue item.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum ItemState {
    /// Waiting for its rigs.
    Queued,
    /// Its session runs.
    Running,
    /// Every phase ran.
    Done,
    /// A phase failed.
    Failed,
    /// Cancelled by its owner or an admin.
    Cancelled,
    /// The server stopped while it ran.
    Interrupted,
}

impl ItemState {
    /// The states of an item that will not change again.
    pub const FINISHED: [ItemState; 4] = [
        ItemState::Done,
        ItemState::Failed,
        ItemState::Cancelled,
        ItemState::Interrupted,
    ];

    /// Its name in the store.
    pub fn as_str(self) -> &'static str {
        match self {
            ItemState::Queued => "queued",
            ItemState::Running => "running",
            ItemState::Done => "done",
            ItemState::Failed => "failed",
            ItemState::Cancelled => "cancelled",
            ItemState::Interrupted => "interrupted",
        }
    }

    /// From its name in the store.
    pub fn parse(s: &str) -> Option<Self> {
        [
            ItemState::Queued,
            ItemState::Running,
            ItemState::Done,
            ItemState::Failed,
            ItemState::Cancelled,
            ItemState::Interrupted,
        ]
        .into_iter()
        .find(|x| x.as_str() == s)
    }

    /// Whether it will not change again.
    pub fn is_finished(self) -> bool {
        Self::FINISHED.contains(&self)
    }

    /// The proto value.
    pub fn to_proto(self) -> v1::QueueItemState {
        use v1::QueueItemState as P;
        match self {
            ItemState::Queued => P::Queued,
            ItemState::Running => P::Running,
            ItemState::Done => P::Done,
            ItemState::Failed => P::Failed,
            ItemState::Cancelled => P::Cancelled,
            ItemState::Interrupted => P::Interrupted,
        }
    }

    /// From a request's value (UNSPECIFIED and unknown values: none).
    pub fn from_proto(v: i32) -> Option<Self> {
        use v1::QueueItemState as P;
        match P::try_from(v).ok()? {
            P::Queued => Some(ItemState::Queued),
            P::Running => Some(ItemState::Running),
            P::Done => Some(ItemState::Done),
            P::Failed => Some(ItemState::Failed),
            P::Cancelled => Some(ItemState::Cancelled),
            P::Interrupted => Some(ItemState::Interrupted),
            P::Unspecified => None,
        }
    }
}

/// `q17` of item 17.
pub fn item_name(id: i64) -> String {
    format!("q{id}")
}

/// Item 17 of `q17` (or `17`).
pub fn parse_item_id(s: &str) -> Option<i64> {
    s.strip_prefix('q').unwrap_or(s).parse::<i64>().ok().filter(|n| *n > 0)
}

/// The name of a session state (`SessionInfo.state`): `idle`, `running`, `failed`,
/// `deleted`, `expired`; `unknown` only for a value this build does not know. The one
/// spelling `/metrics` and the dashboard use.
pub fn session_state_name(state: i32) -> &'static str {
    match v1::SessionStateKind::try_from(state) {
        Ok(v1::SessionStateKind::Idle) => "idle",
        Ok(v1::SessionStateKind::Running) => "running",
        Ok(v1::SessionStateKind::Failed) => "failed",
        Ok(v1::SessionStateKind::Deleted) => "deleted",
        Ok(v1::SessionStateKind::Expired) => "expired",
        Ok(v1::SessionStateKind::Unspecified) | Err(_) => "unknown",
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn states_round_trip_through_their_names_and_the_proto() {
        for s in [ItemState::Queued, ItemState::Running]
            .into_iter()
            .chain(ItemState::FINISHED)
        {
            assert_eq!(ItemState::parse(s.as_str()), Some(s));
            assert_eq!(ItemState::from_proto(s.to_proto() as i32), Some(s));
        }
        assert_eq!(ItemState::from_proto(0), None);
        assert_eq!((parse_item_id("q12"), parse_item_id("12")), (Some(12), Some(12)));
        assert_eq!((parse_item_id("q0"), parse_item_id("x")), (None, None));
    }

    #[test]
    fn every_session_state_has_its_own_name() {
        let mut seen = std::collections::BTreeSet::new();
        for s in [
            v1::SessionStateKind::Idle,
            v1::SessionStateKind::Running,
            v1::SessionStateKind::Failed,
            v1::SessionStateKind::Deleted,
            v1::SessionStateKind::Expired,
        ] {
            let name = session_state_name(s as i32);
            assert_ne!(name, "unknown", "{s:?}");
            assert!(seen.insert(name), "{name} twice");
        }
        assert_eq!(session_state_name(999), "unknown");
    }
}
