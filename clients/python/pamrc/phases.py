"""Phases, load schedules, targets and ridge settings: the pieces of a protocol
(``Phase``, ``LoadSchedule``, ``Target``, ``RidgeSettings`` in ``service.proto``).

A protocol is a list of phases that the server runs next to the rigs::

    from pamrc import Phase, Sine, LoadSchedule

    sine = Sine(period_s=1.2)
    protocol = [
        Phase.washout(sine, 1000, load=LoadSchedule.constant(100)),
        Phase.collect(sine, 4000, offset=1000),
        Phase.train(ridge=1e-4),
        Phase.open(sine, 1000, offset=5000),
        Phase.closed(62000, load=LoadSchedule.ramp(100, 250, 5, every_steps=2000)),
    ]

The builders take the signal first, then the steps, as :class:`pamrc.Session`'s methods
(``session.collect(sine, 4000)``) and the Rust client's do; the old order
``Phase.collect(4000, sine)`` still works and warns (``DeprecationWarning``).

On a multi-rig session (multi-PAM: the muscles of an arm), ``rig_loads`` gives single rigs
their own load during a phase; the others follow ``load`` (or keep theirs)::

    Phase.washout(sine, 500, load=100, rig_loads={"sim-1": LoadSchedule.ramp(100, 200, 10, 50)})

A phase can also learn its readout online (issue 26): recursive least squares or
(normalised) LMS, teacher forced, in an OPEN phase, FORCE in a CLOSED one::

    from pamrc import Online

    Phase.online(sine, 5000, Online.rls(forgetting_factor=0.999))
    Phase.closed(2000, signal=sine, online=Online.force(alpha=1.0))

Each update is a new readout version (:attr:`pamrc.StepEvent.readout_version`,
``session.readout(version=...)``).

Wherever a signal is asked for, a signal constructor (:class:`pamrc.Sine`, ...), a 1-D
array of pressures (becomes a :class:`pamrc.Sequence`), or a list with one signal per rig
is accepted.
"""

from __future__ import annotations

import math
import numbers
import warnings
from dataclasses import dataclass
from typing import Any, Iterable, List, Mapping, Optional, Tuple, Union
from typing import Sequence as Seq

import numpy as np

from pamrc._check import U32_MAX, whole
from pamrc.errors import InvalidArgument
from pamrc.models import OnlineIntercept, OnlineLearnerKind, PhaseKind, TargetKind
from pamrc.signals import Sequence, Signal, is_signal, signal_from_proto
from pamrc.v1 import service_pb2 as pb

__all__ = [
    "LoadSchedule",
    "LoadLike",
    "RigLoadsLike",
    "rig_loads_tuple",
    "Ridge",
    "RidgeLike",
    "Target",
    "Online",
    "OnlineLike",
    "Phase",
    "SignalLike",
    "signals_tuple",
    "as_ridge",
    "ridge_proto",
]

#: What a phase accepts as its drive: one signal, a 1-D array of pressures, or one per rig.
SignalLike = Union[Signal, Seq[Signal], "np.ndarray[Any, Any]", Seq[float]]


