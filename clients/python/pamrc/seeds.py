"""Seeds of the Rust side, reproduced: so a Python protocol can reset a rig to exactly the
seed a ``pamrc experiment`` run uses, and the two give the same numbers.

``pamrc experiment NAME --seed S`` resets the rig of run ``NAME`` to
``stream_seed(S, "run/NAME")`` (``crates/pamrc-experiments/src/lib.rs``, ``Context::run_seed``), where
``stream_seed(seed, name) = splitmix64(seed ^ splitmix64(fnv1a(name)))``
(``crates/pamrc-core/src/pam/noise.rs``).
"""

from __future__ import annotations

__all__ = ["stream_seed", "experiment_run_seed", "fnv1a", "splitmix64"]

_MASK = (1 << 64) - 1


def fnv1a(name: str) -> int:
    """64-bit FNV-1a of ``name``'s UTF-8 bytes."""
    h = 0xCBF29CE484222325
    for b in name.encode("utf-8"):
        h ^= b
        h = (h * 0x00000100000001B3) & _MASK
    return h


def splitmix64(z: int) -> int:
    """SplitMix64 finaliser."""
    z = (z + 0x9E3779B97F4A7C15) & _MASK
    z = ((z ^ (z >> 30)) * 0xBF58476D1CE4E5B9) & _MASK
    z = ((z ^ (z >> 27)) * 0x94D049BB133111EB) & _MASK
    return z ^ (z >> 31)


def stream_seed(seed: int, name: str) -> int:
    """The seed of the named stream ``name`` under the master ``seed`` (Rust
    ``pamrc::pam::noise::stream_seed``)."""
    return splitmix64((int(seed) & _MASK) ^ splitmix64(fnv1a(name)))


def experiment_run_seed(seed: int, run: str) -> int:
    """The rig seed of run ``run`` of ``pamrc experiment --seed seed`` (e.g.
    ``experiment_run_seed(7, "bifurcation-closed-a")``)."""
    return stream_seed(seed, f"run/{run}")
