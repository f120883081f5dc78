"""`placebench data preview synthetic`: the contact sheet CLI."""

from __future__ import annotations

import argparse

import pytest
from PIL import Image

from placebench.cli import data_preview
from placebench.errors import PlacebenchError


def _parse(argv: list[str]) -> argparse.Namespace:
    parser = argparse.ArgumentParser()
    sub = parser.add_subparsers(dest="cmd")
    data_preview.add_parser(sub)
    return parser.parse_args(["preview", *argv])


def test_preview_writes_a_png(tmp_path) -> None:
    out = tmp_path / "sheet" / "grid.png"
    args = _parse(["synthetic", "--preset", "hard", "--num-frames", "30", "--image-size", "24", "32",
                   "--pairs", "4", "--set", "detours=1", "--out", str(out)])
    assert args.func(args) == 0
    with Image.open(out) as im:
        assert im.size[0] > 300 and im.size[1] > 200
    assert not [p for p in out.parent.iterdir() if p.name.startswith(".")]  # no temp file left behind


def test_choose_pairs_includes_a_detour_frame() -> None:
    from placebench.datasets import synthetic

    ep = synthetic("hard", seed=0, num_frames=60, image_size=(16, 16), detours=1, detour_min_gap=10.0)
    pairs = data_preview.choose_pairs(ep, 6)
    assert any(not has for _, _, has in pairs)
    for q, d, has in pairs:
        assert (d in set(ep.ground_truth.positives(q).tolist())) == has


def test_bad_override_and_pairs() -> None:
    with pytest.raises(PlacebenchError):
        data_preview.parse_overrides(["novalue"])
    assert data_preview.parse_overrides(["a=1", "b=winter", "c=[1, 2]"]) == {"a": 1, "b": "winter", "c": (1, 2)}
    args = _parse(["synthetic", "--pairs", "0", "--out", "x.png"])
    with pytest.raises(PlacebenchError):
        args.func(args)
