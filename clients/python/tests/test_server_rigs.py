"""Rigs service against the real server: listing, watching, grants, loads, resets, single
steps, sample streams, and the errors for bad input."""

from __future__ import annotations

import math
import time

import numpy as np
import pytest
from util import STREAM_IDLE_S, TIMEOUT_S

import pamrc
from pamrc import RigChangeKind, RigKind, TimingMode


def test_rigs_lists_both_simulated_rigs_with_their_info(client, rig_ids):
    rigs = {r.id: r for r in client.rigs()}
    assert sorted(rigs) == rig_ids
    for r in rigs.values():
        assert r.online
        info = r.info
        assert info.kind is RigKind.SIMULATED and info.timing is TimingMode.LOCKSTEP
        assert set(info.sensor_names) >= {"pressure", "length", "load", "resistance"}
        assert info.tau_s > 0 and info.subsamples >= 1
        assert info.pressure_min_mpa < info.pressure_max_mpa and info.load_min_n < info.load_max_n
        assert info.reset_supported
    assert client.rig(rig_ids[1]).id == rig_ids[1]


def test_unknown_rig_is_not_found_with_its_name(client):
    with pytest.raises(pamrc.NotFound) as ei:
        client.acquire("no-such-rig")
    assert "no-such-rig" in str(ei.value)
    with pytest.raises(pamrc.NotFound, match="no-such-rig"):
        client.rig("no-such-rig")


def test_grants_acquire_renew_release_and_exclude_others(client, other, rig_ids):
    rig = rig_ids[0]
    with client.acquire(rig, ttl_s=5.0) as g:
        assert (g.rig_id, g.holder, g.ttl_ms) == (rig, "pytest-main", 5000)
        assert client.rig(rig).holder == "pytest-main"
        with pytest.raises(pamrc.PermissionDenied) as ei:
            other.acquire(rig)
        assert "pytest-main" in str(ei.value)  # says who holds it
        for attempt in (lambda: other.step_rig(rig, 0.2), lambda: other.renew(rig), lambda: other.release(rig)):
            with pytest.raises(pamrc.PermissionDenied) as ei:
                attempt()
            assert "pytest-main" in str(ei.value) and "pytest-other" not in client.rig(rig).holder
        assert g.renew(ttl_s=8.0).ttl_ms == 8000
        assert client.acquire(rig, ttl_s=5.0).holder == "pytest-main"  # re-acquire by the holder
    assert client.rig(rig).holder == ""
    with other.acquire(rig, ttl_s=1.0) as g2:
        assert g2.holder == "pytest-other"


def test_grant_ttl_out_of_range_is_invalid(client, rig_ids):
    with pytest.raises(pamrc.InvalidArgument) as ei:
        client.acquire(rig_ids[0], ttl_s=0.01)
    assert "ttl" in str(ei.value).lower()
    with pytest.raises(pamrc.InvalidArgument):
        client.acquire(rig_ids[0], ttl_s=3600.0)


def test_grant_ttl_is_checked_before_the_call_and_none_is_the_default(client, rig_ids):
    rig = rig_ids[0]
    before = client.rpc_counts["/pamrc.v1.Rigs/AcquireRig"]
    for ttl in (1e9, 0, 0.0, -1.0, math.nan, 600.5):
        with pytest.raises(ValueError) as ei:
            client.acquire(rig, ttl_s=ttl)
        assert f"ttl_s must be within 0.1..600 s (None: the server's default, 30 s), got {ttl!r}" == str(ei.value)
    with pytest.raises(ValueError, match="ttl_s"):
        client.renew(rig, ttl_s=1e9)
    assert client.rpc_counts["/pamrc.v1.Rigs/AcquireRig"] == before
    with client.acquire(rig) as g:
        assert g.ttl_ms == 30_000
        assert client.acquire(rig, ttl_s=600).ttl_ms == 600_000 and g.renew(0.1).ttl_ms == 100


