"""Multi-PAM: per-rig control in sessions, against the real server (``--sim 2``: rigs
``sim-0`` and ``sim-1``): loads per rig (Rigs.SetLoad on one rig, a phase's rig_loads,
SetSessionLoad's rig_loads), sensors and clamp range per rig (CreateSessionRequest
.rig_settings, reported in SessionInfo.rig_settings), NMSE per output, and the errors of
bad per-rig input. The messages' fields are checked without a server first."""

from __future__ import annotations

import numpy as np
import pytest
from util import LONG_PHASE_STEPS, STREAM_IDLE_S

import pamrc
from pamrc import LoadSchedule, Phase, PhaseKind, Sine
from pamrc.client import session_request
from pamrc.queue_api import load_protocol
from pamrc.v1 import service_pb2 as pb

SINE = Sine(0.2, 0.3, 1.2)
#: One sine per rig, so the two outputs differ.
SINES = [Sine(0.2, 0.3, 1.2), Sine(0.2, 0.3, 2.4)]


def loads_by_step(events, first):
    """``{n: (load of rig 0, load of rig 1)}`` of the step events from step ``first``."""
    return {e.n: tuple(float(x) for x in e.load_n) for e in events if e.n >= first}


def run_steps(session, phase, *, n_events, on_event=None, until=None):
    """Queues ``phase`` (not waiting), follows its step events and stops the session after
    ``n_events`` of them, or once ``until(event)`` holds; ``on_event(i, event)`` is called
    for each (i from 0). Returns the events and the phase's first step.

    The simulated rigs step in lockstep, faster than the stream is read: a change made at
    an event applies from a later step (the one the call returns), so ``until`` waits for
    it, by step number. A reader that falls behind by more than the server's buffer (4096
    steps) skips steps: a test that needs every step of a phase runs a phase shorter than
    that and reads all of it (``n_events`` = its steps); one that acts while the phase
    runs gives it ``LONG_PHASE_STEPS`` and waits for the step numbers it means."""
    got = []
    with session.steps(idle_timeout_s=STREAM_IDLE_S) as steps:
        first = session.run(phase, wait=False).first_step
        for e in steps:
            if e.n < first:
                continue
            if on_event is not None:
                on_event(len(got), e)
            got.append(e)
            if (until is None and len(got) == n_events) or (until is not None and until(e)):
                break
        session.stop()
    return got, first


# -- messages (no server) ---------------------------------------------------------------


def test_phase_rig_loads_become_rig_load_messages_and_round_trip():
    ramp = LoadSchedule.ramp(100, 200, 10, 50)
    p = Phase.washout(SINE, 100, load=120, rig_loads={"arm-0/flexor": ramp, "arm-0/extensor": 150})
    m = p.to_proto()
    assert m.load.start_n == 120.0
    assert [(r.rig_id, r.schedule.start_n, r.schedule.stop_n, r.schedule.every_steps) for r in m.rig_loads] == [
        ("arm-0/flexor", 100.0, 200.0, 50),
        ("arm-0/extensor", 150.0, 150.0, 0),
    ]
    back = Phase.from_proto(pb.Phase.FromString(m.SerializeToString()))
    assert back == p
    assert p.load_of("arm-0/flexor") == ramp
    assert p.load_of("arm-0/extensor") == LoadSchedule.constant(150)
    assert p.load_of("arm-1/flexor") == LoadSchedule.constant(120)  # follows `load`
    for build in (
        lambda: Phase.collect(SINE, 10, rig_loads={"a": 1.0}),
        lambda: Phase.open(SINE, 10, rig_loads={"a": 1.0}),
        lambda: Phase.closed(10, rig_loads={"a": 1.0}),
    ):
        assert [r.rig_id for r in build().to_proto().rig_loads] == ["a"]
    assert not Phase.washout(SINE, 10).to_proto().rig_loads  # none unless given


def test_bad_rig_loads_are_refused_before_any_call():
    with pytest.raises(pamrc.InvalidArgument, match="rig id"):
        Phase.washout(SINE, 10, rig_loads={"": 100.0})
    with pytest.raises(TypeError, match=r"rig_loads\['sim-1'\] must be a load in N or a pamrc.LoadSchedule"):
        Phase.washout(SINE, 10, rig_loads={"sim-1": "heavy"})
    with pytest.raises(TypeError, match="maps rig ids to loads"):
        Phase.washout(SINE, 10, rig_loads=[("sim-1", 100.0)])
    with pytest.raises(pamrc.InvalidArgument, match="twice"):
        Phase(PhaseKind.WASHOUT, 10, rig_loads=(("a", LoadSchedule.constant(1)), ("a", LoadSchedule.constant(2))))
    with pytest.raises(pamrc.InvalidArgument, match="every_steps"):
        Phase.washout(SINE, 10, rig_loads={"sim-1": LoadSchedule(100, 200, 5, 0)})


