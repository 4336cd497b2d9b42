"""Input signals that drive a session's rigs (paper Eq. 1-2, 9-10; ``Signal`` in
``proto/pamrc/v1/service.proto``).

The server generates the series from these descriptions, so a 70 000-step protocol is a
few bytes on the wire; only :class:`Sequence` carries its values. Pressures are in MPa.
Numbers are checked by the server (the client does not second-guess it): a bad one comes
back as :class:`pamrc.errors.InvalidArgument` with the server's message. Only a ``seed``
the message cannot carry (not a whole number in ``0 .. 2**64 - 1``) is refused here, with
the same exception.

>>> Sine(period_s=1.2).to_proto().sine.period_s
1.2
>>> Uniform(0.1, 0.5, seed=3).to_proto().seed
3
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Iterable, Tuple, Union

import numpy as np

from pamrc._check import whole
from pamrc.v1 import service_pb2 as pb

__all__ = [
    "Signal",
    "Sine",
    "Uniform",
    "Logistic",
    "Rossler",
    "Narma2",
    "Sequence",
    "Constant",
    "signal_from_proto",
]


class _SignalBase:
    """Common behaviour: :meth:`to_proto`."""

    def to_proto(self) -> pb.Signal:
        """The ``pamrc.v1.Signal`` message."""
        raise NotImplementedError


@dataclass(frozen=True)
class Sine(_SignalBase):
    """Paper Eq. 1-2: ``u_n = offset + amplitude * sin(2 pi tau n / T)``.

    Defaults are the paper's: A = 0.2 MPa, B = 0.3 MPa, T = 1.2 s.
    """

    amplitude_mpa: float = 0.2
    offset_mpa: float = 0.3
    period_s: float = 1.2

    def to_proto(self) -> pb.Signal:
        """The ``pamrc.v1.Signal`` message."""
        return pb.Signal(
            sine=pb.SineSignal(
                amplitude_mpa=float(self.amplitude_mpa),
                offset_mpa=float(self.offset_mpa),
                period_s=float(self.period_s),
            )
        )


@dataclass(frozen=True)
class Uniform(_SignalBase):
    """``u_n`` i.i.d. uniform on ``[low_mpa, high_mpa]``, from the server's random stream
    ``seed``."""

    low_mpa: float = 0.0
    high_mpa: float = 0.5
    seed: int = 0

    def __post_init__(self) -> None:
        object.__setattr__(self, "seed", whole("seed", self.seed))

    def to_proto(self) -> pb.Signal:
        """The ``pamrc.v1.Signal`` message."""
        return pb.Signal(
            uniform=pb.UniformSignal(low_mpa=float(self.low_mpa), high_mpa=float(self.high_mpa)),
            seed=int(self.seed),
        )


@dataclass(frozen=True)
class Logistic(_SignalBase):
    """Logistic map (paper Eq. 9) ``y_{n+1} = a y_n (1 - y_n)`` mapped onto
    ``[low_mpa, high_mpa]`` by its extremes. Defaults: the paper's chaotic target
    (a = 3.7, y0 = 0.3, 0.1 .. 0.5 MPa)."""

    a: float = 3.7
    y0: float = 0.3
    low_mpa: float = 0.1
    high_mpa: float = 0.5

    def to_proto(self) -> pb.Signal:
        """The ``pamrc.v1.Signal`` message."""
        return pb.Signal(
            logistic=pb.LogisticSignal(
                a=float(self.a), y0=float(self.y0), low_mpa=float(self.low_mpa), high_mpa=float(self.high_mpa)
            )
        )


@dataclass(frozen=True)
class Rossler(_SignalBase):
    """Rössler system (paper Eq. 10), ``y1`` sampled every ``sample_interval`` time units
    and mapped onto ``[low_mpa, high_mpa]``. Defaults: the paper's (a = b = 0.2, c = 5.7,
    every 0.5, 0.1 .. 0.5 MPa)."""

    a: float = 0.2
    b: float = 0.2
    c: float = 5.7
    sample_interval: float = 0.5
    low_mpa: float = 0.1
    high_mpa: float = 0.5

    def to_proto(self) -> pb.Signal:
        """The ``pamrc.v1.Signal`` message."""
        return pb.Signal(
            rossler=pb.RosslerSignal(
                a=float(self.a),
                b=float(self.b),
                c=float(self.c),
                sample_interval=float(self.sample_interval),
                low_mpa=float(self.low_mpa),
                high_mpa=float(self.high_mpa),
            )
        )


@dataclass(frozen=True)
class Narma2(_SignalBase):
    """NARMA2 input (spec Eq. 29): ``s_n`` i.i.d. uniform on ``[low_mpa, high_mpa]``,
    applied directly as pressure, from the server's random stream ``seed``."""

    low_mpa: float = 0.0
    high_mpa: float = 0.5
    seed: int = 0

    def __post_init__(self) -> None:
        object.__setattr__(self, "seed", whole("seed", self.seed))

    def to_proto(self) -> pb.Signal:
        """The ``pamrc.v1.Signal`` message."""
        return pb.Signal(
            narma2=pb.Narma2Signal(low_mpa=float(self.low_mpa), high_mpa=float(self.high_mpa)),
            seed=int(self.seed),
        )


