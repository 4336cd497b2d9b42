"""The rest of the public surface against the real server: a recorded session's own
recording/IPC/bifurcation handles, open_loop with a signal, readout predictions against the
server's outputs, protocol helpers (detach, phase lookup), stream helpers."""

from __future__ import annotations

import numpy as np
import pytest
from util import LONG_PHASE_STEPS, STREAM_IDLE_S

import pamrc
from pamrc import LoadSchedule, Phase, PhaseKind, SessionState, Sine, Uniform


def test_readout_predicts_the_servers_outputs(client, rig_ids):
    with client.create_session(rig_ids[0], reset_seed=5, tau_s=0.1, load_n=100.0) as s:
        s.collect(Sine(), 800)
        s.train(1e-4)
        with s.steps(include_state=True, idle_timeout_s=STREAM_IDLE_S) as steps:
            r = s.open_loop(Sine(), 50, offset=800, wait=False)
            events = []
            for e in steps:
                if e.n >= r.first_step:
                    events.append(e)
                if len(events) == 20:
                    break
        assert len(events) == 20 and all(e.phase_kind is PhaseKind.OPEN for e in events)
        readout = s.readout()
        x = np.stack([e.state for e in events])
        y = np.stack([e.y_hat for e in events])
        np.testing.assert_allclose(readout.predict(x), y, rtol=0, atol=1e-12)  # paper Eq. 4
        with pytest.raises(ValueError, match="steps"):
            s.open_loop(Sine())
        with pytest.raises(ValueError, match="signal"):
            s.open_loop(None, 10)


def test_a_recorded_sessions_own_analysis_handles(client, rig_ids):
    with client.create_session(rig_ids[1], record=True, reset_seed=6, tau_s=0.1, load_n=100.0) as s:
        s.washout(Uniform(0.1, 0.5, seed=1), 600)
        rec = s.recording()
        assert rec.id == s.recording_id
        live = rec.info()
        assert live.status is pamrc.RecordingStatus.RECORDING and live.session_id == s.id
        # Analysis reads flushed rows only; deleting the session finishes the recording.
        s.delete()
        assert rec.info().status is pamrc.RecordingStatus.COMPLETE and rec.info().rows == 600
        res = s.ipc(washout=100, max_degree=1, max_delay="1:5", input_range=(0.1, 0.5), threshold="chi2")
        assert res.total > 0 and res.rank > 0
        diagram = s.bifurcation("minima", discard_steps=100)
        assert len(diagram) == 1 and diagram.loads_n.tolist() == [100.0]
        xs, ys = diagram.points()
        assert xs.shape == ys.shape and (xs == 100.0).all() and len(ys) > 0
        vals = s.bifurcation("values", last_steps=50)
        assert len(vals.loads[0].values) == 50
    with client.create_session(rig_ids[1]) as plain:
        with pytest.raises(ValueError, match="record=True"):
            plain.recording()


def test_protocol_result_lookup_and_detach(client, rig_ids):
    res = client.run_protocol(
        [Phase.washout(Sine(), 100, label="w"), Phase.collect(Sine(), 300, offset=100, label="c"), Phase.train()],
        rigs=rig_ids[0],
        reset_seed=1,
        idle_timeout_s=STREAM_IDLE_S,
    ).wait()
    assert res.phase("c").first_step == 100 and res.train is not None and res.train.rows == 300
    with pytest.raises(KeyError, match="labels"):
        res.phase("nope")
    s = client.session(res.session.session_id)
    run = s.run_protocol(
        [Phase.washout(Sine(), LONG_PHASE_STEPS, load=LoadSchedule.constant(120))], idle_timeout_s=STREAM_IDLE_S
    )
    assert isinstance(next(run), pamrc.Started)
    run.detach()  # the protocol goes on without us
    # It keeps stepping after the stream closed: steps well past the detach come.
    detached_at = s.refresh().steps
    with s.steps(idle_timeout_s=STREAM_IDLE_S) as steps:
        e = next(x for x in steps if x.n >= detached_at + 1000)
    assert e.phase_kind is PhaseKind.WASHOUT
    assert s.refresh().state is SessionState.RUNNING and not run.done
    s.stop()
    s.delete()


def test_stream_take_and_close(client, rig_ids):
    with client.acquire(rig_ids[0]):
        stream = client.stream_samples(rig_ids[0], idle_timeout_s=STREAM_IDLE_S)
        for i in range(5):
            client.step_rig(rig_ids[0], 0.2 + 0.05 * i)
        got = stream.take(5)
        assert len(got) == 5 and not stream.closed
        stream.close()
        stream.close()  # idempotent
        assert stream.closed
        with pytest.raises(StopIteration):
            next(stream)
