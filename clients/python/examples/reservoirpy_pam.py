"""A pneumatic artificial muscle as the reservoir of a ReservoirPy model.

``PamNode`` drives a rig of a pamrc server with its input (the pressure command u_n, MPa,
one row per step) and returns the multiplexed states x_n (the rig's sensors at L
sub-samples per step); the rest is plain ReservoirPy 0.4.2: ``pam >> Ridge(ridge=...)``,
``fit`` on one-step-ahead targets, ``run``, and the NMSE of the prediction. Then the same
rig learns online with ``pam >> RLS()``, and the ridge readout is handed to the server to
run there.

    pip install "./clients/python[reservoirpy]"
    python examples/reservoirpy_pam.py                      # starts `pamrc serve --sim 1`
    python examples/reservoirpy_pam.py --server 127.0.0.1:50051 --rig sim-0
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any, Dict, List, Optional

import numpy as np

import pamrc

TAU_S = 0.1
PERIOD_S = 1.2
WARMUP = 200
TRAIN = 3000
TEST = 1000
ONLINE = 300


def nmse(y_true: Any, y_pred: Any) -> float:
    """Paper Eq. 8: the mean squared error over the target's variance."""
    from reservoirpy.observables import mse

    return float(mse(y_true, y_pred) / np.var(y_true))


def run(client: pamrc.Client, rig: str) -> Dict[str, Any]:
    """Fits and runs ``pam >> Ridge`` and ``pam >> RLS`` on ``rig``; returns the NMSEs."""
    from reservoirpy.nodes import RLS, Ridge

    from pamrc.reservoirpy import PamNode

    n = np.arange(WARMUP + TRAIN + TEST + ONLINE + 1)
    u = 0.3 + 0.2 * np.sin(2 * np.pi * n * TAU_S / PERIOD_S)  # MPa, one column: one rig
    X, Y = u[:-1, None], u[1:, None]  # predict the next command
    train, test = slice(0, WARMUP + TRAIN), slice(WARMUP + TRAIN, WARMUP + TRAIN + TEST)
    online = slice(WARMUP + TRAIN + TEST, None)

    with PamNode.create(client, rig, reset_seed=7, tau_s=TAU_S, load_n=100.0, name="pam") as pam:
        print(f"{pam}: {pam.session.info.sensors} x L = {pam.output_dim} state values per step")
        readout = Ridge(ridge=1e-6, name="readout")
        model = pam >> readout
        model.fit(X[train], Y[train], warmup=WARMUP)
        print(f"fitted on {TRAIN} steps (after {WARMUP} of warmup): Wout {np.asarray(readout.Wout).shape}")
        y = model.run(X[test])
        ridge_nmse = nmse(Y[test], y)
        print(f"pam >> Ridge(ridge=1e-6): test NMSE {ridge_nmse:.3e} over {TEST} steps")

        # Online: ReservoirPy's RLS, one step at a time through the rig.
        rls = RLS(alpha=1e-2, forgetting=0.999, name="rls")
        online_model = pam >> rls
        y_online = online_model.partial_fit(X[online], Y[online])
        late = slice(ONLINE // 2, None)
        rls_nmse = nmse(Y[online][late], y_online[late])
        print(f"pam >> RLS(): NMSE of the last {ONLINE - ONLINE // 2} of {ONLINE} online steps {rls_nmse:.3e}")

        # The ridge readout, run by the server in open loop.
        pam.put_readout(readout)
        phase = pam.session.drive(pamrc.Sequence(u), TEST, offset=0).results[0]
        print(f"the server runs the readout: open-loop NMSE {phase.nmse:.3e} over {TEST} steps")
    return {"ridge_nmse": ridge_nmse, "rls_nmse": rls_nmse, "server_nmse": phase.nmse}


def main(argv: Optional[List[str]] = None) -> int:
    """Command line."""
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--server", help="host:port of a running `pamrc serve` (default: start one)")
    ap.add_argument("--rig", default="sim-0")
    args = ap.parse_args(argv)
    try:
        import reservoirpy  # noqa: F401
    except ImportError:
        sys.exit("reservoirpy_pam.py needs ReservoirPy 0.4.2: pip install './clients/python[reservoirpy]'")
    if args.server:
        with pamrc.Client(args.server) as client:
            run(client, args.rig)
    else:
        with pamrc.LocalServer(sim=1, hints=[Path(__file__).resolve().parent]) as server, server.client() as client:
            run(client, args.rig)
    return 0


if __name__ == "__main__":
    sys.exit(main())
