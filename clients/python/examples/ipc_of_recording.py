"""Information processing capacity (IPC) of a recording: drive a rig with i.i.d. uniform
pressures in a recorded session, then ask the server for the IPC of what it recorded
(``Analysis.ComputeIpc``), and load the recording into pandas.

    python examples/ipc_of_recording.py                          # starts `pamrc serve --sim 1`
    python examples/ipc_of_recording.py --server 127.0.0.1:50051 --out ipc.png

The same computation runs on any states you hold in numpy:
``client.ipc(states=X, input=u, ...)`` (T x N states, T inputs).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any, Dict, List, Optional

from _extras import require_matplotlib  # examples/_extras.py

import pamrc
from pamrc import Uniform

LOW_MPA, HIGH_MPA = 0.1, 0.5
WASHOUT, STEPS = 200, 3000


def run(client: pamrc.Client, rig: str, out: Optional[Path]) -> Dict[str, Any]:
    """Records a uniformly driven run and computes its IPC."""
    with client.create_session([rig], record=True, reset_seed=3, tau_s=0.1, load_n=100.0) as s:
        s.drive(Uniform(LOW_MPA, HIGH_MPA, seed=5), WASHOUT + STEPS, label="uniform")
        recording_id = s.recording_id
    # Deleting the session finished its recording.
    rec = client.recording(recording_id)
    info = rec.info()
    print(f"recording {recording_id}: {info.status.name}, {info.rows} rows, {len(info.columns)} columns")
    df = rec.to_pandas()
    print(df.iloc[:3, :8].to_string())
    ipc = rec.ipc(
        washout=WASHOUT,
        max_degree=3,
        max_delay={1: 20, 2: 8, 3: 4},
        distribution="uniform",
        input_range=(LOW_MPA, HIGH_MPA),
        threshold="chi2",
        seed=1,
    )
    print(
        f"IPC total {ipc.total:.3f} of rank {ipc.rank}; by degree "
        + ", ".join(f"{d}: {c:.3f}" for d, c in ipc.by_degree.items())
    )
    if out is not None:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        comps = ipc.components()
        by = comps.groupby(["max_delay", "degree"])["capacity"].sum().unstack(fill_value=0.0)
        ax = by.plot.bar(stacked=True, figsize=(8, 3.5), width=0.85)
        ax.set_xlabel("largest delay of the basis")
        ax.set_ylabel("capacity")
        ax.set_title(f"IPC of {rig} under uniform input: total {ipc.total:.2f} (rank {ipc.rank})")
        ax.figure.tight_layout()
        ax.figure.savefig(out, dpi=110)
        plt.close(ax.figure)
        print(f"wrote {out}")
    return {"total": ipc.total, "rank": ipc.rank, "rows": len(df)}


def main(argv: Optional[List[str]] = None) -> int:
    """Command line."""
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--server", help="host:port of a running `pamrc serve` (default: start one)")
    ap.add_argument("--rig", default="sim-0")
    ap.add_argument("--out", type=Path, help="stacked bars of the capacities (PNG; needs matplotlib)")
    args = ap.parse_args(argv)
    if args.out is not None:
        require_matplotlib("ipc_of_recording.py --out")
    if args.server:
        with pamrc.Client(args.server) as client:
            run(client, args.rig, args.out)
    else:
        with pamrc.LocalServer(sim=1, hints=[Path(__file__).resolve().parent]) as server, server.client() as client:
            run(client, args.rig, args.out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
