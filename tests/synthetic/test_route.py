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
    assert len(a.query) == len(b.query)
    for ta, tb in ((a.database, b.database), (a.query, b.query)):
        assert all(ta[i].tobytes() == tb[i].tobytes() for i in range(len(ta)))  # every frame, byte for byte
        assert ta.metadata.equals(tb.metadata)
    assert a.ground_truth == b.ground_truth
    assert a.ground_truth.n_queries == b.ground_truth.n_queries  # (GroundTruth == zips the query lists)
    pa, pb = a.ground_truth.all_positives(), b.ground_truth.all_positives()
    assert all(np.array_equal(x, y) for x, y in zip(pa, pb, strict=True))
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


# the Places365 category names the route uses, spelled as in categories_places365.txt (without "/x/")
PLACES365_NAMES = {"alley", "arcade", "forest_path", "lake/natural", "park", "parking_lot", "plaza", "street"}


def test_another_seed_is_another_route() -> None:
    a = synthetic("hard", seed=5, **SMALL)
    c = synthetic("hard", seed=6, **SMALL)
    assert a.info["segments"] != c.info["segments"]
    assert a.ground_truth != c.ground_truth
    assert not np.allclose(a.database.positions, c.database.positions)


def test_speed_profile_has_ratios_stops_and_accelerations() -> None:
    from placebench.synthetic.speed import RATIO_LIMITS, speed_ratios

    rng = np.random.default_rng(0)
    r = speed_ratios(rng, 3000.0, 1.5, speed_min=0.4, speed_max=2.5, hold_frames=(15, 40), ramp_frames=(3, 10),
                     stop_rate=1.0, stop_frames=(3, 8))
    assert r[0] == 0 and np.cumsum(r)[-1] * 1.5 >= 3000.0 > np.cumsum(r)[-2] * 1.5
    moving = r[1:][r[1:] > 0]
    assert RATIO_LIMITS[0] - 1e-9 <= moving.min() and moving.max() <= RATIO_LIMITS[1] + 1e-9
    assert moving.max() / moving.min() > 3  # the range is used, not a constant speed
    stops = np.flatnonzero(np.diff((r[1:] == 0).astype(int)) == 1)
    assert stops.size >= 3  # the walker stops now and then
    steps = np.abs(np.diff(moving))
    assert np.sum((steps > 1e-6) & (steps < 0.2)) >= 10  # gradual accelerations (ramps), not only jumps
    # the hard preset's query: every moving frame within the preset's range, some stops
    ep = synthetic("hard", seed=2, num_frames=1000, image_size=(8, 8))  # frames are not rendered here
    q = ep.query.metadata["speed_ratio"].to_numpy()[1:]
    lo, hi = ep.info["params"]["query"]["speed_min"], ep.info["params"]["query"]["speed_max"]
    assert np.all((q == 0) | ((q >= lo - 1e-9) & (q <= hi + 1e-9)))
    assert np.any(q == 0)
    assert np.all(ep.database.metadata["speed_ratio"].to_numpy()[1:] == 1.0)  # constant-speed database


def test_detours_have_empty_ground_truth_and_leave_the_route() -> None:
    ep = synthetic("hard", seed=0, num_frames=150, image_size=(16, 16), detours=2, detour_min_gap=20.0)
    detour = ep.query.metadata["detour"].to_numpy()
    assert set(np.unique(detour[detour >= 0]).tolist()) == {0, 1}
    has = ep.ground_truth.has_positive()
    assert not has[detour >= 0].any() and has[detour < 0].mean() > 0.95
    assert ep.info["detour_frames"] == int(np.sum(detour >= 0))
    # the far end of a detour is far from every database frame (a place the database never saw)
    d = np.linalg.norm(ep.query.positions[detour >= 0][:, None] - ep.database.positions[None], axis=2).min(axis=1)
    assert d.max() > 10.0
    assert np.isnan(ep.query.metadata["route_s"].to_numpy()[detour >= 0]).all()


def test_scene_labels_blend_at_segment_boundaries_in_places365_vocabulary() -> None:
    ep = synthetic("hard", seed=1, num_frames=150, image_size=(16, 16))
    assert set(ep.scene_classes) <= PLACES365_NAMES
    for trav in (ep.database, ep.query):
        labels = trav.scene_labels
        assert all(lab and lab <= set(ep.scene_classes) for lab in labels)
        multi = [i for i, lab in enumerate(labels) if len(lab) > 1]
        assert multi, "frames near a segment boundary carry both classes"
    # blending comes from the classes within blend_distance ahead: none ahead, one label per frame
    sharp = synthetic("hard", seed=1, num_frames=150, image_size=(16, 16), blend_distance=0.0)
    assert all(len(lab) == 1 for lab in sharp.database.scene_labels)
    assert all(a <= b for a, b in zip(sharp.database.scene_labels, ep.database.scene_labels))
