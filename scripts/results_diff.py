#!/usr/bin/env python3
"""Compares two `pamrc experiment all` output trees key by key, bit for bit.

    python3 scripts/results_diff.py BASE_DIR NEW_DIR [--ignore KEY ...]

Every results.json under BASE_DIR is compared with the same file under NEW_DIR: numbers by
their IEEE-754 bits (JSON floats are printed shortest-round-trip, so equal text is equal
bits), strings and lists exactly. `elapsed_s` (wall time) is always ignored; keys that exist
only in NEW (provenance added later, e.g. `params_set`, new parameter fields) are listed but
not counted as differences. PNG figures are compared byte for byte. Exit status 1 when
anything differs.
"""
import json
import struct
import sys
from pathlib import Path


def bits(x):
    return struct.pack("<d", float(x))


def walk(a, b, path, out, ignore):
    if isinstance(a, dict) and isinstance(b, dict):
        for k in a:
            if k in ignore or k == "elapsed_s":
                continue
            if k not in b:
                out["missing"].append(f"{path}/{k}")
                continue
            walk(a[k], b[k], f"{path}/{k}", out, ignore)
        for k in b:
            if k not in a:
                out["added"].append(f"{path}/{k}")
    elif isinstance(a, list) and isinstance(b, list):
        if len(a) != len(b):
            out["differ"].append(f"{path} (length {len(a)} vs {len(b)})")
            return
        for i, (x, y) in enumerate(zip(a, b)):
            walk(x, y, f"{path}[{i}]", out, ignore)
    elif isinstance(a, bool) or isinstance(b, bool) or a is None or b is None or isinstance(a, str):
        if a != b:
            out["differ"].append(f"{path}: {a!r} vs {b!r}")
    elif isinstance(a, (int, float)) and isinstance(b, (int, float)):
        if bits(a) != bits(b):
            out["differ"].append(f"{path}: {a!r} vs {b!r}")
    elif a != b:
        out["differ"].append(f"{path}: {a!r} vs {b!r}")


def main():
    args = sys.argv[1:]
    ignore = set()
    while "--ignore" in args:
        i = args.index("--ignore")
        ignore.add(args[i + 1])
        del args[i : i + 2]
    if len(args) != 2:
        sys.exit(__doc__)
    base, new = Path(args[0]), Path(args[1])
    out = {"differ": [], "missing": [], "added": []}
    files = sorted(base.rglob("results.json"))
    for f in files:
        rel = f.relative_to(base)
        g = new / rel
        if not g.exists():
            out["missing"].append(str(rel))
            continue
        walk(json.loads(f.read_text()), json.loads(g.read_text()), str(rel), out, ignore)
    pngs = sorted(base.rglob("*.png"))
    png_differ = [str(p.relative_to(base)) for p in pngs if not (new / p.relative_to(base)).exists() or (new / p.relative_to(base)).read_bytes() != p.read_bytes()]
    print(f"{len(files)} results.json, {len(pngs)} figures compared")
    for kind in ("differ", "missing"):
        for line in out[kind]:
            print(f"{kind}: {line}")
    for line in png_differ:
        print(f"figure differs: {line}")
    added = sorted({a.split("/", 1)[1] if "/" in a else a for a in out["added"]})
    if added:
        print("keys only in NEW (not counted):", ", ".join(sorted(set(a.split("/")[-1] for a in out["added"]))))
    bad = len(out["differ"]) + len(out["missing"]) + len(png_differ)
    print("identical" if bad == 0 else f"{bad} differences")
    sys.exit(1 if bad else 0)


if __name__ == "__main__":
    main()
