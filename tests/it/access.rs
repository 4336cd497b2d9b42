//! Sharing a server safely: API keys, roles, ownership, takeovers, revocation, TLS, the
//! audit log and the state store, against real `pamrc serve` processes.

use std::path::Path;
use std::str::FromStr;
use std::time::{Duration, Instant};

use bytes::{Buf, BufMut};
use pamrc_client::{phase, proto, signal, Client, ClientConfig, Error, SessionOptions};
use prost::Message;
use tokio_stream::StreamExt;
use tonic::codec::{Codec, DecodeBuf, Decoder, EncodeBuf, Encoder};
use tonic::codegen::http::uri::PathAndQuery;
use tonic::transport::Channel;
use tonic::{Code, Request, Status};

use super::util::{http, run, ServerProcess};

/// Deadline of one awaited item in these tests.
pub(super) const ITEM: Duration = Duration::from_secs(30);

pub(super) fn rt() -> tokio::runtime::Runtime {
    tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()
        .unwrap()
}

/// `pamrc keys add NAME --role ROLE [extra] --data-dir DIR`: the key it prints.
pub(super) fn add_key(dir: &Path, name: &str, role: &str, extra: &[&str]) -> String {
    let mut args = vec!["keys", "add", name, "--role", role, "--data-dir", dir.to_str().unwrap()];
    args.extend_from_slice(extra);
    let out = run(&args);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let key = String::from_utf8(out.stdout).unwrap().trim().to_string();
    assert!(key.starts_with("pamrc_") && key.len() == 58, "{key}");
    key
}

pub(super) async fn keyed(server: &ServerProcess, key: &str, label: &str) -> Client {
    Client::connect_with(
        ClientConfig::new(&server.url())
            .without_env()
            .api_key(key)
            .client_id(label),
    )
    .await
    .unwrap()
}

/// The keys of one test server.
struct Keys {
    admin: String,
    observer: String,
    op_a: String,
    op_b: String,
}

fn keyed_server(sim: &str) -> (tempfile::TempDir, Keys, ServerProcess) {
    let dir = tempfile::tempdir().unwrap();
    let keys = Keys {
        admin: add_key(dir.path(), "root", "admin", &[]),
        observer: add_key(dir.path(), "watcher", "observer", &[]),
        op_a: add_key(dir.path(), "lab-a", "operator", &[]),
        op_b: add_key(dir.path(), "lab-b", "operator", &[]),
    };
    let server = ServerProcess::start(&["--sim", sim, "--data-dir", dir.path().to_str().unwrap()]);
    (dir, keys, server)
}

/// Bytes in, bytes out: any method with any request.
#[derive(Debug, Clone, Copy, Default)]
pub(super) struct Raw;
#[derive(Debug, Clone, Copy, Default)]
pub(super) struct RawCoder;

impl Codec for Raw {
    type Encode = Vec<u8>;
    type Decode = Vec<u8>;
    type Encoder = RawCoder;
    type Decoder = RawCoder;
    fn encoder(&mut self) -> RawCoder {
        RawCoder
    }
    fn decoder(&mut self) -> RawCoder {
        RawCoder
    }
}

impl Encoder for RawCoder {
    type Item = Vec<u8>;
    type Error = Status;
    fn encode(&mut self, item: Vec<u8>, dst: &mut EncodeBuf<'_>) -> Result<(), Status> {
        dst.put_slice(&item);
        Ok(())
    }
}

impl Decoder for RawCoder {
    type Item = Vec<u8>;
    type Error = Status;
    fn decode(&mut self, src: &mut DecodeBuf<'_>) -> Result<Option<Vec<u8>>, Status> {
        let n = src.remaining();
        Ok(Some(src.copy_to_bytes(n).to_vec()))
    }
}

/// Calls `method` with an empty request and `headers`; the status it ends with (OK for a
/// stream that opened).
async fn call_raw(channel: &Channel, method: &str, streaming: bool, headers: &[(&str, &str)]) -> Status {
    let mut grpc = tonic::client::Grpc::new(channel.clone());
    grpc.ready().await.unwrap();
    let mut req = Request::new(Vec::new());
    for (k, v) in headers {
        req.metadata_mut()
            .insert(tonic::metadata::MetadataKey::from_str(k).unwrap(), v.parse().unwrap());
    }
    req.set_timeout(ITEM);
    let path = PathAndQuery::from_str(method).unwrap();
    let result = if streaming {
        grpc.server_streaming(req, path, Raw).await.map(|_| ())
    } else {
        grpc.unary(req, path, Raw).await.map(|_| ())
    };
    match result {
        Ok(()) => Status::ok(""),
        Err(s) => s,
    }
}

/// Calls `method` with `body` as its request message (no key: a single-user server); the
/// status it ends with (OK for a stream that opened).
async fn call_with_body(channel: &Channel, method: &str, streaming: bool, body: &[u8]) -> Status {
    let mut grpc = tonic::client::Grpc::new(channel.clone());
    grpc.ready().await.unwrap();
    let mut req = Request::new(body.to_vec());
    req.set_timeout(ITEM);
    let path = PathAndQuery::from_str(method).unwrap();
    let result = if streaming {
        grpc.server_streaming(req, path, Raw).await.map(|_| ())
    } else {
        grpc.unary(req, path, Raw).await.map(|_| ())
    };
    result.err().unwrap_or_else(|| Status::ok(""))
}

