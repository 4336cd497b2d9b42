"""The Rigs service over a :class:`pamrc.transport.Transport`: listing and watching rigs
(and their pools), their live samples, control grants (:class:`Grant`), loads, resets and
single steps.

:class:`Rigs` keeps what one connection knows about rigs: their sensor names (so samples
carry them) and which rigs it acquired explicitly (``AcquireRig``), which a session's
:meth:`pamrc.Session.delete` leaves granted. :class:`pamrc.Client` offers these calls as
its own methods (``client.rigs()``, ``client.acquire(...)``, ...).
"""

from __future__ import annotations

import threading
from typing import Dict, Iterable, List, Optional, Set, Tuple, Union

from pamrc._check import whole, within
from pamrc._stream import Stream
from pamrc.errors import NotFound, PamrcError
from pamrc.models import RigChange, RigInfo, RigPool, RigState, Samples
from pamrc.transport import Transport
from pamrc.v1 import service_pb2 as pb

__all__ = ["Grant", "Rigs", "GRANT_TTL_RANGE_S"]

#: Range of a grant's time to live, s (``AcquireRigRequest.ttl_ms``: 100 .. 600000 ms).
GRANT_TTL_RANGE_S = (0.1, 600.0)


def _ttl_ms(ttl_s: Optional[float]) -> int:
    """``ttl_ms`` of a request: 0 (the server's default, 30 s) for ``None``."""
    if ttl_s is None:
        return 0
    lo, hi = GRANT_TTL_RANGE_S
    return int(round(within("ttl_s", ttl_s, lo, hi, "s", note="None: the server's default, 30 s") * 1000.0))


class Grant:
    """A control grant on a rig (``pamrc.v1.RigGrant``). As a context manager it releases
    the rig on exit::

        with client.acquire("sim-0", ttl_s=30) as grant:
            client.step_rig("sim-0", 0.3)
    """

    def __init__(self, rigs: Rigs, msg: pb.RigGrant) -> None:
        self._rigs = rigs
        #: The rig.
        self.rig_id: str = msg.rig_id
        #: Who holds it (this client's id).
        self.holder: str = msg.holder
        #: Time to live granted, ms.
        self.ttl_ms: int = msg.ttl_ms

    def renew(self, ttl_s: Optional[float] = None) -> Grant:
        """Extends the grant by ``ttl_s`` from now (default: the same ttl)
        (``Rigs.RenewRig``)."""
        g = self._rigs.renew(self.rig_id, ttl_s if ttl_s is not None else self.ttl_ms / 1000.0)
        self.ttl_ms = g.ttl_ms
        self.holder = g.holder
        return self

    def release(self) -> None:
        """Gives the rig back (``Rigs.ReleaseRig``)."""
        self._rigs.release(self.rig_id)

    def __enter__(self) -> Grant:
        return self

    def __exit__(self, *exc: object) -> None:
        self.release()

    def __repr__(self) -> str:
        return f"Grant(rig_id={self.rig_id!r}, holder={self.holder!r}, ttl_ms={self.ttl_ms})"


