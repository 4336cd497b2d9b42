//! Zenoh session configuration for rigs, controllers and routers. Explicit by default: a
//! session listens only where told (never zenoh's default `tcp/[::]:0`), multicast scouting
//! and gossip are off unless asked for, and the link lease is short so a rig that vanishes
//! is noticed within [`DEFAULT_LINK_LEASE_MS`].

use std::path::Path;

use zenoh::{Config, Session, Wait};

/// Link lease announced to other nodes, ms: a silent peer is dropped after it, and its
/// liveliness tokens with it. Zenoh's default is 10 s; rigs must be noticed within 2 s.
pub const DEFAULT_LINK_LEASE_MS: u64 = 1_000;
/// Keep-alive messages per lease period (zenoh's default).
pub const KEEP_ALIVES_PER_LEASE: u64 = 4;
/// How long opening a session retries its `connect` endpoints before failing, ms.
pub const DEFAULT_CONNECT_TIMEOUT_MS: i64 = 10_000;
/// First retry period of a connect endpoint, ms (zenoh's default is 1 s).
pub const CONNECT_RETRY_INIT_MS: u64 = 50;
/// Longest retry period of a connect endpoint, ms.
pub const CONNECT_RETRY_MAX_MS: u64 = 1_000;

/// Errors of the zenoh layer of [`crate`].
#[derive(Debug, thiserror::Error, Clone, PartialEq)]
#[non_exhaustive]
pub enum NetError {
    /// The configuration is invalid.
    #[error("zenoh configuration: {0}")]
    Config(String),
    /// The session could not be opened (e.g. nothing listens at a `connect` endpoint).
    #[error("cannot open zenoh session: {0}")]
    Open(String),
    /// A publisher, subscriber, queryable or token could not be declared.
    #[error("cannot declare {what}: {reason}")]
    Declare {
        /// The entity and key.
        what: String,
        /// Zenoh's reason.
        reason: String,
    },
    /// A rig id or prefix cannot be used in a key.
    #[error(transparent)]
    BadName(#[from] super::topics::BadName),
    /// A rig cannot be served.
    #[error(transparent)]
    Serve(#[from] super::core::ServeError),
}

/// Zenoh's error text without the source location it appends (" at /…/file.rs:388."),
/// which tells a user nothing.
pub fn zenoh_reason(e: &impl std::fmt::Display) -> String {
    let text = e.to_string();
    match text.rfind(" at /") {
        Some(i) if text[i..].contains(".rs:") => text[..i].trim_end_matches('.').to_string(),
        _ => text,
    }
}

/// Role of a zenoh node.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
#[cfg_attr(feature = "clap", derive(clap::ValueEnum))]
pub enum ZenohMode {
    /// Peer: talks to other peers directly and to routers (rigs and controllers on a host).
    #[default]
    Peer,
    /// Client: talks through exactly one router.
    Client,
    /// Router: routes between peers, clients and other routers (hosts and sites).
    Router,
}

impl ZenohMode {
    fn as_str(self) -> &'static str {
        match self {
            ZenohMode::Peer => "peer",
            ZenohMode::Client => "client",
            ZenohMode::Router => "router",
        }
    }
}

/// How to open a session.
#[derive(Debug, Clone, PartialEq)]
pub struct ZenohOptions {
    /// Role.
    pub mode: ZenohMode,
    /// Endpoints to listen on, e.g. `tcp/127.0.0.1:7447`. Empty: listen nowhere.
    pub listen: Vec<String>,
    /// Endpoints to connect to.
    pub connect: Vec<String>,
    /// UDP multicast scouting (off: it reaches every host on the LAN).
    pub multicast_scouting: bool,
    /// Gossip scouting (off: peers only learn of endpoints they are given).
    pub gossip: bool,
    /// Link lease, ms.
    pub link_lease_ms: u64,
    /// Connect retry deadline, ms (-1 = retry forever in the background).
    pub connect_timeout_ms: i64,
}

impl Default for ZenohOptions {
    fn default() -> Self {
        Self {
            mode: ZenohMode::Peer,
            listen: Vec::new(),
            connect: Vec::new(),
            multicast_scouting: false,
            gossip: false,
            link_lease_ms: DEFAULT_LINK_LEASE_MS,
            connect_timeout_ms: DEFAULT_CONNECT_TIMEOUT_MS,
        }
    }
}

fn json_list(items: &[String]) -> Result<String, NetError> {
    serde_json::to_string(items).map_err(|e| NetError::Config(e.to_string()))
}

fn insert(config: &mut Config, key: &str, value: &str) -> Result<(), NetError> {
    config
        .insert_json5(key, value)
        .map_err(|e| NetError::Config(format!("{key} = {value}: {}", zenoh_reason(&e))))
}

impl ZenohOptions {
    /// A peer listening on `endpoint`.
    pub fn listen(endpoint: &str) -> Self {
        Self {
            listen: vec![endpoint.to_string()],
            ..Self::default()
        }
    }

