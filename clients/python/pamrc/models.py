"""Plain Python values of the server's answers: enums, frozen dataclasses and numpy arrays
in place of protobuf messages.

Every class has ``from_proto`` (the message it comes from is named in its docstring) and
keeps units in field names, as the schema does: ``_mpa`` megapascal (gauge), ``_n``
newton, ``_s`` second, ``_ms`` millisecond.
"""

from __future__ import annotations

import enum
import json
from dataclasses import dataclass, field
from typing import Any, Dict, List, Optional, Tuple, Type, TypeVar, Union

import numpy as np
import numpy.typing as npt

from pamrc.v1 import admin_pb2, rig_pb2
from pamrc.v1 import service_pb2 as pb

__all__ = [
    "FloatArray",
    "RigKind",
    "TimingMode",
    "RigChangeKind",
    "PhaseKind",
    "TargetKind",
    "OnlineLearnerKind",
    "OnlineIntercept",
    "SessionState",
    "SessionChangeKind",
    "BifurcationKind",
    "RecordingStatus",
    "Sensor",
    "RigInfo",
    "RigState",
    "RigChange",
    "PoolMember",
    "RigPool",
    "Samples",
    "RigSettings",
    "SessionInfo",
    "SessionChange",
    "TrainResult",
    "PhaseResult",
    "RunResult",
    "StepEvent",
    "Started",
    "Progress",
    "PhaseDone",
    "Finished",
    "Notice",
    "ProtocolEvent",
    "Readout",
    "IpcResult",
    "LoadBranch",
    "Bifurcation",
    "RecordingInfo",
    "Role",
    "AuthMode",
    "Visibility",
    "visibility_of",
    "WhoAmI",
    "KeyInfo",
    "AuditEntry",
]

#: A float64 numpy array.
FloatArray = npt.NDArray[np.float64]

E = TypeVar("E", bound=enum.IntEnum)


class _NamedIntEnum(enum.IntEnum):
    """An ``IntEnum`` that prints as its name: ``str(RecordingStatus.COMPLETE)`` and
    ``f"{status}"`` give ``"RecordingStatus.COMPLETE"`` (Python 3.11 made them ``"2"``).
    Members still equal their protobuf numbers (``status == 2``), and numeric format
    specs (``f"{status:d}"``) give the number."""

    def __str__(self) -> str:
        return f"{type(self).__name__}.{self.name}"

    def __format__(self, format_spec: str) -> str:
        if format_spec and format_spec[-1] in "bcdoxXneEfFgG%":
            return int.__format__(int(self), format_spec)
        return format(str(self), format_spec)


def _enum(cls: Type[E], value: int) -> E:
    """``cls(value)``, or its UNSPECIFIED member (0) for a value this client does not know
    (a newer server)."""
    try:
        return cls(value)
    except ValueError:
        return cls(0)


def _array(values: Any) -> FloatArray:
    return np.asarray(list(values), dtype=np.float64)


# ----------------------------------------------------------------------------------------
# Enums (same numbers as the protobuf enums; they print as their names)
# ----------------------------------------------------------------------------------------


class RigKind(_NamedIntEnum):
    """Whether a rig is a simulation or hardware (``pamrc.v1.RigKind``)."""

    UNSPECIFIED = 0
    SIMULATED = 1
    HARDWARE = 2


class TimingMode(_NamedIntEnum):
    """How a rig advances in time (``pamrc.v1.TimingMode``)."""

    UNSPECIFIED = 0
    #: Steps when commanded; deterministic for a seed.
    LOCKSTEP = 1
    #: Steps every tau on its own clock.
    REALTIME = 2


class RigChangeKind(_NamedIntEnum):
    """What happened to a rig (``pamrc.v1.RigChangeKind``)."""

    UNSPECIFIED = 0
    #: Entry of the initial snapshot.
    PRESENT = 1
    APPEARED = 2
    DISAPPEARED = 3
    GRANTED = 4
    RELEASED = 5


class PhaseKind(_NamedIntEnum):
    """What a phase does (``pamrc.v1.PhaseKind``)."""

    UNSPECIFIED = 0
    #: Open loop with the signal; nothing collected.
    WASHOUT = 1
    #: Open loop with the signal; (x_n, target) rows collected for training.
    COLLECT = 2
    #: Fit the readout on everything collected.
    TRAIN = 3
    #: Open loop with the signal; the readout's outputs computed and streamed.
    OPEN = 4
    #: Closed loop (paper Eq. 6): each output, clamped, drives its rig.
    CLOSED = 5


class TargetKind(_NamedIntEnum):
    """What a COLLECT phase learns (``pamrc.v1.TargetKind``)."""

    UNSPECIFIED = 0
    #: Teacher forcing: each rig's next input p*_{n+1}.
    NEXT_INPUT = 1
    #: A sensor of each rig at a sub-sample of the same step.
    SENSOR = 2


class OnlineLearnerKind(_NamedIntEnum):
    """How a phase's readout learns online (``pamrc.v1.OnlineLearnerKind``)."""

    UNSPECIFIED = 0
    #: Recursive least squares with a forgetting factor (teacher forced: OPEN phases).
    RLS = 1
    #: Least mean squares, plain or normalised (OPEN phases).
    LMS = 2
    #: FORCE (Sussillo & Abbott 2009): the RLS rule while the loop is closed on the
    #: readout's own output (CLOSED phases).
    FORCE = 3


class OnlineIntercept(_NamedIntEnum):
    """How RLS and FORCE learn the intercept (``pamrc.v1.OnlineIntercept``)."""

    #: The server's default, :attr:`JOINT`.
    UNSPECIFIED = 0
    #: The weight of a constant regressor 1, learned with the weights (at forgetting
    #: factor 1: the batch ridge fit on ``[X, 1]``, every coefficient regularised by alpha).
    JOINT = 1
    #: ReservoirPy 0.4.2's RLS rule: the intercept follows the errors' running mean.
    ERROR_MEAN = 2
    #: Not learned.
    FIXED = 3


class SessionState(_NamedIntEnum):
    """Lifecycle of a session (``pamrc.v1.SessionStateKind``)."""

    UNSPECIFIED = 0
    IDLE = 1
    RUNNING = 2
    FAILED = 3
    DELETED = 4
    #: Idle past the server's ``--session-idle-timeout``: its rigs were released, its
    #: recording finished (``error`` says so); delete it.
    EXPIRED = 5


