"""Every RPC of the eight pamrc services is reachable from the high-level API.

1. The table ``pamrc.api.RPC_API`` lists every method of the protobuf descriptors (and no
   other), and every callable it names exists, is public and documented, and names its RPC
   in its docstring or delegates to one that does.
2. Against the real server, a scenario calls one named callable per RPC and checks, with
   the client's own count of the RPCs it sent, that this call sent that RPC.
"""

from __future__ import annotations

import inspect
from datetime import datetime, timedelta, timezone

import numpy as np
import pytest
from util import LONG_PHASE_STEPS, STREAM_IDLE_S

import pamrc
from pamrc.api import RPC_API, SERVICES, service_methods

HEALTH = "/grpc.health.v1.Health/Check"
TINY = __import__("pathlib").Path(__file__).resolve().parents[3] / "examples" / "protocols" / "tiny.json"
#: Sent by tests/test_access.py against a server with keys: creating a key here would end
#: the shared server's single-user mode for every later test.
KEYED_ONLY = {"/pamrc.v1.Admin/CreateKey", "/pamrc.v1.Admin/RevokeKey"}
DECIDE = "/pamrc.v1.Bookings/DecideBooking"


def resolve(name: str):
    cls_name, attr = name.split(".")
    cls = getattr(pamrc, cls_name)
    return getattr(cls, attr)


def test_descriptors_have_the_eight_services():
    from pamrc.api import ADMIN_SERVICES, BOOKINGS_SERVICES, QUEUE_SERVICES
    from pamrc.v1 import admin_pb2, bookings_pb2, queue_pb2, service_pb2

    assert sorted(s.full_name for s in service_pb2.DESCRIPTOR.services_by_name.values()) == sorted(SERVICES)
    assert sorted(s.full_name for s in admin_pb2.DESCRIPTOR.services_by_name.values()) == sorted(ADMIN_SERVICES)
    assert sorted(s.full_name for s in queue_pb2.DESCRIPTOR.services_by_name.values()) == sorted(QUEUE_SERVICES)
    assert sorted(s.full_name for s in bookings_pb2.DESCRIPTOR.services_by_name.values()) == sorted(BOOKINGS_SERVICES)
    assert len(service_methods()) == 9 + 12 + 3 + 2 + 5 + 5 + 8 + 4


def test_the_table_lists_exactly_the_rpcs_of_the_descriptors():
    assert set(RPC_API) - {HEALTH} == set(service_methods())


def test_every_named_callable_exists_is_documented_and_names_its_rpc():
    for rpc, names in RPC_API.items():
        short = ".".join(rpc.strip("/").split("/")[0].split(".")[-1:] + rpc.split("/")[-1:])  # e.g. Rigs.ListRigs
        mentioned = False
        for name in names:
            fn = resolve(name)
            assert callable(fn) and not name.split(".")[1].startswith("_"), name
            doc = inspect.getdoc(fn) or ""
            assert doc, f"{name} has no docstring"
            mentioned |= short in doc or rpc.split("/")[-1] in doc
        assert mentioned, f"no docstring of {names} names {short}"


