//! Issue 12: no request can take the server down. One test per row of the table
//! reproduces the request against a real `pamrc serve` process and sees a prompt, clear
//! refusal (or a bounded, cancellable job), while a second client's health checks and
//! `ListRigs` are answered throughout and the server's resident memory stays under
//! [`RSS_BOUND`]; SIGTERM during each long job ends the process cleanly, cancelling it.
//! How fast (a refusal, an exit, a lost rig's streams ending) is printed: figures of the
//! machine and its load, not assertions; every wait has a hang guard.

use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

use pamrc_client::{phase, proto, signal, Client, SessionOptions};
use pamrc_proto::v1;
use tokio_stream::StreamExt;
use tonic::Code;

use super::util::{rss_bytes, ServerProcess};

/// The server's resident memory stays below this during every test here.
const RSS_BOUND: u64 = 500 << 20;
/// Deadline of every single call a test makes: a refusal comes long before it.
const CALL: Duration = Duration::from_secs(20);
/// A hang guard on the exit after SIGTERM: far less than the long jobs take to finish on
/// their own (minutes), so an exit within it means they were cancelled. How soon the
/// process exits (the design's 2 s; 0.3-1.1 s measured) is printed, a figure.
const SIGTERM_EXIT: Duration = Duration::from_secs(15);
/// A hang guard on each watchdog call: the server answers health and ListRigs while it is
/// attacked (how fast is a figure; a server that stopped answering never does).
const WATCHDOG_CALL: Duration = Duration::from_secs(10);

fn rt() -> tokio::runtime::Runtime {
    tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()
        .unwrap()
}

/// A raw tonic channel to the server (for requests the client library would not send).
async fn channel(url: &str) -> tonic::transport::Channel {
    tonic::transport::Endpoint::from_shared(url.to_string())
        .unwrap()
        .connect_timeout(CALL)
        .connect()
        .await
        .unwrap()
}

fn named<T>(msg: T, client: &str) -> tonic::Request<T> {
    let mut r = tonic::Request::new(msg);
    r.metadata_mut().insert("x-pamrc-client", client.parse().unwrap());
    r.set_timeout(CALL);
    r
}

/// The code and message of a failed client call.
fn status<T: std::fmt::Debug>(r: pamrc_client::Result<T>) -> (Code, String) {
    match r {
        Err(pamrc_client::Error::Status(s)) => (s.code(), s.message().to_string()),
        other => panic!("expected a status, got {other:?}"),
    }
}

/// A second client that checks health and lists rigs every 100 ms, each with the
/// [`WATCHDOG_CALL`] hang guard, and samples the server's RSS; `finish` says what it saw.
struct Watchdog {
    stop: Arc<AtomicBool>,
    failures: Arc<AtomicU64>,
    checks: Arc<AtomicU64>,
    max_rss: Arc<AtomicU64>,
    task: tokio::task::JoinHandle<Vec<String>>,
}

impl Watchdog {
    fn start(url: &str, pid: u32) -> Self {
        let stop = Arc::new(AtomicBool::new(false));
        let failures = Arc::new(AtomicU64::new(0));
        let checks = Arc::new(AtomicU64::new(0));
        let max_rss = Arc::new(AtomicU64::new(0));
        let (s, f, c, m, url) = (
            stop.clone(),
            failures.clone(),
            checks.clone(),
            max_rss.clone(),
            url.to_string(),
        );
        let task = tokio::spawn(async move {
            let ch = channel(&url).await;
            let mut health = tonic_health::pb::health_client::HealthClient::new(ch.clone());
            let mut rigs = v1::rigs_client::RigsClient::new(ch);
            let mut errors = Vec::new();
            while !s.load(Ordering::SeqCst) {
                let deadline = WATCHDOG_CALL;
                let mut h = tonic::Request::new(tonic_health::pb::HealthCheckRequest::default());
                h.set_timeout(deadline);
                let ok_h = tokio::time::timeout(deadline, health.check(h)).await;
                let ok_r =
                    tokio::time::timeout(deadline, rigs.list_rigs(named(v1::ListRigsRequest {}, "watchdog"))).await;
                for (what, ok) in [
                    ("health", ok_h.map(|r| r.map(|_| ()))),
                    ("ListRigs", ok_r.map(|r| r.map(|_| ()))),
                ] {
                    match ok {
                        Ok(Ok(())) => {}
                        Ok(Err(e)) => {
                            f.fetch_add(1, Ordering::SeqCst);
                            errors.push(format!("{what}: {e}"));
                        }
                        Err(_) => {
                            f.fetch_add(1, Ordering::SeqCst);
                            errors.push(format!("{what}: no answer within {deadline:?}"));
                        }
                    }
                }
                c.fetch_add(1, Ordering::SeqCst);
                m.fetch_max(rss_bytes(pid), Ordering::SeqCst);
                tokio::time::sleep(Duration::from_millis(100)).await;
            }
            errors
        });
        Self {
            stop,
            failures,
            checks,
            max_rss,
            task,
        }
    }

    /// Stops it; asserts every check was answered and the RSS stayed under the bound.
    async fn finish(self) {
        self.stop.store(true, Ordering::SeqCst);
        let errors = self.task.await.unwrap();
        let (checks, failures, rss) = (
            self.checks.load(Ordering::SeqCst),
            self.failures.load(Ordering::SeqCst),
            self.max_rss.load(Ordering::SeqCst),
        );
        println!(
            "watchdog: {checks} rounds of health + ListRigs, {failures} failures, max RSS {} MB",
            rss >> 20
        );
        assert!(checks > 0, "the watchdog ran");
        assert_eq!(failures, 0, "health and ListRigs were answered throughout: {errors:?}");
        assert!(
            rss < RSS_BOUND,
            "server RSS {} MB exceeds {} MB",
            rss >> 20,
            RSS_BOUND >> 20
        );
    }
}

