"""Starting a local ``pamrc serve`` from Python: for the examples, notebooks and tests.

::

    from pamrc.local import LocalServer

    with LocalServer(sim=1) as server, server.client() as client:
        print(client.rigs())

The server binds ``127.0.0.1:0`` (a free port) and reports the address it bound on
stdout (a line ``... listening on HOST:PORT``); :class:`LocalServer` waits for that line.
The binary is found by :func:`find_pamrc_binary`.
"""

from __future__ import annotations

import os
import re
import shutil
import subprocess
import sys
import tempfile
import threading
import time
from collections import deque
from pathlib import Path
from typing import IO, Any, Deque, Iterable, List, Mapping, Optional, Sequence, Union

from pamrc.client import Client

__all__ = ["LocalServer", "find_pamrc_binary", "BinaryNotFound", "ServerStartError", "LISTENING_RE", "DASHBOARD_RE"]

#: The line ``pamrc serve`` prints once its gRPC listener is bound.
LISTENING_RE = re.compile(r"listening on (?:grpc://|http://)?(\[[0-9a-fA-F:]+\]:\d+|[\w.\-]+:\d+)")
#: The same line's tail when the server also serves the dashboard (``--http``):
#: ``..., dashboard on http://HOST:PORT/``.
DASHBOARD_RE = re.compile(r"dashboard on (https?://[^\s/]+)/?\s*$")
#: How long to wait for that line by default, s.
STARTUP_TIMEOUT_S = 60.0
#: How long a stopping server gets before it is killed, s.
STOP_TIMEOUT_S = 10.0
#: Output lines kept for error messages.
_TAIL_LINES = 40


class BinaryNotFound(FileNotFoundError):
    """No ``pamrc`` binary was found; the message lists where it was looked for."""


class ServerStartError(RuntimeError):
    """``pamrc serve`` exited or did not report its address in time; the message has the
    tail of its output."""


def _repo_roots(hints: Iterable[Path]) -> List[Path]:
    roots: List[Path] = []
    for hint in hints:
        for d in [hint, *hint.parents]:
            cargo = d / "Cargo.toml"
            if cargo.is_file():
                try:
                    text = cargo.read_text(encoding="utf-8", errors="replace")
                except OSError:
                    continue
                if re.search(r'(?m)^name\s*=\s*"pamrc"', text) and d not in roots:
                    roots.append(d)
    return roots


def binary_candidates(hints: Sequence[Union[str, os.PathLike[str]]] = ()) -> List[Path]:
    """Where :func:`find_pamrc_binary` looks, in order (``PATH`` excluded)."""
    exe = "pamrc.exe" if sys.platform == "win32" else "pamrc"
    out: List[Path] = []
    env_target = os.environ.get("CARGO_TARGET_DIR")
    if env_target:
        out.append(Path(env_target) / "release" / exe)
    hint_paths = [Path(h).resolve() for h in hints] + [Path.cwd(), Path(__file__).resolve().parent]
    for root in _repo_roots(hint_paths):
        out.append(root / "target" / "release" / exe)
    out.append(Path.home() / ".cache" / "pamrc-target" / "release" / exe)
    return out


def find_pamrc_binary(
    explicit: Optional[Union[str, os.PathLike[str]]] = None, hints: Sequence[Union[str, os.PathLike[str]]] = ()
) -> Path:
    """The ``pamrc`` binary: ``explicit`` if given, else ``$PAMRC_BIN``, else ``pamrc`` on
    ``PATH``, else ``$CARGO_TARGET_DIR/release/pamrc``, else ``target/release/pamrc`` of
    the repository around ``hints`` / the current directory / this package, else
    ``~/.cache/pamrc-target/release/pamrc``. Raises :class:`BinaryNotFound` naming every
    place tried (build it with ``cargo build --release``)."""
    tried: List[str] = []
    for label, value in (("argument", explicit), ("PAMRC_BIN", os.environ.get("PAMRC_BIN"))):
        if value:
            p = Path(value)
            if p.is_file() and os.access(p, os.X_OK):
                return p
            raise BinaryNotFound(f"{label} names {p}, which is not an executable file")
    on_path = shutil.which("pamrc")
    if on_path:
        return Path(on_path)
    tried.append("PATH")
    for c in binary_candidates(hints):
        if c.is_file() and os.access(c, os.X_OK):
            return c
        tried.append(str(c))
    raise BinaryNotFound(
        "no pamrc binary found; build it with `cargo build --release` in the repository, or set PAMRC_BIN. "
        "Tried: " + ", ".join(tried)
    )


