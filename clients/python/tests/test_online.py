"""Online readout learning (issue 26) from Python: the settings (``pamrc.Online``) and the
phases that carry them, checked before anything is sent; the new fields of the answers;
and against real ``pamrc serve --sim 1`` processes of this module's own (small snapshot
bounds, so the kept range rolls over; a low ``--max-online-work-per-s``): RLS, LMS and
FORCE phases, versioned readouts (GetReadout ``version``, NOT_FOUND naming the kept range,
PutReadout of a snapshot), step events with their readout version, the server's own
checks naming the field, and the server's RLS against ReservoirPy 0.4.2's on the states the
recording kept.
"""

from __future__ import annotations

import re
from pathlib import Path
from typing import Iterator, Tuple

import numpy as np
import pytest
from util import STREAM_IDLE_S, TIMEOUT_S, WAIT_TIMEOUT_S

import pamrc
from pamrc import Online, OnlineIntercept, OnlineLearnerKind, Phase, PhaseKind, Sequence, Target
from pamrc.local import LocalServer
from pamrc.v1 import service_pb2 as pb

TAU_S = 0.1
#: Snapshots the module's server keeps, and how often an online phase keeps one (steps).
KEPT = 4
SNAPSHOT_EVERY = 100


def sine_mpa(n: int, period_s: float = 1.2) -> np.ndarray:
    """0.3 + 0.2 sin(2 pi t / period), MPa, at t = k tau."""
    return 0.3 + 0.2 * np.sin(2 * np.pi * np.arange(n) * TAU_S / period_s)


# ----------------------------------------------------------------------------------------
# Without a server
# ----------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "build,field",
    [
        (lambda: Online.rls(forgetting_factor=0.0), "forgetting_factor"),
        (lambda: Online.rls(forgetting_factor=1.5), "forgetting_factor"),
        (lambda: Online.force(forgetting_factor=float("nan")), "forgetting_factor"),
        (lambda: Online.rls(alpha=0.0), "alpha"),
        (lambda: Online.rls(alpha=-1.0), "alpha"),
        (lambda: Online.lms(learning_rate=0.0), "learning_rate"),
        (lambda: Online.lms(learning_rate=2.0), "learning_rate"),
        (lambda: Online.rls(every_steps=0), "every_steps"),
        (lambda: Online.rls(every_steps=1.5), "every_steps"),
        (lambda: Online.rls(start_step=-1), "start_step"),
        (lambda: Online.rls(start_step=10, stop_step=10), "stop_step"),
        (lambda: Online.rls(intercept="error_mean"), "standardise"),
        (lambda: Online.lms(fit_intercept=False), "standardise"),
        (lambda: Online.rls(intercept="sideways"), "intercept"),
        (lambda: Online(OnlineLearnerKind.UNSPECIFIED), "learner"),
        (lambda: Online(OnlineLearnerKind.LMS, alpha=1.0), "alpha"),
        (lambda: Online(OnlineLearnerKind.RLS, learning_rate=0.1), "learning_rate"),
        (lambda: Phase.open(pamrc.Sine(), 100, online=Online.force()), "online.learner"),
        (lambda: Phase.closed(100, signal=pamrc.Sine(), online=Online.rls()), "online.learner"),
        (lambda: Phase.online(pamrc.Sine(), 100, Online.rls(stop_step=101)), "online.stop_step"),
        (lambda: Phase(PhaseKind.COLLECT, 100, (pamrc.Sine(),), online_learning=Online.rls()), "online"),
    ],
)
def test_bad_online_settings_are_refused_before_anything_is_sent(build, field):
    with pytest.raises(pamrc.InvalidArgument) as e:
        build()
    assert field in str(e.value), str(e.value)
    assert isinstance(e.value, ValueError)


def test_online_settings_leave_the_server_defaults_unset():
    m = Online.rls().to_proto()
    assert m.learner == pb.ONLINE_LEARNER_KIND_RLS and m.intercept == pb.ONLINE_INTERCEPT_UNSPECIFIED
    for name in ("forgetting_factor", "alpha", "every_steps", "stop_step", "standardise", "learning_rate"):
        assert not m.HasField(name), name
    full = Online.lms(0.5, normalised=False, fit_intercept=True, every_steps=3, start_step=2, stop_step=90, resume=True)
    m = full.to_proto()
    assert (m.learning_rate, m.normalised, m.fit_intercept, m.every_steps, m.start_step, m.stop_step, m.resume) == (
        0.5,
        False,
        True,
        3,
        2,
        90,
        True,
    )
    assert Online.from_proto(m) == full
    rpy = Online.reservoirpy_rls(alpha=1e-6, forgetting=0.999)
    assert (rpy.intercept, rpy.standardise, rpy.alpha, rpy.forgetting_factor) == (
        OnlineIntercept.ERROR_MEAN,
        False,
        1e-6,
        0.999,
    )
    assert Online.reservoirpy_rls(fit_bias=False).intercept is OnlineIntercept.FIXED


