"""Seeded, per-stream random numbers for compiled kernels: xoshiro256** seeded through splitmix64.

Every random quantity of the simulation (sensor noise, bias walks, turbulence) draws from a generator whose
whole state is NOISE_STATE_SIZE uint64 words in an array the caller owns (at an offset k, default 0, so one
array holds several streams without slicing it in the hot loop), never numba's global ``np.random`` state:
that one is shared by every kernel of the process, so two vehicles, or a sensor whose rate changed, would
shift each other's sequences.

- ``noise_seed(state, seed, stream, k=0)`` derives the state from a user seed and a stream id (splitmix64 of the
  seed, mixed with splitmix64 of the stream id, expanded by splitmix64 into the four words, as recommended by
  the xoshiro authors: Blackman & Vigna, "Scrambled linear pseudorandom number generators", ACM TOMS 47, 2021).
  Same (seed, stream) -> the bit-identical sequence; another seed or stream -> an unrelated one.
- ``next_u64(state, k=0)``: xoshiro256** (period 2^256 - 1), 64 random bits.
- ``uniform(state, k=0)``: a double in [0, 1) from the top 53 bits.
- ``gauss(state, k=0)`` / ``gauss_pair(state, k=0)``: standard normal deviates by the ziggurat method (Marsaglia &
  Tsang, "The Ziggurat Method for Generating Random Variables", J. Stat. Softw. 5(8), 2000; 256 layers as in
  NumPy's generator): one 64-bit word and a table look-up for ~99 % of the draws.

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
_U57 = np.uint64(57)
_U19 = np.uint64(19)
_ZERO = np.uint64(0)
_ONE = np.uint64(1)
_TWO_POW_M53 = 1.0 / 9007199254740992.0  # 2^-53


@njit(cache=True, inline="always")
def _mix64(z: np.uint64) -> np.uint64:
    """splitmix64's output function: a bijective avalanche of one 64-bit word."""
    z = (z ^ (z >> _U30)) * _MIX1
    z = (z ^ (z >> _U27)) * _MIX2
    return z ^ (z >> _U31)


@njit(cache=True)
def noise_seed(state: np.ndarray, seed: int, stream: int, k: int = 0) -> None:
    """Fill state[k:k+4] (uint64) with the xoshiro256** state of stream id `stream` of user seed `seed` (ints >= 0)."""
    key = _mix64(np.uint64(seed) + _GOLDEN) ^ _mix64((np.uint64(stream) + _ONE) * _STREAM_SALT)
    z = key
    nonzero = False
    for i in range(NOISE_STATE_SIZE):
        z = z + _GOLDEN
        w = _mix64(z)
        state[k + i] = w
        if w != _ZERO:
            nonzero = True
    if not nonzero:  # the all-zero state is xoshiro's one fixed point (probability 2^-256)
        state[k] = _ONE


@njit(cache=True, inline="always")
def _xoshiro(s0: np.uint64, s1: np.uint64, s2: np.uint64,
             s3: np.uint64) -> tuple[np.uint64, np.uint64, np.uint64, np.uint64, np.uint64]:
    """One xoshiro256** step on the four state words: (64 random bits, new s0, s1, s2, s3)."""
    m = s1 * _U5
    result = ((m << _U7) | (m >> _U57)) * _U9  # rotl(s1 * 5, 7) * 9
    t = s1 << _U17
    s2 ^= s0
    s3 ^= s1
    s1 ^= s2
    s0 ^= s3
    s2 ^= t
    s3 = (s3 << _U45) | (s3 >> _U19)  # rotl(s3, 45)
    return result, s0, s1, s2, s3


@njit(cache=True, inline="always")
def next_u64(state: np.ndarray, k: int = 0) -> np.uint64:
    """Advance the xoshiro256** state in state[k:k+4] (uint64) by one step and return 64 random bits."""
    r, s0, s1, s2, s3 = _xoshiro(state[k], state[k + 1], state[k + 2], state[k + 3])
    state[k] = s0
    state[k + 1] = s1
    state[k + 2] = s2
    state[k + 3] = s3
    return r


@njit(cache=True, inline="always")
def uniform(state: np.ndarray, k: int = 0) -> float:
    """A uniform deviate in [0, 1) (53 random bits) from the generator state in state[k:k+4] (uint64)."""
    return float(next_u64(state, k) >> _U11) * _TWO_POW_M53


