"""Sessions and Readouts against the real server: phases, training, open/closed switching,
loads, step streams, readouts, and the errors for bad input."""

from __future__ import annotations

import math

import numpy as np
import pytest
from util import LONG_PHASE_STEPS, STREAM_IDLE_S, TIMEOUT_S, wait_for

import pamrc
from pamrc import Phase, PhaseKind, Sequence, SessionState, Sine, Target, Uniform

SINE = Sine(0.2, 0.3, 1.2)


def settled(session):
    """The session's info once it is not RUNNING (polled; the deadline only guards against
    hanging). After a waited Run/Train the server publishes the info before it replies, so
    this normally returns at the first GetSession."""
    return wait_for(
        lambda: (lambda i: i if i.state is not SessionState.RUNNING else None)(session.refresh()),
        f"session {session.id} to leave RUNNING",
    )


def trained(client, rig, *, wash=200, collect=1000, **kw):
    """A session on ``rig`` with a teacher-forced readout of the paper's sine."""
    s = client.create_session([rig], reset_seed=3, tau_s=0.1, load_n=100.0, **kw)
    s.washout(SINE, wash)
    s.collect(SINE, collect, offset=wash)
    s.train(1e-4)
    return s


def test_create_describes_the_reservoir(client, rig_ids):
    info = client.rig(rig_ids[0]).info
    with client.create_session(rig_ids[:1], sensors=["pressure", "length"], clamp=(0.05, 0.45)) as s:
        i = s.info
        assert i.owner == "pytest-main" and i.rig_ids == (rig_ids[0],)
        assert i.sensors == ("pressure", "length")
        assert i.state_dim == 2 * info.subsamples and i.outputs == 1
        assert i.state is SessionState.IDLE and i.steps == 0 and not i.has_readout
        assert (i.clamp_min_mpa, i.clamp_max_mpa) == (0.05, 0.45)
        assert client.rig(rig_ids[0]).session_id == s.id
        assert s.id in [x.session_id for x in client.sessions()]
        assert client.session(s.id).info.session_id == s.id
    with pytest.raises(pamrc.NotFound):
        client.session(s.id)
    after = client.rig(rig_ids[0])
    assert after.session_id == "" and after.holder == ""  # free for others at once


def test_an_explicit_grant_outlives_the_session(client, other, rig_ids):
    with client.acquire(rig_ids[1], ttl_s=20.0):
        with client.create_session(rig_ids[1]):
            pass
        assert client.rig(rig_ids[1]).holder == "pytest-main"
        with pytest.raises(pamrc.PermissionDenied):
            other.create_session(rig_ids[1])
    assert client.rig(rig_ids[1]).holder == ""


def test_default_session_uses_all_sensors_and_the_papers_clamp(client, rig_ids):
    with client.create_session(rig_ids[0]) as s:
        assert set(s.info.sensors) == {"pressure", "length", "load", "resistance"}
        assert (s.info.clamp_min_mpa, s.info.clamp_max_mpa) == (0.0, 0.5)


def test_teacher_forcing_train_open_and_closed_loop(client, rig_ids):
    with client.create_session(rig_ids[0], reset_seed=3, tau_s=0.1, load_n=100.0) as s:
        r = s.washout(SINE, 200)
        assert r.first_step == 0 and r.results[0].kind is PhaseKind.WASHOUT and r.results[0].steps == 200
        r = s.collect(SINE, 1000, offset=200, label="collect")
        assert r.results[0].label == "collect" and s.info.collected == 1000
        fit = s.train(1e-4)
        assert fit.rows == 1000 and fit.lambda_ == 1e-4 and fit.train_nmse.shape == (1,)
        assert 0 <= fit.train_nmse[0] < 0.05 and fit.validation_nmse is None
        assert settled(s).has_readout
        opened = s.drive(SINE, 200, offset=1200).results[0]
        assert opened.kind is PhaseKind.OPEN and opened.nmse is not None and 0 <= opened.nmse < 0.1
        closed = s.close_loop(300)
        assert closed.results[0].kind is PhaseKind.CLOSED and closed.results[0].first_step == 1400
        assert closed.results[0].steps == 300
        info = settled(s)
        assert info.steps == 1700 and info.state is SessionState.IDLE and info.queued_phases == 0