/// tonic answered a request it could not decode INTERNAL ("failed to decode Protobuf
/// message"): the bytes are the client's, so INVALID_ARGUMENT, on every method.
#[test]
fn undecodable_requests_are_invalid_argument_on_every_method() {
    let server = ServerProcess::start(&["--sim", "1"]);
    rt().block_on(async {
        let channel = Channel::from_shared(server.url()).unwrap().connect().await.unwrap();
        // A field tag that never ends (a varint of continuation bytes), and a length-
        // delimited field 1 that claims more bytes than follow.
        for body in [&[0xff_u8, 0xff, 0xff][..], &[0x0a, 0x7f, 0x01][..]] {
            for (method, streaming) in methods() {
                let st = call_with_body(&channel, &method, streaming, body).await;
                assert_eq!(st.code(), Code::InvalidArgument, "{method} with {body:02x?}: {st:?}");
                assert!(
                    st.message().contains("not a valid message"),
                    "{method}: {}",
                    st.message()
                );
            }
        }
    });
}

/// Every method of the pamrc services in the descriptors: (path, server-streaming).
fn methods() -> Vec<(String, bool)> {
    let set = prost_types::FileDescriptorSet::decode(pamrc_proto::FILE_DESCRIPTOR_SET).unwrap();
    let mut out = Vec::new();
    for f in &set.file {
        for s in &f.service {
            for m in &s.method {
                out.push((
                    format!("/{}.{}/{}", f.package(), s.name(), m.name()),
                    m.server_streaming(),
                ));
            }
        }
    }
    out
}

/// The minimum role of every RPC, as issue 11 specifies it (independent of the server's
/// table: a new RPC missing here fails the test).
fn minimum_role(method: &str) -> &'static str {
    let name = method.rsplit('/').next().unwrap();
    match name {
        "ListRigs" | "WatchRigs" | "StreamSamples" | "GetSession" | "ListSessions" | "StreamSteps"
        | "WatchSessions" | "GetReadout" | "ComputeIpc" | "Bifurcation" | "ListRecordings" | "DescribeRecording"
        | "ExportRecording" | "WhoAmI" => "observer",
        // The queue (issue 13): observers list and watch, operators submit and cancel
        // their own items, admins reorder and pause.
        "List" | "Get" | "Watch" => "observer",
        "Submit" | "Cancel" => "operator",
        "Move" | "Pause" | "Resume" => "admin",
        // Bookings (issue 27): observers list, operators book and cancel their own, admins
        // decide.
        "ListBookings" => "observer",
        "AddBooking" | "CancelBooking" => "operator",
        "DecideBooking" => "admin",
        "SetLoad"
        | "AcquireRig"
        | "RenewRig"
        | "ReleaseRig"
        | "ResetRig"
        | "StepRig"
        | "CreateSession"
        | "Run"
        | "Train"
        | "SetMode"
        | "SetSessionLoad"
        | "RunProtocol"
        | "StopSession"
        | "DeleteSession"
        | "PutReadout"
        | "SetReadoutVisibility"
        | "SetRecordingVisibility"
        | "DeleteRecording" => "operator",
        "CreateKey" | "ListKeys" | "RevokeKey" | "ListAudit" => "admin",
        other => panic!("{method}: no expected role for {other}; add the new RPC to this table"),
    }
}

fn rank(role: &str) -> u8 {
    match role {
        "observer" => 1,
        "operator" => 2,
        "admin" => 3,
        other => panic!("role {other}"),
    }
}

#[test]
fn every_rpc_of_the_descriptors_follows_its_role_table() {
    let (_dir, keys, server) = keyed_server("1");
    rt().block_on(async {
        let channel = Channel::from_shared(server.url()).unwrap().connect().await.unwrap();
        let methods = methods();
        assert!(methods.len() >= 34, "{} methods", methods.len());
        let bearer = |k: &str| format!("Bearer {k}");
        let principals: [(&str, Option<String>); 4] = [
            ("none", None),
            ("observer", Some(bearer(&keys.observer))),
            ("operator", Some(bearer(&keys.op_b))),
            ("admin", Some(bearer(&keys.admin))),
        ];
        for (method, streaming) in &methods {
            let needed = minimum_role(method);
            for (who, auth) in &principals {
                let headers: Vec<(&str, &str)> = auth.iter().map(|a| ("authorization", a.as_str())).collect();
                let st = call_raw(&channel, method, *streaming, &headers).await;
                let what = format!("{method} as {who}: {:?} {}", st.code(), st.message());
                match *who {
                    "none" => {
                        assert_eq!(st.code(), Code::Unauthenticated, "{what}");
                        assert!(st.message().contains("pamrc keys add"), "{what}");
                    }
                    role if rank(role) >= rank(needed) => {
                        assert!(
                            !matches!(
                                st.code(),
                                Code::Unauthenticated | Code::PermissionDenied | Code::Unimplemented
                            ),
                            "{what}"
                        );
                    }
                    role => {
                        assert_eq!(st.code(), Code::PermissionDenied, "{what}");
                        assert!(
                            st.message().contains(&format!("needs role {needed}"))
                                && st.message().contains(&format!("holds role {role}")),
                            "the refusal names both roles: {what}"
                        );
                        assert_eq!(st.metadata().get("pamrc-role-needed").unwrap(), needed);
                    }
                }
            }
        }
        // Health and both reflection versions need no key.
        assert_eq!(
            call_raw(&channel, "/grpc.health.v1.Health/Check", false, &[])
                .await
                .code(),
            Code::Ok
        );
        for services in [reflection_v1(&channel).await, reflection_v1alpha(&channel).await] {
            for s in ["pamrc.v1.Admin", "pamrc.v1.Sessions", "grpc.health.v1.Health"] {
                assert!(services.iter().any(|x| x == s), "{s} in {services:?}");
            }
        }
    });
}