class Sequence(_SignalBase):
    """An explicit pressure sequence ``u_0, u_1, ...`` in MPa (any 1-D array-like).

    A phase reads ``offset + steps`` values from it (one more for a teacher-forced
    COLLECT), so it must be at least that long; the server says so otherwise. The values
    are copied into a read-only float64 array, :attr:`values_mpa`.
    """

    __slots__ = ("values_mpa",)

    values_mpa: np.ndarray[Any, np.dtype[np.float64]]

    def __init__(self, values_mpa: Union[Iterable[float], np.ndarray[Any, Any]]) -> None:
        arr = np.array(values_mpa, dtype=np.float64)
        if arr.ndim != 1:
            raise ValueError(f"Sequence needs a 1-D array of pressures, got shape {arr.shape}")
        arr.setflags(write=False)
        self.values_mpa = arr

    def __len__(self) -> int:
        return int(self.values_mpa.shape[0])

    def __eq__(self, other: object) -> bool:
        return isinstance(other, Sequence) and np.array_equal(self.values_mpa, other.values_mpa, equal_nan=True)

    def __hash__(self) -> int:
        return hash(self.values_mpa.tobytes())

    def __repr__(self) -> str:
        return f"Sequence(<{len(self)} values>)"

    def to_proto(self) -> pb.Signal:
        """The ``pamrc.v1.Signal`` message."""
        return pb.Signal(sequence=pb.SequenceSignal(values_mpa=self.values_mpa.tolist()))


@dataclass(frozen=True)
class Constant(_SignalBase):
    """A constant pressure, MPa."""

    pressure_mpa: float = 0.0

    def to_proto(self) -> pb.Signal:
        """The ``pamrc.v1.Signal`` message."""
        return pb.Signal(constant=pb.ConstantSignal(pressure_mpa=float(self.pressure_mpa)))


#: Any of the signal constructors.
Signal = Union[Sine, Uniform, Logistic, Rossler, Narma2, Sequence, Constant]

_SIGNAL_TYPES: Tuple[type, ...] = (Sine, Uniform, Logistic, Rossler, Narma2, Sequence, Constant)


def is_signal(obj: object) -> bool:
    """Whether ``obj`` is one of the signal constructors' values."""
    return isinstance(obj, _SIGNAL_TYPES)


def signal_from_proto(msg: pb.Signal) -> Signal:
    """The Python value of a ``pamrc.v1.Signal`` message (inverse of ``to_proto``)."""
    kind = msg.WhichOneof("kind")
    if kind == "sine":
        return Sine(msg.sine.amplitude_mpa, msg.sine.offset_mpa, msg.sine.period_s)
    if kind == "uniform":
        return Uniform(msg.uniform.low_mpa, msg.uniform.high_mpa, seed=msg.seed)
    if kind == "logistic":
        m = msg.logistic
        return Logistic(m.a, m.y0, m.low_mpa, m.high_mpa)
    if kind == "rossler":
        r = msg.rossler
        return Rossler(r.a, r.b, r.c, r.sample_interval, r.low_mpa, r.high_mpa)
    if kind == "narma2":
        return Narma2(msg.narma2.low_mpa, msg.narma2.high_mpa, seed=msg.seed)
    if kind == "sequence":
        return Sequence(list(msg.sequence.values_mpa))
    if kind == "constant":
        return Constant(msg.constant.pressure_mpa)
    raise ValueError("Signal message without a kind")
