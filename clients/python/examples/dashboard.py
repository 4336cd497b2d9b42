"""A live dashboard of one rig's sensors: a matplotlib animation fed by
``Client.stream_samples``.

Each frame draws the last few seconds of every sensor channel (all L sub-samples of each
step, at their times ``t_n + k tau / L``) and the applied pressure.

    python examples/dashboard.py --server 127.0.0.1:50051 --rig sim-0    # watch a rig
    python examples/dashboard.py                                        # own server, and drive it

Without ``--server`` it starts ``pamrc serve --sim 1`` and, so there is something to watch,
drives the rig itself with a slow sine through ``acquire`` + ``step_rig``. ``--frames N
--save dash.png`` draws N frames off-screen and saves the last one (headless runs).
"""

from __future__ import annotations

import argparse
import math
import sys
import threading
from collections import deque
from pathlib import Path
from typing import Any, Deque, List, Optional, Sequence

import numpy as np
from _extras import require_matplotlib  # examples/_extras.py

import pamrc

HISTORY_STEPS = 150
#: Off-screen, the longest wait for the first sample, s: a guard against a rig that never
#: steps (on a busy machine the driver's first step can take seconds).
FIRST_SAMPLE_WAIT_S = 60.0


def drive(client: pamrc.Client, rig: str, stop: threading.Event, tau_s: float) -> None:
    """Steps ``rig`` with a 3 s sine until ``stop`` is set (holds the grant meanwhile)."""
    with client.acquire(rig, ttl_s=10.0) as grant:
        n = 0
        while not stop.is_set():
            u = 0.3 + 0.2 * math.sin(2 * math.pi * n * tau_s / 3.0)
            client.step_rig(rig, u)
            n += 1
            if n % 50 == 0:
                grant.renew()
            stop.wait(0.01)  # a little faster than real time, still watchable


def main(argv: Optional[List[str]] = None) -> int:
    """Command line."""
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--server", help="host:port of a running `pamrc serve` (default: start one and drive it)")
    ap.add_argument("--rig", default="sim-0")
    ap.add_argument("--frames", type=int, default=0, help="draw this many frames off-screen, then exit")
    ap.add_argument("--save", type=Path, help="with --frames: save the last frame here (PNG)")
    args = ap.parse_args(argv)
    require_matplotlib("dashboard.py")

    import matplotlib

    if args.frames:
        matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    server = None
    if args.server:
        address = args.server
    else:
        server = pamrc.LocalServer(sim=1, hints=[Path(__file__).resolve().parent]).start()
        address = server.address
    stop = threading.Event()
    client = pamrc.Client(address)
    driver: Optional[threading.Thread] = None
    try:
        client.wait_ready(30.0)
        info = client.rig(args.rig).info
        if server is not None:
            driver = threading.Thread(target=drive, args=(client, args.rig, stop, info.tau_s), daemon=True)
            driver.start()
        names = info.sensor_names
        history: Deque[pamrc.Samples] = deque(maxlen=HISTORY_STEPS)
        fig, axes = plt.subplots(len(names) + 1, 1, figsize=(8, 1.8 * (len(names) + 1)), sharex=True)
        lines = []
        for ax, s in zip(axes, [*info.sensors, pamrc.Sensor("applied pressure", "MPa")]):
            (line,) = ax.plot([], [], lw=1)
            ax.set_ylabel(f"{s.name}\n({s.unit})", fontsize=8)
            lines.append(line)
        axes[-1].set_xlabel("t (s)")
        title = fig.suptitle(f"{args.rig}: waiting for samples")
        with client.stream_samples([args.rig]) as stream:

            def update(_frame: int) -> Sequence[Any]:
                # Take whatever arrived since the last frame, without blocking the GUI.
                # Off-screen (--frames), wait for the frame's first sample: up to 1 s, and
                # for the very first one as long as the rig needs to take its first step.
                if args.frames:
                    wait = 1.0 if history else FIRST_SAMPLE_WAIT_S
                else:
                    wait = 0.05 if not history else 0.0
                while True:
                    s = stream.poll(wait)
                    if s is None:
                        break
                    history.append(s)
                    wait = 0.0
                if not history:
                    return tuple(lines)
                L = info.subsamples
                t = np.concatenate([h.t_s + np.arange(L) * info.tau_s / L for h in history])
                for m, line in enumerate(lines[:-1]):
                    line.set_data(t, np.concatenate([h.values[:, m] for h in history]))
                tp = np.asarray([h.t_s for h in history])
                lines[-1].set_data(tp, [h.applied_pressure_mpa for h in history])
                for ax in axes:
                    ax.relim()
                    ax.autoscale_view()
                last = history[-1]
                title.set_text(f"{args.rig}: step {last.seq}, load {last.load_n:.0f} N, skipped {last.skipped}")
                return tuple(lines)

            if args.frames:
                for i in range(args.frames):
                    update(i)
                    fig.canvas.draw()
                if args.save:
                    fig.savefig(args.save, dpi=100)
                print(
                    f"drew {args.frames} frames, {len(history)} steps in view"
                    + (f"; saved {args.save}" if args.save else "")
                )
            else:
                from matplotlib.animation import FuncAnimation

                anim = FuncAnimation(fig, update, interval=100, cache_frame_data=False)  # noqa: F841 - kept alive
                plt.show()
    finally:
        stop.set()
        if driver is not None:
            driver.join(timeout=5.0)
        client.close()
        if server is not None:
            server.stop()
    return 0


if __name__ == "__main__":
    sys.exit(main())
