"""The sanity localizers prove the scoring: oracle is perfect, random is at chance, pixel-nn beats chance."""

from __future__ import annotations

import gymnasium
import numpy as np
import pytest

import placebench
from baselines.sanity import OracleLocalizer, PixelNNLocalizer, RandomLocalizer, pixel_descriptor, pixel_descriptors
from placebench import EpisodeData, GroundTruth, Traverse, evaluate, make_env
from placebench.errors import LocalizerArgumentError, LocalizerError, UnknownNameError
from placebench.registry import create_localizer, localizer_factory
from placebench.testing import check_localizer

SYNTH = {"num_frames": 30, "image_size": (24, 32)}


class Noise:
    """Picklable frame function: place ``places[i]`` as a fixed random pattern (+ noise for queries)."""

    def __init__(self, places, noise):
        self.places, self.noise = np.asarray(places), noise

    def __call__(self, i):
        base = np.random.default_rng(int(self.places[i])).integers(0, 256, (12, 16, 3))
        jitter = np.random.default_rng(1000 + i).integers(-self.noise, self.noise + 1, base.shape) if self.noise else 0
        return np.clip(base + jitter, 0, 255).astype(np.uint8)


def aligned_episode(n: int = 30, tolerance: int = 1) -> EpisodeData:
    db = Traverse.from_function(n, Noise(np.arange(n), 0), fingerprint_source=f"sanity-db-{n}")
    q = Traverse.from_function(n, Noise(np.arange(n), 25), fingerprint_source=f"sanity-q-{n}")
    return EpisodeData(q, db, GroundTruth.from_tolerance(n, n, tolerance), name="sanity", tolerance=tolerance,
                       frame_aligned=True)


# --- pixel descriptors ---------------------------------------------------------------------------------
def test_pixel_descriptor_is_unit_length_and_contrast_invariant():
    rng = np.random.default_rng(0)
    img = rng.integers(30, 200, (48, 64, 3)).astype(np.uint8)
    d = pixel_descriptor(img, size=(16, 32), patch=8)
    assert d.shape == (512,) and d.dtype == np.float32
    assert np.linalg.norm(d) == pytest.approx(1.0, abs=1e-5)
    brighter = np.clip(img.astype(np.float64) * 1.2 + 10, 0, 255).astype(np.uint8)
    assert float(pixel_descriptor(brighter, size=(16, 32), patch=8) @ d) > 0.99  # patch normalisation
    other = pixel_descriptor(rng.integers(0, 256, (48, 64, 3)).astype(np.uint8), size=(16, 32), patch=8)
    assert abs(float(other @ d)) < 0.3
    assert not pixel_descriptor(np.full((20, 20, 3), 7, np.uint8), size=(8, 8)).any()  # flat image -> zeros
    assert pixel_descriptor(img[..., 0], size=(8, 8), patch=4).shape == (64,)  # grey input
    assert pixel_descriptors([img, img], size=(8, 8)).shape == (2, 64)


def test_pixel_descriptor_rejects_bad_input():
    with pytest.raises(ValueError, match="H x W"):
        pixel_descriptor(np.zeros(5))
    with pytest.raises(ValueError, match="positive"):
        pixel_descriptor(np.zeros((8, 8, 3)), size=(0, 4))


# --- scoring ---------------------------------------------------------------------------------------------
def test_oracle_is_perfect_on_the_synthetic_route_under_both_protocols():
    oracle = OracleLocalizer(env="placebench/Synthetic-v0", env_kwargs=SYNTH)
    full = evaluate(oracle, "placebench/Synthetic-v0", progress=False, **SYNTH)
    s = full.summary
    assert s["precision"] == 1.0 and s["recall"] == 1.0 and s["recall_paper"] == 1.0 and s["auprc"] == 1.0
    assert s["fp"] == 0 and s["fn"] == 0
    rs = evaluate(OracleLocalizer(env="placebench/Synthetic-v0", env_kwargs={**SYNTH, "episode_length": 8}),
                  "placebench/Synthetic-v0", protocol="random-starts", episodes=3, progress=False,
                  episode_length=8, **SYNTH)
    assert rs.summary["precision"] == 1.0 and rs.summary["recall"] == 1.0 and len(rs) == 24


