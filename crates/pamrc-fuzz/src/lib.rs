//! The bodies of pamrc's fuzz targets, one function per target. The cargo-fuzz targets of
//! `fuzz/` (a workspace of its own, instrumented; `scripts/fuzz.sh` runs them) call them, and
//! this crate's tests, an ordinary `cargo test` of the main workspace, replay every input
//! committed under `fuzz/corpus/<target>/` and `fuzz/regressions/<target>/` through the very
//! same functions. Each one states what must hold for any bytes:
//!
//! - [`grpc_requests`]: every request message of the gRPC API, decoded, admitted
//!   (`pamrc_server::inputs`) and converted/validated the way its handler does (the
//!   cheap computations it admits are run, under small limits): no panic, and every refusal
//!   is a status whose message is bounded.
//! - [`rig_payloads`]: a sequence of rig-protocol payloads (commands, lease and reset
//!   requests, step boundaries, info and samples) through `pamrc_rig::core` and
//!   `pamrc_rig::wire`: no panic, and no step ever applies a pressure or load outside the
//!   rig's limits, or steps in lockstep without the current lease.
//! - [`params_json`]: twin parameters from JSON; accepted ones build a twin that steps.
//! - [`npy_input`]: the `.npy` reader of `pamrc ipc` (the binary's own `src/cli/npy.rs`).
//! - [`protocol_json`]: the JSON documents of a protocol that the server and the core
//!   accept: a drive signal (`Signal`), IPC parameters (`IpcParams`), a readout document.

use std::sync::OnceLock;
use std::time::{Duration, Instant};

use pamrc_core::cancel::Cancel;
use pamrc_core::pam::{PamParams, PamTwin};
use pamrc_core::reservoir::Signal;
use pamrc_core::rig::{Rig, RigInfo, StepCommand};
use pamrc_proto::v1;
use pamrc_rig::core::{RigCore, SafetyConfig};
use pamrc_rig::TimingMode;
use pamrc_server::inputs::{Admit, RecordingStore, SessionRequest};
use pamrc_server::{ApiError, ApiResult, Limits, MAX_STATUS_MESSAGE_BYTES};
use prost::Message;

#[path = "../../../src/cli/npy.rs"]
#[allow(dead_code, reason = "the binary's module, built here for its reader")]
mod npy;

/// Limits small enough that whatever they admit runs in milliseconds.
fn small_limits() -> &'static Limits {
    static L: OnceLock<Limits> = OnceLock::new();
    L.get_or_init(|| Limits {
        max_phase_steps: 2_000,
        max_request_steps: 4_000,
        max_signal_values: 20_000,
        max_signal_work: 200_000,
        max_ipc_work: 2_000_000,
        max_ipc_surrogates: 20,
        max_upload_values: 4_000,
        max_analysis_rows: 1_000,
        max_analysis_values: 1_000,
        ..Limits::default()
    })
}

/// An empty recording store in a temporary directory (kept for the process).
fn store() -> &'static RecordingStore {
    static S: OnceLock<(tempfile::TempDir, RecordingStore)> = OnceLock::new();
    &S.get_or_init(|| {
        let dir = tempfile::tempdir().expect("a temporary directory");
        let store = RecordingStore::open(dir.path()).expect("an empty store opens");
        (dir, store)
    })
    .1
}

/// The rigs a converted phase is checked against: one twin, and two.
fn rig_infos() -> &'static [Vec<RigInfo>; 2] {
    static R: OnceLock<[Vec<RigInfo>; 2]> = OnceLock::new();
    R.get_or_init(|| {
        let one = PamTwin::with_defaults(0).info().clone();
        let mut two = one.clone();
        two.id = "sim-1".into();
        [vec![one.clone()], vec![one, two]]
    })
}

/// A refusal must be a status with a bounded message.
fn refused(e: ApiError) {
    let s: tonic::Status = e.into();
    assert!(
        s.message().len() <= MAX_STATUS_MESSAGE_BYTES,
        "status message of {} bytes",
        s.message().len()
    );
}

fn decoded<M: Message + Default>(bytes: &[u8], f: impl FnOnce(&M) -> ApiResult<()>) {
    // Bytes that are no message are refused by tonic's decoder (a status) before any
    // handler runs; the rest goes through admission and conversion.
    if let Ok(m) = M::decode(bytes) {
        if let Err(e) = f(&m) {
            refused(e);
        }
    }
}

