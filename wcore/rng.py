"""The job's random number generator: numpy's SFC64, stepped inside the kernel.

Every random choice of a job comes from one SFC64 generator seeded by the job's
seed (SPEC 3, last paragraph).  The generator is numpy's ``np.random.SFC64(seed)``;
its state is four 64-bit words ``(a, b, c, counter)`` (``bitgen.state['state']['state']``),
and one step is Chris Doty-Humphrey's SFC64::

    out     = a + b + counter;  counter += 1
    a       = b ^ (b >> 11)
    b       = c + (c << 3)
    c       = rotl(c, 24) + out          (all arithmetic mod 2**64)

which reproduces numpy's ``random_raw()`` bit for bit.  Two mappings turn raw
words into the draws a job needs:

- ``uniform``: ``(u64 >> 11) * 2**-53``, a double in ``[0, 1)`` on a grid of 2**-53;
- ``below(n)``: an integer in ``[0, n)`` by Lemire's multiply-shift with rejection
  on 32-bit words ("Fast random integer generation in an interval", 2019): take
  ``x = u64 >> 32``; ``m = x * n``; if the low 32 bits of ``m`` are below
  ``t = 2**32 mod n``, the draw is rejected and a new word taken; the result is
  ``m >> 32``.  It is exactly uniform for ``1 <= n < 2**32`` and costs one word
  almost always.

Two implementations of the same stream:

- :class:`Rng`, plain Python over numpy's own ``random_raw()``, for the readable
  reference engine;
- :func:`next_u64`, :func:`uniform`, :func:`below` on a ``uint64[4]`` state array
  (:func:`initial_state`), compiled with numba and inlined into the fast kernel.

Tests check that both give the same stream as numpy.
"""

from __future__ import annotations

import numba
import numpy as np

_MASK32 = (1 << 32) - 1
_TWO_POW_M53 = 2.0**-53

_U11 = np.uint64(11)
_U3 = np.uint64(3)
_U24 = np.uint64(24)
_U40 = np.uint64(40)
_U32 = np.uint64(32)
_U1 = np.uint64(1)
_UMASK32 = np.uint64(_MASK32)
_UTWO32 = np.uint64(1 << 32)


def initial_state(seed: int) -> np.ndarray:
    """The 4-word SFC64 state numpy derives from ``seed`` (a fresh ``uint64[4]`` array): that of
    ``np.random.SFC64(seed)``, computed as numpy does (:func:`_seeded`) in a tenth of its time."""
    if isinstance(seed, bool) or not isinstance(seed, int) or not 0 <= seed < 2**64:
        raise ValueError(f"a seed is an integer in [0, 2**64), got {seed!r}")
    return _seeded(np.uint64(seed))


# numpy's SeedSequence (numpy/random/bit_generator.pyx): its hash constants, 32-bit words.
_INIT_A, _MULT_A, _INIT_B, _MULT_B = 0x43B0D7E5, 0x931E8875, 0x8B51F9DD, 0x58F38DED
_MIX_MULT_L, _MIX_MULT_R = 0xCA01F9DD, 0x4973F715
_POOL_SIZE = 4


@numba.njit(cache=True)
def _seeded(seed):
    """``np.random.SFC64(seed)``'s state for a seed below 2**64: ``SeedSequence(seed)`` mixes the
    seed's 32-bit words (lowest first; one word for a seed below 2**32) into a pool of four, draws
    six words from it (``generate_state(3, uint64)``), and SFC64 takes them as a, b, c with the
    counter at 1 and steps 12 times.  Arithmetic on 32-bit words is done in uint64 and masked."""
    mask = np.uint64(0xFFFFFFFF)
    words = np.empty(2, dtype=np.uint64)
    words[0] = seed & mask
    words[1] = seed >> np.uint64(32)
    n_words = 2 if words[1] != 0 else 1
    hash_const = np.uint64(_INIT_A)

    def hashmix(value, hash_const):
        value = value ^ hash_const
        hash_const = (hash_const * np.uint64(_MULT_A)) & mask
        value = (value * hash_const) & mask
        return value ^ (value >> np.uint64(16)), hash_const

    def mix(x, y):
        result = (np.uint64(_MIX_MULT_L) * x - np.uint64(_MIX_MULT_R) * y) & mask
        return result ^ (result >> np.uint64(16))

    pool = np.empty(_POOL_SIZE, dtype=np.uint64)
    for i in range(_POOL_SIZE):
        pool[i], hash_const = hashmix(words[i] if i < n_words else np.uint64(0), hash_const)
    for i_src in range(_POOL_SIZE):
        for i_dst in range(_POOL_SIZE):
            if i_src != i_dst:
                hashed, hash_const = hashmix(pool[i_src], hash_const)
                pool[i_dst] = mix(pool[i_dst], hashed)
    state = np.empty(4, dtype=np.uint64)
    hash_const = np.uint64(_INIT_B)
    for k in range(6):  # generate_state: words from the pool in turn, little-endian pairs
        value = pool[k % _POOL_SIZE] ^ hash_const
        hash_const = (hash_const * np.uint64(_MULT_B)) & mask
        value = (value * hash_const) & mask
        value ^= value >> np.uint64(16)
        if k % 2 == 0:
            state[k // 2] = value
        else:
            state[k // 2] |= value << np.uint64(32)
    state[3] = np.uint64(1)
    for _ in range(12):
        next_u64(state)
    return state


class Rng:
    """The job's generator for plain-Python code: numpy SFC64 plus the mappings above."""

    def __init__(self, seed: int):
        self._bitgen = np.random.SFC64(seed)
        self._raw = self._bitgen.random_raw

    def next_u64(self) -> int:
        """The next raw 64-bit word."""
        return self._raw()

    def uniform(self) -> float:
        """A double in [0, 1): ``(u64 >> 11) * 2**-53``."""
        return (self._raw() >> 11) * _TWO_POW_M53

    def below(self, n: int) -> int:
        """An integer uniform in [0, n), 1 <= n < 2**32 (Lemire, 32-bit words)."""
        m = (self._raw() >> 32) * n
        if (m & _MASK32) < n:
            t = ((1 << 32) - n) % n
            while (m & _MASK32) < t:
                m = (self._raw() >> 32) * n
        return m >> 32

    def state(self) -> np.ndarray:
        """The current 4-word state (a copy), as the kernel functions take it."""
        return self._bitgen.state["state"]["state"].astype(np.uint64).copy()


@numba.njit(inline="always", cache=True)
def next_u64(state):
    """Step the SFC64 ``state`` (uint64[4], modified in place); return the raw word."""
    a = state[0]
    b = state[1]
    c = state[2]
    counter = state[3]
    out = a + b + counter
    state[3] = counter + _U1
    state[0] = b ^ (b >> _U11)
    state[1] = c + (c << _U3)
    state[2] = ((c << _U24) | (c >> _U40)) + out
    return out


@numba.njit(inline="always", cache=True)
def uniform(state):
    """A double in [0, 1): ``(u64 >> 11) * 2**-53``."""
    return np.float64(next_u64(state) >> _U11) * _TWO_POW_M53


@numba.njit(inline="always", cache=True)
def below(state, n):
    """An integer uniform in [0, n), 1 <= n < 2**32 (Lemire, 32-bit words), as int64."""
    un = np.uint64(n)
    m = (next_u64(state) >> _U32) * un
    if (m & _UMASK32) < un:
        t = (_UTWO32 - un) % un
        while (m & _UMASK32) < t:
            m = (next_u64(state) >> _U32) * un
    return np.int64(m >> _U32)
