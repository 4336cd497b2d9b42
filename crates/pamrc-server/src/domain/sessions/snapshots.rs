//! The readout versions a session keeps: a readout that learns online changes at every
//! update (issue 26), and a user who wants the weights of ten minutes ago asks for a
//! version. The session thread keeps a snapshot of every set or trained readout, of each
//! phase's end, and one every `every_steps` steps of an online phase; the newest `max` of
//! them (bounded memory: `max` × (D × K + K) values).

use std::collections::VecDeque;

use crate::base::error::{ApiError, ApiResult};
use pamrc_core::reservoir::Readout;

/// A readout as the session had it: its version (`StepOutcome::readout_version`: one more
/// at every change) and the session step it was taken after.
#[derive(Debug, Clone)]
pub struct ReadoutSnapshot {
    /// Version of the readout.
    pub version: u64,
    /// Steps the session had taken when it was this readout.
    pub step: u64,
    /// The weights.
    pub readout: Readout,
}

/// What `GetReadout` answers: the readout asked for and the versions the session keeps.
#[derive(Debug, Clone)]
pub struct ReadoutVersions {
    /// The current readout, or the kept snapshot asked for.
    pub snapshot: ReadoutSnapshot,
    /// Versions with a snapshot, oldest first (the current one included).
    pub kept: Vec<u64>,
}

/// The session thread's snapshots, oldest first.
pub(super) struct Snapshots {
    kept: VecDeque<ReadoutSnapshot>,
    max: usize,
    every_steps: u64,
}

impl Snapshots {
    /// Keeps the newest `max` (>= 1), one every `every_steps` steps of an online phase.
    pub(super) fn new(max: usize, every_steps: u64) -> Self {
        Self {
            kept: VecDeque::new(),
            max: max.max(1),
            every_steps: every_steps.max(1),
        }
    }

    /// Keeps `readout` as version `version` after `step` steps, unless that version is kept
    /// already (false); the oldest goes when more than `max` are kept.
    pub(super) fn keep(&mut self, version: u64, step: u64, readout: &Readout) -> bool {
        if self.kept.back().is_some_and(|s| s.version == version) {
            return false;
        }
        self.kept.push_back(ReadoutSnapshot {
            version,
            step,
            readout: readout.clone(),
        });
        while self.kept.len() > self.max {
            self.kept.pop_front();
        }
        true
    }

    /// Whether an online phase at session step `step` is due a snapshot.
    pub(super) fn due(&self, step: u64) -> bool {
        self.kept
            .back()
            .is_none_or(|s| step.saturating_sub(s.step) >= self.every_steps)
    }

    /// The answer to `GetReadout`: `version` (None: the current one, `current`), with the
    /// kept versions. NOT_FOUND names the versions kept when `version` is not one of them.
    pub(super) fn answer(
        &self,
        session: &str,
        version: Option<u64>,
        current: Option<ReadoutSnapshot>,
    ) -> ApiResult<Option<ReadoutVersions>> {
        let mut kept: Vec<u64> = self.kept.iter().map(|s| s.version).collect();
        if let Some(c) = &current {
            if kept.last() != Some(&c.version) {
                kept.push(c.version);
            }
        }
        let snapshot = match (version, current) {
            (None, None) => return Ok(None),
            (None, Some(c)) => c,
            (Some(v), current) => match current.filter(|c| c.version == v) {
                Some(c) => c,
                None => self.kept.iter().find(|s| s.version == v).cloned().ok_or_else(|| {
                    let range = match (kept.first(), kept.last()) {
                        (Some(a), Some(b)) => format!(
                            "it keeps {} versions between {a} and {b} (ReadoutDocument.kept_versions lists them)",
                            kept.len()
                        ),
                        _ => "it has no readout yet".to_string(),
                    };
                    ApiError::NotFound(format!(
                        "session {session} keeps no snapshot of readout version {v}: {range}; ask for one of them, or none for the current readout"
                    ))
                })?,
            },
        };
        Ok(Some(ReadoutVersions { snapshot, kept }))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn readout(w: f64) -> Readout {
        Readout::from_weights(2, vec![w, w], vec![0.0]).unwrap()
    }

    #[test]
    fn keeps_the_newest_and_answers_by_version() {
        let mut s = Snapshots::new(3, 10);
        assert!(s.due(0));
        for v in 1..=5 {
            assert!(s.keep(v, v * 10, &readout(v as f64)));
        }
        assert!(!s.keep(5, 50, &readout(5.0)));
        assert!(!s.due(59) && s.due(60));
        let current = ReadoutSnapshot {
            version: 7,
            step: 65,
            readout: readout(7.0),
        };
        let a = s.answer("s", None, Some(current.clone())).unwrap().unwrap();
        assert_eq!((a.snapshot.version, a.kept), (7, vec![3, 4, 5, 7]));
        let b = s.answer("s", Some(4), Some(current.clone())).unwrap().unwrap();
        assert_eq!((b.snapshot.version, b.snapshot.step), (4, 40));
        assert_eq!(b.snapshot.readout.weights, vec![4.0, 4.0]);
        let e = s.answer("s", Some(2), Some(current)).unwrap_err().to_string();
        assert!(e.contains("version 2") && e.contains("between 3 and 7"), "{e}");
        assert!(Snapshots::new(1, 1).answer("s", None, None).unwrap().is_none());
    }
}