class Rigs:
    """The ``pamrc.v1.Rigs`` calls of one connection (see :class:`pamrc.Client` for each
    call's full description)."""

    def __init__(self, transport: Transport) -> None:
        #: The connection.
        self.transport = transport
        self._lock = threading.Lock()
        self._sensor_names: Dict[str, Tuple[str, ...]] = {}
        # Rigs acquired explicitly (AcquireRig) and not released since.
        self._acquired: Set[str] = set()

    def _learn(self, rig_id: str, names: Tuple[str, ...]) -> None:
        with self._lock:
            self._sensor_names[rig_id] = names

    def sensor_names(self, rig_id: str) -> Tuple[str, ...]:
        """The sensor names of ``rig_id`` as last seen (empty if never seen)."""
        with self._lock:
            return self._sensor_names.get(rig_id, ())

    def acquired(self, rig_id: str) -> bool:
        """Whether this connection acquired ``rig_id`` explicitly and has not released it."""
        with self._lock:
            return rig_id in self._acquired

    def list(self, *, timeout_s: Optional[float] = None) -> List[RigState]:
        """Every rig the server sees, with live status (``Rigs.ListRigs``)."""
        resp = self.transport.unary("Rigs", "ListRigs", pb.ListRigsRequest(), timeout_s=timeout_s)
        out = [RigState.from_proto(r) for r in resp.rigs]
        for r in out:
            self._learn(r.id, r.info.sensor_names)
        return out

    def pools(self, *, timeout_s: Optional[float] = None) -> List[RigPool]:
        """The server's pools of equivalent rigs, with their members and how many are free
        (``Rigs.ListRigs``)."""
        resp = self.transport.unary("Rigs", "ListRigs", pb.ListRigsRequest(), timeout_s=timeout_s)
        for r in resp.rigs:
            self._learn(r.info.id, tuple(s.name for s in r.info.sensors))
        return [RigPool.from_proto(p) for p in resp.pools]

    def get(self, rig_id: str, *, timeout_s: Optional[float] = None) -> RigState:
        """One rig's state (from ``Rigs.ListRigs``); :class:`pamrc.errors.NotFound` if
        the server does not know it."""
        rigs = self.list(timeout_s=timeout_s)
        for r in rigs:
            if r.id == rig_id:
                return r
        raise NotFound(
            f"unknown rig {rig_id!r}; known rigs: {', '.join(r.id for r in rigs) or 'none'}",
            method=Transport.method("Rigs", "ListRigs"),
        )

    def watch(self, *, idle_timeout_s: Optional[float] = None, timeout_s: Optional[float] = None) -> Stream[RigChange]:
        """Rigs appearing, disappearing, changing hands (``Rigs.WatchRigs``)."""

        def convert(m: pb.RigChange) -> RigChange:
            ch = RigChange.from_proto(m)
            self._learn(ch.rig.id, ch.rig.info.sensor_names)
            return ch

        return self.transport.stream(
            "Rigs",
            "WatchRigs",
            pb.WatchRigsRequest(),
            convert,
            timeout_s=timeout_s,
            idle_timeout_s=idle_timeout_s,
            api="Client.watch_rigs",
        )

    def stream_samples(
        self,
        rig_ids: Union[str, Iterable[str], None] = None,
        *,
        max_rate_hz: Optional[float] = None,
        idle_timeout_s: Optional[float] = None,
        timeout_s: Optional[float] = None,
    ) -> Stream[Samples]:
        """Sensor samples of the given rigs, all rigs for ``None`` (``Rigs.StreamSamples``)."""
        ids = [rig_ids] if isinstance(rig_ids, str) else list(rig_ids or [])
        with self._lock:
            known = set(self._sensor_names)
        if not known or any(i not in known for i in ids):
            try:
                self.list()
            except PamrcError:
                pass  # names are a convenience; the stream says what is wrong

        def convert(m: pb.RigSamples) -> Samples:
            return Samples.from_proto(
                m.samples, m.rig_id, m.skipped, self.sensor_names(m.rig_id), m.server_time_unix_ns, m.decimated
            )

        req = pb.StreamSamplesRequest(rig_ids=ids)
        if max_rate_hz is not None:
            req.max_rate_hz = float(max_rate_hz)
        return self.transport.stream(
            "Rigs",
            "StreamSamples",
            req,
            convert,
            timeout_s=timeout_s,
            idle_timeout_s=idle_timeout_s,
            api="Client.stream_samples",
        )

    def set_load(self, rig_id: str, load_n: float, *, timeout_s: Optional[float] = None) -> int:
        """A rig's external load from its next step; the step it applies from
        (``Rigs.SetLoad``)."""
        req = pb.SetLoadRequest(rig_id=rig_id, load_n=float(load_n))
        return int(self.transport.unary("Rigs", "SetLoad", req, timeout_s=timeout_s).from_seq)

    def acquire(self, rig_id: str, *, ttl_s: Optional[float] = None, timeout_s: Optional[float] = None) -> Grant:
        """Takes the control grant of a rig (``Rigs.AcquireRig``)."""
        req = pb.AcquireRigRequest(rig_id=rig_id, ttl_ms=_ttl_ms(ttl_s))
        resp = self.transport.unary("Rigs", "AcquireRig", req, timeout_s=timeout_s)
        with self._lock:
            self._acquired.add(rig_id)
        return Grant(self, resp)

    def renew(self, rig_id: str, ttl_s: Optional[float] = None, *, timeout_s: Optional[float] = None) -> Grant:
        """Extends this connection's grant on a rig (``Rigs.RenewRig``)."""
        req = pb.RenewRigRequest(rig_id=rig_id, ttl_ms=_ttl_ms(ttl_s))
        return Grant(self, self.transport.unary("Rigs", "RenewRig", req, timeout_s=timeout_s))

    def release(self, rig_id: str, *, reason: str = "", timeout_s: Optional[float] = None) -> None:
        """Gives a rig's grant back (``Rigs.ReleaseRig``)."""
        req = pb.ReleaseRigRequest(rig_id=rig_id, reason=reason)
        self.transport.unary("Rigs", "ReleaseRig", req, timeout_s=timeout_s)
        with self._lock:
            self._acquired.discard(rig_id)

    def release_unless_acquired(self, rig_ids: Iterable[str], *, timeout_s: Optional[float] = None) -> None:
        """Releases the rigs of ``rig_ids`` that this connection did not acquire explicitly
        (the grants a deleted session leaves its creator holding); a rig held by someone
        else by now, or gone, is skipped."""
        for rig in rig_ids:
            if self.acquired(rig):
                continue
            try:
                self.release(rig, timeout_s=timeout_s)
            except PamrcError:
                pass  # held by someone else by now, or gone: nothing of ours to release

    def reset(
        self,
        rig_id: str,
        seed: int = 0,
        *,
        tau_s: Optional[float] = None,
        load_n: Optional[float] = None,
        timeout_s: Optional[float] = None,
    ) -> RigInfo:
        """Restarts a simulated rig (``Rigs.ResetRig``); its info after the reset."""
        req = pb.ResetRigRequest(rig_id=rig_id, seed=whole("seed", seed))
        if tau_s is not None:
            req.tau_s = float(tau_s)
        if load_n is not None:
            req.load_n = float(load_n)
        resp = self.transport.unary("Rigs", "ResetRig", req, timeout_s=timeout_s)
        info = RigInfo.from_proto(resp.info)
        self._learn(info.id, info.sensor_names)
        return info

    def step(
        self,
        rig_id: str,
        pressure_mpa: float,
        *,
        load_n: Optional[float] = None,
        timeout_s: Optional[float] = None,
    ) -> Samples:
        """One lockstep step of a granted rig that no session uses (``Rigs.StepRig``)."""
        req = pb.StepRigRequest(rig_id=rig_id, pressure_mpa=float(pressure_mpa))
        if load_n is not None:
            req.load_n = float(load_n)
        resp = self.transport.unary("Rigs", "StepRig", req, timeout_s=timeout_s)
        return Samples.from_proto(resp.samples, rig_id, 0, self.sensor_names(rig_id))