def test_oracle_from_episode_data_knows_scene_labels_and_unmatched_queries():
    data = aligned_episode()
    report = evaluate(OracleLocalizer(episode_data=data), make_env(data), progress=False)
    assert report.summary["auprc"] == 1.0 and report.summary["recall_at_1_with_positive"] == 1.0


def test_oracle_built_for_another_environment_refuses():
    oracle = OracleLocalizer(episode_data=aligned_episode(30))
    with pytest.raises(LocalizerError, match="database of 30"):
        evaluate(oracle, make_env(aligned_episode(20)), progress=False)
    with pytest.raises(ValueError, match="at most one"):
        OracleLocalizer(env="placebench/Synthetic-v0", episode_data=aligned_episode(20))
    with pytest.raises(LocalizerError, match="does not know the environment"):  # unbound: a made env, no id
        evaluate(OracleLocalizer(), make_env(aligned_episode(20)), progress=False)


def test_oracle_is_told_the_environment_of_the_run():
    """Issue 14: the runner binds the run's env id and kwargs (the oracle's bind_environment hook)."""
    report = evaluate(OracleLocalizer(), "placebench/Synthetic-v0", protocol="random-starts", episodes=2,
                      progress=False, episode_length=6, **SYNTH)
    assert report.summary["precision"] == 1.0 and report.summary["recall"] == 1.0 and len(report) == 12
    assert report.metadata["localizer"]["bound_environment"] is True
    assert report.metadata["localizer"]["config"]["env"] == "placebench/Synthetic-v0"
    made = gymnasium.make("placebench/Synthetic-v0", **SYNTH)  # a made env with a spec is bound too
    assert evaluate(OracleLocalizer(), made, progress=False).summary["auprc"] == 1.0
    explicit = evaluate(OracleLocalizer(episode_data=aligned_episode(20)), make_env(aligned_episode(20)),
                        progress=False)
    assert "bound_environment" not in explicit.metadata["localizer"]  # nothing to bind without an id


def test_oracle_checks_its_arguments_at_construction():
    """Issue 14 item 12: ``--arg env=[16, 16]`` gave a TypeError in build() (gymnasium.make of a list)."""
    for kwargs, match in (({"env": [16, 16]}, "env must be a registered environment id"),
                          ({"env": 3}, "env must be"),
                          ({"env_kwargs": [1, 2]}, "env_kwargs must be a mapping"),
                          ({"env_kwargs": {"": 1}}, "env_kwargs must be"),
                          ({"episode_data": "sanity"}, "episode_data must be a placebench.EpisodeData"),
                          ({"ranking_k": 0}, "ranking_k must be a positive integer"),
                          ({"ranking_k": "abc"}, "ranking_k must be")):
        with pytest.raises(LocalizerArgumentError, match=match):
            OracleLocalizer(**kwargs)
    with pytest.raises(UnknownNameError, match="placebench/Synthetic-v0"):  # lists the known ids
        OracleLocalizer(env="placebench/No-such-v0")
    with pytest.raises(LocalizerArgumentError, match="at most one"):
        OracleLocalizer(env="placebench/Synthetic-v0", episode_data=aligned_episode(20))


def test_oracle_refuses_an_environment_it_cannot_read():
    """A registered id that is not a placebench environment, or kwargs it does not take: a typed error naming
    them at build() (they were an AttributeError / TypeError)."""
    db = aligned_episode(20).database
    with pytest.raises(LocalizerArgumentError, match="CartPole-v1 is not a placebench environment"):
        OracleLocalizer(env="CartPole-v1").build(db)
    with pytest.raises(LocalizerArgumentError, match="cannot make its environment CartPole-v1 with env_kwargs"):
        OracleLocalizer(env="CartPole-v1", env_kwargs={"bogus": 1}).build(db)