@dataclass(frozen=True)
class LoadSchedule:
    """Load from ``start_n``, changed by ``step_n`` every ``every_steps`` steps, never
    past ``stop_n`` (``pamrc.v1.LoadSchedule``). ``every_steps = 0`` holds ``start_n``.

    ``every_steps`` must be a whole number >= 0, and >= 1 when ``step_n`` is not 0 (a
    step that never applies is refused rather than ignored):
    :class:`pamrc.errors.InvalidArgument` (a ``ValueError``) otherwise. The loads
    themselves are checked by the server, against the rigs' limits."""

    start_n: float
    stop_n: Optional[float] = None
    step_n: float = 0.0
    every_steps: int = 0

    def __post_init__(self) -> None:
        every = whole("every_steps", self.every_steps, 0, note="0 holds start_n")
        object.__setattr__(self, "every_steps", every)
        check_ramp("every_steps", every, "step_n", self.step_n)

    @classmethod
    def constant(cls, load_n: float) -> LoadSchedule:
        """A constant load."""
        return cls(start_n=load_n, stop_n=load_n, step_n=0.0, every_steps=0)

    @classmethod
    def ramp(cls, start_n: float, stop_n: float, step_n: float, every_steps: int) -> LoadSchedule:
        """``start_n``, then ``+step_n`` every ``every_steps`` steps up to ``stop_n`` (the
        paper's sweep: ``ramp(100, 250, 5, 2000)``)."""
        return cls(start_n=start_n, stop_n=stop_n, step_n=step_n, every_steps=every_steps)

    def load_at(self, i: int) -> float:
        """The load at step ``i`` of the schedule (the server's rule, for plots)."""
        stop = self.start_n if self.stop_n is None else self.stop_n
        if self.every_steps == 0 or self.step_n == 0.0:
            return float(self.start_n)
        v = self.start_n + self.step_n * (i // self.every_steps)
        return float(min(v, stop) if self.step_n > 0 else max(v, stop))

    def to_proto(self) -> pb.LoadSchedule:
        """The ``pamrc.v1.LoadSchedule`` message."""
        stop = self.start_n if self.stop_n is None else self.stop_n
        return pb.LoadSchedule(
            start_n=float(self.start_n),
            stop_n=float(stop),
            step_n=float(self.step_n),
            every_steps=int(self.every_steps),
        )

    @classmethod
    def from_proto(cls, m: pb.LoadSchedule) -> LoadSchedule:
        """From ``pamrc.v1.LoadSchedule``."""
        return cls(m.start_n, m.stop_n, m.step_n, m.every_steps)


def check_ramp(every_name: str, every: int, step_name: str, step: float) -> None:
    """Refuses a load step with no interval: ``every = 0`` holds the start load, so the
    step would be ignored."""
    if every == 0 and step != 0:
        raise InvalidArgument(
            f"{every_name} must be a whole number >= 1 when {step_name} != 0, got {every!r} (with {step_name} = "
            f"{step!r}); {every_name} = 0 holds the start load, so the step would never apply"
        )


def _proto_enum(value: int) -> Any:
    """An enum value for a protobuf constructor (its stubs want the protobuf enum type)."""
    return int(value)


#: A load: a :class:`LoadSchedule`, or a constant load in N.
LoadLike = Union[LoadSchedule, float]

#: Loads of single rigs, by rig id: each a :class:`LoadSchedule` or a constant load in N
#: (``{"sim-1": 200.0}``, ``{"arm-0/flexor": LoadSchedule.ramp(100, 200, 10, 50)}``).
RigLoadsLike = Mapping[str, LoadLike]


def _load(load: Union[LoadSchedule, float, None]) -> Optional[LoadSchedule]:
    if load is None or isinstance(load, LoadSchedule):
        return load
    return LoadSchedule.constant(float(load))


def _is_number(v: object) -> bool:
    return isinstance(v, (int, float, np.floating, np.integer)) and not isinstance(v, (bool, np.bool_))


def rig_loads_tuple(rig_loads: Optional[RigLoadsLike], what: str = "rig_loads") -> Tuple[Tuple[str, LoadSchedule], ...]:
    """``(rig_id, schedule)`` pairs of a mapping of loads by rig id (empty for ``None``),
    in the mapping's order; a constant load in N becomes :meth:`LoadSchedule.constant`.

    A key that is not a non-empty string raises :class:`pamrc.errors.InvalidArgument`, a
    value that is neither a :class:`LoadSchedule` nor a number ``TypeError``. Whether the
    rigs belong to the session and the loads are within their limits is the server's to
    check."""
    if rig_loads is None:
        return ()
    if not isinstance(rig_loads, Mapping):
        raise TypeError(
            f"{what} maps rig ids to loads, e.g. {{'sim-1': 200.0}} or {{'sim-1': LoadSchedule.ramp(...)}}; "
            f"got {type(rig_loads).__name__}"
        )
    out = []
    for rig, load in rig_loads.items():
        if not isinstance(rig, str) or not rig:
            raise InvalidArgument(f"{what}: a rig id is a non-empty string (e.g. 'sim-1'), got {rig!r}")
        if isinstance(load, LoadSchedule):
            out.append((rig, load))
        elif _is_number(load):
            out.append((rig, LoadSchedule.constant(float(load))))
        else:
            raise TypeError(
                f"{what}[{rig!r}] must be a load in N or a pamrc.LoadSchedule, got {type(load).__name__} "
                "(leave the rig out to keep its load)"
            )
    return tuple(out)


def rig_loads_proto(pairs: Iterable[Tuple[str, LoadSchedule]]) -> List[pb.RigLoad]:
    """``pamrc.v1.RigLoad`` messages of ``(rig_id, schedule)`` pairs."""
    return [pb.RigLoad(rig_id=rig, schedule=s.to_proto()) for rig, s in pairs]


@dataclass(frozen=True)
class Ridge:
    """Ridge settings of the readout (``pamrc.v1.RidgeSettings``): a fixed ``lambda_``
    (0 = the server default 1e-4), or a ``grid`` of candidates chosen on the last 10% of
    the collected rows."""

    lambda_: float = 0.0
    grid: Tuple[float, ...] = ()

    def to_proto(self) -> pb.RidgeSettings:
        """The ``pamrc.v1.RidgeSettings`` message."""
        msg = pb.RidgeSettings(lambda_grid=[float(x) for x in self.grid])
        setattr(msg, "lambda", float(self.lambda_))
        return msg


#: A :class:`Ridge`, a fixed lambda (float), or a grid of candidates (sequence of floats).
RidgeLike = Union[Ridge, float, Seq[float], None]


def as_ridge(ridge: RidgeLike) -> Optional[Ridge]:
    """The :class:`Ridge` of ``ridge``: a fixed lambda for a number, a grid for a sequence
    (``None`` for ``None``)."""
    if ridge is None or isinstance(ridge, Ridge):
        return ridge
    if isinstance(ridge, (int, float, np.floating, np.integer)):
        return Ridge(lambda_=float(ridge))
    return Ridge(grid=tuple(float(x) for x in ridge))


def ridge_proto(ridge: RidgeLike) -> Optional[pb.RidgeSettings]:
    """``pamrc.v1.RidgeSettings`` of ``ridge`` (``None`` for ``None``)."""
    r = as_ridge(ridge)
    return None if r is None else r.to_proto()


@dataclass(frozen=True)
class Target:
    """What a COLLECT phase learns (``pamrc.v1.Target``): the next input (teacher forcing,
    the default) or a sensor reading at a sub-sample of the same step."""

    kind: TargetKind = TargetKind.NEXT_INPUT
    sensor: str = ""
    subsample: int = 0

    def __post_init__(self) -> None:
        object.__setattr__(self, "subsample", whole("subsample", self.subsample, 0, U32_MAX))

    @classmethod
    def next_input(cls) -> Target:
        """Teacher forcing: each rig's next input p*_{n+1}."""
        return cls(TargetKind.NEXT_INPUT)

    @classmethod
    def sensor_at(cls, sensor: str, subsample: int = 0) -> Target:
        """Sensor ``sensor`` of each rig at sub-sample ``subsample`` of the same step (e.g.
        length emulation)."""
        return cls(TargetKind.SENSOR, sensor, subsample)

    def to_proto(self) -> pb.Target:
        """The ``pamrc.v1.Target`` message."""
        return pb.Target(kind=_proto_enum(self.kind), sensor=self.sensor, subsample=int(self.subsample))


#: How the intercept of RLS / FORCE is learned: an :class:`pamrc.OnlineIntercept`, or its
#: name (``"joint"``, ``"error_mean"``, ``"fixed"``).
InterceptLike = Union[OnlineIntercept, str]

#: The server's default learning rate of LMS.
_LMS_DEFAULT_RATE = 0.1
#: Normalised LMS diverges at and above this rate.
_NLMS_MAX_RATE = 2.0


def _intercept(value: Optional[InterceptLike]) -> OnlineIntercept:
    if value is None:
        return OnlineIntercept.UNSPECIFIED
    if isinstance(value, str):
        try:
            return OnlineIntercept[value.upper()]
        except KeyError:
            raise InvalidArgument(
                f"intercept must be 'joint', 'error_mean' or 'fixed' (or a pamrc.OnlineIntercept), got {value!r}"
            ) from None
    return OnlineIntercept(value)


def _positive(name: str, value: Optional[float], note: str) -> Optional[float]:
    """``value`` as a finite float > 0 (``None`` stays ``None``: the server's default)."""
    if value is None:
        return None
    if not isinstance(value, numbers.Real) or isinstance(value, bool):
        raise TypeError(f"{name} must be a number > 0, got {value!r} ({type(value).__name__})")
    x = float(value)
    if not (math.isfinite(x) and x > 0.0):
        raise InvalidArgument(f"{name} must be a finite number > 0 ({note}), got {value!r}")
    return x


@dataclass(frozen=True)
class Online:
    """Online learning of a phase's readout (``pamrc.v1.OnlineLearning``). Build with
    :meth:`rls`, :meth:`lms` or :meth:`force` and give it to :meth:`Phase.online`,
    ``Phase.open(..., online=...)`` or ``Phase.closed(..., online=...)``.

    ``None`` leaves a setting to the server's default: forgetting factor 1, alpha 1,
    learning rate 0.1, normalised LMS, intercept learned jointly, an update every step,
    learning in standard units (from the session's states before the phase: run a washout
    first, or ``standardise=False``). The learner learns against the phase's target (the next
    input of the phase's signal, or a sensor: :class:`Target`); an OPEN phase without a
    readout starts from zero weights.

    Checked when built: :class:`pamrc.errors.InvalidArgument` (a ``ValueError``) names
    the argument and what to use instead. The server checks the rest (the window against
    the phase, the signal's length, the update's cost against its
    ``max_online_work_per_s``: then it names ``online.every_steps``)."""

    #: RLS or LMS (OPEN phases), FORCE (CLOSED phases).
    learner: OnlineLearnerKind
    #: RLS / FORCE: lambda_f in (0, 1]; 1 forgets nothing, 0.999 remembers about 1,000 steps.
    forgetting_factor: Optional[float] = None
    #: RLS / FORCE: alpha > 0 of P0 = I / alpha (in the learner's units: standard units
    #: unless ``standardise=False``).
    alpha: Optional[float] = None
    #: RLS / FORCE: how the intercept is learned (``UNSPECIFIED``: joint).
    intercept: OnlineIntercept = OnlineIntercept.UNSPECIFIED
    #: LMS: the rate mu > 0 (< 2 when normalised).
    learning_rate: Optional[float] = None
    #: LMS: divide each step by |phi|^2 (normalised LMS).
    normalised: Optional[bool] = None
    #: LMS: learn the intercept.
    fit_intercept: Optional[bool] = None
    #: Update every k-th step of the window (k >= 1).
    every_steps: Optional[int] = None
    #: First phase step that updates.
    start_step: int = 0
    #: Phase step where the updates stop, exclusive (``None``: the phase's end).
    stop_step: Optional[int] = None
    #: Continue the previous online phase's learner (its P and count) instead of P0.
    resume: bool = False
    #: Learn in standard units (each state value centred and scaled by the session's
    #: states before the phase: the session needs some, e.g. a washout, or the server
    #: refuses); ``False``: on the raw state, as ReservoirPy does.
    standardise: Optional[bool] = None

    def __post_init__(self) -> None:
        try:
            kind = OnlineLearnerKind(self.learner)
        except ValueError:
            kind = OnlineLearnerKind.UNSPECIFIED
        if kind == OnlineLearnerKind.UNSPECIFIED:
            raise InvalidArgument(
                f"learner must be RLS or LMS (an OPEN phase) or FORCE (a CLOSED phase), got {self.learner!r}: "
                "build it with Online.rls(...), Online.lms(...) or Online.force(...)"
            )
        object.__setattr__(self, "learner", kind)
        object.__setattr__(self, "intercept", _intercept(self.intercept))
        name = kind.name.lower()
        if kind == OnlineLearnerKind.LMS:
            for arg in ("forgetting_factor", "alpha"):
                if getattr(self, arg) is not None:
                    raise InvalidArgument(f"{arg} is an RLS/FORCE setting; LMS takes learning_rate and normalised")
            if self.intercept != OnlineIntercept.UNSPECIFIED:
                raise InvalidArgument("intercept is an RLS/FORCE setting; LMS takes fit_intercept=True/False")
        else:
            for arg in ("learning_rate", "normalised", "fit_intercept"):
                if getattr(self, arg) is not None:
                    raise InvalidArgument(f"{arg} is an LMS setting; {name} takes forgetting_factor, alpha, intercept")
        f = self.forgetting_factor
        if f is not None:
            if not isinstance(f, numbers.Real) or isinstance(f, bool):
                raise TypeError(f"forgetting_factor must be a number in (0, 1], got {f!r} ({type(f).__name__})")
            if not (math.isfinite(float(f)) and 0.0 < float(f) <= 1.0):
                raise InvalidArgument(
                    f"forgetting_factor must lie in (0, 1], got {f!r}: 1 forgets nothing, 0.999 remembers about "
                    "1,000 steps"
                )
            object.__setattr__(self, "forgetting_factor", float(f))
        object.__setattr__(self, "alpha", _positive("alpha", self.alpha, "P0 = I/alpha; small: the data count at once"))
        rate = _positive("learning_rate", self.learning_rate, "the LMS step size; 0.1 is conservative")
        object.__setattr__(self, "learning_rate", rate)
        normalised = True if self.normalised is None else bool(self.normalised)
        if kind == OnlineLearnerKind.LMS and normalised and (rate if rate is not None else _LMS_DEFAULT_RATE) >= 2:
            raise InvalidArgument(
                f"learning_rate must be < {_NLMS_MAX_RATE:g} for normalised LMS (it diverges above), got {rate!r}; "
                "use 0 < rate < 2 (0.1 is conservative), or normalised=False"
            )
        if self.every_steps is not None:
            object.__setattr__(
                self, "every_steps", whole("every_steps", self.every_steps, 1, note="1 updates at every step")
            )
        object.__setattr__(self, "start_step", whole("start_step", self.start_step, 0))
        if self.stop_step is not None:
            stop = whole("stop_step", self.stop_step, 0, note="exclusive; None: the phase's end")
            if stop <= self.start_step:
                raise InvalidArgument(
                    f"stop_step must be > start_step ({self.start_step}), got {stop}: the updates run from "
                    "start_step up to, not including, stop_step"
                )
            object.__setattr__(self, "stop_step", stop)
        joint = (
            (self.fit_intercept is None or bool(self.fit_intercept))
            if kind == OnlineLearnerKind.LMS
            else self.intercept in (OnlineIntercept.UNSPECIFIED, OnlineIntercept.JOINT)
        )
        if (self.standardise is None or self.standardise) and not joint:
            what = "fit_intercept=False" if kind == OnlineLearnerKind.LMS else f"intercept={self.intercept.name}"
            raise InvalidArgument(
                f"standardise=True (the default) needs the intercept learned jointly, but {what}: centring the state "
                "moves the intercept. Learn it jointly, or pass standardise=False (raw state, as ReservoirPy)"
            )

    @classmethod
    def rls(
        cls,
        forgetting_factor: Optional[float] = None,
        alpha: Optional[float] = None,
        intercept: Optional[InterceptLike] = None,
        *,
        every_steps: Optional[int] = None,
        start_step: int = 0,
        stop_step: Optional[int] = None,
        resume: bool = False,
        standardise: Optional[bool] = None,
    ) -> Online:
        """Recursive least squares, teacher forced (an OPEN phase): ``forgetting_factor``
        in (0, 1] (default 1), ``alpha`` > 0 of P0 = I/alpha (default 1), ``intercept``
        ``"joint"`` (default), ``"error_mean"`` (ReservoirPy's rule) or ``"fixed"``."""
        return cls(
            OnlineLearnerKind.RLS,
            forgetting_factor=forgetting_factor,
            alpha=alpha,
            intercept=_intercept(intercept),
            every_steps=every_steps,
            start_step=start_step,
            stop_step=stop_step,
            resume=resume,
            standardise=standardise,
        )

    @classmethod
    def lms(
        cls,
        learning_rate: Optional[float] = None,
        normalised: Optional[bool] = None,
        fit_intercept: Optional[bool] = None,
        *,
        every_steps: Optional[int] = None,
        start_step: int = 0,
        stop_step: Optional[int] = None,
        resume: bool = False,
        standardise: Optional[bool] = None,
    ) -> Online:
        """Least mean squares, teacher forced (an OPEN phase): ``learning_rate`` mu > 0
        (default 0.1; < 2 when ``normalised``, the default), ``fit_intercept`` (default
        ``True``)."""
        return cls(
            OnlineLearnerKind.LMS,
            learning_rate=learning_rate,
            normalised=normalised,
            fit_intercept=fit_intercept,
            every_steps=every_steps,
            start_step=start_step,
            stop_step=stop_step,
            resume=resume,
            standardise=standardise,
        )

    @classmethod
    def force(
        cls,
        forgetting_factor: Optional[float] = None,
        alpha: Optional[float] = None,
        intercept: Optional[InterceptLike] = None,
        *,
        every_steps: Optional[int] = None,
        start_step: int = 0,
        stop_step: Optional[int] = None,
        resume: bool = False,
        standardise: Optional[bool] = None,
    ) -> Online:
        """FORCE (Sussillo & Abbott 2009), a CLOSED phase: the RLS rule while the
        readout's clamped output drives the rigs, against the phase's signal as the target
        cycle. Settings as :meth:`rls`."""
        return cls(
            OnlineLearnerKind.FORCE,
            forgetting_factor=forgetting_factor,
            alpha=alpha,
            intercept=_intercept(intercept),
            every_steps=every_steps,
            start_step=start_step,
            stop_step=stop_step,
            resume=resume,
            standardise=standardise,
        )

    @classmethod
    def reservoirpy_rls(cls, alpha: float = 1e-6, forgetting: float = 1.0, fit_bias: bool = True) -> Online:
        """RLS with ReservoirPy 0.4.2's conventions (``reservoirpy.nodes.RLS(alpha,
        forgetting, fit_bias)``): on the raw state, P0 = I/alpha over the state, the
        intercept following the errors' running mean (``fit_bias``) or not learned."""
        return cls.rls(
            forgetting_factor=forgetting,
            alpha=alpha,
            intercept=OnlineIntercept.ERROR_MEAN if fit_bias else OnlineIntercept.FIXED,
            standardise=False,
        )

    @property
    def phase_kind(self) -> PhaseKind:
        """The kind of phase this learner runs in: OPEN for RLS and LMS, CLOSED for FORCE."""
        return PhaseKind.CLOSED if self.learner == OnlineLearnerKind.FORCE else PhaseKind.OPEN

    def to_proto(self) -> pb.OnlineLearning:
        """The ``pamrc.v1.OnlineLearning`` message (unset optionals stay unset)."""
        msg = pb.OnlineLearning(
            learner=_proto_enum(self.learner),
            intercept=_proto_enum(self.intercept),
            start_step=int(self.start_step),
            resume=bool(self.resume),
        )
        for name in (
            "forgetting_factor",
            "alpha",
            "learning_rate",
            "normalised",
            "fit_intercept",
            "every_steps",
            "stop_step",
            "standardise",
        ):
            value = getattr(self, name)
            if value is not None:
                setattr(msg, name, value)
        return msg

    @classmethod
    def from_proto(cls, m: pb.OnlineLearning) -> Online:
        """From ``pamrc.v1.OnlineLearning``."""

        def opt(name: str) -> Any:
            return getattr(m, name) if m.HasField(name) else None

        return cls(
            learner=OnlineLearnerKind(m.learner)
            if m.learner in OnlineLearnerKind._value2member_map_
            else OnlineLearnerKind.UNSPECIFIED,
            forgetting_factor=opt("forgetting_factor"),
            alpha=opt("alpha"),
            intercept=OnlineIntercept(m.intercept)
            if m.intercept in OnlineIntercept._value2member_map_
            else OnlineIntercept.UNSPECIFIED,
            learning_rate=opt("learning_rate"),
            normalised=opt("normalised"),
            fit_intercept=opt("fit_intercept"),
            every_steps=opt("every_steps"),
            start_step=m.start_step,
            stop_step=opt("stop_step"),
            resume=m.resume,
            standardise=opt("standardise"),
        )


#: What ``online=`` takes: an :class:`Online` (``None``: the phase does not learn).
OnlineLike = Optional[Online]


def _is_count(x: object) -> bool:
    """Whether ``x`` is a single number (a step count), not a drive."""
    return isinstance(x, numbers.Real) and not isinstance(x, (bool, np.bool_))


#: The session method of each phase builder (same arguments, same order).
_SESSION_METHOD = {"washout": "washout", "collect": "collect", "open": "drive"}


def _signal_steps(kind: str, signal: Any, steps: Any) -> Tuple[Any, Any]:
    """``(signal, steps)`` of a builder called as ``Phase.kind(signal, steps)``, or in the
    deprecated order ``Phase.kind(steps, signal)`` (a ``DeprecationWarning``): a number
    first and a drive second, or a signal second and none first, can only be that order
    (a drive is never one number, a step count never a signal)."""
    if (_is_count(signal) and not _is_count(steps)) or (is_signal(steps) and not is_signal(signal)):
        warnings.warn(
            f"Phase.{kind}(steps, signal) is deprecated: give the signal first, Phase.{kind}(signal, steps), "
            f"the order of Session.{_SESSION_METHOD[kind]}(signal, steps) and of the Rust client's phase builders",
            DeprecationWarning,
            stacklevel=3,
        )
        return steps, signal
    return signal, steps


def signals_tuple(signal: Optional[SignalLike]) -> Tuple[Signal, ...]:
    """Normalises a phase's drive to a tuple of signals (empty for ``None``): a signal,
    a 1-D array of pressures, a 2-D array (one row per rig), or a list of signals."""
    if signal is None:
        return ()
    if is_signal(signal):
        return (signal,)  # type: ignore[return-value]
    if isinstance(signal, np.ndarray):
        if signal.ndim == 1:
            return (Sequence(signal),)
        if signal.ndim == 2:
            return tuple(Sequence(row) for row in signal)
        raise ValueError(f"a drive array must be 1-D (all rigs) or 2-D (one row per rig), got shape {signal.shape}")
    items: List[Any] = list(signal)  # type: ignore[arg-type]
    if items and all(is_signal(s) for s in items):
        return tuple(items)
    if all(isinstance(s, (int, float, np.floating, np.integer)) for s in items):
        return (Sequence(items),)
    raise TypeError(
        "a drive is a signal (Sine(...), Uniform(...), ...), an array of pressures, or a list of signals "
        f"(one per rig); got {type(signal).__name__}"
    )


@dataclass(frozen=True)
class Phase:
    """One phase of a protocol (``pamrc.v1.Phase``). Build with :meth:`washout`,
    :meth:`collect`, :meth:`train`, :meth:`open` and :meth:`closed`.

    ``steps`` must be a whole number >= 1 (except for TRAIN) and ``offset`` >= 0:
    :class:`pamrc.errors.InvalidArgument` (a ``ValueError``) naming the argument
    otherwise, before anything is sent. :attr:`online_learning` is for OPEN (RLS, LMS) and
    CLOSED (FORCE) phases only, and its ``stop_step`` within ``steps``."""

    kind: PhaseKind
    #: Steps (not for TRAIN).
    steps: int = 0
    #: Drive per rig: one for all rigs, or one per rig.
    signals: Tuple[Signal, ...] = ()
    #: Start index into the signal.
    offset: int = 0
    #: Load schedule applied to every rig during the phase, but those of
    #: :attr:`rig_loads` (``None``: keep).
    load: Optional[LoadSchedule] = None
    #: COLLECT, and phases that learn online (:attr:`online`).
    target: Optional[Target] = None
    #: Label for recordings and progress.
    label: str = ""
    #: TRAIN only: overrides the session's ridge settings.
    ridge: Optional[Ridge] = None
    #: Loads of single rigs during the phase, as ``(rig_id, schedule)`` pairs: each
    #: replaces :attr:`load` for its rig (multi-PAM). Build with ``rig_loads={...}``.
    rig_loads: Tuple[Tuple[str, LoadSchedule], ...] = ()
    #: OPEN or CLOSED: the readout learns online during the phase (see :class:`Online`;
    #: the builders take it as ``online=``, :meth:`online` builds such a phase).
    online_learning: Optional[Online] = None

    def __post_init__(self) -> None:
        # Whole numbers the message can carry; the server checks the rest (its maximum
        # phase length, the signal's length, the loads).
        if self.kind == PhaseKind.TRAIN:
            steps = whole("steps", self.steps, 0, note="ignored by TRAIN")
        else:
            steps = whole("steps", self.steps, 1)
        object.__setattr__(self, "steps", steps)
        object.__setattr__(self, "offset", whole("offset", self.offset, 0))
        if isinstance(self.rig_loads, Mapping):
            object.__setattr__(self, "rig_loads", rig_loads_tuple(self.rig_loads))
        rigs = [r for r, _ in self.rig_loads]
        if len(set(rigs)) != len(rigs):
            raise InvalidArgument(f"rig_loads names a rig twice ({rigs}); give one load per rig")
        if self.rig_loads and self.kind == PhaseKind.TRAIN:
            raise InvalidArgument("a TRAIN phase takes no steps, so no rig_loads; give them to the phases around it")
        if self.online_learning is not None:
            self._check_online(self.online_learning)

    def _check_online(self, online: Online) -> None:
        if not isinstance(online, Online):
            raise TypeError(
                f"online must be a pamrc.Online (Online.rls(...), Online.lms(...), Online.force(...)), "
                f"got {type(online).__name__}"
            )
        if self.kind not in (PhaseKind.OPEN, PhaseKind.CLOSED):
            raise InvalidArgument(
                f"online learning runs in OPEN (RLS, LMS: teacher forced) or CLOSED (FORCE) phases, not in a "
                f"{self.kind.name} phase; use Phase.online(signal, steps, learner)"
            )
        if online.phase_kind != self.kind:
            fix = (
                "FORCE learns while the loop is closed on the readout: use it in a CLOSED phase, or Online.rls/lms "
                "in an OPEN one"
                if self.kind == PhaseKind.OPEN
                else "in a CLOSED phase the readout learns from its own fed-back output: use Online.force(...)"
            )
            raise InvalidArgument(f"online.learner is {online.learner.name} but the phase is {self.kind.name}: {fix}")
        stop = online.stop_step if online.stop_step is not None else self.steps
        if stop > self.steps:
            raise InvalidArgument(
                f"online.stop_step must be <= steps ({self.steps}), got {stop}; leave it None for the phase's end"
            )
        if online.start_step >= stop:
            raise InvalidArgument(
                f"online.start_step must be < the phase's {stop} steps (where the updates stop), "
                f"got {online.start_step}"
            )

    def load_of(self, rig_id: str) -> Optional[LoadSchedule]:
        """The load schedule rig ``rig_id`` follows during the phase: its
        :attr:`rig_loads` entry, else :attr:`load` (``None``: it keeps its load)."""
        for rig, sched in self.rig_loads:
            if rig == rig_id:
                return sched
        return self.load

    @classmethod
    def washout(
        cls,
        signal: SignalLike,
        steps: int,
        *,
        offset: int = 0,
        load: Union[LoadSchedule, float, None] = None,
        rig_loads: Optional[RigLoadsLike] = None,
        label: str = "",
    ) -> Phase:
        """Open loop with ``signal`` for ``steps`` steps; nothing collected.

        ``load`` (a :class:`LoadSchedule`, or a constant load in N) applies to every rig
        of the session, ``rig_loads`` (``{rig_id: load}``) to single rigs instead; rigs
        named by neither keep their load. (The old order ``washout(steps, signal)`` warns.)"""
        signal, steps = _signal_steps("washout", signal, steps)
        return cls(
            PhaseKind.WASHOUT,
            steps,
            signals_tuple(signal),
            offset,
            _load(load),
            None,
            label,
            rig_loads=rig_loads_tuple(rig_loads),
        )

    @classmethod
    def collect(
        cls,
        signal: SignalLike,
        steps: int,
        *,
        target: Optional[Target] = None,
        offset: int = 0,
        load: Union[LoadSchedule, float, None] = None,
        rig_loads: Optional[RigLoadsLike] = None,
        label: str = "",
    ) -> Phase:
        """Open loop with ``signal``; ``(x_n, target)`` rows collected for training.
        The default target is teacher forcing (the next input), which reads one more
        value of the signal than ``steps``. ``load`` and ``rig_loads`` as in
        :meth:`washout`."""
        signal, steps = _signal_steps("collect", signal, steps)
        return cls(
            PhaseKind.COLLECT,
            steps,
            signals_tuple(signal),
            offset,
            _load(load),
            target if target is not None else Target.next_input(),
            label,
            rig_loads=rig_loads_tuple(rig_loads),
        )

    @classmethod
    def train(cls, *, ridge: RidgeLike = None, label: str = "") -> Phase:
        """Fit the readout on everything collected; ``ridge`` overrides the session's
        settings (a lambda, a grid, or a :class:`Ridge`)."""
        return cls(PhaseKind.TRAIN, 0, (), 0, None, None, label, as_ridge(ridge))

    @classmethod
    def open(
        cls,
        signal: SignalLike,
        steps: int,
        *,
        offset: int = 0,
        load: Union[LoadSchedule, float, None] = None,
        rig_loads: Optional[RigLoadsLike] = None,
        label: str = "",
        online: OnlineLike = None,
    ) -> Phase:
        """Open loop with ``signal``; the readout's outputs are computed (and their NMSE
        against the next input is reported: :attr:`pamrc.PhaseResult.nmse`, the mean of
        :attr:`pamrc.PhaseResult.output_nmse`). ``load`` and ``rig_loads`` as in
        :meth:`washout`. ``online`` (:meth:`Online.rls`, :meth:`Online.lms`): the readout
        learns teacher forced against the next input meanwhile (the signal then needs
        ``offset + steps + 1`` values); see :meth:`online`."""
        signal, steps = _signal_steps("open", signal, steps)
        return cls(
            PhaseKind.OPEN,
            steps,
            signals_tuple(signal),
            offset,
            _load(load),
            None,
            label,
            rig_loads=rig_loads_tuple(rig_loads),
            online_learning=online,
        )

    @classmethod
    def online(
        cls,
        signal: SignalLike,
        steps: int,
        learner: Optional[Online] = None,
        *,
        target: Optional[Target] = None,
        offset: int = 0,
        load: Union[LoadSchedule, float, None] = None,
        rig_loads: Optional[RigLoadsLike] = None,
        label: str = "",
    ) -> Phase:
        """A phase whose readout learns online (``Phase.online`` of ``service.proto``),
        one update per step by default, each a new readout version.

        - RLS or LMS (``learner=Online.rls(...)``, the default ``Online.rls()``;
          ``Online.lms(...)``): an OPEN phase, ``signal`` (pressures, MPa) drives the
          rigs and the readout learns teacher forced; its outputs are a priori (each made
          before its step's update).
        - FORCE (``Online.force(...)``): a CLOSED phase; the readout's clamped output
          drives the rigs and ``signal`` is only the target cycle it learns to produce.

        ``target``: the next input of ``signal`` (the default: ``signal`` then needs
        ``offset + steps + 1`` values) or :meth:`Target.sensor_at`. Without a readout an
        OPEN phase starts from zero weights. ``load`` and ``rig_loads`` as in
        :meth:`washout`."""
        learner = Online.rls() if learner is None else learner
        if not isinstance(learner, Online):
            raise TypeError(
                f"learner must be a pamrc.Online (Online.rls(...), Online.lms(...), Online.force(...)), "
                f"got {type(learner).__name__}"
            )
        return cls(
            learner.phase_kind,
            steps,
            signals_tuple(signal),
            offset,
            _load(load),
            target,
            label,
            rig_loads=rig_loads_tuple(rig_loads),
            online_learning=learner,
        )

    @classmethod
    def closed(
        cls,
        steps: int,
        *,
        load: Union[LoadSchedule, float, None] = None,
        rig_loads: Optional[RigLoadsLike] = None,
        signal: Optional[SignalLike] = None,
        offset: int = 0,
        label: str = "",
        online: OnlineLike = None,
    ) -> Phase:
        """Closed loop (paper Eq. 6) for ``steps`` steps: each output, clamped (to its
        rig's clamp range), drives its rig. ``signal`` is optional: the reference the
        outputs are compared with, and what drives the rigs if the phase is switched to
        open loop. ``load`` and ``rig_loads`` as in :meth:`washout`. ``online``
        (:meth:`Online.force`): the readout learns FORCE against ``signal``'s next value
        (the target cycle, ``offset + steps + 1`` values)."""
        return cls(
            PhaseKind.CLOSED,
            steps,
            signals_tuple(signal),
            offset,
            _load(load),
            None,
            label,
            rig_loads=rig_loads_tuple(rig_loads),
            online_learning=online,
        )

    def to_proto(self) -> pb.Phase:
        """The ``pamrc.v1.Phase`` message."""
        msg = pb.Phase(
            kind=_proto_enum(self.kind),
            steps=int(self.steps),
            signals=[s.to_proto() for s in self.signals],
            signal_offset=int(self.offset),
            label=self.label,
        )
        if self.load is not None:
            msg.load.CopyFrom(self.load.to_proto())
        if self.target is not None:
            msg.target.CopyFrom(self.target.to_proto())
        if self.ridge is not None:
            msg.ridge.CopyFrom(self.ridge.to_proto())
        msg.rig_loads.extend(rig_loads_proto(self.rig_loads))
        if self.online_learning is not None:
            msg.online.CopyFrom(self.online_learning.to_proto())
        return msg

    @classmethod
    def from_proto(cls, m: pb.Phase) -> Phase:
        """From ``pamrc.v1.Phase``."""
        return cls(
            kind=PhaseKind(m.kind) if m.kind in PhaseKind._value2member_map_ else PhaseKind.UNSPECIFIED,
            steps=m.steps,
            signals=tuple(signal_from_proto(s) for s in m.signals),
            offset=m.signal_offset,
            load=LoadSchedule.from_proto(m.load) if m.HasField("load") else None,
            target=Target(TargetKind(m.target.kind), m.target.sensor, m.target.subsample)
            if m.HasField("target")
            else None,
            label=m.label,
            ridge=Ridge(getattr(m.ridge, "lambda"), tuple(m.ridge.lambda_grid)) if m.HasField("ridge") else None,
            rig_loads=tuple((r.rig_id, LoadSchedule.from_proto(r.schedule)) for r in m.rig_loads),
            online_learning=Online.from_proto(m.online) if m.HasField("online") else None,
        )


def phases_proto(phases: Iterable[Phase]) -> List[pb.Phase]:
    """Messages of ``phases``; raises ``TypeError`` for anything that is not a
    :class:`Phase`."""
    out = []
    for i, p in enumerate(phases):
        if not isinstance(p, Phase):
            raise TypeError(f"phase {i} is a {type(p).__name__}, not a pamrc.Phase (use Phase.washout(...), ...)")
        out.append(p.to_proto())
    return out
