"""A default ``unified`` run (mu = 1.2) names the cone's best match as its candidate when it abstains, so its
PR curve is the one of a ``mu = 0`` run over the same descriptors, while its own decisions stay the paper's
operating point (what the default run reported before candidates existed)."""

from __future__ import annotations

import numpy as np
import pytest

from baselines.unified.localizer import UnifiedLocalizer
from placebench import metrics as M

SMALL = dict(weights="random", num_clusters=8, input_size=32, cluster_iterations=10, progress=False)
ENV = dict(num_frames=40, image_size=(48, 64), preset="hard")
CURVE = ("max_f1", "max_f1_paper", "auprc", "auprc_paper", "recall_at_100p", "precision_at_top",
         "extended_precision")


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    """One default (mu = 1.2) and one mu = 0 run of the same (random, 32 px) network on the synthetic route;
    the second reuses the first's cached descriptors, so both see bit-identical similarities."""
    evaluation = pytest.importorskip("placebench.evaluation")
    cache = tmp_path_factory.mktemp("unified-cache")
    out = {}
    for mu in (1.2, 0.0):
        loc = UnifiedLocalizer(cache_dir=cache, mu=mu, **SMALL)
        out[mu] = evaluation.evaluate(loc, "placebench/Synthetic-v0", progress=False, **ENV)
    return out


def test_a_default_run_has_the_curve_of_a_mu_0_run(runs) -> None:
    default, mu0 = runs[1.2], runs[0.0]
    q = default.queries
    abstained = q["answer"] == -1
    assert abstained.any() and (q["answer"] >= 0).any()  # mu = 1.2 decides both ways: the case that matters
    assert (q.loc[abstained, "candidate"] >= 0).all() and (q.loc[~abstained, "candidate"] == -1).all()
    # the guesses are the mu = 0 answers, the confidences the same ratios
    guess = np.where(q["answer"] >= 0, q["answer"], q["candidate"])
    np.testing.assert_array_equal(guess, mu0.queries["answer"].to_numpy())
    for name in CURVE:
        assert default.summary[name] == mu0.summary[name], name
    assert default.curve_complete is True and default.summary["n_no_guess"] == 0
    np.testing.assert_array_equal(default.pr_curve().precision, mu0.pr_curve().precision)


def test_the_operating_point_is_what_the_default_run_reported_before(runs) -> None:
    default, mu0 = runs[1.2], runs[0.0]
    q = default.queries
    # the old default: the same answers with no candidate (its curve stopped at mu = 1.2)
    old = M.localization_summary(answers=q["answer"].to_numpy(), confidences=q["confidence"].to_numpy(),
                                 positives=list(q["positives"]), n_db=default.n_db)
    paper_point = mu0.operating_point(1.2)  # "keep ratio > 1.2" read off the mu = 0 run
    for name in M.OPERATING_NAMES:
        assert default.summary[f"operating_{name}"] == old[name] == paper_point[name], name
        assert default.summary[name] == old[name], name  # the unprefixed names keep their meaning
    assert old["n_no_guess"] == int((q["answer"] == -1).sum()) > 0  # without candidates the curve was cut
    assert len(M.pr_curve(answers=q["answer"].to_numpy(), confidences=q["confidence"].to_numpy(),
                          positives=list(q["positives"]))) < len(default.pr_curve())


def test_saved_default_run_round_trips_with_its_candidates(runs, tmp_path) -> None:
    from placebench.report import Report

    default = runs[1.2]
    default.save(tmp_path / "run")
    again = Report.load(tmp_path / "run")
    assert again == default and again.curve_complete is True and again.lacks == {}
    header = (tmp_path / "run" / "queries.csv").read_text().splitlines()[0].split(",")
    assert "candidate" in header


@pytest.mark.slow
@pytest.mark.weights
def test_unified_imagenet_default_run_has_the_mu_0_curve(tmp_path) -> None:
    """The same with the real ``unified-imagenet`` (ImageNet MobileNetV2, 64 px, 40 frames; about 30 s)."""
    from baselines.unified_imagenet import UnifiedImageNetLocalizer, imagenet_mobilenet_v2_path
    from placebench.errors import WeightsNotFoundError
    from placebench.evaluation import evaluate

    try:
        imagenet_mobilenet_v2_path()
    except WeightsNotFoundError as exc:
        pytest.skip(f"no ImageNet MobileNetV2 weights here: {exc}")
    reports = {mu: evaluate(UnifiedImageNetLocalizer(mu=mu, input_size=64, num_clusters=8, cluster_per_image=20,
                                                     cache_dir=tmp_path, progress=False),
                            "placebench/Synthetic-v0", progress=False, **ENV) for mu in (1.2, 0.0)}
    default, mu0 = reports[1.2], reports[0.0]
    assert (default.queries["answer"] == -1).any() and default.curve_complete is True
    for name in CURVE:
        assert default.summary[name] == mu0.summary[name], name
    for name in M.OPERATING_NAMES:
        assert default.summary[f"operating_{name}"] == mu0.operating_point(1.2)[name], name
