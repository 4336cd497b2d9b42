"""A two-rig session (multi-PAM): one reservoir over two muscles, stepped in sync.

The state is both rigs' sensors side by side; the readout has one output per rig, and in
closed loop output k drives rig k. Rig 0 learns a sine of period 1.2 s, rig 1 one of
2.4 s, both from the shared state; then the loop is closed and the session's steps are
streamed back while it runs.

    python examples/two_rigs.py                          # starts `pamrc serve --sim 2`
    python examples/two_rigs.py --server 127.0.0.1:50051 --out two_rigs.png
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any, Dict, List, Optional

import numpy as np
from _extras import require_matplotlib  # examples/_extras.py

import pamrc
from pamrc import Sine

TAU_S = 0.1
SIGNALS = [Sine(0.2, 0.3, 1.2), Sine(0.2, 0.3, 2.4)]  # one per rig
CLOSED_STEPS = 600


def run(client: pamrc.Client, rigs: List[str], out: Optional[Path]) -> Dict[str, Any]:
    """Trains the two-output readout, closes the loop, and returns what it measured."""
    with client.create_session(rigs, reset_seed=11, tau_s=TAU_S, load_n=100.0, ridge=1e-4) as s:
        print(f"session {s.id}: state dimension {s.info.state_dim}, {s.info.outputs} outputs")
        s.washout(SIGNALS, 500)
        s.collect(SIGNALS, 2000, offset=500)
        fit = s.train()
        print(f"trained on {fit.rows} rows, lambda {fit.lambda_:g}, NMSE per rig {np.round(fit.train_nmse, 5)}")
        opened = s.drive(SIGNALS, 500, offset=2500).results[0]
        print(f"open loop NMSE: {opened.nmse}")
        # Watch the closed loop while it runs: queue it without waiting, stream its steps.
        with s.steps(idle_timeout_s=30.0) as steps:
            queued = s.close_loop(CLOSED_STEPS, wait=False)
            first, last = queued.first_step, queued.first_step + CLOSED_STEPS - 1
            events = []
            for e in steps:
                if e.n >= first:
                    events.append(e)
                if e.n >= last:
                    break
        u = np.stack([e.u_mpa for e in events])  # T x 2
        skipped = sum(e.skipped for e in events)
        print(
            f"closed loop: {len(events)} steps streamed ({skipped} skipped), u range per rig {u.min(0)} .. {u.max(0)}"
        )
    if out is not None:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        t = np.arange(len(u)) * TAU_S
        fig, ax = plt.subplots(figsize=(8, 3.5))
        for k, rig in enumerate(rigs):
            ax.plot(t, u[:, k], label=f"{rig} (trained T = {SIGNALS[k].period_s} s)")
        ax.set_xlabel("t since the loop closed (s)")
        ax.set_ylabel("$u_n$ (MPa)")
        ax.legend(loc="upper right")
        fig.tight_layout()
        fig.savefig(out, dpi=110)
        plt.close(fig)
        print(f"wrote {out}")
    return {"train_nmse": fit.train_nmse.tolist(), "open_nmse": opened.nmse, "closed_u": u}


def main(argv: Optional[List[str]] = None) -> int:
    """Command line."""
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--server", help="host:port of a running `pamrc serve` (default: start one)")
    ap.add_argument("--rigs", nargs=2, default=["sim-0", "sim-1"])
    ap.add_argument("--out", type=Path, help="figure of the closed loop (PNG; needs matplotlib)")
    args = ap.parse_args(argv)
    if args.out is not None:
        require_matplotlib("two_rigs.py --out")
    if args.server:
        with pamrc.Client(args.server) as client:
            run(client, args.rigs, args.out)
    else:
        with pamrc.LocalServer(sim=2, hints=[Path(__file__).resolve().parent]) as server, server.client() as client:
            run(client, args.rigs, args.out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
