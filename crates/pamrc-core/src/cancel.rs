//! Cooperative cancellation of long computations (IPC, training), without any async
//! runtime: a shared flag that the caller sets and the computation polls between blocks of
//! work. A cancelled computation returns an error promptly (within one block) and leaves
//! nothing half-written.

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;

/// A cancellation flag; clones share it.
#[derive(Debug, Clone, Default)]
pub struct Cancel(Arc<AtomicBool>);

impl Cancel {
    /// A flag that is not set.
    pub fn new() -> Self {
        Self::default()
    }

    /// A flag nobody sets (for callers without cancellation).
    pub fn never() -> Self {
        Self::default()
    }

    /// Sets the flag: the computations polling it stop at their next check.
    pub fn cancel(&self) {
        self.0.store(true, Ordering::Relaxed);
    }

    /// Whether the flag is set.
    pub fn is_cancelled(&self) -> bool {
        self.0.load(Ordering::Relaxed)
    }
}

/// Sets its flag when dropped: a computation tied to the lifetime of a request stops when
/// the request goes away (a client that disconnects, a deadline that passes).
#[derive(Debug)]
pub struct CancelOnDrop(pub Cancel);

impl Drop for CancelOnDrop {
    fn drop(&mut self) {
        self.0.cancel();
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn clones_share_the_flag_and_drop_guards_set_it() {
        let c = Cancel::new();
        let d = c.clone();
        assert!(!d.is_cancelled());
        drop(CancelOnDrop(c));
        assert!(d.is_cancelled());
    }
}
