//! What the dashboard shows must be true (issue 24): its live feeds against a real
//! `pamrc serve` process, read as a page reads them (server-sent events over HTTP).

use std::io::{Read, Write};
use std::time::{Duration, Instant};

use pamrc_client::{phase, signal, Client, SessionOptions};

use super::util::{rt, ServerProcess};

/// How long the test waits for an event before it fails (a guard, not a figure).
const EVENT: Duration = Duration::from_secs(60);

/// One server-sent event: its name, id and data.
#[derive(Debug)]
struct Sse {
    event: String,
    id: Option<u64>,
    data: String,
}

/// Reads the live stream at `path` of the dashboard at `addr` (HTTP/1.0, so the body is
/// the events as sent, without chunk framing) until `done` says so of the events so far;
/// those events.
fn events_until(addr: &str, path: &str, done: impl Fn(&[Sse]) -> bool) -> Vec<Sse> {
    let mut s = std::net::TcpStream::connect(addr).expect("the dashboard accepts");
    s.set_read_timeout(Some(Duration::from_secs(5)))
        .expect("a read timeout");
    write!(
        s,
        "GET {path} HTTP/1.0\r\nHost: {addr}\r\nAccept: text/event-stream\r\n\r\n"
    )
    .expect("the request goes out");
    let deadline = Instant::now() + EVENT;
    let mut text = String::new();
    let mut buf = [0u8; 65536];
    loop {
        let body = text.split_once("\r\n\r\n").map_or("", |(_, b)| b);
        // Complete events only: each ends with a blank line.
        let complete = body.rfind("\n\n").map_or("", |end| &body[..end]);
        let events: Vec<Sse> = complete
            .split("\n\n")
            .filter(|block| !block.trim().is_empty())
            .map(|block| {
                let field = |name: &str| block.lines().find_map(|l| l.strip_prefix(name)).map(str::to_string);
                Sse {
                    event: field("event: ").unwrap_or_default(),
                    id: field("id: ").and_then(|v| v.parse().ok()),
                    data: field("data: ").unwrap_or_default(),
                }
            })
            .collect();
        if done(&events) {
            return events;
        }
        assert!(Instant::now() < deadline, "the stream within {EVENT:?}: {text}");
        match s.read(&mut buf) {
            Ok(0) => panic!("the stream ended: {text}"),
            Ok(n) => text.push_str(&String::from_utf8_lossy(&buf[..n])),
            Err(e) if matches!(e.kind(), std::io::ErrorKind::WouldBlock | std::io::ErrorKind::TimedOut) => {}
            Err(e) => panic!("reading the stream: {e}"),
        }
    }
}

/// An idle session's page showed none of its last steps and its load as "– N": the feed
/// of a session started only when a page opened, with nothing of what ran before. Now a
/// page opened after the session went idle gets its last steps at once (their load
/// included), and nothing more arrives while it stays idle.
#[test]
fn an_idle_sessions_page_opens_on_its_last_steps_and_their_load() {
    let server = ServerProcess::start(&["--sim", "1", "--http", "127.0.0.1:0"]);
    let web = server.dashboard().expect("the server prints its dashboard's address");
    let id = rt().block_on(async {
        let client = Client::connect(&server.url(), "dashboard-test").await.unwrap();
        let s = client.create_session(SessionOptions::new(&["sim-0"])).await.unwrap();
        s.set_load(123.0).await.unwrap();
        s.run(vec![phase::washout(signal::sine(0.2, 0.3, 1.2), 300)], true)
            .await
            .unwrap();
        let info = s.refresh().await.unwrap();
        assert_eq!(info.steps, 300, "{info:?}");
        s.id().to_string()
    });
    // No page watched the run; this one opens on the idle session: its history frames
    // come at once, the last ending at the session's last step (299: steps count from 0).
    let events = events_until(&web, &format!("/api/sessions/{id}/events"), |es| {
        es.iter().any(|e| e.event == "steps" && e.id == Some(299))
    });
    let steps: Vec<serde_json::Value> = events
        .iter()
        .filter(|e| e.event == "steps")
        .map(|e| serde_json::from_str(&e.data).expect("a frame is JSON"))
        .collect();
    let mut n = Vec::new();
    let mut load = Vec::new();
    for f in &steps {
        n.extend(serde_json::from_value::<Vec<u64>>(f["frame"]["n"].clone()).unwrap());
        load.extend(serde_json::from_value::<Vec<f64>>(f["frame"]["load"][0].clone()).unwrap());
    }
    assert_eq!(n.len(), load.len());
    assert_eq!(n.last(), Some(&299));
    assert!(n.windows(2).all(|w| w[0] < w[1]), "steps in order, none twice: {n:?}");
    assert!(n.len() >= 100, "the recent steps, not one point: {} points", n.len());
    assert!(
        load.iter().all(|&l| (l - 123.0).abs() < 1e-9),
        "the steps ran at 123 N: {load:?}"
    );
}
