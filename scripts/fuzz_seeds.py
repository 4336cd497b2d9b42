#!/usr/bin/env python3
"""Writes the seed inputs of the fuzz targets (fuzz/corpus/<target>/seed-*): one well-formed
input per message kind or document, so that every target's replay in the test command
(crates/pamrc-fuzz) has inputs before any fuzzing ran, and libFuzzer starts from valid shapes.
scripts/fuzz.sh adds what it finds beside them. Run from the repository root, with the
Python client installed (its generated protobuf modules):

    python3 scripts/fuzz_seeds.py
"""
import json
from pathlib import Path

from google.protobuf import json_format

from pamrc.v1 import queue_pb2 as q, rig_pb2 as r, service_pb2 as s

CORPUS = Path("fuzz/corpus")


def write(target: str, name: str, data: bytes) -> None:
    d = CORPUS / target
    d.mkdir(parents=True, exist_ok=True)
    (d / f"seed-{name}").write_bytes(data)


def tiny() -> q.Protocol:
    return json_format.Parse(Path("examples/protocols/tiny.json").read_text(), q.Protocol())


def filled(cls):
    """A message of `cls` with its scalar fields set to plausible values (ids, names, small
    numbers), its phases and protocol from the tiny protocol."""
    m = cls()
    for f in cls.DESCRIPTOR.fields:
        repeated = f.is_repeated if hasattr(f, "is_repeated") else f.label == f.LABEL_REPEATED
        if f.message_type is not None:
            if f.message_type.name == "Phase" and repeated:
                m.phases.extend(tiny().phases)
            elif f.message_type.name == "CreateSessionRequest":
                getattr(m, f.name).CopyFrom(filled(s.CreateSessionRequest))
            elif f.message_type.name == "Protocol":
                getattr(m, f.name).CopyFrom(tiny())
            continue
        if f.type == f.TYPE_STRING:
            value = "sim-0" if "rig" in f.name else "s1-1" if "recording" in f.name else "s1"
            if repeated:
                getattr(m, f.name).append(value)
            else:
                setattr(m, f.name, value)
        elif f.type in (f.TYPE_DOUBLE, f.TYPE_FLOAT) and not repeated:
            setattr(m, f.name, 0.1 if "tau" in f.name else 100.0 if "load" in f.name else 0.3)
        elif f.type in (f.TYPE_UINT64, f.TYPE_UINT32, f.TYPE_INT64, f.TYPE_INT32) and not repeated:
            setattr(m, f.name, 7)
        elif f.type == f.TYPE_BOOL and not repeated:
            setattr(m, f.name, True)
        elif f.type == f.TYPE_ENUM and not repeated and len(f.enum_type.values) > 1:
            setattr(m, f.name, f.enum_type.values[1].number)
    return m


REQUESTS = [
    "CreateSessionRequest", "RunRequest", "RunProtocolRequest", "IpcRequest", "BifurcationRequest",
    "PutReadoutRequest", "SetSessionLoadRequest", "ResetRigRequest", "StepRigRequest",
    "StreamSamplesRequest", "TrainRequest", "GetSessionRequest", "SetModeRequest",
    "StreamStepsRequest", "StopSessionRequest", "DeleteSessionRequest", "GetReadoutRequest",
    "DescribeRecordingRequest", "ExportRecordingRequest", "DeleteRecordingRequest",
    "SetLoadRequest", "AcquireRigRequest", "RenewRigRequest", "ReleaseRigRequest",
    "ListRigsRequest", "ListSessionsRequest", "SubmitRequest", "ListQueueRequest",
    "GetQueueItemRequest", "CancelQueueItemRequest", "MoveQueueItemRequest",
    "PauseQueueRequest", "ResumeQueueRequest", "WatchQueueRequest", "WatchSessionsRequest",
]


def grpc_requests() -> None:
    """The first byte picks the message (crates/pamrc-fuzz: grpc_requests), in this order."""
    for i, name in enumerate(REQUESTS):
        cls = getattr(s, name, None) or getattr(q, name)
        write("grpc_requests", f"{i:02}-{name}", bytes([i]) + filled(cls).SerializeToString())
        write("grpc_requests", f"{i:02}-{name}-empty", bytes([i]))
    write("grpc_requests", "35-other", bytes([35]))


def rig_payloads() -> None:
    """Operations of two bytes (op, length) and a payload (crates/pamrc-fuzz: rig_payloads)."""
    def op(code: int, payload: bytes) -> bytes:
        assert len(payload) < 256
        return bytes([code, len(payload)]) + payload

    lease = filled(r.LeaseRequest).SerializeToString()
    cmd = r.Command(seq=0, lease_id=1, pressure_mpa=0.3, load_n=100.0).SerializeToString()
    reset = r.ResetRequest(lease_id=1, seed=7, tau_s=0.1, load_n=100.0).SerializeToString()
    seq = op(1, lease) + op(2, reset) + op(0, cmd) + op(3, b"") + op(4, b"\x0a") + op(7, b"")
    write("rig_payloads", "lease-reset-step", seq)
    write("rig_payloads", "info", op(5, filled(r.RigInfo).SerializeToString()))
    samples = r.StepSamples(seq=1, sensors=1, subsamples=1, values=[0.1], applied_pressure_mpa=0.3, load_n=100.0)
    write("rig_payloads", "samples", op(6, samples.SerializeToString()))


def params_json() -> None:
    write("params_json", "empty-object", b"{}")
    write("params_json", "tau", json.dumps({"tau_s": 0.1}).encode())
    write("params_json", "not-a-number", b'{"tau_s": "fast"}')


def protocol_json() -> None:
    sig = json_format.MessageToJson(tiny().phases[0].signals[0])
    write("protocol_json", "signal-sine-proto-json", b"\x00" + sig.encode())
    write("protocol_json", "signal-sine", b"\x00" + json.dumps({"kind": "sine", "offset_mpa": 0.3, "amplitude_mpa": 0.2, "period_s": 1.2}).encode())
    write("protocol_json", "ipc-params", b"\x01" + b"{}")
    for p in sorted(Path("examples/protocols").glob("*.json")):
        write("protocol_json", f"protocol-{p.stem}", b"\x03" + p.read_bytes())
    write("protocol_json", "readout", b"\x02" + b'{"sensors": ["pressure"], "weights": [[1.0]], "bias": [0.0]}')


if __name__ == "__main__":
    grpc_requests()
    rig_payloads()
    params_json()
    protocol_json()
    print("seeds written:", {d.name: len(list(d.iterdir())) for d in sorted(CORPUS.iterdir())})
