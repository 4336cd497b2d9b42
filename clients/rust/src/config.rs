//! How a [`crate::Client`] reaches a server: address, API key, TLS; and the messages of a
//! connection that fails (plaintext against TLS, an untrusted certificate, a missing client
//! certificate).

use std::time::Duration;

use tokio::io::{AsyncReadExt, AsyncWriteExt};
use tonic::transport::{Certificate, ClientTlsConfig, Identity};
use tonic::Status;

use crate::{Error, Result, DEFAULT_TIMEOUT, DEFAULT_WAIT_TIMEOUT};

/// Environment variable with the API key, read when [`ClientConfig::api_key`] is not set.
pub const API_KEY_ENV: &str = "PAMRC_API_KEY";
/// Environment variable with the path of the CA certificate (PEM) of a TLS server, read
/// when [`ClientConfig::ca_pem`] is not set (for `https://` addresses and addresses
/// without a scheme).
pub const CA_CERT_ENV: &str = "PAMRC_CA_CERT";
/// How long the plaintext probe of a failed connection waits for the server's first bytes.
const PROBE_TIMEOUT: Duration = Duration::from_secs(2);

/// Settings of a connection.
#[derive(Clone)]
pub struct ClientConfig {
    /// `http://HOST:PORT` (plaintext), `https://HOST:PORT` (TLS), or `HOST:PORT` (TLS when
    /// a CA is given, plaintext otherwise).
    pub addr: String,
    /// Display label sent as `x-pamrc-client` (a server without keys also uses it as the
    /// caller's name).
    pub client_id: String,
    /// API key (`pamrc_<id>_<secret>`); `None`: `PAMRC_API_KEY` if set.
    pub api_key: Option<String>,
    /// CA certificate (PEM) that signed the server's certificate; `None`: the file named
    /// by `PAMRC_CA_CERT` if set.
    pub ca_pem: Option<Vec<u8>>,
    /// Client certificate and key (PEM) for a server with mutual TLS.
    pub identity_pem: Option<(Vec<u8>, Vec<u8>)>,
    /// Name to check the server's certificate against (default: the address's host).
    pub domain: Option<String>,
    /// Deadline of ordinary calls.
    pub timeout: Duration,
    /// Deadline of calls that wait for phases.
    pub wait_timeout: Duration,
    /// Read `PAMRC_API_KEY` / `PAMRC_CA_CERT` for what is not set (default true).
    pub use_env: bool,
}

impl std::fmt::Debug for ClientConfig {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("ClientConfig")
            .field("addr", &self.addr)
            .field("client_id", &self.client_id)
            .field("api_key", &self.api_key.as_ref().map(|_| "(set)"))
            .field("ca_pem", &self.ca_pem.as_ref().map(|c| format!("{} bytes", c.len())))
            .field("identity_pem", &self.identity_pem.as_ref().map(|_| "(set)"))
            .field("domain", &self.domain)
            .field("use_env", &self.use_env)
            .finish()
    }
}

impl ClientConfig {
    /// The defaults for `addr`: client id `pamrc-client`, key and CA from the environment.
    pub fn new(addr: &str) -> Self {
        Self {
            addr: addr.to_string(),
            client_id: "pamrc-client".into(),
            api_key: None,
            ca_pem: None,
            identity_pem: None,
            domain: None,
            timeout: DEFAULT_TIMEOUT,
            wait_timeout: DEFAULT_WAIT_TIMEOUT,
            use_env: true,
        }
    }

    /// The display label.
    pub fn client_id(mut self, id: &str) -> Self {
        self.client_id = id.to_string();
        self
    }

    /// The API key.
    pub fn api_key(mut self, key: &str) -> Self {
        self.api_key = Some(key.to_string());
        self
    }

    /// The CA certificate (PEM) of the server: TLS.
    pub fn ca_pem(mut self, pem: Vec<u8>) -> Self {
        self.ca_pem = Some(pem);
        self
    }

    /// A client certificate and key (PEM), for mutual TLS.
    pub fn identity_pem(mut self, cert: Vec<u8>, key: Vec<u8>) -> Self {
        self.identity_pem = Some((cert, key));
        self
    }

    /// The name the server's certificate must carry.
    pub fn domain(mut self, name: &str) -> Self {
        self.domain = Some(name.to_string());
        self
    }

    /// Deadlines of ordinary and waiting calls.
    pub fn timeouts(mut self, call: Duration, wait: Duration) -> Self {
        self.timeout = call;
        self.wait_timeout = wait;
        self
    }

