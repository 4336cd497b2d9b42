"""Static checks as tests, so CI runs them: mypy (strict, [tool.mypy] in pyproject.toml) on
the package and the examples, and ruff (lint and format) on the package, tests and
examples."""

from __future__ import annotations

import shutil
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def run(args: list[str]) -> subprocess.CompletedProcess:
    return subprocess.run(args, cwd=ROOT, capture_output=True, text=True, timeout=300)


def test_mypy_strict_on_the_package_and_the_examples(tmp_path):
    import mypy  # noqa: F401 - the [test] extra installs it; missing is a failure, not a skip

    out = run([sys.executable, "-m", "mypy", "--cache-dir", str(tmp_path / "mypy")])
    assert out.returncode == 0, out.stdout + out.stderr
    examples = sorted(str(p) for p in (ROOT / "examples").glob("*.py"))
    out = run([sys.executable, "-m", "mypy", "--strict", "--cache-dir", str(tmp_path / "mypy"), *examples])
    assert out.returncode == 0, out.stdout + out.stderr


def test_ruff_lint_and_format():
    ruff = shutil.which("ruff") or str(Path(sys.executable).with_name("ruff"))
    assert Path(ruff).exists(), "ruff not found: install the [test] extra"
    for args in (
        ["check", "--no-cache", "pamrc", "tests", "examples"],
        ["format", "--check", "--no-cache", "pamrc", "tests", "examples"],
    ):
        out = run([ruff, *args])
        assert out.returncode == 0, out.stdout + out.stderr
