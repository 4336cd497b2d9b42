"""One settings object for a session (``SessionSettings``) and the keyword arguments mapped
onto it; one argument order for the phase builders (``Phase.collect(signal, steps)``, the
old ``(steps, signal)`` warning); the transport under the client. The messages are checked
without a server first, then the settings against the real server."""

from __future__ import annotations

import dataclasses
import inspect
import socket
import warnings

import pytest
from util import STREAM_IDLE_S

import pamrc
from pamrc import Phase, Ridge, SessionSettings, Sine, Target
from pamrc.client import session_request
from pamrc.queue_api import load_protocol
from pamrc.settings import SessionKwargs
from pamrc.transport import Transport

SINE = Sine(0.2, 0.3, 1.2)


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


# -- SessionSettings (no server) -----------------------------------------------------------


def test_the_keyword_arguments_are_the_settings_fields():
    fields = [f.name for f in dataclasses.fields(SessionSettings)]
    assert fields[0] == "rigs" and set(fields[1:]) == set(SessionKwargs.__annotations__)
    params = inspect.signature(SessionSettings).parameters
    assert list(params) == fields


def test_keywords_and_a_settings_object_make_the_same_request():
    kw = dict(
        sensors=["pressure", "length"],
        clamp=(0.05, 0.45),
        rig_sensors={"sim-1": ["length"]},
        rig_clamps={"sim-1": (0.1, 0.4)},
        ridge=[1e-6, 1e-4],
        record=True,
        reset_seed=7,
        tau_s=0.1,
        load_n=100,
    )
    s = SessionSettings(["sim-0", "sim-1"], **kw)
    assert session_request(["sim-0", "sim-1"], **kw) == s.to_proto() == session_request(s)
    assert s.ridge == Ridge(grid=(1e-6, 1e-4)) and s.load_n == 100.0 and isinstance(s.load_n, float)
    assert s.rig_sensors == (("sim-1", ("length",)),) and s.rig_clamps == (("sim-1", (0.1, 0.4)),)
    # Keywords with a settings object replace its fields; the object itself is unchanged.
    changed = session_request(s, record=False, sensors="pressure")
    assert not changed.record and list(changed.sensors) == ["pressure"] and s.record and s.sensors[1] == "length"
    assert dataclasses.replace(s, record=False).to_proto() == session_request(s, record=False)
    with pytest.raises(dataclasses.FrozenInstanceError):
        s.record = False  # type: ignore[misc]
    assert hash(s) == hash(SessionSettings(["sim-0", "sim-1"], **kw))


def test_settings_round_trip_through_the_message_and_a_queue_protocol_file():
    s = SessionSettings(
        "sim-0",
        sensors=("pressure",),
        clamp=(0.0, 0.4),
        rig_clamps={"sim-0": (0.1, 0.3)},
        ridge=1e-4,
        reset_seed=0,
        tau_s=0.1,
        load_n=120.0,
    )
    assert SessionSettings.from_proto(s.to_proto()) == s
    assert SessionSettings.from_proto(SessionSettings("sim-0").to_proto()) == SessionSettings(["sim-0"])
    proto = load_protocol(
        {
            "session": {
                "rig_ids": ["sim-0", "sim-1"],
                "reset_seed": 3,
                "rig_settings": [{"rig_id": "sim-1", "sensors": ["length"]}],
            },
            "phases": [{"kind": "PHASE_KIND_WASHOUT", "steps": 10}],
        }
    )
    got = SessionSettings.from_proto(proto.session)
    assert got == SessionSettings(["sim-0", "sim-1"], reset_seed=3, rig_sensors={"sim-1": "length"})


def test_bad_settings_are_refused_before_any_call_naming_what_to_fix():
    with pytest.raises(pamrc.InvalidArgument, match=r"clamp must be a pair \(u_min_mpa, u_max_mpa\)"):
        SessionSettings("sim-0", clamp=0.5)  # type: ignore[arg-type]
    with pytest.raises(pamrc.InvalidArgument, match="reset_seed must be a whole number >= 0, got -1"):
        SessionSettings("sim-0", reset_seed=-1)
    with pytest.raises(pamrc.InvalidArgument, match="rig_sensors: a rig id is a non-empty string"):
        SessionSettings("sim-0", rig_sensors={"": ["length"]})
    with pytest.raises(TypeError, match="rigs: a rig id is a string"):
        SessionSettings(["sim-0", 1])  # type: ignore[list-item]
    with pytest.raises(TypeError, match="rig_clamps maps rig ids to values"):
        SessionSettings("sim-0", rig_clamps=["sim-0"])  # type: ignore[arg-type]
    c = pamrc.Client(f"127.0.0.1:{free_port()}")
    with c, pytest.raises(TypeError) as ei:
        c.create_session("sim-0", reset_sed=7)  # type: ignore[call-arg]
    assert "create_session() got unexpected keyword argument(s) reset_sed" in str(ei.value)
    assert "reset_seed" in str(ei.value) and dict(c.rpc_counts) == {}


