"""The instruments' seeded noise: one small, well-known generator that C and Python share.

numpy's PCG64 stream (``default_rng``) cannot be reproduced simply in generated C, so a
sampled-data experiment draws its noise from a generator that both its paths implement
bit for bit: the generated C loop (``templates/c/experiment.c.jinja``) and the Python
reference loop (:mod:`modelgen.verify.experiment`, through :class:`NoiseStream`).

* **Bits**: xoshiro256** 1.0 (Blackman and Vigna, "Scrambled linear pseudorandom number
  generators", ACM TOMS 47(4), 2021; the public-domain reference ``xoshiro256starstar.c``),
  a 256-bit state, 64-bit outputs.
* **Seeding**: the four state words are the first four outputs of SplitMix64 (Steele, Lea
  and Flood 2014, the seeding the xoshiro authors recommend) started at the 64-bit seed.
* **Uniforms**: u = (x >> 11) 2^-53, in [0, 1) with 53 random bits (exact in a double).
* **Normals**: Marsaglia's polar method (Marsaglia and Bray 1964): v1 = 2 u1 - 1,
  v2 = 2 u2 - 1, redrawn until 0 < s = v1^2 + v2^2 < 1, then z = v1 sqrt(-2 ln(s) / s). The
  pair's second normal is discarded, so a draw depends only on the stream's position. Only
  IEEE-exact operations and one ``log`` are involved; Python's :func:`math.log` is the C
  library's ``log``, so the two paths agree bit for bit where they run on the same libm.

Deterministic per seed; seeds are reduced modulo 2^64.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

__all__ = ["MASK64", "splitmix64", "seed_state", "NoiseStream"]

#: 2^64 - 1: the generators work on unsigned 64-bit words.
MASK64 = (1 << 64) - 1
_TWO_POW_M53 = 1.0 / 9007199254740992.0  # 2^-53, exact


def splitmix64(x: int) -> tuple[int, int]:
    """One SplitMix64 step from state ``x``: (new state, output)."""
    x = (x + 0x9E3779B97F4A7C15) & MASK64
    z = x
    z = ((z ^ (z >> 30)) * 0xBF58476D1CE4E5B9) & MASK64
    z = ((z ^ (z >> 27)) * 0x94D049BB133111EB) & MASK64
    return x, z ^ (z >> 31)


def seed_state(seed: int) -> list[int]:
    """The xoshiro256** state of ``seed``: SplitMix64's first four outputs from it."""
    x, out = int(seed) & MASK64, []
    for _ in range(4):
        x, z = splitmix64(x)
        out.append(z)
    return out


def _rotl(x: int, k: int) -> int:
    return ((x << k) | (x >> (64 - k))) & MASK64


class NoiseStream:
    """A xoshiro256** stream with uniform and Gaussian draws (module docstring)."""

    def __init__(self, seed: int = 0, state: Sequence[int] | None = None) -> None:
        self.s = [int(v) & MASK64 for v in state] if state is not None else seed_state(seed)
        if len(self.s) != 4 or not any(self.s):
            raise ValueError("a xoshiro256** state is four words, not all zero")

    def next_u64(self) -> int:
        """The next 64-bit output (the reference algorithm, step by step)."""
        s = self.s
        result = (_rotl((s[1] * 5) & MASK64, 7) * 9) & MASK64
        t = (s[1] << 17) & MASK64
        s[2] ^= s[0]
        s[3] ^= s[1]
        s[1] ^= s[2]
        s[0] ^= s[3]
        s[2] ^= t
        s[3] = _rotl(s[3], 45)
        return result

    def uniform(self) -> float:
        """A double in [0, 1): the output's top 53 bits times 2^-53."""
        return (self.next_u64() >> 11) * _TWO_POW_M53

    def standard_normal(self) -> float:
        """One N(0, 1) draw by Marsaglia's polar method (the pair's second is discarded)."""
        while True:
            v1 = 2.0 * self.uniform() - 1.0
            v2 = 2.0 * self.uniform() - 1.0
            s = v1 * v1 + v2 * v2
            if 0.0 < s < 1.0:
                return v1 * math.sqrt(-2.0 * math.log(s) / s)

    def normal(self, loc: float = 0.0, scale: float = 1.0, size=None):
        """``loc + scale * z`` per draw, like :meth:`numpy.random.Generator.normal` (a float
        without ``size``, else an array of that shape filled in C order)."""
        if size is None:
            return loc + scale * self.standard_normal()
        n = int(np.prod(size))
        z = np.array([self.standard_normal() for _ in range(n)], dtype=float)
        return (loc + scale * z).reshape(size)
