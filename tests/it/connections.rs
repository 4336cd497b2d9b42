//! Connection budgets against a real server process (loopback only, bounded in count and
//! time): a slowloris on the dashboard under a lowered open-file limit leaves the gRPC API
//! serving; one peer cannot hold more gRPC connections than its share; a connection that
//! says nothing is cut after the header timeout; one without a call is closed after the
//! idle timeout, one with an open stream is not; an oversized credential is that call's
//! UNAUTHENTICATED, not the connection's end.

use std::str::FromStr;
use std::time::Duration;

use tokio::io::{AsyncReadExt, AsyncWriteExt};
use tokio::net::TcpStream;
use tokio::time::timeout;
use tonic::codegen::http::uri::PathAndQuery;
use tonic::transport::Channel;
use tonic::{Code, Request};

use super::access::{add_key, keyed, rt, Raw, ITEM};
use super::util::{body_of, http, open_fds, ServerProcess};

/// The open-file limit the dashboard test runs the server under.
const NOFILE: u64 = 512;
/// The dashboard's share of it: `ConnectionLimits::budget` keeps a quarter (128) and gives
/// the dashboard a third of the rest.
const HTTP_SHARE: usize = 128;

async fn connect(addr: &str) -> TcpStream {
    timeout(ITEM, TcpStream::connect(addr))
        .await
        .expect("connect within the hang guard")
        .expect("the listener accepts TCP")
}

/// A gRPC health check of the server at `url`, within the hang guard.
async fn health(url: &str) -> Result<i32, String> {
    let channel = Channel::from_shared(url.to_string())
        .unwrap()
        .connect_timeout(ITEM)
        .timeout(ITEM)
        .connect()
        .await
        .map_err(|e| format!("connect: {e}"))?;
    let mut client = tonic_health::pb::health_client::HealthClient::new(channel);
    let reply = client
        .check(tonic_health::pb::HealthCheckRequest { service: String::new() })
        .await
        .map_err(|s| format!("{s:?}"))?;
    Ok(reply.into_inner().status)
}

/// Retries `health` until it succeeds, within the hang guard (a slot is free once the
/// server has seen a connection close: an event of the server's, not a time of the test's).
async fn health_eventually(url: &str) -> i32 {
    let deadline = tokio::time::Instant::now() + ITEM;
    loop {
        match health(url).await {
            Ok(status) => return status,
            Err(e) if tokio::time::Instant::now() > deadline => panic!("no health answer within {ITEM:?}: {e}"),
            Err(_) => tokio::time::sleep(Duration::from_millis(50)).await,
        }
    }
}