async fn reflection_v1(channel: &Channel) -> Vec<String> {
    use tonic_reflection::pb::v1::{
        server_reflection_client::ServerReflectionClient, server_reflection_request::MessageRequest,
        server_reflection_response::MessageResponse, ServerReflectionRequest,
    };
    let mut c = ServerReflectionClient::new(channel.clone());
    let req = ServerReflectionRequest {
        host: String::new(),
        message_request: Some(MessageRequest::ListServices(String::new())),
    };
    let mut s = c
        .server_reflection_info(tokio_stream::once(req))
        .await
        .unwrap()
        .into_inner();
    match tokio::time::timeout(ITEM, s.next())
        .await
        .unwrap()
        .unwrap()
        .unwrap()
        .message_response
    {
        Some(MessageResponse::ListServicesResponse(l)) => l.service.into_iter().map(|s| s.name).collect(),
        other => panic!("{other:?}"),
    }
}

async fn reflection_v1alpha(channel: &Channel) -> Vec<String> {
    use tonic_reflection::pb::v1alpha::{
        server_reflection_client::ServerReflectionClient, server_reflection_request::MessageRequest,
        server_reflection_response::MessageResponse, ServerReflectionRequest,
    };
    let mut c = ServerReflectionClient::new(channel.clone());
    let req = ServerReflectionRequest {
        host: String::new(),
        message_request: Some(MessageRequest::ListServices(String::new())),
    };
    let mut s = c
        .server_reflection_info(tokio_stream::once(req))
        .await
        .unwrap()
        .into_inner();
    match tokio::time::timeout(ITEM, s.next())
        .await
        .unwrap()
        .unwrap()
        .unwrap()
        .message_response
    {
        Some(MessageResponse::ListServicesResponse(l)) => l.service.into_iter().map(|s| s.name).collect(),
        other => panic!("{other:?}"),
    }
}

/// The first message of `stream` that `wanted` accepts, within the hang guard.
async fn first_where<T>(stream: &mut tonic::Streaming<T>, wanted: impl Fn(&T) -> bool) -> T {
    tokio::time::timeout(ITEM, async {
        loop {
            let m = stream.next().await.expect("the stream is open").expect("a message");
            if wanted(&m) {
                return m;
            }
        }
    })
    .await
    .expect("the message within the hang guard")
}

fn denied<T: std::fmt::Debug>(what: &str, r: pamrc_client::Result<T>) -> String {
    match r {
        Err(e) if e.code() == Some(Code::PermissionDenied) => e.to_string(),
        other => panic!("{what}: expected PERMISSION_DENIED, got {other:?}"),
    }
}

#[test]
fn operator_b_cannot_touch_operator_a_an_admin_can_and_a_is_told_who_took_over() {
    let (_dir, keys, server) = keyed_server("2");
    rt().block_on(async {
        let a = keyed(&server, &keys.op_a, "lab-a").await;
        let b = keyed(&server, &keys.op_b, "lab-b").await;
        let admin = keyed(&server, &keys.admin, "root").await;
        let who = a.who_am_i().await.unwrap();
        assert_eq!(
            (who.principal.as_str(), who.role),
            ("lab-a", proto::Role::Operator as i32)
        );
        assert_eq!(who.mode, proto::AuthMode::Keys as i32);

        let s = a
            .create_session(SessionOptions::new(&["sim-0"]).record(true))
            .await
            .unwrap();
        assert_eq!(s.info.owner, "lab-a");
        let mut a_steps = s.steps(false).await.unwrap();
        s.run(vec![phase::washout(signal::uniform(0.0, 0.5, 3), 800_000)], false)
            .await
            .unwrap();
        tokio::time::timeout(ITEM, a_steps.next())
            .await
            .unwrap()
            .unwrap()
            .unwrap();

        // Operator B: nothing of A's.
        let bs = b.session(s.id()).await.unwrap();
        denied("B stops", bs.stop().await);
        denied("B steers", bs.set_mode(true).await);
        denied("B sets the session load", bs.set_load(150.0).await);
        denied("B sets the rig load", b.set_load("sim-0", 150.0).await);
        denied("B reads the private readout", bs.readout().await);
        let m = denied(
            "B puts a readout that is not even JSON",
            bs.put_readout("{not json").await,
        );
        assert!(
            m.contains("belongs to lab-a"),
            "ownership is checked before parsing: {m}"
        );
        denied("B deletes", bs.clone().delete().await);

        // A's grant of sim-1: B cannot use or release it.
        a.acquire("sim-1", 60_000).await.unwrap();
        denied("B steps A's rig", b.step_rig("sim-1", 0.3, None).await);
        denied("B releases A's grant", b.release("sim-1").await);
        denied("B renews A's grant", b.renew("sim-1", 60_000).await);

        // A's recording is private until shared.
        let rec = s.refresh().await.unwrap().recording_id;
        assert!(!rec.is_empty());
        assert!(b.recordings().await.unwrap().iter().all(|r| r.recording_id != rec));
        // To B it does not exist: every call on it gets what an unknown id gets, word for
        // word (with the id), so neither its existence, nor its owner, nor its state (that
        // A's session is writing it) leaks.
        let last = if rec.ends_with('x') { 'y' } else { 'x' };
        let unknown = format!("{}{last}", &rec[..rec.len() - 1]);
        let same = |what: &str, theirs: pamrc_client::Result<()>, none: pamrc_client::Result<()>| {
            let (t, n) = (theirs.unwrap_err(), none.unwrap_err());
            assert_eq!(t.code(), Some(Code::NotFound), "{what}: {t}");
            assert_eq!(
                t.to_string().replace(&rec, "ID"),
                n.to_string().replace(&unknown, "ID"),
                "{what}"
            );
        };
        same(
            "B describes",
            b.recording(&rec).await.map(|_| ()),
            b.recording(&unknown).await.map(|_| ()),
        );
        same(
            "B deletes A's live recording",
            b.delete_recording(&rec).await,
            b.delete_recording(&unknown).await,
        );
        same(
            "B shares A's recording",
            b.set_recording_visibility(&rec, proto::Visibility::Lab)
                .await
                .map(|_| ()),
            b.set_recording_visibility(&unknown, proto::Visibility::Lab)
                .await
                .map(|_| ()),
        );
        let info = a.set_recording_visibility(&rec, proto::Visibility::Lab).await.unwrap();
        assert_eq!(
            (info.owner.as_str(), info.visibility),
            ("lab-a", proto::Visibility::Lab as i32)
        );
        assert!(info.path.is_empty(), "no server path: {}", info.path);
        assert!(b.recordings().await.unwrap().iter().any(|r| r.recording_id == rec));
        assert_eq!(b.recording(&rec).await.unwrap().owner, "lab-a");
        assert_eq!(
            s.set_readout_visibility(proto::Visibility::Lab).await.unwrap(),
            proto::Visibility::Lab
        );

        // An admin may: steer, set the load, stop (A's stream then ends naming the admin).
        let adm = admin.session(s.id()).await.unwrap();
        adm.set_load(120.0).await.unwrap();
        let mut watch = admin.watch_rigs().await.unwrap();
        let mut changes = admin.watch_sessions().await.unwrap();
        adm.stop_with_reason("rig maintenance").await.unwrap();
        // Watchers of the sessions are told who stopped it, not only that StopSession ran.
        let stopped = first_where(&mut changes, |c| c.kind == proto::SessionChangeKind::Stopped as i32).await;
        assert_eq!(
            stopped.detail, "stopped by admin `root` (the session is `lab-a`'s): rig maintenance",
            "{stopped:?}"
        );
        let end = tokio::time::timeout(ITEM, async {
            loop {
                match a_steps.next().await {
                    Some(Ok(_)) => {}
                    Some(Err(e)) => return e,
                    None => panic!("A's stream ended without a status"),
                }
            }
        })
        .await
        .expect("A's stream ends");
        assert_eq!(end.code(), Code::Aborted, "{end:?}");
        for needle in ["`root`", "stopped", "lab-a", "rig maintenance"] {
            assert!(end.message().contains(needle), "`{}` names {needle}", end.message());
        }
        // The owner watches the stopped session again and runs on it: the takeover notice
        // was for the streams open at the stop, not for every later one.
        let mut again = s.steps(false).await.unwrap();
        s.run(vec![phase::washout(signal::constant(0.3), 20)], false)
            .await
            .unwrap();
        let first = tokio::time::timeout(ITEM, again.next())
            .await
            .expect("a step of the owner's new run")
            .expect("the new stream is open");
        assert!(
            first.is_ok(),
            "the owner's new stream ended with the old notice: {first:?}"
        );
        adm.delete_with_reason("done").await.unwrap();
        assert_eq!(a.session(s.id()).await.unwrap_err().code(), Some(Code::NotFound));

        // ... and force-release A's grant; watchers are told who and why.
        admin.release_with_reason("sim-1", "A's script hung").await.unwrap();
        let change = first_where(&mut watch, |c| c.kind == proto::RigChangeKind::Released as i32).await;
        assert!(
            change.reason.contains("admin `root`") && change.reason.contains("lab-a"),
            "{}",
            change.reason
        );
        assert!(a.rigs().await.unwrap().iter().all(|r| r.holder.is_empty()));
        // The observer reads everything shared, and the live view, but changes nothing.
        let obs = keyed(&server, &keys.observer, "watcher").await;
        assert!(obs.recording(&rec).await.is_ok());
        match obs.acquire("sim-0", 0).await {
            Err(Error::PermissionDenied { needed, held, message }) => {
                assert_eq!((needed.as_str(), held.as_str()), ("operator", "observer"), "{message}");
            }
            other => panic!("{other:?}"),
        }
    });
}

