//! The job pool: long work (IPC, analysis of recordings, exports, rig resets, training) runs
//! here, on a fixed number of threads apart from the gRPC executor and the session loops, so
//! no single request can starve the server. Parallel numerics inside a job (rayon) use the
//! same threads, so the pool bounds them too.
//!
//! Admission before any work: at most `max_jobs_per_caller` jobs of one caller and
//! `max_queued_jobs` in all (running or waiting), else RESOURCE_EXHAUSTED naming the limit.
//! Every job gets a [`Cancel`] flag, set when its request goes away (the future of
//! [`Jobs::run`] dropped: client disconnect or deadline) and when the server shuts down;
//! the computations poll it. A panic in a job becomes an INTERNAL error, the pool lives on.

use std::collections::BTreeMap;
use std::panic::{catch_unwind, AssertUnwindSafe};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Mutex, PoisonError};

use tokio::sync::oneshot;

use crate::base::error::{ApiError, ApiResult};
use crate::base::limits::{clip, exhausted, Limits};
use crate::base::quota::PerCaller;
use pamrc_core::cancel::{Cancel, CancelOnDrop};

/// A slot of the pool taken by one job; given back when the job ends (or never starts).
struct Slot {
    _caller: crate::base::quota::Held,
    id: u64,
    pool: Arc<Shared>,
}

impl Drop for Slot {
    fn drop(&mut self) {
        self.pool
            .active
            .lock()
            .unwrap_or_else(PoisonError::into_inner)
            .remove(&self.id);
    }
}

struct Shared {
    /// Cancel flags of the jobs admitted and not yet ended, by id.
    active: Mutex<BTreeMap<u64, Cancel>>,
    next: AtomicU64,
    stopping: AtomicBool,
}

/// A job submitted from synchronous code (a session thread): poll or wait for its outcome.
pub struct JobHandle<T> {
    /// Set to stop the job.
    pub cancel: Cancel,
    rx: oneshot::Receiver<ApiResult<T>>,
}

impl<T> JobHandle<T> {
    /// The outcome if the job has ended.
    pub fn try_take(&mut self) -> Option<ApiResult<T>> {
        match self.rx.try_recv() {
            Ok(r) => Some(r),
            Err(oneshot::error::TryRecvError::Empty) => None,
            Err(oneshot::error::TryRecvError::Closed) => {
                Some(Err(ApiError::Internal("the job ended without a result".into())))
            }
        }
    }
}

/// The pool.
pub struct Jobs {
    pool: rayon::ThreadPool,
    per_caller: PerCaller,
    max_queued: usize,
    shared: Arc<Shared>,
}

impl std::fmt::Debug for Jobs {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Jobs")
            .field("threads", &self.pool.current_num_threads())
            .field("active", &self.active())
            .finish_non_exhaustive()
    }
}

impl Jobs {
    /// A pool of `limits.job_threads` threads (0: one per core).
    pub fn new(limits: &Limits) -> ApiResult<Arc<Self>> {
        let threads = match limits.job_threads {
            0 => std::thread::available_parallelism().map_or(1, |n| n.get()),
            n => n,
        };
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .thread_name(|i| format!("pamrc-job-{i}"))
            .build()
            .map_err(|e| ApiError::Internal(format!("cannot start the job pool: {e}")))?;
        Ok(Arc::new(Self {
            pool,
            per_caller: PerCaller::new("max_jobs_per_caller", limits.max_jobs_per_caller),
            max_queued: limits.max_queued_jobs,
            shared: Arc::new(Shared {
                active: Mutex::new(BTreeMap::new()),
                next: AtomicU64::new(0),
                stopping: AtomicBool::new(false),
            }),
        }))
    }

    /// Jobs admitted and not yet ended.
    pub fn active(&self) -> usize {
        self.shared.active.lock().unwrap_or_else(PoisonError::into_inner).len()
    }

    fn admit(&self, caller: &str, what: &str) -> ApiResult<(Slot, Cancel)> {
        if self.shared.stopping.load(Ordering::Relaxed) {
            return Err(ApiError::Unavailable("the server is shutting down".into()));
        }
        let held = self.per_caller.take(caller, &format!("long jobs ({what})"))?;
        let cancel = Cancel::new();
        let id = self.shared.next.fetch_add(1, Ordering::Relaxed);
        {
            let mut active = self.shared.active.lock().unwrap_or_else(PoisonError::into_inner);
            if active.len() >= self.max_queued {
                return Err(exhausted(
                    "long jobs of the server",
                    active.len() + 1,
                    "max_queued_jobs",
                    self.max_queued,
                    "try again when one has finished",
                ));
            }
            active.insert(id, cancel.clone());
        }
        Ok((
            Slot {
                _caller: held,
                id,
                pool: self.shared.clone(),
            },
            cancel,
        ))
    }

