"""Sessions: a reservoir run on one or more rigs, steered from Python while the loop runs
server-side (:class:`Session`), and whole protocols run server-side
(:class:`ProtocolRun`).

Phases queue on the server and run one after the other; methods that queue a phase
(:meth:`Session.washout`, :meth:`Session.collect`, :meth:`Session.drive`, ...) wait for
it to end by default (``wait=False`` returns as soon as it is queued, e.g. to switch the
mode or the load while it runs).

A wait that runs past its ``timeout_s`` raises :class:`pamrc.errors.DeadlineExceeded`,
but only the wait ends: the phases keep running on the server. The error says how to stop
them (:meth:`Session.stop`) or to wait for them again.

A session calls the server through a :class:`pamrc.transport.Transport`; its readout,
analysis and recording through :mod:`pamrc.readouts`, :mod:`pamrc.analysis_service` and
:mod:`pamrc.recording`, and it hands back the grants of its rigs through
:class:`pamrc.rigs.Rigs` (the connection's, so that rigs acquired explicitly stay granted).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Dict, Iterable, Iterator, List, Optional, Tuple, Union, overload

import numpy as np

from pamrc import analysis_service, readouts
from pamrc._check import whole
from pamrc._stream import Stream
from pamrc.errors import DeadlineExceeded, InvalidArgument, NotFound, PamrcError, ProtocolError
from pamrc.models import (
    Bifurcation,
    BifurcationKind,
    Finished,
    FloatArray,
    IpcResult,
    Notice,
    PhaseDone,
    PhaseKind,
    PhaseResult,
    Progress,
    ProtocolEvent,
    Readout,
    RunResult,
    SessionChange,
    SessionInfo,
    SessionState,
    Started,
    StepEvent,
    TrainResult,
    Visibility,
    protocol_event_from_proto,
)
from pamrc.phases import (
    LoadSchedule,
    Online,
    Phase,
    RidgeLike,
    RigLoadsLike,
    SignalLike,
    Target,
    check_ramp,
    phases_proto,
    ridge_proto,
    rig_loads_proto,
    rig_loads_tuple,
)
from pamrc.readouts import ReadoutLike
from pamrc.recording import Recording
from pamrc.rigs import Rigs
from pamrc.settings import SessionSettings
from pamrc.transport import Transport
from pamrc.v1 import service_pb2 as pb

__all__ = [
    "Session",
    "ProtocolRun",
    "ProtocolResult",
    "StepTable",
    "create_session",
    "get_session",
    "list_sessions",
    "watch_sessions",
    "run_protocol",
]


def create_session(
    transport: Transport, settings: SessionSettings, *, rigs: Optional[Rigs] = None, timeout_s: Optional[float] = None
) -> Session:
    """Creates a session with ``settings`` (``Sessions.CreateSession``); ``rigs`` as in
    :class:`Session`."""
    resp = transport.unary("Sessions", "CreateSession", settings.to_proto(), timeout_s=timeout_s)
    return Session(transport, SessionInfo.from_proto(resp), rigs=rigs)


def run_protocol(
    transport: Transport,
    phases: Iterable[Phase],
    settings: SessionSettings,
    *,
    stream_steps: bool = False,
    include_state: bool = False,
    idle_timeout_s: Optional[float] = None,
    timeout_s: Optional[float] = None,
    rigs: Optional[Rigs] = None,
) -> ProtocolRun:
    """Runs ``phases`` server-side on a new session with ``settings``
    (``Sessions.RunProtocol``; arguments as :meth:`pamrc.Client.run_protocol`)."""
    req = pb.RunProtocolRequest(
        phases=phases_proto(phases), stream_steps=bool(stream_steps), include_state=bool(include_state)
    )
    req.session.CopyFrom(settings.to_proto())
    return ProtocolRun(transport, req, idle_timeout_s, timeout_s, rigs=rigs)


def get_session(transport: Transport, session_id: str, *, timeout_s: Optional[float] = None) -> SessionInfo:
    """A session's current info (``Sessions.GetSession``)."""
    req = pb.GetSessionRequest(session_id=session_id)
    return SessionInfo.from_proto(transport.unary("Sessions", "GetSession", req, timeout_s=timeout_s))


def list_sessions(transport: Transport, *, timeout_s: Optional[float] = None) -> List[SessionInfo]:
    """Every session on the server (``Sessions.ListSessions``)."""
    resp = transport.unary("Sessions", "ListSessions", pb.ListSessionsRequest(), timeout_s=timeout_s)
    return [SessionInfo.from_proto(s) for s in resp.sessions]