def test_online_phases_are_open_or_closed_by_their_learner():
    sine = pamrc.Sine()
    rls = Phase.online(sine, 500, Online.rls(0.999), offset=10, label="learn")
    assert rls.kind is PhaseKind.OPEN and rls.online_learning == Online.rls(0.999)
    m = rls.to_proto()
    assert m.HasField("online") and m.online.forgetting_factor == 0.999 and m.signal_offset == 10
    assert Phase.from_proto(m) == rls
    force = Phase.online(sine, 500, Online.force(alpha=0.5))
    assert force.kind is PhaseKind.CLOSED and force.to_proto().online.learner == pb.ONLINE_LEARNER_KIND_FORCE
    assert Phase.online(sine, 10).online_learning == Online.rls()  # the default learner
    sensor = Phase.online(sine, 10, Online.lms(), target=Target.sensor_at("length", 2))
    assert sensor.to_proto().target.sensor == "length"
    assert Phase.open(sine, 10, online=Online.lms()).to_proto().online.learner == pb.ONLINE_LEARNER_KIND_LMS
    assert Phase.closed(10, signal=sine, online=Online.force()).to_proto().HasField("online")
    assert not Phase.open(sine, 10).to_proto().HasField("online")


def test_answers_carry_the_readout_version():
    ev = pb.StepEvent(n=5, readout_version=7)
    assert pamrc.StepEvent.from_proto(ev).weight_change_norm is None
    ev.weight_change_norm = 0.25
    e = pamrc.StepEvent.from_proto(ev)
    assert (e.readout_version, e.weight_change_norm) == (7, 0.25)
    r = pamrc.PhaseResult.from_proto(pb.PhaseResult(online_updates=100, readout_version=101))
    assert (r.online_updates, r.readout_version) == (100, 101)
    doc = pamrc.Readout.from_proto(pb.ReadoutDocument(json="{}", version=9, step=1200, kept_versions=[3, 6, 9]))
    assert (doc.version, doc.step, doc.kept_versions) == (9, 1200, (3, 6, 9))
    table = pamrc.StepTable.from_events([pb.StepEvent(n=0, readout_version=1), ev])
    assert table.readout_version.tolist() == [1, 7] and np.isnan(table.weight_change_norm[0])
    assert table.weight_change_norm[1] == 0.25 and list(table.to_pandas()["readout_version"]) == [1, 7]


# ----------------------------------------------------------------------------------------
# Against the module's own servers
# ----------------------------------------------------------------------------------------


def start(pamrc_bin: Path, work: Path, *args: str) -> LocalServer:
    return LocalServer(
        sim=1, binary=pamrc_bin, cwd=work, startup_timeout_s=120.0, log_path=work / "serve.log", args=list(args)
    ).start()


@pytest.fixture(scope="module")
def online_server(pamrc_bin: Path, tmp_path_factory: pytest.TempPathFactory) -> Iterator[LocalServer]:
    """``pamrc serve --sim 1`` keeping 4 readout snapshots, one every 100 online steps."""
    srv = start(
        pamrc_bin,
        tmp_path_factory.mktemp("serve-online"),
        "--max-readout-snapshots",
        str(KEPT),
        "--readout-snapshot-every-steps",
        str(SNAPSHOT_EVERY),
    )
    yield srv
    srv.stop()


@pytest.fixture
def oc(online_server: LocalServer) -> Iterator[pamrc.Client]:
    c = online_server.client(client_id="pytest-online", timeout_s=TIMEOUT_S, wait_timeout_s=WAIT_TIMEOUT_S)
    c.wait_ready(TIMEOUT_S)
    yield c
    assert online_server.running, "pamrc serve died during the test\n" + online_server.output_tail()
    left = [s.session_id for s in c.sessions() if s.owner == "pytest-online" and s.state.name != "DELETED"]
    for sid in left:
        c.session(sid).delete()
    for r in c.rigs():
        if r.holder == "pytest-online":
            c.release(r.id)
    c.close()
    assert not left, f"test left sessions {left}"


def replayed(session: pamrc.Session, first: int, steps: int) -> Tuple[np.ndarray, np.ndarray]:
    """States and targets of steps first .. first + steps - 1, from the recording."""
    states, targets = [], []
    with session.steps(include_state=True, from_step=first, idle_timeout_s=STREAM_IDLE_S) as stream:
        for ev in stream:
            assert ev.n == first + len(states)
            states.append(ev.state)
            targets.append(ev.target)
            if len(states) == steps:
                break
    return np.asarray(states), np.asarray(targets)


