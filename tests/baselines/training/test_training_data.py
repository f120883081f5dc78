"""Training inputs: class trees, Places365 lists, tuples from positions / ground truth, and their errors."""

from __future__ import annotations

import numpy as np
import pytest
from PIL import Image

from baselines.training.data import (
    SceneData,
    TripletData,
    concat_traverses,
    image_folder,
    places365_list,
    read_categories,
    require_triplet_source,
    scenes_from_traverses,
)
from placebench import EpisodeData, GroundTruth, Traverse
from placebench.errors import DatasetNotFoundError, EmptyDatasetError, TrainingDataError


def _img(path, value):
    path.parent.mkdir(parents=True, exist_ok=True)
    Image.fromarray(np.full((8, 8, 3), value, np.uint8)).save(path)


def test_image_folder_classes_sorted_and_labels(tmp_path):
    for c, n in (("b_street", 2), ("a_forest", 3)):
        for i in range(n):
            _img(tmp_path / c / ("sub" if i == 2 else "") / f"{i}.png", 10 * i)
    (tmp_path / "empty_dir").mkdir()
    data = image_folder(tmp_path)
    assert data.classes == ("a_forest", "b_street")
    assert data.labels.tolist() == [0, 0, 0, 1, 1]
    assert data.images[0].shape == (8, 8, 3)


def test_image_folder_one_class_rejected(tmp_path):
    _img(tmp_path / "only" / "0.png", 0)
    with pytest.raises(TrainingDataError, match="single class folder"):
        image_folder(tmp_path)


def test_image_folder_missing_and_empty(tmp_path):
    with pytest.raises(DatasetNotFoundError):
        image_folder(tmp_path / "nope")
    (tmp_path / "a").mkdir()
    with pytest.raises(EmptyDatasetError):
        image_folder(tmp_path)


def test_places365_list_and_categories(tmp_path):
    _img(tmp_path / "root" / "a" / "airfield" / "1.jpg", 5)
    _img(tmp_path / "root" / "b" / "bar" / "1.jpg", 9)
    (tmp_path / "cats.txt").write_text("/a/airfield 0\n/b/bar 1\n")
    (tmp_path / "train.txt").write_text("/a/airfield/1.jpg 0\n\n/b/bar/1.jpg 1\n")
    data = places365_list(tmp_path / "train.txt", tmp_path / "root", categories=tmp_path / "cats.txt")
    # the canonical spelling (placebench.scene_names), what West Lake's labels and the localizers use
    assert data.classes == ("airfield", "bar") and data.labels.tolist() == [0, 1]
    assert read_categories(tmp_path / "cats.txt") == data.classes


@pytest.mark.parametrize("text, match", [("a.jpg\n", "expected '<path> <class index>'"),
                                         ("a.jpg x\n", "is not an integer"),
                                         ("/a/airfield/1.jpg 7\n", "outside the 2 classes")])
def test_places365_list_bad_lines_name_the_line(tmp_path, text, match):
    _img(tmp_path / "root" / "a" / "airfield" / "1.jpg", 5)
    (tmp_path / "l.txt").write_text(text)
    with pytest.raises(TrainingDataError, match=match) as err:
        places365_list(tmp_path / "l.txt", tmp_path / "root", categories=["x", "y"])
    assert "l.txt:1" in str(err.value)


def test_places365_list_wrong_root(tmp_path):
    (tmp_path / "root").mkdir()
    (tmp_path / "l.txt").write_text("/a/x.jpg 0\n/a/y.jpg 1\n")
    with pytest.raises(DatasetNotFoundError, match="not found under root"):
        places365_list(tmp_path / "l.txt", tmp_path / "root")


def _gen_traverse(n, east=None, scenes=None, name="t"):
    cols = {}
    if east is not None:
        cols = {"east": np.asarray(east, float), "north": np.zeros(n)}
    if scenes is not None:
        cols["scenes"] = scenes
    return Traverse.from_function(n, lambda i: np.full((4, 4, 3), i, np.uint8), fingerprint_source=name,
                                  name=name, **cols)


