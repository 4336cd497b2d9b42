"""The settings of a session, in one value: :class:`SessionSettings` (the
``pamrc.v1.CreateSessionRequest`` of :meth:`pamrc.Client.create_session` and the session
part of :meth:`pamrc.Client.run_protocol`)::

    from pamrc import SessionSettings

    settings = SessionSettings(["sim-0"], reset_seed=7, tau_s=0.1, load_n=100.0, record=True)
    with client.create_session(settings) as s:
        ...
    run = client.run_protocol(phases, settings)

The keyword arguments ``create_session(rigs, sensors=..., ...)`` and
``run_protocol(phases, rigs, sensors=..., ...)`` take are the fields of
:class:`SessionSettings` (:class:`SessionKwargs` names them for type checkers) and are
mapped onto it; given together with a :class:`SessionSettings`, they replace its fields
(``create_session(settings, record=False)``).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any, Iterable, List, Mapping, Optional, Tuple, TypedDict, Union
from typing import Sequence as Seq

from pamrc._check import whole
from pamrc.errors import InvalidArgument
from pamrc.phases import Ridge, RidgeLike, as_ridge
from pamrc.v1 import service_pb2 as pb

__all__ = [
    "SessionSettings",
    "SessionKwargs",
    "RigsLike",
    "RigSensorsLike",
    "RigClampsLike",
    "settings_of",
    "session_request",
    "rig_settings_proto",
]

#: A rig id, or rig ids in state order.
RigsLike = Union[str, Iterable[str]]
#: Sensors of single rigs, by rig id (a rig's sensors may be one name): ``{"sim-1": ["length"]}``.
RigSensorsLike = Union[Mapping[str, Union[str, Iterable[str]]], Iterable[Tuple[str, Union[str, Iterable[str]]]]]
#: Eq. 6 clamp ranges of single rigs, by rig id: ``{"sim-1": (0.1, 0.4)}``.
RigClampsLike = Union[Mapping[str, Tuple[float, float]], Iterable[Tuple[str, Tuple[float, float]]]]


class SessionKwargs(TypedDict, total=False):
    """The keyword arguments of ``create_session`` and ``run_protocol`` that become a
    :class:`SessionSettings` (its fields but ``rigs``), for type checkers."""

    sensors: Optional[Union[str, Iterable[str]]]
    clamp: Optional[Tuple[float, float]]
    rig_sensors: Optional[RigSensorsLike]
    rig_clamps: Optional[RigClampsLike]
    ridge: RidgeLike
    record: bool
    reset_seed: Optional[int]
    tau_s: Optional[float]
    load_n: Optional[float]


def _clamp_pair(what: str, clamp: Any) -> Tuple[float, float]:
    """``(u_min, u_max)`` as floats; a clear error for anything that is not a pair."""
    try:
        lo, hi = clamp
        return float(lo), float(hi)
    except (TypeError, ValueError):
        raise InvalidArgument(f"{what} must be a pair (u_min_mpa, u_max_mpa), e.g. (0.0, 0.5); got {clamp!r}") from None


def _names(value: Union[str, Iterable[str], None]) -> Tuple[str, ...]:
    """Sensor names: one name (a ``str``) or several."""
    if value is None:
        return ()
    if isinstance(value, str):
        return (value,)
    return tuple(str(n) for n in value)


def _pairs(what: str, value: Any) -> List[Tuple[str, Any]]:
    """``(rig_id, value)`` pairs of a mapping by rig id (or of pairs); a rig id is a
    non-empty string."""
    if value is None:
        return []
    items = list(value.items()) if isinstance(value, Mapping) else list(value)
    out = []
    for item in items:
        if not isinstance(item, (tuple, list)) or len(item) != 2:
            raise TypeError(f"{what} maps rig ids to values, e.g. {{'sim-1': ...}}; got the entry {item!r}")
        rig, v = item
        if not isinstance(rig, str) or not rig:
            raise InvalidArgument(f"{what}: a rig id is a non-empty string (e.g. 'sim-1'), got {rig!r}")
        out.append((rig, v))
    return out


@dataclass(frozen=True, init=False)
class SessionSettings:
    """Everything a session is created with (``pamrc.v1.CreateSessionRequest``).

    Args:
        rigs: rig id, or ids in state order (multi-PAM: their sensors side by side, one
            output each).
        sensors: sensors in the state (default: all four); one name or several.
        clamp: Eq. 6 clamp ``(u_min, u_max)`` MPa (default ``(0, 0.5)``).
        rig_sensors: multi-PAM: sensors of single rigs' parts of the state, by rig id
            (``{"sim-1": ["length"]}``; a rig left out, or given ``[]``, uses ``sensors``).
        rig_clamps: multi-PAM: Eq. 6 clamp ``(u_min, u_max)`` MPa of single rigs'
            commands, by rig id (a rig left out uses ``clamp``).
        ridge: a lambda, a grid of lambdas (validated), or a :class:`pamrc.Ridge`.
        record: record every step (then :meth:`pamrc.Session.recording`).
        reset_seed: reset the (simulated) rigs first, with this noise seed.
        tau_s: with the reset, the input interval tau, s (default: keep).
        load_n: with the reset, the initial load, N (default: keep).

    The values are normalised once (tuples, floats, a :class:`pamrc.Ridge`); a clamp that
    is not a pair, a rig id that is not a non-empty string or a seed that is not a whole
    number >= 0 raises :class:`pamrc.errors.InvalidArgument` here, before any call. What
    the server checks (known rigs and sensors, ranges, rigs of ``rig_sensors`` and
    ``rig_clamps`` among ``rigs``) it refuses with a message naming the rig.
    ``dataclasses.replace(settings, record=True)`` gives a changed copy.
    """

    rigs: Tuple[str, ...]
    sensors: Tuple[str, ...]
    clamp: Optional[Tuple[float, float]]
    #: ``(rig_id, sensors)`` pairs, in the order given.
    rig_sensors: Tuple[Tuple[str, Tuple[str, ...]], ...]
    #: ``(rig_id, (u_min, u_max))`` pairs, in the order given.
    rig_clamps: Tuple[Tuple[str, Tuple[float, float]], ...]
    ridge: Optional[Ridge]
    record: bool
    reset_seed: Optional[int]
    tau_s: Optional[float]
    load_n: Optional[float]

    def __init__(
        self,
        rigs: RigsLike,
        *,
        sensors: Union[str, Iterable[str], None] = None,
        clamp: Optional[Tuple[float, float]] = None,
        rig_sensors: Optional[RigSensorsLike] = None,
        rig_clamps: Optional[RigClampsLike] = None,
        ridge: RidgeLike = None,
        record: bool = False,
        reset_seed: Optional[int] = None,
        tau_s: Optional[float] = None,
        load_n: Optional[float] = None,
    ) -> None:
        ids = (rigs,) if isinstance(rigs, str) else tuple(rigs)
        for r in ids:
            if not isinstance(r, str):
                raise TypeError(f"rigs: a rig id is a string (e.g. 'sim-0'), got {r!r} ({type(r).__name__})")
        sensor_pairs = tuple((rig, _names(v)) for rig, v in _pairs("rig_sensors", rig_sensors))
        clamp_pairs = tuple(
            (rig, _clamp_pair(f"rig_clamps[{rig!r}]", v)) for rig, v in _pairs("rig_clamps", rig_clamps)
        )
        values = {
            "rigs": ids,
            "sensors": _names(sensors),
            "clamp": None if clamp is None else _clamp_pair("clamp", clamp),
            "rig_sensors": sensor_pairs,
            "rig_clamps": clamp_pairs,
            "ridge": as_ridge(ridge),
            "record": bool(record),
            "reset_seed": None if reset_seed is None else whole("reset_seed", reset_seed),
            "tau_s": None if tau_s is None else float(tau_s),
            "load_n": None if load_n is None else float(load_n),
        }
        for name, value in values.items():
            object.__setattr__(self, name, value)

    def to_proto(self) -> pb.CreateSessionRequest:
        """The ``pamrc.v1.CreateSessionRequest``."""
        req = pb.CreateSessionRequest(rig_ids=list(self.rigs), sensors=list(self.sensors), record=self.record)
        if self.clamp is not None:
            req.clamp_min_mpa, req.clamp_max_mpa = self.clamp
        req.rig_settings.extend(rig_settings_proto(self.rigs, self.rig_sensors, self.rig_clamps))
        if self.ridge is not None:
            req.ridge.CopyFrom(self.ridge.to_proto())
        if self.reset_seed is not None:
            req.reset_seed = self.reset_seed
        if self.tau_s is not None:
            req.tau_s = self.tau_s
        if self.load_n is not None:
            req.load_n = self.load_n
        return req

    @classmethod
    def from_proto(cls, m: pb.CreateSessionRequest) -> SessionSettings:
        """From ``pamrc.v1.CreateSessionRequest`` (e.g. the ``session`` of a queue
        protocol file, :func:`pamrc.load_protocol`). The message's defaults (a clamp of
        both 0, tau and load 0 = keep, a rig entry that changes nothing) become ``None``
        or are left out: the settings mean the same."""
        clamp = (m.clamp_min_mpa, m.clamp_max_mpa)
        return cls(
            tuple(m.rig_ids),
            sensors=tuple(m.sensors),
            clamp=None if clamp == (0.0, 0.0) else clamp,
            rig_sensors=[(r.rig_id, tuple(r.sensors)) for r in m.rig_settings if r.sensors],
            rig_clamps=[
                (r.rig_id, (r.clamp_min_mpa, r.clamp_max_mpa))
                for r in m.rig_settings
                if (r.clamp_min_mpa, r.clamp_max_mpa) != (0.0, 0.0)
            ],
            ridge=Ridge(getattr(m.ridge, "lambda"), tuple(m.ridge.lambda_grid)) if m.HasField("ridge") else None,
            record=m.record,
            reset_seed=m.reset_seed if m.HasField("reset_seed") else None,
            tau_s=m.tau_s or None,
            load_n=m.load_n or None,
        )


#: The fields a keyword argument may set (every field but ``rigs``).
_KEYWORDS = tuple(f.name for f in dataclasses.fields(SessionSettings) if f.name != "rigs")


def settings_of(rigs: Union[RigsLike, SessionSettings], kwargs: Mapping[str, Any], what: str) -> SessionSettings:
    """The :class:`SessionSettings` of a call such as ``create_session(rigs, **kwargs)``:
    built from the rigs and the keyword arguments, or the settings given with the keyword
    arguments replacing their fields. A keyword that is not a setting raises
    ``TypeError`` naming the call (``what``) and the settings there are."""
    unknown = sorted(k for k in kwargs if k not in _KEYWORDS)
    if unknown:
        raise TypeError(
            f"{what}() got unexpected keyword argument(s) {', '.join(unknown)}; the session settings are "
            f"{', '.join(_KEYWORDS)} (see pamrc.SessionSettings)"
        )
    if isinstance(rigs, SessionSettings):
        return dataclasses.replace(rigs, **kwargs) if kwargs else rigs
    return SessionSettings(rigs, **kwargs)


def session_request(rigs: Union[RigsLike, SessionSettings], **settings: Any) -> pb.CreateSessionRequest:
    """The ``pamrc.v1.CreateSessionRequest`` of :meth:`pamrc.Client.create_session`'s
    arguments (``SessionSettings(rigs, **settings).to_proto()``)."""
    return settings_of(rigs, settings, "session_request").to_proto()


def rig_settings_proto(
    rig_ids: Seq[str],
    rig_sensors: Optional[RigSensorsLike],
    rig_clamps: Optional[RigClampsLike],
) -> List[pb.RigSettings]:
    """One ``pamrc.v1.RigSettings`` per rig named by ``rig_sensors`` or ``rig_clamps``:
    the session's rigs in ``rig_ids`` order, then the others (which the server refuses,
    naming them). A rig's sensors may be one name (a ``str``)."""
    sensors_by = {rig: _names(v) for rig, v in _pairs("rig_sensors", rig_sensors)}
    clamps_by = {rig: _clamp_pair(f"rig_clamps[{rig!r}]", v) for rig, v in _pairs("rig_clamps", rig_clamps)}
    named = list(sensors_by) + [r for r in clamps_by if r not in sensors_by]
    order = [r for r in rig_ids if r in named] + [r for r in named if r not in rig_ids]
    out = []
    for rig in order:
        msg = pb.RigSettings(rig_id=rig)
        if rig in sensors_by:
            msg.sensors.extend(sensors_by[rig])
        if rig in clamps_by:
            msg.clamp_min_mpa, msg.clamp_max_mpa = clamps_by[rig]
        out.append(msg)
    return out
