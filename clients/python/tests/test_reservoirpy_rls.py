"""pamrc's RLS against ReservoirPy 0.4.2's ``reservoirpy.nodes.RLS``, without a server.

Both sides see the same states and targets: a stream both languages generate bit for bit
(splitmix64, the same integer arithmetic, uniform values ``(z >> 11) * 2**-53``). The pamrc
side is ``crates/pamrc-core/examples/online_replay.rs`` (built by ``cargo build --release
-p pamrc-core --examples``, and by the test command's ``cargo test --all-targets``): it runs
``pamrc_core::reservoir::OnlineLearner`` with ReservoirPy's conventions
(``RlsParams::reservoirpy``: P0 = I/alpha over the state, the intercept by the errors' running
mean) and writes, per step, the a-priori output (before the update: what pamrc feeds back in
closed loop) and ReservoirPy's ``partial_fit`` output (the updated weights with the intercept
before its update).

What ReservoirPy 0.4.2 does (``reservoirpy/nodes/rls.py``, ``RLS._learning_step``):
``P0 = eye(D) / alpha`` over the D inputs only (no bias column); per step
``P' = (P - Px Pxᵀ / (λ + xᵀPx)) / λ``; error ``e = x W + b - y`` with the weights and bias
before the update; ``W -= outer(P' x, e)``; ``S = λ S + 1`` (S0 = 0) and
``b = (S b - e) / S``; it returns ``x W_new + b_old``.

Run ``python3 tests/test_reservoirpy_rls.py --print-rust-reference`` to print the small
reference table pasted into ``crates/pamrc-core/src/reservoir/online/tests.rs``.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path
from typing import Dict, List, Tuple

import numpy as np
import pytest

REPO = Path(__file__).resolve().parents[3]
MASK = (1 << 64) - 1
#: Steps of the comparison the issue asks for.
STEPS = 10_000
#: Relative agreement asked for (issue 26).
REL_TOL = 1e-6


def splitmix_stream(seed: int, steps: int, dim: int, outputs: int) -> Tuple[np.ndarray, np.ndarray]:
    """States in [-1, 1) with column offsets and scales, targets a fixed linear map of them
    plus 0.1 noise; the same numbers as ``online_replay``'s ``--stream`` (splitmix64)."""
    state = seed & MASK

    def uniform() -> float:
        nonlocal state
        state = (state + 0x9E3779B97F4A7C15) & MASK
        z = state
        z = ((z ^ (z >> 30)) * 0xBF58476D1CE4E5B9) & MASK
        z = ((z ^ (z >> 27)) * 0x94D049BB133111EB) & MASK
        z ^= z >> 31
        return float(z >> 11) * 2.0**-53

    x = np.empty((steps, dim))
    y = np.empty((steps, outputs))
    for n in range(steps):
        for j in range(dim):
            x[n, j] = (2.0 * uniform() - 1.0) * (1.0 + 0.5 * j) + 0.25 * j
        for c in range(outputs):
            s = 0.1 * (2.0 * uniform() - 1.0) + 0.5 * (c + 1)
            for j in range(dim):
                s += x[n, j] * ((j + 1 + c) % 3 - 1) * 0.5
            y[n, c] = s
    return x, y


def reservoirpy_rls(
    x: np.ndarray, y: np.ndarray, alpha: float, forgetting: float, fit_bias: bool
) -> Dict[str, np.ndarray]:
    """ReservoirPy's RLS one step at a time: the a-priori output (x W + b before the
    update), ``partial_fit``'s output, and the final weights."""
    from reservoirpy.nodes import RLS

    node = RLS(alpha=alpha, forgetting=forgetting, fit_bias=fit_bias)
    node.initialize(x[:1], y[:1])
    prior = np.empty_like(y)
    post = np.empty_like(y)
    for n in range(x.shape[0]):
        prior[n] = x[n] @ node.Wout + node.bias
        post[n] = node.partial_fit(x[n : n + 1], y[n : n + 1])[0]
    return {"prior": prior, "post": post, "weights": np.asarray(node.Wout).T.copy(), "bias": np.asarray(node.bias)}


