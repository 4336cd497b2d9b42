#!/usr/bin/env python3
"""The same RLS workload in ReservoirPy 0.4.2 and in pamrc, side by side (issue 26).

Workload: N steps of D-dimensional states and K targets (the splitmix64 stream of
``clients/python/tests/test_reservoirpy_rls.py``), one RLS update per step from zero weights,
P0 = I/alpha, forgetting factor λ, ReservoirPy's conventions on both sides (the intercept by
the errors' running mean). ReservoirPy: ``RLS.partial_fit(X, Y)`` over the whole series (its
per-step loop, numpy for each step's products). pamrc: ``online_replay`` (the example of
pamrc-core, ``OnlineLearner`` in UD form) on the very same arrays, written to raw f64 files.
Both report the time per update; the script prints both, their ratio and how far the two
sides' outputs are apart.

    python3 benches/online_reservoirpy.py [--steps 10000] [--dims 20,40,100] [--outputs 1]
        [--repeat 5] [--alpha 1e-6] [--forgetting 0.999] [--json out.json]

It needs ReservoirPy 0.4.2 (``pip install reservoirpy==0.4.2``) and builds the Rust side with
``cargo build --release -p pamrc-core --example online_replay`` unless ``PAMRC_ONLINE_REPLAY``
names the binary.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / "clients" / "python" / "tests"))

from test_reservoirpy_rls import pamrc_rls, rel, splitmix_stream  # noqa: E402


def replay_binary() -> Path:
    env = os.environ.get("PAMRC_ONLINE_REPLAY")
    if env:
        return Path(env)
    cmd = ["cargo", "build", "--release", "-p", "pamrc-core", "--example", "online_replay", "--message-format=json"]
    done = subprocess.run(cmd, cwd=REPO, check=True, capture_output=True, text=True)
    for line in done.stdout.splitlines():
        msg = json.loads(line)
        if msg.get("reason") == "compiler-artifact" and msg.get("target", {}).get("name") == "online_replay":
            if msg.get("executable"):
                return Path(msg["executable"])
    raise RuntimeError("cargo did not report the online_replay executable")


def reservoirpy_time(x: np.ndarray, y: np.ndarray, alpha: float, forgetting: float, repeat: int) -> tuple:
    from reservoirpy.nodes import RLS

    times = []
    out = None
    for _ in range(repeat):
        node = RLS(alpha=alpha, forgetting=forgetting, fit_bias=True)
        node.initialize(x[:1], y[:1])
        t = time.perf_counter()
        out = node.partial_fit(x, y)
        times.append((time.perf_counter() - t) * 1e9 / x.shape[0])
    times.sort()
    return times[0], times[len(times) // 2], out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--steps", type=int, default=10_000)
    ap.add_argument("--dims", default="20,40,100")
    ap.add_argument("--outputs", type=int, default=1)
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--alpha", type=float, default=1e-6)
    ap.add_argument("--forgetting", type=float, default=0.999)
    ap.add_argument("--json", type=Path)
    args = ap.parse_args()

    import reservoirpy

    binary = replay_binary()
    rows = []
    print(
        f"RLS, {args.steps} steps, K = {args.outputs}, alpha = {args.alpha}, forgetting = {args.forgetting}, "
        f"best of {args.repeat}; ReservoirPy {reservoirpy.__version__}, numpy {np.__version__}; pamrc {binary}"
    )
    print(f"{'D':>4} {'ReservoirPy µs/update':>22} {'pamrc µs/update':>16} {'ratio':>8} {'max rel. gap':>13}")
    with tempfile.TemporaryDirectory() as tmp:
        for d in [int(v) for v in args.dims.split(",")]:
            x, y = splitmix_stream(26, args.steps, d, args.outputs)
            rp_best, rp_median, rp_out = reservoirpy_time(x, y, args.alpha, args.forgetting, args.repeat)
            got = pamrc_rls(binary, Path(tmp) / f"d{d}", x, y, args.alpha, args.forgetting, "error_mean", args.repeat)
            report = got["report"]
            ours = float(report["ns_per_update_best"])  # type: ignore[index]
            gap = rel(got["post"], rp_out)  # type: ignore[arg-type]
            rows.append(
                {
                    "dim": d,
                    "outputs": args.outputs,
                    "steps": args.steps,
                    "reservoirpy_ns_per_update_best": rp_best,
                    "reservoirpy_ns_per_update_median": rp_median,
                    "pamrc_ns_per_update_best": ours,
                    "pamrc_ns_per_update_median": float(report["ns_per_update_median"]),  # type: ignore[index]
                    "ratio": rp_best / ours,
                    "max_relative_output_gap": gap,
                }
            )
            print(f"{d:>4} {rp_best / 1e3:>22.2f} {ours / 1e3:>16.3f} {rp_best / ours:>7.1f}x {gap:>13.2e}")
    if args.json:
        args.json.write_text(json.dumps(rows, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
