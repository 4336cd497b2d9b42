"""Hardware rig-agent template for the pamrc zenoh rig protocol.

A rig is a muscle on a bench. This agent puts yours on the network so that every pamrc
experiment runs against it unchanged. To connect hardware, fill in the two functions in the
"FILL IN" section below (``set_pressure`` and ``read_sensors``), set ``USE_FAKE_PLANT`` to
``False``, adjust the sensor list and limits, and run::

    python -m pamrc.rig_agent --id lab-pam-1 --connect tcp/<controller-or-router>:7447 --mode realtime

In a lab, through the lab router over mutual TLS (certificates from ``pamrc certs``, see
``deploy/README.md``)::

    python -m pamrc.rig_agent --id lab-pam-1 --mode realtime --zenoh-mode client \
        --connect tls/router.lab:7447 --zenoh-tls-ca pki/ca.crt \
        --zenoh-tls-cert pki/rig/lab-pam-1.crt --zenoh-tls-key pki/rig/lab-pam-1.key

Until then it drives a built-in fake plant (first-order pressure lag, spring-damper
length), so it runs anywhere. The protocol is ``proto/pamrc/v1/rig.proto``; the keys are
``{prefix}/rigs/{id}/{alive,info,lease,reset,command,samples,status}``.

Step semantics (paper Eq. 1-3): step ``n`` holds pressure ``u_n`` for ``tau``; the sensors are
read at ``t_n + k*tau/L``, ``k = 0..L-1``, the first read just before ``u_n`` takes effect.
The samples are published right after the last read, which leaves the controller
``tau/L`` to send the command of step ``n+1``.

Safety lives here, whatever the controller does: every command is clamped to
``[u_min, u_max]`` (flagged ``clamped``), non-finite values and out-of-range loads are
rejected, commands without the current lease are ignored (counted on ``status``), and in
realtime a watchdog drops to the safe pressure after ``--watchdog-steps`` steps without a
fresh command.
"""

from __future__ import annotations

import argparse
import json
import math
import secrets
import signal
import sys
import threading
import time
from dataclasses import dataclass
from typing import Callable, List, Optional, Sequence, Tuple

import zenoh

from pamrc.v1 import rig_pb2 as pb

# =====================================================================================
# FILL IN: your hardware. Everything below this section is the protocol and stays as is.
# =====================================================================================

#: Set to False once set_pressure and read_sensors talk to your valve and DAQ.
USE_FAKE_PLANT = True

#: The M sensor channels (name, unit), in the order read_sensors returns them.
SENSORS: List[Tuple[str, str]] = [("pressure", "MPa"), ("length", "mm"), ("load", "N")]

#: Commands outside [u_min, u_max] are clamped, MPa. Your valve's safe range.
PRESSURE_LIMITS_MPA = (0.0, 0.6)

#: Settable external load range, N (commands outside are rejected).
LOAD_LIMITS_N = (0.0, 400.0)


def set_pressure(pressure_mpa: float) -> None:
    """Command the valve to ``pressure_mpa`` (already clamped to PRESSURE_LIMITS_MPA).

    Replace the body with your valve driver, e.g. ``dac.write_volts(pressure_mpa * 10 / 0.6)``.
    Must return quickly (well under tau/L).
    """
    _PLANT.set_pressure(pressure_mpa)


def read_sensors() -> Sequence[float]:
    """Read every sensor once, now; return M floats in the order of SENSORS and their units.

    Replace the body with your DAQ reads, e.g. ``[adc.read(0) * 0.1, laser.mm(), cell.newtons()]``.
    Must return quickly (well under tau/L).
    """
    return _PLANT.read_sensors()


def set_load(load_n: float) -> None:
    """Optional: apply a new external load, N (a command's ``load_n``). Leave as is if your
    bench sets the load by hand; the agent still reports the load commanded."""
    _PLANT.load_n = load_n


# =====================================================================================
# Fake plant: runs the template without hardware.
# =====================================================================================


