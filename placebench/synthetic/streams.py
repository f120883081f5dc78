"""Per-frame random streams of the synthetic route that do not carry the route seed.

Frame ``i`` of traverse ``t`` draws its sensor noise from ``numpy.random.default_rng([seed, t, i])``. Building
that generator at render time needs the seed, and an object that holds the route seed lets whoever can reach
it regenerate the hidden query route (issue 13 item 9). So the generators' initial states are computed once,
when the route is built, and a frame source keeps only those states: 4 ``uint64`` words per frame.

They are not a one-way function of the seed: ``SeedSequence`` mixes its input invertibly, so a determined
reader could compute ``[seed, t, i]`` back from a row. That is why a sealed route hands each traverse its own
SHA-256 key (:func:`placebench.synthetic.route.stream_seed`) as ``seed``: what the database's states give away
is the database's key, never the route seed nor the query's key.

:func:`frame_states` is numpy's ``SeedSequence`` hash (O'Neill's ``seed_seq`` construction, the algorithm of
``numpy/random/bit_generator.pyx``) vectorised over the frame index, so 100,000 frames cost milliseconds;
:func:`frame_rng` turns one row back into the generator ``default_rng([seed, t, i])`` would give, bit for
bit (a test compares the two for small, 64-bit and 128-bit seeds).
"""

from __future__ import annotations

import numpy as np
from numpy.random.bit_generator import ISeedSequence

__all__ = ["frame_rng", "frame_states"]

_M32 = 0xFFFFFFFF
_POOL = 4
_INIT_A, _MULT_A = 0x43B0D7E5, 0x931E8875
_INIT_B, _MULT_B = 0x8B51F9DD, 0x58F38DED
_MIX_L, _MIX_R = 0xCA01F9DD, 0x4973F715


def _words(n: int) -> list[int]:
    """``SeedSequence``'s 32-bit little-endian words of a non-negative int (``0`` is one zero word)."""
    if n < 0:
        raise ValueError(f"seed words must be non-negative, got {n}")
    out = []
    while True:
        out.append(n & _M32)
        n >>= 32
        if not n:
            return out


class _HashConst:
    """The running multiplier of ``SeedSequence``'s ``hashmix`` (one scalar shared by every frame)."""

    def __init__(self) -> None:
        self.value = _INIT_A

    def mix(self, v: np.ndarray) -> np.ndarray:
        v = v ^ np.uint32(self.value)
        self.value = (self.value * _MULT_A) & _M32
        v = v * np.uint32(self.value)
        return v ^ (v >> np.uint32(16))


def _mix(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    r = np.uint32(_MIX_L) * x - np.uint32(_MIX_R) * y
    return r ^ (r >> np.uint32(16))


def frame_states(seed: int, traverse_id: int, n: int) -> np.ndarray:
    """``[n, 4]`` uint64: the PCG64 seeding words of ``default_rng([seed, traverse_id, i])`` for ``i < n``."""
    if not 0 <= n < 2 ** 32:
        raise ValueError(f"frame count must lie in [0, 2**32), got {n}")
    prefix = _words(int(seed)) + _words(int(traverse_id))
    with np.errstate(over="ignore"):
        entropy = [np.full(n, w, dtype=np.uint32) for w in prefix] + [np.arange(n, dtype=np.uint32)]
        hc = _HashConst()
        pool = [hc.mix(entropy[k]) if k < len(entropy) else hc.mix(np.zeros(n, np.uint32)) for k in range(_POOL)]
        for src in range(_POOL):
            for dst in range(_POOL):
                if src != dst:
                    pool[dst] = _mix(pool[dst], hc.mix(pool[src]))
        for src in range(_POOL, len(entropy)):
            for dst in range(_POOL):
                pool[dst] = _mix(pool[dst], hc.mix(entropy[src]))
        out32 = np.empty((n, 2 * _POOL), dtype=np.uint32)
        hb = _INIT_B
        for k in range(2 * _POOL):
            v = pool[k % _POOL] ^ np.uint32(hb)
            hb = (hb * _MULT_B) & _M32
            v = v * np.uint32(hb)
            out32[:, k] = v ^ (v >> np.uint32(16))
    lo, hi = out32[:, 0::2].astype(np.uint64), out32[:, 1::2].astype(np.uint64)
    return np.ascontiguousarray(lo | (hi << np.uint64(32)))


class _FixedState(ISeedSequence):
    """A seed sequence that hands PCG64 precomputed words (and holds nothing else)."""

    def __init__(self, words: np.ndarray) -> None:
        self._words = np.asarray(words, dtype=np.uint64)

    def generate_state(self, n_words: int, dtype: type = np.uint32) -> np.ndarray:
        if n_words != 4 or np.dtype(dtype) != np.uint64:
            raise ValueError(f"a frame state seeds PCG64 only (4 uint64 words), asked for {n_words} {dtype}")
        return self._words.copy()


def frame_rng(state: np.ndarray) -> np.random.Generator:
    """The generator one row of :func:`frame_states` stands for."""
    return np.random.Generator(np.random.PCG64(_FixedState(state)))
