"""Experiment A of the paper (Fig. 7A), end to end from Python, all server-side.

A sine of period T = 1.2 s (tau = 0.1 s) drives the muscle at 100 N: 1000 washout steps,
4000 teacher-forced steps collected, a ridge readout trained with lambda = 1e-4, 1000
more open-loop steps, then the loop is closed and the load raised from 100 to 250 N by
5 N every 2000 steps. The figure shows the local extrema of u_n per load, the first 1000
steps of each 2000-step window discarded: the limit cycle the readout embedded, and where
it collapses.

The whole protocol is one ``RunProtocol`` call; the client only watches. The rig is reset
to the seed ``pamrc experiment bifurcation-closed-a --seed 7 --lambda-abs 1e-4`` uses, so the
numbers are the Rust experiment's, bit for bit. (Without ``--lambda-abs`` the Rust experiment
chooses its λ by the λ rule of ``pamrc_experiments::lambda_rule``; this example keeps the
fixed λ.)

    python examples/experiment_a.py                      # starts its own `pamrc serve --sim 1`
    python examples/experiment_a.py --server 127.0.0.1:50051 --out a.png

Without ``--server`` it starts ``pamrc serve``, found via ``PAMRC_BIN``, ``PATH``,
``target/release/pamrc`` of this repository or ``~/.cache/pamrc-target/release/pamrc``.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path
from typing import Any, Dict, List, Optional

import numpy as np

import pamrc
from pamrc import LoadSchedule, Phase, SessionSettings, Sine
from pamrc.analysis import window_extrema
from pamrc.seeds import experiment_run_seed

TAU_S = 0.1
TRAIN_LOAD_N = 100.0
WASHOUT, COLLECT, FORCED = 1000, 4000, 1000
WINDOW, DISCARD = 2000, 1000
LOADS_N = [100.0 + 5.0 * i for i in range(31)]  # 100 .. 250 N
LAMBDA = 1e-4
#: The Rust experiment whose rig seed this run reuses.
RUST_RUN = "bifurcation-closed-a"


def protocol() -> List[Phase]:
    """The phases: the paper's sine, trained at 100 N, closed under a load ramp."""
    sine = Sine(amplitude_mpa=0.2, offset_mpa=0.3, period_s=1.2)
    return [
        Phase.washout(sine, WASHOUT, load=TRAIN_LOAD_N, label="washout"),
        Phase.collect(sine, COLLECT, offset=WASHOUT, label="collect@100N"),
        Phase.train(ridge=LAMBDA, label="train"),
        Phase.open(sine, FORCED, offset=WASHOUT + COLLECT, label="open"),
        Phase.closed(
            WINDOW * len(LOADS_N),
            load=LoadSchedule.ramp(LOADS_N[0], LOADS_N[-1], 5.0, every_steps=WINDOW),
            label="closed",
        ),
    ]


def settings(rig: str, seed: int) -> SessionSettings:
    """The session: ``rig`` reset to the seed of the Rust run, tau 0.1 s, 100 N, recorded."""
    return SessionSettings(
        [rig],
        reset_seed=experiment_run_seed(seed, RUST_RUN),
        tau_s=TAU_S,
        load_n=TRAIN_LOAD_N,
        ridge=LAMBDA,
        record=True,
    )