def test_scenes_from_traverses_skips_blends_and_keeps_sets():
    t = _gen_traverse(4, scenes=[{"a"}, {"a", "b"}, {"b"}, set()])
    data = scenes_from_traverses([t], ("a", "b"))
    assert data.labels.tolist() == [0, 1] and len(data.images) == 2
    assert data.images[1][0, 0, 0] == 2
    data.require_classes(2)
    with pytest.raises(TrainingDataError, match="at least 2 classes"):
        scenes_from_traverses([_gen_traverse(2, scenes=[{"a"}, {"a"}])], ("a", "b")).require_classes(2)
    with pytest.raises(TrainingDataError, match="no 'scenes'"):
        scenes_from_traverses([_gen_traverse(2)], ("a",))


def test_scene_remap_into_larger_vocabulary():
    data = SceneData(_gen_traverse(2), np.array([0, 1]), ("a", "b"))
    big = data.remap(("z", "b", "a"))
    assert big.labels.tolist() == [2, 1]
    with pytest.raises(TrainingDataError, match="not in the model"):
        data.remap(("a",))


def test_triplets_from_positions_drop_queries_without_positive():
    db = _gen_traverse(10, east=np.arange(10) * 5.0, name="db")  # 0, 5, ..., 45 m
    q = _gen_traverse(3, east=[1.0, 200.0, 44.0], name="q")
    tr = TripletData.from_positions(q, db)
    assert tr.n_queries == 2 and tr.dropped == 1
    assert tr.positives[0].tolist() == [0, 1, 2] and tr.positives[1].tolist() == [7, 8, 9]
    assert tr.non_negatives[0].tolist() == [0, 1, 2, 3, 4, 5]
    assert tr.queries[1][0, 0, 0] == 2  # the third query survived as the second


def test_triplets_need_positions_or_ground_truth():
    db, q = _gen_traverse(5, name="db"), _gen_traverse(3, name="q")
    with pytest.raises(TrainingDataError, match="has no positions"):
        TripletData.from_positions(q, db)
    gt = GroundTruth.from_lists([[], [], []], 5)
    with pytest.raises(TrainingDataError, match="no query has a positive"):
        TripletData.from_ground_truth(q, db, gt)
    ep = EpisodeData(q, db, GroundTruth.from_lists([[0], [], [4]], 5, soft=[[0, 1], [], [3, 4]]))
    tr = TripletData.from_episode(ep)
    assert tr.n_queries == 2 and tr.non_negatives[1].tolist() == [3, 4]
    with pytest.raises(TrainingDataError, match="no positions or ground truth"):
        require_triplet_source(SceneData(db, np.zeros(5, int), ("a",)))


def test_triplets_without_any_negative_rejected():
    db = _gen_traverse(3, east=[0.0, 1.0, 2.0], name="db")
    with pytest.raises(TrainingDataError, match="no query has a negative"):
        TripletData.from_positions(_gen_traverse(1, east=[0.0], name="q"), db)
    far = _gen_traverse(4, east=[0.0, 1.0, 2.0, 60.0], name="db")
    tr = TripletData.from_positions(_gen_traverse(2, east=[0.0, 59.0], name="q"), far)
    assert tr.n_queries == 2 and tr.dropped == 0


def test_concat_offsets_routes():
    a = TripletData.from_positions(_gen_traverse(1, east=[0.0], name="qa"),
                                   _gen_traverse(4, east=[0, 30, 60, 90], name="da"))
    b = TripletData.from_positions(_gen_traverse(1, east=[60.0], name="qb"),
                                   _gen_traverse(4, east=[0, 30, 60, 90], name="db"))
    both = TripletData.concat([a, b])
    assert len(both.database) == 8 and both.positives[1].tolist() == [6]
    assert both.non_negatives[0].tolist() == [0]


def test_concat_traverses_lazy_and_fingerprinted():
    a, b = _gen_traverse(2, name="a"), _gen_traverse(3, name="b")
    c = concat_traverses([a, b], [(1, 2), (0, 1)])
    assert len(c) == 2 and c[0][0, 0, 0] == 2 and c[1][0, 0, 0] == 1
    assert c.fingerprint() == concat_traverses([a, b], [(1, 2), (0, 1)]).fingerprint()
    assert c.fingerprint() != concat_traverses([a, b], [(0, 1), (1, 2)]).fingerprint()