/// Every method of the descriptors whose request has a top-level string field `field`:
/// (path, server-streaming, the field's number).
fn methods_with_string_field(field: &str) -> Vec<(String, bool, u32)> {
    use prost_types::field_descriptor_proto::Type;
    let set = prost_types::FileDescriptorSet::decode(pamrc_proto::FILE_DESCRIPTOR_SET).unwrap();
    let message = |full: &str| {
        set.file.iter().find_map(|f| {
            f.message_type
                .iter()
                .find(|m| format!(".{}.{}", f.package(), m.name()) == full)
        })
    };
    let mut out = Vec::new();
    for f in &set.file {
        for s in &f.service {
            for m in &s.method {
                let input = message(m.input_type()).unwrap_or_else(|| panic!("{} is in the set", m.input_type()));
                if let Some(fd) = input
                    .field
                    .iter()
                    .find(|fd| fd.name() == field && fd.r#type() == Type::String)
                {
                    out.push((
                        format!("/{}.{}/{}", f.package(), s.name(), m.name()),
                        m.server_streaming(),
                        fd.number() as u32,
                    ));
                }
            }
        }
    }
    out
}

/// Calls `method` with a request whose only field `number` is the string `value`, with the
/// key `key`; the status it ends with: a unary call's, a stream's first error (or OK when
/// its first message arrives or it ends cleanly).
async fn call_with_id(channel: &Channel, key: &str, method: &str, streaming: bool, number: u32, value: &str) -> Status {
    let mut body = Vec::new();
    prost::encoding::string::encode(number, &value.to_string(), &mut body);
    let mut grpc = tonic::client::Grpc::new(channel.clone());
    grpc.ready().await.unwrap();
    let mut req = Request::new(body);
    req.metadata_mut()
        .insert("authorization", format!("Bearer {key}").parse().unwrap());
    req.set_timeout(ITEM);
    let path = PathAndQuery::from_str(method).unwrap();
    if streaming {
        match grpc.server_streaming(req, path, Raw).await {
            Err(st) => st,
            Ok(r) => match tokio::time::timeout(ITEM, r.into_inner().next()).await {
                Err(_) => panic!("{method}: no first message or status in {ITEM:?}"),
                Ok(Some(Err(st))) => st,
                Ok(Some(Ok(_)) | None) => Status::ok(""),
            },
        }
    } else {
        grpc.unary(req, path, Raw).await.err().unwrap_or_else(|| Status::ok(""))
    }
}

/// The dashboard's session cookie for `key` (`POST /api/login`).
fn login_cookie(addr: &str, key: &str) -> String {
    let (status, text) = http(
        addr,
        "POST",
        "/api/login",
        &[("Content-Type", "application/json")],
        &format!(r#"{{"api_key": "{key}"}}"#),
    );
    assert_eq!(status, 200, "{text}");
    let line = text
        .lines()
        .find(|l| l.to_ascii_lowercase().starts_with("set-cookie:"))
        .unwrap_or_else(|| panic!("no cookie in {text}"));
    line.split_once(':')
        .unwrap()
        .1
        .trim()
        .split(';')
        .next()
        .unwrap()
        .to_string()
}

/// Issue 24 item 4: to a caller who may not see a recording, *every* gRPC method that takes
/// a recording id (found in the descriptors, so a new one is walked too) and every dashboard
/// route with one answers exactly as for an id that does not exist: the same code and the
/// same words (with the id). A live recording (its session still writing it) and a
/// finished one; operator B and an observer; the owner's own calls succeed, so the walk is
/// not of a server that answers everyone NOT_FOUND.
#[test]
fn a_private_recording_is_answered_as_an_unknown_id_by_every_method_and_route() {
    let dir = tempfile::tempdir().unwrap();
    let (op_a, op_b, observer) = (
        add_key(dir.path(), "lab-a", "operator", &[]),
        add_key(dir.path(), "lab-b", "operator", &[]),
        add_key(dir.path(), "watcher", "observer", &[]),
    );
    let server = ServerProcess::start(&[
        "--sim",
        "1",
        "--data-dir",
        dir.path().to_str().unwrap(),
        "--http",
        "127.0.0.1:0",
    ]);
    let web = server.dashboard().expect("the dashboard's address");
    let methods = methods_with_string_field("recording_id");
    let names: Vec<&str> = methods.iter().map(|(m, _, _)| m.rsplit('/').next().unwrap()).collect();
    for expected in [
        "DescribeRecording",
        "ExportRecording",
        "DeleteRecording",
        "SetRecordingVisibility",
        "Bifurcation",
        "ComputeIpc",
    ] {
        assert!(names.contains(&expected), "{expected} takes a recording id: {names:?}");
    }
    rt().block_on(async {
        let a = keyed(&server, &op_a, "lab-a").await;
        // A recorded session of A's that ran 200 steps, and its recording's id.
        let recorded = || async {
            let s = a
                .create_session(SessionOptions::new(&["sim-0"]).record(true))
                .await
                .unwrap();
            s.run(vec![phase::washout(signal::sine(0.2, 0.3, 1.2), 200)], true)
                .await
                .unwrap();
            let id = s.refresh().await.unwrap().recording_id;
            (s, id)
        };
        // A finished recording (its session deleted) and a live one (its session idle, the
        // recording still open).
        let (done, finished) = recorded().await;
        done.delete().await.unwrap();
        let (_live, live_id) = recorded().await;
        let channel = Channel::from_shared(server.url()).unwrap().connect().await.unwrap();
        let mut walked = 0;
        for rec in [&finished, &live_id] {
            assert!(!rec.is_empty());
            // The owner sees it (the walk below is not of a server that hides everything).
            assert_eq!(a.recording(rec).await.unwrap().owner, "lab-a");
            let unknown: String = rec.chars().map(|c| if c.is_ascii_digit() { '9' } else { c }).collect();
            assert_ne!(&unknown, rec);
            for (who, key) in [("operator B", &op_b), ("observer", &observer)] {
                for (method, streaming, number) in &methods {
                    let theirs = call_with_id(&channel, key, method, *streaming, *number, rec).await;
                    let none = call_with_id(&channel, key, method, *streaming, *number, &unknown).await;
                    let what = format!(
                        "{method} as {who} on A's {rec}: {:?} {}",
                        theirs.code(),
                        theirs.message()
                    );
                    assert_ne!(theirs.code(), Code::Ok, "{what}");
                    assert_eq!(
                        theirs.code(),
                        none.code(),
                        "{what}; unknown id: {:?} {}",
                        none.code(),
                        none.message()
                    );
                    assert_eq!(
                        theirs.message().replace(rec.as_str(), "ID"),
                        none.message().replace(&unknown, "ID"),
                        "{what}"
                    );
                    if who == "operator B" && rec == &finished {
                        eprintln!(
                            "  {method}: {:?} {}",
                            theirs.code(),
                            theirs.message().replace(rec.as_str(), "ID")
                        );
                    }
                    walked += 1;
                }
                // The dashboard's routes of a recording.
                let cookie = login_cookie(&web, key);
                let listed = http(&web, "GET", "/api/recordings", &[("Cookie", &cookie)], "");
                assert_eq!(listed.0, 200, "{}", listed.1);
                assert!(
                    !listed.1.contains(rec.as_str()),
                    "{who} lists A's private {rec}: {}",
                    listed.1
                );
                for route in ["/api/recordings/ID/bifurcation", "/recordings/ID/download"] {
                    let get = |id: &str| {
                        let (status, text) = http(&web, "GET", &route.replace("ID", id), &[("Cookie", &cookie)], "");
                        let body = super::util::body_of(&text).replace(id, "ID");
                        (status, body)
                    };
                    let (theirs, none) = (get(rec), get(&unknown));
                    assert_eq!(theirs, none, "{route} as {who} on A's {rec}");
                    assert_eq!(theirs.0, 404, "{route} as {who}: {}", theirs.1);
                    walked += 1;
                }
            }
        }
        eprintln!("a private recording: {walked} calls and routes answered as an unknown id");
    });
}

#[test]
fn impersonation_through_any_header_gains_nothing() {
    let (_dir, keys, server) = keyed_server("1");
    rt().block_on(async {
        let a = keyed(&server, &keys.op_a, "lab-a").await;
        let s = a.create_session(SessionOptions::new(&["sim-0"])).await.unwrap();
        // B labels itself lab-a (and root): it is still lab-b.
        let b = keyed(&server, &keys.op_b, "lab-a").await;
        assert_eq!(b.who_am_i().await.unwrap().principal, "lab-b");
        denied("B as `lab-a`", b.session(s.id()).await.unwrap().stop().await);
        let channel = Channel::from_shared(server.url()).unwrap().connect().await.unwrap();
        let bearer_b = format!("Bearer {}", keys.op_b);
        let forged: [(&str, &str); 6] = [
            ("x-pamrc-client", "root"),
            ("x-pamrc-principal", "root"),
            ("x-remote-user", "root"),
            ("x-forwarded-user", "root"),
            ("x-pamrc-role", "admin"),
            ("user", "lab-a"),
        ];
        let mut headers = vec![("authorization", bearer_b.as_str())];
        headers.extend_from_slice(&forged);
        let st = call_raw(&channel, "/pamrc.v1.Admin/ListKeys", false, &headers).await;
        assert_eq!(st.code(), Code::PermissionDenied, "{st:?}");
        // Without a key, headers are nothing.
        let st = call_raw(&channel, "/pamrc.v1.Sessions/ListSessions", false, &forged).await;
        assert_eq!(st.code(), Code::Unauthenticated, "{st:?}");
        // A name where the key goes is no key.
        let st = call_raw(
            &channel,
            "/pamrc.v1.Sessions/ListSessions",
            false,
            &[("authorization", "Bearer lab-a")],
        )
        .await;
        assert_eq!(st.code(), Code::Unauthenticated, "{st:?}");
        s.delete().await.unwrap();
    });
}

/// Waits for `stream` to end; its status and how long after `since` it came.
async fn end_of<T>(stream: &mut tonic::Streaming<T>, since: Instant) -> (Status, Duration) {
    let st = tokio::time::timeout(ITEM, async {
        loop {
            match stream.next().await {
                Some(Ok(_)) => {}
                Some(Err(e)) => return e,
                None => panic!("the stream ended without a status"),
            }
        }
    })
    .await
    .expect("the stream ends");
    (st, since.elapsed())
}

#[test]
fn revoked_and_expiring_keys_end_open_streams_and_no_secret_is_stored() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path().to_str().unwrap().to_string();
    let admin_key = add_key(dir.path(), "root", "admin", &[]);
    let grpc_revoked = add_key(dir.path(), "viewer-1", "observer", &[]);
    let cli_revoked = add_key(dir.path(), "viewer-2", "observer", &[]);
    let expiring = add_key(dir.path(), "viewer-3", "observer", &["--expires-in", "3s"]);
    let server = ServerProcess::start(&["--sim", "1", "--data-dir", &d]);
    let all_keys = [&admin_key, &grpc_revoked, &cli_revoked, &expiring];
    rt().block_on(async {
        let admin = keyed(&server, &admin_key, "root").await;
        let v1 = keyed(&server, &grpc_revoked, "v").await;
        let v2 = keyed(&server, &cli_revoked, "v").await;
        let v3 = keyed(&server, &expiring, "v").await;
        let mut s1 = v1.watch_rigs().await.unwrap();
        let mut s2 = v2.stream_samples(&[]).await.unwrap();
        let mut s3 = v3.watch_rigs().await.unwrap();

        // Revoked over gRPC by an admin.
        let t = Instant::now();
        let revoked = admin.revoke_key("viewer-1").await.unwrap();
        assert_eq!(revoked.len(), 1);
        let (st, took) = end_of(&mut s1, t).await;
        assert_eq!(st.code(), Code::Unauthenticated, "{st:?}");
        assert!(st.message().contains("revoked"), "{st:?}");
        // How soon is a figure (printed; the design's bound is a second); that the open
        // stream ends, within the hang guard ITEM, and why, is the property.
        println!("stream of a key revoked over gRPC ended after {took:?}");
        assert_eq!(v1.rigs().await.unwrap_err().code(), Some(Code::Unauthenticated));

        // Revoked with the CLI beside the running server.
        let t = Instant::now();
        let out = run(&["keys", "revoke", "viewer-2", "--data-dir", &d]);
        assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
        let (st, took) = end_of(&mut s2, t).await;
        assert_eq!(st.code(), Code::Unauthenticated, "{st:?}");
        println!("stream of a key revoked by `pamrc keys revoke` ended {took:?} after the command started");

        // Expiring while the stream is open; then refused.
        let (st, took) = end_of(&mut s3, Instant::now()).await;
        assert_eq!(st.code(), Code::Unauthenticated, "{st:?}");
        assert!(st.message().contains("expired"), "{st:?}");
        println!("stream of a key expiring 3 s after its creation ended {took:?} after the revocations");
        match v3.rigs().await {
            Err(Error::Unauthenticated { message }) => assert!(message.contains("expired"), "{message}"),
            other => panic!("{other:?}"),
        }
        let listed = admin.keys().await.unwrap();
        assert_eq!(listed.len(), 4);
        assert!(listed.iter().find(|k| k.name == "root").unwrap().last_used_unix_s > 0);
    });
    // The secrets are nowhere in the data directory (database, WAL, anything) nor in
    // `keys list`.
    let list = run(&["keys", "list", "--data-dir", &d]);
    let listing = String::from_utf8_lossy(&list.stdout).to_string();
    assert!(
        listing.contains("viewer-3") && listing.contains("observer"),
        "{listing}"
    );
    for entry in walk(dir.path()) {
        let bytes = std::fs::read(&entry).unwrap();
        for key in all_keys {
            let secret = key.rsplit('_').next().unwrap().as_bytes();
            assert!(
                !bytes.windows(secret.len()).any(|w| w == secret),
                "a secret is in {}",
                entry.display()
            );
            assert!(!listing.contains(key.rsplit('_').next().unwrap()));
        }
    }
    assert!(dir.path().join("state.sqlite3").exists());
}

fn walk(dir: &Path) -> Vec<std::path::PathBuf> {
    let mut out = Vec::new();
    for e in std::fs::read_dir(dir).unwrap() {
        let p = e.unwrap().path();
        if p.is_dir() {
            out.extend(walk(&p));
        } else {
            out.push(p);
        }
    }
    out
}

#[test]
fn an_expired_key_is_refused_and_a_malformed_one_says_what_a_key_looks_like() {
    let dir = tempfile::tempdir().unwrap();
    let _admin = add_key(dir.path(), "root", "admin", &[]);
    let short = add_key(dir.path(), "brief", "operator", &["--expires-in", "1s"]);
    let server = ServerProcess::start(&["--sim", "1", "--data-dir", dir.path().to_str().unwrap()]);
    rt().block_on(async {
        // Past the key's one second of life (expiry is checked in whole seconds).
        tokio::time::sleep(Duration::from_millis(1100)).await;
        let e = Client::connect_with(ClientConfig::new(&server.url()).without_env().api_key(&short))
            .await
            .unwrap()
            .rigs()
            .await
            .unwrap_err();
        assert!(
            matches!(&e, Error::Unauthenticated { message } if message.contains("expired")),
            "{e}"
        );
        let e = Client::connect_with(ClientConfig::new(&server.url()).without_env().api_key("hunter2"))
            .await
            .unwrap()
            .rigs()
            .await
            .unwrap_err();
        assert!(
            e.to_string().contains("malformed") && e.to_string().contains("pamrc keys add"),
            "{e}"
        );
        let e = Client::connect_with(ClientConfig::new(&server.url()).without_env())
            .await
            .unwrap()
            .rigs()
            .await
            .unwrap_err();
        assert!(
            matches!(&e, Error::Unauthenticated { message } if message.contains("PAMRC_API_KEY")),
            "{e}"
        );
    });
}

#[test]
fn sigkill_keeps_keys_and_audit_rows_and_the_wal_reads_back() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path().to_str().unwrap().to_string();
    let admin_key = add_key(dir.path(), "root", "admin", &[]);
    let mut server = ServerProcess::start(&["--sim", "1", "--data-dir", &d]);
    let made = rt().block_on(async {
        let admin = keyed(&server, &admin_key, "root").await;
        let made = admin.create_key("lab-c", proto::Role::Operator, None).await.unwrap();
        let c = keyed(&server, &made.secret, "c").await;
        c.acquire("sim-0", 10_000).await.unwrap();
        for _ in 0..20 {
            c.step_rig("sim-0", 0.3, None).await.unwrap();
        }
        c.release("sim-0").await.unwrap();
        denied("C lists keys", c.keys().await);
        // The entries are written before ListAudit answers.
        let audit = admin.audit(proto::ListAuditRequest::default()).await.unwrap();
        assert!(
            audit
                .iter()
                .any(|e| e.method.ends_with("/CreateKey") && e.principal == "root"),
            "{audit:?}"
        );
        made
    });
    server.kill();
    assert!(dir.path().join("state.sqlite3-wal").exists(), "WAL mode");
    let server = ServerProcess::start(&["--sim", "1", "--data-dir", &d]);
    rt().block_on(async {
        let c = keyed(&server, &made.secret, "c").await;
        assert_eq!(
            c.who_am_i().await.unwrap().principal,
            "lab-c",
            "the key made over gRPC survived"
        );
        let admin = keyed(&server, &admin_key, "root").await;
        let rows = admin
            .audit(proto::ListAuditRequest {
                principal: "lab-c".into(),
                ..Default::default()
            })
            .await
            .unwrap();
        let step = rows
            .iter()
            .find(|e| e.method.ends_with("/StepRig"))
            .expect("StepRig audited");
        assert_eq!(
            (step.count, step.code, step.targets.as_slice()),
            (20, 0, ["sim-0".to_string()].as_slice())
        );
        assert!(rows.iter().any(|e| e.method.ends_with("/AcquireRig")));
        // Reads are not audited, refused mutations are.
        assert!(!rows.iter().any(|e| e.method.ends_with("/ListKeys")));
        let by_target = admin
            .audit(proto::ListAuditRequest {
                target: made.key.as_ref().unwrap().id.clone(),
                ..Default::default()
            })
            .await
            .unwrap();
        assert_eq!(by_target.len(), 1, "{by_target:?}");
    });
    drop(server);
    let store = pamrc_server::StateStore::open(dir.path()).unwrap();
    assert!(store.integrity_ok().unwrap());
    let out = run(&["audit", "--data-dir", &d, "--principal", "lab-c"]);
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success() && text.contains("/pamrc.v1.Rigs/StepRig") && text.contains("OK"),
        "{text}"
    );
}