class SessionChangeKind(_NamedIntEnum):
    """What happened to a session (``pamrc.v1.SessionChangeKind``)."""

    UNSPECIFIED = 0
    #: Entry of the initial snapshot.
    PRESENT = 1
    CREATED = 2
    PHASE_STARTED = 3
    #: A phase ran to its end (:attr:`SessionChange.result` is set).
    PHASE_ENDED = 4
    #: Open and closed loop switched (:attr:`SessionInfo.closed_loop` is the new mode).
    MODE_SWITCHED = 5
    #: StopSession dropped the running phase and the queue.
    STOPPED = 6
    #: A phase failed (:attr:`SessionChange.detail` says why).
    FAILED = 7
    #: The session is gone; its recording is finished.
    DELETED = 8


class BifurcationKind(_NamedIntEnum):
    """What a bifurcation diagram shows (``pamrc.v1.BifurcationKind``)."""

    UNSPECIFIED = 0
    #: Local minima with prominence of a sensor (open loop).
    MINIMA = 1
    #: Local extrema of the command u_n (closed-loop sine tasks).
    EXTREMA = 2
    #: The last values of u_n per window (closed-loop map tasks).
    VALUES = 3


class RecordingStatus(_NamedIntEnum):
    """State of a recording (``pamrc.v1.RecordingStatus``)."""

    UNSPECIFIED = 0
    RECORDING = 1
    COMPLETE = 2
    #: The server stopped without finishing it; flushed rows are intact.
    INTERRUPTED = 3


class Role(_NamedIntEnum):
    """What a principal may do (``pamrc.v1.Role``); each includes the ones below it."""

    UNSPECIFIED = 0
    #: List, watch, stream, get, describe, export, analyse recordings.
    OBSERVER = 1
    #: Also its own sessions, grants and readouts.
    OPERATOR = 2
    #: Also anyone's sessions and grants, keys, the audit log.
    ADMIN = 3


class AuthMode(_NamedIntEnum):
    """How a server authenticates (``pamrc.v1.AuthMode``)."""

    UNSPECIFIED = 0
    #: API keys are required.
    KEYS = 1
    #: No keys, loopback: every local caller is an admin.
    SINGLE_USER = 2
    #: No keys, exposed with ``--insecure-no-auth``: every caller is an admin.
    INSECURE = 3


class Visibility(_NamedIntEnum):
    """Who may see a recording or readout besides its owner and the admins
    (``pamrc.v1.Visibility``)."""

    UNSPECIFIED = 0
    PRIVATE = 1
    #: Every principal of the server.
    LAB = 2


def visibility_of(v: Union[str, Visibility]) -> Visibility:
    """The :class:`Visibility` of ``"private"`` / ``"lab"`` (any case) or of a value."""
    if isinstance(v, str):
        try:
            return Visibility[v.upper()]
        except KeyError:
            raise ValueError(f"visibility must be 'private' or 'lab', got {v!r}") from None
    return Visibility(v)


# ----------------------------------------------------------------------------------------
# Access
# ----------------------------------------------------------------------------------------


@dataclass(frozen=True)
class WhoAmI:
    """Who the caller is to the server (``pamrc.v1.WhoAmIResponse``)."""

    #: The principal: owner of its sessions, grants and results.
    principal: str
    role: Role
    scopes: Tuple[str, ...]
    mode: AuthMode
    #: The key of the call (empty without one).
    key_id: str
    #: When the key expires, Unix s (0: never).
    key_expires_unix_s: int
    #: A warning to show the user (insecure mode), or empty.
    warning: str
    #: Whether the connection is TLS.
    tls: bool

    @classmethod
    def from_proto(cls, m: admin_pb2.WhoAmIResponse) -> WhoAmI:
        """From ``pamrc.v1.WhoAmIResponse``."""
        return cls(
            principal=m.principal,
            role=_enum(Role, m.role),
            scopes=tuple(m.scopes),
            mode=_enum(AuthMode, m.mode),
            key_id=m.key_id,
            key_expires_unix_s=m.key_expires_unix_s,
            warning=m.warning,
            tls=m.tls,
        )


@dataclass(frozen=True)
class KeyInfo:
    """An API key as the server lists it, never its secret (``pamrc.v1.KeyInfo``)."""

    #: The public id (the 8 characters after ``pamrc_``).
    id: str
    #: The principal it authenticates.
    name: str
    role: Role
    created_unix_s: int
    #: 0: never.
    expires_unix_s: int
    #: 0: never used.
    last_used_unix_s: int
    #: 0: not revoked.
    revoked_unix_s: int

    @classmethod
    def from_proto(cls, m: admin_pb2.KeyInfo) -> KeyInfo:
        """From ``pamrc.v1.KeyInfo``."""
        return cls(
            id=m.id,
            name=m.name,
            role=_enum(Role, m.role),
            created_unix_s=m.created_unix_s,
            expires_unix_s=m.expires_unix_s,
            last_used_unix_s=m.last_used_unix_s,
            revoked_unix_s=m.revoked_unix_s,
        )


@dataclass(frozen=True)
class AuditEntry:
    """A mutating call in the audit log (``pamrc.v1.AuditEntry``); a burst of identical
    calls is one entry with a ``count``."""

    id: int
    time_unix_s: float
    last_unix_s: float
    count: int
    #: Who called (``-``: unauthenticated).
    principal: str
    key_id: str
    #: Full method, e.g. ``/pamrc.v1.Sessions/StopSession``.
    method: str
    targets: Tuple[str, ...]
    #: gRPC status code (0 = OK) and its name.
    code: int
    code_name: str

    @classmethod
    def from_proto(cls, m: admin_pb2.AuditEntry) -> AuditEntry:
        """From ``pamrc.v1.AuditEntry``."""
        return cls(
            id=m.id,
            time_unix_s=m.time_unix_s,
            last_unix_s=m.last_unix_s,
            count=m.count,
            principal=m.principal,
            key_id=m.key_id,
            method=m.method,
            targets=tuple(m.targets),
            code=m.code,
            code_name=m.code_name,
        )


# ----------------------------------------------------------------------------------------
# Rigs
# ----------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Sensor:
    """One sensor channel (``pamrc.v1.SensorInfo``)."""

    name: str
    unit: str