    /// Ignore `PAMRC_API_KEY` and `PAMRC_CA_CERT`.
    pub fn without_env(mut self) -> Self {
        self.use_env = false;
        self
    }

    pub(crate) fn resolve(&self) -> Result<Resolved> {
        let env = |k: &str| {
            self.use_env
                .then(|| std::env::var(k).ok())
                .flatten()
                .filter(|v| !v.trim().is_empty())
        };
        let api_key = self
            .api_key
            .clone()
            .or_else(|| env(API_KEY_ENV))
            .map(|k| k.trim().to_string());
        let (scheme, rest) = match self.addr.split_once("://") {
            Some((s, r)) => (Some(s.to_ascii_lowercase()), r.to_string()),
            None => (None, self.addr.clone()),
        };
        let env_ca = || -> Result<Option<Vec<u8>>> {
            match env(CA_CERT_ENV) {
                None => Ok(None),
                Some(path) => std::fs::read(&path)
                    .map(Some)
                    .map_err(|e| Error::Invalid(format!("{CA_CERT_ENV}={path}: cannot read the CA certificate: {e}"))),
            }
        };
        let ca = match scheme.as_deref() {
            Some("http") => {
                if self.ca_pem.is_some() || self.identity_pem.is_some() {
                    return Err(Error::Invalid(format!(
                        "{} is a plaintext address (http://) but TLS settings were given: use https://{rest}",
                        self.addr
                    )));
                }
                None
            }
            Some("https") => match self.ca_pem.clone().map(Some).map_or_else(env_ca, Ok)? {
                Some(ca) => Some(ca),
                None => {
                    return Err(Error::Invalid(format!(
                        "{} is a TLS address but no CA certificate was given: set ClientConfig::ca_pem or {CA_CERT_ENV} to the PEM file of the CA that signed the server's certificate",
                        self.addr
                    )))
                }
            },
            None => self.ca_pem.clone().map(Some).map_or_else(env_ca, Ok)?,
            Some(other) => {
                return Err(Error::Invalid(format!(
                    "{}: the scheme must be http:// or https://, not {other}://",
                    self.addr
                )))
            }
        };
        let host_port = rest.trim_end_matches('/').to_string();
        let tls = match ca {
            None => None,
            Some(ca) => {
                let mut t = ClientTlsConfig::new().ca_certificate(Certificate::from_pem(ca));
                if let Some((cert, key)) = &self.identity_pem {
                    t = t.identity(Identity::from_pem(cert, key));
                }
                if let Some(d) = &self.domain {
                    t = t.domain_name(d.clone());
                }
                Some(t)
            }
        };
        let url = format!("{}://{host_port}", if tls.is_some() { "https" } else { "http" });
        Ok(Resolved {
            url,
            host_port,
            client_id: self.client_id.clone(),
            api_key,
            tls,
            has_identity: self.identity_pem.is_some(),
        })
    }
}

/// A configuration checked and completed from the environment.
#[derive(Debug, Clone)]
pub(crate) struct Resolved {
    pub url: String,
    pub host_port: String,
    pub client_id: String,
    pub api_key: Option<String>,
    pub tls: Option<ClientTlsConfig>,
    /// A client certificate is configured (mutual TLS).
    pub has_identity: bool,
}

/// An error and its sources, as one line.
pub(crate) fn chain(e: &(dyn std::error::Error + 'static)) -> String {
    let mut out = e.to_string();
    let mut cur = e.source();
    while let Some(s) = cur {
        let m = s.to_string();
        if !out.contains(&m) {
            out.push_str(": ");
            out.push_str(&m);
        }
        cur = s.source();
    }
    out
}

const MTLS_HINT: &str = "the server requires a client certificate (mutual TLS): set ClientConfig::identity_pem to a certificate signed by the server's client CA";

/// What a TLS failure means, if `text` (an error chain) is one. `has_identity`: whether
/// this client shows a certificate.
fn tls_meaning(text: &str, has_identity: bool) -> Option<&'static str> {
    let t = text.to_ascii_lowercase();
    if t.contains("certificaterequired") || t.contains("certificate required") {
        Some(MTLS_HINT)
    } else if !has_identity
        && (t.contains("connection closed")
            || t.contains("canceled")
            || t.contains("reset by peer")
            || t.contains("broken pipe"))
    {
        // In TLS 1.3 the server checks the client's certificate after the client thinks the
        // handshake is done: its "certificate required" alert and the close race, and the
        // client often sees only the close.
        Some("the server closed the connection right after the TLS handshake; a server that requires a client certificate (mutual TLS) does that: set ClientConfig::identity_pem to a certificate signed by the server's client CA")
    } else if t.contains("unknownissuer") || t.contains("badsignature") || t.contains("invalid peer certificate") {
        Some("the server's certificate is not signed by the CA given: set ClientConfig::ca_pem (or PAMRC_CA_CERT) to the CA that signed it, and check that the address matches a name in the certificate")
    } else if t.contains("notvalidforname") {
        Some("the server's certificate does not name this address: connect by a name it carries, or set ClientConfig::domain")
    } else if t.contains("invalidcontenttype") || t.contains("corrupt message") || t.contains("wrong version") {
        Some("the server does not speak TLS: connect with http://")
    } else if t.contains("alert") || t.contains("handshake") || t.contains("tls") {
        Some("the TLS handshake failed")
    } else {
        None
    }
}