#[test]
fn single_user_mode_and_the_refusal_to_expose_a_server_without_keys() {
    let server = ServerProcess::start(&["--sim", "1"]);
    rt().block_on(async {
        let c = Client::connect(&server.url(), "alice").await.unwrap();
        let me = c.who_am_i().await.unwrap();
        assert_eq!(
            (me.principal.as_str(), me.role, me.mode),
            ("alice", proto::Role::Admin as i32, proto::AuthMode::SingleUser as i32)
        );
        assert!(me.warning.is_empty());
    });
    let dir = tempfile::tempdir().unwrap();
    // Refused before any socket is opened on the address.
    let out = run(&[
        "serve",
        "--grpc",
        "0.0.0.0:0",
        "--data-dir",
        dir.path().to_str().unwrap(),
    ]);
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("pamrc keys add") && err.contains("--insecure-no-auth"),
        "{err}"
    );
}

/// A CA, and a certificate it signed for `127.0.0.1` / `localhost`: (ca, cert, key) PEM.
fn certs(client: bool) -> (String, String, String) {
    use rcgen::{BasicConstraints, CertificateParams, DnType, ExtendedKeyUsagePurpose, IsCa, Issuer, KeyPair};
    let ca_key = KeyPair::generate().unwrap();
    let mut ca = CertificateParams::new(Vec::<String>::new()).unwrap();
    ca.is_ca = IsCa::Ca(BasicConstraints::Unconstrained);
    ca.distinguished_name.push(DnType::CommonName, "pamrc test CA");
    let ca_cert = ca.self_signed(&ca_key).unwrap();
    let issuer = Issuer::new(ca, ca_key);
    let key = KeyPair::generate().unwrap();
    let mut p = CertificateParams::new(vec!["127.0.0.1".to_string(), "localhost".to_string()]).unwrap();
    p.distinguished_name
        .push(DnType::CommonName, if client { "lab client" } else { "pamrc server" });
    p.extended_key_usages.push(if client {
        ExtendedKeyUsagePurpose::ClientAuth
    } else {
        ExtendedKeyUsagePurpose::ServerAuth
    });
    let cert = p.signed_by(&key, &issuer).unwrap();
    (ca_cert.pem(), cert.pem(), key.serialize_pem())
}

