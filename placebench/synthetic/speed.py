"""Walker speed profiles: how far the camera moves per frame, relative to the database traverse.

A profile is a per-frame speed *ratio* ``r_i`` (query metres per frame / database metres per frame): the
walker holds a target ratio (drawn log-uniformly in ``[speed_min, speed_max]``) for ``hold_frames``,
then accelerates or decelerates linearly to the next over ``ramp_frames``; now and then it stops
(``r = 0``) for ``stop_frames`` (``stop_rate`` stops per 100 frames). The profile is drawn until the
walker has covered the requested distance, so a traverse's frame count follows from its profile.
"""

from __future__ import annotations

import numpy as np

from placebench.errors import SyntheticConfigError

#: the ratio range a sequence matcher is told to expect (docs/algorithms.md section 6: v_min, v_max)
RATIO_LIMITS = (0.4, 2.5)


def speed_ratios(rng: np.random.Generator, distance: float, step: float, *, speed_min: float, speed_max: float,
                 hold_frames: tuple[int, int], ramp_frames: tuple[int, int], stop_rate: float,
                 stop_frames: tuple[int, int], max_frames: int = 10_000_000) -> np.ndarray:
    """Per-frame speed ratios whose cumulative ``sum(r) * step`` first reaches ``distance``.

    Args:
        rng: the traverse's generator.
        distance: metres to cover; step: the database's metres per frame.
        speed_min, speed_max: target ratio range, within :data:`RATIO_LIMITS` (equal = constant speed).
        hold_frames, ramp_frames, stop_frames: ``(lo, hi)`` inclusive frame counts.
        stop_rate: expected stops per 100 frames (0 = never stops).

    Returns:
        float64 ratios ``r`` with ``r[0] = 0`` for the first frame (the walker starts where it stands).
    """
    lo, hi = RATIO_LIMITS
    if not (lo - 1e-9 <= speed_min <= speed_max <= hi + 1e-9):
        raise SyntheticConfigError(f"speed_min/speed_max must satisfy {lo} <= speed_min <= speed_max <= {hi}, got "
                                f"{speed_min}, {speed_max}")
    for name, (a, b) in (("hold_frames", hold_frames), ("ramp_frames", ramp_frames), ("stop_frames", stop_frames)):
        if not (0 <= a <= b):
            raise SyntheticConfigError(f"{name} must be (lo, hi) with 0 <= lo <= hi, got {(a, b)}")
    if step <= 0 or distance < 0 or stop_rate < 0:
        raise SyntheticConfigError(f"step must be > 0, distance and stop_rate >= 0; got {step}, {distance}, "
                                f"{stop_rate}")
    need = distance / step
    chunks: list[np.ndarray] = [np.zeros(1)]
    covered, frames = 0.0, 1
    log_lo, log_hi = np.log(speed_min), np.log(speed_max)
    current = float(np.exp(rng.uniform(log_lo, log_hi)))
    while covered < need - 1e-9:
        hold = int(rng.integers(hold_frames[0], hold_frames[1] + 1))
        ramp = int(rng.integers(ramp_frames[0], ramp_frames[1] + 1))
        target = float(np.exp(rng.uniform(log_lo, log_hi)))
        stop_u, stop_len = rng.random(), int(rng.integers(stop_frames[0], stop_frames[1] + 1))
        piece = [np.full(max(hold, 1), current)]
        if ramp > 0:
            piece.append(np.linspace(current, target, ramp + 2)[1:-1])
        # a stop happens with the probability of >= 1 stop in this piece's frames
        p_stop = 1.0 - np.exp(-stop_rate * (len(piece[0]) + ramp) / 100.0)
        if stop_u < p_stop and stop_len > 0:
            piece.append(np.zeros(stop_len))
        current = target
        arr = np.concatenate(piece)
        chunks.append(arr)
        covered += float(arr.sum())
        frames += arr.size
        if frames > max_frames:
            raise SyntheticConfigError(f"speed profile needs more than {max_frames} frames; raise the speed")
    r = np.concatenate(chunks)
    cum = np.cumsum(r)
    n = int(np.searchsorted(cum, need - 1e-9) + 1)
    return r[:n]
