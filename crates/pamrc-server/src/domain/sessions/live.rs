//! The live closed-loop bifurcation diagram of a session (paper Fig. 7), built as the
//! session steps: its closed-loop commands u_n of rig 0 are grouped into windows of constant
//! load, the first [`LIVE_DISCARD_STEPS`] of each dropped, and each window, once the load
//! moves on, becomes one column of the diagram — by the same functions as
//! `Analysis.Bifurcation` ([`crate::domain::analysis::extrema_branches`],
//! [`crate::domain::analysis::values_branches`]), so the live diagram equals the recording's.
//!
//! Fed by the session's own thread (like the recorder, never skipped: a diagram with holes
//! would differ from the recording's), at the cost of one push per closed-loop step and one
//! analysis of ~1,000 values per window. Readers get immutable snapshots from a `watch`
//! channel and never hold up the session.

use std::sync::Arc;

use tokio::sync::watch;

use crate::domain::analysis::{extrema_branches, values_branches};
use pamrc_core::reservoir::metrics::{welch, Spectrum};
use pamrc_core::reservoir::regime::{self, Attractor, Change};
use pamrc_core::reservoir::switch::{self, SwitchReading, SwitchRule};
use pamrc_proto::v1;

/// Steps dropped at the start of each load window before its extrema are taken: the
/// transient after a load change (paper Fig. 7 and spec 4 discard 1,000 of every 2,000).
pub const LIVE_DISCARD_STEPS: usize = 1000;
/// Windows a diagram keeps; older ones are dropped (a session at one load that switches
/// mode back and forth for days must not grow without bound). 1,024 windows hold 30 full
/// sweeps of the paper's 31 loads.
pub const MAX_WINDOWS: usize = 1024;
/// Commands of the last window kept for its spectrum and return map (the paper's windows
/// keep 1,000 after the discard).
pub const LAST_WINDOW_STEPS: usize = 4096;
/// Commands of a window analysed, after the discard: its latest this many (ten times the
/// paper's 1,000, the settled attractor). A session held at one load for hours keeps its
/// memory and the analysis on its own thread bounded, and its column at most ~5,000 points
/// (an extremum every other step at most), which a page draws at once; left unbounded, a
/// window of 864,000 steps gave a 2.5 MB column of 144,000 points that froze the browser
/// drawing it. `Analysis.Bifurcation` of the recording takes all of such a window.
pub const MAX_WINDOW_STEPS: usize = 10_000;

/// One column of the diagram: a window of constant load.
#[derive(Debug, Clone, PartialEq)]
pub struct Window {
    /// Load of rig 0, N.
    pub load_n: f64,
    /// Session step of the window's first closed-loop step.
    pub first_step: u64,
    /// Closed-loop steps in the window (before the discard).
    pub steps: usize,
    /// Local maxima then minima of u after the discard, regime, dominant period.
    pub extrema: v1::LoadBranches,
    /// The last values of u (map tasks), with the window's attractor.
    pub values: v1::LoadBranches,
    /// The window's attractor (`regime::classify` of u after the discard), as
    /// `Analysis.Bifurcation` classifies it.
    pub attractor: Attractor,
    /// The load has moved on: the window will not change any more.
    pub complete: bool,
}

/// The most recent window's signal, for its spectrum and its return map (u_n, u_n+1).
#[derive(Debug, Clone, PartialEq)]
pub struct LastWindow {
    /// Load, N.
    pub load_n: f64,
    /// Its commands u_n after the discard (at most [`LAST_WINDOW_STEPS`], the latest).
    pub u_mpa: Vec<f64>,
    /// Welch spectrum of those commands (spec 4), at the session's τ.
    pub spectrum: Spectrum,
}