def test_rig_sensors_and_clamps_become_one_rig_settings_entry_per_rig():
    req = session_request(
        ["sim-0", "sim-1"],
        rig_sensors={"sim-1": ["length"], "sim-0": "pressure"},
        rig_clamps={"sim-1": (0.1, 0.4)},
    )
    got = [(r.rig_id, list(r.sensors), r.clamp_min_mpa, r.clamp_max_mpa) for r in req.rig_settings]
    # rig_ids order; a rig's sensors may be one name; no clamp given = both 0 (the session's)
    assert got == [("sim-0", ["pressure"], 0.0, 0.0), ("sim-1", ["length"], 0.1, 0.4)]
    assert not session_request(["sim-0", "sim-1"]).rig_settings
    # A rig not in the session is sent (after the session's), for the server to name it.
    req = session_request(["sim-0"], rig_clamps={"ghost": (0.1, 0.4)})
    assert [r.rig_id for r in req.rig_settings] == ["ghost"]
    with pytest.raises(pamrc.InvalidArgument, match=r"rig_clamps\['sim-0'\] must be a pair"):
        session_request(["sim-0"], rig_clamps={"sim-0": 0.4})


def test_queue_protocol_files_take_rig_settings_and_rig_loads():
    proto = load_protocol(
        {
            "session": {
                "rig_ids": ["sim-0", "sim-1"],
                "rig_settings": [
                    {"rig_id": "sim-1", "sensors": ["length"], "clamp_min_mpa": 0.1, "clamp_max_mpa": 0.4}
                ],
            },
            "phases": [
                {
                    "kind": "PHASE_KIND_WASHOUT",
                    "steps": 10,
                    "rigLoads": [{"rigId": "sim-1", "schedule": {"startN": 150, "stopN": 150}}],
                }
            ],
        }
    )
    assert proto.session.rig_settings[0].clamp_max_mpa == 0.4
    assert Phase.from_proto(proto.phases[0]).load_of("sim-1") == LoadSchedule.constant(150)


def test_phase_result_has_the_nmse_of_each_output():
    m = pb.PhaseResult(index=0, kind=pb.PHASE_KIND_OPEN, nmse=0.2, output_nmse=[0.1, 0.3])
    r = pamrc.PhaseResult.from_proto(m)
    assert isinstance(r.output_nmse, np.ndarray) and r.output_nmse.dtype == np.float64
    np.testing.assert_array_equal(r.output_nmse, [0.1, 0.3])
    assert pamrc.PhaseResult.from_proto(pb.PhaseResult()).output_nmse.shape == (0,)


# -- against the server -----------------------------------------------------------------


def test_rigs_set_load_on_one_rig_of_a_session_changes_that_rig_only(client, rig_ids):
    # Regression: Rigs.SetLoad on sim-1 of a two-rig session set both rigs' loads
    # (the steps showed (100, 100) -> (200, 200)); now only sim-1's: (100, 100) -> (100, 200).
    rig0, rig1 = rig_ids
    with client.create_session(rig_ids, reset_seed=1, load_n=100.0, record=True) as s:
        at = []

        def set_rig1(i, e):
            if i == 20:
                at.append(client.set_load(rig1, 200.0))

        got, first = run_steps(
            s,
            Phase.washout(SINE, LONG_PHASE_STEPS),
            n_events=0,
            on_event=set_rig1,
            until=lambda e: at and e.n >= at[0] + 50,
        )
        (from_step,) = at
        loads = loads_by_step(got, first)
        assert from_step > first and max(loads) >= from_step + 20, (from_step, sorted(loads)[-1])
        before = {v for n, v in loads.items() if n < from_step}
        after = {v for n, v in loads.items() if n >= from_step}
        assert before == {(100.0, 100.0)}
        assert after == {(100.0, 200.0)}, "Rigs.SetLoad on one rig changed the other rig's load"
        rid = s.recording_id
    df = client.recording(rid).to_pandas()
    df = df[df["n"] >= first]
    assert set(df.loc[df["n"] >= from_step, "load_n[0]"]) == {100.0}
    assert set(df.loc[df["n"] >= from_step, "load_n[1]"]) == {200.0}
    assert set(df.loc[df["n"] < from_step, "load_n[1]"]) == {100.0}
    # The simulated rigs' load sensors follow: sim-1 near 200 N at the end, sim-0 near 100 N.
    last = df.iloc[-1]
    assert abs(last[f"{rig1}.load[0]"] - 200.0) < 10.0 and abs(last[f"{rig0}.load[0]"] - 100.0) < 10.0
    client.recording(rid).delete()


