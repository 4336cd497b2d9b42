"""Client-side numerics: local extrema as the Rust side counts them, and the Rust seed
derivation."""

from __future__ import annotations

import numpy as np
import pytest

from pamrc.analysis import local_extrema, window_extrema
from pamrc.seeds import experiment_run_seed, fnv1a, splitmix64, stream_seed


def test_local_extrema_hand_worked():
    mx, mn = local_extrema([0.0, 1.0, 0.0, -1.0, 0.0, 2.0, 1.0])
    assert mx.tolist() == [1.0, 2.0] and mn.tolist() == [-1.0]


def test_a_plateau_counts_once():
    # Held at the clamp for three steps: one maximum, as crates/pamrc-core/src/reservoir/metrics.rs.
    mx, mn = local_extrema([0.1, 0.5, 0.5, 0.5, 0.2, 0.2, 0.4])
    assert mx.tolist() == [0.5] and mn.tolist() == [0.2]


def test_monotone_and_short_sequences_have_no_extrema():
    for x in ([], [1.0], [1.0, 2.0], [1.0, 2.0, 3.0], [3.0, 3.0, 3.0]):
        mx, mn = local_extrema(x)
        assert mx.size == 0 and mn.size == 0


def test_window_extrema_discards_the_start_of_each_window():
    u = np.concatenate([np.r_[9.0, 0.0, 9.0, 0.0, 1.0, 0.0], np.r_[0.0, 0.0, 0.0, 0.0, 2.0, 0.0]])
    out = window_extrema(u, [100.0, 105.0], window=6, discard=3)
    assert [f for f, _ in out] == [100.0, 105.0]
    assert out[0][1].tolist() == [1.0]  # window 0 from index 3: 0, 1, 0
    assert out[1][1].tolist() == [2.0]
    with pytest.raises(ValueError, match="need"):
        window_extrema(u[:5], [100.0], window=6, discard=3)
    with pytest.raises(ValueError, match="discard"):
        window_extrema(u, [100.0], window=6, discard=6)


def test_fnv1a_and_splitmix64_reference_vectors():
    # FNV-1a 64 test vectors (Fowler/Noll/Vo reference): "" and "a".
    assert fnv1a("") == 0xCBF29CE484222325
    assert fnv1a("a") == 0xAF63DC4C8601EC8C
    # SplitMix64 (Steele, Lea, Flood 2014; Vigna's splitmix64.c) seeded with 0: the
    # first output is the finaliser of 0 + gamma.
    assert splitmix64(0) == 0xE220A8397B1DCDAF


def test_experiment_seed_is_the_stream_seed_of_the_run_name():
    s = experiment_run_seed(7, "bifurcation-closed-a")
    assert s == stream_seed(7, "run/bifurcation-closed-a")
    assert 0 <= s < 2**64 and s != experiment_run_seed(8, "bifurcation-closed-a")