def test_rls_phase_makes_readout_versions_that_can_be_read_back_and_restored(oc):
    u = sine_mpa(1201)
    with oc.create_session("sim-0", record=True, reset_seed=3) as s:
        s.washout(Sequence(u[:200]), 200)
        res = s.learn_online(Sequence(u[200:]), 1000, Online.rls(forgetting_factor=0.999), label="rls").results[0]
        print(f"RLS phase: {res.online_updates} updates, version {res.readout_version}, a-priori NMSE {res.nmse}")
        assert res.kind is PhaseKind.OPEN and res.online_updates == 1000
        assert res.readout_version >= 1000  # one more per update
        assert res.nmse is not None and res.nmse < 0.1  # it learned (a priori outputs)
        cur = s.readout()
        assert cur.version == res.readout_version and cur.step == 1200 == s.refresh().steps
        kept = cur.kept_versions
        assert 2 <= len(kept) <= KEPT and list(kept) == sorted(kept) and kept[-1] == cur.version, kept
        # An older snapshot: its own version and step, other weights.
        old = s.readout(version=kept[0])
        assert old.version == kept[0] and 200 <= old.step < cur.step and old.kept_versions == kept
        assert old.weights.shape == cur.weights.shape == (1, 20)
        assert not np.array_equal(old.weights, cur.weights)
        assert oc.readout(s.id, kept[1]).version == kept[1]
        # A version no longer kept: NOT_FOUND naming the range kept.
        assert 1 not in kept
        with pytest.raises(pamrc.NotFound) as e:
            s.readout(version=1)
        assert f"between {kept[0]} and {kept[-1]}" in str(e.value), str(e.value)
        # PutReadout of a snapshot restores its weights, as a new version.
        put = s.put_readout(old)
        assert put.version > cur.version, (put.version, cur.version)
        now = s.readout()
        assert now.version == put.version and put.version in now.kept_versions
        assert np.array_equal(now.weights, old.weights) and np.array_equal(now.bias, old.bias)


def test_step_events_carry_the_version_and_the_weight_change(oc):
    u = sine_mpa(1001)
    with oc.create_session("sim-0", reset_seed=4) as s:
        # Standard units (the default) come from the states before the phase: none yet.
        with pytest.raises(pamrc.InvalidArgument, match="standardise"):
            s.learn_online(Sequence(u[:401]), 400, Online.lms(0.5))
        s.washout(Sequence(u[:200]), 200)
        first = s.learn_online(Sequence(u[200:601]), 400, Online.lms(0.5)).results[0]
        assert first.online_updates == 400
        run = s.run_protocol(
            [Phase.online(Sequence(u[600:]), 400, Online.lms(0.5, every_steps=2, resume=True), label="more")],
            stream_steps=True,
            idle_timeout_s=STREAM_IDLE_S,
        )
        out = run.wait()
    res = out.phase("more")
    assert res.online_updates == 200 and res.readout_version >= first.readout_version + 200
    steps = out.steps
    assert steps is not None and len(steps) > 0  # telemetry: some may be dropped, never reordered
    versions = steps.readout_version.astype(np.int64)
    assert np.all(np.diff(versions) >= 0) and versions.max() <= res.readout_version
    assert versions.min() >= first.readout_version
    norms = steps.weight_change_norm
    updated = ~np.isnan(norms)
    assert updated.any() and np.all(norms[updated] >= 0)
    # Every other step updates (every_steps = 2): the others carry no weight change.
    phase_step = steps.n.astype(np.int64) - res.first_step
    assert np.all(phase_step[updated] % 2 == 0), phase_step[updated][:10]


def test_force_learns_in_closed_loop(oc):
    u = sine_mpa(2001)
    with oc.create_session("sim-0", reset_seed=5) as s:
        s.washout(Sequence(u[:300]), 300)
        s.collect(Sequence(u[300:1301]), 1000)
        s.train(1e-4)
        trained = s.readout().version
        res = s.learn_online(Sequence(u[1300:]), 600, Online.force(forgetting_factor=0.999, alpha=1.0)).results[0]
        assert res.kind is PhaseKind.CLOSED and res.online_updates == 600
        assert res.readout_version == trained + 600, (res.readout_version, trained)


