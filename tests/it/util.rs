//! Shared helpers: run the real binary, read results.

use std::path::Path;
use std::process::{Command, Output};

/// The `pamrc` binary built for these tests.
pub fn pamrc() -> Command {
    Command::new(env!("CARGO_BIN_EXE_pamrc"))
}

/// Runs `pamrc args...`, returning its output.
pub fn run(args: &[&str]) -> Output {
    pamrc().args(args).output().expect("the pamrc binary runs")
}

/// Runs experiment `name` with seed 7 into `dir` and returns its results.json.
pub fn experiment(name: &str, dir: &Path) -> serde_json::Value {
    let out = run(&[
        "experiment",
        name,
        "--out",
        dir.to_str().expect("utf-8 path"),
        "--seed",
        "7",
    ]);
    assert!(
        out.status.success(),
        "{name} failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    let text = std::fs::read_to_string(dir.join("results.json")).expect("results.json written");
    serde_json::from_str(&text).expect("results.json is JSON")
}

/// `v[key]` as f64, with a clear message when missing.
pub fn f64_at(v: &serde_json::Value, path: &[&str]) -> f64 {
    let mut cur = v;
    for k in path {
        cur = &cur[*k];
    }
    cur.as_f64()
        .unwrap_or_else(|| panic!("{path:?} is not a number: {cur}"))
}

/// A `pamrc serve` process on a free loopback port, killed when dropped.
pub struct ServerProcess {
    child: std::process::Child,
    addr: String,
    /// The dashboard's address, when it serves one (`--http`).
    dashboard: Option<String>,
}

/// How long a server may take to print its address.
const SERVER_START: std::time::Duration = std::time::Duration::from_secs(60);

impl ServerProcess {
    /// Starts `pamrc serve --grpc 127.0.0.1:0` with `args` and waits for its address line.
    pub fn start(args: &[&str]) -> Self {
        Self::start_with(args, |_| {})
    }

    /// As [`ServerProcess::start`], under an open-file limit of `nofile` (soft and hard).
    pub fn start_with_fd_limit(args: &[&str], nofile: u64) -> Self {
        Self::start_with(args, move |cmd| {
            use std::os::unix::process::CommandExt;
            let lim = libc::rlimit {
                rlim_cur: nofile,
                rlim_max: nofile,
            };
            // SAFETY: setrlimit between fork and exec touches no memory but `lim`, a copy.
            unsafe {
                cmd.pre_exec(move || {
                    if libc::setrlimit(libc::RLIMIT_NOFILE, &lim) == 0 {
                        Ok(())
                    } else {
                        Err(std::io::Error::last_os_error())
                    }
                });
            }
        })
    }

    /// As [`ServerProcess::start`], with `configure` applied to the command first.
    pub fn start_with(args: &[&str], configure: impl FnOnce(&mut Command)) -> Self {
        use std::io::{BufRead, BufReader};
        let mut all: Vec<&str> = vec!["serve", "--grpc", "127.0.0.1:0"];
        let has_data_dir = args.contains(&"--data-dir");
        let tmp;
        if !has_data_dir {
            tmp = tempfile::tempdir().expect("temp dir").keep();
            all.extend(["--data-dir", tmp.to_str().expect("utf-8")]);
        }
        all.extend_from_slice(args);
        let mut cmd = pamrc();
        configure(&mut cmd);
        let mut child = cmd
            .args(&all)
            .stdout(std::process::Stdio::piped())
            .stderr(std::process::Stdio::inherit())
            .spawn()
            .expect("pamrc serve starts");
        let stdout = child.stdout.take().expect("stdout piped");
        let (tx, rx) = std::sync::mpsc::channel();
        std::thread::spawn(move || {
            let mut lines = BufReader::new(stdout).lines();
            if let Some(Ok(line)) = lines.next() {
                let _ = tx.send(line);
            }
            // Keep draining so the server never blocks on a full pipe.
            for _ in lines {}
        });
        let line = rx.recv_timeout(SERVER_START).expect("pamrc serve printed its address");
        let addr = line
            .strip_prefix("pamrc serve listening on ")
            .and_then(|rest| rest.split_whitespace().next())
            .unwrap_or_else(|| panic!("unexpected first line: {line}"))
            .to_string();
        let dashboard = line.split_once("dashboard on http://").map(|(_, rest)| {
            rest.trim_end_matches(|c: char| c == '/' || c.is_whitespace())
                .to_string()
        });
        Self { child, addr, dashboard }
    }

    /// The dashboard's `host:port`, when the server was started with `--http`.
    pub fn dashboard(&self) -> Option<String> {
        self.dashboard.clone()
    }

    /// The server's process id.
    pub fn pid(&self) -> u32 {
        self.child.id()
    }

    /// Sends `signal` (e.g. "TERM"), then waits up to `within` for the process to exit.
    #[expect(
        clippy::disallowed_methods,
        reason = "polls a child process from synchronous test code, bounded by the deadline"
    )]
    pub fn signal(&mut self, signal: &str, within: std::time::Duration) -> Option<std::process::ExitStatus> {
        let pid = self.child.id().to_string();
        let sent = std::process::Command::new("kill")
            .args([&format!("-{signal}"), &pid])
            .status();
        assert!(sent.is_ok_and(|s| s.success()), "kill -{signal} {pid}");
        let deadline = std::time::Instant::now() + within;
        while std::time::Instant::now() < deadline {
            if let Ok(Some(status)) = self.child.try_wait() {
                return Some(status);
            }
            std::thread::sleep(std::time::Duration::from_millis(10));
        }
        None
    }

    /// The gRPC listener's `host:port`.
    pub fn addr(&self) -> &str {
        &self.addr
    }

    /// `http://ADDR`.
    pub fn url(&self) -> String {
        format!("http://{}", self.addr)
    }

    /// SIGINT (what Ctrl-C sends), then waits up to `within` for the process to exit.
    /// `None` if it is still running then.
    #[expect(
        clippy::disallowed_methods,
        reason = "polls a child process from synchronous test code, bounded by the deadline"
    )]
    pub fn interrupt(&mut self, within: std::time::Duration) -> Option<std::process::ExitStatus> {
        let pid = self.child.id().to_string();
        let sent = std::process::Command::new("kill").args(["-INT", &pid]).status();
        assert!(sent.is_ok_and(|s| s.success()), "kill -INT {pid}");
        let deadline = std::time::Instant::now() + within;
        while std::time::Instant::now() < deadline {
            if let Ok(Some(status)) = self.child.try_wait() {
                return Some(status);
            }
            std::thread::sleep(std::time::Duration::from_millis(20));
        }
        None
    }

    /// SIGKILL, and wait for the process.
    pub fn kill(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

impl Drop for ServerProcess {
    fn drop(&mut self) {
        self.kill();
    }
}

/// Resident memory of process `pid`, bytes (Linux `/proc`).
pub fn rss_bytes(pid: u32) -> u64 {
    let status = std::fs::read_to_string(format!("/proc/{pid}/status")).unwrap_or_default();
    status
        .lines()
        .find_map(|l| l.strip_prefix("VmRSS:"))
        .and_then(|v| v.trim().trim_end_matches("kB").trim().parse::<u64>().ok())
        .map_or(0, |kb| kb * 1024)
}

/// Deadline of one awaited stream item in the tests of a server process.
pub const ITEM: std::time::Duration = std::time::Duration::from_secs(30);

/// Adds an API key of `role` for `name` to the data directory `dir` (`pamrc keys add`);
/// the key.
pub fn add_key(dir: &Path, name: &str, role: &str) -> String {
    let out = run(&["keys", "add", name, "--role", role, "--data-dir", dir.to_str().unwrap()]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    String::from_utf8(out.stdout).unwrap().trim().to_string()
}

/// A client of `server` with API key `key` (no environment).
pub async fn keyed(server: &ServerProcess, key: &str) -> pamrc_client::Client {
    pamrc_client::Client::connect_with(
        pamrc_client::ClientConfig::new(&server.url())
            .without_env()
            .api_key(key),
    )
    .await
    .unwrap()
}

/// A client of a single-user `server` calling itself `name` (no environment).
pub async fn local(server: &ServerProcess, name: &str) -> pamrc_client::Client {
    pamrc_client::Client::connect_with(
        pamrc_client::ClientConfig::new(&server.url())
            .without_env()
            .client_id(name),
    )
    .await
    .unwrap()
}

/// The runtime the client side of a test runs on.
pub fn rt() -> tokio::runtime::Runtime {
    tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()
        .unwrap()
}

/// The next item of a stream within [`ITEM`]; panics if it is late, the stream ended or
/// the item is an error.
pub async fn next<T>(s: &mut tonic::Streaming<T>) -> T {
    use tokio_stream::StreamExt;
    tokio::time::timeout(ITEM, s.next())
        .await
        .expect("a stream item in time")
        .expect("stream open")
        .expect("no error")
}

/// Open file descriptors of process `pid` (Linux `/proc`).
pub fn open_fds(pid: u32) -> usize {
    std::fs::read_dir(format!("/proc/{pid}/fd")).map_or(0, Iterator::count)
}

/// One HTTP/1.1 request to the dashboard at `addr` (`Connection: close`): the status and
/// the whole response (status line and headers included; [`body_of`] is its body).
pub fn http(addr: &str, method: &str, path: &str, headers: &[(&str, &str)], body: &str) -> (u16, String) {
    use std::io::{Read, Write};
    let mut s = std::net::TcpStream::connect(addr).expect("the dashboard accepts");
    s.set_read_timeout(Some(std::time::Duration::from_secs(60))).unwrap();
    let mut req = format!(
        "{method} {path} HTTP/1.1\r\nHost: {addr}\r\nConnection: close\r\nContent-Length: {}\r\n",
        body.len()
    );
    for (k, v) in headers {
        req.push_str(&format!("{k}: {v}\r\n"));
    }
    req.push_str("\r\n");
    req.push_str(body);
    s.write_all(req.as_bytes()).unwrap();
    let mut text = String::new();
    s.read_to_string(&mut text).expect("the dashboard answers");
    let status = text
        .split_whitespace()
        .nth(1)
        .and_then(|c| c.parse().ok())
        .unwrap_or_else(|| panic!("{text:?}"));
    (status, text)
}

/// The body of a response [`http`] read.
pub fn body_of(response: &str) -> &str {
    response.split_once("\r\n\r\n").map_or("", |(_, b)| b)
}
