"""Shared by the sweep tests: the 8-cell grid spec both the spec tests and the Ray sweeps run."""

from __future__ import annotations

import pytest

#: 2 localizers x 2 presets x 2 seeds on tiny synthetic envs (20 frames of 32 x 32): each cell well under 1 s
GRID = """
[fixed]
env = "placebench/Synthetic-v0"
env_args = { num_frames = 20, image_size = [32, 32] }
[axes]
localizer = ["random", "pixel-nn"]
"env_args.preset" = ["easy", "hard"]
seed = [0, 1]
"""


@pytest.fixture
def grid() -> str:
    """The TOML text of :data:`GRID`."""
    return GRID