def watch_sessions(
    transport: Transport, *, idle_timeout_s: Optional[float] = None, timeout_s: Optional[float] = None
) -> Stream[SessionChange]:
    """Session state changes, the current sessions first (``Sessions.WatchSessions``)."""
    return transport.stream(
        "Sessions",
        "WatchSessions",
        pb.WatchSessionsRequest(),
        SessionChange.from_proto,
        timeout_s=timeout_s,
        idle_timeout_s=idle_timeout_s,
        api="Client.watch_sessions",
    )


class Session:
    """A session on the server (see :meth:`pamrc.Client.create_session`).

    As a context manager the session is deleted (its rigs released, its recording
    finished) when the block ends.

    ``rigs`` is the connection's :class:`pamrc.rigs.Rigs` (which rigs it acquired
    explicitly: :meth:`delete` leaves those granted); by default one of its own.
    """

    def __init__(self, transport: Transport, info: SessionInfo, *, rigs: Optional[Rigs] = None) -> None:
        self._transport = transport
        self._rigs = rigs if rigs is not None else Rigs(transport)
        #: The last :class:`SessionInfo` the server sent (refresh with :meth:`refresh`).
        self.info = info

    # -- identity ---------------------------------------------------------------------

    @property
    def id(self) -> str:
        """The session id."""
        return self.info.session_id

    @property
    def rig_ids(self) -> Tuple[str, ...]:
        """The rigs, in state order."""
        return self.info.rig_ids

    @property
    def recording_id(self) -> str:
        """The recording's id (empty unless created with ``record=True``)."""
        return self.info.recording_id

    def __repr__(self) -> str:
        i = self.info
        return f"Session({i.session_id!r}, rigs={list(i.rig_ids)}, state={i.state.name}, steps={i.steps})"

    def __enter__(self) -> Session:
        return self

    def __exit__(self, *exc: object) -> None:
        try:
            self.delete()
        except NotFound:
            pass

    def refresh(self, *, timeout_s: Optional[float] = None) -> SessionInfo:
        """Fetches the session's current info (``Sessions.GetSession``)."""
        self.info = get_session(self._transport, self.id, timeout_s=timeout_s)
        return self.info

    # -- phases -----------------------------------------------------------------------

    def run(
        self, phases: Union[Phase, List[Phase]], *, wait: bool = True, timeout_s: Optional[float] = None
    ) -> RunResult:
        """Queues phases (``Sessions.Run``); with ``wait``, returns when they have ended,
        with their results.

        With ``wait``, :class:`pamrc.errors.DeadlineExceeded` after ``timeout_s``
        (default the client's ``wait_timeout_s``) ends the wait, not the phases: they keep
        running on the server until they end or :meth:`stop` stops them."""
        ps = [phases] if isinstance(phases, Phase) else list(phases)
        req = pb.RunRequest(session_id=self.id, phases=phases_proto(ps), wait=bool(wait))
        t = self._transport.timeout(timeout_s, wait=bool(wait))
        try:
            resp = self._transport.unary("Sessions", "Run", req, timeout_s=t)
        except DeadlineExceeded as e:
            if not wait:
                raise
            raise self._still_running(e, t, "the phases") from None
        result = RunResult.from_proto(resp)
        self.info = result.session
        return result

    def _still_running(self, e: DeadlineExceeded, timeout_s: float, what: str) -> DeadlineExceeded:
        """The error of a wait that ran out: ``what`` goes on on the server."""
        return DeadlineExceeded(
            f"session {self.id}: {what} did not end within timeout_s = {timeout_s:g} s ({e.message}). Only the "
            f"wait ended: {what} keep running on the server. Stop them with session.stop() (the session stays); "
            "to wait for them, poll session.refresh() until its state is no longer RUNNING, or follow "
            "session.steps(); pass a larger timeout_s (or wait=False) next time",
            method=e.method,
            code=e.code,
        )

    def washout(
        self,
        signal: SignalLike,
        steps: int,
        *,
        offset: int = 0,
        load: Union[LoadSchedule, float, None] = None,
        rig_loads: Optional[RigLoadsLike] = None,
        label: str = "",
        wait: bool = True,
        timeout_s: Optional[float] = None,
    ) -> RunResult:
        """Drives open loop with ``signal`` for ``steps`` steps, collecting nothing.
        ``load`` applies to every rig, ``rig_loads`` (``{rig_id: load}``) to single rigs
        instead (see :meth:`pamrc.Phase.washout`)."""
        return self.run(
            Phase.washout(signal, steps, offset=offset, load=load, rig_loads=rig_loads, label=label),
            wait=wait,
            timeout_s=timeout_s,
        )

    def collect(
        self,
        signal: SignalLike,
        steps: int,
        *,
        target: Optional[Target] = None,
        offset: int = 0,
        load: Union[LoadSchedule, float, None] = None,
        rig_loads: Optional[RigLoadsLike] = None,
        label: str = "",
        wait: bool = True,
        timeout_s: Optional[float] = None,
    ) -> RunResult:
        """Drives open loop with ``signal`` and collects ``(x_n, target)`` rows for
        training; the default target is teacher forcing (the next input)."""
        phase = Phase.collect(signal, steps, target=target, offset=offset, load=load, rig_loads=rig_loads, label=label)
        return self.run(phase, wait=wait, timeout_s=timeout_s)

    def drive(
        self,
        signal: SignalLike,
        steps: int,
        *,
        offset: int = 0,
        load: Union[LoadSchedule, float, None] = None,
        rig_loads: Optional[RigLoadsLike] = None,
        label: str = "",
        online: Optional[Online] = None,
        wait: bool = True,
        timeout_s: Optional[float] = None,
    ) -> RunResult:
        """Drives open loop with ``signal`` for ``steps`` steps (an OPEN phase: with a
        readout, its outputs are computed and streamed). ``online``
        (:meth:`pamrc.Online.rls`, :meth:`pamrc.Online.lms`): the readout learns teacher
        forced meanwhile (see :meth:`pamrc.Phase.online`; the results'
        :attr:`pamrc.PhaseResult.online_updates` and ``readout_version``)."""
        return self.run(
            Phase.open(signal, steps, offset=offset, load=load, rig_loads=rig_loads, label=label, online=online),
            wait=wait,
            timeout_s=timeout_s,
        )

    def learn_online(
        self,
        signal: SignalLike,
        steps: int,
        learner: Optional[Online] = None,
        *,
        target: Optional[Target] = None,
        offset: int = 0,
        load: Union[LoadSchedule, float, None] = None,
        rig_loads: Optional[RigLoadsLike] = None,
        label: str = "",
        wait: bool = True,
        timeout_s: Optional[float] = None,
    ) -> RunResult:
        """Runs a phase whose readout learns online (``Sessions.Run`` of
        :meth:`pamrc.Phase.online`): RLS or LMS in open loop driven by ``signal`` (MPa),
        FORCE in closed loop with ``signal`` as the target cycle. Each update is a new
        readout version (:meth:`readout` with ``version``)."""
        phase = Phase.online(
            signal, steps, learner, target=target, offset=offset, load=load, rig_loads=rig_loads, label=label
        )
        return self.run(phase, wait=wait, timeout_s=timeout_s)

    def train(self, ridge: RidgeLike = None, *, timeout_s: Optional[float] = None) -> TrainResult:
        """Fits the readout on everything collected (``Sessions.Train``); ``ridge``
        overrides the session's settings (a lambda, a grid, or a :class:`pamrc.Ridge`)."""
        req = pb.TrainRequest(session_id=self.id)
        r = ridge_proto(ridge)
        if r is not None:
            req.ridge.CopyFrom(r)
        t = self._transport.timeout(timeout_s, wait=True)
        try:
            resp = self._transport.unary("Sessions", "Train", req, timeout_s=t)
        except DeadlineExceeded as e:
            raise self._still_running(e, t, "training and the phases queued before it") from None
        return TrainResult.from_proto(resp)

    def set_mode(self, closed: bool, *, timeout_s: Optional[float] = None) -> int:
        """Switches the running phase between open and closed loop from the next step;
        returns that step (``Sessions.SetMode``)."""
        req = pb.SetModeRequest(session_id=self.id, closed=bool(closed))
        return int(self._transport.unary("Sessions", "SetMode", req, timeout_s=timeout_s).from_step)

    @overload
    def close_loop(self, steps: None = None, *, timeout_s: Optional[float] = None) -> int: ...

    @overload
    def close_loop(
        self,
        steps: int,
        *,
        load: Union[LoadSchedule, float, None] = None,
        rig_loads: Optional[RigLoadsLike] = None,
        signal: Optional[SignalLike] = None,
        offset: int = 0,
        label: str = "",
        wait: bool = True,
        timeout_s: Optional[float] = None,
    ) -> RunResult: ...

    def close_loop(
        self,
        steps: Optional[int] = None,
        *,
        load: Union[LoadSchedule, float, None] = None,
        rig_loads: Optional[RigLoadsLike] = None,
        signal: Optional[SignalLike] = None,
        offset: int = 0,
        label: str = "",
        wait: bool = True,
        timeout_s: Optional[float] = None,
    ) -> Union[int, RunResult]:
        """Closed loop.

        - ``steps=None``: switches the *running* phase to closed loop from the next step
          (``SetMode``); returns that step.
        - ``steps=N``: runs a CLOSED phase of N steps (``Run``); returns its result.
        """
        if steps is None:
            return self.set_mode(True, timeout_s=timeout_s)
        phase = Phase.closed(steps, load=load, rig_loads=rig_loads, signal=signal, offset=offset, label=label)
        return self.run(phase, wait=wait, timeout_s=timeout_s)

    @overload
    def open_loop(self, signal: None = None, steps: None = None, *, timeout_s: Optional[float] = None) -> int: ...

    @overload
    def open_loop(
        self,
        signal: SignalLike,
        steps: int,
        *,
        offset: int = 0,
        load: Union[LoadSchedule, float, None] = None,
        rig_loads: Optional[RigLoadsLike] = None,
        label: str = "",
        wait: bool = True,
        timeout_s: Optional[float] = None,
    ) -> RunResult: ...

    def open_loop(
        self,
        signal: Optional[SignalLike] = None,
        steps: Optional[int] = None,
        *,
        offset: int = 0,
        load: Union[LoadSchedule, float, None] = None,
        rig_loads: Optional[RigLoadsLike] = None,
        label: str = "",
        wait: bool = True,
        timeout_s: Optional[float] = None,
    ) -> Union[int, RunResult]:
        """Open loop.

        - no ``steps``: switches the *running* phase to open loop from the next step
          (``SetMode``); returns that step. The phase's signal drives the rigs, or the last
          command is held if it has none.
        - ``signal`` and ``steps``: runs an OPEN phase (as :meth:`drive`).
        """
        if steps is None:
            if signal is not None:
                raise ValueError("open_loop(signal, steps): give steps with a signal, or neither to switch the mode")
            return self.set_mode(False, timeout_s=timeout_s)
        if signal is None:
            raise ValueError("an OPEN phase needs a signal: open_loop(signal, steps)")
        return self.drive(
            signal, steps, offset=offset, load=load, rig_loads=rig_loads, label=label, wait=wait, timeout_s=timeout_s
        )

    def set_load(self, load_n: float, *, rig: Optional[str] = None, timeout_s: Optional[float] = None) -> int:
        """Sets the load ``load_n`` (N) of every rig of the session from the next step, or
        with ``rig`` of that rig alone (the others keep theirs); returns that step
        (``Sessions.SetSessionLoad``)."""
        if rig is not None:
            return self.set_rig_loads({rig: float(load_n)}, timeout_s=timeout_s)
        req = pb.SetSessionLoadRequest(session_id=self.id, load_n=float(load_n))
        return self._set_session_load(req, timeout_s)

    def schedule_load(
        self,
        start: Union[float, LoadSchedule],
        stop: Optional[float] = None,
        step: float = 0.0,
        every: int = 0,
        *,
        rig: Optional[str] = None,
        timeout_s: Optional[float] = None,
    ) -> int:
        """Schedules the load of every rig (with ``rig``: of that rig alone) from the
        next step: ``start`` N, then ``+step`` N every ``every`` steps, never past
        ``stop`` N (or pass a :class:`pamrc.LoadSchedule`); returns the step it starts
        from (``Sessions.SetSessionLoad``). ``every`` is a whole number >= 0, and >= 1
        when ``step`` is not 0 (``every = 0`` holds ``start``)."""
        if isinstance(start, LoadSchedule):
            sched = start
        else:
            n = whole("every", every, 0, note="0 holds start")
            check_ramp("every", n, "step", step)
            sched = LoadSchedule(float(start), stop, float(step), n)
        if rig is not None:
            return self.set_rig_loads({rig: sched}, timeout_s=timeout_s)
        req = pb.SetSessionLoadRequest(session_id=self.id, schedule=sched.to_proto())
        return self._set_session_load(req, timeout_s)

    def set_rig_loads(self, loads: RigLoadsLike, *, timeout_s: Optional[float] = None) -> int:
        """Sets the loads of single rigs, all from the same next step: ``loads`` maps rig
        ids to a constant load in N or a :class:`pamrc.LoadSchedule`
        (``{"sim-0": 120.0, "sim-1": LoadSchedule.ramp(100, 200, 10, 50)}``); the rigs
        not named keep theirs. Returns that step (``Sessions.SetSessionLoad`` with
        ``rig_loads``).

        An empty ``loads`` raises :class:`pamrc.errors.InvalidArgument` before any call;
        a rig not in the session, or a load outside a rig's limits, is refused by the
        server (:class:`pamrc.errors.InvalidArgument` naming the rig)."""
        pairs = rig_loads_tuple(loads, "loads")
        if not pairs:
            raise InvalidArgument(
                f"set_rig_loads: loads is empty; name at least one of the session's rigs {list(self.rig_ids)} "
                "(or use set_load(load_n) for every rig)"
            )
        req = pb.SetSessionLoadRequest(session_id=self.id, rig_loads=rig_loads_proto(pairs))
        return self._set_session_load(req, timeout_s)

    def _set_session_load(self, req: pb.SetSessionLoadRequest, timeout_s: Optional[float]) -> int:
        return int(self._transport.unary("Sessions", "SetSessionLoad", req, timeout_s=timeout_s).from_step)

    def stop(self, *, reason: str = "", timeout_s: Optional[float] = None) -> SessionInfo:
        """Stops the running phase and drops the queue; the session stays
        (``Sessions.StopSession``). An admin stopping another principal's session gives its
        owner ``reason`` (the owner's open streams end with it)."""
        req = pb.StopSessionRequest(session_id=self.id, reason=reason)
        self.info = SessionInfo.from_proto(self._transport.unary("Sessions", "StopSession", req, timeout_s=timeout_s))
        return self.info

    def delete(self, *, reason: str = "", timeout_s: Optional[float] = None) -> None:
        """Stops and removes the session, releasing its rigs; its recording is finished
        (``Sessions.DeleteSession``).

        The server hands the rigs back but leaves this client holding their grants (which
        creating the session took) until their ttl runs out, so other clients could not
        use them for up to 30 s. The client therefore also releases (``Rigs.ReleaseRig``)
        the session's rigs that it did not acquire explicitly with
        :meth:`pamrc.Client.acquire`; those stay granted.
        """
        req = pb.DeleteSessionRequest(session_id=self.id, reason=reason)
        self._transport.unary("Sessions", "DeleteSession", req, timeout_s=timeout_s)
        self._rigs.release_unless_acquired(self.rig_ids, timeout_s=timeout_s)

    # -- streams ----------------------------------------------------------------------

    def steps(
        self,
        *,
        include_state: bool = False,
        include_samples: bool = False,
        from_step: Optional[int] = None,
        max_rate_hz: Optional[float] = None,
        idle_timeout_s: Optional[float] = None,
        timeout_s: Optional[float] = None,
    ) -> Stream[StepEvent]:
        """Every step as it happens (``Sessions.StreamSteps``): n, u_n, y_hat_n, target,
        load (numpy arrays, one entry per rig / output), and with ``include_state`` the
        state x_n, with ``include_samples`` each rig's L x M samples. An observer that
        reads too slowly skips steps and is told (:attr:`StepEvent.skipped`); every event
        carries the server's time of the step (:attr:`StepEvent.server_time_unix_ns`).

        ``from_step=n`` (a recording session): the recorded steps from n first
        (:attr:`StepEvent.replayed`), then the live ones, without a gap or a duplicate and
        without skipping. ``max_rate_hz``: the server sends at most that many live events
        per second and counts the others in :attr:`StepEvent.decimated` (not with
        ``from_step``). While another principal's booking of one of the session's rigs
        is about to begin, every step carries :attr:`StepEvent.notice`; at its start the
        stream ends with :class:`pamrc.errors.Aborted` naming the booking."""
        rig_ids = self.rig_ids
        req = pb.StreamStepsRequest(
            session_id=self.id, include_state=bool(include_state), include_samples=bool(include_samples)
        )
        if from_step is not None:
            req.from_step = int(from_step)
        if max_rate_hz is not None:
            req.max_rate_hz = float(max_rate_hz)
        return self._transport.stream(
            "Sessions",
            "StreamSteps",
            req,
            lambda m: StepEvent.from_proto(m, rig_ids),
            timeout_s=timeout_s,
            idle_timeout_s=idle_timeout_s,
            api="Session.steps",
        )

    def run_protocol(
        self,
        phases: List[Phase],
        *,
        stream_steps: bool = False,
        include_state: bool = False,
        idle_timeout_s: Optional[float] = None,
        timeout_s: Optional[float] = None,
    ) -> ProtocolRun:
        """Runs ``phases`` server-side on this session, streaming progress, phase results
        and (with ``stream_steps``) every step (``Sessions.RunProtocol``)."""
        req = pb.RunProtocolRequest(
            session_id=self.id,
            phases=phases_proto(phases),
            stream_steps=bool(stream_steps),
            include_state=bool(include_state),
        )
        return ProtocolRun(self._transport, req, idle_timeout_s, timeout_s, rigs=self._rigs)

    # -- readout, analysis, recording --------------------------------------------------

    def readout(self, version: Optional[int] = None, *, timeout_s: Optional[float] = None) -> Readout:
        """The readout (``Readouts.GetReadout``): the current one, or with ``version`` a
        kept snapshot of an earlier one (a readout that learns online changes at every
        update; :attr:`pamrc.Readout.kept_versions` lists the versions kept, and
        :attr:`pamrc.Readout.step` says after which session step each was taken). A version
        not kept raises :class:`pamrc.errors.NotFound` naming the versions kept; give the
        snapshot to :meth:`put_readout` to go back to it."""
        return readouts.get_readout(self._transport, self.id, version=version, timeout_s=timeout_s)

    def set_readout_visibility(
        self, visibility: Union[str, Visibility], *, timeout_s: Optional[float] = None
    ) -> Visibility:
        """Shares the readout with the lab (``"lab"``) or makes it private
        (``Readouts.SetReadoutVisibility``); returns the :class:`pamrc.Visibility`."""
        return readouts.set_readout_visibility(self._transport, self.id, visibility, timeout_s=timeout_s)

    def put_readout(self, readout: ReadoutLike, *, timeout_s: Optional[float] = None) -> Readout:
        """Sets the readout from a document of :meth:`readout` (a :class:`pamrc.Readout`,
        its JSON text, or the parsed dict) (``Readouts.PutReadout``). Returns the document
        as set; its :attr:`pamrc.Readout.version` is the new version (a put readout is a new
        one, also when it restores a snapshot)."""
        return readouts.put_readout(self._transport, self.id, readout, timeout_s=timeout_s)

    def _recording_id(self) -> str:
        if not self.info.recording_id:
            self.refresh()
        if not self.info.recording_id:
            raise ValueError(f"session {self.id} does not record; create it with record=True")
        return self.info.recording_id

    def recording(self) -> Recording:
        """The session's recording (created with ``record=True``)."""
        return Recording(self._transport, self._recording_id())

    def ipc(self, **kwargs: Any) -> IpcResult:
        """IPC of this session's recording (``Analysis.ComputeIpc``); arguments as
        :meth:`pamrc.Client.ipc`."""
        return analysis_service.ipc(self._transport, self._recording_id(), **kwargs)

    def bifurcation(
        self,
        kind: Union[str, BifurcationKind] = "extrema",
        *,
        sensor: str = "",
        discard_steps: int = 0,
        last_steps: int = 0,
        timeout_s: Optional[float] = None,
    ) -> Bifurcation:
        """Bifurcation diagram of this session's recording (``Analysis.Bifurcation``); see
        :meth:`pamrc.Client.bifurcation`."""
        return analysis_service.bifurcation(
            self._transport,
            self._recording_id(),
            kind,
            sensor=sensor,
            discard_steps=discard_steps,
            last_steps=last_steps,
            timeout_s=timeout_s,
        )


