"""A plain scatter plot as PNG with numpy and zlib only: the examples' fallback when
matplotlib is not installed (``pip install './clients/python[examples]'`` for real
figures). Points in blue, a frame, and a light grid at the data's round numbers; no text.
"""

from __future__ import annotations

import struct
import zlib
from pathlib import Path
from typing import Any

import numpy as np


def _chunk(kind: bytes, data: bytes) -> bytes:
    return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data) & 0xFFFFFFFF)


def write_png(path: Path, rgb: np.ndarray[Any, Any]) -> None:
    """Writes an H x W x 3 uint8 image."""
    h, w, _ = rgb.shape
    raw = b"".join(b"\x00" + rgb[y].tobytes() for y in range(h))
    png = b"\x89PNG\r\n\x1a\n" + _chunk(b"IHDR", struct.pack(">IIBBBBB", w, h, 8, 2, 0, 0, 0))
    png += _chunk(b"IDAT", zlib.compress(raw, 9)) + _chunk(b"IEND", b"")
    Path(path).write_bytes(png)


def _ticks(lo: float, hi: float) -> np.ndarray[Any, Any]:
    span = hi - lo if hi > lo else 1.0
    step = 10 ** np.floor(np.log10(span / 5))
    for m in (1, 2, 5, 10):
        if span / (step * m) <= 8:
            step *= m
            break
    return np.arange(np.ceil(lo / step) * step, hi + 1e-12, step)


def scatter_png(
    path: Path, x: np.ndarray[Any, Any], y: np.ndarray[Any, Any], size: tuple[int, int] = (900, 520)
) -> None:
    """Scatter of ``(x, y)`` to ``path``."""
    w, h = size
    margin = 40
    img = np.full((h, w, 3), 255, dtype=np.uint8)
    x = np.asarray(x, dtype=float)
    y = np.asarray(y, dtype=float)
    ok = np.isfinite(x) & np.isfinite(y)
    x, y = x[ok], y[ok]
    x0, x1 = (x.min(), x.max()) if x.size else (0.0, 1.0)
    y0, y1 = (y.min(), y.max()) if y.size else (0.0, 1.0)
    if x1 == x0:
        x0, x1 = x0 - 1, x1 + 1
    if y1 == y0:
        y0, y1 = y0 - 1, y1 + 1
    pad_x, pad_y = 0.03 * (x1 - x0), 0.05 * (y1 - y0)
    x0, x1, y0, y1 = x0 - pad_x, x1 + pad_x, y0 - pad_y, y1 + pad_y

    def px(v: np.ndarray[Any, Any]) -> np.ndarray[Any, Any]:
        out: np.ndarray[Any, Any] = (margin + (v - x0) / (x1 - x0) * (w - 2 * margin)).round().astype(int)
        return out

    def py(v: np.ndarray[Any, Any]) -> np.ndarray[Any, Any]:
        out: np.ndarray[Any, Any] = (h - margin - (v - y0) / (y1 - y0) * (h - 2 * margin)).round().astype(int)
        return out

    for t in _ticks(x0, x1):
        img[margin : h - margin, int(px(np.array([t]))[0])] = 225
    for t in _ticks(y0, y1):
        img[int(py(np.array([t]))[0]), margin : w - margin] = 225
    img[margin, margin : w - margin + 1] = 0
    img[h - margin, margin : w - margin + 1] = 0
    img[margin : h - margin + 1, margin] = 0
    img[margin : h - margin + 1, w - margin] = 0
    cx, cy = px(x), py(y)
    for dx in (-1, 0, 1):
        for dy in (-1, 0, 1):
            xx = np.clip(cx + dx, 0, w - 1)
            yy = np.clip(cy + dy, 0, h - 1)
            img[yy, xx] = (31, 119, 180)
    write_png(path, img)
