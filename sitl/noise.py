"""Seeded, per-stream random numbers for compiled kernels: xoshiro256** seeded through splitmix64.

Every random quantity of the simulation (sensor noise, bias walks, turbulence) draws from a generator whose
whole state is NOISE_STATE_SIZE uint64 words in an array the caller owns (one slice per vehicle and per
stream), never numba's global ``np.random`` state: that one is shared by every kernel of the process, so two
vehicles, or a sensor whose rate changed, would shift each other's sequences.

- ``noise_seed(state, seed, stream)`` derives the state from a user seed and a stream id (splitmix64 of the
  seed, mixed with splitmix64 of the stream id, expanded by splitmix64 into the four words, as recommended by
  the xoshiro authors: Blackman & Vigna, "Scrambled linear pseudorandom number generators", ACM TOMS 47, 2021).
  Same (seed, stream) -> the bit-identical sequence; another seed or stream -> an unrelated one.
- ``next_u64(state)``: xoshiro256** (period 2^256 - 1), 64 random bits.
- ``uniform(state)``: a double in [0, 1) from the top 53 bits.
- ``gauss(state)`` / ``gauss_pair(state)``: standard normal deviates by the Box-Muller transform (one or two
  per two uniforms); kernels that need several normals take them in pairs.

All integer arithmetic is on uint64 (wrapping mod 2^64); no allocation, no I/O, no clock.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

#: uint64 words of one generator's state.
NOISE_STATE_SIZE = 4

_GOLDEN = np.uint64(0x9E3779B97F4A7C15)  # splitmix64 increment (2^64 / golden ratio)
_MIX1 = np.uint64(0xBF58476D1CE4E5B9)
_MIX2 = np.uint64(0x94D049BB133111EB)
_STREAM_SALT = np.uint64(0xD1B54A32D192ED03)
_U5 = np.uint64(5)
_U7 = np.uint64(7)
_U9 = np.uint64(9)
_U11 = np.uint64(11)
_U17 = np.uint64(17)
_U27 = np.uint64(27)
_U30 = np.uint64(30)
_U31 = np.uint64(31)
_U45 = np.uint64(45)
_U64 = np.uint64(64)
_ZERO = np.uint64(0)
_ONE = np.uint64(1)
_TWO_POW_M53 = 1.0 / 9007199254740992.0  # 2^-53
_TWO_PI = 2.0 * math.pi


@njit(cache=True, inline="always")
def _rotl(x: np.uint64, k: np.uint64) -> np.uint64:
    """Rotate the 64-bit word x left by k bits (0 < k < 64)."""
    return (x << k) | (x >> (_U64 - k))


@njit(cache=True, inline="always")
def _mix64(z: np.uint64) -> np.uint64:
    """splitmix64's output function: a bijective avalanche of one 64-bit word."""
    z = (z ^ (z >> _U30)) * _MIX1
    z = (z ^ (z >> _U27)) * _MIX2
    return z ^ (z >> _U31)


@njit(cache=True)
def noise_seed(state: np.ndarray, seed: int, stream: int) -> None:
    """Fill state[0:4] (uint64) with the xoshiro256** state of stream id `stream` of user seed `seed` (ints >= 0)."""
    key = _mix64(np.uint64(seed) + _GOLDEN) ^ _mix64((np.uint64(stream) + _ONE) * _STREAM_SALT)
    z = key
    nonzero = False
    for i in range(NOISE_STATE_SIZE):
        z = z + _GOLDEN
        w = _mix64(z)
        state[i] = w
        if w != _ZERO:
            nonzero = True
    if not nonzero:  # the all-zero state is xoshiro's one fixed point (probability 2^-256)
        state[0] = _ONE


@njit(cache=True, inline="always")
def next_u64(state: np.ndarray) -> np.uint64:
    """Advance the xoshiro256** state (uint64[4]) by one step and return 64 random bits."""
    s0 = state[0]
    s1 = state[1]
    s2 = state[2]
    s3 = state[3]
    result = _rotl(s1 * _U5, _U7) * _U9
    t = s1 << _U17
    s2 ^= s0
    s3 ^= s1
    s1 ^= s2
    s0 ^= s3
    s2 ^= t
    s3 = _rotl(s3, _U45)
    state[0] = s0
    state[1] = s1
    state[2] = s2
    state[3] = s3
    return result


@njit(cache=True, inline="always")
def uniform(state: np.ndarray) -> float:
    """A uniform deviate in [0, 1) (53 random bits) from the generator state (uint64[4])."""
    return float(next_u64(state) >> _U11) * _TWO_POW_M53


@njit(cache=True, inline="always")
def gauss_pair(state: np.ndarray) -> tuple[float, float]:
    """Two independent standard normal deviates (Box-Muller) from the generator state (uint64[4])."""
    u1 = 1.0 - uniform(state)  # in (0, 1]: the logarithm stays finite
    u2 = uniform(state)
    r = math.sqrt(-2.0 * math.log(u1))
    a = _TWO_PI * u2
    return r * math.cos(a), r * math.sin(a)


@njit(cache=True, inline="always")
def gauss(state: np.ndarray) -> float:
    """One standard normal deviate (Box-Muller, the pair's second value discarded) from the state (uint64[4])."""
    u1 = 1.0 - uniform(state)
    u2 = uniform(state)
    return math.sqrt(-2.0 * math.log(u1)) * math.cos(_TWO_PI * u2)


@njit(cache=True)
def gauss_fill(state: np.ndarray, out: np.ndarray) -> None:
    """Fill the float64 array out with standard normal deviates, in pairs (the last one single if odd)."""
    n = out.shape[0]
    i = 0
    while i + 1 < n:
        a, b = gauss_pair(state)
        out[i] = a
        out[i + 1] = b
        i += 2
    if i < n:
        out[i] = gauss(state)


@njit(cache=True)
def uniform_fill(state: np.ndarray, out: np.ndarray) -> None:
    """Fill the float64 array out with uniform deviates in [0, 1)."""
    for i in range(out.shape[0]):
        out[i] = uniform(state)


def new_noise_state(seed: int, stream: int) -> np.ndarray:
    """A fresh generator state (uint64[4]) for user seed `seed` and stream id `stream` (ints in [0, 2^63))."""
    seed = _check_id(seed, "seed")
    stream = _check_id(stream, "stream")
    state = np.zeros(NOISE_STATE_SIZE, dtype=np.uint64)
    noise_seed(state, seed, stream)
    return state


def _check_id(value: int, name: str) -> int:
    """A seed or stream id as a Python int in [0, 2^63); ValueError otherwise."""
    if isinstance(value, bool) or not isinstance(value, int | np.integer):
        raise ValueError(f"{name} must be an integer, got {value!r}")
    value = int(value)
    if not 0 <= value < 2**63:
        raise ValueError(f"{name} must be in [0, 2^63), got {value}")
    return value