/// What the handler of each phase list does after admission: convert every phase for a
/// session on one or two twins.
fn phases(phases: &[v1::Phase], l: &Limits) -> ApiResult<()> {
    pamrc_server::inputs::phases(phases, l)?;
    for rigs in rig_infos() {
        for (i, p) in phases.iter().enumerate() {
            if let Err(e) = pamrc_server::inputs::phase(p, i, rigs) {
                refused(e);
            }
        }
    }
    Ok(())
}

/// Fuzz target `grpc_requests`: the first byte picks the request type.
pub fn grpc_requests(data: &[u8]) {
    let Some((&which, bytes)) = data.split_first() else {
        return;
    };
    let l = small_limits();
    match which % 36 {
        0 => decoded::<v1::CreateSessionRequest>(bytes, |r| {
            r.admit(l)?;
            SessionRequest::from_proto(r).map(|_| ())
        }),
        1 => decoded::<v1::RunRequest>(bytes, |r| {
            r.admit(l)?;
            phases(&r.phases, l)
        }),
        2 => decoded::<v1::RunProtocolRequest>(bytes, |r| {
            r.admit(l)?;
            if let Some(s) = &r.session {
                SessionRequest::from_proto(s)?;
            }
            phases(&r.phases, l)
        }),
        3 => decoded::<v1::IpcRequest>(bytes, |r| {
            r.admit(l)?;
            pamrc_server::inputs::ipc_bounded(store(), l, r, &Cancel::never()).map(|_| ())
        }),
        4 => decoded::<v1::BifurcationRequest>(bytes, |r| {
            r.admit(l)?;
            pamrc_server::inputs::bifurcation_bounded(store(), l, r, &Cancel::never()).map(|_| ())
        }),
        5 => decoded::<v1::PutReadoutRequest>(bytes, |r| {
            r.admit(l)?;
            let sensors: Vec<String> = ["pressure", "length", "load", "resistance"].map(String::from).into();
            pamrc_server::inputs::readout_from_json(&r.json, &sensors).map(|_| ())
        }),
        6 => decoded::<v1::SetSessionLoadRequest>(bytes, |r| {
            r.admit(l)?;
            match &r.load {
                Some(v1::set_session_load_request::Load::Schedule(s)) => {
                    pamrc_server::inputs::load_schedule(s, [0.0, 400.0]).map(|_| ())
                }
                _ => Ok(()),
            }
        }),
        7 => decoded::<v1::ResetRigRequest>(bytes, |r| r.admit(l)),
        8 => decoded::<v1::StepRigRequest>(bytes, |r| r.admit(l)),
        9 => decoded::<v1::StreamSamplesRequest>(bytes, |r| r.admit(l)),
        10 => decoded::<v1::TrainRequest>(bytes, |r| {
            r.admit(l)?;
            r.ridge
                .as_ref()
                .map(|x| pamrc_server::inputs::ridge(Some(x)))
                .transpose()
                .map(|_| ())
        }),
        11 => decoded::<v1::GetSessionRequest>(bytes, |r| r.admit(l)),
        12 => decoded::<v1::SetModeRequest>(bytes, |r| r.admit(l)),
        13 => decoded::<v1::StreamStepsRequest>(bytes, |r| r.admit(l)),
        14 => decoded::<v1::StopSessionRequest>(bytes, |r| r.admit(l)),
        15 => decoded::<v1::DeleteSessionRequest>(bytes, |r| r.admit(l)),
        16 => decoded::<v1::GetReadoutRequest>(bytes, |r| r.admit(l)),
        17 => decoded::<v1::DescribeRecordingRequest>(bytes, |r| {
            r.admit(l)?;
            store().describe(&r.recording_id).map(|_| ())
        }),
        18 => decoded::<v1::ExportRecordingRequest>(bytes, |r| {
            r.admit(l)?;
            store().export_to_file(&r.recording_id, &Cancel::never()).map(|_| ())
        }),
        19 => decoded::<v1::DeleteRecordingRequest>(bytes, |r| {
            r.admit(l)?;
            store().delete(&r.recording_id, "fuzz", false)
        }),
        20 => decoded::<v1::SetLoadRequest>(bytes, |r| r.admit(l)),
        21 => decoded::<v1::AcquireRigRequest>(bytes, |r| r.admit(l)),
        22 => decoded::<v1::RenewRigRequest>(bytes, |r| r.admit(l)),
        23 => decoded::<v1::ReleaseRigRequest>(bytes, |r| r.admit(l)),
        24 => decoded::<v1::ListRigsRequest>(bytes, |r| r.admit(l)),
        25 => decoded::<v1::ListSessionsRequest>(bytes, |r| r.admit(l)),
        // The experiment queue (issue 13): a submitted protocol is admitted as the same
        // RunProtocol would be, and its phases converted as its runner does.
        26 => decoded::<v1::SubmitRequest>(bytes, |r| {
            r.admit(l)?;
            if let Some(p) = &r.protocol {
                if let Some(s) = &p.session {
                    SessionRequest::from_proto(s)?;
                }
                phases(&p.phases, l)?;
            }
            Ok(())
        }),
        27 => decoded::<v1::ListQueueRequest>(bytes, |r| r.admit(l)),
        28 => decoded::<v1::GetQueueItemRequest>(bytes, |r| r.admit(l)),
        29 => decoded::<v1::CancelQueueItemRequest>(bytes, |r| r.admit(l)),
        30 => decoded::<v1::MoveQueueItemRequest>(bytes, |r| r.admit(l)),
        31 => decoded::<v1::PauseQueueRequest>(bytes, |r| r.admit(l)),
        32 => decoded::<v1::ResumeQueueRequest>(bytes, |r| r.admit(l)),
        33 => decoded::<v1::WatchQueueRequest>(bytes, |r| r.admit(l)),
        34 => decoded::<v1::WatchSessionsRequest>(bytes, |r| r.admit(l)),
        _ => decoded::<v1::ListRecordingsRequest>(bytes, |r| r.admit(l)),
    }
}