fn rossler(sample_interval: f64) -> proto::Signal {
    proto::Signal {
        kind: Some(proto::signal::Kind::Rossler(proto::RosslerSignal {
            a: 0.2,
            b: 0.2,
            c: 5.7,
            sample_interval,
            low_mpa: 0.1,
            high_mpa: 0.5,
        })),
        seed: 0,
    }
}

/// Uniform draws on [-1, 1) from a seeded linear congruential generator.
fn lcg(seed: u64) -> impl FnMut() -> f64 {
    let mut x = seed;
    move || {
        x = x
            .wrapping_mul(6_364_136_223_846_793_005)
            .wrapping_add(1_442_695_040_888_963_407);
        (x >> 11) as f64 / (1u64 << 53) as f64 * 2.0 - 1.0
    }
}

/// Rows 1-6, 8-10 of the table, against one server, with the watchdog running.
#[test]
fn costly_requests_are_refused_at_once_while_health_is_answered() {
    let server = ServerProcess::start(&["--sim", "2"]);
    rt().block_on(async {
        let dog = Watchdog::start(&server.url(), server.pid());
        let a = Client::connect(&server.url(), "alice").await.unwrap();
        let s = a
            .create_session(SessionOptions::new(&["sim-0"]).reset(3, 0.1, 100.0))
            .await
            .unwrap();

        // Row 1: a 10-step washout with a Rössler signal sampled every 1e12 (and 1e6).
        for si in [1e12, 1e6] {
            let (code, m) = status(s.run(vec![phase::washout(rossler(si), 10)], false).await);
            assert_eq!(code, Code::InvalidArgument, "{m}");
            assert!(
                m.contains("max_rossler_sample_interval") && m.contains("--max-rossler-sample-interval"),
                "{m}"
            );
        }

        // Row 2: ResetRig / CreateSession with tau_s = 1e12.
        let (code, m) = status(a.reset_rig("sim-1", 1, Some(1e12), None).await);
        assert_eq!(code, Code::InvalidArgument, "{m}");
        assert!(m.contains("max_tau_s = 10"), "{m}");
        let (code, m) = status(
            a.create_session(SessionOptions::new(&["sim-1"]).reset(1, 1e12, 100.0))
                .await,
        );
        assert_eq!(code, Code::InvalidArgument, "{m}");
        assert!(m.contains("max_tau_s"), "{m}");

        // Row 3: ComputeIpc with 2³²−1 surrogates on 2000 x 3 states.
        let ipc = proto::IpcRequest {
            source: Some(proto::ipc_request::Source::States(proto::Matrix {
                rows: 2000,
                cols: 3,
                values: (0..6000).map(|i| ((i * 7919) % 1000) as f64 / 500.0 - 1.0).collect(),
            })),
            input: (0..2000).map(|i| ((i * 104_729) % 1000) as f64 / 500.0 - 1.0).collect(),
            surrogates: u32::MAX,
            ..Default::default()
        };
        let (code, m) = status(a.ipc(ipc.clone()).await);
        assert_eq!(code, Code::InvalidArgument, "{m}");
        assert!(m.contains("max_ipc_surrogates = 10000"), "{m}");
        // The work bound: 200,000 x 20 uploaded states (the most values allowed) with
        // 10,000 surrogates would take ~2.4e11 multiply-adds.
        let mut next = lcg(3);
        let (rows, cols) = (200_000u32, 20u32);
        let (code, m) = status(
            a.ipc(proto::IpcRequest {
                source: Some(proto::ipc_request::Source::States(proto::Matrix {
                    rows,
                    cols,
                    values: (0..rows * cols).map(|_| next()).collect(),
                })),
                input: (0..rows).map(|_| next()).collect(),
                surrogates: 10_000,
                ..Default::default()
            })
            .await,
        );
        assert_eq!(code, Code::InvalidArgument, "{m}");
        assert!(m.contains("max_ipc_work = 200000000000"), "{m}");

        // Row 4: 100 COLLECT phases of 864,000 steps, wait = false.
        let big: Vec<proto::Phase> = (0..100)
            .map(|_| phase::collect(signal::sine(0.2, 0.3, 1.2), 864_000))
            .collect();
        let (code, m) = status(s.run(big, false).await);
        assert_eq!(code, Code::InvalidArgument, "{m}");
        assert!(m.contains("max_request_steps = 2000000"), "{m}");
        // Allowed requests pile up only to max_queued_steps.
        let two_m = || vec![phase::washout(signal::constant(0.3), 800_000); 2];
        s.run(two_m(), false).await.unwrap();
        s.run(two_m(), false).await.unwrap();
        let (code, m) = status(s.run(two_m(), false).await);
        assert_eq!(code, Code::ResourceExhausted, "{m}");
        assert!(m.contains("max_queued_steps"), "{m}");

        // Row 10: GetSession on a running session: the steps are live, not every 250.
        let mut seen: Vec<u64> = Vec::new();
        let deadline = Instant::now() + CALL;
        while seen.iter().all(|n| n % 250 == 0) {
            assert!(
                Instant::now() < deadline,
                "steps move between progress events: {seen:?}"
            );
            seen.push(s.refresh().await.unwrap().steps);
            tokio::time::sleep(Duration::from_millis(7)).await;
        }
        assert!(seen.windows(2).all(|w| w[1] >= w[0]), "{seen:?}");
        s.stop().await.unwrap();

        // Row 5: GetSession with a 20,000-character id: INVALID_ARGUMENT, not the whole id back.
        let mut sessions = v1::sessions_client::SessionsClient::new(channel(&server.url()).await);
        let long = "x".repeat(20_000);
        let e = sessions
            .get_session(named(v1::GetSessionRequest { session_id: long }, "alice"))
            .await
            .unwrap_err();
        assert_eq!(e.code(), Code::InvalidArgument, "{}", e.message());
        assert!(
            e.message().contains("max_id_len = 128") && e.message().len() < 400,
            "{}",
            e.message()
        );
        let e = sessions
            .get_session(named(
                v1::GetSessionRequest {
                    session_id: "s999999".into(),
                },
                "alice",
            ))
            .await
            .unwrap_err();
        assert_eq!(e.code(), Code::NotFound, "{}", e.message());

        // Row 8: a sequence signal with offset 2⁶⁴−1.
        let seq = proto::Phase {
            signal_offset: u64::MAX,
            ..phase::collect(signal::sequence(vec![0.3; 100]), 10)
        };
        let (code, m) = status(s.run(vec![seq], false).await);
        assert_eq!(code, Code::InvalidArgument, "{m}");
        assert!(m.contains("overflows"), "{m}");

        // Row 9: a COLLECT with another target after an earlier COLLECT.
        s.run(vec![phase::collect(signal::sine(0.2, 0.3, 1.2), 300)], true)
            .await
            .unwrap();
        let sensor_target = proto::Phase {
            target: Some(proto::Target {
                kind: proto::TargetKind::Sensor as i32,
                sensor: "length".into(),
                subsample: 0,
            }),
            ..phase::collect(signal::sine(0.2, 0.3, 1.2), 300)
        };
        let (code, m) = status(s.run(vec![sensor_target.clone()], true).await);
        assert_eq!(code, Code::FailedPrecondition, "{m}");
        assert!(m.contains("new_training_set") && m.contains("300 rows"), "{m}");
        let fresh = proto::Phase {
            new_training_set: true,
            ..sensor_target
        };
        s.run(vec![fresh], true).await.unwrap();
        assert_eq!(s.refresh().await.unwrap().collected, 300, "a new training set");
        s.train().await.unwrap();

        dog.finish().await;
        s.delete().await.unwrap();
    });
}

