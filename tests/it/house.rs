//! Defects the server's old shape produced (issue 23: one edge wrote a use case its own way),
//! each against a real `pamrc serve` process: the dashboard's diagram of a recording went
//! around the job pool and the configured limits; an expired session's state read
//! `unknown` on `/metrics` and the dashboard; a rig reset's τ and load had two rules with
//! two messages.

use std::time::{Duration, Instant};

use pamrc_client::{phase, proto, signal, Client, SessionOptions};
use tonic::Code;

use super::util::{rt, ServerProcess};

/// How long a test waits for an event before it fails (a guard, not a figure).
const EVENT: Duration = Duration::from_secs(60);

/// `GET path` of the dashboard at `addr` (HTTP/1.1, one request): the status and the body.
fn http_get(addr: &str, path: &str) -> (u16, String) {
    let (status, text) = super::util::http(addr, "GET", path, &[], "");
    (status, super::util::body_of(&text).to_string())
}

/// A recorded session of 300 steps on sim-0; returns its recording id.
async fn recording_of_300_steps(client: &Client) -> String {
    let s = client
        .create_session(SessionOptions::new(&["sim-0"]).record(true))
        .await
        .expect("a session");
    s.run(vec![phase::washout(signal::sine(0.2, 0.3, 1.2), 300)], true)
        .await
        .expect("300 steps");
    let id = s.refresh().await.expect("its info").recording_id;
    s.delete().await.expect("the session ends, its recording is finished");
    id
}

/// The dashboard's diagram of a recording called the analysis with the default limits and
/// a cancel that never fired; now it is `Analysis.Bifurcation`'s use case on the job pool,
/// so the server's `--max-analysis-rows` refuses it on both edges with one message.
#[test]
fn the_dashboards_diagram_of_a_recording_obeys_the_servers_analysis_limits() {
    let server = ServerProcess::start(&["--sim", "1", "--http", "127.0.0.1:0", "--max-analysis-rows", "100"]);
    let web = server.dashboard().expect("the server prints its dashboard's address");
    rt().block_on(async {
        let client = Client::connect(&server.url(), "house").await.unwrap();
        let id = recording_of_300_steps(&client).await;
        let grpc = client
            .bifurcation(proto::BifurcationRequest {
                recording_id: id.clone(),
                kind: proto::BifurcationKind::Extrema as i32,
                ..Default::default()
            })
            .await
            .expect_err("300 rows exceed --max-analysis-rows 100");
        assert_eq!(grpc.code(), Some(Code::InvalidArgument), "{grpc}");
        let (status, body) = http_get(&web, &format!("/api/recordings/{id}/bifurcation?kind=extrema"));
        assert_eq!(status, 400, "the dashboard must refuse it as gRPC does: {body}");
        assert!(body.contains("max_analysis_rows = 100"), "{body}");
        assert!(grpc.to_string().contains("max_analysis_rows = 100"), "{grpc}");
    });
}

/// `/metrics` and the dashboard each spelled the session states, and both read EXPIRED as
/// `unknown`; one spelling now, with `expired` in it.
#[test]
fn an_expired_session_reads_expired_on_metrics_and_the_dashboard() {
    let server = ServerProcess::start(&["--sim", "1", "--http", "127.0.0.1:0", "--session-idle-timeout", "1s"]);
    let web = server.dashboard().expect("the server prints its dashboard's address");
    let id = rt().block_on(async {
        let client = Client::connect(&server.url(), "house").await.unwrap();
        let s = client.create_session(SessionOptions::new(&["sim-0"])).await.unwrap();
        let id = s.id().to_string();
        let deadline = Instant::now() + EVENT;
        loop {
            let info = client.session(&id).await.unwrap().refresh().await.unwrap();
            if info.state == proto::SessionStateKind::Expired as i32 {
                break;
            }
            assert!(Instant::now() < deadline, "the idle session never expired: {info:?}");
            tokio::time::sleep(Duration::from_millis(100)).await;
        }
        id
    });
    let (status, body) = http_get(&web, &format!("/api/sessions/{id}"));
    assert_eq!(status, 200, "{body}");
    let json: serde_json::Value = serde_json::from_str(&body).expect("JSON");
    assert_eq!(json["state"], "expired", "{json}");
    let (status, metrics) = http_get(&web, "/metrics");
    assert_eq!(status, 200);
    assert!(metrics.contains("pamrc_sessions{state=\"expired\"} 1"), "{metrics}");
    assert!(!metrics.contains("state=\"unknown\""), "{metrics}");
}

/// `Rigs.ResetRig` wanted τ and the load > 0, a session's reset >= 0, each with its own
/// message: one rule now, so the same bad value gets the same answer on both.
#[test]
fn a_rig_reset_has_one_rule_for_tau_and_load_on_every_request() {
    let server = ServerProcess::start(&["--sim", "1"]);
    rt().block_on(async {
        let client = Client::connect(&server.url(), "house").await.unwrap();
        for (tau_s, load_n) in [(-0.1, 100.0), (f64::INFINITY, 100.0), (0.1, -5.0), (0.1, f64::NAN)] {
            let reset = client
                .reset_rig("sim-0", 3, Some(tau_s), Some(load_n))
                .await
                .expect_err("a bad reset is refused");
            let session = client
                .create_session(SessionOptions::new(&["sim-0"]).reset(3, tau_s, load_n))
                .await
                .map(|_| ())
                .expect_err("a session with a bad reset is refused");
            assert_eq!(reset.code(), Some(Code::InvalidArgument), "{reset}");
            assert_eq!(session.code(), Some(Code::InvalidArgument), "{session}");
            assert_eq!(
                reset.to_string(),
                session.to_string(),
                "τ = {tau_s} s, load = {load_n} N: one rule, one message"
            );
        }
    });
}