def test_a_phase_with_rig_loads_gives_the_rigs_different_loads(client, rig_ids):
    rig0, rig1 = rig_ids
    with client.create_session(rig_ids, reset_seed=1, load_n=100.0) as s:
        ramp = LoadSchedule.ramp(150.0, 180.0, 10.0, 20)
        # 100 steps, all read: the ramp's every value is seen, none skipped.
        phase = Phase.washout(SINE, 100, load=120.0, rig_loads={rig1: ramp})
        got, first = run_steps(s, phase, n_events=100)
        assert [e.n for e in got] == list(range(first, first + 100))
        loads = loads_by_step(got, first)
        for n, (l0, l1) in loads.items():
            assert l0 == pytest.approx(120.0), n  # `load`: the rig not named
            assert l1 == pytest.approx(ramp.load_at(n - first)), n  # its own schedule, from the phase's start
        assert {v[1] for v in loads.values()} == {150.0, 160.0, 170.0, 180.0}
        # A phase naming only rig 0 leaves rig 1 at its load (no `load` for the rest).
        res = s.run(Phase.washout(SINE, 30, rig_loads={rig0: 130.0}))
        got, first = run_steps(s, Phase.washout(SINE, 10), n_events=10)
        assert res.results[0].steps == 30
        assert set(loads_by_step(got, first).values()) == {(130.0, 180.0)}


