"""Signals, phases, load schedules, targets and ridge settings become the messages of
service.proto with the right fields; numbers are passed through for the server to check,
except whole numbers the messages cannot carry, refused here with the argument's name; the
enums print as their names."""

from __future__ import annotations

import math

import numpy as np
import pytest

import pamrc
from pamrc import (
    Constant,
    LoadSchedule,
    Logistic,
    Narma2,
    Phase,
    PhaseKind,
    Ridge,
    Rossler,
    Sequence,
    Sine,
    Target,
    Uniform,
)
from pamrc.models import TargetKind
from pamrc.phases import phases_proto, ridge_proto, signals_tuple
from pamrc.signals import signal_from_proto
from pamrc.v1 import service_pb2 as pb


def test_sine_defaults_are_the_papers():
    m = Sine().to_proto()
    assert m.WhichOneof("kind") == "sine"
    assert (m.sine.amplitude_mpa, m.sine.offset_mpa, m.sine.period_s) == (0.2, 0.3, 1.2)


@pytest.mark.parametrize(
    "signal, kind",
    [
        (Sine(0.1, 0.25, 2.4), "sine"),
        (Uniform(0.1, 0.5, seed=9), "uniform"),
        (Logistic(3.55, 0.3, 0.1, 0.5), "logistic"),
        (Rossler(0.2, 0.2, 5.7, 0.5, 0.1, 0.5), "rossler"),
        (Narma2(0.0, 0.5, seed=4), "narma2"),
        (Sequence([0.1, 0.2, 0.3]), "sequence"),
        (Constant(0.35), "constant"),
    ],
)
def test_every_signal_round_trips_through_its_message(signal, kind):
    m = signal.to_proto()
    assert m.WhichOneof("kind") == kind
    wire = pb.Signal.FromString(m.SerializeToString())
    assert signal_from_proto(wire) == signal


def test_random_signals_carry_their_seed():
    assert Uniform(seed=123).to_proto().seed == 123
    assert Narma2(seed=2**63).to_proto().seed == 2**63


def test_sequence_copies_into_a_read_only_float_array():
    src = np.array([1, 2, 3], dtype=np.int32)
    s = Sequence(src)
    src[0] = 99
    assert s.values_mpa.dtype == np.float64 and s.values_mpa.tolist() == [1.0, 2.0, 3.0]
    with pytest.raises(ValueError):
        s.values_mpa[0] = 5.0
    assert len(s) == 3 and "3 values" in repr(s)


def test_sequence_rejects_non_1d_input():
    with pytest.raises(ValueError, match="1-D"):
        Sequence(np.zeros((2, 3)))


def test_non_finite_numbers_are_left_for_the_server_to_reject():
    assert math.isnan(Sequence([0.1, float("nan")]).to_proto().sequence.values_mpa[1])
    assert math.isinf(Sine(period_s=float("inf")).to_proto().sine.period_s)


def test_drive_arguments_normalise_to_signals():
    assert signals_tuple(None) == ()
    assert signals_tuple(Sine()) == (Sine(),)
    assert signals_tuple([Sine(), Sine(period_s=2.4)]) == (Sine(), Sine(period_s=2.4))
    (seq,) = signals_tuple(np.linspace(0.1, 0.5, 5))
    assert isinstance(seq, Sequence) and len(seq) == 5
    per_rig = signals_tuple(np.ones((2, 4)))
    assert len(per_rig) == 2 and all(len(s) == 4 for s in per_rig)
    assert signals_tuple([0.1, 0.2]) == (Sequence([0.1, 0.2]),)
    with pytest.raises(TypeError, match="signal"):
        signals_tuple(["sine"])  # type: ignore[list-item]
    with pytest.raises(ValueError, match="1-D"):
        signals_tuple(np.zeros((2, 2, 2)))


def test_load_schedule_follows_the_servers_rule():
    # Same numbers as the Rust unit test `ramp_of_the_paper` (crates/pamrc-core/src/session/phase.rs).
    s = LoadSchedule.ramp(100, 250, 5, every_steps=2000)
    assert s.load_at(0) == 100 and s.load_at(1999) == 100 and s.load_at(2000) == 105
    assert s.load_at(61_999) == 250 and s.load_at(1_000_000) == 250
    down = LoadSchedule.ramp(250, 100, -5, every_steps=10)
    assert down.load_at(10) == 245 and down.load_at(10_000) == 100
    assert LoadSchedule.constant(80).load_at(500) == 80
    m = s.to_proto()
    assert (m.start_n, m.stop_n, m.step_n, m.every_steps) == (100, 250, 5, 2000)
    assert LoadSchedule(120).to_proto().stop_n == 120  # no stop: hold the start


def test_ridge_settings():
    assert ridge_proto(None) is None
    fixed = ridge_proto(1e-4)
    assert getattr(fixed, "lambda") == 1e-4 and list(fixed.lambda_grid) == []
    grid = ridge_proto([1e-8, 1e-4, 1.0])
    assert getattr(grid, "lambda") == 0.0 and list(grid.lambda_grid) == [1e-8, 1e-4, 1.0]
    assert ridge_proto(Ridge(1e-3, (1e-2,))).lambda_grid == [1e-2]