#[test]
fn tls_and_mutual_tls_with_clear_failures() {
    let dir = tempfile::tempdir().unwrap();
    let write = |name: &str, text: &str| {
        let p = dir.path().join(name);
        std::fs::write(&p, text).unwrap();
        p.to_str().unwrap().to_string()
    };
    let (ca, cert, key) = certs(false);
    let (other_ca, _, _) = certs(false);
    let (client_ca, client_cert, client_key) = certs(true);
    let (cert_f, key_f, client_ca_f) = (
        write("srv.pem", &cert),
        write("srv.key", &key),
        write("cca.pem", &client_ca),
    );
    let tls = ServerProcess::start(&["--sim", "1", "--tls-cert", &cert_f, "--tls-key", &key_f]);
    let addr = tls.url().trim_start_matches("http://").to_string();
    rt().block_on(async {
        let c = Client::connect_with(
            ClientConfig::new(&format!("https://{addr}"))
                .without_env()
                .ca_pem(ca.clone().into_bytes()),
        )
        .await
        .unwrap();
        assert!(c.who_am_i().await.unwrap().tls);
        assert_eq!(c.rigs().await.unwrap().len(), 1);
        let e = Client::connect_with(ClientConfig::new(&format!("http://{addr}")).without_env())
            .await
            .unwrap_err();
        assert!(
            e.to_string().contains("speaks TLS") || e.to_string().contains("requires TLS"),
            "plaintext to TLS: {e}"
        );
        let e = Client::connect_with(
            ClientConfig::new(&format!("https://{addr}"))
                .without_env()
                .ca_pem(other_ca.clone().into_bytes()),
        )
        .await
        .unwrap_err();
        assert!(
            matches!(e, Error::Tls { .. }) && e.to_string().contains("not signed by the CA"),
            "wrong CA: {e}"
        );
    });
    drop(tls);
    let mtls = ServerProcess::start(&[
        "--sim",
        "1",
        "--tls-cert",
        &cert_f,
        "--tls-key",
        &key_f,
        "--tls-client-ca",
        &client_ca_f,
    ]);
    let addr = mtls.url().trim_start_matches("http://").to_string();
    rt().block_on(async {
        let e = Client::connect_with(
            ClientConfig::new(&format!("https://{addr}"))
                .without_env()
                .ca_pem(ca.clone().into_bytes()),
        )
        .await
        .unwrap_err();
        assert!(
            e.to_string().contains("client certificate"),
            "mTLS without a certificate: {e}"
        );
        let c = Client::connect_with(
            ClientConfig::new(&format!("https://{addr}"))
                .without_env()
                .ca_pem(ca.clone().into_bytes())
                .identity_pem(client_cert.into_bytes(), client_key.into_bytes()),
        )
        .await
        .unwrap();
        assert!(c.who_am_i().await.unwrap().tls);
    });
}