def run(client: pamrc.Client, *, rig: str = "sim-0", seed: int = 7) -> Dict[str, Any]:
    """Runs the protocol on ``rig`` (recorded) and returns the results (JSON-ready)."""
    started = time.monotonic()
    run = client.run_protocol(protocol(), settings(rig, seed), idle_timeout_s=120.0)
    with run:
        for event in run:
            if isinstance(event, pamrc.PhaseDone):
                r = event.result
                print(f"  phase {r.label}: {r.steps} steps from step {r.first_step}", file=sys.stderr)
    info = run.finished
    if info is None or run.session is None:
        raise RuntimeError("the protocol ended without finishing")
    fit = next((r.train for r in run.results if r.train is not None), None)
    # Deleting the session releases the rig and finishes the recording.
    run.session.delete()
    # Every step is in the recording (streamed steps may be skipped; recorded ones never).
    df = client.recording(info.recording_id).to_pandas()
    closed = df[df["phase"] == "closed"]
    if len(closed) != WINDOW * len(LOADS_N):
        raise RuntimeError(f"expected {WINDOW * len(LOADS_N)} closed-loop rows, got {len(closed)}")
    u = closed["u_mpa[0]"].to_numpy()
    branches = window_extrema(u, LOADS_N, WINDOW, DISCARD)
    out: Dict[str, Any] = {
        "session_id": info.session_id,
        "recording_id": info.recording_id,
        "loads_n": LOADS_N,
        "branches": [b.tolist() for _, b in branches],
        "train": None if fit is None else {"nmse": fit.train_nmse.tolist(), "lambda": fit.lambda_, "rows": fit.rows},
    }
    # The same diagram computed by the server from the recording, with regimes and
    # dominant periods (the server looks at the closed-loop rows only, so its 100 N window
    # is the closed loop's, not the training before it).
    diagram = client.bifurcation(info.recording_id, "extrema", discard_steps=DISCARD)
    out["server"] = {
        "loads_n": [b.load_n for b in diagram.loads],
        "regime": [b.regime for b in diagram.loads],
        "dominant_period_s": [b.dominant_period_s for b in diagram.loads],
        "branches": [b.values.tolist() for b in diagram.loads],
    }
    out["elapsed_s"] = time.monotonic() - started
    return out


def figure(results: Dict[str, Any], path: Path) -> None:
    """Draws the diagram (and the dominant period, when the server computed it)."""
    xs = np.concatenate([np.full(len(b), f) for f, b in zip(results["loads_n"], results["branches"])])
    ys = np.concatenate([np.asarray(b, dtype=float) for b in results["branches"]])
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        from _png import scatter_png  # examples/_png.py: a plain PNG without matplotlib

        scatter_png(path, xs, ys)
        print("matplotlib not installed: wrote a plain scatter; for the full figure:")
        print("    pip install './clients/python[examples]'")
        return
    periods = results["server"]["dominant_period_s"]
    ncols = 2 if periods else 1
    fig, axes = plt.subplots(1, ncols, figsize=(6 * ncols, 4.2), squeeze=False)
    ax = axes[0][0]
    ax.scatter(xs, ys, s=2, color="tab:blue")
    ax.set_xlabel("load $F_0$ (N)")
    ax.set_ylabel("local extrema of $u_n$ (MPa)")
    ax.set_title("Experiment A: closed-loop bifurcation diagram")
    if periods:
        ax2 = axes[0][1]
        pts = [(f, p) for f, p in zip(results["server"]["loads_n"], periods) if p is not None]
        if pts:
            ax2.plot([p[0] for p in pts], [p[1] for p in pts], marker="o", ms=3)
        ax2.set_xlabel("load $F_0$ (N)")
        ax2.set_ylabel("dominant period (s)")
        ax2.set_title("dominant period of the closed loop")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def main(argv: Optional[List[str]] = None) -> int:
    """Command line."""
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--server", help="host:port of a running `pamrc serve` (default: start one)")
    ap.add_argument("--out", type=Path, default=Path("experiment_a.png"), help="figure (PNG)")
    ap.add_argument("--json", type=Path, help="also write the results as JSON")
    ap.add_argument("--rig", default="sim-0")
    ap.add_argument("--seed", type=int, default=7, help="master seed, as `pamrc experiment --seed`")
    ap.add_argument("--client-id", default=None)
    args = ap.parse_args(argv)

    def go(address: str) -> Dict[str, Any]:
        with pamrc.Client(address, client_id=args.client_id) as client:
            client.wait_ready(30.0)
            return run(client, rig=args.rig, seed=args.seed)

    if args.server:
        results = go(args.server)
    else:
        with pamrc.LocalServer(sim=1, hints=[Path(__file__).resolve().parent]) as server:
            print(f"started {' '.join(server.argv)} on {server.address}", file=sys.stderr)
            results = go(server.address)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    figure(results, args.out)
    if args.json:
        args.json.write_text(json.dumps(results, indent=1) + "\n")
    server_part = results["server"]
    regimes = server_part["regime"]
    switch = next((f for f, r in zip(server_part["loads_n"], regimes) if r != regimes[0]), None)
    print(
        f"experiment A: {len(results['loads_n'])} loads, {sum(len(b) for b in results['branches'])} extrema; "
        f"regime at {server_part['loads_n'][0]:.0f} N {regimes[0]}, first other regime at {switch} N; "
        f"{results['elapsed_s']:.1f} s; wrote {args.out}"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