@dataclass(frozen=True)
class RigInfo:
    """What a rig is and what it accepts (``pamrc.v1.RigInfo``)."""

    id: str
    kind: RigKind
    #: The M channels, in the column order of :attr:`Samples.values`.
    sensors: Tuple[Sensor, ...]
    tau_s: float
    #: L, sub-samples per step.
    subsamples: int
    pressure_min_mpa: float
    pressure_max_mpa: float
    load_min_n: float
    load_max_n: float
    timing: TimingMode
    safe_pressure_mpa: float
    watchdog_steps: int
    reset_supported: bool

    @property
    def sensor_names(self) -> Tuple[str, ...]:
        """Names of the channels, in column order."""
        return tuple(s.name for s in self.sensors)

    @property
    def pressure_limits_mpa(self) -> Tuple[float, float]:
        """``(u_min, u_max)``: every command is clamped to it by the rig."""
        return (self.pressure_min_mpa, self.pressure_max_mpa)

    @property
    def load_limits_n(self) -> Tuple[float, float]:
        """Settable external load range."""
        return (self.load_min_n, self.load_max_n)

    @classmethod
    def from_proto(cls, m: rig_pb2.RigInfo) -> RigInfo:
        """From ``pamrc.v1.RigInfo``."""
        return cls(
            id=m.id,
            kind=_enum(RigKind, m.kind),
            sensors=tuple(Sensor(s.name, s.unit) for s in m.sensors),
            tau_s=m.tau_s,
            subsamples=m.subsamples,
            pressure_min_mpa=m.pressure_min_mpa,
            pressure_max_mpa=m.pressure_max_mpa,
            load_min_n=m.load_min_n,
            load_max_n=m.load_max_n,
            timing=_enum(TimingMode, m.timing),
            safe_pressure_mpa=m.safe_pressure_mpa,
            watchdog_steps=m.watchdog_steps,
            reset_supported=m.reset_supported,
        )


@dataclass(frozen=True)
class RigState:
    """A rig as the server sees it now (``pamrc.v1.RigState``)."""

    info: RigInfo
    #: Liveliness token present.
    online: bool
    #: External load in effect, N, as of the last step the server saw; NaN until the
    #: server has seen a step of this rig.
    load_n: float
    #: Client holding the grant; empty if free.
    holder: str
    #: Session using the rig; empty if none.
    session_id: str
    #: Steps seen on the rig's samples stream since the server found it.
    steps_seen: int
    #: Of those, steps flagged late (realtime: no fresh command before the boundary).
    late_steps: int = 0
    #: Watchdog trips the rig reported since its agent started.
    watchdog_trips: int = 0
    #: The watchdog holds the rig's safe pressure now.
    watchdog_tripped: bool = False

    @property
    def id(self) -> str:
        """The rig id."""
        return self.info.id

    @classmethod
    def from_proto(cls, m: pb.RigState) -> RigState:
        """From ``pamrc.v1.RigState``."""
        return cls(
            info=RigInfo.from_proto(m.info),
            online=m.online,
            load_n=m.load_n,
            holder=m.holder,
            session_id=m.session_id,
            steps_seen=m.steps_seen,
            late_steps=m.late_steps,
            watchdog_trips=m.watchdog_trips,
            watchdog_tripped=m.watchdog_tripped,
        )


@dataclass(frozen=True)
class RigChange:
    """A rig appeared, disappeared or changed hands (``pamrc.v1.RigChange``)."""

    kind: RigChangeKind
    rig: RigState
    #: Why, when it is not the holder's own doing (an admin's force-release names the admin).
    reason: str = ""

    @classmethod
    def from_proto(cls, m: pb.RigChange) -> RigChange:
        """From ``pamrc.v1.RigChange``."""
        return cls(kind=_enum(RigChangeKind, m.kind), rig=RigState.from_proto(m.rig), reason=m.reason)


@dataclass(frozen=True)
class PoolMember:
    """A rig of a pool (``pamrc.v1.PoolMember``)."""

    rig_id: str
    #: Seen by the server now.
    online: bool
    #: Online and equal to the pool's first member in sensors, L, tau and limits.
    compatible: bool
    #: When not :attr:`compatible`: what differs, or that the rig was never seen.
    excluded: str = ""

    @classmethod
    def from_proto(cls, m: pb.PoolMember) -> PoolMember:
        """From ``pamrc.v1.PoolMember``."""
        return cls(rig_id=m.rig_id, online=m.online, compatible=m.compatible, excluded=m.excluded)


@dataclass(frozen=True)
class RigPool:
    """A pool of equivalent rigs (``pamrc.v1.RigPool``, ``pamrc serve --pool NAME=RIG,RIG``):
    a session, a protocol or a queue item that names :attr:`target` (``pool:NAME``) among
    its rigs runs on whichever members are free first."""

    name: str
    #: Its configured members, in the pool's order.
    members: Tuple[PoolMember, ...]
    #: Members that are online, compatible and free now (no session, no grant).
    free: int

    @property
    def target(self) -> str:
        """``pool:NAME``: how rig lists ask for a rig of this pool."""
        return f"pool:{self.name}"

    @property
    def rig_ids(self) -> Tuple[str, ...]:
        """The members' rig ids, in the pool's order."""
        return tuple(m.rig_id for m in self.members)

    @classmethod
    def from_proto(cls, m: pb.RigPool) -> RigPool:
        """From ``pamrc.v1.RigPool``."""
        return cls(name=m.name, members=tuple(PoolMember.from_proto(x) for x in m.members), free=m.free)


