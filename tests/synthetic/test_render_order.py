"""A frame's pixels must not depend on which frames were rendered before it (random-starts episodes, the
oracle's frame table and descriptor caches all read frames out of order)."""

from __future__ import annotations

import numpy as np
import pytest

from placebench.datasets import synthetic


@pytest.mark.parametrize("preset", ["hard"])
def test_frames_do_not_depend_on_render_order(preset):
    kw = dict(preset=preset, seed=0, num_frames=120, image_size=(48, 64))
    forward, backward, jumping = synthetic(**kw), synthetic(**kw), synthetic(**kw)
    n = len(forward.query)
    ahead = [forward.query[i].copy() for i in range(n)]
    behind = [backward.query[i].copy() for i in reversed(range(n))][::-1]
    for i in range(n):
        assert np.array_equal(ahead[i], behind[i]), (preset, i)
    # the case that was found: frame 36, then frame 66 (a renderer strip that starts earlier)
    jumping.query[36]
    assert np.array_equal(jumping.query[66], ahead[66])
