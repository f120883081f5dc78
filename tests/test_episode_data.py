"""EpisodeData: consistency checks between traverses, ground truth and scene vocabulary; fingerprints."""

from __future__ import annotations

import numpy as np
import pytest

from placebench.episode_data import EpisodeData
from placebench.errors import GroundTruthError, MetadataError
from placebench.ground_truth import GroundTruth
from placebench.traverse import Traverse


def _trav(n: int, name: str, seed: str = "s", **columns) -> Traverse:
    return Traverse.from_function(n, lambda i: np.full((4, 4, 3), i, np.uint8), fingerprint_source=f"{name}{seed}",
                                  name=name, **columns)


def test_valid_episode():
    q, db = _trav(5, "q"), _trav(7, "db")
    gt = GroundTruth.from_tolerance(5, 7, 1, mapping=[0, 2, -1, 6, 3])
    ep = EpisodeData(q, db, gt, name="toy", scene_classes=["park", "lake"], tolerance=1)
    assert ep.scene_classes == ("park", "lake") and ep.sequential and not ep.frame_aligned
    assert ep.ground_truth.positives(2).size == 0 and ep.ground_truth.positives(3).tolist() == [5, 6]
    assert len(ep.query) == 5 and ep.database[6].shape == (4, 4, 3)
    assert "toy" in repr(ep) and "tolerance=1" in repr(ep)


def test_ground_truth_length_must_match_queries():
    with pytest.raises(GroundTruthError, match="covers 4 queries but the query traverse has 5 images"):
        EpisodeData(_trav(5, "q"), _trav(7, "db"), GroundTruth.from_tolerance(4, 7, 1, mapping=[0, 1, 2, 3]))
    with pytest.raises(GroundTruthError, match="database of 6 images but the database traverse has 7"):
        EpisodeData(_trav(5, "q"), _trav(7, "db"), GroundTruth.from_tolerance(5, 6, 1, mapping=[0, 1, 2, 3, 4]))


def test_scene_labels_must_be_in_vocabulary():
    db = _trav(2, "db", scenes=[{"park"}, {"lake", "volcano"}])
    with pytest.raises(MetadataError, match=r"image 1 of traverse 'db' has scene label\(s\) \['volcano'\]"):
        EpisodeData(_trav(2, "q"), db, GroundTruth.from_tolerance(2, 2, 0), scene_classes=("park", "lake"))
    # without a vocabulary nothing is checked
    EpisodeData(_trav(2, "q"), db, GroundTruth.from_tolerance(2, 2, 0))


def test_fingerprint_depends_on_data_and_ground_truth():
    def ep(seed="s", tol=1):
        return EpisodeData(_trav(4, "q", seed), _trav(4, "db"), GroundTruth.from_tolerance(4, 4, tol))

    assert ep().fingerprint() == ep().fingerprint()
    assert ep().fingerprint() != ep(seed="t").fingerprint()
    assert ep().fingerprint() != ep(tol=2).fingerprint()