@dataclass(frozen=True, eq=False)
class Samples:
    """What a rig measured during one step (``pamrc.v1.StepSamples``, with the rig id and
    skip count of ``pamrc.v1.RigSamples`` when streamed)."""

    rig_id: str
    #: Step index n on the rig.
    seq: int
    #: Step start time t_n since the rig's last reset.
    t_s: float
    #: Pressure actually applied (after clamping, or held).
    applied_pressure_mpa: float
    #: External load in effect during the step.
    load_n: float
    #: L x M readings: ``values[k, m]`` is sensor m at ``t_n + k tau / L``.
    values: FloatArray
    #: The command was outside the rig's limits and was clamped.
    clamped: bool
    #: Realtime: no fresh command arrived before the step boundary.
    late: bool
    #: Resets since the agent started.
    epoch: int
    #: Samples this subscriber missed because it read too slowly.
    skipped: int = 0
    #: Names of the M columns, when the client knows the rig (else empty).
    sensor_names: Tuple[str, ...] = ()
    #: The server's wall-clock time when it received these samples, ns since the Unix
    #: epoch (0 when not streamed); compare with ``time.time_ns()`` for the latency.
    server_time_unix_ns: int = 0
    #: Samples left out before this one because of ``max_rate_hz``.
    decimated: int = 0

    def sensor(self, name: str) -> FloatArray:
        """The L sub-samples of sensor ``name`` (needs :attr:`sensor_names`)."""
        try:
            col = self.sensor_names.index(name)
        except ValueError:
            raise KeyError(f"sensor {name!r} is not among {list(self.sensor_names)}") from None
        return self.values[:, col]

    @classmethod
    def from_proto(
        cls,
        m: rig_pb2.StepSamples,
        rig_id: str = "",
        skipped: int = 0,
        sensor_names: Tuple[str, ...] = (),
        server_time_unix_ns: int = 0,
        decimated: int = 0,
    ) -> Samples:
        """From ``pamrc.v1.StepSamples``."""
        values = _array(m.values)
        rows, cols = int(m.subsamples), int(m.sensors)
        if rows * cols == values.size and values.size > 0:
            values = values.reshape(rows, cols)
        else:
            values = values.reshape(-1, cols) if cols and values.size % cols == 0 else values.reshape(1, -1)
        names = sensor_names if len(sensor_names) == values.shape[1] else ()
        return cls(
            rig_id=rig_id,
            seq=m.seq,
            t_s=m.t_s,
            applied_pressure_mpa=m.applied_pressure_mpa,
            load_n=m.load_n,
            values=values,
            clamped=m.clamped,
            late=m.late,
            epoch=m.epoch,
            skipped=skipped,
            sensor_names=names,
            server_time_unix_ns=server_time_unix_ns,
            decimated=decimated,
        )


# ----------------------------------------------------------------------------------------
# Sessions
# ----------------------------------------------------------------------------------------


@dataclass(frozen=True)
class RigSettings:
    """The sensors and clamp range one rig of a session uses (``pamrc.v1.RigSettings``,
    as :attr:`SessionInfo.rig_settings` reports them): the session's own, or what
    ``create_session(rig_sensors=..., rig_clamps=...)`` gave this rig."""

    rig_id: str
    #: Sensors of this rig's part of the state x_n, in state order.
    sensors: Tuple[str, ...]
    #: Eq. 6 clamp range of this rig's command in closed loop, MPa.
    clamp_min_mpa: float
    clamp_max_mpa: float

    @property
    def clamp_mpa(self) -> Tuple[float, float]:
        """``(u_min, u_max)``, MPa."""
        return (self.clamp_min_mpa, self.clamp_max_mpa)

    @classmethod
    def from_proto(cls, m: pb.RigSettings) -> RigSettings:
        """From ``pamrc.v1.RigSettings``."""
        return cls(
            rig_id=m.rig_id,
            sensors=tuple(m.sensors),
            clamp_min_mpa=m.clamp_min_mpa,
            clamp_max_mpa=m.clamp_max_mpa,
        )


@dataclass(frozen=True)
class SessionInfo:
    """A session's settings and progress (``pamrc.v1.SessionInfo``)."""

    session_id: str
    owner: str
    rig_ids: Tuple[str, ...]
    #: The session's sensors (every rig's, unless :attr:`rig_settings` says otherwise).
    sensors: Tuple[str, ...]
    #: D = L x the sum over the rigs of their sensor counts (sensors x L x rigs when
    #: every rig uses the session's sensors).
    state_dim: int
    #: K = rigs.
    outputs: int
    state: SessionState
    #: Steps taken.
    steps: int
    #: Rows collected for training so far.
    collected: int
    has_readout: bool
    closed_loop: bool
    #: Empty unless the session records.
    recording_id: str
    #: Why the session failed (state FAILED).
    error: str
    queued_phases: int
    #: The session's Eq. 6 clamp range, MPa (every rig's, unless :attr:`rig_settings`
    #: says otherwise).
    clamp_min_mpa: float
    clamp_max_mpa: float
    #: Label of the running phase; empty when idle.
    phase: str = ""
    #: Kind of the running phase (``UNSPECIFIED`` when idle).
    phase_kind: PhaseKind = PhaseKind.UNSPECIFIED
    #: The last fit of the readout, if any.
    last_train: Optional[TrainResult] = None
    #: Per rig, in :attr:`rig_ids` order: the sensors and clamp range it uses (empty
    #: from a server that predates per-rig settings).
    rig_settings: Tuple[RigSettings, ...] = ()
    #: A notice for the session's owner: another principal's booking of one of its rigs
    #: that will end the session, and when; empty if none.
    notice: str = ""

    def settings_of(self, rig_id: str) -> RigSettings:
        """The sensors and clamp range rig ``rig_id`` uses in this session (from
        :attr:`rig_settings`, else the session's own); ``KeyError`` for a rig not in the
        session."""
        for r in self.rig_settings:
            if r.rig_id == rig_id:
                return r
        if rig_id in self.rig_ids:
            return RigSettings(rig_id, self.sensors, self.clamp_min_mpa, self.clamp_max_mpa)
        raise KeyError(f"rig {rig_id!r} is not in session {self.session_id}; its rigs: {list(self.rig_ids)}")

    @classmethod
    def from_proto(cls, m: pb.SessionInfo) -> SessionInfo:
        """From ``pamrc.v1.SessionInfo``."""
        return cls(
            session_id=m.session_id,
            owner=m.owner,
            rig_ids=tuple(m.rig_ids),
            sensors=tuple(m.sensors),
            state_dim=m.state_dim,
            outputs=m.outputs,
            state=_enum(SessionState, m.state),
            steps=m.steps,
            collected=m.collected,
            has_readout=m.has_readout,
            closed_loop=m.closed_loop,
            recording_id=m.recording_id,
            error=m.error,
            queued_phases=m.queued_phases,
            clamp_min_mpa=m.clamp_min_mpa,
            clamp_max_mpa=m.clamp_max_mpa,
            phase=m.phase,
            phase_kind=_enum(PhaseKind, m.phase_kind),
            last_train=TrainResult.from_proto(m.last_train) if m.HasField("last_train") else None,
            rig_settings=tuple(RigSettings.from_proto(r) for r in m.rig_settings),
            notice=m.notice,
        )


