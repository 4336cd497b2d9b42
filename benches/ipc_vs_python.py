#!/usr/bin/env python3
"""`pamrc ipc` against the Python reference package ipc-module (Inoue, Kubota et al.),
same data, one run, side by side.

Workload (issue 3): a 20-unit tanh echo-state reservoir driven by u ~ U[-1, 1],
T = 100,000 samples, every basis of total degree <= 5 with maximum delays
{1:30, 2:15, 3:10, 4:6, 5:5} (915 bases, 18 degree patterns), 200 surrogates per pattern,
threshold 1.2 x the largest surrogate capacity.

Both sides use the same rows: pamrc drops the first K = 30 rows (the largest delay); ipc-module
gets offset = 30, so its SVD and targets cover the same T - 30 rows. Its Legendre polynomials
are unnormalised, which does not change a capacity (scale invariant). Its `delay_max` counts
delays 0..delay_max-1, so it is passed k_max + 1.

The per-basis comparison is made with the threshold off on both sides (pamrc --threshold none,
ipc-module's raw `base` capacities), since the two draw different random permutations. The
thresholded totals are printed too (pamrc's surrogates vs ipc-module's total(max_scale=1.2)).

Set-up:
    pip install ipc-module --ignore-requires-python --no-deps
    pip install "numpy<2.4" polars joblib tqdm matplotlib   # ipc-module imports matplotlib
    cargo build --release
Run:
    python3 benches/ipc_vs_python.py [--pamrc PATH] [--t 100000] [--repeat 3]
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

MAX_DELAYS = {1: 30, 2: 15, 3: 10, 4: 6, 5: 5}
N_UNITS = 20
SURROGATES = 200
FACTOR = 1.2


def workload(t: int, n: int, seed: int = 1) -> tuple[np.ndarray, np.ndarray]:
    """x_{k+1} = tanh(W x_k + w_in u_k), W scaled to a row-sum bound of 0.9."""
    rng = np.random.default_rng(seed)
    u = rng.uniform(-1.0, 1.0, t)
    w = rng.uniform(-1.0, 1.0, (n, n))
    w *= 0.9 / np.abs(w).sum(axis=1).max()
    w_in = rng.uniform(-1.0, 1.0, n)
    x = np.zeros((t, n))
    state = np.zeros(n)
    for k in range(t):
        state = np.tanh(w @ state + w_in * u[k])
        x[k] = state
    return x, u


def default_pamrc() -> Path:
    target = os.environ.get("CARGO_TARGET_DIR", str(Path(__file__).resolve().parent.parent / "target"))
    return Path(target) / "release" / "pamrc"


def run_pamrc(pamrc: Path, x_path: Path, u_path: Path, out: Path, threshold: str) -> tuple[float, dict]:
    delays = ",".join(f"{d}:{k}" for d, k in MAX_DELAYS.items())
    cmd = [
        str(pamrc), "ipc", "--states", str(x_path), "--input", str(u_path),
        "--max-degree", "5", "--max-delay", delays, "--surrogates", str(SURROGATES),
        "--threshold", threshold, "--out", str(out),
    ]
    start = time.perf_counter()
    subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL)
    wall = time.perf_counter() - start
    return wall, json.loads((out / "results.json").read_text())


def run_ipc_module(x: np.ndarray, u: np.ndarray):
    from ipc_module import config
    from ipc_module.profiler import UnivariateProfiler

    config.set_progress_bar(False)
    offset = max(MAX_DELAYS.values())
    start = time.perf_counter()
    prof = UnivariateProfiler(
        u[:, None], x, poly_name="Legendre", surrogate_num=SURROGATES, surrogate_seed=0, offset=offset
    )
    degrees = sorted(MAX_DELAYS)
    prof.calc(degrees, [MAX_DELAYS[d] + 1 for d in degrees])
    total = float(np.asarray(prof.total(max_scale=FACTOR)).ravel()[0])
    elapsed = time.perf_counter() - start
    raw = {}
    for degree_tuple, (delay_list, base, _surr) in prof.items():
        base = np.asarray(base).reshape(len(delay_list))
        for delays, c in zip(delay_list, base):
            key = tuple(sorted(zip(degree_tuple, delays), key=lambda f: (-f[0], f[1])))
            raw[key] = float(c)
    rank = int(np.asarray(prof.rank).ravel()[0])
    return elapsed, total, rank, raw


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--pamrc", type=Path, default=default_pamrc())
    ap.add_argument("--t", type=int, default=100_000)
    ap.add_argument("--repeat", type=int, default=3, help="pamrc runs (the fastest is reported)")
    args = ap.parse_args()
    if not args.pamrc.exists():
        print(f"error: {args.pamrc} not found; run `cargo build --release` or pass --pamrc", file=sys.stderr)
        return 1

    try:
        from threadpoolctl import threadpool_info

        blas = [f"{i['internal_api']} {i['version']} {i.get('architecture')} x{i['num_threads']}" for i in threadpool_info()]
        print(f"numpy {np.__version__}, BLAS: {', '.join(blas) or 'none found'}")
    except ImportError:
        print(f"numpy {np.__version__} (pip install threadpoolctl to show which BLAS kernel runs)")
    print(f"workload: N = {N_UNITS}, T = {args.t}, degrees <= 5, delays {MAX_DELAYS}, {SURROGATES} surrogates")
    x, u = workload(args.t, N_UNITS)
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        np.save(tmp / "x.npy", x)
        np.save(tmp / "u.npy", u)

        runs = [
            run_pamrc(args.pamrc, tmp / "x.npy", tmp / "u.npy", tmp / f"out{i}", "surrogate")
            for i in range(max(1, args.repeat))
        ]
        peak_rss_mib = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss / 1024
        _, raw_report = run_pamrc(args.pamrc, tmp / "x.npy", tmp / "u.npy", tmp / "raw", "none")

    rust_wall, report = min(runs, key=lambda r: r[0])
    print(f"pamrc ipc: wall {rust_wall:.3f} s (runs: {', '.join(f'{w:.3f}' for w, _ in runs)}; "
          f"compute of the fastest {report['elapsed_s']:.3f} s), peak RSS {peak_rss_mib:.0f} MiB, "
          f"total {report['total']:.4f}, rank {report['rank']}, {report['n_bases']} bases")

    try:
        py_time, py_total, py_rank, py_raw = run_ipc_module(x, u)
    except Exception as e:  # noqa: BLE001 - report why the reference could not run
        print(f"ipc-module could not run: {type(e).__name__}: {e}", file=sys.stderr)
        return 2
    print(f"ipc-module: {py_time:.3f} s, total {py_total:.4f} (surrogates x {FACTOR}), rank {py_rank}, "
          f"{len(py_raw)} bases")
    print(f"ratio ipc-module / pamrc (wall): {py_time / rust_wall:.1f}x")

    rust_raw = {tuple(tuple(f) for f in c["basis"]): c["capacity"] for c in raw_report["components"]}
    missing = set(rust_raw) ^ set(py_raw)
    if missing:
        print(f"bases enumerated by only one side: {len(missing)}, e.g. {sorted(missing)[:3]}")
    common = set(rust_raw) & set(py_raw)
    diffs = {k: abs(rust_raw[k] - py_raw[k]) for k in common}
    worst = max(diffs, key=diffs.get)
    print(f"largest per-basis capacity difference (threshold off on both sides, {len(common)} bases): "
          f"{diffs[worst]:.2e} at {list(map(list, worst))} "
          f"(pamrc {rust_raw[worst]:.6f}, ipc-module {py_raw[worst]:.6f})")
    print(f"raw totals: pamrc {sum(rust_raw.values()):.6f}, ipc-module {sum(py_raw.values()):.6f}")

    # ipc-module divides by sum(z^2), not sum((z - mean z)^2) (regressor.py, BatchRegressor.calc);
    # its numerator is the same since its Q is orthogonal to the constant. Undo that one
    # difference to check that nothing else differs.
    offset = max(MAX_DELAYS.values())
    legendre = [np.polynomial.legendre.Legendre.basis(d) for d in range(6)]
    leg = {d: legendre[d](u) for d in range(1, 6)}
    adjusted = {}
    for k in common:
        z = np.ones(len(u) - offset)
        for d, lag in k:
            z = z * leg[d][offset - lag: len(u) - lag]
        adjusted[k] = py_raw[k] * (z @ z) / ((z - z.mean()) @ (z - z.mean()))
    diffs2 = {k: abs(rust_raw[k] - adjusted[k]) for k in common}
    worst2 = max(diffs2, key=diffs2.get)
    print(f"same, with ipc-module's denominator centred: largest difference {diffs2[worst2]:.2e} "
          f"at {list(map(list, worst2))}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