class FakePlant:
    """A toy muscle: pressure follows the valve with a first-order lag, the length is a
    spring-damper pulled by the pressure force against the load.

    ``dp/dt = (u - p) / tau_p``;
    ``m x'' = -k x - c x' - f_p p + load - load_0`` with ``length = l_0 + x``.
    Integrated up to ``clock()`` whenever it is touched (semi-implicit Euler, 1 ms steps).
    """

    TAU_P_S = 0.05
    MASS_KG = 1.0
    STIFFNESS_N_PER_MM = 50.0
    DAMPING_N_S_PER_MM = 1.5
    PRESSURE_FORCE_N_PER_MPA = 800.0
    REST_LENGTH_MM = 100.0
    REFERENCE_LOAD_N = 100.0
    DT_S = 1e-3

    def __init__(self, clock: Callable[[], float] = time.monotonic) -> None:
        self.clock = clock
        self.u_mpa = 0.0
        self.p_mpa = 0.0
        self.x_mm = 0.0
        self.v_mm_per_s = 0.0
        self.load_n = self.REFERENCE_LOAD_N
        self._t = clock()

    def _advance(self) -> None:
        now = self.clock()
        while self._t + 1e-12 < now:
            h = min(self.DT_S, now - self._t)
            self.p_mpa += (self.u_mpa - self.p_mpa) * (1.0 - math.exp(-h / self.TAU_P_S))
            force = (
                -self.STIFFNESS_N_PER_MM * self.x_mm
                - self.DAMPING_N_S_PER_MM * self.v_mm_per_s
                - self.PRESSURE_FORCE_N_PER_MPA * self.p_mpa
                + (self.load_n - self.REFERENCE_LOAD_N)
            )
            self.v_mm_per_s += h * force / self.MASS_KG
            self.x_mm += h * self.v_mm_per_s
            self._t += h

    def set_pressure(self, pressure_mpa: float) -> None:
        self._advance()
        self.u_mpa = pressure_mpa

    def read_sensors(self) -> List[float]:
        self._advance()
        return [self.p_mpa, self.REST_LENGTH_MM + self.x_mm, self.load_n]

    def restart(self, clock: Callable[[], float]) -> None:
        self.__init__(clock)  # type: ignore[misc]


_PLANT = FakePlant()


# =====================================================================================
# Clocks: real time, or simulated time for a fake plant in lockstep.
# =====================================================================================


class RealClock:
    """Wall-clock time; ``sleep_until`` really waits."""

    def __init__(self, stop: threading.Event) -> None:
        self._stop = stop

    def now(self) -> float:
        return time.monotonic()

    def sleep_until(self, t: float) -> bool:
        """Waits until ``t``; False if the agent is stopping."""
        left = t - time.monotonic()
        if left > 0:
            return not self._stop.wait(left)
        return not self._stop.is_set()


class SimClock:
    """Simulated time: ``sleep_until`` jumps. Lockstep on the fake plant runs as fast as the
    CPU allows and is deterministic."""

    def __init__(self) -> None:
        self._t = 0.0

    def now(self) -> float:
        return self._t

    def sleep_until(self, t: float) -> bool:
        self._t = max(self._t, t)
        return True


# =====================================================================================
# Protocol
# =====================================================================================

MIN_TTL_MS = 100
MAX_TTL_MS = 60_000
DEFAULT_TTL_MS = 5_000
HEARTBEAT_S = 1.0
HOUSEKEEPING_S = 0.05


@dataclass
class Lease:
    id: int
    holder: str
    expires: float
    ttl_ms: int


@dataclass
class Pending:
    seq: int
    pressure_mpa: float
    clamped: bool
    load_n: Optional[float]


class Topics:
    """The rig's keys (as in ``crates/pamrc-rig/src/topics.rs``)."""

    def __init__(self, prefix: str, rig: str) -> None:
        if not rig or any(c in rig for c in "/*$#? "):
            raise ValueError(f"bad rig id {rig!r}: use letters, digits, '-', '_' and '.'")
        base = f"{prefix}/rigs/{rig}"
        self.alive = f"{base}/alive"
        self.info = f"{base}/info"
        self.lease = f"{base}/lease"
        self.reset = f"{base}/reset"
        self.command = f"{base}/command"
        self.samples = f"{base}/samples"
        self.status = f"{base}/status"