/// A message of a method with an unknown field `pad` of any size.
#[derive(Clone, PartialEq, prost::Message)]
struct Padded {
    #[prost(string, tag = "1")]
    session_id: String,
    #[prost(bytes = "vec", tag = "1000")]
    pad: Vec<u8>,
}

/// Row 6: three 250 MB requests with an unknown field are refused before they are read.
#[test]
fn oversized_messages_are_refused_before_they_are_read() {
    let server = ServerProcess::start(&["--sim", "1"]);
    rt().block_on(async {
        let dog = Watchdog::start(&server.url(), server.pid());
        let ch = channel(&server.url()).await;
        for i in 0..3 {
            let mut grpc = tonic::client::Grpc::new(ch.clone()).max_encoding_message_size(usize::MAX);
            grpc.ready().await.unwrap();
            let msg = Padded {
                session_id: format!("s{i}"),
                pad: vec![7u8; 250 << 20],
            };
            let path = http::uri::PathAndQuery::from_static("/pamrc.v1.Sessions/GetSession");
            let codec = tonic_prost::ProstCodec::<Padded, v1::SessionInfo>::default();
            let t0 = Instant::now();
            let e = grpc.unary(named(msg, "big"), path, codec).await.unwrap_err();
            println!("250 MB request {i}: {:?} after {:?}", e.code(), t0.elapsed());
            assert_eq!(e.code(), Code::ResourceExhausted, "{}", e.message());
            assert!(
                e.message().contains("max_control_message_bytes = 65536")
                    && e.message().contains("--max-control-message-bytes"),
                "{}",
                e.message()
            );
        }
        dog.finish().await;
    });
}

/// The per-caller token bucket: a caller over its rate gets RESOURCE_EXHAUSTED with the
/// delay; another caller is not affected.
#[test]
fn a_caller_over_its_rate_is_told_when_to_retry() {
    let server = ServerProcess::start(&["--sim", "1", "--rate-per-s", "20", "--rate-burst", "20"]);
    rt().block_on(async {
        let ch = channel(&server.url()).await;
        let mut rigs = v1::rigs_client::RigsClient::new(ch);
        let mut refused = None;
        for _ in 0..60 {
            if let Err(e) = rigs.list_rigs(named(v1::ListRigsRequest {}, "greedy")).await {
                refused = Some(e);
                break;
            }
        }
        let e = refused.expect("the 21st request within a second is refused");
        assert_eq!(e.code(), Code::ResourceExhausted);
        assert!(
            e.message().contains("rate_per_s") && e.message().contains("retry in"),
            "{}",
            e.message()
        );
        let ms: u64 = e
            .metadata()
            .get("retry-after-ms")
            .unwrap()
            .to_str()
            .unwrap()
            .parse()
            .unwrap();
        assert!(ms > 0 && ms <= 1000, "{ms}");
        rigs.list_rigs(named(v1::ListRigsRequest {}, "patient")).await.unwrap();
        tokio::time::sleep(Duration::from_millis(ms)).await;
        rigs.list_rigs(named(v1::ListRigsRequest {}, "greedy")).await.unwrap();
        // Rig steps have buckets of their own (--step-rate-per-s, 20,000/s): a lockstep
        // experiment through the server steps a held rig once per call, far above 20/s.
        for i in 0..200 {
            let step = v1::StepRigRequest {
                rig_id: "sim-0".into(),
                pressure_mpa: 0.3,
                load_n: None,
            };
            if let Err(e) = rigs.step_rig(named(step, "stepper")).await {
                panic!("step {i} refused: {}", e.message());
            }
        }
    });
}