@dataclass(frozen=True, eq=False)
class TrainResult:
    """What training measured (``pamrc.v1.TrainResponse``)."""

    #: NMSE on the training rows, per output.
    train_nmse: FloatArray
    #: NMSE on the validation block, when lambda was chosen by validation.
    validation_nmse: Optional[float]
    #: The ridge parameter used.
    lambda_: float
    #: Rows trained on.
    rows: int

    @classmethod
    def from_proto(cls, m: pb.TrainResponse) -> TrainResult:
        """From ``pamrc.v1.TrainResponse``."""
        return cls(
            train_nmse=_array(m.train_nmse),
            validation_nmse=m.validation_nmse if m.HasField("validation_nmse") else None,
            lambda_=getattr(m, "lambda"),
            rows=m.rows,
        )


@dataclass(frozen=True, eq=False)
class PhaseResult:
    """The outcome of one phase (``pamrc.v1.PhaseResult``)."""

    index: int
    label: str
    kind: PhaseKind
    first_step: int
    steps: int
    #: TRAIN: the fit.
    train: Optional[TrainResult]
    #: OPEN with a readout and a target: NMSE of y_hat against it, the mean over the
    #: outputs (:attr:`output_nmse` has each).
    nmse: Optional[float]
    #: The NMSE per output (one per rig, in ``rig_ids`` order) when :attr:`nmse` is
    #: set; empty otherwise.
    output_nmse: FloatArray = field(default_factory=lambda: np.zeros(0))
    #: A phase that learned online: the updates it made (0 otherwise).
    online_updates: int = 0
    #: A phase that learned online: the readout version at its end (0 otherwise); a
    #: version to ask :meth:`pamrc.Session.readout` for.
    readout_version: int = 0

    @classmethod
    def from_proto(cls, m: pb.PhaseResult) -> PhaseResult:
        """From ``pamrc.v1.PhaseResult``."""
        return cls(
            index=m.index,
            label=m.label,
            kind=_enum(PhaseKind, m.kind),
            first_step=m.first_step,
            steps=m.steps,
            train=TrainResult.from_proto(m.train) if m.HasField("train") else None,
            nmse=m.nmse if m.HasField("nmse") else None,
            output_nmse=_array(m.output_nmse),
            online_updates=m.online_updates,
            readout_version=m.readout_version,
        )


@dataclass(frozen=True)
class SessionChange:
    """A session changed (``pamrc.v1.SessionChange``, from ``Client.watch_sessions``)."""

    kind: SessionChangeKind
    #: The session after the change.
    session: SessionInfo
    #: The session's step count when it changed.
    step: int
    #: PHASE_ENDED: the phase's result.
    result: Optional[PhaseResult]
    #: FAILED, STOPPED: why.
    detail: str
    #: The server's wall-clock time of the change, ns since the Unix epoch.
    server_time_unix_ns: int

    @classmethod
    def from_proto(cls, m: pb.SessionChange) -> SessionChange:
        """From ``pamrc.v1.SessionChange``."""
        return cls(
            kind=_enum(SessionChangeKind, m.kind),
            session=SessionInfo.from_proto(m.session),
            step=m.step,
            result=PhaseResult.from_proto(m.result) if m.HasField("result") else None,
            detail=m.detail,
            server_time_unix_ns=m.server_time_unix_ns,
        )


@dataclass(frozen=True)
class RunResult:
    """Answer to queuing phases (``pamrc.v1.RunResponse``)."""

    #: Step index of the first queued step.
    first_step: int
    session: SessionInfo
    #: With ``wait``: the phases' results.
    results: Tuple[PhaseResult, ...]

    @classmethod
    def from_proto(cls, m: pb.RunResponse) -> RunResult:
        """From ``pamrc.v1.RunResponse``."""
        return cls(
            first_step=m.first_step,
            session=SessionInfo.from_proto(m.session),
            results=tuple(PhaseResult.from_proto(r) for r in m.results),
        )


@dataclass(frozen=True, eq=False)
class StepEvent:
    """One step of a session (``pamrc.v1.StepEvent``); arrays have one entry per rig
    (``u_mpa``, ``load_n``) or per output (``y_hat``, ``target``)."""

    #: Session step index n.
    n: int
    #: Phase label.
    phase: str
    phase_kind: PhaseKind
    closed: bool
    u_mpa: FloatArray
    #: Empty without a readout.
    y_hat: FloatArray
    #: Empty when the phase has no target.
    target: FloatArray
    load_n: FloatArray
    #: x_n, when asked for (else ``None``).
    state: Optional[FloatArray]
    #: Raw samples per rig, when asked for.
    samples: Tuple[Samples, ...]
    #: Steps this observer missed since its previous event.
    skipped: int
    #: The server's wall-clock time of the step, ns since the Unix epoch (0 when replayed).
    server_time_unix_ns: int = 0
    #: Steps left out before this one because of ``max_rate_hz``.
    decimated: int = 0
    #: Read back from the recording (``steps(from_step=...)``), not live.
    replayed: bool = False
    #: Version of the readout after the step: 0 before any, one more at every change (set,
    #: trained, or one online update); with :attr:`n` it names a snapshot
    #: (:meth:`pamrc.Session.readout`). 0 on replayed steps (a recording keeps no versions).
    readout_version: int = 0
    #: The online update made at this step, if any: ``|W_new - W_old|`` (Frobenius norm,
    #: intercepts included, in the readout's units: MPa per state unit); ``None`` on steps
    #: that did not update.
    weight_change_norm: Optional[float] = None
    #: A notice for whoever watches the session, on every step while it holds (another
    #: principal's booking of one of its rigs begins at the time it names and will end the
    #: session then); empty when none.
    notice: str = ""

    @classmethod
    def from_proto(cls, m: pb.StepEvent, rig_ids: Tuple[str, ...] = ()) -> StepEvent:
        """From ``pamrc.v1.StepEvent``; ``rig_ids`` (the session's) name the samples."""
        samples = tuple(
            Samples.from_proto(s, rig_id=rig_ids[i] if i < len(rig_ids) else "") for i, s in enumerate(m.samples)
        )
        return cls(
            n=m.n,
            phase=m.phase,
            phase_kind=_enum(PhaseKind, m.phase_kind),
            closed=m.closed,
            u_mpa=_array(m.u_mpa),
            y_hat=_array(m.y_hat),
            target=_array(m.target),
            load_n=_array(m.load_n),
            state=_array(m.state) if len(m.state) else None,
            samples=samples,
            skipped=m.skipped,
            server_time_unix_ns=m.server_time_unix_ns,
            decimated=m.decimated,
            replayed=m.replayed,
            readout_version=m.readout_version,
            weight_change_norm=m.weight_change_norm if m.HasField("weight_change_norm") else None,
            notice=m.notice,
        )


