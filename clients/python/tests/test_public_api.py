"""The package's public surface: every exported name resolves and is documented, the type
marker ships, and importing the rig agent does not load the gRPC client."""

from __future__ import annotations

import inspect
import subprocess
import sys
from pathlib import Path

import pamrc


def test_all_is_the_lazy_export_table():
    assert pamrc.__all__ == sorted(pamrc._EXPORTS)


def test_every_export_resolves_and_has_a_docstring():
    for name in pamrc.__all__:
        obj = getattr(pamrc, name)
        if inspect.isclass(obj) or inspect.isfunction(obj):
            assert inspect.getdoc(obj), f"pamrc.{name} has no docstring"


def test_every_public_method_of_the_exported_classes_is_documented():
    missing = []
    for name in pamrc.__all__:
        cls = getattr(pamrc, name)
        if not inspect.isclass(cls) or not cls.__module__.startswith("pamrc"):
            continue
        for attr, value in vars(cls).items():
            if attr.startswith("_"):
                continue
            fn = value.__func__ if isinstance(value, (classmethod, staticmethod)) else value
            if isinstance(fn, property):
                fn = fn.fget
            if callable(fn) and not inspect.getdoc(fn):
                missing.append(f"{name}.{attr}")
    assert missing == []


def test_py_typed_marker_ships():
    assert (Path(pamrc.__file__).parent / "py.typed").is_file()


def test_importing_the_rig_agent_does_not_load_grpc():
    code = "import sys, pamrc.rig_agent; print('grpc' in sys.modules, 'numpy' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60, check=True)
    assert out.stdout.split() == ["False", "False"], out.stdout


def test_unknown_attribute_is_an_attribute_error():
    try:
        pamrc.NoSuchThing  # noqa: B018
    except AttributeError as e:
        assert "NoSuchThing" in str(e)
    else:
        raise AssertionError("no AttributeError")