def test_server_rls_is_reservoirpy_rls_on_the_same_states(oc):
    """The server's RLS with ReservoirPy's conventions (raw state, P0 = I/alpha over it,
    the intercept by the errors' running mean) against ``reservoirpy.nodes.RLS`` fed the
    states and targets the recording kept of that phase."""
    rpy = pytest.importorskip("reservoirpy", minversion="0.4.2", reason="needs the reservoirpy extra")
    assert rpy.__version__ == "0.4.2"
    from reservoirpy.nodes import RLS

    u = sine_mpa(1201)
    alpha, forgetting = 1e-2, 0.999
    with oc.create_session("sim-0", record=True, reset_seed=6) as s:
        first = s.washout(Sequence(u[:200]), 200).session.steps
        res = s.learn_online(Sequence(u[200:]), 1000, Online.reservoirpy_rls(alpha, forgetting)).results[0]
        assert res.online_updates == 1000
        ours = s.readout()
        x, y = replayed(s, first, 1000)
    assert np.array_equal(y[:, 0], u[201:1201]), "the online target is the next input"
    ref = RLS(alpha=alpha, forgetting=forgetting, fit_bias=True)
    ref.partial_fit(x, y)
    w = np.asarray(ref.Wout).T
    gap_w = float(np.max(np.abs(ours.weights - w)) / np.max(np.abs(w)))
    gap_b = float(np.max(np.abs(ours.bias - np.asarray(ref.bias))) / max(float(np.max(np.abs(ref.bias))), 1.0))
    print(f"server RLS vs ReservoirPy RLS over 1000 rig steps: weights {gap_w:.2e}, bias {gap_b:.2e}")
    assert gap_w < 1e-6 and gap_b < 1e-6, (gap_w, gap_b)


def run_raw(c: pamrc.Client, session_id: str, online: pb.OnlineLearning, kind: int = pb.PHASE_KIND_OPEN) -> None:
    """``Sessions.Run`` of one 100-step phase with ``online`` as given (no client checks)."""
    phase = pb.Phase(kind=kind, steps=100, signals=[Sequence(sine_mpa(101)).to_proto()], online=online)
    c.transport.unary("Sessions", "Run", pb.RunRequest(session_id=session_id, phases=[phase]), timeout_s=TIMEOUT_S)


@pytest.mark.parametrize(
    "online,kind,field",
    [
        (
            pb.OnlineLearning(learner=pb.ONLINE_LEARNER_KIND_RLS, forgetting_factor=1.5),
            pb.PHASE_KIND_OPEN,
            "forgetting_factor",
        ),
        (pb.OnlineLearning(learner=pb.ONLINE_LEARNER_KIND_RLS, alpha=0.0), pb.PHASE_KIND_OPEN, "alpha"),
        (pb.OnlineLearning(learner=pb.ONLINE_LEARNER_KIND_RLS, every_steps=0), pb.PHASE_KIND_OPEN, "every_steps"),
        (pb.OnlineLearning(learner=pb.ONLINE_LEARNER_KIND_LMS, learning_rate=3.0), pb.PHASE_KIND_OPEN, "learning_rate"),
        (pb.OnlineLearning(learner=pb.ONLINE_LEARNER_KIND_RLS, stop_step=500), pb.PHASE_KIND_OPEN, "stop_step"),
        (
            pb.OnlineLearning(learner=pb.ONLINE_LEARNER_KIND_RLS, intercept=pb.ONLINE_INTERCEPT_ERROR_MEAN),
            pb.PHASE_KIND_OPEN,
            "standardise",
        ),
        (pb.OnlineLearning(learner=pb.ONLINE_LEARNER_KIND_FORCE), pb.PHASE_KIND_OPEN, "learner"),
        (pb.OnlineLearning(learner=pb.ONLINE_LEARNER_KIND_RLS), pb.PHASE_KIND_CLOSED, "learner"),
        (pb.OnlineLearning(), pb.PHASE_KIND_OPEN, "learner"),
    ],
)
def test_the_server_refuses_bad_online_settings_naming_the_field(oc, online, kind, field):
    with oc.create_session("sim-0", reset_seed=1) as s:
        with pytest.raises(pamrc.InvalidArgument) as e:
            run_raw(oc, s.id, online, kind)
        assert field in e.value.message, e.value.message
        assert s.refresh().steps == 0  # nothing ran


def test_an_update_costing_more_than_the_server_allows_names_every_steps(pamrc_bin, tmp_path):
    srv = start(pamrc_bin, tmp_path, "--max-online-work-per-s", "1000")
    try:
        with srv.client(client_id="pytest-online-work", timeout_s=TIMEOUT_S, wait_timeout_s=WAIT_TIMEOUT_S) as c:
            c.wait_ready(TIMEOUT_S)
            with c.create_session("sim-0", reset_seed=1) as s:
                s.washout(pamrc.Sine(), 100)
                signal = Sequence(sine_mpa(401))
                with pytest.raises(pamrc.InvalidArgument) as e:
                    s.learn_online(signal, 400, Online.rls())
                msg = e.value.message
                assert "online.every_steps" in msg and "max_online_work_per_s" in msg, msg
                needed = int(re.search(r"online\.every_steps >= (\d+)", msg).group(1))  # type: ignore[union-attr]
                assert needed > 1
                # What it asks for is accepted.
                res = s.learn_online(signal, 400, Online.rls(every_steps=needed)).results[0]
                assert res.online_updates == -(-400 // needed)
    finally:
        srv.stop()