@dataclass(frozen=True, eq=False)
class StepTable:
    """Steps as columns (one row per step): what :meth:`ProtocolRun.wait` collects from a
    streamed protocol. 2-D columns have one column per rig (``u_mpa``, ``load_n``) or per
    output (``y_hat``, ``target``); missing values are NaN."""

    n: np.ndarray[Any, np.dtype[np.uint64]]
    phase: Tuple[str, ...]
    phase_kind: np.ndarray[Any, np.dtype[np.int64]]
    closed: np.ndarray[Any, np.dtype[np.bool_]]
    u_mpa: FloatArray
    y_hat: FloatArray
    target: FloatArray
    load_n: FloatArray
    #: x_n rows (T x D), when the protocol included the state.
    state: Optional[FloatArray]
    #: The readout version after each step (:attr:`pamrc.StepEvent.readout_version`);
    #: empty when the table was built without it.
    readout_version: np.ndarray[Any, np.dtype[np.uint64]] = field(default_factory=lambda: np.zeros(0, dtype=np.uint64))
    #: The online update's weight change at each step (NaN where the step did not
    #: update; :attr:`pamrc.StepEvent.weight_change_norm`).
    weight_change_norm: FloatArray = field(default_factory=lambda: np.zeros(0))

    def __len__(self) -> int:
        return int(self.n.shape[0])

    def where(self, mask: np.ndarray[Any, np.dtype[np.bool_]]) -> StepTable:
        """The rows where ``mask`` is true."""
        return StepTable(
            n=self.n[mask],
            phase=tuple(p for p, m in zip(self.phase, mask) if m),
            phase_kind=self.phase_kind[mask],
            closed=self.closed[mask],
            u_mpa=self.u_mpa[mask],
            y_hat=self.y_hat[mask],
            target=self.target[mask],
            load_n=self.load_n[mask],
            state=self.state[mask] if self.state is not None else None,
            readout_version=self.readout_version[mask] if len(self.readout_version) else self.readout_version,
            weight_change_norm=self.weight_change_norm[mask]
            if len(self.weight_change_norm)
            else self.weight_change_norm,
        )

    def of_phase(self, label_or_kind: Union[str, PhaseKind]) -> StepTable:
        """The steps of the phases with this label, or of this kind."""
        if isinstance(label_or_kind, PhaseKind):
            return self.where(self.phase_kind == int(label_or_kind))
        return self.where(np.asarray([p == label_or_kind for p in self.phase], dtype=bool))

    def to_pandas(self) -> Any:
        """A ``pandas.DataFrame``: ``n``, ``phase``, ``phase_kind``, ``closed``, then
        ``u_mpa_K``, ``y_hat_K``, ``target_K``, ``load_n_K`` per rig/output K, then
        ``readout_version`` and ``weight_change_norm`` (NaN: no update at that step)."""
        import pandas as pd

        cols: Dict[str, Any] = {
            "n": self.n,
            "phase": list(self.phase),
            "phase_kind": [
                PhaseKind(k).name.lower() if k in PhaseKind._value2member_map_ else "" for k in self.phase_kind
            ],
            "closed": self.closed,
        }
        for name in ("u_mpa", "y_hat", "target", "load_n"):
            arr = getattr(self, name)
            for k in range(arr.shape[1]):
                cols[f"{name}_{k}"] = arr[:, k]
        if len(self.readout_version) == len(self):
            cols["readout_version"] = self.readout_version
        if len(self.weight_change_norm) == len(self):
            cols["weight_change_norm"] = self.weight_change_norm
        return pd.DataFrame(cols)

    @classmethod
    def from_events(cls, events: List[pb.StepEvent]) -> StepTable:
        """Builds the table from ``pamrc.v1.StepEvent`` messages."""

        def matrix(field: str) -> FloatArray:
            width = max((len(getattr(e, field)) for e in events), default=0)
            out = np.full((len(events), width), np.nan)
            for i, e in enumerate(events):
                v = getattr(e, field)
                if len(v):
                    out[i, : len(v)] = v
            return out

        has_state = any(len(e.state) for e in events)
        return cls(
            n=np.asarray([e.n for e in events], dtype=np.uint64),
            phase=tuple(e.phase for e in events),
            phase_kind=np.asarray([e.phase_kind for e in events], dtype=np.int64),
            closed=np.asarray([e.closed for e in events], dtype=bool),
            u_mpa=matrix("u_mpa"),
            y_hat=matrix("y_hat"),
            target=matrix("target"),
            load_n=matrix("load_n"),
            state=matrix("state") if has_state else None,
            readout_version=np.asarray([e.readout_version for e in events], dtype=np.uint64),
            weight_change_norm=np.asarray(
                [e.weight_change_norm if e.HasField("weight_change_norm") else np.nan for e in events],
                dtype=np.float64,
            ),
        )