#[test]
fn a_slowloris_on_the_dashboard_leaves_the_grpc_api_serving_within_the_fd_limit() {
    let server = ServerProcess::start_with_fd_limit(
        &[
            "--sim",
            "1",
            "--http",
            "127.0.0.1:0",
            // Every connection comes from 127.0.0.1: lift the per-peer share so that the
            // listener's own share is what holds.
            "--max-connections-per-peer",
            "100000",
            // Longer than the test: the held connections must stay held.
            "--header-timeout-s",
            "600",
        ],
        NOFILE,
    );
    let http = server.dashboard().expect("the dashboard's address");
    let pid = server.pid();
    rt().block_on(async {
        let idle_fds = open_fds(pid);
        // The slowloris: the start of a request head, then nothing.
        let mut held = Vec::new();
        for _ in 0..HTTP_SHARE {
            let mut s = connect(&http).await;
            s.write_all(format!("GET /healthz HTTP/1.1\r\nHost: {http}\r\n").as_bytes())
                .await
                .unwrap();
            held.push(s);
        }
        // Beyond the dashboard's share, each connection is told which limit, and closed
        // (it sends nothing: the answer is not lost to a reset).
        for i in 0..3 * HTTP_SHARE {
            let mut s = connect(&http).await;
            let mut answer = String::new();
            timeout(ITEM, s.read_to_string(&mut answer))
                .await
                .unwrap_or_else(|_| panic!("refusal {i} within the hang guard"))
                .unwrap();
            assert!(
                answer.starts_with("HTTP/1.1 503") && answer.contains("max_http_connections"),
                "connection {i} beyond the share: {answer:?}"
            );
        }
        // The gRPC API still serves, new connections included.
        assert_eq!(health(&server.url()).await.unwrap(), 1, "SERVING");
        let client = pamrc_client::Client::connect(&server.url(), "after-slowloris")
            .await
            .unwrap();
        assert_eq!(client.rigs().await.unwrap().len(), 1);
        let fds = open_fds(pid);
        println!(
            "fds: {idle_fds} idle, {fds} with {HTTP_SHARE} slowloris connections held and {} refused (limit {NOFILE})",
            3 * HTTP_SHARE
        );
        assert!(fds < NOFILE as usize, "{fds} fds open, limit {NOFILE}");
        // The held connections were held, not dropped: each finishes its head and is answered.
        for (i, s) in held.iter_mut().enumerate() {
            s.write_all(b"Connection: close\r\n\r\n").await.unwrap();
            let mut answer = String::new();
            timeout(ITEM, s.read_to_string(&mut answer))
                .await
                .unwrap_or_else(|_| panic!("held connection {i} answered within the hang guard"))
                .unwrap();
            assert!(answer.starts_with("HTTP/1.1 200"), "held connection {i}: {answer:?}");
        }
        drop(held);
        // Their slots are free again.
        let deadline = tokio::time::Instant::now() + ITEM;
        loop {
            let mut s = connect(&http).await;
            s.write_all(format!("GET /healthz HTTP/1.1\r\nHost: {http}\r\nConnection: close\r\n\r\n").as_bytes())
                .await
                .unwrap();
            let mut answer = String::new();
            let _ = timeout(ITEM, s.read_to_string(&mut answer)).await;
            if answer.starts_with("HTTP/1.1 200") {
                break;
            }
            assert!(
                tokio::time::Instant::now() < deadline,
                "the dashboard still refuses: {answer:?}"
            );
            tokio::time::sleep(Duration::from_millis(50)).await;
        }
    });
}

#[test]
fn one_peer_holds_at_most_its_share_of_grpc_connections() {
    let server = ServerProcess::start(&[
        "--sim",
        "1",
        "--max-connections-per-peer",
        "8",
        "--header-timeout-s",
        "600",
    ]);
    rt().block_on(async {
        // Eight connections that never send the HTTP/2 preface hold the peer's share...
        let mut silent = Vec::new();
        for _ in 0..8 {
            silent.push(connect(server.addr()).await);
        }
        // ...so a ninth, a real client's, is closed at once (not left to time out).
        let refused = health(&server.url()).await;
        assert!(
            refused.is_err(),
            "a ninth connection of the peer was served: {refused:?}"
        );
        // One closes: a real client gets its slot.
        drop(silent.pop());
        assert_eq!(health_eventually(&server.url()).await, 1);
    });
}

#[test]
fn a_grpc_connection_that_says_too_little_is_cut_after_the_header_timeout() {
    let server = ServerProcess::start(&["--sim", "1", "--header-timeout-s", "0.5"]);
    rt().block_on(async {
        let mut s = connect(server.addr()).await;
        // One byte of the 24 of the HTTP/2 preface, then nothing.
        s.write_all(b"P").await.unwrap();
        let mut rest = Vec::new();
        let closed = timeout(ITEM, s.read_to_end(&mut rest)).await;
        assert!(closed.is_ok(), "the silent connection is still open after {ITEM:?}");
        // A real client on the same server is not affected.
        assert_eq!(health(&server.url()).await.unwrap(), 1);
    });
}

/// The gRPC listener's open connections, read from the server's `/metrics`.
fn grpc_connections_open(dashboard: &str) -> Option<u64> {
    let (status, text) = http(dashboard, "GET", "/metrics", &[], "");
    assert_eq!(status, 200, "{text}");
    body_of(&text)
        .lines()
        .find_map(|l| l.strip_prefix("pamrc_connections_open{listener=\"grpc\"} "))
        .and_then(|v| v.trim().parse().ok())
}

