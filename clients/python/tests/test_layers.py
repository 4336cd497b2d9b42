"""The package's modules in layers with one direction, read from their source: every
``import`` and ``from ... import`` (at the top, inside functions, under ``TYPE_CHECKING``:
a circle hidden in a function body or a type-only import is still a circle) must name a
module of a layer strictly below the importing module's. A module that is in no layer, an
import of a module above or beside, and a circle all fail, naming the file and line.

The layers, bottom first (``LAYERS``). Why this order:

- ``transport`` owns the channel, the stubs, unary and stream calls, deadlines, metadata
  and the error mapping; everything that calls the server goes through it, and it knows
  nothing of sessions, rigs or recordings.
- the services (``rigs``, ``readouts``, ``analysis_service``, ``admin``, then
  ``recording``, then ``queue_api`` and ``session``) call only the transport and the
  services below them, never the client;
- ``client`` is a facade that wires the services together, ``local`` starts a server and
  hands out clients, ``reservoirpy`` wraps a session as a ReservoirPy node, and the
  package's ``__init__`` re-exports names lazily.
"""

from __future__ import annotations

import ast
from pathlib import Path
from typing import Dict, List, Optional, Sequence, Set, Tuple

PACKAGE_DIR = Path(__file__).resolve().parents[1] / "pamrc"

#: Bottom first. A module may import modules of lower layers only (not of its own).
LAYERS: List[Tuple[str, Tuple[str, ...]]] = [
    ("generated protobuf modules", ("pamrc.v1",)),
    ("standalone modules", ("pamrc.errors", "pamrc.seeds", "pamrc.api", "pamrc.regen", "pamrc.rig_agent")),
    ("argument checks", ("pamrc._check",)),
    ("values", ("pamrc.models", "pamrc.signals")),
    ("protocol pieces", ("pamrc.phases", "pamrc.analysis")),
    ("session settings", ("pamrc.settings",)),
    ("streams", ("pamrc._stream",)),
    ("transport", ("pamrc.transport",)),
    ("services", ("pamrc.rigs", "pamrc.readouts", "pamrc.analysis_service", "pamrc.admin", "pamrc.bookings")),
    ("recordings", ("pamrc.recording",)),
    ("queue and sessions", ("pamrc.queue_api", "pamrc.session")),
    ("facade", ("pamrc.client",)),
    ("local server", ("pamrc.local",)),
    # ReservoirPy interop: a ReservoirPy node over a session (imported only with the extra).
    ("interop", ("pamrc.reservoirpy",)),
    ("package", ("pamrc",)),
]

#: Modules read as one node: the generated protobuf package imports itself.
GROUPS = ("pamrc.v1",)

Import = Tuple[str, str, int]  # (importing module, imported module, line)


def module_name(package_dir: Path, path: Path) -> str:
    """``pamrc.x`` of ``pamrc/x.py``, ``pamrc`` of ``pamrc/__init__.py``; a module of a
    group is its group."""
    parts = list(path.relative_to(package_dir.parent).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    name = ".".join(parts)
    for g in GROUPS:
        if name == g or name.startswith(g + "."):
            return g
    return name


def node_of(dotted: str, modules: Set[str]) -> Optional[str]:
    """The module (or group) a dotted import names: the longest known prefix."""
    for g in GROUPS:
        if dotted == g or dotted.startswith(g + "."):
            return g
    parts = dotted.split(".")
    while parts:
        name = ".".join(parts)
        if name in modules:
            return name
        parts.pop()
    return None


def imports(package_dir: Path) -> Tuple[Set[str], List[Import]]:
    """Every module of the package and every import of one of them by another."""
    root = package_dir.name
    files = sorted(package_dir.rglob("*.py"))
    modules = {module_name(package_dir, f) for f in files}
    edges: List[Import] = []
    for f in files:
        me = module_name(package_dir, f)
        is_pkg = f.name == "__init__.py"
        tree = ast.parse(f.read_text(encoding="utf-8"), filename=str(f))
        for node in ast.walk(tree):
            targets: List[str] = []
            if isinstance(node, ast.Import):
                targets = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom):
                if node.level:
                    # ``from . import x`` in pamrc/a.py is pamrc; in pamrc/__init__.py too.
                    here = me.split(".") if is_pkg else me.split(".")[:-1]
                    base = ".".join(here[: len(here) - node.level + 1] + ([node.module] if node.module else []))
                else:
                    base = node.module or ""
                # ``from pamrc import session`` imports the module pamrc.session.
                targets = [f"{base}.{a.name}" if f"{base}.{a.name}" in modules else base for a in node.names]
            for t in targets:
                if t != root and not t.startswith(root + "."):
                    continue
                target = node_of(t, modules)
                if target is not None and target != me:
                    edges.append((me, target, node.lineno))
    return modules, edges


