//! Progress of long commands (`experiment`, `calibrate`): one indicatif bar per phase on a
//! terminal (hidden elsewhere, as indicatif does); optionally, off a terminal (a log, CI), a
//! line on stderr at every tenth of a phase and when it ends, so a batch run says how far
//! it is.

use std::io::IsTerminal as _;
use std::sync::Mutex;
use std::time::Instant;

use indicatif::{ProgressBar, ProgressStyle};
use pamrc_experiments::Progress;

/// Bars for a [`Progress`] whose units are `unit` (e.g. "steps").
pub struct Bars {
    unit: &'static str,
    prefix_width: usize,
    /// Off a terminal, write lines on stderr (see the module).
    log_lines: bool,
    terminal: bool,
    bar: Mutex<Option<ProgressBar>>,
    /// The current phase's label, units done, total, and when it started (for the lines).
    count: Mutex<(String, u64, u64, Instant)>,
}

impl Bars {
    /// Bars counting `unit`, the phase's label right-aligned in `prefix_width` columns.
    pub fn new(unit: &'static str, prefix_width: usize) -> Self {
        Self {
            unit,
            prefix_width,
            log_lines: false,
            terminal: std::io::stderr().is_terminal(),
            bar: Mutex::new(None),
            count: Mutex::new((String::new(), 0, 0, Instant::now())),
        }
    }

    /// Off a terminal, also write progress lines on stderr.
    pub fn with_log_lines(mut self) -> Self {
        self.log_lines = true;
        self
    }

    fn lines(&self) -> bool {
        self.log_lines && !self.terminal
    }
}

impl Progress for Bars {
    fn start(&self, label: &str, total: u64) {
        if let Ok(mut c) = self.count.lock() {
            *c = (label.to_string(), 0, total, Instant::now());
        }
        if self.lines() {
            eprintln!("{label}: up to {total} {}", self.unit);
        }
        let bar = ProgressBar::new(total);
        let template = format!(
            "{{prefix:>{}}} [{{bar:40}}] {{pos}}/{{len}} {} {{per_sec}} eta {{eta}}",
            self.prefix_width, self.unit
        );
        bar.set_style(
            ProgressStyle::with_template(&template)
                .unwrap_or_else(|_| ProgressStyle::default_bar())
                .progress_chars("=> "),
        );
        bar.set_prefix(label.to_string());
        if let Ok(mut slot) = self.bar.lock() {
            if let Some(old) = slot.replace(bar) {
                old.finish_and_clear();
            }
        }
    }
    fn advance(&self, n: u64) {
        if self.lines() {
            if let Ok(mut c) = self.count.lock() {
                let (before, total) = (c.1, c.2);
                c.1 = before + n;
                let tenth = total.div_ceil(10).max(1);
                if before / tenth != c.1 / tenth {
                    eprintln!(
                        "{}: {}/{total} {}, {:.0} s",
                        c.0,
                        c.1,
                        self.unit,
                        c.3.elapsed().as_secs_f64()
                    );
                }
            }
        }
        if let Ok(slot) = self.bar.lock() {
            if let Some(bar) = slot.as_ref() {
                bar.inc(n);
            }
        }
    }
    fn finish(&self) {
        if self.lines() {
            if let Ok(c) = self.count.lock() {
                eprintln!(
                    "{}: ended after {} {}, {:.0} s",
                    c.0,
                    c.1,
                    self.unit,
                    c.3.elapsed().as_secs_f64()
                );
            }
        }
        if let Ok(mut slot) = self.bar.lock() {
            if let Some(bar) = slot.take() {
                bar.finish_and_clear();
            }
        }
    }
}
