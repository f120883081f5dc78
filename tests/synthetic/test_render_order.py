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


def test_strip_buffer_growth_and_compaction_do_not_change_frames():
    """The renderer keeps the visible segments' texels in a buffer that pieces are appended to and dropped
    from as the camera walks; starting it at one column forces it to grow and to compact repeatedly, and
    the frames must stay byte-identical (all texel indices are integers relative to the buffer)."""
    from placebench.synthetic.render import _Strip

    kw = dict(preset="assistive", seed=1, num_frames=80, image_size=(32, 48))
    ref, tiny = synthetic(**kw), synthetic(**kw)
    for name in ("database", "query"):
        renderer = getattr(tiny, name).frame_source.renderer
        renderer._strip = _Strip(1)
        for i in range(len(getattr(ref, name))):
            assert np.array_equal(getattr(tiny, name)[i], getattr(ref, name)[i]), (name, i)
        assert renderer._strip.cap > 1