def test_a_target_may_name_the_http_scheme(server, rig_ids):
    for target in (f"http://{server.address}", f"HTTP://{server.address}/"):
        with pamrc.Client(target, timeout_s=TIMEOUT_S) as c:
            assert sorted(r.id for r in c.rigs()) == rig_ids
            assert c.target == target
    with pytest.raises(ValueError, match="no URL path"):
        pamrc.Client(f"http://{server.address}/pamrc")
    import grpc

    with pytest.raises(ValueError, match="https://"):
        pamrc.Client(f"http://{server.address}", credentials=grpc.ssl_channel_credentials())
    # https:// is TLS (the plaintext server cannot answer it); the channel is made lazily.
    with pamrc.Client(f"https://{server.address}", timeout_s=TIMEOUT_S) as c, pytest.raises(pamrc.Unavailable):
        c.rigs()


def test_an_expired_grant_frees_the_rig(client, other, rig_ids):
    rig = rig_ids[1]
    client.acquire(rig, ttl_s=0.2)
    # The server set the grant's expiry (its monotonic clock + 0.2 s) before it answered;
    # this machine's monotonic clock is the same clock, so once 0.2 s have passed here
    # since the answer, the grant has expired there (an order of events, no margin).
    answered = time.monotonic()
    while time.monotonic() < answered + 0.2:
        time.sleep(0.2)
    assert client.rig(rig).holder == ""
    with other.acquire(rig, ttl_s=1.0):
        pass


def test_step_rig_returns_l_by_m_samples(client, rig_ids):
    rig = rig_ids[0]
    info = client.rig(rig).info
    with client.acquire(rig):
        reset = client.reset_rig(rig, seed=5, tau_s=0.1, load_n=120.0)
        assert reset.tau_s == pytest.approx(0.1)
        s0 = client.step_rig(rig, 0.3)
        s1 = client.step_rig(rig, 0.35, load_n=130.0)
    assert s0.values.shape == (info.subsamples, len(info.sensors))
    assert np.isfinite(s0.values).all()
    assert s1.seq == s0.seq + 1 and s1.t_s > s0.t_s
    assert s0.applied_pressure_mpa == pytest.approx(0.3) and s1.load_n == pytest.approx(130.0)
    assert s0.load_n == pytest.approx(120.0)
    assert s0.sensor_names == info.sensor_names
    assert s0.sensor("pressure").shape == (info.subsamples,)


def test_reset_makes_a_rig_repeat_itself(client, rig_ids):
    rig = rig_ids[0]
    us = [0.1, 0.4, 0.2, 0.45, 0.3]

    def run():
        client.reset_rig(rig, seed=42, tau_s=0.1, load_n=100.0)
        return np.stack([client.step_rig(rig, u).values for u in us])

    with client.acquire(rig):
        a, b = run(), run()
        client.reset_rig(rig, seed=43, tau_s=0.1, load_n=100.0)
        c = np.stack([client.step_rig(rig, u).values for u in us])
    assert np.array_equal(a, b)  # lockstep twin: same seed, same bits
    assert not np.array_equal(a, c)


def test_commands_are_clamped_and_non_finite_rejected(client, rig_ids):
    rig = rig_ids[0]
    info = client.rig(rig).info
    with client.acquire(rig):
        s = client.step_rig(rig, info.pressure_max_mpa + 1.0)
        assert s.clamped and s.applied_pressure_mpa == pytest.approx(info.pressure_max_mpa)
        with pytest.raises(pamrc.InvalidArgument) as ei:
            client.step_rig(rig, math.nan)
        assert "finite" in str(ei.value).lower()
        with pytest.raises(pamrc.InvalidArgument):
            client.step_rig(rig, 0.2, load_n=info.load_max_n + 100.0)
        with pytest.raises(pamrc.InvalidArgument):
            client.reset_rig(rig, seed=1, tau_s=-0.1)


def test_a_free_rig_is_granted_to_its_first_commander(client, other, rig_ids):
    rig = rig_ids[1]
    assert client.rig(rig).holder == ""
    client.step_rig(rig, 0.2)  # no AcquireRig: a free rig is claimed (default ttl)
    assert client.rig(rig).holder == "pytest-main"
    with pytest.raises(pamrc.PermissionDenied):
        other.set_load(rig, 100.0)
    with pytest.raises(pamrc.PermissionDenied):
        other.reset_rig(rig, seed=1)
    client.release(rig)
    client.release(rig)  # releasing a free rig is not an error
    with pytest.raises(pamrc.FailedPrecondition, match="no grant"):
        client.renew(rig)