def test_validated_lambda_from_a_grid(client, rig_ids):
    grid = [1e-8, 1e-6, 1e-4, 1e-2]
    with client.create_session(rig_ids[0], reset_seed=3, tau_s=0.1, ridge=grid) as s:
        s.collect(SINE, 1000)
        fit = s.train()
        assert fit.lambda_ in grid and fit.validation_nmse is not None and fit.validation_nmse >= 0


def test_sensor_target_learns_a_sensor(client, rig_ids):
    with client.create_session(rig_ids[0], reset_seed=3, tau_s=0.1, sensors=["pressure", "resistance"]) as s:
        s.collect(Uniform(0.1, 0.5, seed=2), 1500, target=Target.sensor_at("length", 0))
        fit = s.train(1e-6)
        assert fit.rows == 1500 and np.isfinite(fit.train_nmse).all()


def test_training_and_readout_need_collected_rows(client, rig_ids):
    with client.create_session(rig_ids[0]) as s:
        with pytest.raises(pamrc.FailedPrecondition):
            s.train()
        with pytest.raises(pamrc.FailedPrecondition, match="train"):
            s.readout()
        with pytest.raises(pamrc.FailedPrecondition, match="no phase is running"):
            s.close_loop()  # SetMode without a running phase


def test_closed_loop_before_training_is_a_failed_precondition(client, rig_ids):
    # Regression: a phase rejected when it starts used to leave Run(wait) unanswered.
    with client.create_session(rig_ids[0]) as s:
        with pytest.raises(pamrc.FailedPrecondition, match="train"):
            s.close_loop(10, timeout_s=TIMEOUT_S)
        info = s.refresh()
        assert info.state is SessionState.FAILED and "train" in info.error and info.queued_phases == 0
        s.washout(SINE, 10)  # the session goes on
        assert s.refresh().error == ""


def test_a_protocol_whose_phase_is_rejected_at_its_start_ends_with_the_error(client, rig_ids):
    # Regression: the stream used to stay open after `started`.
    with client.create_session(rig_ids[0]) as s:
        with pytest.raises(pamrc.FailedPrecondition, match="train"):
            s.run_protocol([Phase.washout(SINE, 10), Phase.closed(10)], idle_timeout_s=STREAM_IDLE_S).wait()


def test_session_info_says_when_the_loop_is_closed(client, rig_ids):
    # Regression: SessionInfo.closed_loop used to be always false.
    with trained(client, rig_ids[0]) as s:
        assert not s.refresh().closed_loop
        with s.steps(idle_timeout_s=STREAM_IDLE_S) as steps:
            first = s.close_loop(LONG_PHASE_STEPS, wait=False).first_step
            e = next(x for x in steps if x.n >= first + 10)
            assert e.closed
            # The session publishes its info right after the step that switched the mode,
            # so once the stream shows a later step, the info says so.
            assert s.refresh().closed_loop
            back = s.open_loop()
            e = next(x for x in steps if x.n > back)
            assert not e.closed and not s.refresh().closed_loop
        s.stop()


def test_bad_phases_are_invalid_arguments_with_the_servers_message(client, rig_ids):
    with client.create_session(rig_ids[0]) as s:
        with pytest.raises(pamrc.InvalidArgument) as ei:
            s.collect(Sequence([0.1, 0.2, 0.3, 0.4, 0.5]), 5)
        assert "needs 6" in str(ei.value)  # 5 steps + 1 for the next-input target
        with pytest.raises(pamrc.InvalidArgument, match="finite"):
            s.drive(Sequence([0.1, math.nan, 0.2]), 3)
        with pytest.raises(pamrc.InvalidArgument, match="steps"):
            s.washout(SINE, 0)
        with pytest.raises(pamrc.InvalidArgument, match="period"):
            s.drive(Sine(period_s=-1.0), 10)
        with pytest.raises(pamrc.InvalidArgument, match="load"):
            s.washout(SINE, 10, load=1e6)
        with pytest.raises(pamrc.InvalidArgument):
            s.run([])
        assert s.refresh().steps == 0  # nothing ran


