//! A blocking wrapper: the async [`crate::Client`] on a runtime of its own, for programs and
//! scripts that are not async.

use tokio_stream::StreamExt;

use crate::{proto, Result, SessionOptions};

/// A blocking client.
#[derive(Debug)]
pub struct Client {
    rt: tokio::runtime::Runtime,
    inner: crate::Client,
}

/// A blocking session handle.
#[derive(Debug)]
pub struct Session<'a> {
    client: &'a Client,
    inner: crate::Session,
}

fn runtime() -> Result<tokio::runtime::Runtime> {
    tokio::runtime::Builder::new_multi_thread()
        .worker_threads(1)
        .enable_all()
        .build()
        .map_err(|e| crate::Error::Invalid(format!("cannot start a runtime: {e}")))
}

impl Client {
    /// Connects to `addr` as `client_id`.
    pub fn connect(addr: &str, client_id: &str) -> Result<Self> {
        let rt = runtime()?;
        let inner = rt.block_on(crate::Client::connect(addr, client_id))?;
        Ok(Self { rt, inner })
    }

    /// Connects with `config` (API key, TLS).
    pub fn connect_with(config: crate::ClientConfig) -> Result<Self> {
        let rt = runtime()?;
        let inner = rt.block_on(crate::Client::connect_with(config))?;
        Ok(Self { rt, inner })
    }

    /// Who this client is to the server (Admin.WhoAmI).
    pub fn who_am_i(&self) -> Result<proto::WhoAmIResponse> {
        self.rt.block_on(self.inner.who_am_i())
    }

    /// The async client.
    pub fn inner(&self) -> &crate::Client {
        &self.inner
    }

    /// Every rig.
    pub fn rigs(&self) -> Result<Vec<proto::RigState>> {
        self.rt.block_on(self.inner.rigs())
    }

    /// The next `n` samples of `rig`.
    pub fn samples(&self, rig: &str, n: usize) -> Result<Vec<proto::RigSamples>> {
        self.rt.block_on(async {
            let mut s = self.inner.stream_samples(&[rig]).await?;
            let mut out = Vec::with_capacity(n);
            while out.len() < n {
                match s.next().await {
                    Some(x) => out.push(x?),
                    None => break,
                }
            }
            Ok(out)
        })
    }

    /// Creates a session.
    pub fn create_session(&self, options: SessionOptions) -> Result<Session<'_>> {
        let inner = self.rt.block_on(self.inner.create_session(options))?;
        Ok(Session { client: self, inner })
    }

    /// A recording as Parquet bytes.
    pub fn export_recording(&self, id: &str) -> Result<Vec<u8>> {
        self.rt.block_on(self.inner.export_recording(id))
    }
}

impl Session<'_> {
    /// Session id.
    pub fn id(&self) -> &str {
        self.inner.id()
    }

    /// Runs `phases` and waits for them.
    pub fn run(&self, phases: Vec<proto::Phase>) -> Result<proto::RunResponse> {
        self.client.rt.block_on(self.inner.run(phases, true))
    }

    /// Trains the readout.
    pub fn train(&self) -> Result<proto::TrainResponse> {
        self.client.rt.block_on(self.inner.train())
    }

    /// Current info.
    pub fn info(&self) -> Result<proto::SessionInfo> {
        self.client.rt.block_on(self.inner.refresh())
    }

    /// Deletes the session.
    pub fn delete(self) -> Result<()> {
        self.client.rt.block_on(self.inner.delete())
    }
}