/// Fuzz target `rig_payloads`: `[op, len, payload..]` records applied in order to one
/// lockstep and one realtime rig core.
pub fn rig_payloads(data: &[u8]) {
    let safety = SafetyConfig {
        safe_pressure_mpa: Some(0.05),
        watchdog_steps: 3,
    };
    let make = |timing| {
        RigCore::new(Box::new(PamTwin::with_defaults(1)), timing, safety, true).expect("the default twin serves")
    };
    let mut cores = [make(TimingMode::Lockstep), make(TimingMode::Realtime)];
    let t0 = Instant::now();
    let mut now = t0;
    let mut leases = [0u64; 2];
    let mut rest = data;
    while let [op, len, tail @ ..] = rest {
        let n = (*len as usize).min(tail.len());
        let (payload, next) = tail.split_at(n);
        rest = next;
        for (k, core) in cores.iter_mut().enumerate() {
            let limits = core.info().clone();
            match op % 8 {
                0 => {
                    if let Ok(mut cmd) = v1::Command::decode(payload) {
                        // Lease id 1 stands for "the lease this fuzzer holds", so leased
                        // commands are reached too.
                        if cmd.lease_id == 1 {
                            cmd.lease_id = leases[k];
                        }
                        let leased = cmd.lease_id != 0 && cmd.lease_id == leases[k];
                        let before = core.next_seq();
                        let out = core.on_command(&cmd, now);
                        if let Some(s) = &out.samples {
                            check_step(s, &limits);
                            if limits.timing == TimingMode::Lockstep {
                                assert!(leased, "a lockstep step without the current lease");
                                assert_eq!(s.seq, before, "lockstep steps the next seq only");
                            }
                        }
                    }
                }
                1 => {
                    if let Ok(req) = v1::LeaseRequest::decode(payload) {
                        let (reply, _) = core.on_lease(&req, now);
                        if reply.granted && reply.lease_id != 0 {
                            leases[k] = reply.lease_id;
                        }
                    }
                }
                2 => {
                    if let Ok(mut req) = v1::ResetRequest::decode(payload) {
                        if req.lease_id == 1 {
                            req.lease_id = leases[k];
                        }
                        // A reset's cost is bounded by the twin's own limits (sub-steps per
                        // step, settling); keep fuzzing fast by skipping long taus.
                        if req.tau_s.is_none_or(|t| t <= 1.0) {
                            core.on_reset(&req, now);
                        }
                    }
                }
                3 => {
                    let out = core.on_boundary(now);
                    if let Some(s) = &out.samples {
                        check_step(s, &limits);
                    }
                }
                4 => {
                    let ms = payload.first().copied().unwrap_or(1);
                    now += Duration::from_millis(u64::from(ms) * 10);
                    core.tick(now);
                }
                5 => {
                    if let Ok(info) = v1::RigInfo::decode(payload) {
                        if let Ok(d) = pamrc_rig::wire::RigDescriptor::try_from(info) {
                            assert!(d.info.tau_s > 0.0 && d.info.subsamples > 0);
                            let [lo, hi] = d.info.pressure_limits_mpa;
                            assert!(lo < hi && (lo..=hi).contains(&d.safe_pressure_mpa));
                        }
                    }
                }
                6 => {
                    if let Ok(s) = v1::StepSamples::decode(payload) {
                        let _ = pamrc_rig::wire::samples_from_proto(s);
                    }
                }
                _ => {
                    let _ = core.heartbeat(now);
                    let _ = core.info_message(now);
                }
            }
        }
    }
}

