"""Counter-based random streams (swarm.core.rng)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from swarm.core.rng import Stream, hash_words, name_word, normal, uniform

N = 200_000
words = st.integers(0, 2**64 - 1)


GAMMA = 0x9E3779B97F4A7C15


def test_mix_is_splitmix64():
    # Reference outputs of SplitMix64 seeded with 0 (Steele, Lea & Flood 2014; the generator
    # behind java.util.SplittableRandom): next() = mix(k * GAMMA) for k = 1, 2, 3.
    # hash_words(w) = mix(GAMMA ^ w), so w = GAMMA ^ (k GAMMA mod 2**64) gives the k-th output.
    reference = [0xE220A8397B1DCDAF, 0x6E789E6AA1B965F4, 0x06C45D188009454F]
    for k, expected in enumerate(reference, start=1):
        assert int(hash_words(GAMMA ^ (k * GAMMA % 2**64))[0]) == expected


def test_golden_values_pin_every_run_s_noise():
    # A change here silently changes the noise (and the fixes) of every recorded scenario.
    assert name_word("r1") == 3512079124192222595
    assert name_word("rssi") == 17973824988160207109
    assert Stream(7, "rssi").uniform(np.arange(3)).tolist() == [0.37641231988777557, 0.988775195927613, 0.8564621441710115]
    assert Stream(7, "rssi").normal(np.arange(3), 5).tolist() == [-0.6109155178388259, 0.13641294757922715, 0.702037870280106]
    assert name_word("r1") != name_word("r2") and name_word("") != name_word("rssi")


@given(words, words, words)
def test_draws_are_pure_functions_of_the_key(a, b, c):
    assert np.array_equal(uniform(a, b, c), uniform(a, b, c))
    assert np.array_equal(normal(a, b, c), normal(a, b, c))
    assert np.array_equal(Stream(a, "x").normal(b, c), Stream(a, "x").normal(b, c))


@given(st.lists(words, min_size=0, max_size=4), st.lists(words, min_size=1, max_size=4))
def test_a_hashed_prefix_continues_the_chain(prefix, rest):
    assert np.array_equal(hash_words(*prefix, *rest), hash_words(*rest, state=hash_words(*prefix)))
    assert np.array_equal(normal(*prefix, *rest), normal(*rest, state=hash_words(*prefix)))


@given(st.lists(words, min_size=1, max_size=6), st.integers(0, 5))
def test_vectorized_draws_equal_scalar_draws(counters, at):
    at = min(at, len(counters) - 1)
    column = np.array([counters[at], counters[at] ^ 1, 12345], dtype=np.uint64)
    keys = [*counters[:at], column, *counters[at + 1 :]]
    vector = uniform(*keys)
    for i, value in enumerate(column):
        scalar = uniform(*counters[:at], int(value), *counters[at + 1 :])
        assert vector[i] == scalar[0]


def test_broadcasting_over_several_counters():
    s = Stream(3, "rssi")
    grid = s.normal(np.arange(4)[:, None], 7, np.arange(5)[None, :])
    assert grid.shape == (4, 5)
    assert grid[2, 3] == s.normal(2, 7, 3)[0]


def test_keys_order_and_stream_names_matter():
    assert uniform(1, 2)[0] != uniform(2, 1)[0]
    assert Stream(1, "rssi").uniform(5)[0] != Stream(1, "loss").uniform(5)[0]
    assert Stream(1, "rssi").uniform(5)[0] != Stream(2, "rssi").uniform(5)[0]
    assert hash_words(0)[0] != hash_words(0, 0)[0]  # the number of words matters too


def test_seed_is_taken_modulo_2_64():
    assert Stream(2**64 + 5, "x").uniform(1)[0] == Stream(5, "x").uniform(1)[0]


def test_every_counter_is_taken_modulo_2_64_scalar_or_array():
    stream = Stream(1, "x")
    for value in (-1, -(2**40), 2**64 + 3, 2**70):
        scalar = stream.uniform(value, 7)
        assert scalar[0] == stream.uniform(value % 2**64, 7)[0]
        if -(2**63) <= value < 2**63:  # as an int64 array it wraps the same way
            assert scalar[0] == stream.uniform(np.array([value]), 7)[0]


def test_uniform_is_uniform_on_the_unit_interval():
    u = Stream(1, "test").uniform(np.arange(N))
    assert u.min() >= 0.0 and u.max() < 1.0
    counts = np.bincount((u * 20).astype(int), minlength=20)
    expected = N / 20
    chi2 = np.sum((counts - expected) ** 2 / expected)
    assert chi2 < 19 + 5 * np.sqrt(2 * 19)  # chi-square, 19 dof: mean 19, sd sqrt(38)
    # Neighbouring counters are uncorrelated.
    assert abs(np.corrcoef(u[:-1], u[1:])[0, 1]) < 5 / np.sqrt(N)


def test_normal_has_zero_mean_unit_variance_and_gaussian_tails():
    n = Stream(2, "test").normal(np.arange(N), 9)
    assert np.all(np.isfinite(n))
    assert abs(n.mean()) < 5 / np.sqrt(N)
    assert abs(n.var() - 1.0) < 5 * np.sqrt(2 / N)
    # Tail mass beyond 2 sigma is 4.55 %.
    tail = np.mean(np.abs(n) > 2.0)
    assert tail == pytest.approx(0.0455, abs=5 * np.sqrt(0.0455 * 0.9545 / N))
    # Fourth moment of a standard normal is 3.
    assert abs(np.mean(n**4) - 3.0) < 5 * np.sqrt(96 / N)


def test_streams_keyed_by_different_counters_are_independent():
    s = Stream(4, "test")
    a = s.normal(np.arange(N), 0)
    b = s.normal(np.arange(N), 1)
    assert abs(np.corrcoef(a, b)[0, 1]) < 5 / np.sqrt(N)