def validate(cmd: pb.Command) -> Tuple[float, bool]:
    """Clamps the pressure, rejects non-finite values and out-of-range loads (ValueError)."""
    u = cmd.pressure_mpa
    if not math.isfinite(u):
        raise ValueError(f"pressure must be a finite number of MPa, got {u}")
    if cmd.HasField("load_n"):
        lo, hi = LOAD_LIMITS_N
        f = cmd.load_n
        if not math.isfinite(f) or f < lo or f > hi:
            raise ValueError(f"load must be a finite number of N within [{lo}, {hi}], got {f}")
    u_min, u_max = PRESSURE_LIMITS_MPA
    applied = min(max(u, u_min), u_max)
    return applied, applied != u


class RigAgent:
    """Serves one rig (your hardware, or the fake plant) over zenoh until :meth:`close`."""

    def __init__(
        self,
        session: zenoh.Session,
        rig_id: str,
        *,
        prefix: str = "pamrc",
        realtime: bool = True,
        tau_s: float = 0.1,
        subsamples: int = 5,
        watchdog_steps: int = 5,
        safe_pressure_mpa: Optional[float] = None,
    ) -> None:
        if not (tau_s > 0 and math.isfinite(tau_s)):
            raise ValueError(f"tau_s must be > 0, got {tau_s}")
        if subsamples < 1:
            raise ValueError(f"subsamples must be >= 1, got {subsamples}")
        u_min, u_max = PRESSURE_LIMITS_MPA
        safe = u_min if safe_pressure_mpa is None else safe_pressure_mpa
        if not (u_min <= safe <= u_max):
            raise ValueError(f"safe pressure must lie within [{u_min}, {u_max}] MPa, got {safe}")
        self.rig_id = rig_id
        self.realtime = realtime
        self.tau_s = tau_s
        self.subsamples = subsamples
        self.watchdog_steps = watchdog_steps
        self.safe_pressure_mpa = safe
        self.topics = Topics(prefix, rig_id)
        self._stop = threading.Event()
        # Simulated time only for the fake plant in lockstep; hardware always runs on the wall clock.
        self.clock = SimClock() if (USE_FAKE_PLANT and not realtime) else RealClock(self._stop)
        if USE_FAKE_PLANT:
            _PLANT.restart(self.clock.now)
        # Re-entrant: a lockstep step runs inside the command callback, which holds it.
        self._lock = threading.RLock()
        self._lease: Optional[Lease] = None
        self._counters = pb.RigCounters()
        self._next_seq = 0
        self._pressure_mpa = safe
        self._load_n = FakePlant.REFERENCE_LOAD_N
        self._pending: Optional[Pending] = None
        self._missed = 0
        self._tripped = False
        self._started = time.monotonic()
        self._t_sim0 = self.clock.now()
        set_pressure(safe)

        self.session = session
        t = self.topics
        self._samples_pub = session.declare_publisher(
            t.samples, congestion_control=zenoh.CongestionControl.BLOCK, priority=zenoh.Priority.DATA_HIGH
        )
        # Status events (rejections a controller waits for, lease changes, watchdog trips)
        # must not drop; heartbeats are telemetry and may.
        self._status_pub = session.declare_publisher(t.status, congestion_control=zenoh.CongestionControl.BLOCK)
        self._heartbeat_pub = session.declare_publisher(t.status, congestion_control=zenoh.CongestionControl.DROP)
        self._entities = [
            session.declare_queryable(t.info, self._on_info),
            session.declare_queryable(t.lease, self._on_lease),
            session.declare_queryable(t.reset, self._on_reset),
            session.declare_subscriber(t.command, self._on_command),
        ]
        self._threads = [threading.Thread(target=self._housekeeping, name="rig-housekeeping", daemon=True)]
        if realtime:
            self._threads.append(threading.Thread(target=self._clock_loop, name="rig-clock", daemon=True))
        for th in self._threads:
            th.start()
        # Last: once a controller sees the rig alive, everything above is declared.
        self._token = session.liveliness().declare_token(t.alive)

    # ---- info ---------------------------------------------------------------------

    def info(self) -> pb.RigInfo:
        holder, remaining_ms = self._lease_state()
        u_min, u_max = PRESSURE_LIMITS_MPA
        f_min, f_max = LOAD_LIMITS_N
        return pb.RigInfo(
            id=self.rig_id,
            kind=pb.RIG_KIND_HARDWARE,
            sensors=[pb.SensorInfo(name=n, unit=u) for n, u in SENSORS],
            tau_s=self.tau_s,
            subsamples=self.subsamples,
            pressure_min_mpa=u_min,
            pressure_max_mpa=u_max,
            load_min_n=f_min,
            load_max_n=f_max,
            timing=pb.TIMING_MODE_REALTIME if self.realtime else pb.TIMING_MODE_LOCKSTEP,
            safe_pressure_mpa=self.safe_pressure_mpa,
            watchdog_steps=self.watchdog_steps,
            protocol_version=pb.RIG_PROTOCOL_VERSION_1,
            reset_supported=False,
            lease_holder=holder,
            lease_remaining_ms=remaining_ms,
        )

    def _lease_state(self) -> Tuple[str, int]:
        """The lease now (holder, ms left), for ``info``: every controller learns who
        commands the rig."""
        now = time.monotonic()
        with self._lock:
            lease = self._lease if self._lease and self._lease.expires > now else None
            if lease is None:
                return "", 0
            return lease.holder, int((lease.expires - now) * 1000)

    def counters(self) -> pb.RigCounters:
        with self._lock:
            c = pb.RigCounters()
            c.CopyFrom(self._counters)
            return c

    def _on_info(self, query: zenoh.Query) -> None:
        query.reply(query.key_expr, self.info().SerializeToString())

    # ---- status -------------------------------------------------------------------

    def _status(self, event: int, seq: int = 0, detail: str = "", lease_id: int = 0) -> pb.RigStatus:
        """Builds a status message (call with the lock held)."""
        now = time.monotonic()
        lease = self._lease if self._lease and self._lease.expires > now else None
        st = pb.RigStatus(
            event=event,
            event_seq=seq,
            detail=detail,
            lease_holder=lease.holder if lease else "",
            next_seq=self._next_seq,
            watchdog_tripped=self._tripped,
            pressure_mpa=self._pressure_mpa,
            uptime_s=now - self._started,
            event_lease_id=lease_id,
        )
        st.counters.CopyFrom(self._counters)
        return st

    def _publish_status(self, status: Sequence[pb.RigStatus]) -> None:
        for st in status:
            pub = self._heartbeat_pub if st.event == pb.RIG_EVENT_HEARTBEAT else self._status_pub
            pub.put(st.SerializeToString())

    def _expire(self, now: float) -> List[pb.RigStatus]:
        if self._lease is not None and self._lease.expires <= now:
            gone = self._lease
            self._lease = None
            return [self._status(pb.RIG_EVENT_LEASE_EXPIRED, 0, f"lease of {gone.holder} expired", gone.id)]
        return []

    def _is_current(self, lease_id: int, now: float) -> bool:
        return lease_id != 0 and self._lease is not None and self._lease.id == lease_id and self._lease.expires > now

    # ---- lease --------------------------------------------------------------------

    def _on_lease(self, query: zenoh.Query) -> None:
        req = pb.LeaseRequest()
        reply = pb.LeaseReply()
        status: List[pb.RigStatus] = []
        try:
            req.ParseFromString(query.payload.to_bytes() if query.payload is not None else b"")
        except Exception as e:  # noqa: BLE001 - any decode failure is the sender's
            reply.reason = f"cannot decode LeaseRequest: {e}"
            query.reply(query.key_expr, reply.SerializeToString())
            return
        now = time.monotonic()
        with self._lock:
            status += self._expire(now)
            ttl = DEFAULT_TTL_MS if req.ttl_ms == 0 else min(max(req.ttl_ms, MIN_TTL_MS), MAX_TTL_MS)
            if req.action == pb.LEASE_ACTION_ACQUIRE:
                if not req.holder:
                    reply.reason = "holder is empty: name the controller asking for the lease"
                elif self._lease is not None:
                    left = int((self._lease.expires - now) * 1000)
                    reply.reason = f"lease held by {self._lease.holder} for another {left} ms"
                    # As the proto says: the current holder and what is left of its lease.
                    reply.holder, reply.ttl_ms = self._lease.holder, max(left, 0)
                else:
                    lease_id = 0
                    while lease_id == 0:
                        lease_id = secrets.randbits(64)
                    self._lease = Lease(lease_id, req.holder, now + ttl / 1000.0, ttl)
                    reply.granted, reply.lease_id, reply.ttl_ms = True, lease_id, ttl
                    status.append(self._status(pb.RIG_EVENT_LEASE_ACQUIRED, 0, f"lease acquired by {req.holder}"))
            elif req.action == pb.LEASE_ACTION_RENEW:
                if self._is_current(req.lease_id, now) and self._lease is not None:
                    self._lease.expires = now + ttl / 1000.0
                    self._lease.ttl_ms = ttl
                    reply.granted, reply.lease_id, reply.ttl_ms = True, req.lease_id, ttl
                else:
                    reply.reason = f"lease {req.lease_id} is not the current lease: acquire a new one"
            elif req.action == pb.LEASE_ACTION_RELEASE:
                if self._is_current(req.lease_id, now) and self._lease is not None:
                    holder = self._lease.holder
                    self._lease = None
                    reply.granted = True
                    status.append(self._status(pb.RIG_EVENT_LEASE_RELEASED, 0, f"lease released by {holder}"))
                else:
                    reply.reason = f"lease {req.lease_id} is not the current lease: acquire a new one"
            else:
                reply.reason = f"action must be ACQUIRE, RENEW or RELEASE, got {req.action}"
            if not reply.granted and self._lease is not None:
                reply.ttl_ms = max(0, int((self._lease.expires - now) * 1000))
            reply.holder = self._lease.holder if self._lease else ""
            reply.next_seq = self._next_seq
            reply.epoch = 0
        query.reply(query.key_expr, reply.SerializeToString())
        self._publish_status(status)

    def _on_reset(self, query: zenoh.Query) -> None:
        # Hardware cannot restart its state or its noise: resets are refused.
        reply = pb.ResetReply(
            outcome=pb.RESET_OUTCOME_UNSUPPORTED,
            reason=f"rig {self.rig_id} does not support resets (hardware)",
            next_seq=self._next_seq,
        )
        reply.info.CopyFrom(self.info())
        query.reply(query.key_expr, reply.SerializeToString())

    # ---- commands and steps -------------------------------------------------------

    def _on_command(self, sample: zenoh.Sample) -> None:
        cmd = pb.Command()
        try:
            cmd.ParseFromString(sample.payload.to_bytes())
        except Exception:  # noqa: BLE001 - an undecodable command is dropped
            return
        now = time.monotonic()
        with self._lock:
            status = self._expire(now)
            samples = None
            if not self._is_current(cmd.lease_id, now):
                self._counters.unleased += 1
                detail = (
                    f"command seq {cmd.seq} ignored: lease {cmd.lease_id} is not the current lease; "
                    "acquire the lease first"
                )
                status.append(self._status(pb.RIG_EVENT_COMMAND_UNLEASED, cmd.seq, detail, cmd.lease_id))
            else:
                try:
                    u, clamped = validate(cmd)
                except ValueError as e:
                    self._counters.rejected += 1
                    status.append(self._status(pb.RIG_EVENT_COMMAND_REJECTED, cmd.seq, f"command seq {cmd.seq} rejected: {e}"))
                else:
                    load = cmd.load_n if cmd.HasField("load_n") else None
                    pending = Pending(cmd.seq, u, clamped, load)
                    if not self.realtime:
                        if cmd.seq != self._next_seq:
                            self._counters.rejected += 1
                            detail = f"command seq {cmd.seq} rejected: lockstep expects seq {self._next_seq} next"
                            status.append(self._status(pb.RIG_EVENT_COMMAND_REJECTED, cmd.seq, detail))
                        else:
                            t_n = self._t_sim0 + cmd.seq * self.tau_s
                            samples = self._step(pending, False, t_n)
                    elif cmd.seq < self._next_seq:
                        self._counters.late_commands += 1
                        detail = (
                            f"command seq {cmd.seq} arrived after its step boundary "
                            f"(next step is {self._next_seq}); dropped"
                        )
                        status.append(self._status(pb.RIG_EVENT_COMMAND_LATE, cmd.seq, detail))
                    elif self._pending is None or self._pending.seq <= cmd.seq:
                        self._pending = pending
        self._publish_status(status)
        if samples is not None:
            self._samples_pub.put(samples.SerializeToString())

    def _step(self, p: Pending, late: bool, t_n: float) -> pb.StepSamples:
        """Takes one step starting at ``t_n`` on the agent's clock: reads sub-sample 0, applies
        the pressure, reads sub-samples 1..L-1 at ``t_n + k tau / L``."""
        if p.load_n is not None:
            self._load_n = p.load_n
            set_load(p.load_n)
        delta = self.tau_s / self.subsamples
        values: List[float] = []
        m = len(SENSORS)
        for k in range(self.subsamples):
            if k > 0 and not self.clock.sleep_until(t_n + k * delta):
                break
            row = [float(v) for v in read_sensors()]
            if len(row) != m:
                raise RuntimeError(f"read_sensors returned {len(row)} values, SENSORS lists {m}")
            values.extend(row)
            if k == 0:
                set_pressure(p.pressure_mpa)
        with self._lock:
            self._pressure_mpa = p.pressure_mpa
            self._next_seq = max(self._next_seq, p.seq + 1)
            self._counters.steps += 1
            if p.clamped:
                self._counters.clamped += 1
        return pb.StepSamples(
            seq=p.seq,
            t_s=p.seq * self.tau_s,
            applied_pressure_mpa=p.pressure_mpa,
            load_n=self._load_n,
            sensors=m,
            subsamples=len(values) // m,
            values=values,
            clamped=p.clamped,
            late=late,
            epoch=0,
        )

    def _clock_loop(self) -> None:
        """Realtime: a step boundary every tau on the wall clock."""
        t0 = time.monotonic()
        n_local = 0
        while not self._stop.is_set():
            t_n = t0 + n_local * self.tau_s
            if not self.clock.sleep_until(t_n):
                return
            now = time.monotonic()
            if now - t_n > self.tau_s:
                # Fell more than a step behind (the host stalled): resynchronise.
                t0 = now - n_local * self.tau_s
                t_n = now
            with self._lock:
                status = self._expire(now)
                n = self._next_seq
                fresh = self._pending if (self._pending and self._pending.seq == n) else None
                if self._pending is not None and self._pending.seq <= n:
                    self._pending = None
                leased = self._lease is not None
                if fresh is not None:
                    self._missed = 0
                    if self._tripped:
                        self._tripped = False
                        status.append(self._status(pb.RIG_EVENT_WATCHDOG_CLEARED, n, f"fresh command for step {n}: following commands again"))
                    p, late = fresh, False
                else:
                    self._missed += 1
                    if leased:
                        self._counters.late_steps += 1
                    k = self.watchdog_steps
                    if k > 0 and self._missed >= k and not self._tripped:
                        self._tripped = True
                        self._counters.watchdog_trips += 1
                        self._pressure_mpa = self.safe_pressure_mpa
                        detail = f"no fresh command for {self._missed} steps: holding the safe pressure {self.safe_pressure_mpa} MPa"
                        status.append(self._status(pb.RIG_EVENT_WATCHDOG_TRIPPED, n, detail))
                    u = self.safe_pressure_mpa if self._tripped else self._pressure_mpa
                    p, late = Pending(n, u, False, None), leased
                # Step n has started: from now on a command for it is late.
                self._next_seq = n + 1
            self._publish_status(status)
            # The step itself (reads spread over the step) runs outside the lock, so commands
            # for the next step are accepted meanwhile.
            samples = self._step_unlocked(p, late, t_n)
            if samples is not None:
                self._samples_pub.put(samples.SerializeToString())
            n_local += 1

    def _step_unlocked(self, p: Pending, late: bool, t_n: float) -> Optional[pb.StepSamples]:
        try:
            samples = self._step(p, late, t_n)
        except Exception as e:  # noqa: BLE001 - a hardware failure is reported, not fatal
            with self._lock:
                self._counters.faults += 1
                self._next_seq = p.seq + 1
                st = self._status(pb.RIG_EVENT_FAULT, p.seq, f"step {p.seq} failed: {e}")
            self._publish_status([st])
            return None
        return samples

    def _housekeeping(self) -> None:
        next_beat = time.monotonic()
        while not self._stop.wait(HOUSEKEEPING_S):
            now = time.monotonic()
            with self._lock:
                status = self._expire(now)
                if now >= next_beat:
                    next_beat = now + HEARTBEAT_S
                    status.append(self._status(pb.RIG_EVENT_HEARTBEAT))
            self._publish_status(status)

    def close(self) -> None:
        """Takes the rig off the network (token first) and stops its threads."""
        self._token.undeclare()
        self._stop.set()
        for th in self._threads:
            th.join(timeout=2.0)
        for e in self._entities:
            e.undeclare()
        set_pressure(self.safe_pressure_mpa)