/// A snapshot of a session's diagram.
#[derive(Debug, Clone, Default)]
pub struct Diagram {
    /// Number of complete windows dropped before `windows[0]` ([`MAX_WINDOWS`]).
    pub dropped: usize,
    /// Complete windows, in order.
    pub windows: Vec<Arc<Window>>,
    /// The window still being filled, as of the last phase end (`None` while a phase runs:
    /// it is analysed only when its load moves on or the phase ends).
    pub open: Option<Arc<Window>>,
    /// The most recent analysed window's signal and spectrum.
    pub last: Option<Arc<LastWindow>>,
    /// The first complete window whose attractor differs from the first kept window's (the
    /// load the loop was closed at): its load and which attribute changed
    /// (`regime::first_change`, as `Analysis.Bifurcation`'s `switch_load_n`).
    pub switch: Option<(f64, Change)>,
    /// The complete windows read by every switch rule (`switch::read`, in
    /// [`SwitchRule::ALL`]'s order, the trained amplitude taken as the first window's): the
    /// paper's reading of each of Fig. 7's experiments, as `Analysis.Bifurcation` gives it
    /// with that `switch_rule`.
    pub readings: Arc<Vec<SwitchReading>>,
    /// Increases with every new snapshot.
    pub revision: u64,
}

/// The window being filled.
struct Filling {
    load_n: f64,
    first_step: u64,
    /// Closed-loop steps so far (the discarded ones too).
    steps: usize,
    /// Commands after the discard, the latest [`MAX_WINDOW_STEPS`] (up to twice that
    /// between two trims).
    u_mpa: Vec<f64>,
}

impl Filling {
    fn push(&mut self, u_mpa: f64) {
        self.steps += 1;
        if self.steps <= LIVE_DISCARD_STEPS {
            return;
        }
        if self.u_mpa.len() == 2 * MAX_WINDOW_STEPS {
            self.u_mpa.drain(..MAX_WINDOW_STEPS);
        }
        self.u_mpa.push(u_mpa);
    }

    /// The commands analysed: the latest [`MAX_WINDOW_STEPS`] after the discard.
    fn analysed(&self) -> &[f64] {
        &self.u_mpa[self.u_mpa.len().saturating_sub(MAX_WINDOW_STEPS)..]
    }
}

/// The diagram's owner, inside the session's thread.
pub(super) struct LiveWindows {
    tau_s: f64,
    filling: Option<Filling>,
    diagram: Diagram,
    tx: watch::Sender<Arc<Diagram>>,
}

impl LiveWindows {
    /// An empty diagram for a session stepping every `tau_s`.
    pub(super) fn new(tau_s: f64) -> (Self, watch::Receiver<Arc<Diagram>>) {
        let (tx, rx) = watch::channel(Arc::new(Diagram::default()));
        (
            Self {
                tau_s,
                filling: None,
                diagram: Diagram::default(),
                tx,
            },
            rx,
        )
    }

    /// Step `n` ran with command `u_mpa` at load `load_n` (rig 0); only closed-loop steps
    /// count, as in `Analysis.Bifurcation` of a recording with closed-loop rows.
    pub(super) fn push(&mut self, n: u64, closed: bool, u_mpa: f64, load_n: f64) {
        if !closed {
            return;
        }
        // Exact comparison on purpose: the analysis of the recording groups rows by equal
        // load values, and the load schedule sets them exactly.
        #[allow(clippy::float_cmp)]
        let same = self.filling.as_ref().is_some_and(|f| f.load_n == load_n);
        if !same {
            if let Some(done) = self.filling.take() {
                self.complete(done);
            }
            self.filling = Some(Filling {
                load_n,
                first_step: n,
                steps: 0,
                u_mpa: Vec::with_capacity(2048),
            });
        }
        if let Some(f) = self.filling.as_mut() {
            f.push(u_mpa);
        }
    }

    /// A phase ended (or the session stopped): publishes the window being filled as open.
    pub(super) fn flush(&mut self) {
        match self.filling.as_ref().and_then(|f| self.analyse(f, false)) {
            Some((w, last)) => {
                self.diagram.open = Some(w);
                self.diagram.last = Some(last);
            }
            None if self.diagram.open.is_none() => return,
            None => self.diagram.open = None,
        }
        self.publish();
    }

    fn complete(&mut self, done: Filling) {
        self.diagram.open = None;
        if let Some((w, last)) = self.analyse(&done, true) {
            self.diagram.windows.push(w);
            self.diagram.last = Some(last);
            if self.diagram.windows.len() > MAX_WINDOWS {
                self.diagram.windows.remove(0);
                self.diagram.dropped += 1;
            }
        }
        self.publish();
    }

