"""The examples run end to end against the real server (and the dashboard against a server
it starts itself), writing their figures."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest
from test_experiment_a import EXAMPLES, load_example

PNG = b"\x89PNG\r\n\x1a\n"


def run_example(name: str, *args: str, timeout: float = 300.0) -> subprocess.CompletedProcess:
    out = subprocess.run(
        [sys.executable, str(EXAMPLES / f"{name}.py"), *args], capture_output=True, text=True, timeout=timeout
    )
    assert out.returncode == 0, f"{name} failed:\n{out.stdout}\n{out.stderr}"
    return out


def test_two_rigs(server, tmp_path):
    png = tmp_path / "two.png"
    out = run_example("two_rigs", "--server", server.address, "--out", str(png))
    assert "2 outputs" in out.stdout and "closed loop: 600 steps streamed" in out.stdout
    assert png.read_bytes()[:8] == PNG


def test_ipc_of_recording(server, tmp_path):
    png = tmp_path / "ipc.png"
    out = run_example("ipc_of_recording", "--server", server.address, "--out", str(png))
    assert "IPC total" in out.stdout and "3200 rows" in out.stdout
    assert png.read_bytes()[:8] == PNG


def test_reservoirpy_pam(server):
    pytest.importorskip(
        "reservoirpy", minversion="0.4.2", reason='needs the reservoirpy extra: pip install "pamrc[reservoirpy]"'
    )
    out = run_example("reservoirpy_pam", "--server", server.address)
    assert "pam >> Ridge(ridge=1e-6): test NMSE" in out.stdout and "pam >> RLS()" in out.stdout
    assert "the server runs the readout: open-loop NMSE" in out.stdout


def test_dashboard_drives_its_own_server(tmp_path):
    png = tmp_path / "dash.png"
    out = run_example("dashboard", "--frames", "5", "--save", str(png))
    assert "drew 5 frames" in out.stdout
    assert int(out.stdout.split(",")[1].split()[0]) > 0  # steps in view
    assert png.read_bytes()[:8] == PNG


def test_experiment_a_figure_without_matplotlib(monkeypatch, tmp_path):
    exp = load_example("experiment_a")
    monkeypatch.setitem(sys.modules, "matplotlib", None)  # import matplotlib -> ImportError
    monkeypatch.syspath_prepend(str(EXAMPLES))
    results = {
        "loads_n": [100.0, 105.0],
        "branches": [[0.1, 0.5], [0.12, 0.48, 0.3]],
        "server": {"loads_n": [105.0], "dominant_period_s": [1.2]},
    }
    path = Path(tmp_path / "plain.png")
    exp.figure(results, path)
    assert path.read_bytes()[:8] == PNG


def run_without_matplotlib(name: str, *args: str) -> subprocess.CompletedProcess:
    """Runs example `name` as a script in an interpreter where `import matplotlib` fails."""
    code = (
        "import runpy, sys; sys.modules['matplotlib'] = None; "
        f"sys.path.insert(0, {str(EXAMPLES)!r}); sys.argv = [{name!r}, *{list(args)!r}]; "
        f"runpy.run_path({str(EXAMPLES / (name + '.py'))!r}, run_name='__main__')"
    )
    return subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)


def test_drawing_examples_without_matplotlib_exit_with_a_one_line_hint(tmp_path):
    for name, args in [
        ("dashboard", ["--frames", "1"]),
        ("ipc_of_recording", ["--out", str(tmp_path / "x.png")]),
        ("two_rigs", ["--out", str(tmp_path / "y.png")]),
    ]:
        out = run_without_matplotlib(name, *args)
        lines = out.stderr.strip().splitlines()
        assert out.returncode == 1, f"{name}: {out.returncode}\n{out.stderr}"
        assert len(lines) == 1 and "matplotlib" in lines[0] and "[examples]" in lines[0], f"{name}: {out.stderr}"
        assert out.stdout == "", f"{name} did work before stopping: {out.stdout}"
