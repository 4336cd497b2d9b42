"""Constants and helpers shared by the server tests (imported as ``util``: pytest puts
tests/ on sys.path)."""

from __future__ import annotations

import time
from pathlib import Path
from typing import Callable, Optional, Sequence, TypeVar

from pamrc.local import LocalServer

T = TypeVar("T")

#: Deadline of every unary call in the tests, s.
TIMEOUT_S = 30.0
#: Longest wait for a stream's next message in the tests, s.
STREAM_IDLE_S = 30.0
#: Deadline of calls that wait for phases to end in the tests, s.
WAIT_TIMEOUT_S = 300.0
#: The longest phase the server takes (``limits::MAX_PHASE_STEPS``, a day at tau = 0.1 s):
#: a phase that a test stops itself once it has seen what it waits for. The simulated rigs
#: step in lockstep, as fast as the machine allows, so a phase of a fixed length could end
#: before a test acts on it; this one outlasts any wait of a test.
LONG_PHASE_STEPS = 864_000


def wait_for(condition: Callable[[], T], what: str, timeout_s: float = TIMEOUT_S, poll_s: float = 0.02) -> T:
    """Polls ``condition`` until it returns a true value, and returns it. The deadline
    only guards against hanging: past it, an ``AssertionError`` names ``what`` was waited
    for."""
    deadline = time.monotonic() + timeout_s
    while True:
        value = condition()
        if value:
            return value
        if time.monotonic() >= deadline:
            raise AssertionError(f"timed out after {timeout_s} s waiting for {what}")
        time.sleep(poll_s)


def started_server(binary: Path, work: Path, args: Sequence[str] = (), data_dir: Optional[Path] = None) -> LocalServer:
    """A started ``pamrc serve --sim 2`` in ``work`` (its log ``work/serve.log``), with
    ``args`` and the data directory ``data_dir`` when given."""
    kwargs = {"data_dir": data_dir} if data_dir is not None else {"cwd": work}
    srv = LocalServer(
        sim=2,
        binary=binary,
        startup_timeout_s=120.0,
        log_path=work / "serve.log",
        args=list(args),
        **kwargs,
    )
    srv.start()
    return srv