    /// The window's branches, or `None` when fewer than 3 steps remain after the discard
    /// (the analysis of a recording skips those windows too).
    fn analyse(&self, f: &Filling, complete: bool) -> Option<(Arc<Window>, Arc<LastWindow>)> {
        let u = f.analysed();
        if u.len() < 3 {
            return None;
        }
        let attractor = regime::classify(u, self.tau_s);
        let window = Window {
            load_n: f.load_n,
            first_step: f.first_step,
            steps: f.steps,
            extrema: extrema_branches(f.load_n, u, self.tau_s, &attractor),
            values: values_branches(f.load_n, u, 0, &attractor),
            attractor,
            complete,
        };
        let tail = &u[u.len().saturating_sub(LAST_WINDOW_STEPS)..];
        let last = LastWindow {
            load_n: f.load_n,
            u_mpa: tail.to_vec(),
            spectrum: welch(tail, self.tau_s),
        };
        Some((Arc::new(window), Arc::new(last)))
    }

    fn publish(&mut self) {
        let attractors: Vec<Attractor> = self.diagram.windows.iter().map(|w| w.attractor.clone()).collect();
        self.diagram.switch =
            regime::first_change(&attractors).map(|(i, change)| (self.diagram.windows[i].load_n, change));
        let loads: Vec<f64> = self.diagram.windows.iter().map(|w| w.load_n).collect();
        self.diagram.readings = Arc::new(
            SwitchRule::ALL
                .iter()
                .map(|&rule| switch::read(rule, &loads, &attractors, None))
                .collect(),
        );
        self.diagram.revision += 1;
        self.tx.send_replace(Arc::new(self.diagram.clone()));
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn windows_complete_when_the_load_moves_on_and_skip_open_loop_steps() {
        let (mut live, rx) = LiveWindows::new(0.1);
        let mut n = 0;
        for load in [100.0, 105.0] {
            for i in 0..2000 {
                // Open-loop steps in between do not count and do not split a window.
                live.push(n, i % 500 != 7, 0.3 + 0.2 * (i as f64 * 0.52).sin(), load);
                n += 1;
            }
        }
        let d = rx.borrow().clone();
        assert_eq!(d.windows.len(), 1, "the 105 N window is still filling");
        let w = &d.windows[0];
        assert_eq!((w.load_n, w.first_step, w.steps), (100.0, 0, 1996));
        assert!(w.complete && !w.extrema.values.is_empty());
        assert!(w.extrema.dominant_period_s.is_some());
        assert_eq!(w.values.values.len(), 500);
        live.flush();
        let d = rx.borrow().clone();
        let open = d.open.clone().expect("the filling window is published at a phase end");
        assert_eq!((open.load_n, open.complete), (105.0, false));
        assert_eq!(d.last.as_ref().map(|l| l.load_n), Some(105.0));
        assert_eq!(d.revision, 2);
    }

    #[test]
    fn a_window_held_for_long_is_analysed_over_its_latest_steps_only() {
        let (mut live, rx) = LiveWindows::new(0.1);
        // 50,000 steps at one load: a period-2 oscillation, the last 10,000 of them a
        // period-4 one (what the column shows is the attractor the window ended on).
        let total = 50_000;
        for n in 0..total {
            let late = n >= total - MAX_WINDOW_STEPS as u64;
            let u = if late {
                [0.1, 0.3, 0.5, 0.2][(n % 4) as usize]
            } else {
                [0.2, 0.4][(n % 2) as usize]
            };
            live.push(n, true, u, 100.0);
        }
        live.flush();
        let d = rx.borrow().clone();
        let open = d.open.clone().expect("published at the phase end");
        assert_eq!(open.steps, total as usize, "every step counts");
        let mut ext = open.extrema.values.clone();
        ext.sort_by(f64::total_cmp);
        ext.dedup();
        assert_eq!(ext, vec![0.1, 0.5], "the extrema of the latest steps only");
        assert!(open.extrema.values.len() <= MAX_WINDOW_STEPS / 2 + 1);
        assert_eq!(d.last.as_ref().map(|l| l.u_mpa.len()), Some(LAST_WINDOW_STEPS));
    }

    #[test]
    fn a_window_shorter_than_the_discard_is_left_out() {
        let (mut live, rx) = LiveWindows::new(0.1);
        for n in 0..(LIVE_DISCARD_STEPS as u64 + 2) {
            live.push(n, true, 0.3, 100.0);
        }
        live.push(5000, true, 0.3, 110.0);
        assert!(rx.borrow().windows.is_empty());
    }
}