#[test]
fn a_grpc_connection_without_a_call_is_closed_after_the_idle_timeout_and_one_with_a_stream_is_not() {
    let server = ServerProcess::start(&["--sim", "1", "--http", "127.0.0.1:0", "--grpc-idle-timeout-s", "1"]);
    let dashboard = server.dashboard().expect("the dashboard's address");
    rt().block_on(async {
        // One client makes a call and then none; it answers the server's keepalive pings,
        // so nothing but the idle timeout closes its connection.
        let idle = pamrc_client::Client::connect(&server.url(), "idle").await.unwrap();
        assert_eq!(idle.rigs().await.unwrap().len(), 1);
        // Another holds a WatchRigs stream open on its own connection, and makes no call.
        let channel = Channel::from_shared(server.url()).unwrap().connect().await.unwrap();
        let mut grpc = tonic::client::Grpc::new(channel);
        grpc.ready().await.unwrap();
        let path = PathAndQuery::from_str("/pamrc.v1.Rigs/WatchRigs").unwrap();
        let mut watch = grpc
            .server_streaming(Request::new(Vec::new()), path, Raw)
            .await
            .unwrap()
            .into_inner();
        let snapshot = timeout(ITEM, watch.message())
            .await
            .expect("the snapshot within the hang guard");
        assert!(matches!(snapshot, Ok(Some(_))), "{snapshot:?}");
        // The server closes the idle connection (an event of the server's, read from its
        // metrics: the watcher's connection is the one left).
        let deadline = tokio::time::Instant::now() + ITEM;
        loop {
            let open = grpc_connections_open(&dashboard);
            if open == Some(1) {
                break;
            }
            assert!(
                tokio::time::Instant::now() < deadline,
                "the idle connection is still open after {ITEM:?} (grpc connections open: {open:?})"
            );
            tokio::time::sleep(Duration::from_millis(100)).await;
        }
        // Its client's next call reconnects; the watcher's stream was never cut: the grant
        // that call makes reaches it.
        idle.acquire("sim-0", 0)
            .await
            .expect("the idle client's next call reconnects");
        let granted = timeout(ITEM, watch.message())
            .await
            .expect("an update within the hang guard");
        assert!(
            matches!(granted, Ok(Some(_))),
            "the stream's connection was closed as idle: {granted:?}"
        );
    });
}

#[test]
fn an_oversized_credential_is_this_call_s_unauthenticated_not_the_connection_s_end() {
    let dir = tempfile::tempdir().unwrap();
    let admin_key = add_key(dir.path(), "root", "admin", &[]);
    let server = ServerProcess::start(&["--sim", "1", "--data-dir", dir.path().to_str().unwrap()]);
    rt().block_on(async {
        let channel = Channel::from_shared(server.url()).unwrap().connect().await.unwrap();
        let bearer = format!("Bearer {admin_key}");
        // A valid key's WatchRigs, open on this connection.
        let mut grpc = tonic::client::Grpc::new(channel.clone());
        grpc.ready().await.unwrap();
        let mut req = Request::new(Vec::new());
        req.metadata_mut().insert("authorization", bearer.parse().unwrap());
        let path = PathAndQuery::from_str("/pamrc.v1.Rigs/WatchRigs").unwrap();
        let mut watch = grpc.server_streaming(req, path, Raw).await.unwrap().into_inner();
        let present = timeout(ITEM, watch.message()).await.unwrap().unwrap();
        assert!(present.is_some(), "the snapshot of the rig");
        // Oversized credentials on the same connection: each call alone is refused.
        for kb in [2, 16, 32, 64, 200] {
            let mut grpc = tonic::client::Grpc::new(channel.clone());
            grpc.ready().await.unwrap();
            let mut req = Request::new(Vec::new());
            let huge = format!("Bearer {}", "x".repeat(kb << 10));
            req.metadata_mut().insert("authorization", huge.parse().unwrap());
            req.set_timeout(ITEM);
            let path = PathAndQuery::from_str("/pamrc.v1.Rigs/ListRigs").unwrap();
            let status = grpc.unary(req, path, Raw).await.unwrap_err();
            assert_eq!(status.code(), Code::Unauthenticated, "{kb} KB: {status:?}");
            assert!(
                status.message().contains("bytes") && status.message().len() < 400,
                "{kb} KB: {}",
                status.message()
            );
        }
        // The valid stream lives on: a grant of the rig reaches it.
        let admin = keyed(&server, &admin_key, "root").await;
        admin.acquire("sim-0", 0).await.unwrap();
        let granted = timeout(ITEM, watch.message())
            .await
            .expect("an update within the hang guard");
        assert!(
            matches!(granted, Ok(Some(_))),
            "the valid WatchRigs ended with the oversized calls: {granted:?}"
        );
    });
}