def _ziggurat_tables(layers: int = 256, r: float = 3.6541528853610088,
                     area: float = 4.92867323399e-3) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Marsaglia & Tsang's ziggurat for exp(-x^2 / 2) with 256 layers: (k uint64, w, f) for 52-bit magnitudes.

    Layer 0 is the base strip (width area / f(r), with the tail beyond r); layers 1..255 run from the top
    (x_1 ~ 0.215) down to x_255 = r. A magnitude m (52 bits) of layer i gives x = m w[i]; it is accepted at once
    when m < k[i] (x inside the next layer up), else by f[i] + U (f[i-1] - f[i]) < exp(-x^2 / 2).
    """
    m = float(2**52)
    k = np.zeros(layers, dtype=np.uint64)
    w = np.zeros(layers)
    f = np.zeros(layers)
    dn = tn = r
    q = area / math.exp(-0.5 * dn * dn)
    k[0] = np.uint64(int(dn / q * m))
    w[0] = q / m
    w[layers - 1] = dn / m
    f[0] = 1.0
    f[layers - 1] = math.exp(-0.5 * dn * dn)
    for i in range(layers - 2, 0, -1):
        dn = math.sqrt(-2.0 * math.log(area / dn + math.exp(-0.5 * dn * dn)))
        k[i + 1] = np.uint64(int(dn / tn * m))
        tn = dn
        f[i] = math.exp(-0.5 * dn * dn)
        w[i] = dn / m
    return k, w, f


#: Ziggurat tables (constants, computed once at import; numba freezes them into the compiled code).
_ZIG_K, _ZIG_W, _ZIG_F = _ziggurat_tables()
_ZIG_R = 3.6541528853610088
_ZIG_INV_R = 1.0 / _ZIG_R
_U8 = np.uint64(8)
_U1 = np.uint64(1)
_M52 = np.uint64(0x000FFFFFFFFFFFFF)
_M8 = np.uint64(0xFF)


@njit(cache=True, inline="always")
def _gauss_slow(s0: np.uint64, s1: np.uint64, s2: np.uint64, s3: np.uint64, idx: int, x: float,
                negative: bool) -> tuple[float, np.uint64, np.uint64, np.uint64, np.uint64]:
    """The ziggurat's rare path (~1 %): the wedge test of layer idx for x, or the tail beyond r, redrawing as
    needed; on the state words as scalars."""
    while True:
        if idx == 0:  # the tail beyond r: Marsaglia's exponential rejection
            while True:
                r1, s0, s1, s2, s3 = _xoshiro(s0, s1, s2, s3)
                r2, s0, s1, s2, s3 = _xoshiro(s0, s1, s2, s3)
                xx = -_ZIG_INV_R * math.log1p(-float(r1 >> _U11) * _TWO_POW_M53)
                yy = -math.log1p(-float(r2 >> _U11) * _TWO_POW_M53)
                if yy + yy > xx * xx:
                    return (-(_ZIG_R + xx) if negative else _ZIG_R + xx), s0, s1, s2, s3
        r1, s0, s1, s2, s3 = _xoshiro(s0, s1, s2, s3)
        if (_ZIG_F[idx - 1] - _ZIG_F[idx]) * (float(r1 >> _U11) * _TWO_POW_M53) + _ZIG_F[idx] < math.exp(-0.5 * x * x):
            return x, s0, s1, s2, s3
        r, s0, s1, s2, s3 = _xoshiro(s0, s1, s2, s3)
        idx = int(r & _M8)
        r = r >> _U8
        negative = (r & _U1) != _ZERO
        rabs = (r >> _U1) & _M52
        x = float(rabs) * _ZIG_W[idx]
        if negative:
            x = -x
        if rabs < _ZIG_K[idx]:
            return x, s0, s1, s2, s3


@njit(cache=True, inline="always")
def gauss(state: np.ndarray, k: int = 0) -> float:
    """One standard normal deviate from the generator in state[k:k+4]: the ziggurat (Marsaglia & Tsang 2000).

    256 layers, 8 bits of the 64-bit word pick the layer, 1 the sign, 52 the magnitude; ~99 % of the draws
    take one word and no transcendental function; the rest go to the exact rejection tests. Inlined (a call
    here costs reference counting on the caller's arrays), so call it from few places: loop over the draws.
    """
    r, s0, s1, s2, s3 = _xoshiro(state[k], state[k + 1], state[k + 2], state[k + 3])
    idx = int(r & _M8)
    r = r >> _U8
    negative = (r & _U1) != _ZERO
    rabs = (r >> _U1) & _M52
    x = float(rabs) * _ZIG_W[idx]
    if negative:
        x = -x
    if rabs >= _ZIG_K[idx]:
        x, s0, s1, s2, s3 = _gauss_slow(s0, s1, s2, s3, idx, x, negative)
    state[k] = s0
    state[k + 1] = s1
    state[k + 2] = s2
    state[k + 3] = s3
    return x


@njit(cache=True, inline="always")
def gauss_pair(state: np.ndarray, k: int = 0) -> tuple[float, float]:
    """Two independent standard normal deviates from the generator in state[k:k+4] (uint64)."""
    a = gauss(state, k)
    b = gauss(state, k)
    return a, b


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
