//! The thread that owns the server's connection to the state store, and its async handle.
//!
//! One owner: every read and write of the server goes to this thread as a job (a closure
//! over `&mut Store`, answered over a oneshot), so no connection is shared and no SQLite
//! call runs on the async executor. Audit entries queue here too and are written in
//! batches, one transaction each, between jobs and in order with them.

use tokio::sync::{mpsc, oneshot};

use super::audit::AuditEntry;
use super::{Store, StoreError, StoreResult};

/// Jobs and audit entries waiting for the store thread; a full queue makes callers wait
/// (audit entries are never dropped).
pub const STORE_QUEUE: usize = 4096;

type Job = Box<dyn FnOnce(&mut Store) + Send>;

enum Msg {
    Job(Job),
    Audit(AuditEntry),
}

/// A handle on the store thread (cheap to clone).
#[derive(Clone, Debug)]
pub struct StoreHandle {
    tx: mpsc::Sender<Msg>,
}

impl StoreHandle {
    /// Starts the thread that owns `store`.
    pub fn spawn(mut store: Store) -> StoreResult<Self> {
        let (tx, mut rx) = mpsc::channel::<Msg>(STORE_QUEUE);
        std::thread::Builder::new()
            .name("pamrc-store".into())
            .spawn(move || {
                let mut batch: Vec<AuditEntry> = Vec::new();
                while let Some(first) = rx.blocking_recv() {
                    let mut next = Some(first);
                    while let Some(msg) = next.take() {
                        match msg {
                            Msg::Audit(a) => batch.push(a),
                            Msg::Job(job) => {
                                flush(&mut store, &mut batch);
                                job(&mut store);
                            }
                        }
                        next = rx.try_recv().ok();
                    }
                    flush(&mut store, &mut batch);
                }
            })
            .map_err(|e| StoreError::Invalid(format!("cannot start the state store thread: {e}")))?;
        Ok(Self { tx })
    }

    /// Runs `f` on the store thread and returns its result.
    pub async fn call<T: Send + 'static>(
        &self,
        f: impl FnOnce(&mut Store) -> StoreResult<T> + Send + 'static,
    ) -> StoreResult<T> {
        let (reply, rx) = oneshot::channel();
        let job: Job = Box::new(move |s| {
            let _ = reply.send(f(s));
        });
        self.tx.send(Msg::Job(job)).await.map_err(|_| StoreError::Closed)?;
        rx.await.map_err(|_| StoreError::Closed)?
    }

    /// Queues an audit entry (waits only while [`STORE_QUEUE`] entries are ahead of it).
    pub async fn audit(&self, entry: AuditEntry) {
        if self.tx.send(Msg::Audit(entry)).await.is_err() {
            tracing::error!("the state store is closed: an audit entry was not written");
        }
    }

    /// Returns once everything queued before it is written.
    pub async fn flush(&self) -> StoreResult<()> {
        self.call(|_| Ok(())).await
    }
}

fn flush(store: &mut Store, batch: &mut Vec<AuditEntry>) {
    if batch.is_empty() {
        return;
    }
    if let Err(e) = store.append_audit(batch) {
        tracing::error!(entries = batch.len(), "writing the audit log failed: {e}");
    }
    batch.clear();
}
