//! The zenoh flags of every subcommand that opens a zenoh session (`rig sim`, `router`,
//! `experiment --rig zenoh:ID`; `serve` has its own spellings of the endpoints and shares
//! [`TlsArgs`]): endpoints, a configuration file, scouting, the mode and TLS; and the gRPC
//! client of the subcommands that talk to a server (`queue`, `book`).

use std::path::PathBuf;

use anyhow::{bail, Context};
use pamrc_rig::{TlsOptions, ZenohMode, ZenohOptions};

/// TLS of the zenoh links: the lab CA, and this node's certificate and key for mutual TLS
/// (all from `pamrc certs`). Used by `tls/HOST:PORT` endpoints.
#[derive(Debug, Clone, Default, clap::Args)]
pub struct TlsArgs {
    /// The lab CA certificate (PEM, from `pamrc certs init`): the only one trusted on tls/
    /// links.
    #[arg(long, value_name = "FILE")]
    pub zenoh_tls_ca: Option<PathBuf>,
    /// This node's certificate (PEM, from `pamrc certs issue`): shown on every tls/ link
    /// (mutual TLS); the router's access control knows the node by its common name.
    #[arg(long, value_name = "FILE")]
    pub zenoh_tls_cert: Option<PathBuf>,
    /// This node's private key (PEM), with --zenoh-tls-cert.
    #[arg(long, value_name = "FILE")]
    pub zenoh_tls_key: Option<PathBuf>,
}

impl TlsArgs {
    /// The TLS options, if any flag is given; refuses incomplete sets.
    pub fn options(&self) -> anyhow::Result<Option<TlsOptions>> {
        let identity = match (&self.zenoh_tls_cert, &self.zenoh_tls_key) {
            (Some(certificate), Some(private_key)) => Some(pamrc_rig::TlsIdentity {
                certificate: certificate.clone(),
                private_key: private_key.clone(),
            }),
            (None, None) => None,
            (Some(_), None) => bail!("--zenoh-tls-cert needs its private key: add --zenoh-tls-key FILE"),
            (None, Some(_)) => bail!("--zenoh-tls-key needs its certificate: add --zenoh-tls-cert FILE"),
        };
        match (&self.zenoh_tls_ca, identity) {
            (Some(ca), identity) => Ok(Some(TlsOptions {
                root_ca: ca.clone(),
                identity,
            })),
            (None, Some(_)) => bail!(
                "--zenoh-tls-cert needs the lab CA that signed the other nodes' certificates: add --zenoh-tls-ca ca.crt"
            ),
            (None, None) => Ok(None),
        }
    }

    fn is_given(&self) -> bool {
        self.zenoh_tls_ca.is_some() || self.zenoh_tls_cert.is_some() || self.zenoh_tls_key.is_some()
    }
}

/// Zenoh endpoints and settings shared by the subcommands that open a session.
#[derive(Debug, Clone, clap::Args)]
pub struct ZenohArgs {
    /// Listen on this endpoint, e.g. tcp/127.0.0.1:7447 or tls/0.0.0.0:7447 (repeatable).
    /// Default: nowhere.
    #[arg(long = "listen", value_name = "ENDPOINT")]
    listen: Vec<String>,
    /// Connect to this endpoint, e.g. tcp/127.0.0.1:7447 or tls/router.lab:7447
    /// (repeatable).
    #[arg(long = "connect", value_name = "ENDPOINT")]
    connect: Vec<String>,
    /// A zenoh JSON5 configuration file (e.g. deploy/zenoh-lab-secure-router.json5); the
    /// flags given here override it, the rest of the file stands.
    #[arg(long = "zenoh-config", value_name = "FILE")]
    zenoh_config: Option<PathBuf>,
    /// Enable UDP multicast scouting (reaches every host on the LAN).
    #[arg(long)]
    multicast_scouting: bool,
    /// Enable gossip scouting.
    #[arg(long)]
    gossip: bool,
    /// Zenoh role of this process: peer (default; on one host) or client (through a router).
    /// Ignored by `pamrc router`, which is always a router.
    #[arg(long, value_enum)]
    zenoh_mode: Option<ZenohMode>,
    #[command(flatten)]
    tls: TlsArgs,
}

impl ZenohArgs {
    /// Whether any of these flags is given.
    pub fn is_given(&self) -> bool {
        !self.listen.is_empty()
            || !self.connect.is_empty()
            || self.zenoh_config.is_some()
            || self.multicast_scouting
            || self.gossip
            || self.zenoh_mode.is_some()
            || self.tls.is_given()
    }

    /// The session options in `mode`.
    pub fn options_as(&self, mode: ZenohMode) -> anyhow::Result<ZenohOptions> {
        Ok(ZenohOptions {
            mode,
            listen: self.listen.clone(),
            connect: self.connect.clone(),
            multicast_scouting: self.multicast_scouting,
            gossip: self.gossip,
            tls: self.tls.options()?,
            config_file: self.zenoh_config.clone(),
            ..ZenohOptions::default()
        })
    }

    /// Opens a session in `--zenoh-mode`, or `default` if not given.
    pub fn open(&self, default: ZenohMode) -> anyhow::Result<zenoh::Session> {
        self.open_as(self.zenoh_mode.unwrap_or(default))
    }

    /// Opens a session in `mode`.
    pub fn open_as(&self, mode: ZenohMode) -> anyhow::Result<zenoh::Session> {
        Ok(self.options_as(mode)?.open()?)
    }
}

/// Where a client subcommand (`queue`, `book`) reaches the server, and with what key.
#[derive(Debug, Clone, clap::Args)]
pub struct ServerArgs {
    /// The server's gRPC address.
    #[arg(long, global = true, value_name = "ADDR", default_value = "http://127.0.0.1:50051")]
    pub server: String,
    /// API key (default: the PAMRC_API_KEY environment variable).
    #[arg(long, global = true, value_name = "KEY")]
    pub api_key: Option<String>,
    /// CA certificate (PEM) of a TLS server (default: the file PAMRC_CA_CERT names).
    #[arg(long, global = true, value_name = "PEM")]
    pub ca_cert: Option<PathBuf>,
}

impl ServerArgs {
    /// A client of the server calling itself `client_id`, with the key and CA certificate
    /// when given (else `PAMRC_API_KEY` / `PAMRC_CA_CERT`).
    pub async fn connect(&self, client_id: &str) -> anyhow::Result<pamrc_client::Client> {
        let mut c = pamrc_client::ClientConfig::new(&self.server).client_id(client_id);
        c.api_key = self.api_key.clone();
        if let Some(p) = &self.ca_cert {
            c.ca_pem = Some(std::fs::read(p).with_context(|| format!("reading the CA certificate {}", p.display()))?);
        }
        Ok(pamrc_client::Client::connect_with(c).await?)
    }
}

/// Unix milliseconds as an RFC 3339 UTC time to the second (`-` for 0 or less: not yet).
pub fn rfc3339_ms(ms: i64) -> String {
    if ms <= 0 {
        return "-".into();
    }
    let t = std::time::UNIX_EPOCH + std::time::Duration::from_millis(ms as u64);
    humantime::format_rfc3339_seconds(t).to_string()
}
