"""One canonical spelling of a scene class name (placebench.scene_names), used by every reader of names."""

from __future__ import annotations

import numpy as np
import pytest

from placebench.errors import MetadataError
from placebench.scene_names import SceneNameError, canonical_scene_name, canonical_scene_names


@pytest.mark.parametrize("raw, canonical", [
    ("/a/airfield", "airfield"), ("airfield", "airfield"), (" Airfield ", "airfield"), ("/airfield", "airfield"),
    ("/b/bakery/shop", "bakery/shop"), ("bakery/shop", "bakery/shop"), ("/b/bus_station/indoor", "bus_station/indoor"),
    ("Bus Station / Indoor", "bus_station/indoor"), ("bus__station", "bus_station"), ("lake/natural", "lake/natural"),
])
def test_spellings_of_one_class_are_one_name(raw, canonical):
    assert canonical_scene_name(raw) == canonical
    assert canonical_scene_name(canonical) == canonical  # idempotent


@pytest.mark.parametrize("raw, match", [("/a/airfield 0", "class index"), ("", "empty"), ("/a/", "empty"),
                                        ("lake//natural", "empty part"), (3, "must be a string")])
def test_what_is_not_a_name_is_refused(raw, match):
    with pytest.raises(SceneNameError, match=match):
        canonical_scene_name(raw)
    assert issubclass(SceneNameError, MetadataError)


def test_a_vocabulary_lists_each_class_once():
    assert canonical_scene_names(["/a/airfield", "/b/bakery/shop"]) == ("airfield", "bakery/shop")
    with pytest.raises(SceneNameError, match="same class 'airfield'"):
        canonical_scene_names(["/a/airfield", "Airfield"], where="cats.txt")


def test_traverses_episodes_and_the_env_speak_the_canonical_names():
    from placebench import EpisodeData, GroundTruth, Traverse
    from placebench.env.core import PlaceRecognitionEnv
    from placebench.evaluation import answer_to_action
    from placebench.localizer import Answer

    frames = np.zeros((2, 8, 8, 3), dtype=np.uint8)
    trav = Traverse.from_function(2, lambda i: frames[i], fingerprint_source="names", name="t",
                                  scenes=[frozenset({"/a/Airfield"}), "Lake/Natural"])
    assert trav.scene_labels == [frozenset({"airfield"}), frozenset({"lake/natural"})]
    ep = EpisodeData(trav, trav, GroundTruth.from_tolerance(2, 2, 0), scene_classes=("/a/airfield", "lake/natural"))
    assert ep.scene_classes == ("airfield", "lake/natural")
    env = PlaceRecognitionEnv(ep)
    assert env.scene_classes == ("airfield", "lake/natural")
    action = answer_to_action(Answer(0, 1.0, scenes=["/l/lake/natural", "airfield"]), n_db=2, ranking_k=5,
                              scene_classes=env.scene_classes)
    assert action["scenes"][:2].tolist() == [1, 0]


def test_west_lake_labels_and_places365_categories_read_canonically(tmp_path):
    from placebench.datasets.west_lake import read_labels, read_vocabulary

    (tmp_path / "cats.txt").write_text("/a/airfield 0\n/b/bakery/shop 1\n/l/lake/natural 2\n")
    assert read_vocabulary(tmp_path / "cats.txt") == ("airfield", "bakery/shop", "lake/natural")
    (tmp_path / "labels.csv").write_text("traverse,file,match,scenes\ndatabase,1.jpg,,/a/airfield;Bakery/Shop\n"
                                         "query,1.jpg,1.jpg,lake//natural\n")
    with pytest.raises(SceneNameError, match=r"labels.csv:3: scenes"):
        read_labels(tmp_path / "labels.csv")
