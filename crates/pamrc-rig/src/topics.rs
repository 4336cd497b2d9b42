//! Every zenoh key expression of the rig protocol, built here and nowhere else. The payload
//! of each key is a message of `proto/pamrc/v1/rig.proto` (see [`pamrc_proto::v1`]).
//!
//! | key | who | payload |
//! |---|---|---|
//! | `{prefix}/rigs/{rig}/alive` | rig | liveliness token, no payload |
//! | `{prefix}/rigs/{rig}/info` | rig, queryable | reply `RigInfo` |
//! | `{prefix}/rigs/{rig}/lease` | rig, queryable | query `LeaseRequest`, reply `LeaseReply` |
//! | `{prefix}/rigs/{rig}/reset` | rig, queryable | query `ResetRequest`, reply `ResetReply` |
//! | `{prefix}/rigs/{rig}/command` | controller -> rig | `Command` |
//! | `{prefix}/rigs/{rig}/samples` | rig -> all | `StepSamples` |
//! | `{prefix}/rigs/{rig}/status` | rig -> all | `RigStatus` |

/// Default prefix of every key.
pub const DEFAULT_PREFIX: &str = "pamrc";
/// The chunk that stands for any rig id in the keys of [`RigTopics::any`].
pub const ANY_RIG: &str = "**";

/// Why a rig id or prefix cannot be used in a key expression.
#[derive(Debug, thiserror::Error, Clone, PartialEq, Eq)]
#[error("`{0}` is not a valid rig id or prefix: use letters, digits, '-', '_' and '.'; a rig id may have two parts (arm-1/flexor), not named like a protocol key (alive, info, ...); a prefix may contain '/'")]
pub struct BadName(pub String);

fn check(name: &str, allow_slash: bool) -> Result<(), BadName> {
    let ok = !name.is_empty()
        && !name.starts_with('/')
        && !name.ends_with('/')
        && !name.contains("//")
        && name
            .chars()
            .all(|c| c.is_ascii_alphanumeric() || matches!(c, '-' | '_' | '.') || (allow_slash && c == '/'));
    if ok {
        Ok(())
    } else {
        Err(BadName(name.to_string()))
    }
}

/// Checks a node's name (a one-chunk rig id, a server's or an observer's name): letters,
/// digits, '-', '_' and '.'.
pub fn check_name(name: &str) -> Result<(), BadName> {
    check(name, false)
}

/// The last chunks of the protocol's keys: a rig id's member part may not be one of them.
const KEY_WORDS: [&str; 7] = ["alive", "info", "lease", "reset", "command", "samples", "status"];

/// A rig id is one key chunk (`sim-0`), or two for a member of a group of rigs that step on
/// one clock (`arm-1/flexor`: the muscles of an arm, spec 8); no chunk may be a protocol
/// key word.
fn check_rig(rig: &str) -> Result<(), BadName> {
    let chunks: Vec<&str> = rig.split('/').collect();
    if chunks.len() > 2 || chunks.iter().any(|c| KEY_WORDS.contains(c)) {
        return Err(BadName(rig.to_string()));
    }
    for c in chunks {
        check(c, false).map_err(|_| BadName(rig.to_string()))?;
    }
    Ok(())
}

/// The keys of one rig.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct RigTopics {
    rig: String,
    base: String,
}

impl RigTopics {
    /// Keys of rig `rig` under `prefix`. An id is one or two chunks (see `check_rig`); it may
    /// not contain `*`, `$`, `#` or `?`.
    pub fn new(prefix: &str, rig: &str) -> Result<Self, BadName> {
        check(prefix, true)?;
        check_rig(rig)?;
        Ok(Self {
            rig: rig.to_string(),
            base: format!("{prefix}/rigs/{rig}"),
        })
    }

    /// The keys of every rig under `prefix` (`{prefix}/rigs/**/…`, so members of a group such
    /// as `arm-1/flexor` too): key expressions that cover all rigs, for subscriptions and access-control rules.
    pub fn any(prefix: &str) -> Result<Self, BadName> {
        check(prefix, true)?;
        Ok(Self {
            rig: ANY_RIG.to_string(),
            base: format!("{prefix}/rigs/{ANY_RIG}"),
        })
    }