class ConfigError(ValueError):
    """A zenoh configuration that cannot work, with what to fix."""


def tls_settings(ca: Optional[str], cert: Optional[str], key: Optional[str]) -> Optional[dict]:
    """The ``transport/link/tls`` settings of the TLS flags (None when none is given): the lab
    CA alone, or mutual TLS with this rig's certificate and key (from ``pamrc certs``)."""
    if cert is not None and key is None:
        raise ConfigError("--zenoh-tls-cert needs its private key: add --zenoh-tls-key FILE")
    if key is not None and cert is None:
        raise ConfigError("--zenoh-tls-key needs its certificate: add --zenoh-tls-cert FILE")
    if ca is None:
        if cert is not None:
            raise ConfigError("--zenoh-tls-cert needs the lab CA that signed the router's certificate: add --zenoh-tls-ca ca.crt")
        return None
    for what, path in (("CA certificate", ca), ("certificate", cert), ("private key", key)):
        if path is not None:
            try:
                with open(path, "rb"):
                    pass
            except OSError as e:
                raise ConfigError(f"TLS {what} {path}: {e.strerror}") from None
    tls: dict = {"root_ca_certificate": ca, "enable_mtls": cert is not None}
    if cert is not None:
        tls.update(
            listen_certificate=cert, listen_private_key=key, connect_certificate=cert, connect_private_key=key
        )
    return tls