/// A step the rig took: finite readings of the declared shape, the pressure within its
/// limits, the load within its limits.
fn check_step(s: &v1::StepSamples, info: &RigInfo) {
    let [u_min, u_max] = info.pressure_limits_mpa;
    assert!(
        s.applied_pressure_mpa.is_finite() && (u_min..=u_max).contains(&s.applied_pressure_mpa),
        "applied {} MPa outside [{u_min}, {u_max}]",
        s.applied_pressure_mpa
    );
    let [f_min, f_max] = info.load_limits_n;
    assert!(
        s.load_n.is_finite() && (f_min..=f_max).contains(&s.load_n),
        "load {} N outside [{f_min}, {f_max}]",
        s.load_n
    );
    assert_eq!(s.values.len(), s.sensors as usize * s.subsamples as usize);
}

/// Fuzz target `params_json`.
pub fn params_json(data: &[u8]) {
    let Ok(text) = std::str::from_utf8(data) else { return };
    if let Ok(p) = PamParams::from_json_str(text) {
        // Accepted parameters are bounded (sub-steps per step, settling); skip the long ones
        // to keep the fuzzer fast, the bound itself is unit-tested.
        if p.tau_s / p.dt_s > 20_000.0 || p.settle_s / p.dt_s > 100_000.0 {
            return;
        }
        let mut twin = PamTwin::new("fuzz", p, 1).expect("checked parameters build a twin");
        let info = twin.info().clone();
        for u in [0.0, 0.3, 1e9, f64::NAN] {
            if let Ok(s) = twin.step(&StepCommand::pressure(u)) {
                let [lo, hi] = info.pressure_limits_mpa;
                assert!((lo..=hi).contains(&s.applied_pressure_mpa));
            }
        }
    }
}

/// Fuzz target `npy_input`.
pub fn npy_input(data: &[u8]) {
    if let Ok(a) = npy::read(std::io::Cursor::new(data), data.len() as u64, "fuzz.npy") {
        let n: usize = a.shape.iter().product();
        assert_eq!(a.data.len(), n);
    }
}

/// Fuzz target `protocol_json`: the first byte picks the document.
pub fn protocol_json(data: &[u8]) {
    let Some((&which, bytes)) = data.split_first() else {
        return;
    };
    match which % 4 {
        0 => {
            if let Ok(sig) = serde_json::from_slice::<Signal>(bytes) {
                if sig.check().is_ok() && sig.work(200) <= 1_000_000 {
                    if let Ok(s) = sig.generate(200, 0.1, 7) {
                        assert_eq!(s.pressure_mpa.len(), 200);
                    }
                }
            }
        }
        1 => {
            if let Ok(p) = serde_json::from_slice::<pamrc_core::ipc::IpcParams>(bytes) {
                // Checked parameters have a finite count; the cost model never overflows.
                if p.check().is_ok() {
                    let _ = p.work(usize::MAX, usize::MAX);
                    assert!(p.basis_count() <= pamrc_core::ipc::MAX_BASES);
                }
            }
        }
        // A protocol file of `pamrc queue submit` (the proto3 JSON mapping): parsed or a
        // one-line error naming the field, then admitted as the queue's Submit admits it.
        3 => {
            let Ok(text) = std::str::from_utf8(bytes) else { return };
            match pamrc_client::protocol::from_json(text, "fuzz.json") {
                Ok(p) => {
                    let r = v1::SubmitRequest {
                        protocol: Some(p),
                        ..Default::default()
                    };
                    if let Err(e) = r.admit(small_limits()) {
                        refused(e);
                    }
                }
                Err(e) => assert!(!e.to_string().contains('\n'), "a protocol error is one line: {e}"),
            }
        }
        _ => {
            let Ok(text) = std::str::from_utf8(bytes) else { return };
            let sensors: Vec<String> = ["pressure", "length", "load", "resistance"].map(String::from).into();
            if let Err(e) = pamrc_server::inputs::readout_from_json(text, &sensors) {
                refused(e);
            }
        }
    }
}

