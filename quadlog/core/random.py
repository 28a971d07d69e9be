"""A fast, seeded Gaussian generator for compiled kernels.

Marsaglia and Tsang's ziggurat (128 layers) driven by xorshift64*; about ten times faster
than numba's ``np.random.normal``, which matters at one draw per sensor axis per millisecond.
The generator state is a 1-element ``uint64`` array so that kernels stay pure functions of
their inputs (same seed, same noise).
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from quadlog.core.jit import jit_inline

__all__ = ["rng_state", "std_normal", "uniform01"]


def _tables() -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    m1 = 2147483648.0
    dn = 3.442619855899
    tn = dn
    vn = 9.91256303526217e-3
    kn = np.zeros(128)
    wn = np.zeros(128)
    fn = np.zeros(128)
    q = vn / math.exp(-0.5 * dn * dn)
    kn[0] = (dn / q) * m1
    kn[1] = 0.0
    wn[0] = q / m1
    wn[127] = dn / m1
    fn[0] = 1.0
    fn[127] = math.exp(-0.5 * dn * dn)
    for i in range(126, 0, -1):
        dn = math.sqrt(-2.0 * math.log(vn / dn + math.exp(-0.5 * dn * dn)))
        kn[i + 1] = (dn / tn) * m1
        tn = dn
        fn[i] = math.exp(-0.5 * dn * dn)
        wn[i] = dn / m1
    return kn, wn, fn


_KN, _WN, _FN = _tables()


def rng_state(seed: int) -> NDArray[np.uint64]:
    """Generator state for ``seed`` (any non-negative int; mixed with splitmix64)."""
    z = (int(seed) + 0x9E3779B97F4A7C15) & 0xFFFFFFFFFFFFFFFF
    z = ((z ^ (z >> 30)) * 0xBF58476D1CE4E5B9) & 0xFFFFFFFFFFFFFFFF
    z = ((z ^ (z >> 27)) * 0x94D049BB133111EB) & 0xFFFFFFFFFFFFFFFF
    z ^= z >> 31
    return np.array([z or 1], dtype=np.uint64)


@jit_inline
def _next(state: NDArray[np.uint64]) -> np.uint64:
    x = state[0]
    x ^= x >> np.uint64(12)
    x ^= x << np.uint64(25)
    x ^= x >> np.uint64(27)
    state[0] = x
    return np.uint64(x * np.uint64(0x2545F4914F6CDD1D))


@jit_inline
def uniform01(state: NDArray[np.uint64]) -> float:
    """Uniform on the open interval (0, 1)."""
    return float(((_next(state) >> np.uint64(11)) + 0.5) * (1.0 / 9007199254740992.0))


@jit_inline
def _int32(state: NDArray[np.uint64]) -> int:
    u = np.int64(_next(state) >> np.uint64(32))
    if u >= 2147483648:
        u -= 4294967296
    return int(u)


@jit_inline
def std_normal(state: NDArray[np.uint64]) -> float:
    """One standard normal draw."""
    kn = _KN
    wn = _WN
    fn = _FN
    hz = _int32(state)
    iz = hz & 127
    if abs(hz) < kn[iz]:
        return float(hz * wn[iz])
    r = 3.442620
    while True:
        x = float(hz * wn[iz])
        if iz == 0:
            while True:
                x = -math.log(uniform01(state)) * 0.2904764
                y = -math.log(uniform01(state))
                if y + y >= x * x:
                    break
            return r + x if hz > 0 else -r - x
        if fn[iz] + uniform01(state) * (fn[iz - 1] - fn[iz]) < math.exp(-0.5 * x * x):
            return x
        hz = _int32(state)
        iz = hz & 127
        if abs(hz) < kn[iz]:
            return float(hz * wn[iz])