def test_pixel_nn_checks_its_arguments_at_construction():
    for kwargs in ({"size": [0, 0]}, {"size": 16}, {"size": [32, 64, 3]}, {"patch": 0}, {"ranking_k": True}):
        with pytest.raises(ValueError, match="must be"):
            PixelNNLocalizer(**kwargs)


def test_random_checks_its_arguments_at_construction():
    """Issue 14 item 12: ``--arg ranking_k=0`` stopped the run with an IndexError at the first frame."""
    for kwargs, match in (({"ranking_k": 0}, "ranking_k must be a positive integer"), ({"ranking_k": 2.5}, "ranking_k"),
                          ({"seed": -1}, "seed must be an integer >= 0"), ({"seed": 1.5}, "seed"),
                          ({"abstain_rate": 1.5}, r"abstain_rate must be a number in \[0, 1\]"),
                          ({"abstain_rate": "x"}, "abstain_rate"), ({"abstain_rate": True}, "abstain_rate")):
        with pytest.raises(LocalizerArgumentError, match=match):
            RandomLocalizer(**kwargs)
    assert RandomLocalizer(seed=np.int64(3), abstain_rate=1, ranking_k=np.int64(5)).config() == {
        "seed": 3, "abstain_rate": 1.0, "ranking_k": 5}


def test_random_is_at_chance():
    data = aligned_episode(30, tolerance=1)
    chance = np.mean([len(data.ground_truth.positives(i)) for i in range(30)]) / 30  # 88 / 900
    report = evaluate(RandomLocalizer(seed=1), make_env(data), episodes=20, progress=False)
    assert len(report) == 600
    assert abs(report.summary["precision"] - chance) < 0.04  # 3.4 binomial standard deviations
    abstaining = evaluate(RandomLocalizer(seed=1, abstain_rate=1.0), make_env(data), progress=False)
    assert abstaining.summary["n_answered"] == 0


def test_pixel_nn_finds_the_places_and_its_confidence_is_the_similarity():
    data = aligned_episode(30)
    loc = PixelNNLocalizer(size=(12, 16), patch=4)
    report = evaluate(loc, make_env(data), progress=False)
    assert report.summary["precision"] == 1.0  # the query frames are the database patterns plus noise
    assert report.queries["confidence"].between(0.5, 1.0).all()
    assert report.summary["recall_at_5_with_positive"] == 1.0


def test_pixel_nn_beats_random_on_the_synthetic_route():
    pix = evaluate(PixelNNLocalizer(size=(12, 16), patch=4), "placebench/Synthetic-v0", progress=False,
                   preset="easy", **SYNTH)
    rnd = evaluate(RandomLocalizer(), "placebench/Synthetic-v0", progress=False, preset="easy", **SYNTH)
    assert pix.summary["recall_at_5_with_positive"] > rnd.summary["recall_at_5_with_positive"]


@pytest.mark.parametrize("name", ["random", "oracle", "pixel-nn"])
def test_sanity_localizers_are_registered_and_pass_check_localizer(name):
    kwargs = {"env": "placebench/Synthetic-v0", "env_kwargs": {"num_frames": 40, "image_size": (48, 64)}} \
        if name == "oracle" else {}
    loc = create_localizer(name, **kwargs)
    assert loc.name == name and localizer_factory(name) is type(loc)
    check_localizer(loc, max_frames=8)  # the default check env: a 40-frame synthetic route at 48 x 64


def test_placebench_core_does_not_import_baselines():
    import subprocess
    import sys

    code = ("import sys, placebench, placebench.evaluation, placebench.testing, placebench.registry; "
            "assert not any(m == 'baselines' or m.startswith('baselines.') for m in sys.modules); "
            "assert 'torch' not in sys.modules")
    subprocess.run([sys.executable, "-c", code], check=True)
    assert placebench.Localizer is not None
