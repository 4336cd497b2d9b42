"""ReservoirPy 0.4.2 interop: a pneumatic artificial muscle as a ReservoirPy node, and
pamrc's ridge convention in ReservoirPy's terms. Needs the ``reservoirpy`` extra
(``pip install "pamrc[reservoirpy]"``); importing this module without ReservoirPy raises
``ImportError`` saying so.

A :class:`PamNode` drives a rig (or the rigs of a multi-PAM session) through a pamrc
server session: its input is the pressure command u_n of each rig, in MPa, one row per
step; its output is the multiplexed state x_n of paper Eq. 3 (each chosen sensor at the L
sub-samples of the step, in the sensors' units: MPa, N, mm, ...). It is the reservoir of
a ReservoirPy model::

    import pamrc
    from pamrc.reservoirpy import PamNode
    from reservoirpy.nodes import Ridge

    with pamrc.Client("127.0.0.1:50051") as client, PamNode.create(client, "sim-0", reset_seed=7) as pam:
        u = 0.3 + 0.2 * np.sin(2 * np.pi * np.arange(5001) * 0.1 / 1.2)   # MPa
        model = pam >> Ridge(ridge=1e-6)
        model.fit(u[:4000, None], u[1:4001, None], warmup=500)          # one step ahead
        y = model.run(u[4000:5000, None])

``pam >> RLS()`` learns online with ``model.partial_fit`` (ReservoirPy then asks the node
for one step at a time, so that is one round trip per step; ``pam.run(X)`` for the states
and ``RLS().partial_fit(states, Y)`` give the same weights in one round trip, since in open
loop the states do not depend on the readout).

**The ridge conventions differ.** pamrc's ridge fit (``session.train(lambda_)``, a TRAIN
phase; ``crates/pamrc-core/src/reservoir/ridge.rs``) z-scores every state column with the
training rows' mean and population standard deviation sigma_j (a constant column keeps
sigma_j = 1), solves ``(Z_c^T Z_c + lambda I) beta = Z_c^T Y_c`` on the centred data and
returns ``W = beta / sigma`` and an unpenalised intercept. ReservoirPy's
``Ridge(ridge=r)`` (``fit_bias=True``) centres but does not scale: its penalty is on the
raw weights. The two are the same fit exactly when ReservoirPy sees the z-scored states
``(x - mean) / sigma``, with ``ridge = lambda`` (:func:`pamrc_ridge` does that and returns
the node in raw units); on raw states ``Ridge(ridge=r)`` is pamrc's fit with a per-column
``lambda_j = r * sigma_j**2``, which pamrc has no setting for.
"""

from __future__ import annotations

import threading
from typing import Any, List, Optional, Tuple, Union

import numpy as np
import numpy.typing as npt

from pamrc.client import Client
from pamrc.errors import DeadlineExceeded, InvalidArgument, ProtocolError
from pamrc.models import FloatArray, Readout
from pamrc.phases import Phase
from pamrc.session import Session
from pamrc.settings import RigsLike
from pamrc.signals import Sequence

try:
    from reservoirpy.node import Node as _Node
    from reservoirpy.nodes import Ridge as _Ridge
except ImportError as _e:  # pragma: no cover - exercised without the extra
    raise ImportError(
        'pamrc.reservoirpy needs ReservoirPy 0.4.2: pip install "pamrc[reservoirpy]" (or reservoirpy==0.4.2)'
    ) from _e

__all__ = ["PamNode", "standard_scale", "pamrc_ridge", "RESERVOIRPY_VERSION"]

#: The ReservoirPy release whose conventions this module was written against.
RESERVOIRPY_VERSION = "0.4.2"
#: Longest wait for the next step of a drive, s.
IDLE_TIMEOUT_S = 30.0


def standard_scale(states: npt.ArrayLike) -> Tuple[FloatArray, FloatArray]:
    """``(mean, sigma)`` of the rows of ``states`` (T x D) as pamrc's ridge fit z-scores
    them: the training rows' mean and population standard deviation, with sigma_j = 1 for
    a column that is constant (sigma_j <= 1e-12 (1 + |mean_j|)), so that its weight stays 0."""
    x = np.asarray(states, dtype=np.float64)
    if x.ndim != 2 or x.shape[0] == 0:
        raise ValueError(f"states must be T x D with T >= 1, got shape {x.shape}")
    mean = x.mean(axis=0)
    sd = np.sqrt(np.maximum(np.mean((x - mean) ** 2, axis=0), 0.0))
    sd = np.where(sd > 1e-12 * (1.0 + np.abs(mean)), sd, 1.0)
    return mean, sd


