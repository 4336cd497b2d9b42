//! TLS of the gRPC listener: rustls through tonic (ring crypto provider), with an optional
//! client CA for mutual TLS (a client without a certificate signed by it is refused during
//! the handshake).

use std::path::Path;

use tonic::transport::{Certificate, Identity, ServerTlsConfig};

use crate::base::error::{ApiError, ApiResult};

/// PEM files of the server's TLS.
#[derive(Clone)]
pub struct TlsFiles {
    /// Certificate chain (PEM).
    pub cert_pem: Vec<u8>,
    /// Private key (PEM).
    pub key_pem: Vec<u8>,
    /// CA of the client certificates (PEM); none: clients need no certificate.
    pub client_ca_pem: Option<Vec<u8>>,
}

impl std::fmt::Debug for TlsFiles {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("TlsFiles")
            .field("cert_pem", &format!("{} bytes", self.cert_pem.len()))
            .field("key_pem", &"(hidden)")
            .field("mutual", &self.client_ca_pem.is_some())
            .finish()
    }
}

fn read(flag: &str, path: &Path, marker: &str) -> ApiResult<Vec<u8>> {
    let bytes =
        std::fs::read(path).map_err(|e| ApiError::InvalidArgument(format!("{flag} {}: {e}", path.display())))?;
    let text = String::from_utf8_lossy(&bytes);
    if !text.contains("-----BEGIN ") || !text.contains(marker) {
        return Err(ApiError::InvalidArgument(format!(
            "{flag} {}: not a PEM file with a {marker} block",
            path.display()
        )));
    }
    Ok(bytes)
}

impl TlsFiles {
    /// Reads and checks `--tls-cert`, `--tls-key` and `--tls-client-ca`.
    pub fn load(cert: &Path, key: &Path, client_ca: Option<&Path>) -> ApiResult<Self> {
        let files = Self {
            cert_pem: read("--tls-cert", cert, "CERTIFICATE-----")?,
            key_pem: read("--tls-key", key, "PRIVATE KEY-----")?,
            client_ca_pem: client_ca
                .map(|p| read("--tls-client-ca", p, "CERTIFICATE-----"))
                .transpose()?,
        };
        // rustls parses everything here, so a bad key is reported at start, not at the
        // first connection.
        tonic::transport::Server::builder()
            .tls_config(files.server_config())
            .map_err(|e| ApiError::InvalidArgument(format!("TLS certificate or key refused: {e}")))?;
        Ok(files)
    }

    /// tonic's server configuration.
    pub fn server_config(&self) -> ServerTlsConfig {
        let mut c = ServerTlsConfig::new().identity(Identity::from_pem(&self.cert_pem, &self.key_pem));
        if let Some(ca) = &self.client_ca_pem {
            c = c.client_ca_root(Certificate::from_pem(ca)).client_auth_optional(false);
        }
        c
    }
}