def test_bad_sessions_are_rejected(client, other, rig_ids):
    with pytest.raises(pamrc.NotFound, match="ghost"):
        client.create_session(["ghost"])
    with pytest.raises(pamrc.InvalidArgument, match="smell"):
        client.create_session(rig_ids[0], sensors=["smell"])
    with pytest.raises(pamrc.InvalidArgument, match="clamp"):
        client.create_session(rig_ids[0], clamp=(0.4, 0.1))
    with pytest.raises(pamrc.InvalidArgument):
        client.create_session([])
    with other.acquire(rig_ids[1]):
        # The schema's comment says FAILED_PRECONDITION for a rig held by someone else;
        # the server answers PERMISSION_DENIED here (and FAILED_PRECONDITION on AcquireRig).
        with pytest.raises(pamrc.PermissionDenied, match="pytest-other"):
            client.create_session(rig_ids[1])
    with client.create_session(rig_ids[0]):
        with pytest.raises(pamrc.PermissionDenied, match="pytest-main"):
            other.create_session(rig_ids[0])  # the session's creator holds the rig
        with pytest.raises(pamrc.FailedPrecondition, match="used by session"):
            client.create_session(rig_ids[0])  # even its creator: one session per rig


def test_only_the_owner_commands_a_session(client, other, rig_ids):
    with client.create_session(rig_ids[0]) as s:
        theirs = other.session(s.id)  # anyone may look
        assert theirs.info.owner == "pytest-main"
        with pytest.raises(pamrc.PermissionDenied):
            theirs.washout(SINE, 10)
        with pytest.raises(pamrc.PermissionDenied):
            theirs.delete()


def test_unknown_session_is_not_found(client):
    with pytest.raises(pamrc.NotFound, match="no-such-session"):
        client.session("no-such-session")
    with pytest.raises(pamrc.NotFound):
        client.readout("no-such-session")


def test_steps_stream_mode_switch_and_stop(client, rig_ids):
    # Every step, none skipped however slowly this reads: the session records, and the
    # stream starts at the phase's first step (from_step: the recorded steps, then the
    # live ones, without a gap). A live stream would skip steps once the lockstep twin
    # runs more than its buffer ahead of this reader.
    with trained(client, rig_ids[0], record=True) as s:
        queued = s.drive(SINE, LONG_PHASE_STEPS, offset=1200, wait=False, label="long")
        first = queued.first_step
        assert queued.session.state is SessionState.RUNNING
        with s.steps(from_step=first, include_state=True, idle_timeout_s=STREAM_IDLE_S) as steps:
            seen = []
            switched_at = None
            back_at = None
            # The loop runs ahead of this observer: a switch applies from the server's
            # next step, which may be well past the last event read here.
            for e in steps:
                if e.n < first:
                    continue
                seen.append(e)
                if switched_at is None and len(seen) >= 50:
                    switched_at = s.close_loop()
                elif switched_at is not None and back_at is None and e.n >= switched_at + 100:
                    back_at = s.open_loop()
                elif back_at is not None and e.n >= back_at + 100:
                    break
            info = s.stop()
        assert info.state is SessionState.IDLE and info.queued_phases == 0
        assert info.steps < first + LONG_PHASE_STEPS
        assert switched_at is not None and back_at is not None and switched_at < back_at
        by_n = {e.n: e for e in seen}
        assert [e.n for e in seen] == list(range(first, first + len(seen)))  # none skipped
        assert all(e.skipped == 0 for e in seen)
        assert all(e.phase == "long" and e.phase_kind is PhaseKind.OPEN for e in seen)
        assert all(not by_n[n].closed for n in by_n if n < switched_at)
        assert all(by_n[n].closed for n in by_n if switched_at <= n < back_at)
        assert all(not by_n[n].closed for n in by_n if n >= back_at)
        e = seen[0]
        assert e.u_mpa.shape == (1,) and e.y_hat.shape == (1,) and e.load_n.shape == (1,)
        assert e.state is not None and e.state.shape == (s.info.state_dim,)
        # In closed loop u_n is the previous output, clamped (paper Eq. 6).
        n = switched_at + 5
        assert by_n[n].u_mpa[0] == pytest.approx(min(max(by_n[n - 1].y_hat[0], 0.0), 0.5))


