"""The simulator's random stream: xoshiro256** compiled with numba.

A simulation carries its own 4-word state (an explicit array, never global state), seeded from
numpy's SeedSequence, so a run is reproducible whatever thread or process it lands on. Every
stream is spawned from one root seed by a key path (`seeds`): the GA's own stream and each
evaluation's layout and behaviour seeds.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

_U53 = 1.0 / 9007199254740992.0  # 2**-53


def seeds(root: int, *key: int) -> np.random.SeedSequence:
    """The SeedSequence of one purpose, spawned from the root seed by a key path."""
    return np.random.SeedSequence(entropy=int(root), spawn_key=tuple(int(k) for k in key))


# Purposes for seed keys, so streams for different uses never coincide.
KEY_GA = 0
KEY_LAYOUT = 1
KEY_BEHAVIOUR = 2
KEY_EVALUATE = 3


def seed_words(seq: np.random.SeedSequence) -> np.ndarray:
    """Four uint64 words of state from a SeedSequence (never all zero)."""
    words = seq.generate_state(4, dtype=np.uint64)
    if not words.any():
        words[0] = np.uint64(0x9E3779B97F4A7C15)
    return words


@njit(cache=True, inline="always")
def _rotl(x, k):
    return (x << np.uint64(k)) | (x >> np.uint64(64 - k))


@njit(cache=True)
def next_u64(s):
    result = _rotl(s[1] * np.uint64(5), 7) * np.uint64(9)
    t = s[1] << np.uint64(17)
    s[2] ^= s[0]
    s[3] ^= s[1]
    s[1] ^= s[2]
    s[0] ^= s[3]
    s[2] ^= t
    s[3] = _rotl(s[3], 45)
    return result


@njit(cache=True)
def uniform(s):
    """A double in [0, 1)."""
    # through int64: the 53-bit value fits, and signed int → double is one instruction
    return float(np.int64(next_u64(s) >> np.uint64(11))) * _U53


@njit(cache=True)
def below(s, n):
    """An integer in [0, n) (n > 0)."""
    return int(uniform(s) * n)


@njit(cache=True)
def normal(s, sigma):
    """N(0, σ) by Box–Muller; σ = 0 gives 0 exactly."""
    if sigma <= 0.0:
        return 0.0
    u1 = 1.0 - uniform(s)  # (0, 1]: log stays finite
    u2 = uniform(s)
    return sigma * math.sqrt(-2.0 * math.log(u1)) * math.cos(2.0 * math.pi * u2)


@njit(cache=True)
def normal_pair(s):
    """Two independent N(0, 1) draws by Box–Muller (both of its outputs)."""
    u1 = 1.0 - uniform(s)
    u2 = uniform(s)
    r = math.sqrt(-2.0 * math.log(u1))
    a = 2.0 * math.pi * u2
    return r * math.cos(a), r * math.sin(a)


@njit(cache=True)
def failures_before_success(s, p, log_q):
    """Geometric draw: Bernoulli(p) failures before the first success; −1 for p = 0 (never).

    One draw stands for a run of per-tick trials (same distribution); log_q = log(1 − p),
    computed once by the caller.
    """
    if p >= 1.0:
        return 0
    if p <= 0.0:
        return -1
    u = 1.0 - uniform(s)
    k = math.floor(math.log(u) / log_q)
    return int(min(k, 1e15))
