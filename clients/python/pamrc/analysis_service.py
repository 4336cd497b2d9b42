"""The Analysis service over a :class:`pamrc.transport.Transport`: information processing
capacity and bifurcation diagrams, computed by the server (of a recording, or of uploaded
states). :mod:`pamrc.analysis` computes the client-side counterparts from data already in
Python; :class:`pamrc.Client`, :class:`pamrc.Session` and :class:`pamrc.Recording` offer
these calls as ``ipc(...)`` and ``bifurcation(...)``."""

from __future__ import annotations

from typing import Any, Mapping, Optional, Tuple, Union, cast

import numpy as np
import numpy.typing as npt

from pamrc._check import U32_MAX, whole
from pamrc.models import Bifurcation, BifurcationKind, IpcResult
from pamrc.transport import Transport
from pamrc.v1 import service_pb2 as pb

__all__ = ["ipc", "bifurcation", "MaxDelayLike"]

#: Highest delay per degree: ``{1: 30, 2: 15}`` or ``"1:30,2:15"`` (``None``: the server's).
MaxDelayLike = Union[str, Mapping[int, int], None]


def _max_delay(max_delay: MaxDelayLike) -> str:
    if max_delay is None:
        return ""
    if isinstance(max_delay, str):
        return max_delay
    return ",".join(f"{int(d)}:{int(k)}" for d, k in sorted(max_delay.items()))


def _bifurcation_kind(kind: Union[str, BifurcationKind, int]) -> int:
    if isinstance(kind, str):
        try:
            return int(BifurcationKind[kind.upper()])
        except KeyError:
            raise ValueError(f"bifurcation kind must be one of minima, extrema, values; got {kind!r}") from None
    return int(kind)


def ipc(
    transport: Transport,
    recording_id: Optional[str] = None,
    *,
    states: Optional[npt.ArrayLike] = None,
    input: Optional[npt.ArrayLike] = None,
    washout: int = 0,
    max_degree: int = 0,
    max_delay: MaxDelayLike = None,
    surrogates: int = 0,
    distribution: str = "",
    input_range: Optional[Tuple[float, float]] = None,
    threshold: str = "",
    seed: int = 0,
    timeout_s: Optional[float] = None,
) -> IpcResult:
    """IPC of a recording, or of uploaded ``states`` driven by ``input``
    (``Analysis.ComputeIpc``; arguments as :meth:`pamrc.Client.ipc`). The deadline is the
    transport's ``wait_timeout_s`` unless ``timeout_s``."""
    req = pb.IpcRequest(
        washout=whole("washout", washout, 0, U32_MAX),
        max_degree=whole("max_degree", max_degree, 0, U32_MAX, note="0: the server's default"),
        max_delay=_max_delay(max_delay),
        surrogates=whole("surrogates", surrogates, 0, U32_MAX),
        distribution=distribution,
        threshold=threshold,
        seed=whole("seed", seed),
    )
    if (recording_id is None) == (states is None):
        raise ValueError("give either recording_id or states")
    if recording_id is not None:
        req.recording_id = recording_id
    else:
        x = np.asarray(states, dtype=np.float64)
        if x.ndim == 1:
            x = x.reshape(-1, 1)
        if x.ndim != 2:
            raise ValueError(f"states must be T x N (rows = time), got shape {x.shape}")
        req.states.rows, req.states.cols = int(x.shape[0]), int(x.shape[1])
        req.states.values.extend(np.ascontiguousarray(x).ravel().tolist())
    if input is not None:
        u = np.asarray(input, dtype=np.float64)
        if u.ndim != 1:
            raise ValueError(f"input must be 1-D (T samples), got shape {u.shape}")
        req.input.extend(u.tolist())
    if input_range is not None:
        req.input_low, req.input_high = float(input_range[0]), float(input_range[1])
    resp = transport.unary("Analysis", "ComputeIpc", req, timeout_s=timeout_s, wait=True)
    return IpcResult.from_proto(resp)


def bifurcation(
    transport: Transport,
    recording_id: str,
    kind: Union[str, BifurcationKind] = "extrema",
    *,
    sensor: str = "",
    discard_steps: int = 0,
    last_steps: int = 0,
    switch_rule: str = "",
    trained_amplitude_mpa: float = 0.0,
    timeout_s: Optional[float] = None,
) -> Bifurcation:
    """Bifurcation diagram of a recording (``Analysis.Bifurcation``; arguments as
    :meth:`pamrc.Client.bifurcation`). The deadline is the transport's ``wait_timeout_s``
    unless ``timeout_s``."""
    req = pb.BifurcationRequest(
        recording_id=recording_id,
        kind=cast(Any, _bifurcation_kind(kind)),
        sensor=sensor,
        discard_steps=whole("discard_steps", discard_steps),
        last_steps=whole("last_steps", last_steps, note="0: the server's default"),
        switch_rule=switch_rule,
        trained_amplitude_mpa=trained_amplitude_mpa,
    )
    resp = transport.unary("Analysis", "Bifurcation", req, timeout_s=timeout_s, wait=True)
    return Bifurcation.from_proto(resp)