def test_steps_stream_with_samples(client, rig_ids):
    info = client.rig(rig_ids[0]).info
    with client.create_session(rig_ids[0]) as s:
        with s.steps(include_samples=True, idle_timeout_s=STREAM_IDLE_S) as steps:
            s.washout(SINE, 20, wait=False)
            e = next(steps)
        assert len(e.samples) == 1 and e.samples[0].rig_id == rig_ids[0]
        assert e.samples[0].values.shape == (info.subsamples, len(info.sensors))
        assert e.state is None


def test_session_load_set_and_scheduled(client, rig_ids):
    with client.create_session(rig_ids[0], reset_seed=1, load_n=100.0) as s:
        with s.steps(idle_timeout_s=STREAM_IDLE_S) as steps:
            first = s.washout(SINE, LONG_PHASE_STEPS, wait=False).first_step
            got = []
            set_at = sched_at = None
            # Each change waits until the stream shows steps from the previous one's step
            # on (the events are read ahead of this loop: counting them is no clock).
            for e in steps:
                if e.n < first:
                    continue
                got.append(e)
                if len(got) == 20:
                    set_at = s.set_load(150.0)
                elif set_at is not None and sched_at is None and e.n >= set_at + 40:
                    sched_at = s.schedule_load(160.0, 180.0, 10.0, 30)
                elif sched_at is not None and e.n >= sched_at + 100:
                    break
            s.stop()
        assert set_at is not None and sched_at is not None and first < set_at < sched_at
        load = {e.n: e.load_n[0] for e in got}
        assert all(load[n] == pytest.approx(100.0) for n in load if n < set_at)
        assert all(load[n] == pytest.approx(150.0) for n in load if set_at <= n < sched_at)
        for n in load:
            if n >= sched_at:
                expect = min(160.0 + 10.0 * ((n - sched_at) // 30), 180.0)
                assert load[n] == pytest.approx(expect), n
        with pytest.raises(pamrc.InvalidArgument):
            s.set_load(math.nan)
        with pytest.raises(pamrc.InvalidArgument):
            s.schedule_load(100.0, 1e6, 5.0, 10)


def test_readout_get_and_put(client, rig_ids):
    with trained(client, rig_ids[0]) as a:
        doc = a.readout()
        assert doc.state_dim == a.info.state_dim and doc.outputs == 1 and doc.lambda_ == 1e-4
        assert doc.weights.shape == (1, a.info.state_dim) and doc.bias.shape == (1,)
        with client.create_session(rig_ids[1], reset_seed=3, tau_s=0.1, load_n=100.0) as b:
            back = b.put_readout(doc)
            assert back.state_dim == doc.state_dim and b.refresh().has_readout
            # Within one ulp: the server's JSON parsing is not exact (see the next test).
            np.testing.assert_array_max_ulp(b.readout().weights, doc.weights, maxulp=1)
            b.washout(SINE, 200)
            res = b.drive(SINE, 300, offset=200).results[0]
            assert res.nmse is not None and res.nmse < 0.1  # the same twin: the readout carries over
    with client.create_session(rig_ids, reset_seed=3) as two:
        with pytest.raises(pamrc.InvalidArgument) as ei:
            two.put_readout(doc)
        assert str(doc.state_dim) in str(ei.value)
        with pytest.raises(pamrc.InvalidArgument, match="JSON"):
            two.put_readout("{not json")
    with client.create_session(rig_ids[0], sensors=["pressure"]) as c:
        with pytest.raises(pamrc.InvalidArgument, match="sensors"):
            c.put_readout(doc)


def test_readout_document_round_trips_bit_for_bit(client, rig_ids):
    with trained(client, rig_ids[0]) as a:
        doc = a.readout()
        with client.create_session(rig_ids[1]) as b:
            b.put_readout(doc)
            assert np.array_equal(b.readout().weights, doc.weights)


def test_two_rig_session_has_one_output_per_rig(client, rig_ids):
    with client.create_session(rig_ids, reset_seed=4, tau_s=0.1, load_n=100.0) as s:
        one = client.rig(rig_ids[0]).info
        assert s.info.outputs == 2 and s.info.state_dim == 2 * len(one.sensors) * one.subsamples
        signals = [Sine(0.2, 0.3, 1.2), Sine(0.2, 0.3, 2.4)]
        s.washout(signals, 200)
        s.collect(signals, 1500, offset=200)
        fit = s.train(1e-4)
        assert fit.train_nmse.shape == (2,) and (fit.train_nmse < 0.1).all()
        with s.steps(idle_timeout_s=STREAM_IDLE_S) as steps:
            first = s.close_loop(50, wait=False).first_step
            e = next(x for x in steps if x.n >= first)
        assert e.u_mpa.shape == (2,) and e.y_hat.shape == (2,) and e.closed
        with pytest.raises(pamrc.InvalidArgument, match="one per rig"):
            s.drive([SINE, SINE, SINE], 10)


def test_run_protocol_streams_events_in_order(client, rig_ids):
    phases = [
        Phase.washout(SINE, 100, label="w"),
        Phase.collect(SINE, 500, offset=100, label="c"),
        Phase.train(ridge=1e-4, label="t"),
        Phase.open(SINE, 100, offset=600, label="o"),
        Phase.closed(200, label="cl"),
    ]
    run = client.run_protocol(
        phases,
        rigs=[rig_ids[0]],
        reset_seed=9,
        tau_s=0.1,
        load_n=100.0,
        stream_steps=True,
        idle_timeout_s=STREAM_IDLE_S,
    )
    with run:
        events = list(run)
    assert isinstance(events[0], pamrc.Started) and isinstance(events[-1], pamrc.Finished)
    done = [e.result for e in events if isinstance(e, pamrc.PhaseDone)]
    assert [d.label for d in done] == ["w", "c", "t", "o", "cl"]
    assert [d.first_step for d in done] == [0, 100, 600, 600, 700]
    assert done[2].train is not None and done[2].train.rows == 500
    steps = [e for e in events if isinstance(e, pamrc.StepEvent)]
    assert [e.n for e in steps] == list(range(900))
    assert [e.phase for e in steps[598:602]] == ["c", "c", "o", "o"]
    assert all(e.closed for e in steps[700:]) and not any(e.closed for e in steps[:700])
    assert run.session is not None and run.finished is not None and run.finished.steps == 900
    assert any(isinstance(e, pamrc.Progress) for e in events)
    run.session.delete()


def test_run_protocol_on_an_existing_session_and_wait(client, rig_ids):
    with trained(client, rig_ids[1]) as s:
        res = s.run_protocol(
            [Phase.open(SINE, 100, offset=1200), Phase.closed(100)], idle_timeout_s=STREAM_IDLE_S
        ).wait()
        assert res.session.session_id == s.id and res.session.steps == 1400
        assert [r.kind for r in res.results] == [PhaseKind.OPEN, PhaseKind.CLOSED] and res.steps is None
        with pytest.raises(pamrc.InvalidArgument):
            s.run_protocol([], idle_timeout_s=STREAM_IDLE_S).wait()


def test_run_protocol_wait_collects_a_step_table(client, rig_ids):
    run = client.run_protocol(
        [Phase.washout(SINE, 50, label="w"), Phase.collect(SINE, 60, offset=50, label="c")],
        rigs=rig_ids[0],
        reset_seed=1,
        stream_steps=True,
        idle_timeout_s=STREAM_IDLE_S,
    )
    res = run.wait()
    table = res.steps
    assert table is not None and len(table) == 110 and table.u_mpa.shape == (110, 1)
    assert len(table.of_phase("c")) == 60 and len(table.of_phase(PhaseKind.WASHOUT)) == 50
    df = table.to_pandas()
    assert list(df.columns[:4]) == ["n", "phase", "phase_kind", "closed"] and len(df) == 110
    # The sine, as sent: u_n = 0.3 + 0.2 sin(2 pi n tau / T), tau = the rig's, T = 1.2 s.
    tau = client.rig(rig_ids[0]).info.tau_s
    n = np.arange(110)
    assert np.allclose(table.u_mpa[:, 0], 0.3 + 0.2 * np.sin(2 * np.pi * n * tau / 1.2), atol=1e-12)
    assert np.allclose(table.target[50:109, 0], table.u_mpa[51:110, 0])  # teacher forcing: next input
    assert res.session.collected == 60
    client.session(res.session.session_id).delete()


def test_leaving_a_protocol_early_stops_it(client, rig_ids):
    run = client.run_protocol([Phase.washout(SINE, 800_000)], rigs=rig_ids[0], idle_timeout_s=STREAM_IDLE_S)
    with run:
        started = next(run)
        assert isinstance(started, pamrc.Started)
    s = client.session(started.session.session_id)
    # Leaving the block stopped it (StopSession, answered once the phases are dropped).
    assert s.refresh().state is not SessionState.RUNNING and s.info.steps < 800_000
    s.delete()


def test_the_finished_event_has_the_sessions_final_state(client, rig_ids):
    res = client.run_protocol([Phase.washout(SINE, 100)], rigs=rig_ids[0], idle_timeout_s=STREAM_IDLE_S).wait()
    client.session(res.session.session_id).delete()
    assert res.session.state is SessionState.IDLE and res.session.queued_phases == 0 and res.session.steps == 100


def test_out_of_range_numbers_are_value_errors_sent_nowhere(client, rig_ids):
    with client.create_session(rig_ids[0]) as s:
        before = dict(client.rpc_counts)
        with pytest.raises(ValueError, match=r"steps must be a whole number >= 1, got -5"):
            s.drive(Sine(), -5)
        with pytest.raises(ValueError, match=r"offset must be a whole number >= 0, got -1"):
            s.washout(Sine(), 10, offset=-1)
        with pytest.raises(ValueError, match=r"every must be a whole number >= 0.*got -1"):
            s.schedule_load(100, 200, 5, -1)
        with pytest.raises(ValueError, match=r"every must be a whole number >= 1 when step != 0"):
            s.schedule_load(100, 200, 5)  # every = 0 would hold 100 N and ignore the ramp
        with pytest.raises(ValueError, match="seed"):
            client.reset_rig(rig_ids[1], seed=-1)
        with pytest.raises(ValueError, match="surrogates"):
            client.ipc(states=np.zeros((10, 2)), input=np.zeros(10), surrogates=-1)
        with pytest.raises(ValueError, match="discard_steps"):
            client.bifurcation("rec", discard_steps=-1)
        assert dict(client.rpc_counts) == before  # refused before any call
        assert s.refresh().steps == 0


#: Two of the longest phases: 1,728,000 steps, within what one request may ask
#: (``limits::MAX_REQUEST_STEPS``, 2,000,000), a minute or more of the lockstep twin.
TWO_LONG = [Phase.washout(SINE, LONG_PHASE_STEPS)] * 2


def test_a_wait_past_its_timeout_says_the_phase_keeps_running(client, rig_ids):
    with client.create_session(rig_ids[0]) as s:
        s.run(TWO_LONG, wait=False)  # queued ahead, so the phases outlast the wait and the check after it
        with pytest.raises(pamrc.DeadlineExceeded) as ei:
            s.drive(Sine(), LONG_PHASE_STEPS, timeout_s=1.0)
        msg = str(ei.value)
        assert "keep running on the server" in msg and "session.stop()" in msg and s.id in msg
        assert ei.value.method == "/pamrc.v1.Sessions/Run"
        assert s.refresh().state is SessionState.RUNNING  # as the message says
        assert s.stop().state is not SessionState.RUNNING


def test_a_protocol_stream_past_its_deadline_says_the_protocol_keeps_running(client, rig_ids):
    run = client.run_protocol(TWO_LONG, rigs=rig_ids[0], timeout_s=1.5)
    try:
        with pytest.raises(pamrc.DeadlineExceeded) as ei:
            run.wait()
        msg = str(ei.value)
        assert msg.startswith("ProtocolRun: ") and "keeps running on the server" in msg and "run.close()" in msg
        assert run.session is not None and run.session.id in msg
        assert run.session.refresh().state is SessionState.RUNNING
    finally:
        run.close()  # stops the phases
        if run.session is not None:
            run.session.delete()