#[test]
fn the_cli_server_runs_send_the_key_from_the_flag_or_the_environment() {
    let dir = tempfile::tempdir().unwrap();
    let observer = add_key(dir.path(), "watcher", "observer", &[]);
    let server = ServerProcess::start(&["--sim", "1", "--data-dir", dir.path().to_str().unwrap()]);
    let out_dir = dir.path().join("out");
    let experiment = |extra: &[&str], env_key: Option<&str>| {
        let mut cmd = super::util::pamrc();
        cmd.args(["experiment", "bifurcation-closed-a", "--server", &server.url(), "--out"])
            .arg(&out_dir)
            .args(extra)
            .env_remove("PAMRC_API_KEY");
        if let Some(k) = env_key {
            cmd.env("PAMRC_API_KEY", k);
        }
        let out = cmd.output().unwrap();
        assert!(!out.status.success());
        String::from_utf8_lossy(&out.stderr).to_string()
    };
    // No key: told how to get one. An observer's key, by flag or by variable: it reaches
    // the server, which refuses the protocol for the role and names both roles.
    let none = experiment(&[], None);
    assert!(none.contains("pamrc keys add"), "{none}");
    for err in [
        experiment(&["--api-key", &observer], None),
        experiment(&[], Some(&observer)),
    ] {
        assert!(
            err.contains("needs role operator") && err.contains("holds role observer"),
            "{err}"
        );
    }
}