def test_phase_builders_fill_the_message():
    sine = Sine()
    w = Phase.washout(sine, 1000, load=100, label="w").to_proto()
    assert (w.kind, w.steps, w.signal_offset, w.label) == (pb.PHASE_KIND_WASHOUT, 1000, 0, "w")
    assert w.HasField("load") and w.load.start_n == 100 and w.load.every_steps == 0
    assert not w.HasField("ridge")

    c = Phase.collect(sine, 4000, offset=1000).to_proto()
    assert c.kind == pb.PHASE_KIND_COLLECT and c.signal_offset == 1000
    assert c.target.kind == pb.TARGET_KIND_NEXT_INPUT and not c.HasField("load")
    s = Phase.collect(sine, 10, target=Target.sensor_at("length", 2)).to_proto()
    assert (s.target.kind, s.target.sensor, s.target.subsample) == (pb.TARGET_KIND_SENSOR, "length", 2)

    t = Phase.train(ridge=1e-6).to_proto()
    assert t.kind == pb.PHASE_KIND_TRAIN and t.steps == 0 and getattr(t.ridge, "lambda") == 1e-6
    assert not Phase.train().to_proto().HasField("ridge")

    o = Phase.open(sine, 1000, offset=5000).to_proto()
    assert o.kind == pb.PHASE_KIND_OPEN and len(o.signals) == 1

    cl = Phase.closed(62000, load=LoadSchedule.ramp(100, 250, 5, 2000)).to_proto()
    assert cl.kind == pb.PHASE_KIND_CLOSED and len(cl.signals) == 0 and cl.load.step_n == 5


def test_phase_round_trips():
    p = Phase.collect([Sine(), Uniform(seed=3)], 7, target=Target.sensor_at("load"), offset=2, load=90, label="x")
    back = Phase.from_proto(pb.Phase.FromString(p.to_proto().SerializeToString()))
    assert back == p
    assert back.kind is PhaseKind.COLLECT and back.target is not None and back.target.kind is TargetKind.SENSOR


def test_phases_proto_rejects_other_objects():
    with pytest.raises(TypeError, match="phase 1"):
        phases_proto([Phase.train(), "closed"])  # type: ignore[list-item]


@pytest.mark.parametrize(
    "build, words",
    [
        (lambda: Phase.open(Sine(), -5), ["steps", "-5", ">= 1"]),
        (lambda: Phase.washout(Sine(), 0), ["steps", "0", ">= 1"]),
        (lambda: Phase.collect(Sine(), 2.5), ["steps", "2.5", "whole number"]),
        (lambda: Phase.closed(2**64), ["steps", str(2**64), "2**64 - 1"]),
        (lambda: Phase.open(Sine(), 10, offset=-1), ["offset", "-1", ">= 0"]),
        (lambda: LoadSchedule(100, 200, 5, -1), ["every_steps", "-1", ">= 0"]),
        (lambda: LoadSchedule(100, 200, 5), ["every_steps", ">= 1", "step_n"]),  # a ramp that never steps
        (lambda: LoadSchedule.ramp(100, 200, 5, 0), ["every_steps", ">= 1"]),
        (lambda: Target.sensor_at("length", -1), ["subsample", "-1", ">= 0"]),
        (lambda: Uniform(seed=-3), ["seed", "-3", ">= 0"]),
        (lambda: Narma2(seed=2**64), ["seed", str(2**64)]),
    ],
)
def test_whole_numbers_out_of_range_are_refused_naming_the_argument(build, words):
    with pytest.raises(ValueError) as ei:
        build()
    assert isinstance(ei.value, pamrc.InvalidArgument) and ei.value.method == ""  # no call was made
    for w in words:
        assert w in str(ei.value), (w, str(ei.value))


def test_whole_numbers_in_range_pass_and_are_normalised():
    assert Phase.open(Sine(), 1e4).steps == 10_000 and isinstance(Phase.open(Sine(), 1e4).steps, int)
    assert Phase.open(Sine(), np.int64(5), offset=np.uint64(3)).to_proto().signal_offset == 3
    assert Phase.train().steps == 0
    assert LoadSchedule(120).every_steps == 0 and LoadSchedule(120, 200, 0.0, 0).load_at(10) == 120
    with pytest.raises(TypeError, match="steps"):
        Phase.open(Sine(), "5")  # type: ignore[arg-type]


def test_enums_print_as_their_names_and_still_equal_their_numbers():
    from pamrc import models

    assert str(pamrc.RecordingStatus.COMPLETE) == "RecordingStatus.COMPLETE"
    assert f"{pamrc.RigChangeKind.PRESENT}" == "RigChangeKind.PRESENT"
    assert f"{pamrc.SessionState.RUNNING:d}" == "2" and f"{pamrc.PhaseKind.OPEN:>3d}" == "  4"
    for cls in (
        models.RigKind,
        models.TimingMode,
        models.RigChangeKind,
        models.PhaseKind,
        models.TargetKind,
        models.SessionState,
        models.BifurcationKind,
        models.RecordingStatus,
    ):
        for member in cls:
            assert str(member) == f"{cls.__name__}.{member.name}" and f"{member}" == str(member)
            assert member == member.value and int(member) == member.value and {member.value: 1}[member] == 1
    change = models.RigChange.from_proto(pb.RigChange(kind=pb.RIG_CHANGE_KIND_GRANTED))
    assert "RigChangeKind.GRANTED" in repr(change) and change.kind == 4