@dataclass(frozen=True)
class Started:
    """RunProtocol event: the session the protocol runs on (``ProtocolEvent.started``)."""

    session: SessionInfo


@dataclass(frozen=True)
class Progress:
    """RunProtocol event: steps done in the running phase (``pamrc.v1.Progress``)."""

    phase_index: int
    label: str
    done_steps: int
    total_steps: int

    @classmethod
    def from_proto(cls, m: pb.Progress) -> Progress:
        """From ``pamrc.v1.Progress``."""
        return cls(m.phase_index, m.label, m.done_steps, m.total_steps)


@dataclass(frozen=True)
class PhaseDone:
    """RunProtocol event: a phase ended (``ProtocolEvent.phase_done``)."""

    result: PhaseResult


@dataclass(frozen=True)
class Finished:
    """RunProtocol event: every phase ended (``ProtocolEvent.finished``)."""

    session: SessionInfo


@dataclass(frozen=True)
class Notice:
    """RunProtocol event: a notice for whoever runs the protocol, sent once when it is
    given (``ProtocolEvent.notice``): another principal's booking of one of the session's
    rigs begins at the time it names and will end the session then (its stream ends with
    :class:`pamrc.errors.Aborted` naming the booking)."""

    text: str

    def __str__(self) -> str:
        return self.text


#: What iterating a protocol run yields.
ProtocolEvent = Union[Started, Progress, PhaseDone, StepEvent, Finished, Notice]


def protocol_event_from_proto(m: pb.ProtocolEvent, rig_ids: Tuple[str, ...] = ()) -> Optional[ProtocolEvent]:
    """The Python value of a ``pamrc.v1.ProtocolEvent`` (``None`` for an empty one)."""
    which = m.WhichOneof("event")
    if which == "started":
        return Started(SessionInfo.from_proto(m.started))
    if which == "progress":
        return Progress.from_proto(m.progress)
    if which == "phase_done":
        return PhaseDone(PhaseResult.from_proto(m.phase_done))
    if which == "step":
        return StepEvent.from_proto(m.step, rig_ids)
    if which == "finished":
        return Finished(SessionInfo.from_proto(m.finished))
    if which == "notice":
        return Notice(m.notice)
    return None


# ----------------------------------------------------------------------------------------
# Readouts, analysis, recordings
# ----------------------------------------------------------------------------------------


#: Format tag of readout documents (``pamrc.readout.v1``).
READOUT_FORMAT = "pamrc.readout.v1"