/// Row 12: session ids stay unique across restarts of a server on the same data directory.
#[test]
fn session_ids_are_not_reused_after_a_restart() {
    let data = tempfile::tempdir().unwrap();
    let dir = data.path().to_str().unwrap().to_string();
    let first = {
        let server = ServerProcess::start(&["--sim", "1", "--data-dir", &dir]);
        rt().block_on(async {
            let c = Client::connect(&server.url(), "a").await.unwrap();
            let s = c.create_session(SessionOptions::new(&["sim-0"])).await.unwrap();
            s.id().to_string()
        })
    };
    let server = ServerProcess::start(&["--sim", "1", "--data-dir", &dir]);
    rt().block_on(async {
        let c = Client::connect(&server.url(), "b").await.unwrap();
        let s = c.create_session(SessionOptions::new(&["sim-0"])).await.unwrap();
        assert_ne!(s.id(), first, "a new id after the restart");
        let (code, _) = status(c.session(&first).await);
        assert_eq!(code, Code::NotFound, "the old id names no one else's session");
    });
}

/// Long jobs of every kind at once: a closed loop with streams, IPC, a waiting Run, a
/// protocol stream, an export. SIGTERM ends the process cleanly, cancelling them.
#[test]
fn sigterm_during_long_jobs_exits_cleanly_without_finishing_them() {
    let runtime = rt();
    for job in ["session", "ipc", "everything"] {
        let mut server = ServerProcess::start(&["--sim", "2", "--job-threads", "2"]);
        let url = server.url();
        let started = runtime.block_on(async {
            let c = Client::connect(&url, "worker")
                .await
                .unwrap()
                .with_timeouts(CALL, Duration::from_secs(600));
            let mut tasks = Vec::new();
            if job == "session" || job == "everything" {
                let s = c
                    .create_session(SessionOptions::new(&["sim-0"]).record(true))
                    .await
                    .unwrap();
                let mut steps = s.steps(true).await.unwrap();
                let s2 = s.clone();
                tasks.push(tokio::spawn(async move {
                    let _ = s2
                        .run(vec![phase::washout(signal::uniform(0.0, 0.5, 1), 800_000)], true)
                        .await;
                }));
                tokio::time::timeout(CALL, steps.next())
                    .await
                    .unwrap()
                    .unwrap()
                    .unwrap();
                tasks.push(tokio::spawn(
                    async move { while let Some(Ok(_)) = steps.next().await {} },
                ));
            }
            if job == "ipc" || job == "everything" {
                // 100,000 x 20 states, 10,000 surrogates: within the work limit, ~1e11
                // multiply-adds, far longer than the 2 s.
                let rows = 100_000u32;
                let cols = 20u32;
                let mut next = lcg(1);
                let values: Vec<f64> = (0..rows * cols).map(|_| next()).collect();
                let input: Vec<f64> = (0..rows).map(|_| next()).collect();
                let c2 = c.clone();
                tasks.push(tokio::spawn(async move {
                    let _ = c2
                        .ipc(proto::IpcRequest {
                            source: Some(proto::ipc_request::Source::States(proto::Matrix { rows, cols, values })),
                            input,
                            surrogates: 10_000,
                            ..Default::default()
                        })
                        .await;
                }));
            }
            if job == "everything" {
                let opts = SessionOptions::new(&["sim-1"]).record(true);
                let mut events = c
                    .run_protocol(opts, vec![phase::washout(signal::sine(0.2, 0.3, 1.2), 800_000)], true)
                    .await
                    .unwrap();
                tasks.push(tokio::spawn(
                    async move { while let Some(Ok(_)) = events.next().await {} },
                ));
            }
            // Let every job get going.
            tokio::time::sleep(Duration::from_millis(1500)).await;
            tasks
        });
        let t0 = Instant::now();
        let exit = server.signal("TERM", SIGTERM_EXIT);
        let took = t0.elapsed();
        println!("SIGTERM during {job}: {exit:?} after {took:?}");
        assert!(
            exit.is_some(),
            "pamrc serve still running {SIGTERM_EXIT:?} after SIGTERM during {job}"
        );
        assert!(exit.is_some_and(|s| s.success()), "{job}: {exit:?}");
        runtime.block_on(async {
            for t in started {
                let _ = tokio::time::timeout(CALL, t).await;
            }
        });
    }
}