/// The body of a fuzz target: any bytes in, a panic on a broken property.
pub type Body = fn(&[u8]);

/// The fuzz targets by name (the directory names under `fuzz/corpus/` and `fuzz/regressions/`,
/// and the binaries of `fuzz/fuzz_targets/`), with their bodies.
pub const TARGETS: [(&str, Body); 5] = [
    ("grpc_requests", grpc_requests),
    ("rig_payloads", rig_payloads),
    ("params_json", params_json),
    ("npy_input", npy_input),
    ("protocol_json", protocol_json),
];

#[cfg(test)]
mod tests {
    //! Every committed input of every target, the corpus (`fuzz/corpus/<target>/`: what the
    //! fuzzer explored, minimized) and the regressions (`fuzz/regressions/<target>/`: crashes
    //! it found, fixed since), replays through the target's body without a panic. A test per
    //! target, so a failure names it; the file that failed is named in the panic.
    #![allow(clippy::unwrap_used, clippy::expect_used)]

    use std::path::{Path, PathBuf};

    fn fuzz_dir() -> PathBuf {
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../../fuzz")
    }

    /// The files under `fuzz/KIND/TARGET/`, sorted (none if it does not exist).
    fn inputs(kind: &str, target: &str) -> Vec<PathBuf> {
        let dir = fuzz_dir().join(kind).join(target);
        let mut files: Vec<PathBuf> = match std::fs::read_dir(&dir) {
            Ok(entries) => entries.map(|e| e.unwrap().path()).filter(|p| p.is_file()).collect(),
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => Vec::new(),
            Err(e) => panic!("{}: {e}", dir.display()),
        };
        files.sort();
        files
    }

    fn replay(target: &str) {
        let (_, body) = super::TARGETS.iter().find(|(n, _)| *n == target).unwrap();
        let corpus = inputs("corpus", target);
        let regressions = inputs("regressions", target);
        // A target whose corpus went missing would replay nothing and pass: each has one.
        assert!(
            !corpus.is_empty(),
            "fuzz/corpus/{target}/ holds no input (scripts/fuzz.sh {target} makes one)"
        );
        for file in corpus.iter().chain(&regressions) {
            let data = std::fs::read(file).unwrap();
            let ok = std::panic::catch_unwind(|| body(&data));
            assert!(ok.is_ok(), "{target} panicked on {}", file.display());
        }
        println!(
            "{target}: {} corpus and {} regression inputs replayed",
            corpus.len(),
            regressions.len()
        );
    }

    #[test]
    fn grpc_requests_replays_its_corpus_and_regressions() {
        replay("grpc_requests");
    }

    #[test]
    fn rig_payloads_replays_its_corpus_and_regressions() {
        replay("rig_payloads");
    }

    #[test]
    fn params_json_replays_its_corpus_and_regressions() {
        replay("params_json");
    }

    #[test]
    fn npy_input_replays_its_corpus_and_regressions() {
        replay("npy_input");
    }

    #[test]
    fn protocol_json_replays_its_corpus_and_regressions() {
        replay("protocol_json");
    }

    /// Every directory of inputs belongs to a target of [`super::TARGETS`] and of
    /// `fuzz/Cargo.toml` (a misspelt one would never be replayed).
    #[test]
    fn every_input_directory_and_fuzz_binary_is_a_known_target() {
        let known: Vec<&str> = super::TARGETS.iter().map(|(n, _)| *n).collect();
        for kind in ["corpus", "regressions"] {
            let Ok(entries) = std::fs::read_dir(fuzz_dir().join(kind)) else {
                continue;
            };
            for e in entries {
                let name = e.unwrap().file_name().into_string().unwrap();
                assert!(
                    known.contains(&name.as_str()),
                    "fuzz/{kind}/{name} is no target: {known:?}"
                );
            }
        }
        let manifest = std::fs::read_to_string(fuzz_dir().join("Cargo.toml")).unwrap();
        for name in &known {
            assert!(
                manifest.contains(&format!("name = \"{name}\"")),
                "fuzz/Cargo.toml has no binary {name}"
            );
            let body = std::fs::read_to_string(fuzz_dir().join("fuzz_targets").join(format!("{name}.rs"))).unwrap();
            assert!(
                body.contains(&format!("pamrc_fuzz::{name}(")),
                "fuzz/fuzz_targets/{name}.rs does not call pamrc_fuzz::{name}"
            );
        }
    }
}