    /// A peer connecting to `endpoint`.
    pub fn connect(endpoint: &str) -> Self {
        Self {
            connect: vec![endpoint.to_string()],
            ..Self::default()
        }
    }

    /// Applies these options over `config` (zenoh's defaults, or a file's).
    pub fn apply(&self, config: &mut Config) -> Result<(), NetError> {
        insert(config, "mode", &format!("\"{}\"", self.mode.as_str()))?;
        insert(config, "listen/endpoints", &json_list(&self.listen)?)?;
        insert(config, "connect/endpoints", &json_list(&self.connect)?)?;
        insert(config, "connect/timeout_ms", &self.connect_timeout_ms.to_string())?;
        insert(
            config,
            "connect/exit_on_failure",
            &(self.connect_timeout_ms >= 0).to_string(),
        )?;
        insert(
            config,
            "connect/retry",
            &format!("{{period_init_ms: {CONNECT_RETRY_INIT_MS}, period_max_ms: {CONNECT_RETRY_MAX_MS}, period_increase_factor: 2}}"),
        )?;
        insert(
            config,
            "scouting/multicast/enabled",
            &self.multicast_scouting.to_string(),
        )?;
        insert(config, "scouting/gossip/enabled", &self.gossip.to_string())?;
        insert(config, "transport/link/tx/lease", &self.link_lease_ms.to_string())?;
        insert(
            config,
            "transport/link/tx/keep_alive",
            &KEEP_ALIVES_PER_LEASE.to_string(),
        )?;
        Ok(())
    }

    /// The zenoh configuration of these options.
    pub fn config(&self) -> Result<Config, NetError> {
        let mut config = Config::default();
        self.apply(&mut config)?;
        Ok(config)
    }

    /// Opens a session (blocking; retries `connect` endpoints up to the connect timeout).
    pub fn open(&self) -> Result<Session, NetError> {
        open(self.config()?)
    }
}

/// Opens a session with `config` (blocking).
pub fn open(config: Config) -> Result<Session, NetError> {
    zenoh::open(config).wait().map_err(|e| {
        NetError::Open(format!(
            "{} (is a rig, server or router listening at the endpoint to connect to?)",
            zenoh_reason(&e)
        ))
    })
}

/// Reads a zenoh JSON5 configuration file (e.g. `deploy/zenoh-lab-router.json5`).
pub fn config_from_file(path: &Path) -> Result<Config, NetError> {
    Config::from_file(path).map_err(|e| NetError::Config(format!("{}: {}", path.display(), zenoh_reason(&e))))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn options_become_an_explicit_config() {
        let o = ZenohOptions {
            mode: ZenohMode::Router,
            listen: vec!["tcp/127.0.0.1:7447".into()],
            ..ZenohOptions::default()
        };
        let c = o.config().unwrap();
        assert_eq!(c.get_json("mode").unwrap(), "\"router\"");
        assert!(c.get_json("listen/endpoints").unwrap().contains("tcp/127.0.0.1:7447"));
        assert_eq!(c.get_json("scouting/multicast/enabled").unwrap(), "false");
        assert_eq!(c.get_json("scouting/gossip/enabled").unwrap(), "false");
        assert_eq!(c.get_json("transport/link/tx/lease").unwrap(), "1000");
    }

    #[test]
    fn a_bad_endpoint_is_a_config_error() {
        let o = ZenohOptions::listen("not an endpoint");
        assert!(matches!(o.config(), Err(NetError::Config(_))));
        assert_eq!(
            zenoh_reason(&"Unable to connect. Timeout! at /root/.cargo/registry/src/x/zenoh-1.10.2/src/net/runtime/orchestrator.rs:388."),
            "Unable to connect. Timeout!"
        );
        assert_eq!(zenoh_reason(&"plain reason"), "plain reason");
    }
}