def test_set_load_applies_from_the_next_step(client, rig_ids):
    rig = rig_ids[1]
    with client.acquire(rig):
        client.reset_rig(rig, seed=1, load_n=100.0)
        first = client.step_rig(rig, 0.3)
        client.set_load(rig, 150.0)
        nxt = client.step_rig(rig, 0.3)
        assert nxt.seq == first.seq + 1
        assert first.load_n == pytest.approx(100.0) and nxt.load_n == pytest.approx(150.0)
        with pytest.raises(pamrc.InvalidArgument, match="load"):
            client.set_load(rig, math.inf)
    assert client.rig(rig).load_n == pytest.approx(150.0)


def test_set_load_reports_the_step_it_applies_from(client, rig_ids):
    rig = rig_ids[1]
    with client.acquire(rig):
        for _ in range(5):  # steps before the reset: the server's count and the rig's seq part ways
            client.step_rig(rig, 0.2)
        client.reset_rig(rig, seed=1, load_n=100.0)
        first = client.step_rig(rig, 0.3)
        from_seq = client.set_load(rig, 150.0)
        assert from_seq == first.seq + 1


def test_stream_samples_sees_every_step(client, rig_ids):
    rig = rig_ids[0]
    with client.stream_samples([rig], idle_timeout_s=STREAM_IDLE_S) as stream, client.acquire(rig):
        sent = [client.step_rig(rig, 0.2 + 0.01 * i).seq for i in range(20)]
        got = []
        while len(got) < 20:
            s = next(stream)
            assert s.rig_id == rig
            if s.seq >= sent[0]:
                got.append(s)
    assert [s.seq for s in got] == sent
    assert all(s.values.ndim == 2 for s in got) and sum(s.skipped for s in got) == 0
    assert got[0].sensor_names == client.rig(rig).info.sensor_names


def test_stream_samples_of_an_unknown_rig_fails(client):
    with pytest.raises(pamrc.NotFound, match="nope"):
        with client.stream_samples(["nope"], idle_timeout_s=STREAM_IDLE_S) as stream:
            next(stream)


def test_an_idle_stream_times_out_and_poll_does_not(client, rig_ids):
    with client.stream_samples([rig_ids[1]], idle_timeout_s=0.5) as stream:
        assert stream.poll(0.2) is None and not stream.closed
        with pytest.raises(pamrc.DeadlineExceeded, match="idle timeout") as ei:
            next(stream)
        # The client's own message names the Python method; the RPC is on .method.
        assert str(ei.value).startswith("Client.stream_samples: ")
        assert ei.value.method == "/pamrc.v1.Rigs/StreamSamples"
        assert stream.closed


def test_watch_rigs_snapshot_then_grant_changes(client, other, rig_ids):
    rig = rig_ids[1]
    with other.watch_rigs(idle_timeout_s=STREAM_IDLE_S) as watch:
        snapshot = [next(watch) for _ in rig_ids]
        assert {c.kind for c in snapshot} == {RigChangeKind.PRESENT}
        assert sorted(c.rig.id for c in snapshot) == rig_ids
        with client.acquire(rig):
            ch = next(c for c in watch if c.rig.id == rig)
            assert ch.kind is RigChangeKind.GRANTED and ch.rig.holder == "pytest-main"
        ch = next(c for c in watch if c.rig.id == rig)
        assert ch.kind is RigChangeKind.RELEASED and ch.rig.holder == ""


def test_health_is_serving(client):
    assert client.health() == "SERVING"
    assert client.health("pamrc.v1.Sessions") == "SERVING"
    assert client.health("pamrc.v1.Rigs") == "SERVING"
    with pytest.raises(pamrc.NotFound):
        client.health("pamrc.v1.NoSuchService")


def test_every_pamrc_service_reports_health(client):
    from pamrc.api import SERVICES

    assert [client.health(s) for s in SERVICES] == ["SERVING"] * len(SERVICES)