class LocalServer:
    """A ``pamrc serve`` child process on a free loopback port.

    Args:
        sim: simulated rigs to start inside the server (``--sim N``).
        binary: the ``pamrc`` binary (default: :func:`find_pamrc_binary`).
        args: extra arguments after ``serve`` (e.g. ``["--data-dir", "/tmp/rec"]``; with
            ``["--http", "127.0.0.1:0"]`` the dashboard too, at :attr:`dashboard_url`).
        listen: the gRPC address to bind (``--grpc``).
        startup_timeout_s: how long to wait for the address line.
        env: extra environment variables.
        log_path: where the server's stderr goes (default: a temporary file, whose tail
            is shown if the server fails).
        hints: paths inside the repository, to find its ``target/release/pamrc``.
        cwd: working directory of the server.
        data_dir: the server's data directory (``--data-dir``, recordings); default a
            temporary directory removed when the server stops.

    A context manager: the server is stopped (SIGTERM, then SIGKILL after
    :data:`STOP_TIMEOUT_S`) when the block ends.
    """

    def __init__(
        self,
        sim: int = 1,
        *,
        binary: Optional[Union[str, os.PathLike[str]]] = None,
        args: Sequence[str] = (),
        listen: str = "127.0.0.1:0",
        startup_timeout_s: float = STARTUP_TIMEOUT_S,
        env: Optional[Mapping[str, str]] = None,
        log_path: Optional[Union[str, os.PathLike[str]]] = None,
        hints: Sequence[Union[str, os.PathLike[str]]] = (),
        cwd: Optional[Union[str, os.PathLike[str]]] = None,
        data_dir: Optional[Union[str, os.PathLike[str]]] = None,
    ) -> None:
        self.binary = Path(binary) if binary is not None else find_pamrc_binary(hints=hints)
        self._tmp_data: Optional[tempfile.TemporaryDirectory[str]] = None
        if data_dir is None and "--data-dir" not in args:
            self._tmp_data = tempfile.TemporaryDirectory(prefix="pamrc-data-")
            data_dir = self._tmp_data.name
        #: The server's data directory (recordings), if this object chose it.
        self.data_dir: Optional[Path] = Path(data_dir) if data_dir is not None else None
        extra = ["--data-dir", str(self.data_dir)] if self.data_dir is not None else []
        self.argv: List[str] = [
            str(self.binary),
            "serve",
            "--sim",
            str(int(sim)),
            "--grpc",
            listen,
            *extra,
            *args,
        ]
        self.startup_timeout_s = startup_timeout_s
        self.cwd = Path(cwd) if cwd is not None else None
        self._env = dict(os.environ)
        self._env.update(env or {})
        self._own_log = log_path is None
        self.log_path = (
            Path(log_path) if log_path is not None else Path(tempfile.mkstemp(prefix="pamrc-serve-", suffix=".log")[1])
        )
        self._log: Optional[IO[bytes]] = None
        self.proc: Optional[subprocess.Popen[bytes]] = None
        #: ``host:port`` of the gRPC endpoint once started.
        self.address: str = ""
        #: ``http://host:port`` of the dashboard once started, with ``--http`` in ``args``
        #: (empty without).
        self.dashboard_url: str = ""
        self._stdout_tail: Deque[str] = deque(maxlen=_TAIL_LINES)
        self._found = threading.Event()
        self._reader: Optional[threading.Thread] = None

    def _read_stdout(self) -> None:
        assert self.proc is not None and self.proc.stdout is not None
        for raw in self.proc.stdout:
            line = raw.decode("utf-8", errors="replace").rstrip("\n")
            self._stdout_tail.append(line)
            if not self._found.is_set():
                m = LISTENING_RE.search(line)
                if m:
                    self.address = m.group(1)
                    d = DASHBOARD_RE.search(line)
                    if d:
                        self.dashboard_url = d.group(1)
                    self._found.set()

    def output_tail(self) -> str:
        """The last lines of the server's stdout and stderr."""
        err = ""
        try:
            err = "\n".join(self.log_path.read_text(encoding="utf-8", errors="replace").splitlines()[-_TAIL_LINES:])
        except OSError:
            pass
        return "stdout:\n" + "\n".join(self._stdout_tail) + "\nstderr:\n" + err

    def start(self) -> LocalServer:
        """Starts the process and waits until it reports its address."""
        if self.proc is not None:
            return self
        self._log = open(self.log_path, "wb")
        self.proc = subprocess.Popen(
            self.argv,
            stdin=subprocess.DEVNULL,
            stdout=subprocess.PIPE,
            stderr=self._log,
            env=self._env,
            cwd=self.cwd,
        )
        self._reader = threading.Thread(target=self._read_stdout, name="pamrc-serve-stdout", daemon=True)
        self._reader.start()
        deadline = time.monotonic() + self.startup_timeout_s
        while not self._found.wait(timeout=0.05):
            if self.proc.poll() is not None:
                self._reader.join(timeout=1.0)
                if self._found.is_set():
                    break
                code = self.proc.returncode
                self.stop()
                raise ServerStartError(
                    f"`{' '.join(self.argv)}` exited with {code} before listening\n{self.output_tail()}"
                )
            if time.monotonic() > deadline:
                tail = self.output_tail()
                self.stop()
                raise ServerStartError(
                    f"`{' '.join(self.argv)}` printed no 'listening on HOST:PORT' line within "
                    f"{self.startup_timeout_s} s\n{tail}"
                )
        return self

    def client(self, **kwargs: Any) -> Client:
        """A :class:`pamrc.Client` connected to this server (arguments as ``Client``)."""
        if not self.address:
            raise RuntimeError("the server is not started")
        return Client(self.address, **kwargs)

    def stop(self) -> Optional[int]:
        """Stops the server (SIGTERM, then SIGKILL); returns its exit code."""
        code: Optional[int] = None
        if self.proc is not None:
            if self.proc.poll() is None:
                self.proc.terminate()
                try:
                    self.proc.wait(timeout=STOP_TIMEOUT_S)
                except subprocess.TimeoutExpired:
                    self.proc.kill()
                    self.proc.wait(timeout=STOP_TIMEOUT_S)
            code = self.proc.returncode
            if self._reader is not None:
                self._reader.join(timeout=2.0)
        if self._log is not None:
            self._log.close()
            self._log = None
        if self._tmp_data is not None and (self.proc is None or self.proc.poll() is not None):
            self._tmp_data.cleanup()
            self._tmp_data = None
        return code

    @property
    def running(self) -> bool:
        """Whether the process is alive."""
        return self.proc is not None and self.proc.poll() is None

    @property
    def pid(self) -> Optional[int]:
        """The server process's id (``None`` before :meth:`start`)."""
        return self.proc.pid if self.proc is not None else None

    def __repr__(self) -> str:
        if self.proc is None:
            state = "not started"
        else:
            code = self.proc.poll()
            state = "running" if code is None else f"exited with {code}"
        return f"LocalServer(address={self.address!r}, pid={self.pid}, {state})"

    def __enter__(self) -> LocalServer:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()
        if self._own_log and exc[0] is None:
            try:
                self.log_path.unlink()
            except OSError:
                pass