def _endpoints(conf: zenoh.Config, key: str) -> List[str]:
    def collect(v: object, out: List[str]) -> None:
        if isinstance(v, str):
            out.append(v)
        elif isinstance(v, list):
            for x in v:
                collect(x, out)
        elif isinstance(v, dict):
            for x in v.values():
                collect(x, out)

    out: List[str] = []
    try:
        collect(json.loads(conf.get_json(key)), out)
    except Exception:  # a key zenoh does not know: no endpoints
        pass
    return out


def zenoh_config(
    listen: Sequence[str],
    connect: Sequence[str],
    mode: str = "peer",
    *,
    config_file: Optional[str] = None,
    tls: Optional[dict] = None,
) -> zenoh.Config:
    """An explicit zenoh configuration: listen only where told, no multicast scouting, no
    gossip, 1 s link lease (a vanished rig is noticed within 2 s). With ``config_file`` (a
    zenoh JSON5 file) the file stands and only the mode, the endpoints given and ``tls``
    are set over it, as ``pamrc rig sim --zenoh-config`` does."""
    if config_file is not None:
        conf = zenoh.Config.from_file(config_file)
        conf.insert_json5("mode", json.dumps(mode))
        if listen:
            conf.insert_json5("listen/endpoints", json.dumps(list(listen)))
        if connect:
            conf.insert_json5("connect/endpoints", json.dumps(list(connect)))
    else:
        conf = zenoh.Config()
        conf.insert_json5("mode", json.dumps(mode))
        conf.insert_json5("listen/endpoints", json.dumps(list(listen)))
        conf.insert_json5("connect/endpoints", json.dumps(list(connect)))
        conf.insert_json5("scouting/multicast/enabled", "false")
        conf.insert_json5("scouting/gossip/enabled", "false")
        conf.insert_json5("transport/link/tx/lease", "1000")
        conf.insert_json5("transport/link/tx/keep_alive", "4")
    if tls is not None:
        for k, v in tls.items():
            conf.insert_json5(f"transport/link/tls/{k}", json.dumps(v))
    endpoints = _endpoints(conf, "listen/endpoints") + _endpoints(conf, "connect/endpoints")
    tls_endpoints = [e for e in endpoints if e.startswith("tls/")]
    has_ca = conf.get_json("transport/link/tls/root_ca_certificate") not in ("null", "")
    if tls_endpoints and not has_ca:
        raise ConfigError(
            f"endpoint {tls_endpoints[0]} uses TLS but no CA certificate is given: pass the lab CA (--zenoh-tls-ca ca.crt)"
        )
    if tls is not None and not tls_endpoints:
        raise ConfigError(
            f"TLS options are given but no endpoint uses TLS ({', '.join(endpoints) or 'no endpoints at all'}): "
            "write the endpoints as tls/HOST:PORT"
        )
    return conf