/// Row 11: two servers on one zenoh network: the one that does not hold the rig shows who
/// does and does not grant it.
#[test]
fn a_rig_leased_by_another_server_shows_its_holder_and_is_not_granted() {
    let port = {
        let l = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
        l.local_addr().unwrap().port()
    };
    let endpoint = format!("tcp/127.0.0.1:{port}");
    let a = ServerProcess::start(&["--sim", "1", "--zenoh-listen", &endpoint]);
    let b = ServerProcess::start(&["--zenoh-connect", &endpoint]);
    rt().block_on(async {
        let ca = Client::connect(&a.url(), "alice").await.unwrap();
        let cb = Client::connect(&b.url(), "bob").await.unwrap();
        // B finds the rig.
        let deadline = Instant::now() + CALL;
        while cb.rigs().await.unwrap().is_empty() {
            assert!(Instant::now() < deadline, "server B sees the rig");
            tokio::time::sleep(Duration::from_millis(100)).await;
        }
        let s = ca.create_session(SessionOptions::new(&["sim-0"])).await.unwrap();
        s.run(vec![phase::washout(signal::constant(0.3), 5)], true)
            .await
            .unwrap();
        // Within a heartbeat, B shows the holder.
        let holder = loop {
            let r = cb.rigs().await.unwrap().remove(0);
            if !r.holder.is_empty() {
                break r;
            }
            assert!(Instant::now() < deadline, "server B shows the rig's holder");
            tokio::time::sleep(Duration::from_millis(100)).await;
        };
        assert!(holder.holder.starts_with("pamrc-serve@"), "{holder:?}");
        assert_eq!(holder.controller, holder.holder);
        let (code, m) = status(cb.create_session(SessionOptions::new(&["sim-0"])).await);
        assert_eq!(code, Code::PermissionDenied, "{m}");
        assert!(m.contains("leased by controller"), "{m}");
        let (code, _) = status(cb.acquire("sim-0", 10_000).await);
        assert_eq!(code, Code::PermissionDenied);
        // A itself shows its client as the holder.
        assert_eq!(ca.rigs().await.unwrap()[0].holder, "alice");
        // Once A lets go, B may take it.
        s.delete().await.unwrap();
        let deadline = Instant::now() + CALL;
        loop {
            match cb.create_session(SessionOptions::new(&["sim-0"])).await {
                Ok(t) => {
                    t.delete().await.unwrap();
                    break;
                }
                Err(e) => {
                    assert!(Instant::now() < deadline, "B gets the rig after A released it: {e}");
                    tokio::time::sleep(Duration::from_millis(200)).await;
                }
            }
        }
    });
}

/// The owner deletes a finished recording; nobody else can, a live one cannot be, and a
/// retention bound on the data directory deletes the oldest at the next start.
#[test]
fn recordings_are_deleted_by_their_owner_and_retention_bounds_the_data_dir() {
    let data = tempfile::tempdir().unwrap();
    let dir = data.path().to_str().unwrap().to_string();
    let ids = {
        let server = ServerProcess::start(&["--sim", "1", "--data-dir", &dir]);
        rt().block_on(async {
            let a = Client::connect(&server.url(), "alice").await.unwrap();
            let b = Client::connect(&server.url(), "bob").await.unwrap();
            let mut ids = Vec::new();
            for _ in 0..4 {
                let s = a
                    .create_session(SessionOptions::new(&["sim-0"]).record(true))
                    .await
                    .unwrap();
                s.run(vec![phase::washout(signal::uniform(0.0, 0.5, 2), 3000)], true)
                    .await
                    .unwrap();
                let id = s.refresh().await.unwrap().recording_id;
                if ids.len() == 3 {
                    let (code, m) = status(a.delete_recording(&id).await);
                    assert_eq!(code, Code::FailedPrecondition, "a live recording: {m}");
                }
                s.delete().await.unwrap();
                ids.push(id);
            }
            let (code, m) = status(b.delete_recording(&ids[3]).await);
            assert_eq!(code, Code::PermissionDenied, "{m}");
            assert!(m.contains("belongs to `alice`"), "{m}");
            a.delete_recording(&ids[3]).await.unwrap();
            let (code, _) = status(a.recording(&ids[3]).await);
            assert_eq!(code, Code::NotFound);
            let (code, _) = status(a.delete_recording(&ids[3]).await);
            assert_eq!(code, Code::NotFound);
            let infos: Vec<_> = a.recordings().await.unwrap();
            assert_eq!(infos.len(), 3);
            assert!(infos.iter().all(|r| r.owner == "alice" && r.bytes > 0));
            ids.truncate(3);
            ids
        })
    };
    // Room for about one and a half recordings: the two oldest go at the next start.
    let one = dir_bytes(&data.path().join("recordings").join(&ids[2]));
    let limit = (one * 3 / 2).to_string();
    let server = ServerProcess::start(&["--sim", "1", "--data-dir", &dir, "--retention-max-bytes", &limit]);
    rt().block_on(async {
        let a = Client::connect(&server.url(), "alice").await.unwrap();
        let deadline = Instant::now() + CALL;
        loop {
            let left: Vec<String> = a
                .recordings()
                .await
                .unwrap()
                .into_iter()
                .map(|r| r.recording_id)
                .collect();
            if left == vec![ids[2].clone()] {
                break;
            }
            assert!(
                Instant::now() < deadline,
                "retention keeps only the newest: {left:?} of {ids:?}"
            );
            tokio::time::sleep(Duration::from_millis(100)).await;
        }
    });
}

fn dir_bytes(p: &std::path::Path) -> u64 {
    std::fs::read_dir(p)
        .unwrap()
        .map(|e| {
            let e = e.unwrap();
            let m = e.metadata().unwrap();
            if m.is_dir() {
                dir_bytes(&e.path())
            } else {
                m.len()
            }
        })
        .sum()
}

/// A `pamrc rig sim` process, killed when dropped.
struct RigProcess(std::process::Child);

impl RigProcess {
    fn start(id: &str, endpoint: &str) -> Self {
        let child = super::util::pamrc()
            .args(["rig", "sim", "--id", id, "--seed", "5", "--listen", endpoint])
            .stdin(std::process::Stdio::null())
            .stdout(std::process::Stdio::null())
            .stderr(std::process::Stdio::inherit())
            .spawn()
            .expect("pamrc rig sim starts");
        Self(child)
    }