# -- one argument order for the phase builders (no server) ---------------------------------


def test_phase_builders_take_the_signal_first_and_the_old_order_warns():
    new = {
        "washout": Phase.washout(SINE, 100, offset=5, load=120.0, label="w"),
        "collect": Phase.collect(SINE, 100, target=Target.sensor_at("length"), label="c"),
        "open": Phase.open(SINE, 100, rig_loads={"sim-1": 150.0}),
    }
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # the signal-first order and keywords do not warn
        assert Phase.washout(signal=SINE, steps=100, offset=5, load=120.0, label="w") == new["washout"]
        assert Phase.collect(steps=100, signal=SINE, target=Target.sensor_at("length"), label="c") == new["collect"]
        assert Phase.open([0.1, 0.2] * 60, 100).steps == 100  # a drive given as pressures
    old = {
        "washout": lambda: Phase.washout(100, SINE, offset=5, load=120.0, label="w"),  # type: ignore[arg-type]
        "collect": lambda: Phase.collect(100, SINE, target=Target.sensor_at("length"), label="c"),  # type: ignore[arg-type]
        "open": lambda: Phase.open(100, SINE, rig_loads={"sim-1": 150.0}),  # type: ignore[arg-type]
    }
    session_method = {"washout": "washout", "collect": "collect", "open": "drive"}
    for kind, build in old.items():
        with pytest.warns(DeprecationWarning) as rec:
            assert build() == new[kind], kind
        (w,) = rec
        assert str(w.message).startswith(f"Phase.{kind}(steps, signal) is deprecated: give the signal first")
        assert f"Session.{session_method[kind]}(signal, steps)" in str(w.message)
        assert w.filename == __file__  # points at the caller
    with pytest.warns(DeprecationWarning):
        assert Phase.washout(1e3, [0.3] * 1000).steps == 1000  # type: ignore[arg-type]
    # A bad step count in the old order still names `steps`.
    with pytest.warns(DeprecationWarning), pytest.raises(TypeError, match="steps"):
        Phase.collect("5", SINE)  # type: ignore[arg-type]
    with (
        pytest.warns(DeprecationWarning),
        pytest.raises(pamrc.InvalidArgument, match="steps must be a whole number >= 1"),
    ):
        Phase.open(0, SINE)  # type: ignore[arg-type]


# -- the transport under the client (no server) --------------------------------------------


def test_the_client_takes_exactly_the_transports_arguments_and_shares_its_state():
    assert list(inspect.signature(pamrc.Client).parameters) == list(inspect.signature(Transport).parameters)
    with pamrc.Client(f"127.0.0.1:{free_port()}", client_id="me", timeout_s=3.0, api_key="k") as c:
        t = c.transport
        assert (t.client_id, t.timeout_s, c.target, c.tls) == ("me", 3.0, t.target, False)
        assert ("authorization", "Bearer k") in t.metadata and ("x-pamrc-client", "me") in t.metadata
        c.timeout_s = 4.0
        assert t.timeout_s == 4.0 and t.timeout(None) == 4.0 and t.timeout(None, wait=True) == c.wait_timeout_s
        assert c.rpc_counts is t.rpc_counts and c.queue.transport is t
    assert t.closed


def test_the_transport_names_an_unknown_service_or_method():
    with Transport(f"127.0.0.1:{free_port()}") as t:
        with pytest.raises(ValueError, match="unknown service 'Nope': one of Rigs, Sessions"):
            t.unary("Nope", "List", None)
        with pytest.raises(ValueError, match="pamrc.v1.Rigs has no method 'Fly'"):
            t.unary("Rigs", "Fly", None)
        assert Transport.method("Rigs", "ListRigs") == "/pamrc.v1.Rigs/ListRigs"
        assert dict(t.rpc_counts) == {}


# -- against the server ----------------------------------------------------------------------


def test_a_session_and_a_protocol_from_one_settings_object(client, rig_ids):
    settings = SessionSettings(rig_ids[0], sensors=["pressure", "length"], reset_seed=3, tau_s=0.1, load_n=110.0)
    with client.create_session(settings) as a:
        assert a.info.sensors == ("pressure", "length") and a.rig_ids == (rig_ids[0],) and not a.recording_id
        assert a.washout(SINE, 20).results[0].steps == 20
    with client.create_session(settings, record=True) as b:  # a keyword replaces a field
        assert b.recording_id and b.info.sensors == ("pressure", "length")
    client.recording(b.recording_id).delete()
    run = client.run_protocol([Phase.washout(SINE, 20)], settings, stream_steps=True, idle_timeout_s=STREAM_IDLE_S)
    res = run.wait()
    client.session(res.session.session_id).delete()
    assert res.session.sensors == ("pressure", "length") and res.steps is not None
    assert res.steps.load_n[:, 0].tolist() == [110.0] * 20  # the reset's load
    with pytest.raises(pamrc.InvalidArgument, match="clamp"):
        client.create_session(settings, clamp=(0.4, 0.1))  # refused by the server