def find_replay_binary() -> Path:
    """``online_replay`` from ``PAMRC_ONLINE_REPLAY``, ``$CARGO_TARGET_DIR``, the
    repository's ``target`` or ``~/.cache/pamrc-target``."""
    env = os.environ.get("PAMRC_ONLINE_REPLAY")
    if env:
        return Path(env)
    roots = [os.environ.get("CARGO_TARGET_DIR"), str(REPO / "target"), str(Path.home() / ".cache/pamrc-target")]
    for root in roots:
        if root:
            p = Path(root) / "release" / "examples" / "online_replay"
            if p.is_file():
                return p
    raise FileNotFoundError(
        "online_replay not found: build it with `cargo build --release -p pamrc-core --examples` "
        "(or set PAMRC_ONLINE_REPLAY to its path)"
    )


def pamrc_rls(
    binary: Path,
    work: Path,
    x: np.ndarray,
    y: np.ndarray,
    alpha: float,
    forgetting: float,
    intercept: str,
    repeat: int = 1,
) -> Dict[str, object]:
    """Runs ``online_replay`` on x, y (raw little-endian f64 files); returns its outputs and
    its timing."""
    work.mkdir(parents=True, exist_ok=True)
    xs, ys, out = work / "states.f64", work / "targets.f64", work / "outputs.f64"
    np.ascontiguousarray(x, dtype="<f8").tofile(xs)
    np.ascontiguousarray(y, dtype="<f8").tofile(ys)
    cmd = [
        str(binary),
        "--states",
        str(xs),
        "--targets",
        str(ys),
        "--dim",
        str(x.shape[1]),
        "--outputs",
        str(y.shape[1]),
        "--alpha",
        repr(alpha),
        "--forgetting",
        repr(forgetting),
        "--intercept",
        intercept,
        "--repeat",
        str(repeat),
        "--out",
        str(out),
    ]
    done = subprocess.run(cmd, check=True, capture_output=True, text=True, timeout=600)
    report = json.loads(done.stdout)
    raw = np.fromfile(out, dtype="<f8")
    steps, k, d = x.shape[0], y.shape[1], x.shape[1]
    per_step = raw[: steps * 2 * k].reshape(steps, 2, k)
    rest = raw[steps * 2 * k :]
    return {
        "prior": per_step[:, 0, :],
        "post": per_step[:, 1, :],
        "weights": rest[: k * d].reshape(k, d),
        "bias": rest[k * d :],
        "report": report,
    }


def rel(a: np.ndarray, b: np.ndarray) -> float:
    """max |a - b| / max(|b|, 1): the relative gap of two output series."""
    return float(np.max(np.abs(a - b)) / max(float(np.max(np.abs(b))), 1.0))


def rel_rows(a: np.ndarray, b: np.ndarray) -> float:
    """The largest per-row relative gap ‖a_n − b_n‖ / ‖b_n‖."""
    return float(np.max(np.linalg.norm(a - b, axis=-1) / np.maximum(np.linalg.norm(b, axis=-1), 1e-300)))


@pytest.fixture
def reservoirpy() -> object:
    """ReservoirPy 0.4.2, or a skip saying how to install it."""
    return pytest.importorskip(
        "reservoirpy",
        minversion="0.4.2",
        reason="ReservoirPy 0.4.2 is not installed: pip install reservoirpy==0.4.2 (the interop extra)",
    )


