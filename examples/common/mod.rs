//! What the examples that drive real `pamrc` processes share: the release binary, a guard
//! that kills its process, and a `pamrc serve` started on a free loopback port.
//! (`examples/common/` has no `main.rs`, so cargo does not take it for an example; each
//! example includes it with `mod common;`.)

use std::io::{BufRead, BufReader};
use std::path::Path;
use std::process::{Child, Command, Stdio};

/// Whether the command line asks for help (`--help`, `-h`); then prints `usage`. The
/// example returns at once, before it starts anything.
pub fn help(usage: &str) -> bool {
    let asked = std::env::args().skip(1).any(|a| a == "--help" || a == "-h");
    if asked {
        println!("{usage}");
    }
    asked
}

/// Kills its process (and reaps it) when dropped.
pub struct Guard(pub Child);

impl Drop for Guard {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

/// The release binary (`cargo build --release` first), under `CARGO_TARGET_DIR` if set.
pub fn binary() -> String {
    let dir = std::env::var("CARGO_TARGET_DIR").unwrap_or_else(|_| "target".into());
    format!("{dir}/release/pamrc")
}

/// `pamrc serve --grpc 127.0.0.1:0 --data-dir DATA ARGS`, once it prints its ready line;
/// the guard and the `host:port` it listens on.
pub fn serve(data: &Path, args: &[&str]) -> (Guard, String) {
    let mut child = Command::new(binary())
        .args(["serve", "--grpc", "127.0.0.1:0", "--data-dir", data.to_str().unwrap()])
        .args(args)
        .stdout(Stdio::piped())
        .spawn()
        .expect("pamrc serve (build with cargo build --release first)");
    let mut line = String::new();
    BufReader::new(child.stdout.take().unwrap())
        .read_line(&mut line)
        .unwrap();
    // "pamrc serve listening on ADDR (...)"
    let addr = line.split_whitespace().nth(4).expect("address").to_string();
    (Guard(child), addr)
}

/// The value after flag `name` in `args` (`--minutes 10`), if given.
#[allow(dead_code)] // not every example that includes this module takes flags this way
pub fn arg(args: &[String], name: &str) -> Option<String> {
    args.iter()
        .position(|a| a == name)
        .and_then(|i| args.get(i + 1))
        .cloned()
}

/// A zenoh endpoint on a loopback port that was free a moment ago.
#[allow(dead_code)] // only the examples that start rig processes need one
pub fn free_endpoint() -> String {
    let l = std::net::TcpListener::bind("127.0.0.1:0").expect("a free loopback port");
    format!("tcp/127.0.0.1:{}", l.local_addr().expect("its address").port())
}
