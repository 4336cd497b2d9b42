"""Recordings and Analysis against the real server: Parquet export to pandas, IPC of a
recording and of uploaded states, bifurcation diagrams, and their errors."""

from __future__ import annotations

import numpy as np
import pyarrow.parquet as pq
import pytest
from util import STREAM_IDLE_S

import pamrc
from pamrc import LoadSchedule, Phase, RecordingStatus, Sine, Uniform


@pytest.fixture
def recorded(client, rig_ids):
    """A finished recording: 300 washout steps of a sine, then 400 of uniform noise."""
    with client.create_session(rig_ids[0], record=True, reset_seed=2, tau_s=0.1, load_n=100.0) as s:
        assert s.recording_id
        with s.steps(idle_timeout_s=STREAM_IDLE_S) as steps:
            s.run([Phase.washout(Sine(), 300, label="sine"), Phase.open(Uniform(0.1, 0.5, seed=3), 400, label="noise")])
            u = [e.u_mpa[0] for _, e in zip(range(700), steps)]
        rid = s.recording_id
    return rid, np.asarray(u)


def test_recording_is_listed_described_and_complete(client, recorded):
    rid, _ = recorded
    assert rid in [r.recording_id for r in client.recordings()]
    info = client.recording(rid).info()
    assert info.status is RecordingStatus.COMPLETE and info.rows == 700
    assert {"n", "t", "phase", "load", "u"} <= {c.split("_")[0] for c in info.columns}
    assert info.manifest and info.session_id


def test_recording_to_pandas_matches_what_was_streamed(client, recorded, tmp_path):
    rid, u = recorded
    rec = client.recording(rid)
    df = rec.to_pandas()
    info = rec.info()
    assert len(df) == 700 and list(df.columns) == list(info.columns)
    assert df["n"].tolist() == list(range(700))
    ucol = next(c for c in df.columns if c.startswith("u"))
    assert np.array_equal(df[ucol].to_numpy(), u)
    assert set(df["phase"]) == {"sine", "noise"}
    size = rec.save(tmp_path / "rec.parquet")
    assert size == len(rec.to_bytes()) and pq.read_table(tmp_path / "rec.parquet").num_rows == 700


def test_unknown_recording_is_not_found(client):
    with pytest.raises(pamrc.NotFound, match="nope"):
        client.recording("nope").info()
    with pytest.raises(pamrc.NotFound, match="nope"):
        client.recording("nope").to_pandas()
    with pytest.raises(pamrc.NotFound):
        client.bifurcation("nope")


def test_ipc_of_a_recording(client, recorded):
    rid, _ = recorded
    res = client.recording(rid).ipc(
        washout=300,
        max_degree=2,
        max_delay={1: 10, 2: 4},
        distribution="uniform",
        input_range=(0.1, 0.5),
        threshold="chi2",
    )
    assert 0 < res.total <= res.rank + 1e-9
    assert set(res.by_degree) <= {1, 2} and res.by_degree[1] > 0
    comps = res.components()
    assert len(comps) > 0 and comps["capacity"].sum() == pytest.approx(res.total, rel=1e-9)


def test_ipc_of_uploaded_states(client):
    # Hand-worked: the states are the input and its 4 delays, so the degree-1 capacity of
    # delays 0..4 is exactly 1 each and nothing else is in their span: total = 5, rank 5.
    rng = np.random.default_rng(1)
    u = rng.uniform(-1, 1, 3000)
    x = np.stack([np.roll(u, k) for k in range(5)], axis=1)[10:]
    res = client.ipc(
        states=x, input=u[10:], washout=0, max_degree=1, max_delay="1:10", distribution="uniform", threshold="chi2"
    )
    assert res.rank == 5
    assert res.total == pytest.approx(5.0, abs=0.02)
    with pytest.raises(pamrc.InvalidArgument, match="input"):
        client.ipc(states=x, input=u[:100])  # 3000 - 10 rows, 100 inputs
    bad = x.copy()
    bad[7, 2] = np.nan
    with pytest.raises(pamrc.InvalidArgument, match="finite"):
        client.ipc(states=bad, input=u[10:])
    with pytest.raises(pamrc.InvalidArgument):
        client.ipc(states=x, input=u[10:], distribution="cauchy")


def test_bifurcation_of_a_closed_loop_load_sweep(client, rig_ids):
    sine = Sine()
    phases = [
        Phase.washout(sine, 300),
        Phase.collect(sine, 1500, offset=300),
        Phase.train(ridge=1e-4),
        Phase.open(sine, 300, offset=1800),
        Phase.closed(3 * 600, load=LoadSchedule.ramp(100, 110, 5, every_steps=600)),
    ]
    res = client.run_protocol(
        phases,
        rigs=rig_ids[0],
        reset_seed=7,
        tau_s=0.1,
        load_n=100.0,
        record=True,
        stream_steps=True,
        idle_timeout_s=STREAM_IDLE_S,
    ).wait()
    rid = res.session.recording_id
    client.session(res.session.session_id).delete()
    diagram = client.bifurcation(rid, "extrema", discard_steps=300)
    # The server groups rows by constant load over the whole recording: its 100 N window
    # is every step from 0 (washout, collect, open and the first closed window), so only
    # the later windows are pure closed loop.
    assert [b.load_n for b in diagram] == [100.0, 105.0, 110.0]
    from pamrc.analysis import window_extrema

    u = res.steps.of_phase(pamrc.PhaseKind.CLOSED).u_mpa[:, 0]
    assert len(u) == 1800  # nothing skipped in a run this short
    mine = window_extrema(u, [100.0, 105.0, 110.0], 600, 300)
    for (f, v), b in zip(mine[1:], diagram.loads[1:]):
        assert b.load_n == f and np.array_equal(v, b.values)  # same rule, same order: max then min
        assert b.regime and (b.dominant_period_s is None or b.dominant_period_s > 0)
    df = diagram.to_pandas()
    assert set(df.columns) == {"load_n", "value", "regime", "dominant_period_s"}
    with pytest.raises(ValueError, match="minima"):
        client.bifurcation(rid, "sideways")
    # The switch read by each of the paper's rules (Fig. 7A-D), by name: the rule comes back
    # with one line on what it found and its whole result.
    assert diagram.switch_rule == "first_change"
    for rule in ("abrupt_change", "frequency_interpolation", "first_period_two", "chaos_after_period_four"):
        read = client.bifurcation(rid, "extrema", discard_steps=300, switch_rule=rule)
        assert read.switch_rule == rule and read.switch_reason, read
        assert rule in read.switch_detail, read.switch_detail
    b = client.bifurcation(
        rid, "extrema", discard_steps=300, switch_rule="frequency_interpolation", trained_amplitude_mpa=0.2
    )
    assert len(b.switch_detail["frequency_interpolation"]["sustained"]) == 3, b.switch_detail
    with pytest.raises(pamrc.InvalidArgument, match="use one of first_change, abrupt_change"):
        client.bifurcation(rid, "extrema", switch_rule="first_collapse")
