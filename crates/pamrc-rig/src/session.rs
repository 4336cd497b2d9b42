//! Zenoh session configuration for rigs, controllers and routers. Explicit by default: a
//! session listens only where told (never zenoh's default `tcp/[::]:0`), multicast scouting
//! and gossip are off unless asked for, and the link lease is short so a rig that vanishes
//! is noticed within [`DEFAULT_LINK_LEASE_MS`].
//!
//! Between lab hosts the links are TLS with client certificates ([`TlsOptions`], zenoh's
//! `transport/link/tls`): every node trusts the lab CA only and shows its own certificate,
//! whose common name the router's access control matches (see [`crate::acl`]). A zenoh
//! configuration file ([`ZenohOptions::config_file`]) may stand under the options: they then
//! override only what they set.

use std::path::{Path, PathBuf};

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
    /// zenoh's name of the mode (`mode` in a configuration file).
    pub fn as_str(self) -> &'static str {
        match self {
            ZenohMode::Peer => "peer",
            ZenohMode::Client => "client",
            ZenohMode::Router => "router",
        }
    }
}

/// This node's identity on TLS links: its certificate chain and private key (PEM files, as
/// `pamrc certs issue` writes them).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct TlsIdentity {
    /// Certificate chain, PEM.
    pub certificate: PathBuf,
    /// Private key, PEM.
    pub private_key: PathBuf,
}

/// TLS of a node's links (zenoh's `transport/link/tls`). Used by `tls/HOST:PORT` endpoints.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct TlsOptions {
    /// The CA certificate (PEM) that signed the other nodes' certificates: the only one
    /// trusted (never the system's web roots).
    pub root_ca: PathBuf,
    /// This node's certificate and key. Given, links are mutual TLS: the node presents them
    /// when it connects and, when it listens, demands a certificate signed by `root_ca` from
    /// every node that connects. Without one, a node can only reach listeners that do not
    /// ask for client certificates.
    pub identity: Option<TlsIdentity>,
}

impl TlsOptions {
    /// Mutual TLS with `certificate` and `private_key`, trusting `root_ca`.
    pub fn mutual(
        root_ca: impl Into<PathBuf>,
        certificate: impl Into<PathBuf>,
        private_key: impl Into<PathBuf>,
    ) -> Self {
        Self {
            root_ca: root_ca.into(),
            identity: Some(TlsIdentity {
                certificate: certificate.into(),
                private_key: private_key.into(),
            }),
        }
    }

    /// Checks that every file is there and readable, so that a wrong path is reported as
    /// such rather than as a failed handshake.
    pub fn check_files(&self) -> Result<(), NetError> {
        let mut files = vec![("CA certificate", &self.root_ca)];
        if let Some(id) = &self.identity {
            files.push(("certificate", &id.certificate));
            files.push(("private key", &id.private_key));
        }
        for (what, path) in files {
            std::fs::File::open(path).map_err(|e| NetError::Config(format!("TLS {what} {}: {e}", path.display())))?;
        }
        Ok(())
    }

    /// Writes these settings into `config`.
    pub fn apply(&self, config: &mut Config) -> Result<(), NetError> {
        self.check_files()?;
        let path = |p: &Path| json_string(&p.display().to_string());
        insert(config, "transport/link/tls/root_ca_certificate", &path(&self.root_ca)?)?;
        match &self.identity {
            Some(id) => {
                let (cert, key) = (path(&id.certificate)?, path(&id.private_key)?);
                insert(config, "transport/link/tls/listen_certificate", &cert)?;
                insert(config, "transport/link/tls/listen_private_key", &key)?;
                insert(config, "transport/link/tls/connect_certificate", &cert)?;
                insert(config, "transport/link/tls/connect_private_key", &key)?;
                insert(config, "transport/link/tls/enable_mtls", "true")?;
            }
            None => insert(config, "transport/link/tls/enable_mtls", "false")?,
        }
        Ok(())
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
    /// TLS of `tls/` endpoints.
    pub tls: Option<TlsOptions>,
    /// A zenoh configuration file (JSON5) under these options. With one, the options
    /// override only what they set: the mode always; endpoints when given; scouting when
    /// enabled; TLS when given; the file keeps its lease, retry and access control.
    pub config_file: Option<PathBuf>,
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
            tls: None,
            config_file: None,
        }
    }
}

fn json_list(items: &[String]) -> Result<String, NetError> {
    serde_json::to_string(items).map_err(|e| NetError::Config(e.to_string()))
}

