"""Client-side helpers for closed-loop bifurcation diagrams, with the same rules as the Rust
side (``crates/pamrc-core/src/reservoir/metrics.rs``, ``crates/pamrc-experiments/src/bifurcation_closed.rs``), so a
diagram computed here from streamed steps matches the server's and the experiment's.

The server computes the same diagram from a recording with
:meth:`pamrc.Client.bifurcation`; these functions are for data already in Python.
"""

from __future__ import annotations

from typing import List, Sequence, Tuple

import numpy as np
import numpy.typing as npt

from pamrc.models import FloatArray

__all__ = ["local_extrema", "window_extrema"]


def local_extrema(x: npt.ArrayLike) -> Tuple[FloatArray, FloatArray]:
    """Local maxima and minima of a sequence, as values (closed-loop sine tasks, spec 4).

    Runs of equal values (e.g. commands held at the clamp) count once, like a strict
    extremum: the sequence is first compressed to its distinct consecutive values, then
    ``x[i]`` is a maximum if it is above both neighbours, a minimum if below both.
    """
    v = np.asarray(x, dtype=np.float64).ravel()
    if v.size == 0:
        return np.zeros(0), np.zeros(0)
    keep = np.ones(v.size, dtype=bool)
    keep[1:] = v[1:] != v[:-1]
    c = v[keep]
    if c.size < 3:
        return np.zeros(0), np.zeros(0)
    mid, left, right = c[1:-1], c[:-2], c[2:]
    maxima = mid[(mid > left) & (mid > right)]
    minima = mid[(mid < left) & (mid < right)]
    return maxima, minima


def window_extrema(
    u: npt.ArrayLike, loads_n: Sequence[float], window: int, discard: int
) -> List[Tuple[float, FloatArray]]:
    """Per load window of a load sweep: the local extrema of ``u`` in the window after
    its first ``discard`` steps, maxima then minima (the paper's Fig. 7 diagram; the Rust
    experiment's ``branches``).

    ``u`` holds ``len(loads_n) * window`` steps, window ``w`` at load ``loads_n[w]``.
    """
    arr = np.asarray(u, dtype=np.float64).ravel()
    if window <= 0 or not 0 <= discard < window:
        raise ValueError(f"need window > 0 and 0 <= discard < window, got window={window}, discard={discard}")
    need = len(loads_n) * window
    if arr.size < need:
        raise ValueError(f"{len(loads_n)} windows of {window} steps need {need} values, got {arr.size}")
    out = []
    for w, load in enumerate(loads_n):
        kept = arr[w * window + discard : (w + 1) * window]
        mx, mn = local_extrema(kept)
        out.append((float(load), np.concatenate([mx, mn])))
    return out