@dataclass(frozen=True, eq=False)
class Readout:
    """A trained readout with its metadata (``pamrc.v1.ReadoutDocument``).

    :attr:`json` is the server's document, unchanged: give it (or this object) back to
    :meth:`pamrc.Session.put_readout` to reuse the readout. :attr:`document` is the same,
    parsed.

    The readout is ``y = W x + b`` in raw units: ``x`` the state x_n (the sensors' own
    units: MPa, N, mm, ...), ``y`` the outputs (MPa for the next-input target).
    :meth:`to_reservoirpy` and :meth:`from_reservoirpy` convert it to and from a fitted
    ``reservoirpy.nodes.Ridge``.
    """

    json: str
    #: D.
    state_dim: int
    #: K.
    outputs: int
    lambda_: float
    document: Dict[str, Any] = field(default_factory=dict)
    #: The principal that owns it (the session's owner).
    owner: str = ""
    visibility: Visibility = Visibility.PRIVATE
    #: Its version (:attr:`StepEvent.readout_version`: one more at every change of the
    #: session's readout; 0 in a document made here, by :meth:`from_weights`).
    version: int = 0
    #: The session step it was taken after.
    step: int = 0
    #: The versions the session keeps a snapshot of, oldest first: what
    #: ``session.readout(version=...)`` can return.
    kept_versions: Tuple[int, ...] = ()

    def _find(self, key: str) -> Any:
        """``key`` at the top of the document or in a nested ``readout`` object."""
        if key in self.document:
            return self.document[key]
        inner = self.document.get("readout")
        if isinstance(inner, dict) and key in inner:
            return inner[key]
        raise KeyError(f"the readout document has no {key!r}; keys: {sorted(self.document)}")

    @property
    def weights(self) -> FloatArray:
        """K x D weights (paper Eq. 4, W_out without the bias row)."""
        w = np.asarray(self._find("weights"), dtype=np.float64)
        return w.reshape(self.outputs, self.state_dim) if w.ndim == 1 else w

    @property
    def bias(self) -> FloatArray:
        """The K intercepts."""
        return np.asarray(self._find("bias"), dtype=np.float64)

    def predict(self, states: npt.ArrayLike) -> FloatArray:
        """Outputs ``y = W x + b`` of one state (D,) or of rows of states (T x D)."""
        x = np.asarray(states, dtype=np.float64)
        return x @ self.weights.T + self.bias

    def to_reservoirpy(self, *, name: Optional[str] = None) -> Any:
        """A fitted ``reservoirpy.nodes.Ridge`` (ReservoirPy 0.4.2) computing the same
        outputs: ``Wout`` = :attr:`weights` transposed (D x K), ``bias`` = :attr:`bias`
        (K,), ``ridge`` = :attr:`lambda_`. It runs at once (``node.run(states)``); fitting
        it again refits with ReservoirPy's own convention (raw states, see
        :mod:`pamrc.reservoirpy`). Needs the ``reservoirpy`` extra
        (``pip install "pamrc[reservoirpy]"``)."""
        try:
            from reservoirpy.nodes import Ridge as RpyRidge
        except ImportError as e:
            raise ImportError('Readout.to_reservoirpy needs ReservoirPy 0.4.2: pip install "pamrc[reservoirpy]"') from e
        node = RpyRidge(ridge=float(self.lambda_), Wout=self.weights.T.copy(), bias=self.bias.copy(), name=name)
        node.initialize(np.zeros((self.state_dim,)))
        return node

    @classmethod
    def from_reservoirpy(
        cls,
        node: Any,
        like: Optional[Readout] = None,
        *,
        rigs: Optional[List[str]] = None,
        sensors: Optional[List[str]] = None,
        subsamples: Optional[int] = None,
        clamp_mpa: Optional[Tuple[float, float]] = None,
        rig_sensors: Optional[List[List[str]]] = None,
    ) -> Readout:
        """The readout of a fitted ReservoirPy node with ``Wout`` (D x K) and ``bias``
        (``reservoirpy.nodes.Ridge``, ``RLS``, ``LMS``), as a document
        :meth:`pamrc.Session.put_readout` takes. The session's part of the document (rigs,
        sensors, L, clamp range) comes from ``like`` (e.g. ``session.readout()`` of the
        session, or of one like it) or from the keywords (see :meth:`from_weights`)."""
        wout = getattr(node, "Wout", None)
        if wout is None or callable(wout):
            raise ValueError(
                f"{node!r} has no fitted Wout: fit it first (node.fit(states, targets)), or give a node with weights"
            )
        w = np.atleast_2d(np.asarray(wout, dtype=np.float64))
        raw_bias = getattr(node, "bias", None)
        b = np.zeros(w.shape[1]) if raw_bias is None or callable(raw_bias) else np.asarray(raw_bias, dtype=np.float64)
        return cls.from_weights(
            w.T,
            b.reshape(-1),
            like,
            rigs=rigs,
            sensors=sensors,
            subsamples=subsamples,
            clamp_mpa=clamp_mpa,
            rig_sensors=rig_sensors,
            lambda_=float(getattr(node, "ridge", 0.0) or 0.0),
        )

    @classmethod
    def from_weights(
        cls,
        weights: npt.ArrayLike,
        bias: npt.ArrayLike,
        like: Optional[Readout] = None,
        *,
        rigs: Optional[List[str]] = None,
        sensors: Optional[List[str]] = None,
        subsamples: Optional[int] = None,
        clamp_mpa: Optional[Tuple[float, float]] = None,
        rig_sensors: Optional[List[List[str]]] = None,
        lambda_: float = 0.0,
        n_train: int = 0,
    ) -> Readout:
        """A readout document (``pamrc.readout.v1``) of explicit ``weights`` (K x D) and
        ``bias`` (K,), for :meth:`pamrc.Session.put_readout`.

        The server checks the document against the session it is put on: its ``sensors``
        (and ``rig_sensors``), and ``subsamples`` (L) must be the session's. Take them from
        ``like`` (a :class:`Readout` of that session or of one like it), or give them: the
        keywords replace ``like``'s. Raises :class:`ValueError` on shapes that do not fit
        (K x D weights, K intercepts) or non-finite values, and when ``sensors`` or
        ``subsamples`` are given by neither."""
        w = np.asarray(weights, dtype=np.float64)
        if w.ndim == 1:
            w = w[None, :]
        b = np.asarray(bias, dtype=np.float64).reshape(-1)
        if w.ndim != 2 or w.shape[0] != b.shape[0] or w.shape[0] == 0:
            raise ValueError(f"weights must be K x D and bias K values; got weights {w.shape} and bias {b.shape}")
        if not (np.all(np.isfinite(w)) and np.all(np.isfinite(b))):
            raise ValueError("weights and bias must be finite")
        k, d = w.shape
        base: Dict[str, Any] = dict(like.document) if like is not None else {"format": READOUT_FORMAT}
        base.pop("readout", None)
        for key, value in (
            ("rigs", rigs),
            ("sensors", sensors),
            ("subsamples", subsamples),
            ("clamp_mpa", list(clamp_mpa) if clamp_mpa is not None else None),
            ("rig_sensors", rig_sensors),
        ):
            if value is not None:
                base[key] = list(value) if isinstance(value, (list, tuple)) else value
        missing = [key for key in ("sensors", "subsamples") if key not in base]
        if missing:
            raise ValueError(
                f"the readout document needs {missing}: pass like=session.readout() (a readout of the session, or "
                "of one like it) or give them as keywords"
            )
        base.setdefault("format", READOUT_FORMAT)
        base.setdefault("owner", like.owner if like is not None else "")
        base.setdefault("rigs", [])
        base.setdefault("clamp_mpa", [0.0, 0.5])
        if not base.get("rig_sensors"):
            base.pop("rig_sensors", None)
        base["readout"] = {
            "dim": d,
            "outputs": k,
            "weights": [float(v) for v in w.reshape(-1)],
            "bias": [float(v) for v in b],
            "lambda": float(lambda_),
            "n_train": int(n_train),
        }
        return cls(
            json=json.dumps(base),
            state_dim=d,
            outputs=k,
            lambda_=float(lambda_),
            document=base,
            owner=str(base.get("owner", "")),
            visibility=like.visibility if like is not None else Visibility.PRIVATE,
        )

    @classmethod
    def from_proto(cls, m: pb.ReadoutDocument) -> Readout:
        """From ``pamrc.v1.ReadoutDocument``."""
        try:
            doc = json.loads(m.json) if m.json else {}
        except json.JSONDecodeError:
            doc = {}
        return cls(
            json=m.json,
            state_dim=m.state_dim,
            outputs=m.outputs,
            lambda_=getattr(m, "lambda"),
            document=doc if isinstance(doc, dict) else {"value": doc},
            owner=m.owner,
            visibility=_enum(Visibility, m.visibility),
            version=m.version,
            step=m.step,
            kept_versions=tuple(m.kept_versions),
        )


@dataclass(frozen=True)
class IpcResult:
    """Information processing capacity (``pamrc.v1.IpcResponse``; the document is the
    ``results.json`` of ``pamrc ipc``)."""

    #: C_tot, the sum of every basis's capacity after the threshold.
    total: float
    #: Rank of the centred states: the upper bound of ``total``.
    rank: int
    #: C summed per total degree.
    by_degree: Dict[int, float]
    #: C summed per maximum delay.
    by_delay: Dict[int, float]
    #: The full report, parsed.
    document: Dict[str, Any]

    def components(self) -> Any:
        """Every basis with its capacity as a ``pandas.DataFrame`` (columns ``basis`` --
        a tuple of ``(degree, delay)`` --, ``degree``, ``max_delay``, ``capacity``)."""
        import pandas as pd

        rows = []
        for c in self.document.get("components", []):
            basis = tuple((int(d), int(k)) for d, k in c.get("basis", []))
            rows.append(
                {
                    "basis": basis,
                    "degree": sum(d for d, _ in basis),
                    "max_delay": max((k for _, k in basis), default=0),
                    "capacity": float(c.get("capacity", float("nan"))),
                }
            )
        return pd.DataFrame(rows, columns=["basis", "degree", "max_delay", "capacity"])

    @classmethod
    def from_proto(cls, m: pb.IpcResponse) -> IpcResult:
        """From ``pamrc.v1.IpcResponse``."""
        doc = json.loads(m.json) if m.json else {}
        by_degree = {int(k): float(v) for k, v in doc.get("by_degree", {}).items()}
        by_delay = {int(k): float(v) for k, v in doc.get("by_delay", {}).items()}
        return cls(total=m.total, rank=m.rank, by_degree=by_degree, by_delay=by_delay, document=doc)


