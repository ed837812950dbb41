"""The job's RNG: numpy's SFC64 stream, reproduced by the kernel's inlined step."""

import numpy as np
import pytest

from wcore.rng import Rng, below, initial_state, next_u64, uniform


@pytest.mark.parametrize("seed", [0, 1, 3, 2**40 + 7, 2**63 - 1])
def test_kernel_stream_equals_numpy_random_raw(seed):
    expected = np.random.SFC64(seed).random_raw(1000)
    state = initial_state(seed)
    assert [int(next_u64(state)) for _ in range(1000)] == [int(v) for v in expected]


def test_the_compiled_seeding_gives_numpys_state_for_every_seed():
    rng = np.random.default_rng(8)
    seeds = [0, 1, 2**31, 2**32 - 1, 2**32, 2**32 + 1, 2**63 - 1, 2**64 - 1]
    seeds += [int(v) >> int(k) for v, k in zip(rng.integers(0, 2**63, 2000), rng.integers(0, 63, 2000))]
    for seed in seeds:
        assert initial_state(seed).tolist() == np.random.SFC64(seed).state["state"]["state"].tolist(), seed
    for bad in (-1, 2**64, 1.0, True):
        with pytest.raises(ValueError):
            initial_state(bad)


def test_python_rng_equals_kernel_functions():
    rng, state = Rng(11), initial_state(11)
    for n in (1, 2, 9, 10, 225, 65025, 2**31 + 1):
        for _ in range(200):
            assert rng.below(n) == below(state, n)
            assert rng.uniform() == uniform(state)
    assert (rng.state() == state).all()


def test_uniform_is_the_top_53_bits():
    raw = int(np.random.SFC64(5).random_raw())
    assert Rng(5).uniform() == (raw >> 11) * 2.0**-53


def test_below_in_range_and_deterministic():
    rng = Rng(2)
    values = [rng.below(7) for _ in range(7000)]
    assert set(values) == set(range(7))
    rng2 = Rng(2)
    assert values == [rng2.below(7) for _ in range(7000)]


def test_below_is_lemire_multiply_shift():
    raw = int(np.random.SFC64(8).random_raw())
    assert Rng(8).below(9) == ((raw >> 32) * 9) >> 32  # no rejection for this word


def test_below_rejects_biased_words():
    """A word whose low product bits fall under 2**32 mod n is thrown away."""
    n = 2**31 + 1  # 2**32 mod n = 2**31 - 1: about half the words are rejected
    raws = [int(v) for v in np.random.SFC64(4).random_raw(200)]
    expected, k = [], 0
    while len(expected) < 20:
        m = (raws[k] >> 32) * n
        k += 1
        if (m & 0xFFFFFFFF) >= (2**32 - n) % n:
            expected.append(m >> 32)
    rng = Rng(4)
    assert [rng.below(n) for _ in range(20)] == expected
