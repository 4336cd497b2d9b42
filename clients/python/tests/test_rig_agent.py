"""The template agent against a real zenoh session over loopback: discovery, info, lease
rules, lockstep steps, safety, realtime watchdog. No mocks: the agent's own zenoh
callbacks answer real queries from a second session."""

from __future__ import annotations

import json
import math
import socket
import time

import pytest
import zenoh

from pamrc import rig_agent
from pamrc.v1 import rig_pb2 as pb

#: Longest wait for a reply or a message; it only guards against hanging (a busy machine
#: may take seconds to schedule a zenoh callback).
TIMEOUT_S = 30.0


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture
def sessions():
    ep = f"tcp/127.0.0.1:{free_port()}"
    rig_side = zenoh.open(rig_agent.zenoh_config([ep], []))
    controller = zenoh.open(rig_agent.zenoh_config([], [ep]))
    yield rig_side, controller
    controller.close()
    rig_side.close()


def query(session, key, msg, reply_type):
    replies = list(session.get(key, payload=msg.SerializeToString() if msg else None, timeout=TIMEOUT_S))
    ok = [r.ok for r in replies if r.ok is not None]
    assert ok, f"no reply on {key}"
    out = reply_type()
    out.ParseFromString(ok[0].payload.to_bytes())
    return out


def wait_alive(session, rig_id):
    deadline = time.monotonic() + TIMEOUT_S
    while time.monotonic() < deadline:
        keys = [str(r.ok.key_expr) for r in session.liveliness().get(f"pamrc/rigs/{rig_id}/alive", timeout=1.0) if r.ok]
        if keys:
            return
        time.sleep(0.05)
    raise AssertionError(f"rig {rig_id} never appeared")


class Inbox:
    """Collects decoded samples and status messages."""

    def __init__(self, session, topics):
        self.samples: list[pb.StepSamples] = []
        self.status: list[pb.RigStatus] = []
        self._subs = [
            session.declare_subscriber(topics.samples, lambda s: self.samples.append(self._decode(pb.StepSamples, s))),
            session.declare_subscriber(topics.status, lambda s: self.status.append(self._decode(pb.RigStatus, s))),
        ]

    @staticmethod
    def _decode(t, sample):
        m = t()
        m.ParseFromString(sample.payload.to_bytes())
        return m

    def wait(self, pred, what):
        deadline = time.monotonic() + TIMEOUT_S
        while time.monotonic() < deadline:
            found = pred()
            if found:
                return found
            time.sleep(0.01)
        raise AssertionError(f"timed out waiting for {what}")


def acquire(controller, topics, holder="ctl", ttl_ms=2000):
    return query(
        controller,
        topics.lease,
        pb.LeaseRequest(action=pb.LEASE_ACTION_ACQUIRE, holder=holder, ttl_ms=ttl_ms),
        pb.LeaseReply,
    )


def test_lockstep_agent_serves_info_leases_and_steps_with_safety(sessions):
    rig_side, controller = sessions
    agent = rig_agent.RigAgent(rig_side, "py-test-0", realtime=False, tau_s=0.05, subsamples=5)
    try:
        topics = agent.topics
        wait_alive(controller, "py-test-0")
        info = query(controller, topics.info, None, pb.RigInfo)
        assert info.id == "py-test-0" and info.kind == pb.RIG_KIND_HARDWARE
        assert info.timing == pb.TIMING_MODE_LOCKSTEP and info.subsamples == 5
        assert [s.name for s in info.sensors] == ["pressure", "length", "load"]
        inbox = Inbox(controller, topics)

        lease = acquire(controller, topics)
        assert lease.granted and lease.lease_id != 0
        other = acquire(controller, topics, holder="intruder")
        assert not other.granted and "held by ctl" in other.reason

        def put(seq, u, lease_id, load=None):
            cmd = pb.Command(seq=seq, pressure_mpa=u, lease_id=lease_id)
            if load is not None:
                cmd.load_n = load
            controller.put(topics.command, cmd.SerializeToString())

        for n, u in enumerate([0.3, 0.9, -1.0, 0.2]):
            put(n, u, lease.lease_id)
            s = inbox.wait(lambda: next((s for s in inbox.samples if s.seq == n), None), f"samples {n}")
            assert len(s.values) == 5 * 3 and all(math.isfinite(v) for v in s.values)
            assert s.applied_pressure_mpa == min(max(u, 0.0), 0.6)
            assert s.clamped == (u != s.applied_pressure_mpa)
        # Non-finite and unleased commands change nothing and are reported.
        put(4, float("nan"), lease.lease_id)
        put(4, 0.3, 12345)
        put(4, 0.3, lease.lease_id, load=-5.0)
        inbox.wait(lambda: len([st for st in inbox.status if st.event == pb.RIG_EVENT_COMMAND_REJECTED]) >= 2, "rejections")
        unleased = inbox.wait(lambda: next((st for st in inbox.status if st.event == pb.RIG_EVENT_COMMAND_UNLEASED), None), "unleased")
        assert unleased.event_lease_id == 12345
        assert not any(s.seq == 4 for s in inbox.samples)
        c = agent.counters()
        assert (c.steps, c.clamped, c.rejected, c.unleased) == (4, 2, 2, 1)
        # Resets are refused by hardware.
        reset = query(controller, topics.reset, pb.ResetRequest(lease_id=lease.lease_id, seed=1), pb.ResetReply)
        assert reset.outcome == pb.RESET_OUTCOME_UNSUPPORTED
    finally:
        agent.close()


