"""`placebench.datasets.load` on generated copies of Gardens Point, West Lake and Pittsburgh."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

import placebench.datasets as ds
from placebench.datasets import pittsburgh
from placebench.datasets.manifest import MANIFEST_PATH_ENV, get_manifest, manifest_path
from placebench.datasets.netvlad_mat import write_dbstruct
from placebench.episode_data import EpisodeData
from placebench.errors import (
    DatasetNotFoundError,
    DatasetOptionError,
    GroundTruthError,
    MetadataError,
    UnknownNameError,
)


def test_gardens_point_default_episode(gardens_point_tree):
    ep = ds.load("gardens_point", root=gardens_point_tree)
    assert isinstance(ep, EpisodeData)
    assert (len(ep.query), len(ep.database)) == (200, 200)
    assert ep.query.name == "day_left" and ep.database.name == "day_right"
    assert ep.frame_aligned and ep.sequential and ep.tolerance == 5
    frame = ep.query[17]
    assert frame.dtype == np.uint8 and frame.shape == (6, 8, 3) and abs(int(frame[0, 0, 0]) - 17) <= 3  # JPEG
    gt = ep.ground_truth
    # windows at both ends are clipped to [0, 200)
    assert gt.positives(0).tolist() == [0, 1, 2, 3, 4, 5]
    assert gt.positives(2).tolist() == list(range(0, 8))
    assert gt.positives(100).tolist() == list(range(95, 106))
    assert gt.positives(199).tolist() == list(range(194, 200))
    assert all(p.min() >= 0 and p.max() < 200 for p in gt.all_positives())


def test_gardens_point_options(gardens_point_tree):
    ep = ds.load("gardens_point", root=gardens_point_tree, query="night_right", database="day_left", tolerance=3,
                 image_size=(4, 5))
    assert ep.query.name == "night_right" and ep.database.name == "day_left" and ep.tolerance == 3
    assert ep.ground_truth.positives(0).tolist() == [0, 1, 2, 3]
    assert ep.query[0].shape == (4, 5, 3)
    with pytest.raises(DatasetOptionError, match="one of"):
        ds.load("gardens_point", root=gardens_point_tree, query="day_centre")
    with pytest.raises(DatasetOptionError, match="no option 'route'"):
        ds.load("gardens_point", root=gardens_point_tree, route="red")


def test_gardens_point_missing_files_checked_up_front(gardens_point_tree, tmp_path):
    (gardens_point_tree / "day_right" / "Image042.jpg").unlink()
    with pytest.raises(DatasetNotFoundError, match=r"Image042\.jpg.*placebench data verify gardens_point"):
        ds.load("gardens_point", root=gardens_point_tree)
    with pytest.raises(DatasetNotFoundError, match="does not exist"):
        ds.load("gardens_point", root=tmp_path / "nope")


def test_root_from_environment(gardens_point_tree, monkeypatch):
    monkeypatch.delenv("PLACEBENCH_DATA", raising=False)
    with pytest.raises(DatasetNotFoundError, match="PLACEBENCH_DATA"):
        ds.load("gardens_point")
    (gardens_point_tree.parent / "gardens_point").symlink_to(gardens_point_tree)
    monkeypatch.setenv("PLACEBENCH_DATA", str(gardens_point_tree.parent))
    assert len(ds.load("gardens_point").query) == 200


def test_unknown_dataset():
    with pytest.raises(UnknownNameError, match="gardens_point"):
        ds.load("gardenspoint", root=".")


def test_list_and_describe():
    names = ds.list_datasets()
    assert {"gardens_point", "pittsburgh30k", "pittsburgh250k", "west_lake"} <= set(names)
    text = ds.describe("gardens_point")
    assert "doi:10.5281/zenodo.4590133" in text and "day_left/Image{index:03d}.jpg" in text
    assert "placebench data verify gardens_point --root ROOT" in text


def test_west_lake_routes(west_lake_tree):
    for route, (n_db, n_q) in {"red": (44, 44), "yellow": (58, 50), "blue": (54, 85)}.items():
        ep = ds.load("west_lake", root=west_lake_tree, route=route)
        assert (len(ep.database), len(ep.query)) == (n_db, n_q) and not ep.frame_aligned
        gt = ep.ground_truth
        assert gt.positives(0).size == 0  # query 0 has no labelled match: place not in the database
        assert not gt.has_positive()[0] and gt.has_positive()[1:].all()
        last = min(n_db - 1, round((n_q - 1) * n_db / n_q))
        assert gt.positives(n_q - 1).tolist() == list(range(max(0, last - 5), min(n_db, last + 6)))
        assert ep.database.scene_labels[1] == frozenset({"lake/natural", "park"})
        assert set(ep.scene_classes) == {"lake/natural", "park", "boardwalk", "street"}
    ep3 = ds.load("west_lake", root=west_lake_tree, route="red", tolerance=3)
    assert ep3.ground_truth.positives(1).size <= 7


def test_west_lake_places365_vocabulary(west_lake_tree):
    vocab = ["/b/boardwalk 0", "/l/lake/natural 1", "/p/park 2", "/s/street 3", "/a/airfield 4"]
    (west_lake_tree / "categories_places365.txt").write_text("\n".join(vocab) + "\n")
    ep = ds.load("west_lake", root=west_lake_tree, route="yellow")
    assert ep.scene_classes == ("boardwalk", "lake/natural", "park", "street", "airfield")
    (west_lake_tree / "categories_places365.txt").write_text("/b/boardwalk 0\n/l/lake/natural 1\n")
    from placebench.errors import MetadataError as ME

    with pytest.raises(ME, match="not in the scene vocabulary"):
        ds.load("west_lake", root=west_lake_tree, route="yellow")


@pytest.mark.parametrize(("text", "message"), [
    ("file,traverse,match,scenes\n", "header must be traverse,file,match,scenes"),
    ("traverse,file,match,scenes\ndatabase,a.jpg,,x\nquery,b.jpg,zzz.jpg,\n", "match 'zzz.jpg' is not a database"),
    ("traverse,file,match,scenes\ndatabase,a.jpg,b.jpg,x\n", "database rows have an empty match"),
    ("traverse,file,match,scenes\nref,a.jpg,,\n", "traverse must be 'database' or 'query'"),
    ("traverse,file,match,scenes\ndatabase,a.jpg,,\ndatabase,a.jpg,,\n", "already listed on line 2"),
    ("traverse,file,match,scenes\ndatabase,a.jpg,\n", "expected 4 columns"),
])
def test_west_lake_bad_label_file(west_lake_tree, text, message):
    labels = west_lake_tree / "red" / "labels.csv"
    labels.write_text(text)
    with pytest.raises(MetadataError, match=message) as info:
        ds.load("west_lake", root=west_lake_tree, route="red")
    assert str(labels) in str(info.value)


def test_west_lake_count_and_missing_label_file(west_lake_tree):
    from placebench.datasets.west_lake import read_labels, write_labels

    labels = west_lake_tree / "blue" / "labels.csv"
    parsed = read_labels(labels)
    write_labels(labels, parsed)  # round trip keeps it loadable
    again = read_labels(labels)
    assert again.database == parsed.database and again.query == parsed.query
    assert again.match.tolist() == parsed.match.tolist() and again.database_scenes == parsed.database_scenes
    lines = labels.read_text().splitlines()
    labels.write_text("\n".join(lines[:-1]) + "\n")
    with pytest.raises(MetadataError, match="84 query images, expected 85"):
        ds.load("west_lake", root=west_lake_tree, route="blue")
    labels.unlink()
    with pytest.raises(DatasetNotFoundError, match=r"blue/labels\.csv"):
        ds.load("west_lake", root=west_lake_tree, route="blue")


# --- Pittsburgh --------------------------------------------------------------------------------------
N_DB, N_Q = 30, 9


def _pitts_lists(rng):
    db = [f"000/{j:06d}_pitch1_yaw1.jpg" for j in range(N_DB)]
    q = [f"queries_real/000/{j:06d}_pitch1_yaw1.jpg" for j in range(N_Q)]
    utm_db = rng.uniform(0, 120, (N_DB, 2)) + np.array([584000.0, 4476000.0])
    utm_q = np.vstack([rng.uniform(0, 120, (N_Q - 1, 2)) + np.array([584000.0, 4476000.0]), [[0.0, 0.0]]])  # last: far
    return db, q, utm_db, utm_q


@pytest.fixture
def pitts_tiny(tmp_path, image_writer, monkeypatch):
    """A manifest 'pitts_tiny' (Pitts30k's, with small counts) in $PLACEBENCH_MANIFESTS, and its copy."""
    m = json.loads(manifest_path("pittsburgh30k").read_text())
    m["name"] = "pitts_tiny"
    m["splits"] = [s for s in m["splits"] if s["name"] == "test"]
    m["splits"][0].update(n_db=N_DB, n_queries=N_Q)
    m["options"]["split"]["choices"] = ["test"]
    mdir = tmp_path / "manifests"
    mdir.mkdir()
    (mdir / "pitts_tiny.json").write_text(json.dumps(m))
    monkeypatch.setenv(MANIFEST_PATH_ENV, str(mdir))
    rng = np.random.default_rng(1)
    db, q, utm_db, utm_q = _pitts_lists(rng)
    root = tmp_path / "Pittsburgh250k"
    for j, n in enumerate(db + q):
        image_writer(root / n, j)
    return root, db, q, utm_db, utm_q


def _brute(utm_q, utm_db, r):
    d = np.sqrt(((utm_q[:, None, :] - utm_db[None, :, :]) ** 2).sum(-1))
    return [np.flatnonzero(row <= r) for row in d]


def test_pittsburgh_from_mat(pitts_tiny):
    root, db, q, utm_db, utm_q = pitts_tiny
    (root / "datasets").mkdir()
    write_dbstruct(root / "datasets" / "pitts30k_test.mat", which_set="test", db_images=db, utm_db=utm_db,
                   q_images=[n.removeprefix("queries_real/") for n in q], utm_q=utm_q)
    ep = ds.load("pitts_tiny", root=root)
    assert ep.info["options"]["source"] == "mat" and ep.info["training_radius_m"] == 10
    assert (len(ep.database), len(ep.query)) == (N_DB, N_Q) and not ep.sequential
    np.testing.assert_allclose(ep.query.positions, utm_q)
    for got, want in zip(ep.ground_truth.all_positives(), _brute(utm_q, utm_db, 25.0)):
        assert got.tolist() == want.tolist()
    assert ep.ground_truth.positives(N_Q - 1).size == 0  # a query far from everything
    ep10 = ds.load("pitts_tiny", root=root, radius=10.0)
    assert sum(p.size for p in ep10.ground_truth.all_positives()) < sum(p.size for p in ep.ground_truth.all_positives())


def _write_patchnetvlad(folder: Path, db, q, utm_db, utm_q):
    (folder / "dataset_imagenames").mkdir(parents=True)
    (folder / "dataset_gt_files").mkdir()
    (folder / "dataset_imagenames" / "pitts30k_imageNames_index.txt").write_text(
        "".join(f"./Pittsburgh250k/{n}\n" for n in db))
    (folder / "dataset_imagenames" / "pitts30k_imageNames_query.txt").write_text(
        "".join(f"./Pittsburgh250k/{n}\n" for n in q))
    np.savez(folder / "dataset_gt_files" / "pitts30k_test.npz", utmQ=utm_q, utmDb=utm_db, posDistThr=np.int64(25))


def test_pittsburgh_from_patchnetvlad_files(pitts_tiny, tmp_path):
    root, db, q, utm_db, utm_q = pitts_tiny
    pnv = tmp_path / "pnv"
    _write_patchnetvlad(pnv, db, q, utm_db, utm_q)
    ep = ds.load("pitts_tiny", root=root, patchnetvlad_dir=str(pnv))
    assert ep.info["options"]["source"] == "patchnetvlad" and "MIT" in ep.info["attribution"]
    assert ep.database.paths[0] == str(root / db[0])
    for got, want in zip(ep.ground_truth.all_positives(), _brute(utm_q, utm_db, 25.0)):
        assert got.tolist() == want.tolist()
    # the .mat route and the patchnetvlad route give the same episode
    (root / "datasets").mkdir()
    write_dbstruct(root / "datasets" / "pitts30k_test.mat", which_set="test", db_images=db, utm_db=utm_db,
                   q_images=[n.removeprefix("queries_real/") for n in q], utm_q=utm_q)
    ep_mat = ds.load("pitts_tiny", root=root, source="mat")
    assert ep_mat.ground_truth == ep.ground_truth and ep_mat.query.paths == ep.query.paths
    # cross-check finds disagreements between the two sources
    a = pittsburgh.read_mat_lists(root, get_manifest("pitts_tiny").split("test"))
    b = pittsburgh.read_patchnetvlad(pnv, get_manifest("pitts_tiny").split("test").patchnetvlad)
    assert pittsburgh.cross_check(a, b, "test") == []
    shifted = b.utm_db.copy()
    shifted[4] += [3.0, 0.0]
    moved = pittsburgh.SplitLists(b.db_images, shifted, b.q_images, b.utm_q, "patchnetvlad")
    problems = pittsburgh.cross_check(a, moved, "test")
    assert [p.part for p in problems] == ["test/database"] and "image 4" in problems[0].detail


def test_pittsburgh_errors(pitts_tiny, tmp_path):
    root, db, q, utm_db, utm_q = pitts_tiny
    empty = tmp_path / "empty_pnv"
    empty.mkdir()
    with pytest.raises(DatasetNotFoundError, match=r"pitts30k_test\.mat.*patchnetvlad"):
        ds.load("pitts_tiny", root=root, patchnetvlad_dir=str(empty))
    pnv = tmp_path / "pnv"
    _write_patchnetvlad(pnv, db[:-1], q, utm_db[:-1], utm_q)
    with pytest.raises(MetadataError, match=f"{N_DB - 1} database and {N_Q} query images, expected {N_DB}"):
        ds.load("pitts_tiny", root=root, patchnetvlad_dir=str(pnv))
    bad = tmp_path / "bad_pnv"
    _write_patchnetvlad(bad, db, q, utm_db[:-1], utm_q)
    with pytest.raises(GroundTruthError, match=r"utmDb has shape \(29, 2\), expected \(30, 2\)"):
        ds.load("pitts_tiny", root=root, patchnetvlad_dir=str(bad))
    (root / db[3]).unlink()
    good = tmp_path / "good_pnv"
    _write_patchnetvlad(good, db, q, utm_db, utm_q)
    with pytest.raises(DatasetNotFoundError, match=db[3]):
        ds.load("pitts_tiny", root=root, patchnetvlad_dir=str(good))


def test_pittsburgh_real_patchnetvlad_files_when_installed():
    """With the real patchnetvlad package installed, its Pitts30k-test lists match the manifest."""
    folder = pittsburgh.patchnetvlad_dir()
    if folder is None or not (folder / "dataset_imagenames" / "pitts30k_imageNames_index.txt").is_file():
        pytest.skip("patchnetvlad is not installed")
    lists = pittsburgh.split_lists(get_manifest("pittsburgh30k"), Path("/"), "test", "patchnetvlad")
    assert (len(lists.db_images), len(lists.q_images)) == (10000, 6816)
    assert lists.q_images[0].startswith("queries_real/")
