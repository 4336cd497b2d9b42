//! Shared helpers: free loopback ports, child processes killed on drop, controller sessions.
//! Every endpoint is on 127.0.0.1; multicast scouting and gossip are off (the defaults of
//! `ZenohOptions`).

use std::io::Read;
use std::net::TcpListener;
use std::process::{Child, Command, Stdio};
use std::time::Duration;

use pamrc_rig::{RigWatcher, ZenohOptions};

/// How long a test waits for a child process to appear on the network.
pub const APPEAR_TIMEOUT: Duration = Duration::from_secs(20);

/// A free TCP port on 127.0.0.1 (bound, read back, released).
pub fn free_port() -> u16 {
    let l = TcpListener::bind("127.0.0.1:0").expect("bind 127.0.0.1:0");
    l.local_addr().expect("local addr").port()
}

/// `tcp/127.0.0.1:{port}`.
pub fn endpoint(port: u16) -> String {
    format!("tcp/127.0.0.1:{port}")
}

/// A child process, killed (and reaped) when dropped.
pub struct ChildGuard {
    child: Option<Child>,
}

impl ChildGuard {
    pub fn spawn(name: &str, mut cmd: Command) -> Self {
        cmd.stdin(Stdio::null()).stdout(Stdio::piped()).stderr(Stdio::inherit());
        let child = cmd.spawn().unwrap_or_else(|e| panic!("spawn {name}: {e}"));
        Self { child: Some(child) }
    }

    /// SIGKILL now: the process gets no chance to say goodbye.
    pub fn kill(&mut self) {
        if let Some(c) = self.child.as_mut() {
            let _ = c.kill();
            let _ = c.wait();
        }
    }

    /// SIGTERM, then waits (at most 10 s) and returns stdout.
    pub fn terminate(&mut self) -> String {
        let Some(mut c) = self.child.take() else {
            return String::new();
        };
        let _ = Command::new("kill").arg("-TERM").arg(c.id().to_string()).status();
        let deadline = std::time::Instant::now() + Duration::from_secs(10);
        loop {
            match c.try_wait() {
                Ok(Some(_)) => break,
                _ if std::time::Instant::now() > deadline => {
                    let _ = c.kill();
                    let _ = c.wait();
                    break;
                }
                _ => {
                    // Polling a child's exit has no blocking-with-timeout API in std.
                    #[allow(clippy::disallowed_methods, reason = "bounded poll of a child's exit")]
                    std::thread::sleep(Duration::from_millis(20));
                }
            }
        }
        let mut out = String::new();
        if let Some(mut s) = c.stdout.take() {
            let _ = s.read_to_string(&mut out);
        }
        out
    }
}

impl Drop for ChildGuard {
    fn drop(&mut self) {
        self.kill();
    }
}

/// `pamrc` with `args`.
pub fn pamrc(args: &[&str]) -> Command {
    let mut cmd = Command::new(env!("CARGO_BIN_EXE_pamrc"));
    cmd.args(args);
    cmd
}

/// A controller session listening on a fresh loopback port; returns it and the endpoint.
pub fn listening_controller() -> (zenoh::Session, String) {
    let ep = endpoint(free_port());
    let session = ZenohOptions::listen(&ep).open().expect("open controller session");
    (session, ep)
}

/// A `pamrc rig sim` connecting to `ep` with extra `args`.
pub fn rig_sim(ep: &str, args: &[&str]) -> ChildGuard {
    let mut all = vec!["rig", "sim", "--connect", ep];
    all.extend_from_slice(args);
    ChildGuard::spawn("pamrc rig sim", pamrc(&all))
}

/// Waits until every rig of `ids` is alive; panics with the missing ones otherwise.
pub fn wait_alive(session: &zenoh::Session, ids: &[&str]) {
    let watcher = RigWatcher::new(session, "pamrc").expect("watcher");
    let ids: Vec<String> = ids.iter().map(|s| s.to_string()).collect();
    let missing = watcher.wait_for(&ids, APPEAR_TIMEOUT);
    assert!(missing.is_empty(), "rigs never appeared: {missing:?}");
}

/// Bit patterns of a float slice, for exact comparisons.
pub fn bits(v: &[f64]) -> Vec<u64> {
    v.iter().map(|x| x.to_bits()).collect()
}