def test_every_rpc_is_sent_by_its_high_level_call(client, rig_ids, tmp_path):
    rig0, rig1 = rig_ids
    sine = pamrc.Sine()
    calls = []

    def check(rpc, fn, *args, **kwargs):
        before = client.rpc_counts[rpc]
        out = fn(*args, **kwargs)
        assert client.rpc_counts[rpc] > before, f"{fn.__qualname__} did not send {rpc}"
        calls.append(rpc)
        return out

    # Rigs
    check("/pamrc.v1.Rigs/ListRigs", client.rigs)
    assert check("/pamrc.v1.Rigs/ListRigs", client.pools) == []
    with check("/pamrc.v1.Rigs/WatchRigs", client.watch_rigs, idle_timeout_s=STREAM_IDLE_S) as w:
        assert next(w).kind is pamrc.RigChangeKind.PRESENT
    g = check("/pamrc.v1.Rigs/AcquireRig", client.acquire, rig1, ttl_s=10.0)
    check("/pamrc.v1.Rigs/RenewRig", g.renew)
    check("/pamrc.v1.Rigs/ResetRig", client.reset_rig, rig1, seed=1)
    with check("/pamrc.v1.Rigs/StreamSamples", client.stream_samples, [rig1], idle_timeout_s=STREAM_IDLE_S) as ss:
        check("/pamrc.v1.Rigs/SetLoad", client.set_load, rig1, 110.0)
        s = check("/pamrc.v1.Rigs/StepRig", client.step_rig, rig1, 0.3)
        assert next(x for x in ss if x.seq == s.seq).load_n == 110.0
    check("/pamrc.v1.Rigs/ReleaseRig", g.release)
    # Sessions, Readouts
    sess = check("/pamrc.v1.Sessions/CreateSession", client.create_session, rig0, record=True, reset_seed=1)
    check("/pamrc.v1.Sessions/GetSession", client.session, sess.id)
    check("/pamrc.v1.Sessions/ListSessions", client.sessions)
    with check("/pamrc.v1.Sessions/WatchSessions", client.watch_sessions, idle_timeout_s=STREAM_IDLE_S) as ws:
        assert next(ws).kind is pamrc.SessionChangeKind.PRESENT
    check("/pamrc.v1.Sessions/Run", sess.collect, sine, 500)
    check("/pamrc.v1.Sessions/Train", sess.train)
    with check("/pamrc.v1.Sessions/StreamSteps", sess.steps, idle_timeout_s=STREAM_IDLE_S) as steps:
        first = sess.drive(sine, LONG_PHASE_STEPS, offset=500, wait=False).first_step
        next(e for e in steps if e.n >= first)
        check("/pamrc.v1.Sessions/SetMode", sess.close_loop)
        check("/pamrc.v1.Sessions/SetSessionLoad", sess.set_load, 105.0)
        check("/pamrc.v1.Sessions/StopSession", sess.stop)
    doc = check("/pamrc.v1.Readouts/GetReadout", sess.readout)
    check("/pamrc.v1.Readouts/PutReadout", sess.put_readout, doc)
    assert check("/pamrc.v1.Readouts/SetReadoutVisibility", sess.set_readout_visibility, "lab") is pamrc.Visibility.LAB
    run = check(
        "/pamrc.v1.Sessions/RunProtocol", sess.run_protocol, [pamrc.Phase.closed(50)], idle_timeout_s=STREAM_IDLE_S
    )
    run.wait()
    rid = sess.recording_id
    check("/pamrc.v1.Sessions/DeleteSession", sess.delete)
    # Recordings, Analysis
    check("/pamrc.v1.Recordings/ListRecordings", client.recordings)
    rec = client.recording(rid)
    check("/pamrc.v1.Recordings/DescribeRecording", rec.info)
    assert check("/pamrc.v1.Recordings/SetRecordingVisibility", rec.set_visibility, "lab").visibility.name == "LAB"
    df = check("/pamrc.v1.Recordings/ExportRecording", rec.to_pandas)
    assert len(df) > 500
    check(
        "/pamrc.v1.Analysis/ComputeIpc",
        client.ipc,
        states=np.random.default_rng(0).uniform(-1, 1, (400, 3)),
        input=np.random.default_rng(1).uniform(-1, 1, 400),
        max_degree=1,
        max_delay="1:3",
        threshold="none",
    )
    check("/pamrc.v1.Analysis/Bifurcation", rec.bifurcation, "extrema")
    check("/pamrc.v1.Recordings/DeleteRecording", rec.delete)
    check(HEALTH, client.health)
    # Queue (paused first, so the item stays queued for Move and Cancel)
    q = client.queue
    check("/pamrc.v1.Queue/Pause", q.pause, rig0, reason="coverage")
    try:
        item = check("/pamrc.v1.Queue/Submit", q.submit, TINY, rigs=[rig0])
        check("/pamrc.v1.Queue/List", q.list)
        check("/pamrc.v1.Queue/Get", q.get, item.item_id)
        with check("/pamrc.v1.Queue/Watch", q.watch, idle_timeout_s=STREAM_IDLE_S) as w:
            assert next(w).kind == "snapshot"
        check("/pamrc.v1.Queue/Move", q.move, item.item_id, 0)
        check("/pamrc.v1.Queue/Cancel", q.cancel, item.item_id)
    finally:
        check("/pamrc.v1.Queue/Resume", q.resume, rig0)
    # Bookings (far ahead, cancelled at once). The shared server approves bookings at once
    # (--booking-approval auto): deciding one is refused, but sent (tests/test_bookings.py
    # decides pending ones on a server with --booking-approval admin).
    start = datetime.now(timezone.utc).replace(microsecond=0) + timedelta(days=20)
    b = check("/pamrc.v1.Bookings/AddBooking", client.bookings.add, rig0, start, start + timedelta(hours=1))
    assert b.state == "approved"
    assert b.booking_id in [x.booking_id for x in check("/pamrc.v1.Bookings/ListBookings", client.bookings.list)]
    before = client.rpc_counts[DECIDE]
    with pytest.raises(pamrc.FailedPrecondition, match="not pending"):
        client.bookings.approve(b)
    assert client.rpc_counts[DECIDE] > before
    calls.append(DECIDE)
    assert check("/pamrc.v1.Bookings/CancelBooking", client.bookings.cancel, b, reason="coverage").state == "cancelled"
    # Admin (the test client is an admin of the single-user server)
    me = check("/pamrc.v1.Admin/WhoAmI", client.whoami)
    assert (me.principal, me.role, me.mode) == ("pytest-main", pamrc.Role.ADMIN, pamrc.AuthMode.SINGLE_USER)
    assert check("/pamrc.v1.Admin/ListKeys", client.keys) == []
    assert any(e.method == "/pamrc.v1.Sessions/DeleteSession" for e in check("/pamrc.v1.Admin/ListAudit", client.audit))

    assert set(calls) | KEYED_ONLY == set(RPC_API)
    # CreateKey and RevokeKey need a keyed server: test_access.py sends them.
    assert set(client.rpc_counts) | KEYED_ONLY >= set(service_methods())
