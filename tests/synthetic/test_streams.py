"""The seed-free per-frame streams equal numpy's ``default_rng([seed, traverse, frame])`` bit for bit."""

from __future__ import annotations

import numpy as np
import pytest

from placebench.synthetic.streams import frame_rng, frame_states


@pytest.mark.parametrize("seed", [0, 1, 7, 2 ** 32 - 1, 2 ** 32 + 5, 2 ** 63 - 1, 2 ** 127 + 3])
@pytest.mark.parametrize("traverse_id", [1, 2, 2 ** 33])
def test_frame_states_reproduce_default_rng(seed, traverse_id):
    states = frame_states(seed, traverse_id, 70_000)
    assert states.shape == (70_000, 4) and states.dtype == np.uint64
    for i in (0, 1, 2, 255, 65_536, 69_999):
        expected = np.random.default_rng([seed, traverse_id, i])
        got = frame_rng(states[i])
        assert np.array_equal(expected.random(3), got.random(3))
        assert np.array_equal(expected.integers(0, 2 ** 62, 5), got.integers(0, 2 ** 62, 5))


def test_frame_states_refuse_what_they_cannot_reproduce():
    with pytest.raises(ValueError):
        frame_states(-1, 1, 3)
    with pytest.raises(ValueError):
        frame_states(1, 1, 2 ** 32)
    with pytest.raises(ValueError, match="4 uint64 words"):
        frame_rng(frame_states(1, 1, 1)[0]).bit_generator.seed_seq.generate_state(8)