pub(crate) fn connect_error(r: &Resolved, e: &tonic::transport::Error) -> Error {
    let text = chain(e);
    match (r.tls.is_some(), tls_meaning(&text, r.has_identity)) {
        (true, Some(meaning)) => Error::Tls {
            addr: r.url.clone(),
            reason: format!("{meaning} ({text})"),
        },
        _ => Error::Connect {
            addr: r.url.clone(),
            reason: text,
        },
    }
}

pub(crate) async fn transport_error(r: &Resolved, s: &Status) -> Error {
    let text = chain(s);
    if r.tls.is_some() {
        return Error::Tls {
            addr: r.url.clone(),
            reason: format!(
                "{} ({text})",
                tls_meaning(&text, r.has_identity).unwrap_or("the connection failed")
            ),
        };
    }
    let reason = match probe_tls(&r.host_port).await {
        Some(true) => format!(
            "the server speaks TLS and this client connected in plaintext: connect to https://{} with the server's CA certificate (ClientConfig::ca_pem or {CA_CERT_ENV}) ({text})",
            r.host_port
        ),
        Some(false) => format!(
            "the server closed the connection without answering HTTP/2: it probably requires TLS; connect to https://{} with its CA certificate (ClientConfig::ca_pem or {CA_CERT_ENV}) ({text})",
            r.host_port
        ),
        None => text,
    };
    Error::Connect {
        addr: r.url.clone(),
        reason,
    }
}

/// Sends the HTTP/2 preface in plaintext and reads the answer: `Some(true)` if the server
/// answered with a TLS record (an alert), `Some(false)` if it closed without a byte, `None`
/// if it answered otherwise or not at all.
async fn probe_tls(host_port: &str) -> Option<bool> {
    let probe = async {
        let mut s = tokio::net::TcpStream::connect(host_port).await.ok()?;
        s.write_all(b"PRI * HTTP/2.0\r\n\r\nSM\r\n\r\n").await.ok()?;
        let mut buf = [0u8; 5];
        match s.read(&mut buf).await {
            Ok(0) | Err(_) => Some(false),
            // A TLS record: content type alert (21) or handshake (22), version 3.x.
            Ok(n) if n >= 2 && (buf[0] == 21 || buf[0] == 22) && buf[1] == 3 => Some(true),
            Ok(_) => None,
        }
    };
    tokio::time::timeout(PROBE_TIMEOUT, probe).await.ok().flatten()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn schemes_choose_plaintext_or_tls_and_bad_combinations_are_refused() {
        let r = ClientConfig::new("127.0.0.1:1").without_env().resolve().unwrap();
        assert_eq!(r.url, "http://127.0.0.1:1");
        assert!(r.tls.is_none() && r.api_key.is_none());
        let r = ClientConfig::new("127.0.0.1:1")
            .without_env()
            .ca_pem(b"-----BEGIN CERTIFICATE-----".to_vec())
            .api_key(" pamrc_x ")
            .resolve()
            .unwrap();
        assert_eq!(r.url, "https://127.0.0.1:1");
        assert_eq!(r.api_key.as_deref(), Some("pamrc_x"));
        let e = ClientConfig::new("http://h:1")
            .without_env()
            .ca_pem(vec![])
            .resolve()
            .unwrap_err();
        assert!(e.to_string().contains("use https://h:1"), "{e}");
        let e = ClientConfig::new("https://h:1").without_env().resolve().unwrap_err();
        assert!(e.to_string().contains("no CA certificate"), "{e}");
        let e = ClientConfig::new("ftp://h:1").without_env().resolve().unwrap_err();
        assert!(e.to_string().contains("http:// or https://"), "{e}");
        assert!(!format!("{:?}", ClientConfig::new("h:1").api_key("secret")).contains("secret"));
    }
}