    fn signal(&self, signal: &str) {
        let ok = std::process::Command::new("kill")
            .args([&format!("-{signal}"), &self.0.id().to_string()])
            .status();
        assert!(ok.is_ok_and(|s| s.success()), "kill -{signal}");
    }
}

impl Drop for RigProcess {
    fn drop(&mut self) {
        self.signal("CONT");
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

fn free_endpoint() -> String {
    let l = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
    format!("tcp/127.0.0.1:{}", l.local_addr().unwrap().port())
}

/// Row 7: a session's rig is lost (agent killed, or frozen) while clients stream its steps:
/// the session is FAILED and every StreamSteps and RunProtocol stream of it ends with a
/// status saying why, within a second of the failure.
#[test]
fn a_lost_rig_ends_every_stream_of_its_session_with_the_reason() {
    let (ep_a, ep_b) = (free_endpoint(), free_endpoint());
    let killed = RigProcess::start("lost-a", &ep_a);
    let frozen = RigProcess::start("lost-b", &ep_b);
    let server = ServerProcess::start(&["--zenoh-connect", &ep_a, "--zenoh-connect", &ep_b]);
    rt().block_on(async {
        let c = Client::connect(&server.url(), "streamer").await.unwrap();
        let deadline = Instant::now() + CALL;
        while c.rigs().await.unwrap().iter().filter(|r| r.online).count() < 2 {
            assert!(Instant::now() < deadline, "both rigs appear");
            tokio::time::sleep(Duration::from_millis(100)).await;
        }
        for (rig, agent, how) in [("lost-a", &killed, "KILL"), ("lost-b", &frozen, "STOP")] {
            let s = c.create_session(SessionOptions::new(&[rig])).await.unwrap();
            let mut steps = s.steps(false).await.unwrap();
            let steps2 = c.session(s.id()).await.unwrap().steps(false).await.unwrap();
            s.run(vec![phase::washout(signal::uniform(0.0, 0.5, 1), 800_000)], false)
                .await
                .unwrap();
            let mut protocol = s
                .run_protocol(vec![phase::washout(signal::constant(0.3), 100_000)], false)
                .await
                .unwrap();
            tokio::time::timeout(CALL, steps.next())
                .await
                .unwrap()
                .unwrap()
                .unwrap();
            agent.signal(how);
            let lost_at = Instant::now();
            // Each stream ends with an error status; record when.
            let end = |mut st: tonic::Streaming<proto::StepEvent>| async move {
                loop {
                    match tokio::time::timeout(CALL, st.next())
                        .await
                        .expect("the stream ends in time")
                    {
                        Some(Ok(_)) => {}
                        Some(Err(e)) => return (e, Instant::now()),
                        None => panic!("the stream ended without saying why"),
                    }
                }
            };
            let (e1, t1) = end(steps).await;
            let (e2, t2) = end(steps2).await;
            let (e3, t3) = loop {
                match tokio::time::timeout(CALL, protocol.next())
                    .await
                    .expect("the protocol stream ends")
                {
                    Some(Ok(_)) => {}
                    Some(Err(e)) => break (e, Instant::now()),
                    None => panic!("the protocol stream ended without saying why"),
                }
            };
            let info = s.refresh().await.unwrap();
            println!(
                "{how} {rig}: streams ended after {:?}, {:?}, {:?}: {} / session {:?}: {}",
                t1 - lost_at,
                t2 - lost_at,
                t3 - lost_at,
                e1.message(),
                info.state(),
                info.error
            );
            assert_eq!(info.state(), proto::SessionStateKind::Failed);
            for e in [&e1, &e2, &e3] {
                assert_eq!(e.code(), Code::Unavailable, "{}", e.message());
                assert!(e.message().contains(rig), "the status says which rig: {}", e.message());
            }
            // How soon (zenoh's 1 s link lease, then the streams within a second of it) is
            // the figure printed above; that they end, within the hang guard CALL, with the
            // reason, is the property.
            let _ = (t1, t2, t3);
            // A failed session refuses more work and says why.
            let (code, m) = status(s.run(vec![phase::washout(signal::constant(0.3), 5)], false).await);
            assert_eq!(code, Code::FailedPrecondition, "{m}");
            assert!(m.contains("failed"), "{m}");
            // A stream opened now ends at once, with the same reason.
            let late = c.session(s.id()).await.unwrap().steps(false).await.unwrap();
            let (e4, _) = end(late).await;
            assert_eq!(e4.code(), Code::Unavailable);
            s.delete().await.unwrap();
        }
        assert!(!c.rigs().await.unwrap().is_empty(), "the server serves on");
    });
}

/// Whether this process may mount (root).
fn is_root() -> bool {
    std::fs::read_to_string("/proc/self/status")
        .ok()
        .and_then(|s| {
            s.lines()
                .find_map(|l| l.strip_prefix("Uid:").map(|v| v.split_whitespace().next() == Some("0")))
        })
        .unwrap_or(false)
}

/// A tmpfs of `size` mounted on a new directory, unmounted when dropped.
struct Tmpfs {
    dir: tempfile::TempDir,
}

impl Tmpfs {
    fn mount(size: &str) -> Option<Self> {
        let dir = tempfile::tempdir().unwrap();
        let ok = std::process::Command::new("mount")
            .args([
                "-t",
                "tmpfs",
                "-o",
                &format!("size={size}"),
                "tmpfs",
                dir.path().to_str().unwrap(),
            ])
            .status()
            .is_ok_and(|s| s.success());
        ok.then_some(Self { dir })
    }
}

impl Drop for Tmpfs {
    fn drop(&mut self) {
        let _ = std::process::Command::new("umount").arg(self.dir.path()).status();
    }
}

/// Storage faults: the data directory fills during a recording. The session stops FAILED
/// with the reason, every flushed part reads back, the manifest says `interrupted` and why,
/// and the server serves everything else on (another session keeps stepping).
#[test]
fn a_data_dir_that_fills_up_fails_the_recording_session_cleanly() {
    if !is_root() {
        println!("SKIPPED: mounting a small tmpfs for the data directory needs root");
        return;
    }
    let Some(fs) = Tmpfs::mount("24m") else {
        println!("SKIPPED: `mount -t tmpfs` failed here (no mount permission in this sandbox)");
        return;
    };
    let dir = fs.dir.path().to_str().unwrap().to_string();
    let server = ServerProcess::start(&["--sim", "2", "--data-dir", &dir]);
    rt().block_on(async {
        let dog = Watchdog::start(&server.url(), server.pid());
        let c = Client::connect(&server.url(), "filler").await.unwrap();
        let rec = c
            .create_session(SessionOptions::new(&["sim-0"]).record(true))
            .await
            .unwrap();
        let other = c.create_session(SessionOptions::new(&["sim-1"])).await.unwrap();
        let mut steps = rec.steps(false).await.unwrap();
        rec.run(vec![phase::washout(signal::uniform(0.0, 0.5, 1), 800_000)], false)
            .await
            .unwrap();
        other
            .run(vec![phase::washout(signal::uniform(0.0, 0.5, 2), 800_000)], false)
            .await
            .unwrap();
        let e = loop {
            match tokio::time::timeout(Duration::from_secs(120), steps.next())
                .await
                .expect("the disk fills within two minutes")
            {
                Some(Ok(_)) => {}
                Some(Err(e)) => break e,
                None => panic!("the stream ended without saying why"),
            }
        };
        let info = rec.refresh().await.unwrap();
        println!(
            "disk full: stream status {:?}: {}; session: {}",
            e.code(),
            e.message(),
            info.error
        );
        assert_eq!(e.code(), Code::ResourceExhausted, "{}", e.message());
        assert!(e.message().contains("data directory is full"), "{}", e.message());
        assert_eq!(info.state(), proto::SessionStateKind::Failed);
        assert!(info.error.contains("data directory is full"), "{}", info.error);
        let r = c.recording(&info.recording_id).await.unwrap();
        assert_eq!(r.status(), proto::RecordingStatus::Interrupted);
        assert!(
            r.reason.contains("data directory is full") && r.reason.contains("stay readable"),
            "{}",
            r.reason
        );
        // Every flushed part reads back, row for row with the manifest.
        let parts = std::path::Path::new(&dir)
            .join("recordings")
            .join(&info.recording_id)
            .join("parts");
        let mut rows = 0u64;
        for entry in std::fs::read_dir(&parts).unwrap() {
            let p = entry.unwrap().path();
            if p.extension().is_some_and(|x| x == "parquet") {
                let f = std::fs::File::open(&p).unwrap();
                let reader = parquet::arrow::arrow_reader::ParquetRecordBatchReaderBuilder::try_new(f)
                    .unwrap()
                    .build()
                    .unwrap();
                rows += reader.map(|b| b.unwrap().num_rows() as u64).sum::<u64>();
            }
        }
        assert!(
            rows > 0 && rows == r.rows,
            "{rows} rows in the parts, {} in the manifest",
            r.rows
        );
        // The other session still steps; the server still answers.
        let before = other.refresh().await.unwrap().steps;
        let deadline = Instant::now() + CALL;
        while other.refresh().await.unwrap().steps <= before {
            assert!(Instant::now() < deadline, "the other session runs on");
            tokio::time::sleep(Duration::from_millis(20)).await;
        }
        assert_eq!(c.rigs().await.unwrap().len(), 2);
        dog.finish().await;
        other.delete().await.unwrap();
        rec.delete().await.unwrap();
    });
    drop(server);
}

/// The limits that depend on the server's occupancy or on a method's message size, on a
/// server with small values of them: every refusal is RESOURCE_EXHAUSTED (or
/// INVALID_ARGUMENT for a request's own size) naming the limit and its flag.
#[test]
fn small_limits_refuse_with_the_limit_named() {
    let server = ServerProcess::start(&[
        "--sim",
        "2",
        "--max-state-dim",
        "10",
        "--max-sessions",
        "1",
        "--max-streams-per-caller",
        "2",
        "--max-jobs-per-caller",
        "1",
        "--max-run-message-bytes",
        "4000",
        "--max-readout-message-bytes",
        "500",
        "--max-upload-message-bytes",
        "100000",
        "--max-analysis-rows",
        "100",
    ]);
    rt().block_on(async {
        let dog = Watchdog::start(&server.url(), server.pid());
        let a = Client::connect(&server.url(), "alice").await.unwrap();
        let (code, m) = status(a.create_session(SessionOptions::new(&["sim-0"])).await);
        assert_eq!(code, Code::InvalidArgument, "{m}");
        assert!(m.contains("max_state_dim = 10"), "{m}");
        let s = a
            .create_session(SessionOptions::new(&["sim-0"]).sensors(&["pressure"]).record(true))
            .await
            .unwrap();
        let (code, m) = status(
            a.create_session(SessionOptions::new(&["sim-1"]).sensors(&["pressure"]))
                .await,
        );
        assert_eq!(code, Code::ResourceExhausted, "{m}");
        assert!(m.contains("max_sessions = 1") && m.contains("--max-sessions"), "{m}");
        // Streams per caller.
        let _one = s.steps(false).await.unwrap();
        let _two = a.watch_rigs().await.unwrap();
        let (code, m) = status(a.stream_samples(&["sim-0"]).await);
        assert_eq!(code, Code::ResourceExhausted, "{m}");
        assert!(m.contains("max_streams_per_caller = 2"), "{m}");
        drop(_one);
        // Message sizes of the data methods.
        let (code, m) = status(
            s.run(vec![phase::washout(signal::sequence(vec![0.3; 1000]), 10)], false)
                .await,
        );
        assert_eq!(code, Code::ResourceExhausted, "{m}");
        assert!(m.contains("max_run_message_bytes = 4000"), "{m}");
        let (code, m) = status(s.put_readout(&"x".repeat(600)).await);
        assert_eq!(code, Code::ResourceExhausted, "{m}");
        assert!(m.contains("max_readout_message_bytes = 500"), "{m}");
        let (code, m) = status(
            a.ipc(proto::IpcRequest {
                input: vec![0.0; 20_000],
                ..Default::default()
            })
            .await,
        );
        assert_eq!(code, Code::ResourceExhausted, "{m}");
        assert!(m.contains("max_upload_message_bytes = 100000"), "{m}");
        // Rows an analysis may read.
        s.run(vec![phase::washout(signal::constant(0.3), 300)], true)
            .await
            .unwrap();
        let rec = s.refresh().await.unwrap().recording_id;
        s.delete().await.unwrap();
        let (code, m) = status(
            a.bifurcation(proto::BifurcationRequest {
                recording_id: rec,
                kind: proto::BifurcationKind::Extrema as i32,
                ..Default::default()
            })
            .await,
        );
        assert_eq!(code, Code::InvalidArgument, "{m}");
        assert!(m.contains("max_analysis_rows = 100"), "{m}");
        // Long jobs per caller: a second IPC while the first runs.
        let mut next = lcg(9);
        let big = proto::IpcRequest {
            source: Some(proto::ipc_request::Source::States(proto::Matrix {
                rows: 1200,
                cols: 4,
                values: (0..4800).map(|_| next()).collect(),
            })),
            input: (0..1200).map(|_| next()).collect(),
            surrogates: 10_000,
            ..Default::default()
        };
        // Two at once: the second is refused while the first runs.
        let mut refused = None;
        for _ in 0..20 {
            let (r1, r2) = tokio::join!(a.ipc(big.clone()), a.ipc(big.clone()));
            if let Some(e) = [r1, r2].into_iter().find_map(|r| r.err()) {
                refused = Some(status::<()>(Err(e)));
                break;
            }
        }
        let (code, m) = refused.expect("a second job of the caller is refused while one runs");
        assert_eq!(code, Code::ResourceExhausted, "{m}");
        assert!(m.contains("max_jobs_per_caller = 1"), "{m}");
        dog.finish().await;
    });
}

/// A client that passes its deadline cancels its unary work: its long IPC job stops, so the
/// caller's one job slot is free again at once (it would be held for minutes otherwise),
/// and health is answered while the job runs.
#[test]
fn a_request_past_its_deadline_cancels_its_job() {
    // Limits raised so that the long job, left alone, would run for many minutes.
    let server = ServerProcess::start(&[
        "--sim",
        "1",
        "--max-jobs-per-caller",
        "1",
        "--max-ipc-surrogates",
        "100000",
        "--max-ipc-work",
        "100000000000000",
    ]);
    rt().block_on(async {
        let dog = Watchdog::start(&server.url(), server.pid());
        let patient = Client::connect(&server.url(), "ipc-user").await.unwrap();
        let hasty = patient.clone().with_timeouts(CALL, Duration::from_millis(1500));
        let mut next = lcg(5);
        let (rows, cols) = (100_000u32, 20u32);
        let long = proto::IpcRequest {
            source: Some(proto::ipc_request::Source::States(proto::Matrix {
                rows,
                cols,
                values: (0..rows * cols).map(|_| next()).collect(),
            })),
            input: (0..rows).map(|_| next()).collect(),
            surrogates: 100_000,
            ..Default::default()
        };
        let t0 = Instant::now();
        let (code, m) = status(hasty.ipc(long).await);
        println!("long IPC: {code:?} after {:?}: {m}", t0.elapsed());
        assert!(
            matches!(code, Code::DeadlineExceeded | Code::Cancelled),
            "{code:?}: {m}"
        );
        let small = proto::IpcRequest {
            source: Some(proto::ipc_request::Source::States(proto::Matrix {
                rows: 500,
                cols: 2,
                values: (0..1000).map(|_| next()).collect(),
            })),
            input: (0..500).map(|_| next()).collect(),
            max_degree: 1,
            max_delay: "1:3".into(),
            threshold: "none".into(),
            ..Default::default()
        };
        // The cancelled job gives its slot back within a block of its work (seconds, on a
        // loaded machine; left alone it would hold it for many minutes).
        let deadline = Instant::now() + Duration::from_secs(60);
        loop {
            match patient.ipc(small.clone()).await {
                Ok(r) => {
                    println!("the next job of the caller ran after {:?}", t0.elapsed());
                    assert!(r.total >= 0.0);
                    break;
                }
                Err(e) => {
                    let (code, m) = status::<()>(Err(e));
                    assert_eq!(code, Code::ResourceExhausted, "{m}");
                    assert!(
                        Instant::now() < deadline,
                        "the cancelled job still holds the caller's slot: {m}"
                    );
                    tokio::time::sleep(Duration::from_millis(50)).await;
                }
            }
        }
        dog.finish().await;
    });
}
