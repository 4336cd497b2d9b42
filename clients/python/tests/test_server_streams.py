"""What a dashboard needs from the streams, against the real server: session changes
(``watch_sessions``), the server's time on steps and samples, steps from a recorded step
(``steps(from_step=...)``: replayed, then live, without a gap or a duplicate) and
``max_rate_hz``."""

from __future__ import annotations

import time

import pytest
from util import LONG_PHASE_STEPS, STREAM_IDLE_S

import pamrc
from pamrc import Phase, SessionChangeKind, Uniform


def test_watch_sessions_reports_the_life_of_a_session(client, rig_ids):
    with client.watch_sessions(idle_timeout_s=STREAM_IDLE_S) as changes:
        s = client.create_session(rig_ids[0], reset_seed=1)
        s.washout(Uniform(0.0, 0.5, seed=2), 200)
        sid = s.id
        s.delete()
        kinds = []
        for ch in changes:
            if ch.session.session_id != sid:
                continue
            assert ch.server_time_unix_ns > 0
            kinds.append(ch.kind)
            if ch.kind is SessionChangeKind.PHASE_ENDED:
                assert ch.result is not None and ch.result.steps == 200
            if ch.kind is SessionChangeKind.DELETED:
                break
    assert kinds == [
        SessionChangeKind.CREATED,
        SessionChangeKind.PHASE_STARTED,
        SessionChangeKind.PHASE_ENDED,
        SessionChangeKind.DELETED,
    ]


def test_steps_from_a_recorded_step_replay_then_go_live_without_gap(client, rig_ids):
    s = client.create_session(rig_ids[0], reset_seed=1, record=True)
    try:
        s.washout(Uniform(0.0, 0.5, seed=2), 2000)
        # The phase runs long (~15 s of a lockstep twin) so that the replay meets the live
        # steps however late its first read of the recording comes on a loaded machine;
        # the stream is read until it has (the recorder flushes every second, so a read
        # that starts a second late finds ~14,000 more steps on disk).
        with s.steps(from_step=500, include_state=True, idle_timeout_s=STREAM_IDLE_S) as steps:
            before_ns = time.time_ns()
            s.run([Phase.washout(Uniform(0.0, 0.5, seed=3), 200_000)], wait=False)
            n = 500
            live = 0
            for e in steps:
                assert e.n == n, "no gap, no duplicate"
                assert e.skipped == 0
                assert e.state is not None and e.state.size == s.info.state_dim
                if e.n < 2000:
                    assert e.replayed and e.server_time_unix_ns == 0
                if not e.replayed:
                    live += 1
                    # The server's clock at the step: after the run was queued, before
                    # this read (one machine, one clock; an order, not a duration).
                    assert before_ns <= e.server_time_unix_ns <= time.time_ns()
                n += 1
                if live == 1000 or n == 202_000:
                    break
        assert live > 0, f"the replay met the live steps (read to step {n})"
    finally:
        s.stop()
        s.delete()


def until_decimated(stream, limit=100):
    """The events of ``stream`` up to the first one that says the server left some out
    (``decimated > 0``). The lockstep twin steps far faster than the rate asked, so one
    soon comes; ``limit`` only guards against reading forever."""
    got = []
    for e in stream:
        got.append(e)
        if e.decimated > 0 or len(got) == limit:
            break
    return got


def test_max_rate_hz_decimates_and_bad_rates_are_refused(client, rig_ids):
    s = client.create_session(rig_ids[0], reset_seed=1)
    try:
        samples = client.stream_samples(rig_ids[0], max_rate_hz=20, idle_timeout_s=STREAM_IDLE_S)
        with samples, s.steps(max_rate_hz=20, idle_timeout_s=STREAM_IDLE_S) as steps:
            s.run([Phase.washout(Uniform(0.0, 0.5, seed=3), LONG_PHASE_STEPS)], wait=False)
            got = until_decimated(steps)
            assert got[-1].decimated > 0
            for a, b in zip(got, got[1:]):
                assert b.n == a.n + 1 + b.decimated + b.skipped  # every step sent or counted
            x = until_decimated(samples)
            assert x[-1].decimated > 0 and x[-1].server_time_unix_ns >= x[0].server_time_unix_ns > 0
        s.stop()
        with pytest.raises(pamrc.InvalidArgument, match="max_rate_hz"):
            next(s.steps(max_rate_hz=-1, idle_timeout_s=STREAM_IDLE_S))
        with pytest.raises(pamrc.FailedPrecondition, match="record"):
            next(s.steps(from_step=0, idle_timeout_s=STREAM_IDLE_S))
    finally:
        s.delete()