def pamrc_ridge(states: npt.ArrayLike, targets: npt.ArrayLike, lambda_: float, *, name: Optional[str] = None) -> Any:
    """pamrc's ridge fit (``session.train(lambda_)``: z-scored states, absolute lambda,
    unpenalised intercept) done by ReservoirPy: ``Ridge(ridge=lambda_)`` fitted on the
    z-scored states ``(states - mean) / sigma`` (:func:`standard_scale`), returned as a
    fitted ``reservoirpy.nodes.Ridge`` on the raw states (``Wout`` divided by sigma, the
    intercept moved by the mean). ``states`` is T x D, ``targets`` T x K (or T)."""
    x = np.asarray(states, dtype=np.float64)
    y = np.asarray(targets, dtype=np.float64)
    if y.ndim == 1:
        y = y[:, None]
    if x.ndim != 2 or y.ndim != 2 or x.shape[0] != y.shape[0]:
        raise ValueError(f"states (T x D) and targets (T x K) must have the same rows, got {x.shape} and {y.shape}")
    lam = float(lambda_)
    if not (np.isfinite(lam) and lam >= 0.0):
        raise InvalidArgument(f"lambda_ must be a finite number >= 0, got {lambda_!r}")
    mean, sd = standard_scale(x)
    # Centred here as well as by ReservoirPy: its XX^T - N m m^T loses the low digits of a
    # column whose mean is large against its spread (and leaves round-off, not 0, in a
    # constant column); ridge.rs accumulates shifted rows for the same reason.
    scaled = _Ridge(ridge=lam).fit((x - mean) / sd, y)
    wout = np.asarray(scaled.Wout) / sd[:, None]
    bias = np.asarray(scaled.bias).reshape(-1) - mean @ wout
    node = _Ridge(ridge=lam, Wout=wout, bias=bias, name=name)
    node.initialize(np.zeros((x.shape[1],)))
    return node


