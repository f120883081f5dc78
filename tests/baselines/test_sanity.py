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
    with pytest.raises(ValueError, match=r"size must be 2 integers >= 1, got tuple \(0, 4\)"):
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
                          ({"ranking_k": 0}, "oracle: ranking_k must be an integer >= 1, got int 0"),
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


@pytest.mark.parametrize(("kwargs", "needle"), [
    ({"size": [0, 0]}, "pixel-nn: size must be 2 integers >= 1, got list [0, 0]"),
    ({"size": 16}, "pixel-nn: size must be 2 integers >= 1, got int 16"),
    ({"size": [32, 64, 3]}, "pixel-nn: size must be 2 integers >= 1, got list [32, 64, 3]"),
    ({"size": [32.5, 64]}, "pixel-nn: size must be 2 integers >= 1, got list [32.5, 64]"),
    ({"size": "32x64"}, "pixel-nn: size must be 2 integers >= 1, got str '32x64'"),
    ({"patch": 0}, "pixel-nn: patch must be an integer >= 1, got int 0"),
    ({"patch": 4.5}, "pixel-nn: patch must be an integer >= 1, got float 4.5"),
    ({"ranking_k": True}, "pixel-nn: ranking_k must be an integer >= 1, got bool True"),
    ({"ranking_k": 5.0}, "pixel-nn: ranking_k must be an integer >= 1, got float 5.0"),
])
def test_pixel_nn_checks_its_arguments_at_construction(kwargs, needle):
    with pytest.raises(LocalizerArgumentError) as err:
        PixelNNLocalizer(**kwargs)
    assert str(err.value) == needle


def _database(n=4, shape=(24, 32, 3)):
    rng = np.random.default_rng(0)
    frames = rng.integers(0, 256, (n, *shape)).astype(np.uint8)
    return Traverse.from_function(n, lambda i: frames[i], fingerprint_source=f"db{shape}", name="db")


@pytest.mark.parametrize(("image", "needle"), [
    (np.zeros((24, 32, 4), np.uint8), "pixel-nn: the query image has shape (24, 32, 4) (drop the alpha channel: "
                                      "image[..., :3]); expected an H x W x 3 (RGB), H x W x 1 or H x W (grey) array"),
    (np.zeros((24, 32, 2), np.uint8), "pixel-nn: the query image has shape (24, 32, 2); expected an H x W x 3"),
    (np.zeros((24, 32, 0), np.uint8), "pixel-nn: the query image has shape (24, 32, 0); expected"),
    (np.zeros((0, 32, 3), np.uint8), "pixel-nn: the query image is empty (shape (0, 32, 3)); expected"),
    (np.zeros(5, np.uint8), "pixel-nn: the query image has shape (5,); expected"),
    (None, "pixel-nn: the query image has shape (); expected"),
    (np.full((24, 32, 3), "a"), "pixel-nn: the query image has dtype <U1; expected"),
    (np.ones((24, 32, 3), complex), "pixel-nn: the query image has dtype complex128; expected"),
    (np.ones((24, 32, 3), bool), "pixel-nn: the query image has dtype bool; expected"),
    (np.where(np.eye(24, 32)[..., None] > 0, np.nan, 1.0) * np.ones(3),
     "pixel-nn: the query image has a NaN, infinite or float32-overflowing pixel (first at row 0, column 0: "
     "[nan, nan, nan])"),
    (np.full((24, 32, 3), 1e300), "pixel-nn: the query image has a NaN, infinite or float32-overflowing pixel"),
])
def test_pixel_nn_refuses_an_unusable_query_image_by_name(image, needle):
    """These were silently averaged (RGBA, 2 channels), resampled into zeros (empty), turned into NaN
    descriptors (NaN, 1e300 overflowing float32) or bare numpy ValueErrors (strings, 1-D)."""
    from placebench.errors import LocalizerInputError

    loc = PixelNNLocalizer(size=(8, 16), patch=4)
    loc.build(_database())
    with pytest.raises(LocalizerInputError) as err:
        loc.localize({"image": image})
    assert str(err.value).startswith(needle), str(err.value)


def test_pixel_nn_accepts_any_frame_size_and_grey_frames():
    loc = PixelNNLocalizer(size=(8, 16), patch=4, ranking_k=3)
    loc.build(_database())
    for image in (np.zeros((5, 7, 3), np.uint8), np.zeros((1, 1, 3), np.uint8), np.zeros((24, 32), np.uint8),
                  np.zeros((24, 32, 1), np.uint8), np.zeros((24, 32, 3), np.float64)):
        answer = loc.localize({"image": image})
        assert len(answer.ranking) == 3


def test_pixel_nn_names_the_database_image_it_cannot_use():
    from placebench.errors import LocalizerInputError

    frames = [np.zeros((24, 32, 3), np.uint8), np.zeros((24, 32, 4), np.uint8)]
    db = Traverse.from_function(2, lambda i: frames[i], fingerprint_source="rgba-db", name="db")
    with pytest.raises(LocalizerInputError, match=r"pixel-nn: database image 1 has shape \(24, 32, 4\)"):
        PixelNNLocalizer(size=(8, 16), patch=4).build(db)


def test_a_bad_query_image_stops_a_run_in_one_line(tmp_path):
    """Through placebench.evaluate the clear error is the run's one-line stop message."""
    from placebench.errors import EvaluationInterrupted, LocalizerInputError
    from placebench.evaluation import evaluate

    class RGBA(PixelNNLocalizer):
        def localize(self, observation):
            return super().localize({"image": np.dstack([observation["image"], observation["image"][..., :1]])})

    with pytest.raises(EvaluationInterrupted, match="raised LocalizerInputError at episode 0, frame 0: pixel-nn: "
                                                    r"the query image has shape \(24, 32, 4\)") as err:
        evaluate(RGBA(size=(8, 16), patch=4), "placebench/Synthetic-v0", progress=False, num_frames=12,
                 image_size=(24, 32))
    assert isinstance(err.value.cause, LocalizerInputError)


def test_random_checks_its_arguments_at_construction():
    """Issue 14 item 12: ``--arg ranking_k=0`` stopped the run with an IndexError at the first frame."""
    for kwargs, match in (({"ranking_k": 0}, "random: ranking_k must be an integer >= 1, got int 0"),
                          ({"ranking_k": 2.5}, "ranking_k must be an integer >= 1, got float 2.5"),
                          ({"seed": -1}, "seed must be an integer >= 0"), ({"seed": 1.5}, "seed"),
                          ({"abstain_rate": 1.5}, "abstain_rate must be a finite number >= 0 and <= 1, got float 1.5"),
                          ({"abstain_rate": float("nan")}, "abstain_rate must be a finite number"),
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