    /// The rig id (`**` for [`RigTopics::any`]).
    pub fn rig(&self) -> &str {
        &self.rig
    }

    /// Liveliness token: presence of the rig (no payload).
    pub fn alive(&self) -> String {
        format!("{}/alive", self.base)
    }

    /// Queryable; reply `RigInfo`.
    pub fn info(&self) -> String {
        format!("{}/info", self.base)
    }

    /// Queryable; query `LeaseRequest`, reply `LeaseReply`.
    pub fn lease(&self) -> String {
        format!("{}/lease", self.base)
    }

    /// Queryable; query `ResetRequest`, reply `ResetReply`.
    pub fn reset(&self) -> String {
        format!("{}/reset", self.base)
    }

    /// Controller -> rig: `Command`, reliable, `CongestionControl::Block`.
    pub fn command(&self) -> String {
        format!("{}/command", self.base)
    }

    /// Rig -> all: `StepSamples`, reliable, `CongestionControl::Block`.
    pub fn samples(&self) -> String {
        format!("{}/samples", self.base)
    }

    /// Rig -> all: `RigStatus`; events reliable with `CongestionControl::Block`, heartbeats
    /// telemetry (`CongestionControl::Drop`).
    pub fn status(&self) -> String {
        format!("{}/status", self.base)
    }
}

/// Liveliness key expression matching every rig's `alive` token under `prefix`.
pub fn all_alive(prefix: &str) -> Result<String, BadName> {
    Ok(RigTopics::any(prefix)?.alive())
}

/// The rig id of an `alive` key under `prefix`, if it is one.
pub fn rig_of_alive_key<'a>(prefix: &str, key: &'a str) -> Option<&'a str> {
    let rest = key.strip_prefix(prefix)?.strip_prefix("/rigs/")?;
    let rig = rest.strip_suffix("/alive")?;
    check_rig(rig).is_ok().then_some(rig)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn keys_follow_the_design_table() {
        let t = RigTopics::new(DEFAULT_PREFIX, "sim-0").unwrap();
        assert_eq!(t.alive(), "pamrc/rigs/sim-0/alive");
        assert_eq!(t.info(), "pamrc/rigs/sim-0/info");
        assert_eq!(t.lease(), "pamrc/rigs/sim-0/lease");
        assert_eq!(t.reset(), "pamrc/rigs/sim-0/reset");
        assert_eq!(t.command(), "pamrc/rigs/sim-0/command");
        assert_eq!(t.samples(), "pamrc/rigs/sim-0/samples");
        assert_eq!(t.status(), "pamrc/rigs/sim-0/status");
        assert_eq!(all_alive("lab/a").unwrap(), "lab/a/rigs/**/alive");
        let any = RigTopics::any("pamrc").unwrap();
        assert_eq!(any.command(), "pamrc/rigs/**/command");
        assert_eq!(any.samples(), "pamrc/rigs/**/samples");
        assert!(RigTopics::any("p/**").is_err());
        assert_eq!(rig_of_alive_key("lab/a", "lab/a/rigs/r1/alive"), Some("r1"));
        assert_eq!(
            rig_of_alive_key("pamrc", "pamrc/rigs/arm-1/flexor/alive"),
            Some("arm-1/flexor")
        );
        assert_eq!(rig_of_alive_key("pamrc", "pamrc/rigs/a/b/c/alive"), None);
        let arm = RigTopics::new(DEFAULT_PREFIX, "arm-1/flexor").unwrap();
        assert_eq!(arm.samples(), "pamrc/rigs/arm-1/flexor/samples");
        assert_eq!(rig_of_alive_key("pamrc", "pamrc/rigs/r1/info"), None);
    }

    #[test]
    fn wildcards_and_empty_names_are_refused() {
        for bad in [
            "", "a/b/c", "/a", "a/", "a//b", "a/info", "alive", "*", "a/*", "a*", "$x", "a#", "a?b", "a b",
        ] {
            assert!(RigTopics::new("pamrc", bad).is_err(), "{bad}");
        }
        for bad in ["", "/p", "p/", "p//q", "p/**"] {
            assert!(RigTopics::new(bad, "r").is_err(), "{bad}");
        }
    }
}