def main(argv: Optional[Sequence[str]] = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m pamrc.rig_agent", description="pamrc hardware rig agent (template)")
    parser.add_argument("--id", required=True, help="rig id, unique on the network")
    parser.add_argument("--listen", action="append", default=[], metavar="ENDPOINT", help="e.g. tcp/127.0.0.1:7447")
    parser.add_argument("--connect", action="append", default=[], metavar="ENDPOINT", help="e.g. tcp/192.0.2.10:7447")
    parser.add_argument("--zenoh-mode", choices=["peer", "client"], default="peer")
    parser.add_argument("--zenoh-config", metavar="FILE", help="a zenoh JSON5 configuration; the flags here override it")
    parser.add_argument("--zenoh-tls-ca", metavar="FILE", help="the lab CA certificate (pamrc certs init): the only one trusted")
    parser.add_argument("--zenoh-tls-cert", metavar="FILE", help="this rig's certificate (pamrc certs issue DIR ID --role rig)")
    parser.add_argument("--zenoh-tls-key", metavar="FILE", help="this rig's private key")
    parser.add_argument("--mode", choices=["realtime", "lockstep"], default="realtime", help="timing mode")
    parser.add_argument("--prefix", default="pamrc")
    parser.add_argument("--tau-s", type=float, default=0.1, help="input interval tau, s")
    parser.add_argument("--subsamples", type=int, default=5, help="L, reads per step")
    parser.add_argument("--watchdog-steps", type=int, default=5, help="realtime: missed steps before the safe pressure (0 = off)")
    parser.add_argument("--safe-pressure-mpa", type=float, default=None, help="default: u_min")
    args = parser.parse_args(argv)
    try:
        tls = tls_settings(args.zenoh_tls_ca, args.zenoh_tls_cert, args.zenoh_tls_key)
        conf = zenoh_config(args.listen, args.connect, args.zenoh_mode, config_file=args.zenoh_config, tls=tls)
    except ConfigError as e:
        parser.error(str(e))
    session = zenoh.open(conf)
    agent = RigAgent(
        session,
        args.id,
        prefix=args.prefix,
        realtime=args.mode == "realtime",
        tau_s=args.tau_s,
        subsamples=args.subsamples,
        watchdog_steps=args.watchdog_steps,
        safe_pressure_mpa=args.safe_pressure_mpa,
    )
    print(f"pamrc.rig_agent: serving {args.id} ({args.mode}, fake plant: {USE_FAKE_PLANT})", file=sys.stderr, flush=True)
    done = threading.Event()
    signal.signal(signal.SIGTERM, lambda *_: done.set())
    signal.signal(signal.SIGINT, lambda *_: done.set())
    while not done.wait(0.5):
        pass
    agent.close()
    print(json.dumps({"rig": args.id, "steps": agent.counters().steps}), flush=True)
    session.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