def test_session_load_of_single_rigs(client, rig_ids):
    # Regression: the changes were made at the 10th, 40th and 90th event read, and the
    # events are read ahead of the consumer: on a busy machine two changes fell on the
    # same session step (`assert 111 < 111`). Each change now waits until the stream has
    # shown steps from the previous change's step on, so the three apply from steps in
    # order, with steps of each setting between them.
    rig0, rig1 = rig_ids
    with client.create_session(rig_ids, reset_seed=1, load_n=100.0) as s:
        at = {}

        def change(i, e):
            if i == 10:
                at["one"] = s.set_load(150.0, rig=rig1)
            elif "one" in at and "both" not in at and e.n >= at["one"] + 30:
                at["both"] = s.set_rig_loads({rig0: 110.0, rig1: LoadSchedule.ramp(160.0, 180.0, 10.0, 20)})
            elif "both" in at and "sched" not in at and e.n >= at["both"] + 50:
                at["sched"] = s.schedule_load(120.0, rig=rig0)

        got, first = run_steps(
            s,
            Phase.washout(SINE, LONG_PHASE_STEPS),
            n_events=0,
            on_event=change,
            until=lambda e: "sched" in at and e.n >= at["sched"] + 30,
        )
        loads = loads_by_step(got, first)
        one, both, sched = at["one"], at["both"], at["sched"]
        assert first < one < both < sched < max(loads)
        for n, (l0, l1) in loads.items():
            if n < one:
                assert (l0, l1) == (100.0, 100.0), n
            elif n < both:
                assert (l0, l1) == (100.0, 150.0), n
            else:
                assert l0 == (110.0 if n < sched else 120.0), n
                assert l1 == min(160.0 + 10.0 * ((n - both) // 20), 180.0), n  # untouched by the later rig-0 change
        # Every rig again: the old call keeps its meaning.
        s.set_load(100.0)
        got, first = run_steps(s, Phase.washout(SINE, 5), n_events=5)
        assert set(loads_by_step(got, first).values()) == {(100.0, 100.0)}


def test_per_rig_sensors_and_clamps_are_reported_back(client, rig_ids):
    rig0, rig1 = rig_ids
    info = client.rig(rig0).info
    L = info.subsamples
    with client.create_session(
        rig_ids,
        sensors=["pressure", "length"],
        clamp=(0.05, 0.45),
        rig_sensors={rig1: ["length", "resistance", "load"]},
        rig_clamps={rig1: (0.1, 0.4)},
    ) as s:
        i = s.info
        assert i.state_dim == (2 + 3) * L  # the sum of the rigs' sensor counts, times L
        assert [r.rig_id for r in i.rig_settings] == [rig0, rig1]
        assert i.rig_settings[0].sensors == ("pressure", "length")  # the session's
        assert i.rig_settings[0].clamp_mpa == (0.05, 0.45)
        assert i.rig_settings[1].sensors == ("length", "resistance", "load")
        assert i.rig_settings[1].clamp_mpa == (0.1, 0.4)
        assert i.settings_of(rig1) == i.rig_settings[1]
        assert s.refresh().rig_settings == i.rig_settings  # GetSession too
        with s.steps(include_state=True, idle_timeout_s=STREAM_IDLE_S) as steps:
            s.run(Phase.washout(SINE, 3))
            e = next(steps)
        assert e.state is not None and e.state.shape == (i.state_dim,)
    # Without per-rig settings every rig reports the session's.
    with client.create_session(rig_ids, sensors=["pressure"]) as s:
        assert [(r.sensors, r.clamp_mpa) for r in s.info.rig_settings] == [(("pressure",), (0.0, 0.5))] * 2
        assert s.info.state_dim == 2 * L


def test_per_rig_clamp_bounds_that_rigs_closed_loop_commands(client, rig_ids):
    rig0, rig1 = rig_ids
    run = client.run_protocol(
        [
            Phase.washout(SINES, 200),
            Phase.collect(SINES, 1500, offset=200),
            Phase.train(ridge=1e-4),
            Phase.closed(300, label="cl"),
        ],
        rigs=rig_ids,
        reset_seed=4,
        tau_s=0.1,
        load_n=100.0,
        rig_clamps={rig1: (0.25, 0.35)},
        stream_steps=True,
        idle_timeout_s=STREAM_IDLE_S,
    )
    try:
        out = run.wait()
        assert out.session.settings_of(rig1).clamp_mpa == (0.25, 0.35)
        closed = out.steps.of_phase("cl") if out.steps is not None else None
        assert closed is not None and len(closed) > 0
        u = closed.u_mpa
        assert (u[:, 1] >= 0.25 - 1e-12).all() and (u[:, 1] <= 0.35 + 1e-12).all()
        assert u[:, 0].min() < 0.25 or u[:, 0].max() > 0.35  # rig 0 keeps the session's (0, 0.5)
    finally:
        run.close()
        if run.session is not None:
            run.session.delete()


def test_open_phase_reports_the_nmse_of_each_output(client, rig_ids):
    with client.create_session(rig_ids, reset_seed=4, tau_s=0.1, load_n=100.0) as s:
        s.washout(SINES, 200)
        s.collect(SINES, 1500, offset=200)
        s.train(1e-4)
        res = s.drive(SINES, 300, offset=1700).results[0]
        assert res.kind is PhaseKind.OPEN and res.nmse is not None
        assert res.output_nmse.shape == (2,) and np.isfinite(res.output_nmse).all()
        assert res.nmse == pytest.approx(float(res.output_nmse.mean()), rel=1e-12)
        assert (res.output_nmse < 0.1).all()
        # Phases without an NMSE have none per output either.
        assert s.washout(SINES, 10, offset=2000).results[0].output_nmse.shape == (0,)


def test_bad_per_rig_input_is_an_invalid_argument_naming_the_rig(client, rig_ids):
    rig0, rig1 = rig_ids
    with pytest.raises(pamrc.InvalidArgument, match="rig_settings names rig `ghost`.*not one of the session's"):
        client.create_session(rig_ids, rig_sensors={"ghost": ["length"]})
    with pytest.raises(pamrc.InvalidArgument, match=f"rig_settings of `{rig1}`: clamp range"):
        client.create_session(rig_ids, rig_clamps={rig1: (0.4, 0.1)})
    with pytest.raises(pamrc.InvalidArgument, match=f"rig {rig0} has no sensor `smell`"):
        client.create_session(rig_ids, rig_sensors={rig0: ["smell"]})
    with pytest.raises(pamrc.InvalidArgument, match="rig_settings names rig `ghost`"):
        client.run_protocol([Phase.washout(SINE, 10)], rig_ids, rig_clamps={"ghost": (0.1, 0.4)}).wait()
    with client.create_session(rig_ids, load_n=100.0) as s:
        with pytest.raises(pamrc.InvalidArgument, match="rig_loads names rig `ghost`, which is not in the session"):
            s.washout(SINE, 10, rig_loads={"ghost": 150.0})
        with pytest.raises(pamrc.InvalidArgument, match="rig_loads names rig `ghost`"):
            s.set_rig_loads({"ghost": 150.0})
        with pytest.raises(pamrc.InvalidArgument, match="rig_loads names rig `ghost`"):
            s.set_load(150.0, rig="ghost")
        with pytest.raises(pamrc.InvalidArgument, match=f"rig `{rig1}`.*load"):
            s.set_rig_loads({rig1: 1e6})  # beyond the rig's load limits
        with pytest.raises(pamrc.InvalidArgument, match="loads is empty") as ei:
            s.set_rig_loads({})
        assert ei.value.method == ""  # refused before any call
        # Both `load` and `rig_loads` in one SetSessionLoad: the message the client
        # never builds itself, sent raw.
        req = pb.SetSessionLoadRequest(
            session_id=s.id, load_n=100.0, rig_loads=[pb.RigLoad(rig_id=rig0, schedule=pb.LoadSchedule(start_n=100))]
        )
        with pytest.raises(
            pamrc.InvalidArgument, match="give either load .every rig. or rig_loads .single rigs., not both"
        ):
            client.transport.unary("Sessions", "SetSessionLoad", req)
        assert s.refresh().steps == 0  # nothing ran