class PamNode(_Node):  # type: ignore[misc]
    """A pneumatic artificial muscle (or the muscles of a multi-PAM session) as a
    ReservoirPy node: input the pressure command of each rig, MPa (``input_dim`` = rigs),
    output the state x_n (``output_dim`` = the session's D = L x sensors x rigs).

    Each call (``run``, ``step``, a model's ``fit`` or ``run``) drives the session's rigs
    open loop for its rows, one step each (tau s per step on hardware; as fast as the
    simulation goes in lockstep), and returns every step's state, in order, none lost:
    it opens ``Sessions.StreamSteps`` from the next step with the state
    (``from_step``: the session records, so the server sends every step once and in
    order, not as lossy telemetry), queues one WASHOUT phase whose signal is the rows
    (``Sessions.Run`` with a SEQUENCE signal, ``wait=False``), and reads its T steps: two
    calls per call of T steps, not one per step.

    The rig is physical: its state carries over from one call to the next (``reset()``
    only zeroes ReservoirPy's copy of the last output). Commands outside the rigs'
    pressure limits are refused by the server (:class:`pamrc.errors.InvalidArgument`).

    Args:
        session: a session that records (``create_session(..., record=True)``); or use
            :meth:`create`.
        label: the label of the phases it runs (recordings, progress).
        idle_timeout_s: the longest wait for the next step, s.
        name: the node's ReservoirPy name.
        owns_session: delete the session on :meth:`close`.
    """

    def __init__(
        self,
        session: Session,
        *,
        label: str = "reservoirpy",
        idle_timeout_s: float = IDLE_TIMEOUT_S,
        name: Optional[str] = None,
        owns_session: bool = False,
    ) -> None:
        info = session.refresh()
        if not info.recording_id:
            raise ValueError(
                f"session {session.id} does not record, so PamNode cannot read every step's state without loss: "
                "create it with record=True (PamNode.create does)"
            )
        self.session = session
        self.label = label
        self.idle_timeout_s = float(idle_timeout_s)
        self.owns_session = bool(owns_session)
        self.name = name
        self.input_dim = len(info.rig_ids)
        self.output_dim = int(info.state_dim)
        self.state = {"out": np.zeros((self.output_dim,))}
        self.initialized = False
        self._next_step = int(info.steps)
        self._lock = threading.Lock()
        #: Steps driven by this node so far.
        self.steps_driven = 0

    @classmethod
    def create(
        cls,
        client: Client,
        rigs: RigsLike,
        *,
        label: str = "reservoirpy",
        idle_timeout_s: float = IDLE_TIMEOUT_S,
        name: Optional[str] = None,
        **settings: Any,
    ) -> PamNode:
        """A node on a new recording session on ``rigs`` (``client.create_session(rigs,
        record=True, **settings)``: ``sensors``, ``reset_seed``, ``tau_s``, ``load_n``,
        ...), deleted by :meth:`close` (or at the end of a ``with`` block)."""
        settings["record"] = True
        session = client.create_session(rigs, **settings)
        try:
            return cls(session, label=label, idle_timeout_s=idle_timeout_s, name=name, owns_session=True)
        except BaseException:
            session.delete()
            raise

    def close(self) -> None:
        """Deletes the session if this node created it (:meth:`create`)."""
        if self.owns_session:
            self.owns_session = False
            self.session.delete()

    def __enter__(self) -> PamNode:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # -- ReservoirPy's Node interface -------------------------------------------------

    def initialize(self, x: Any, y: Any = None) -> None:
        """Checks the input's width (one pressure per rig); ReservoirPy calls it before
        the first run."""
        self._set_input_dim(x)
        self.state = {"out": np.zeros((self.output_dim,))}
        self.initialized = True

    def _step(self, state: Any, x: Any) -> Any:
        states = self.drive(np.asarray(x, dtype=np.float64).reshape(1, -1))
        return {"out": states[-1]}

    def _run(self, state: Any, x: Any) -> Tuple[Any, FloatArray]:
        states = self.drive(x)
        return {"out": states[-1]}, states

    # -- pamrc ------------------------------------------------------------------------

    def drive(self, u_mpa: npt.ArrayLike) -> FloatArray:
        """Drives the rigs open loop with ``u_mpa`` (T x rigs, MPa; a 1-D array for one
        rig) and returns the T states (T x D), in step order: what ReservoirPy's ``run``
        returns. Raises :class:`pamrc.errors.InvalidArgument` for a command the rigs
        cannot take, :class:`pamrc.errors.DeadlineExceeded` when no step came for
        ``idle_timeout_s`` (with the session's error if it failed)."""
        u = np.asarray(u_mpa, dtype=np.float64)
        if u.ndim == 1 and self.input_dim == 1:
            u = u[:, None]
        if u.ndim != 2 or u.shape[1] != self.input_dim or u.shape[0] == 0:
            raise InvalidArgument(
                f"PamNode input must be T x {self.input_dim} pressures in MPa (one column per rig of session "
                f"{self.session.id}: {list(self.session.rig_ids)}), T >= 1; got shape {u.shape}"
            )
        if not np.all(np.isfinite(u)):
            raise InvalidArgument("PamNode input must be finite pressures in MPa (found NaN or inf)")
        steps = int(u.shape[0])
        columns = [Sequence(u[:, k].copy()) for k in range(self.input_dim)]
        signal: Union[Sequence, List[Sequence]] = columns[0] if len(columns) == 1 else columns
        phase = Phase.washout(signal, steps, label=self.label)
        out = np.empty((steps, self.output_dim))
        with self._lock:
            # From the next step this node knows of (the session's own count when it was
            # driven directly meanwhile): steps before the phase's first are skipped.
            start = max(self._next_step, int(self.session.info.steps))
            stream = self.session.steps(include_state=True, from_step=start, idle_timeout_s=self.idle_timeout_s)
            with stream:
                first = self.session.run(phase, wait=False).first_step
                got = 0
                try:
                    for ev in stream:
                        if ev.n < first:
                            continue
                        if ev.n != first + got:
                            raise ProtocolError(
                                f"PamNode: step {first + got} was expected from session {self.session.id}, "
                                f"{ev.n} came (a replayed stream has no gaps)"
                            )
                        if ev.state is None or ev.state.shape[0] != self.output_dim:
                            raise ProtocolError(f"PamNode: step {ev.n} came without its {self.output_dim} state values")
                        out[got] = ev.state
                        got += 1
                        if got == steps:
                            break
                except DeadlineExceeded as e:
                    info = self.session.refresh()
                    raise DeadlineExceeded(
                        f"PamNode: {got} of {steps} steps came within idle_timeout_s = {self.idle_timeout_s:g} s each "
                        f"(session {self.session.id} is {info.state.name}{': ' + info.error if info.error else ''})",
                        method=e.method,
                        code=e.code,
                    ) from None
                if got < steps:
                    raise ProtocolError(f"PamNode: the step stream ended after {got} of {steps} steps")
            self._next_step = first + steps
            self.steps_driven += steps
        return out

    def readout(self, node: Any) -> Readout:
        """The readout document of a fitted ReservoirPy readout (``Ridge``, ``RLS``, ...
        with ``Wout`` D x K and ``bias``) for this node's session
        (:meth:`pamrc.Readout.from_reservoirpy`): give it to ``session.put_readout`` to run
        the readout server-side (closed loop, ...)."""
        info = self.session.info
        per_rig = [list(r.sensors) for r in info.rig_settings]
        n_sensors = sum(len(s) for s in per_rig) if per_rig else len(info.sensors) * len(info.rig_ids)
        if n_sensors == 0 or info.state_dim % n_sensors:
            raise ProtocolError(
                f"session {info.session_id}: state_dim {info.state_dim} is not L x {n_sensors} sensors; "
                "take the document's metadata from session.readout() instead (like=...)"
            )
        same = all(s == list(info.sensors) for s in per_rig)
        return Readout.from_reservoirpy(
            node,
            rigs=list(info.rig_ids),
            sensors=list(info.sensors),
            subsamples=info.state_dim // n_sensors,
            clamp_mpa=(info.clamp_min_mpa, info.clamp_max_mpa),
            rig_sensors=None if same else per_rig,
        )

    def put_readout(self, node: Any) -> Readout:
        """Sets the session's readout to a fitted ReservoirPy readout (:meth:`readout`,
        ``Readouts.PutReadout``); returns the document as set, with its version."""
        return self.session.put_readout(self.readout(node))

    def __repr__(self) -> str:
        return (
            f"PamNode(session={self.session.id!r}, rigs={list(self.session.rig_ids)}, "
            f"input_dim={self.input_dim}, output_dim={self.output_dim})"
        )

    __str__ = __repr__
