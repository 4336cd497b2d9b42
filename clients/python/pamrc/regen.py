"""Regenerates ``pamrc/v1/*_pb2.py(i)`` and ``*_pb2_grpc.py`` from the repository's ``proto/``
with grpcio-tools (messages, their type stubs, and the gRPC client/server stubs).

Usage (from the repository root)::

    python -m pamrc.regen            # write the modules
    python -m pamrc.regen --check    # exit 1 if the committed modules are stale
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from pathlib import Path

PACKAGE_ROOT = Path(__file__).resolve().parent.parent
PROTO_ROOT = PACKAGE_ROOT.parent.parent / "proto"


def proto_files(root: Path = PROTO_ROOT) -> list[Path]:
    """Every ``.proto`` under ``root``, sorted."""
    return sorted(root.rglob("*.proto"))


def generate(out_dir: Path, root: Path = PROTO_ROOT) -> list[Path]:
    """Runs protoc (from grpcio-tools) on every proto under ``root`` into ``out_dir``;
    returns the files written, relative to ``out_dir``."""
    from grpc_tools import protoc  # test/dev extra, not needed to run an agent

    files = [str(p.relative_to(root)) for p in proto_files(root)]
    if not files:
        raise RuntimeError(f"no .proto files under {root}")
    args = [
        "protoc",
        f"-I{root}",
        f"--python_out={out_dir}",
        f"--pyi_out={out_dir}",
        f"--grpc_python_out={out_dir}",
        *files,
    ]
    if protoc.main(args) != 0:
        raise RuntimeError("protoc failed: " + " ".join(args))
    return generate_names(out_dir)


def stale(root: Path = PROTO_ROOT) -> list[str]:
    """Generated modules that differ from (or are missing in) the package, and committed
    generated modules that a fresh generation no longer writes (a removed ``.proto``)."""
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp)
        different = []
        for rel in generate(out, root):
            committed = PACKAGE_ROOT / rel
            if not committed.exists() or committed.read_bytes() != (out / rel).read_bytes():
                different.append(str(rel))
        fresh = {str(rel) for rel in generate_names(out)}
        for committed in generate_names(PACKAGE_ROOT):
            if str(committed) not in fresh:
                different.append(str(committed))
        return different


def generate_names(out_dir: Path) -> list[Path]:
    """Generated files under ``out_dir``/pamrc, relative to ``out_dir``."""
    pkg = out_dir / "pamrc"
    written = [*pkg.rglob("*_pb2.py"), *pkg.rglob("*_pb2.pyi"), *pkg.rglob("*_pb2_grpc.py")]
    written = [p for p in written if "__pycache__" not in p.parts]
    return sorted(p.relative_to(out_dir) for p in written)


def main(argv: list[str] | None = None) -> int:
    """Command line: regenerate, or ``--check`` only."""
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--check", action="store_true", help="only check, write nothing")
    args = parser.parse_args(argv)
    if args.check:
        bad = stale()
        for f in bad:
            print(f"stale: {f}", file=sys.stderr)
        return 1 if bad else 0
    written = generate(PACKAGE_ROOT)
    for rel in written:
        print(f"wrote {rel}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