    /// Queues `f` for `caller`; its outcome comes on the handle.
    pub fn submit<T: Send + 'static>(
        &self,
        caller: &str,
        what: &str,
        f: impl FnOnce(&Cancel) -> ApiResult<T> + Send + 'static,
    ) -> ApiResult<JobHandle<T>> {
        let (slot, cancel) = self.admit(caller, what)?;
        let (tx, rx) = oneshot::channel();
        let c = cancel.clone();
        let what = what.to_string();
        self.pool.spawn(move || {
            let outcome = if c.is_cancelled() {
                Err(ApiError::Cancelled(format!("{what} was cancelled before it started")))
            } else {
                catch_unwind(AssertUnwindSafe(|| f(&c))).unwrap_or_else(|panic| {
                    let why = panic
                        .downcast_ref::<&str>()
                        .map(|s| s.to_string())
                        .or_else(|| panic.downcast_ref::<String>().cloned())
                        .unwrap_or_default();
                    tracing::error!("job {what} panicked: {why}");
                    Err(ApiError::Internal(format!(
                        "{what} failed inside the server: {}",
                        clip(&why)
                    )))
                })
            };
            // The slot is free before the requester hears the outcome: a caller who sends
            // its next request on the answer must find it free (the slot was released after
            // the send, and a sequential client was refused max_jobs_per_caller at times).
            drop(slot);
            // The requester may have left: nobody to tell.
            let _ = tx.send(outcome);
        });
        Ok(JobHandle { cancel, rx })
    }

    /// Runs `f` for `caller` on the pool and waits for it. Dropping the returned future (the
    /// client disconnected, its deadline passed) cancels the job.
    pub async fn run<T: Send + 'static>(
        &self,
        caller: &str,
        what: &str,
        f: impl FnOnce(&Cancel) -> ApiResult<T> + Send + 'static,
    ) -> ApiResult<T> {
        let handle = self.submit(caller, what, f)?;
        let _cancel_on_drop = CancelOnDrop(handle.cancel.clone());
        match handle.rx.await {
            Ok(r) => r,
            Err(_) => Err(ApiError::Internal(format!("{what} ended without a result"))),
        }
    }

    /// Cancels every job and refuses new ones (server shutdown).
    pub fn shutdown(&self) {
        self.shared.stopping.store(true, Ordering::Relaxed);
        for c in self
            .shared
            .active
            .lock()
            .unwrap_or_else(PoisonError::into_inner)
            .values()
        {
            c.cancel();
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::time::Duration;

    fn pool(per_caller: usize, queued: usize) -> Arc<Jobs> {
        Jobs::new(&Limits {
            job_threads: 2,
            max_jobs_per_caller: per_caller,
            max_queued_jobs: queued,
            ..Limits::default()
        })
        .unwrap()
    }

    #[allow(clippy::disallowed_methods, reason = "a test job that waits on a pool thread")]
    fn spin(c: &Cancel) -> ApiResult<u32> {
        while !c.is_cancelled() {
            std::thread::sleep(Duration::from_millis(1));
        }
        Err(ApiError::Cancelled("stopped".into()))
    }

    async fn outcome<T>(mut h: JobHandle<T>) -> ApiResult<T> {
        loop {
            if let Some(o) = h.try_take() {
                return o;
            }
            tokio::time::sleep(Duration::from_millis(5)).await;
        }
    }

    #[tokio::test]
    async fn a_sequential_caller_always_finds_its_slot_free() {
        // One slot: each job is asked for as soon as the previous one answered.
        let jobs = pool(1, 2);
        for i in 0..2_000u32 {
            let got = jobs.run("alice", "tiny", move |_| Ok(i)).await;
            assert_eq!(
                got.unwrap(),
                i,
                "job {i} was refused although the previous one had answered"
            );
        }
    }

    #[tokio::test]
    async fn caps_cancellation_on_drop_and_shutdown() {
        let jobs = pool(1, 2);
        let a = jobs.submit("alice", "ipc", spin).unwrap();
        let e = jobs.submit("alice", "ipc", spin).err().unwrap().to_string();
        assert!(e.contains("max_jobs_per_caller = 1"), "{e}");
        let b = jobs.submit("bob", "ipc", spin).unwrap();
        let e = jobs.submit("carol", "ipc", spin).err().unwrap().to_string();
        assert!(e.contains("max_queued_jobs = 2"), "{e}");
        a.cancel.cancel();
        assert!(matches!(outcome(a).await, Err(ApiError::Cancelled(_))));
        assert_eq!(jobs.run("alice", "sum", |_| Ok(1 + 1)).await.unwrap(), 2);
        // A request that goes away (its future dropped mid-way) cancels its job.
        let seen = Arc::new(AtomicBool::new(false));
        let s = seen.clone();
        let j = jobs.clone();
        let task = tokio::spawn(async move {
            j.run("dave", "ipc", move |c| {
                let r = spin(c);
                s.store(true, Ordering::SeqCst);
                r
            })
            .await
        });
        tokio::time::sleep(Duration::from_millis(50)).await;
        task.abort();
        for _ in 0..1000 {
            if seen.load(Ordering::SeqCst) {
                break;
            }
            tokio::time::sleep(Duration::from_millis(5)).await;
        }
        assert!(seen.load(Ordering::SeqCst), "the dropped request's job was cancelled");
        jobs.shutdown();
        assert!(matches!(outcome(b).await, Err(ApiError::Cancelled(_))));
        assert!(matches!(
            jobs.submit("x", "y", |_| Ok(())),
            Err(ApiError::Unavailable(_))
        ));
    }

    #[tokio::test]
    async fn a_panicking_job_is_an_internal_error_and_the_pool_lives_on() {
        let jobs = pool(2, 4);
        #[allow(clippy::panic, reason = "the panic is the test")]
        let r = jobs
            .run("a", "boom", |_| -> ApiResult<()> { panic!("bad input") })
            .await;
        assert!(matches!(r, Err(ApiError::Internal(m)) if m.contains("bad input")));
        assert_eq!(jobs.run("a", "ok", |_| Ok(3)).await.unwrap(), 3);
    }
}
