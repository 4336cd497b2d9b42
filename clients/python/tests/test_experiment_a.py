"""Experiment A from Python (examples/experiment_a.py, all server-side via RunProtocol)
against the Rust experiment `pamrc experiment bifurcation-closed-a` run by the same binary.

Same phases, same rig seed (``pamrc.seeds.experiment_run_seed``), same twin: the numbers are
compared bit for bit (float ==, no tolerance), per load:
- the local extrema of u_n in each 2000-step window after discarding 1000 (computed in
  Python from the exported recording) against results.json ``branches``;
- the server's own diagram (Analysis.Bifurcation on the recording, closed-loop rows only)
  for every load 100 .. 250 N against ``branches``, ``regime`` and ``dominant_period_s``;
- the training rows and lambda.
"""

from __future__ import annotations

import importlib.util
import json
import subprocess
import sys
from pathlib import Path

import pytest

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"


def load_example(name: str):
    sys.path.insert(0, str(EXAMPLES))
    try:
        spec = importlib.util.spec_from_file_location(name, EXAMPLES / f"{name}.py")
        assert spec is not None and spec.loader is not None
        module = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(module)
        return module
    finally:
        sys.path.remove(str(EXAMPLES))


@pytest.fixture(scope="module")
def rust_results(pamrc_bin, tmp_path_factory):
    out = tmp_path_factory.mktemp("rust-a")
    subprocess.run(
        # The example trains with its fixed λ (the Rust experiment's default λ comes from
        # the λ rule of issue 25; --lambda-abs gives it the example's).
        [
            str(pamrc_bin),
            "experiment",
            "bifurcation-closed-a",
            "--seed",
            "7",
            "--lambda-abs",
            repr(load_example("experiment_a").LAMBDA),
            "--out",
            str(out),
        ],
        check=True,
        capture_output=True,
        timeout=600,
    )
    return json.loads((out / "results.json").read_text())


def test_experiment_a_matches_the_rust_experiment_bit_for_bit(client, rig_ids, rust_results):
    exp = load_example("experiment_a")
    ours = exp.run(client, rig=rig_ids[0], seed=7)
    rust = rust_results
    assert rust["settings"]["tau_s"] == exp.TAU_S and rust["settings"]["window_steps"] == exp.WINDOW
    assert rust["settings"]["discard_steps"] == exp.DISCARD
    assert ours["loads_n"] == rust["loads_n"]
    assert ours["train"]["rows"] == rust["training"]["n_train"]
    assert ours["train"]["lambda"] == rust["training"]["lambda"]
    # Client-side extrema of the recording: every load, bit for bit.
    for load, mine, theirs in zip(rust["loads_n"], ours["branches"], rust["branches"]):
        assert mine == theirs, f"extrema differ at {load} N"
    # The server's diagram of the same recording (closed-loop rows only): every load.
    server = ours["server"]
    assert server["loads_n"] == rust["loads_n"]
    assert server["branches"] == rust["branches"]
    assert server["regime"] == rust["regime"]
    assert server["dominant_period_s"] == rust["dominant_period_s"]
    # The paper's qualitative result is there too: a limit cycle at the trained load.
    assert rust["regime"][0] == rust["trained_regime"] and server["regime"][0].startswith("periodic")


def test_experiment_a_script_writes_the_figure(server, tmp_path):
    png = tmp_path / "a.png"
    out = subprocess.run(
        [
            sys.executable,
            str(EXAMPLES / "experiment_a.py"),
            "--server",
            server.address,
            "--out",
            str(png),
            "--client-id",
            "pytest-example-a",
        ],
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert out.returncode == 0, out.stderr
    assert "experiment A: 31 loads" in out.stdout
    data = png.read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 20_000