@dataclass(frozen=True, eq=False)
class LoadBranch:
    """The diagram's values at one load (``pamrc.v1.LoadBranches``)."""

    load_n: float
    values: FloatArray
    #: "static", "periodic:K" or "chaotic" (EXTREMA / VALUES), by the server's regime
    #: classifier (``pamrc_core::reservoir::regime``).
    regime: str
    dominant_period_s: Optional[float]
    #: The classifier's period of the window, in steps and seconds (None when static).
    period_steps: Optional[float] = None
    period_s: Optional[float] = None
    #: Half the 5–95 % spread of u_n, MPa.
    amplitude_mpa: float = 0.0
    #: Whether u_n rides the clamp, and the share of steps on the clamp.
    rides_clamp: bool = False
    clamp_share: float = 0.0
    #: Share of the spectral power at the fundamental and its harmonics.
    spectral_concentration: float = 0.0

    @classmethod
    def from_proto(cls, m: pb.LoadBranches) -> LoadBranch:
        """From ``pamrc.v1.LoadBranches``."""
        return cls(
            load_n=m.load_n,
            values=_array(m.values),
            regime=m.regime,
            dominant_period_s=m.dominant_period_s if m.HasField("dominant_period_s") else None,
            period_steps=m.period_steps if m.HasField("period_steps") else None,
            period_s=m.period_s if m.HasField("period_s") else None,
            amplitude_mpa=m.amplitude_mpa,
            rides_clamp=m.rides_clamp,
            clamp_share=m.clamp_share,
            spectral_concentration=m.spectral_concentration,
        )


@dataclass(frozen=True)
class Bifurcation:
    """A bifurcation diagram: values per load (``pamrc.v1.BifurcationResponse``)."""

    loads: Tuple[LoadBranch, ...]
    #: EXTREMA / VALUES: the first load whose attractor differs from the first window's
    #: (kind, branches, period, amplitude or clamp riding), and which attribute changed.
    switch_load_n: Optional[float] = None
    switch_change: str = ""
    #: The rule that read the switch (``first_change``, ``abrupt_change`` (Fig. 7A),
    #: ``frequency_interpolation`` (7B), ``first_period_two`` (7C),
    #: ``chaos_after_period_four`` (7D)), one line on what it found, and its whole result.
    switch_rule: str = "first_change"
    switch_reason: str = ""
    switch_detail: Any = None

    def __iter__(self) -> Any:
        return iter(self.loads)

    def __len__(self) -> int:
        return len(self.loads)

    @property
    def loads_n(self) -> FloatArray:
        """The loads, in order."""
        return np.asarray([b.load_n for b in self.loads], dtype=np.float64)

    def points(self) -> Tuple[FloatArray, FloatArray]:
        """``(load_n, value)`` of every point, for a scatter plot."""
        xs = [np.full(b.values.shape, b.load_n) for b in self.loads]
        ys = [b.values for b in self.loads]
        if not xs:
            return np.zeros(0), np.zeros(0)
        return np.concatenate(xs), np.concatenate(ys)

    def to_pandas(self) -> Any:
        """Long format ``pandas.DataFrame``: one row per point (``load_n``, ``value``,
        ``regime``, ``dominant_period_s``)."""
        import pandas as pd

        rows = [
            {"load_n": b.load_n, "value": float(v), "regime": b.regime, "dominant_period_s": b.dominant_period_s}
            for b in self.loads
            for v in b.values
        ]
        return pd.DataFrame(rows, columns=["load_n", "value", "regime", "dominant_period_s"])

    @classmethod
    def from_proto(cls, m: pb.BifurcationResponse) -> Bifurcation:
        """From ``pamrc.v1.BifurcationResponse``."""
        return cls(
            tuple(LoadBranch.from_proto(b) for b in m.loads),
            switch_load_n=m.switch_load_n if m.HasField("switch_load_n") else None,
            switch_change=m.switch_change,
            switch_rule=m.switch_rule or "first_change",
            switch_reason=m.switch_reason,
            switch_detail=json.loads(m.switch_detail_json) if m.switch_detail_json else None,
        )


@dataclass(frozen=True)
class RecordingInfo:
    """A recording's description (``pamrc.v1.RecordingInfo``)."""

    recording_id: str
    session_id: str
    status: RecordingStatus
    #: Rows flushed to disk.
    rows: int
    #: Column names of the Parquet schema.
    columns: Tuple[str, ...]
    #: The manifest JSON, parsed (session settings, rigs, sensors, timestamps).
    manifest: Dict[str, Any]
    #: Always empty: the server does not show its file paths (export the recording).
    path: str
    #: The principal that recorded it (empty: recorded before keys existed).
    owner: str = ""
    visibility: Visibility = Visibility.PRIVATE
    #: Why the recording is interrupted (empty otherwise).
    reason: str = ""
    #: Bytes on disk.
    size_bytes: int = 0

    @classmethod
    def from_proto(cls, m: pb.RecordingInfo) -> RecordingInfo:
        """From ``pamrc.v1.RecordingInfo``."""
        try:
            manifest = json.loads(m.manifest_json) if m.manifest_json else {}
        except json.JSONDecodeError:
            manifest = {"raw": m.manifest_json}
        return cls(
            recording_id=m.recording_id,
            session_id=m.session_id,
            status=_enum(RecordingStatus, m.status),
            rows=m.rows,
            columns=tuple(m.columns),
            manifest=manifest if isinstance(manifest, dict) else {"value": manifest},
            path=m.path,
            owner=m.owner,
            visibility=_enum(Visibility, m.visibility),
            reason=m.reason,
            size_bytes=m.bytes,
        )


def sensors_of(rigs: List[RigState]) -> Dict[str, Tuple[str, ...]]:
    """Sensor names by rig id."""
    return {r.id: r.info.sensor_names for r in rigs}