def violations(package_dir: Path, layers: Sequence[Tuple[str, Sequence[str]]]) -> List[str]:
    """What is wrong with the package's imports against ``layers``, one line each."""
    modules, edges = imports(package_dir)
    level: Dict[str, int] = {}
    layer_name: Dict[str, str] = {}
    out: List[str] = []
    for i, (name, members) in enumerate(layers):
        for m in members:
            if m in level:
                out.append(f"{m} is in two layers ({layer_name[m]!r} and {name!r})")
            level[m] = i
            layer_name[m] = name
    for m in sorted(modules - set(level)):
        out.append(f"{m} is in no layer: add it to LAYERS in tests/test_layers.py, below every module that imports it")
    for m in sorted(set(level) - modules):
        out.append(f"{m} is in LAYERS but there is no such module")
    for a, b, line in edges:
        if a in level and b in level and level[b] >= level[a]:
            where = "beside it" if level[b] == level[a] else "above it"
            out.append(
                f"{a} (layer {layer_name[a]!r}) imports {b} (layer {layer_name[b]!r}, {where}) at line {line} of "
                f"{a.replace('.', '/')}.py: move what it needs below {a}, or pass it in"
            )
    for comp, path in circles(edges):
        out.append(f"import circle: {' -> '.join(path)} ({', '.join(comp)} import each other)")
    return out


def circles(edges: Sequence[Import]) -> List[Tuple[List[str], List[str]]]:
    """The import circles of a graph, one per strongly connected component (Tarjan): its
    modules, and the shortest closed path ``a -> b -> ... -> a`` through its first one."""
    graph: Dict[str, Set[str]] = {}
    for a, b, _ in edges:
        graph.setdefault(a, set()).add(b)
        graph.setdefault(b, set())
    index: Dict[str, int] = {}
    low: Dict[str, int] = {}
    stack: List[str] = []
    on: Set[str] = set()
    comps: List[List[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on.add(v)
        for w in sorted(graph[v]):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                comps.append(sorted(comp))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    out = []
    for comp in comps:
        # The shortest path from the component's first module back to it (breadth first).
        start, members = comp[0], set(comp)
        parent: Dict[str, str] = {}
        frontier = [start]
        while start not in parent:
            nxt = []
            for v in frontier:
                for w in sorted(graph[v] & members):
                    if w not in parent:
                        parent[w] = v
                        nxt.append(w)
            frontier = nxt
        path = [start]
        v = parent[start]
        while v != start:
            path.append(v)
            v = parent[v]
        path.append(start)
        out.append((comp, path[::-1]))
    return out


def test_every_module_imports_only_modules_below_it():
    assert violations(PACKAGE_DIR, LAYERS) == []


def test_the_client_is_a_facade_over_the_transport():
    _, edges = imports(PACKAGE_DIR)
    below_client = {b for a, b, _ in edges if a == "pamrc.client"}
    assert {"pamrc.transport", "pamrc.session", "pamrc.recording", "pamrc.queue_api", "pamrc.rigs"} <= below_client
    for child in ("pamrc.session", "pamrc.recording", "pamrc.queue_api", "pamrc.rigs"):
        uses = {b for a, b, _ in edges if a == child}
        assert "pamrc.transport" in uses and "pamrc.client" not in uses, child


def _package(tmp_path: Path, files: Dict[str, str]) -> Path:
    pkg = tmp_path / "pamrc"
    for name, text in files.items():
        path = pkg / name
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(text)
    return pkg


def test_the_check_catches_an_upward_import_a_circle_and_a_module_in_no_layer(tmp_path):
    # The shape this package had before: client, session and recording importing each
    # other, the upward imports hidden under TYPE_CHECKING and in a function body.
    pkg = _package(
        tmp_path,
        {
            "__init__.py": "",
            "transport.py": "import grpc\n",
            "recording.py": (
                "from typing import TYPE_CHECKING\nfrom pamrc.transport import X\n"
                "if TYPE_CHECKING:\n    from pamrc.client import Client\n"
            ),
            "session.py": "from pamrc.recording import Recording\n",
            "client.py": "from pamrc import transport\n\ndef f():\n    from pamrc.session import Session\n",
            "stray.py": "from .transport import X\n",
            "v1/__init__.py": "",
            "v1/a_pb2.py": "from pamrc.v1 import b_pb2\n",
            "v1/b_pb2.py": "",
        },
    )
    layers = [
        ("gen", ("pamrc.v1",)),
        ("transport", ("pamrc.transport",)),
        ("recordings", ("pamrc.recording",)),
        ("sessions", ("pamrc.session",)),
        ("facade", ("pamrc.client",)),
        ("package", ("pamrc",)),
    ]
    found = violations(pkg, layers)
    assert any(v.startswith("pamrc.recording (layer 'recordings') imports pamrc.client") for v in found), found
    assert (
        "import circle: pamrc.client -> pamrc.session -> pamrc.recording -> pamrc.client "
        "(pamrc.client, pamrc.recording, pamrc.session import each other)"
    ) in found, found
    assert any(v.startswith("pamrc.stray is in no layer") for v in found), found
    assert len(found) == 3, found  # nothing else: the generated group and the package are fine
    # The same tree in order (the type-only import removed) passes.
    (pkg / "recording.py").write_text("from pamrc.transport import X\n")
    (pkg / "stray.py").unlink()
    assert violations(pkg, layers) == []
    # A module importing one beside it (same layer) fails too.
    beside = [*layers[:2], ("sessions and recordings", ("pamrc.recording", "pamrc.session")), *layers[4:]]
    found = violations(pkg, beside)
    assert len(found) == 1 and "(layer 'sessions and recordings', beside it)" in found[0], found
