//! Child processes of the lab tests: stdout and stderr read line by line (kept for the
//! failure message), waits with deadlines, SIGTERM with a bounded wait, killed on drop.

use std::io::{BufRead, BufReader};
use std::process::{Child, ChildStdin, Command, Stdio};
use std::sync::mpsc::{self, Receiver, RecvTimeoutError};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

/// Lines kept per process for failure messages.
const KEPT_LINES: usize = 400;

/// Which stream a line came from.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Stream {
    /// Standard output.
    Out,
    /// Standard error.
    Err,
}

/// A running child.
pub struct Proc {
    name: String,
    child: Option<Child>,
    stdin: Option<ChildStdin>,
    lines: Receiver<(Stream, String)>,
    log: Arc<Mutex<Vec<String>>>,
}

impl Proc {
    /// Starts `cmd` (its stdin piped, so that closing it can tell a probe to stop).
    pub fn spawn(name: &str, mut cmd: Command) -> Proc {
        cmd.stdin(Stdio::piped()).stdout(Stdio::piped()).stderr(Stdio::piped());
        let mut child = cmd.spawn().unwrap_or_else(|e| panic!("cannot start {name}: {e}"));
        let (tx, rx) = mpsc::channel();
        let log = Arc::new(Mutex::new(Vec::new()));
        let out = child.stdout.take().expect("stdout piped");
        let err = child.stderr.take().expect("stderr piped");
        for (stream, pipe) in [
            (Stream::Out, Box::new(out) as Box<dyn std::io::Read + Send>),
            (Stream::Err, Box::new(err)),
        ] {
            let (tx, log, name) = (tx.clone(), log.clone(), name.to_string());
            std::thread::spawn(move || {
                for line in BufReader::new(pipe).lines().map_while(Result::ok) {
                    if std::env::var_os("PAMRC_LAB_VERBOSE").is_some() {
                        eprintln!("[{name}] {line}");
                    }
                    if let Ok(mut l) = log.lock() {
                        if l.len() == KEPT_LINES {
                            l.remove(0);
                        }
                        l.push(format!("{}: {line}", if stream == Stream::Out { "out" } else { "err" }));
                    }
                    let _ = tx.send((stream, line));
                }
            });
        }
        Proc {
            name: name.to_string(),
            stdin: child.stdin.take(),
            child: Some(child),
            lines: rx,
            log,
        }
    }

    /// The process id.
    pub fn pid(&self) -> u32 {
        self.child.as_ref().map_or(0, Child::id)
    }

    /// The last lines it wrote, for a failure message.
    pub fn tail(&self) -> String {
        let l = self.log.lock().map(|l| l.clone()).unwrap_or_default();
        format!("--- {} (pid {}) ---\n{}", self.name, self.pid(), l.join("\n"))
    }

    /// Waits up to `timeout` for a line matching `pred` (on either stream); the line, or a
    /// message with the process's output.
    pub fn wait_line(&self, timeout: Duration, pred: impl Fn(Stream, &str) -> bool) -> Result<String, String> {
        let deadline = Instant::now() + timeout;
        loop {
            let left = deadline.saturating_duration_since(Instant::now());
            match self.lines.recv_timeout(left) {
                Ok((s, line)) if pred(s, &line) => return Ok(line),
                Ok(_) => {}
                Err(RecvTimeoutError::Timeout) => {
                    return Err(format!(
                        "{}: nothing expected within {timeout:?}\n{}",
                        self.name,
                        self.tail()
                    ))
                }
                Err(RecvTimeoutError::Disconnected) => {
                    return Err(format!(
                        "{}: exited before the expected line\n{}",
                        self.name,
                        self.tail()
                    ))
                }
            }
        }
    }

    /// Like [`Proc::wait_line`], panicking with the output on failure.
    pub fn expect_line(&self, timeout: Duration, pred: impl Fn(Stream, &str) -> bool) -> String {
        self.wait_line(timeout, pred).unwrap_or_else(|e| panic!("{e}"))
    }

    /// Whether it still runs.
    pub fn running(&mut self) -> bool {
        self.child.as_mut().is_some_and(|c| matches!(c.try_wait(), Ok(None)))
    }

    /// Closes its stdin (a probe's signal to finish and report).
    pub fn close_stdin(&mut self) {
        self.stdin.take();
    }

    /// SIGKILL now.
    pub fn kill(&mut self) {
        if let Some(c) = self.child.as_mut() {
            let _ = c.kill();
            let _ = c.wait();
        }
    }

    /// SIGTERM, then waits for the exit (at most `timeout`, then SIGKILL); returns the exit
    /// status' success and the stdout lines written from now on.
    pub fn terminate(&mut self, timeout: Duration) -> (bool, Vec<String>) {
        let Some(mut c) = self.child.take() else {
            return (false, Vec::new());
        };
        let _ = Command::new("kill").args(["-TERM", &c.id().to_string()]).status();
        self.finish(&mut c, timeout)
    }

    /// Waits for it to exit by itself (at most `timeout`, then SIGKILL).
    pub fn wait_exit(&mut self, timeout: Duration) -> (bool, Vec<String>) {
        let Some(mut c) = self.child.take() else {
            return (false, Vec::new());
        };
        self.finish(&mut c, timeout)
    }

    fn finish(&mut self, c: &mut Child, timeout: Duration) -> (bool, Vec<String>) {
        let deadline = Instant::now() + timeout;
        let mut out = Vec::new();
        let mut ok = false;
        loop {
            match self.lines.recv_timeout(Duration::from_millis(20)) {
                Ok((Stream::Out, line)) => out.push(line),
                Ok(_) => {}
                Err(RecvTimeoutError::Disconnected) => {
                    ok = c.wait().is_ok_and(|s| s.success());
                    break;
                }
                Err(RecvTimeoutError::Timeout) => {
                    if Instant::now() > deadline {
                        let _ = c.kill();
                        let _ = c.wait();
                        break;
                    }
                }
            }
        }
        (ok, out)
    }
}

impl Drop for Proc {
    fn drop(&mut self) {
        self.kill();
    }
}