def test_lockstep_fake_plant_is_deterministic_and_lags_toward_the_command(sessions):
    rig_side, controller = sessions
    runs = []
    for attempt in range(2):
        agent = rig_agent.RigAgent(rig_side, f"py-det-{attempt}", realtime=False, tau_s=0.1, subsamples=5)
        try:
            wait_alive(controller, f"py-det-{attempt}")
            inbox = Inbox(controller, agent.topics)
            lease = acquire(controller, agent.topics)
            for n in range(10):
                cmd = pb.Command(seq=n, pressure_mpa=0.5, lease_id=lease.lease_id)
                controller.put(agent.topics.command, cmd.SerializeToString())
            inbox.wait(lambda: len(inbox.samples) >= 10, "10 steps")
            runs.append([list(s.values) for s in sorted(inbox.samples, key=lambda s: s.seq)])
        finally:
            agent.close()
    assert runs[0] == runs[1]
    pressures = [row[k * 3] for row in runs[0] for k in range(5)]
    assert pressures[0] == 0.0 and pressures[-1] > 0.49, pressures
    assert all(b >= a for a, b in zip(pressures, pressures[1:]))


def test_realtime_watchdog_trips_to_the_safe_pressure(sessions):
    rig_side, controller = sessions
    agent = rig_agent.RigAgent(
        rig_side, "py-wd-0", realtime=True, tau_s=0.05, subsamples=5, watchdog_steps=3, safe_pressure_mpa=0.05
    )
    try:
        wait_alive(controller, "py-wd-0")
        inbox = Inbox(controller, agent.topics)
        lease = acquire(controller, agent.topics)
        first = lease.next_seq
        for n in range(first, first + 5):
            controller.put(agent.topics.command, pb.Command(seq=n, pressure_mpa=0.4, lease_id=lease.lease_id).SerializeToString())
            inbox.wait(lambda: any(s.seq == n for s in inbox.samples), f"samples {n}")
        tripped = inbox.wait(
            lambda: next((st for st in inbox.status if st.event == pb.RIG_EVENT_WATCHDOG_TRIPPED), None), "watchdog"
        )
        assert tripped.watchdog_tripped and tripped.pressure_mpa == 0.05
        s = inbox.wait(lambda: next((s for s in inbox.samples if s.seq == tripped.event_seq), None), "tripped step")
        assert s.late and s.applied_pressure_mpa == 0.05
    finally:
        agent.close()


def test_cli_prints_a_summary_on_sigterm(tmp_path):
    import subprocess
    import sys

    ep = f"tcp/127.0.0.1:{free_port()}"
    proc = subprocess.Popen(
        [sys.executable, "-m", "pamrc.rig_agent", "--id", "py-cli-0", "--listen", ep, "--mode", "lockstep"],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        controller = zenoh.open(rig_agent.zenoh_config([], [ep]))
        try:
            wait_alive(controller, "py-cli-0")
        finally:
            controller.close()
        proc.terminate()
        out, _ = proc.communicate(timeout=TIMEOUT_S)
        assert json.loads(out.strip().splitlines()[-1]) == {"rig": "py-cli-0", "steps": 0}
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(timeout=TIMEOUT_S)