@dataclass(frozen=True)
class ProtocolResult:
    """Everything a finished protocol run reported (:meth:`ProtocolRun.wait`)."""

    #: The session it ran on (its state after the protocol).
    session: SessionInfo
    #: One result per phase, in order.
    results: Tuple[PhaseResult, ...]
    #: The streamed steps (``None`` unless the run streamed steps and they were kept).
    steps: Optional[StepTable]
    #: The notices the run was given (:class:`pamrc.Notice`: a booking that will end the
    #: session), in order.
    notices: Tuple[str, ...] = ()

    def phase(self, label: str) -> PhaseResult:
        """The result of the phase labelled ``label``."""
        for r in self.results:
            if r.label == label:
                return r
        raise KeyError(f"no phase labelled {label!r}; labels: {[r.label for r in self.results]}")

    @property
    def train(self) -> Optional[TrainResult]:
        """The fit of the last TRAIN phase, if any."""
        fits = [r.train for r in self.results if r.train is not None]
        return fits[-1] if fits else None


class ProtocolRun(Iterator[ProtocolEvent]):
    """A protocol running server-side (``Sessions.RunProtocol``).

    Iterate it for events -- :class:`pamrc.Started`, :class:`pamrc.Progress`,
    :class:`pamrc.PhaseDone`, :class:`pamrc.StepEvent` (with ``stream_steps``),
    :class:`pamrc.Notice` (another principal's booking will end the session: sent once
    when given, kept in :attr:`notices`), :class:`pamrc.Finished` -- or call :meth:`wait`
    for the results.

    The protocol runs on the server whether or not anyone listens: closing the stream
    alone does not stop it. :meth:`close` (and leaving a ``with`` block) before the end
    therefore also stops the session's phases (``Sessions.StopSession``); :meth:`detach`
    closes the stream and leaves the protocol running.

    Progress and step events are telemetry: when the client reads too slowly the server
    drops some (steps say how many in ``skipped``); phase results and the final event are
    never dropped. For a complete record of every step, create the session with
    ``record=True`` and read the recording.
    """

    def __init__(
        self,
        transport: Transport,
        req: pb.RunProtocolRequest,
        idle_timeout_s: Optional[float],
        timeout_s: Optional[float],
        *,
        rigs: Optional[Rigs] = None,
    ) -> None:
        self._transport = transport
        self._rigs = rigs if rigs is not None else Rigs(transport)
        self._rig_ids: Tuple[str, ...] = tuple(req.session.rig_ids)
        #: The session once the server has said which (``None`` before the first event).
        self.session: Optional[Session] = None
        if req.session_id:
            self.session = self._session(_placeholder_info(req.session_id, self._rig_ids))
        #: Phase results received so far.
        self.results: List[PhaseResult] = []
        #: The last progress event.
        self.progress: Optional[Progress] = None
        #: The notices received so far (:class:`pamrc.Notice`), in order.
        self.notices: List[str] = []
        #: The session's info at the end (``None`` until finished).
        self.finished: Optional[SessionInfo] = None
        self._stream: Stream[Any] = transport.stream(
            "Sessions",
            "RunProtocol",
            req,
            lambda m: m,
            timeout_s=transport.timeout(timeout_s, wait=True),
            idle_timeout_s=idle_timeout_s,
            api="ProtocolRun",
        )

    def _session(self, info: SessionInfo) -> Session:
        return Session(self._transport, info, rigs=self._rigs)

    def _handle(self, m: pb.ProtocolEvent) -> Optional[ProtocolEvent]:
        ev = protocol_event_from_proto(m, self._rig_ids)
        if isinstance(ev, Started):
            self._rig_ids = ev.session.rig_ids
            self.session = self._session(ev.session)
        elif isinstance(ev, Progress):
            self.progress = ev
        elif isinstance(ev, PhaseDone):
            self.results.append(ev.result)
        elif isinstance(ev, Notice):
            self.notices.append(ev.text)
        elif isinstance(ev, Finished):
            self.finished = ev.session
            if self.session is not None:
                self.session.info = ev.session
            else:
                self.session = self._session(ev.session)
        return ev

    def __iter__(self) -> ProtocolRun:
        return self

    def _next_message(self) -> Any:
        try:
            return next(self._stream)
        except DeadlineExceeded as e:
            sid = self.session.id if self.session is not None else "(not started yet)"
            detail = e.message.removeprefix(f"{self._stream.api}: ")
            raise DeadlineExceeded(
                f"ProtocolRun: {detail}. Only the stream ended: the protocol keeps running on the server (session "
                f"{sid}). "
                "Stop it with run.close() or run.session.stop() (the session stays), or follow it with "
                "run.session.steps() / run.session.refresh() (state RUNNING until it ends)",
                method=e.method,
                code=e.code,
            ) from None

    def __next__(self) -> ProtocolEvent:
        while True:
            m = self._next_message()
            ev = self._handle(m)
            if ev is not None:
                return ev

    def wait(self, *, keep_steps: bool = True) -> ProtocolResult:
        """Consumes the rest of the stream and returns the results; streamed steps are
        gathered into a :class:`StepTable` (``keep_steps=False`` drops them)."""
        raw: List[pb.StepEvent] = []
        while True:
            try:
                m = self._next_message()
            except StopIteration:
                break
            if m.WhichOneof("event") == "step":
                if keep_steps:
                    raw.append(m.step)
                continue
            self._handle(m)
        if self.finished is None:
            raise ProtocolError(
                "ProtocolRun.wait: the protocol's stream ended without a 'finished' event",
                method=Transport.method("Sessions", "RunProtocol"),
            )
        return ProtocolResult(
            session=self.finished,
            results=tuple(self.results),
            steps=StepTable.from_events(raw) if raw else None,
            notices=tuple(self.notices),
        )

    @property
    def done(self) -> bool:
        """Whether the protocol has finished (the ``finished`` event arrived)."""
        return self.finished is not None

    def detach(self) -> None:
        """Closes the stream; the protocol keeps running on the server."""
        self._stream.close()

    def close(self, *, stop: bool = True) -> None:
        """Closes the stream and, if the protocol has not finished and ``stop``, stops the
        session's phases (``Sessions.StopSession``; the session itself stays)."""
        self._stream.close()
        if stop and self.finished is None and self.session is not None:
            try:
                self.session.stop()
            except PamrcError:
                pass

    def __enter__(self) -> ProtocolRun:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def _placeholder_info(session_id: str, rig_ids: Tuple[str, ...]) -> SessionInfo:
    return SessionInfo(
        session_id=session_id,
        owner="",
        rig_ids=rig_ids,
        sensors=(),
        state_dim=0,
        outputs=0,
        state=SessionState.UNSPECIFIED,
        steps=0,
        collected=0,
        has_readout=False,
        closed_loop=False,
        recording_id="",
        error="",
        queued_phases=0,
        clamp_min_mpa=0.0,
        clamp_max_mpa=0.0,
    )
