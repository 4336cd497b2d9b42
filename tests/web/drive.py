"""The gRPC side of the dashboard tests, through the Python client (`clients/python`).

Each command prints JSON lines on stdout (one object per line) and exits, except
``sweep``, which reports the session as soon as it exists and then follows the protocol to
its end. Used by ``dashboard.test.mjs`` and ``benches/dashboard.mjs``.

    python drive.py sweep TARGET RIG            # experiment A's protocol, load ramp 100 -> 125 N, recorded
    python drive.py long TARGET RIG STEPS [record]  # a trained closed loop of STEPS steps (recorded if "record")
    python drive.py bifurcation TARGET REC      # Analysis.Bifurcation (EXTREMA, discard 1000)
    python drive.py session TARGET SESSION      # GetSession: steps, state
    python drive.py metrics URL TARGET SESSION  # /metrics parsed; the session's step counter and its steps
    python drive.py stop TARGET SESSION         # StopSession
    python drive.py delete TARGET SESSION OWNER # DeleteSession, as its owner
    python drive.py queue-hold TARGET RIG       # pause RIG's queue, submit examples/protocols/tiny.json to it
    python drive.py queue-release TARGET RIG ID # cancel item ID, resume RIG's queue
"""

from __future__ import annotations

import json
import sys
import urllib.request
from pathlib import Path
from typing import Any, List

import pamrc
from pamrc import LoadSchedule, Phase, Sine

TAU_S = 0.1
WINDOW, DISCARD = 2000, 1000
#: The sweep's loads: 6 windows, the last one held for the rest of the closed phase.
LOADS_N = [100.0, 105.0, 110.0, 115.0, 120.0, 125.0]
#: Closed-loop steps of the sweep: 5 windows, then 125 N for long enough to watch it.
SWEEP_STEPS = WINDOW * 5 + 200_000


def out(**kv: Any) -> None:
    print(json.dumps(kv), flush=True)


def training(sine: Sine) -> List[Phase]:
    return [
        Phase.washout(sine, 1000, load=100.0, label="washout@100N"),
        Phase.collect(sine, 4000, offset=1000, label="collect@100N"),
        Phase.train(ridge=1e-4, label="train"),
    ]


def sweep(target: str, rig: str) -> None:
    sine = Sine(amplitude_mpa=0.2, offset_mpa=0.3, period_s=1.2)
    phases = training(sine) + [
        Phase.closed(
            SWEEP_STEPS,
            load=LoadSchedule.ramp(LOADS_N[0], LOADS_N[-1], 5.0, every_steps=WINDOW),
            label="closed-sweep",
        )
    ]
    with pamrc.Client(target, client_id="dashboard-test") as c:
        run = c.run_protocol(phases, rig, record=True, reset_seed=7, tau_s=TAU_S, load_n=100.0)
        for ev in run:
            if isinstance(ev, pamrc.Started):
                out(session=ev.session.session_id, recording=ev.session.recording_id)
            elif isinstance(ev, pamrc.PhaseDone):
                out(phase_done=ev.result.label, steps=ev.result.steps)
            elif isinstance(ev, pamrc.Finished):
                out(finished=True, steps=ev.session.steps)
                return


#: Most steps of one phase the server accepts (a day at tau = 0.1 s); longer runs queue
#: several phases.
MAX_PHASE_STEPS = 864_000


def long(target: str, rig: str, steps: int, record: bool = False) -> None:
    sine = Sine(amplitude_mpa=0.2, offset_mpa=0.3, period_s=1.2)
    with pamrc.Client(target, client_id="dashboard-load") as c:
        s = c.create_session(rig, reset_seed=11, tau_s=TAU_S, load_n=100.0, record=record)
        s.run(training(sine), wait=True)
        phases = []
        while steps > 0:
            phases.append(Phase.closed(min(steps, MAX_PHASE_STEPS), label="closed-long"))
            steps -= MAX_PHASE_STEPS
        s.run(phases, wait=False)
        out(session=s.id, recording=s.recording_id if record else None)


def bifurcation(target: str, recording: str) -> None:
    with pamrc.Client(target, client_id="dashboard-test") as c:
        b = c.bifurcation(recording, "extrema", discard_steps=DISCARD)
        out(
            loads=[
                {
                    "load_n": x.load_n,
                    "values": [float(v) for v in x.values],
                    "regime": x.regime,
                    "dominant_period_s": x.dominant_period_s,
                    "period_s": x.period_s,
                    "amplitude_mpa": x.amplitude_mpa,
                    "rides_clamp": x.rides_clamp,
                }
                for x in b.loads
            ],
            switch_load_n=b.switch_load_n,
            switch_change=b.switch_change,
        )


def session(target: str, sid: str) -> None:
    with pamrc.Client(target, client_id="dashboard-test") as c:
        info = c.session(sid).refresh()
        out(steps=info.steps, state=info.state.name, phase=info.phase)


def metrics(url: str, target: str, sid: str) -> None:
    # The server speaks OpenMetrics (the Prometheus text format's standard successor, what
    # the prometheus-client crate writes); its parser is the strict one (it needs `# EOF`).
    from prometheus_client.openmetrics.parser import text_string_to_metric_families

    with urllib.request.urlopen(url, timeout=10) as r:
        text = r.read().decode()
    families = {f.name: f for f in text_string_to_metric_families(text)}
    counter = None
    for s in families["pamrc_session_steps"].samples:
        if s.labels.get("session") == sid and s.name == "pamrc_session_steps_total":
            counter = s.value
    with pamrc.Client(target, client_id="dashboard-test") as c:
        steps = c.session(sid).refresh().steps
    queue = families.get("pamrc_queue_length")
    out(
        counter=counter,
        steps=steps,
        families=sorted(families),
        queue_length=queue.samples[0].value if queue and queue.samples else None,
    )


def stop(target: str, sid: str) -> None:
    # The owner's client id: sessions of `long` belong to "dashboard-load".
    with pamrc.Client(target, client_id="dashboard-load") as c:
        c.session(sid).stop()
        out(stopped=sid)


def delete(target: str, sid: str, owner: str) -> None:
    with pamrc.Client(target, client_id=owner) as c:
        c.session(sid).delete()
        out(deleted=sid)


TINY = Path(__file__).resolve().parents[2] / "examples" / "protocols" / "tiny.json"


def queue_hold(target: str, rig: str) -> None:
    # Single-user mode: the local caller is an admin, who may pause.
    with pamrc.Client(target, client_id="dashboard-queue") as c:
        c.queue.pause(rig, reason="the dashboard test holds it")
        item = c.queue.submit(TINY, [rig], label="held by the dashboard test")
        out(item=item.item_id, position=item.position)


def queue_release(target: str, rig: str, item: str) -> None:
    with pamrc.Client(target, client_id="dashboard-queue") as c:
        c.queue.cancel(item, reason="the dashboard test is done")
        c.queue.resume(rig)
        out(released=item)


def main(argv: List[str]) -> int:
    cmd, *rest = argv
    if cmd == "sweep":
        sweep(*rest)
    elif cmd == "long":
        long(rest[0], rest[1], int(rest[2]), record=rest[3:4] == ["record"])
    elif cmd == "bifurcation":
        bifurcation(*rest)
    elif cmd == "session":
        session(*rest)
    elif cmd == "metrics":
        metrics(*rest)
    elif cmd == "stop":
        stop(*rest)
    elif cmd == "delete":
        delete(*rest)
    elif cmd == "queue-hold":
        queue_hold(*rest)
    elif cmd == "queue-release":
        queue_release(*rest)
    else:
        print(__doc__, file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