@pytest.mark.parametrize(
    "alpha,forgetting,fit_bias",
    [(1e-6, 1.0, True), (1e-2, 0.999, True), (1.0, 0.99, False)],
)
def test_same_outputs_as_reservoirpy_over_10000_steps(
    tmp_path: Path, reservoirpy: object, alpha: float, forgetting: float, fit_bias: bool
) -> None:
    version = getattr(reservoirpy, "__version__", None)
    assert version == "0.4.2", f"these conventions were read from ReservoirPy 0.4.2, found {version}"
    x, y = splitmix_stream(26, STEPS, 20, 2)
    want = reservoirpy_rls(x, y, alpha, forgetting, fit_bias)
    got = pamrc_rls(find_replay_binary(), tmp_path, x, y, alpha, forgetting, "error_mean" if fit_bias else "fixed")
    gaps = {
        "prior outputs": rel(got["prior"], want["prior"]),  # type: ignore[arg-type]
        "partial_fit outputs": rel(got["post"], want["post"]),  # type: ignore[arg-type]
        "weights": rel_rows(got["weights"], want["weights"]),  # type: ignore[arg-type]
        "bias": rel(got["bias"], want["bias"]),  # type: ignore[arg-type]
    }
    print(f"alpha={alpha} forgetting={forgetting} fit_bias={fit_bias}: {gaps}")
    assert all(g <= REL_TOL for g in gaps.values()), gaps
    # Both learned: the late a-priori outputs follow the targets to a small part of their
    # spread (std ≈ 7). Not to the noise (0.058 rms, what least squares with an intercept
    # reaches): ReservoirPy's running-mean intercept and its weights correct the same error
    # twice, which leaves 0.27-0.49 rms here; pamrc's default intercept (Intercept::Joint)
    # does not have that rule.
    late = slice(STEPS // 2, None)
    resid = float(np.sqrt(np.mean((want["prior"][late] - y[late]) ** 2)))
    assert resid < 0.1 * float(np.std(y)), resid


def test_pamrc_joint_intercept_equals_numpy_ridge(tmp_path: Path) -> None:
    """pamrc's default intercept (``Intercept::Joint``) at λ = 1: the batch fit
    (αI + ΦᵀΦ)⁻¹ΦᵀY on Φ = [X, 1], here by numpy's ``linalg.solve``, to 1e-9."""
    x, y = splitmix_stream(26, STEPS, 20, 2)
    alpha = 1e-3
    got = pamrc_rls(find_replay_binary(), tmp_path, x, y, alpha, 1.0, "joint")
    phi = np.hstack([x, np.ones((x.shape[0], 1))])
    theta = np.linalg.solve(alpha * np.eye(phi.shape[1]) + phi.T @ phi, phi.T @ y)
    ours = np.hstack([got["weights"], np.asarray(got["bias"])[:, None]])  # type: ignore[call-overload]
    gap = rel_rows(ours, theta.T)
    print(f"joint intercept vs numpy ridge: {gap:.2e}")
    assert gap < 1e-9, gap
    late = slice(STEPS // 2, None)
    resid = float(np.sqrt(np.mean((got["prior"][late] - y[late]) ** 2)))  # type: ignore[index]
    assert resid < 0.07, resid  # the noise: 0.1 uniform, 0.058 rms


def rust_reference() -> List[str]:
    """The lines of the small reference table in pamrc-core's online tests."""
    lines = []
    for alpha, forgetting in [(1e-2, 0.98), (1e-6, 1.0)]:
        x, y = splitmix_stream(7, 300, 4, 2)
        r = reservoirpy_rls(x, y, alpha, forgetting, True)
        lines.append(f"// alpha = {alpha}, forgetting = {forgetting}, fit_bias = True")
        for n in [0, 1, 2, 10, 100, 299]:
            lines.append(f"({n}, [{float(r['post'][n][0])!r}, {float(r['post'][n][1])!r}]),")
        lines.append(f"weights {r['weights'].tolist()!r}")
        lines.append(f"bias {r['bias'].tolist()!r}")
    return lines


if __name__ == "__main__":
    if "--print-rust-reference" in sys.argv:
        print("\n".join(rust_reference()))
