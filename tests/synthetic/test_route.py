"""The synthetic route: API, determinism, laziness, ground truth by construction, labels, bad input."""

from __future__ import annotations

import numpy as np
import pytest

import placebench
from placebench.datasets import synthetic
from placebench.errors import PlacebenchError, SyntheticConfigError, UnknownNameError
from placebench.synthetic.presets import PRESETS, resolve, valid_names

SMALL = {"num_frames": 40, "image_size": (32, 48)}


@pytest.fixture(scope="module")
def hard() -> placebench.EpisodeData:
    return synthetic("hard", seed=3, **SMALL)


def test_returns_episode_data_with_contract(hard: placebench.EpisodeData) -> None:
    ep = hard
    assert isinstance(ep, placebench.EpisodeData)
    assert ep.name == "synthetic-hard"
    assert ep.sequential is True and ep.frame_aligned is False
    assert len(ep.database) == 40
    assert ep.ground_truth.n_db == 40 and ep.ground_truth.n_queries == len(ep.query)
    for trav in (ep.database, ep.query):
        assert trav.has_positions and trav.timestamps is not None
        assert np.all(np.diff(trav.timestamps) > 0)
        frame = trav[0]
        assert frame.shape == (32, 48, 3) and frame.dtype == np.uint8
        labels = trav.scene_labels
        assert labels is not None and all(lab and lab <= set(ep.scene_classes) for lab in labels)
    assert ep.info["params"]["num_frames"] == 40
    assert ep.info["preset"] == "hard" and ep.info["seed"] == 3
    assert ep.tolerance == round(ep.info["params"]["radius"] / ep.info["params"]["spacing"])


@pytest.mark.parametrize("preset", sorted(PRESETS))
def test_every_preset_builds_and_renders(preset: str) -> None:
    ep = synthetic(preset, seed=0, num_frames=12, image_size=(24, 32))
    assert ep.name == f"synthetic-{preset}"
    img = ep.query[len(ep.query) - 1]
    assert img.shape == (24, 32, 3) and img.std() > 3  # a real picture, not a flat fill


def test_same_seed_is_byte_identical_other_seed_differs() -> None:
    a = synthetic("hard", seed=5, **SMALL)
    b = synthetic("hard", seed=5, **SMALL)
    c = synthetic("hard", seed=6, **SMALL)
    for i in (0, 17, 39):
        assert a.database[i].tobytes() == b.database[i].tobytes()
    for i in (0, len(a.query) // 2, len(a.query) - 1):
        assert a.query[i].tobytes() == b.query[i].tobytes()
    assert a.ground_truth == b.ground_truth
    assert a.fingerprint() == b.fingerprint()
    assert a.fingerprint() != c.fingerprint()
    assert not np.array_equal(a.database[10], c.database[10])


def test_frames_do_not_depend_on_access_order() -> None:
    a = synthetic("hard", seed=1, **SMALL)
    b = synthetic("hard", seed=1, **SMALL)
    forward = [a.query[i] for i in range(0, len(a.query), 5)]
    backward = [b.query[i] for i in reversed(range(0, len(b.query), 5))][::-1]
    assert all(np.array_equal(x, y) for x, y in zip(forward, backward))


def test_ground_truth_is_the_metric_radius_off_detours(hard: placebench.EpisodeData) -> None:
    ep = hard
    q, d = ep.query.positions, ep.database.positions
    radius = ep.info["params"]["radius"]
    detour = ep.query.metadata["detour"].to_numpy()
    dist = np.linalg.norm(q[:, None, :] - d[None, :, :], axis=2)
    for i in range(len(ep.query)):
        expected = np.flatnonzero(dist[i] <= radius) if detour[i] < 0 else np.zeros(0)
        assert np.array_equal(ep.ground_truth.positives(i), expected)


def test_huge_route_is_lazy() -> None:
    ep = synthetic("easy", seed=0, num_frames=100_000, image_size=(16, 16), detours=0)
    assert len(ep.database) == 100_000
    assert ep.database[99_999].shape == (16, 16, 3)


def test_unknown_override_lists_valid_names() -> None:
    with pytest.raises(UnknownNameError) as err:
        synthetic("hard", nonsense=1)
    assert "alias_prob" in str(err.value)
    with pytest.raises(UnknownNameError):
        synthetic("hard", query={"colour": 1})
    with pytest.raises(UnknownNameError):
        synthetic("nope")
    with pytest.raises(UnknownNameError):
        synthetic("easy", query__season="monsoon")
    assert "query__season" in valid_names()


@pytest.mark.parametrize("bad", [{"num_frames": 0}, {"image_size": (0, 4)}, {"alias_prob": 2.0},
                                 {"query__speed_min": 0.1}, {"query__speed_min": 2.0, "query__speed_max": 1.0},
                                 {"radius": 5.0, "soft_radius": 1.0}, {"scene_classes": []},
                                 {"query__jpeg_quality": 0}, {"segment_length": (30.0, 10.0)}])
def test_bad_values_raise_typed_errors(bad: dict) -> None:
    with pytest.raises(PlacebenchError):
        synthetic("hard", **bad)


def test_bad_seed() -> None:
    with pytest.raises(SyntheticConfigError):
        synthetic("hard", seed=-1)


def test_overrides_reach_the_parameters() -> None:
    p = resolve("hard", query={"season": "winter"}, database__noise_sigma=0.0, alias_prob=0.5)
    assert p["query"]["season"] == "winter" and p["database"]["noise_sigma"] == 0.0 and p["alias_prob"] == 0.5
    assert p["query"]["jpeg_quality"] == PRESETS["hard"]["query"]["jpeg_quality"]