fn json_string(text: &str) -> Result<String, NetError> {
    serde_json::to_string(text).map_err(|e| NetError::Config(e.to_string()))
}

/// Every endpoint string under `key` (a list, or zenoh's per-mode object of lists).
fn endpoints_at(config: &Config, key: &str) -> Vec<String> {
    fn collect(value: &serde_json::Value, out: &mut Vec<String>) {
        match value {
            serde_json::Value::String(s) => out.push(s.clone()),
            serde_json::Value::Array(a) => a.iter().for_each(|v| collect(v, out)),
            serde_json::Value::Object(o) => o.values().for_each(|v| collect(v, out)),
            _ => {}
        }
    }
    let mut out = Vec::new();
    if let Some(v) = config.get_json(key).ok().and_then(|t| serde_json::from_str(&t).ok()) {
        collect(&v, &mut out);
    }
    out
}

fn is_set(config: &Config, key: &str) -> bool {
    config.get_json(key).is_ok_and(|v| v != "null")
}

/// Refuses the two ways a TLS setup silently goes wrong: `tls/` endpoints with no lab CA
/// (zenoh would fall back to the system's web roots, and the handshake with a lab
/// certificate fails with an obscure error), and TLS options given to a node none of whose
/// endpoints use TLS (they would be ignored, and the links be plain TCP).
pub fn check_tls(config: &Config, tls_given: bool) -> Result<(), NetError> {
    let endpoints: Vec<String> = ["listen/endpoints", "connect/endpoints"]
        .iter()
        .flat_map(|k| endpoints_at(config, k))
        .collect();
    let tls_endpoints: Vec<&String> = endpoints.iter().filter(|e| e.starts_with("tls/")).collect();
    let has_ca = is_set(config, "transport/link/tls/root_ca_certificate")
        || is_set(config, "transport/link/tls/root_ca_certificate_base64");
    if let Some(first) = tls_endpoints.first() {
        if !has_ca {
            return Err(NetError::Config(format!(
                "endpoint {first} uses TLS but no CA certificate is given: pass the lab CA (--zenoh-tls-ca ca.crt, from `pamrc certs init`) or set transport/link/tls/root_ca_certificate in the zenoh configuration"
            )));
        }
    } else if tls_given {
        return Err(NetError::Config(format!(
            "TLS options are given but no endpoint uses TLS ({}): write the endpoints as tls/HOST:PORT",
            if endpoints.is_empty() {
                "no endpoints at all".to_string()
            } else {
                endpoints.join(", ")
            }
        )));
    }
    Ok(())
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

    /// Applies every one of these options over `config` (zenoh's defaults): the explicit
    /// configuration of a node without a configuration file.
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
        if let Some(tls) = &self.tls {
            tls.apply(config)?;
        }
        Ok(())
    }

    /// Applies over a configuration file's `config` only what these options set: the mode,
    /// endpoints when given, scouting when enabled, TLS when given.
    pub fn apply_over_file(&self, config: &mut Config) -> Result<(), NetError> {
        insert(config, "mode", &format!("\"{}\"", self.mode.as_str()))?;
        if !self.listen.is_empty() {
            insert(config, "listen/endpoints", &json_list(&self.listen)?)?;
        }
        if !self.connect.is_empty() {
            insert(config, "connect/endpoints", &json_list(&self.connect)?)?;
        }
        if self.multicast_scouting {
            insert(config, "scouting/multicast/enabled", "true")?;
        }
        if self.gossip {
            insert(config, "scouting/gossip/enabled", "true")?;
        }
        if let Some(tls) = &self.tls {
            tls.apply(config)?;
        }
        Ok(())
    }

    /// The zenoh configuration of these options (over [`Self::config_file`] if set),
    /// checked for the TLS mistakes of [`check_tls`].
    pub fn config(&self) -> Result<Config, NetError> {
        let config = match &self.config_file {
            Some(path) => {
                let mut config = config_from_file(path)?;
                self.apply_over_file(&mut config)?;
                config
            }
            None => {
                let mut config = Config::default();
                self.apply(&mut config)?;
                config
            }
        };
        check_tls(&config, self.tls.is_some())?;
        Ok(config)
    }

    /// Opens a session (blocking; retries `connect` endpoints up to the connect timeout).
    pub fn open(&self) -> Result<Session, NetError> {
        let config = self.config()?;
        let tls_without_identity = self.tls.as_ref().is_some_and(|t| t.identity.is_none())
            && self.connect.iter().any(|e| e.starts_with("tls/"));
        zenoh::open(config).wait().map_err(|e| {
            let hint = if tls_without_identity {
                "this node has no certificate of its own, and a router that requires client certificates (mutual TLS, as the lab profile does) refuses it during the handshake: give it --zenoh-tls-cert and --zenoh-tls-key (pamrc certs issue); otherwise, is a router listening at the endpoint?"
            } else {
                "is a rig, server or router listening at the endpoint to connect to?"
            };
            NetError::Open(format!("{} ({hint})", zenoh_reason(&e)))
        })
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

    fn pem_files() -> (tempfile::TempDir, TlsOptions) {
        let dir = tempfile::tempdir().unwrap();
        for f in ["ca.crt", "n.crt", "n.key"] {
            std::fs::write(dir.path().join(f), "-----BEGIN CERTIFICATE-----\n").unwrap();
        }
        let p = dir.path();
        let tls = TlsOptions::mutual(p.join("ca.crt"), p.join("n.crt"), p.join("n.key"));
        (dir, tls)
    }

    #[test]
    fn tls_options_become_mutual_tls_settings() {
        let (_dir, tls) = pem_files();
        let o = ZenohOptions {
            mode: ZenohMode::Client,
            connect: vec!["tls/10.0.0.1:7447".into()],
            tls: Some(tls.clone()),
            ..ZenohOptions::default()
        };
        let c = o.config().unwrap();
        let ca = serde_json::to_string(&tls.root_ca.display().to_string()).unwrap();
        assert_eq!(c.get_json("transport/link/tls/root_ca_certificate").unwrap(), ca);
        assert_eq!(c.get_json("transport/link/tls/enable_mtls").unwrap(), "true");
        assert!(c
            .get_json("transport/link/tls/connect_certificate")
            .unwrap()
            .contains("n.crt"));
        assert!(c
            .get_json("transport/link/tls/listen_private_key")
            .unwrap()
            .contains("n.key"));
    }

    #[test]
    fn tls_mistakes_are_named() {
        let (dir, tls) = pem_files();
        // TLS options but plain TCP endpoints: the options would be ignored.
        let o = ZenohOptions {
            connect: vec!["tcp/10.0.0.1:7447".into()],
            tls: Some(tls.clone()),
            ..ZenohOptions::default()
        };
        let e = o.config().unwrap_err().to_string();
        assert!(
            e.contains("no endpoint uses TLS") && e.contains("tcp/10.0.0.1:7447"),
            "{e}"
        );
        // A tls/ endpoint with no CA.
        let e = ZenohOptions::connect("tls/10.0.0.1:7447")
            .config()
            .unwrap_err()
            .to_string();
        assert!(e.contains("--zenoh-tls-ca"), "{e}");
        // A missing file is named.
        let mut missing = tls;
        missing.root_ca = dir.path().join("nope.crt");
        let o = ZenohOptions {
            connect: vec!["tls/10.0.0.1:7447".into()],
            tls: Some(missing),
            ..ZenohOptions::default()
        };
        let e = o.config().unwrap_err().to_string();
        assert!(e.contains("TLS CA certificate") && e.contains("nope.crt"), "{e}");
    }

    #[test]
    fn a_config_file_keeps_what_the_options_do_not_set() {
        let dir = tempfile::tempdir().unwrap();
        let file = dir.path().join("z.json5");
        std::fs::write(
            &file,
            r#"{ mode: "peer", listen: { endpoints: ["tcp/127.0.0.1:7000"] }, transport: { link: { tx: { lease: 3000 } } } }"#,
        )
        .unwrap();
        let o = ZenohOptions {
            mode: ZenohMode::Router,
            config_file: Some(file.clone()),
            ..ZenohOptions::default()
        };
        let c = o.config().unwrap();
        assert_eq!(c.get_json("mode").unwrap(), "\"router\"");
        assert!(c.get_json("listen/endpoints").unwrap().contains("tcp/127.0.0.1:7000"));
        assert_eq!(c.get_json("transport/link/tx/lease").unwrap(), "3000");
        let o = ZenohOptions {
            listen: vec!["tcp/127.0.0.1:7001".into()],
            config_file: Some(file),
            ..ZenohOptions::default()
        };
        let c = o.config().unwrap();
        assert!(c.get_json("listen/endpoints").unwrap().contains("7001"));
        assert!(!c.get_json("listen/endpoints").unwrap().contains("7000"));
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
