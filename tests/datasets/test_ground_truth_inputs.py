"""Issue 13 items 6 and 7: images mapped by their number, and bad ground truth refused with typed errors.

Each case here was accepted (or crashed with a raw exception) before: a missing VPR-Bench image shifted every
later index, NaN / 2 / 0.5 in a GThard matrix made database images positives, ``radius=nan`` gave no query a
positive, and damaged ``.npy`` / ``.npz`` files surfaced as ``EOFError`` / ``UnpicklingError`` /
``BadZipFile``.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from placebench.datasets import from_netvlad_mat, from_utm_folder, from_vpr_tutorial, from_vprbench
from placebench.datasets.netvlad_mat import write_dbstruct
from placebench.errors import (
    DatasetNotFoundError,
    GroundTruthError,
    MetadataError,
    PlacebenchError,
)
from placebench.ground_truth import GroundTruth


def _vprbench(root: Path, writer, n_q: int = 6, n_db: int = 8, width: int = 7, rows=None) -> Path:
    """VPR-Bench tree with zero-padded names (``0000055.jpg``); query i's positive is ref i + 1."""
    for i in range(n_q):
        writer(root / "query" / f"{i:0{width}d}.jpg", i)
    for j in range(n_db):
        writer(root / "ref" / f"{j:0{width}d}.jpg", 100 + j)
    rows = [[i, [i + 1]] for i in range(n_q)] if rows is None else rows
    arr = np.empty((len(rows), 2), dtype=object)
    for r, (qi, pos) in enumerate(rows):
        arr[r, 0], arr[r, 1] = qi, pos
    np.save(root / "ground_truth_new.npy", arr, allow_pickle=True)
    return root


# --- 13.6: images by the number in their name --------------------------------------------------------------
def test_vprbench_missing_ref_image_is_refused_naming_it(tmp_path, image_writer):
    root = _vprbench(tmp_path / "vb", image_writer)
    (root / "ref" / "0000005.jpg").unlink()
    # before: ref image 6 silently became index 5, so query 4's positive (ref 5) showed ref/0000006.jpg
    with pytest.raises(DatasetNotFoundError, match=r"ref/0000005\.jpg'.*missing") as info:
        from_vprbench(root)
    assert isinstance(info.value, PlacebenchError)


def test_vprbench_missing_query_image_is_refused_naming_it(tmp_path, image_writer):
    root = _vprbench(tmp_path / "vb", image_writer, width=1)
    (root / "query" / "2.jpg").unlink()
    with pytest.raises(DatasetNotFoundError, match=r"query/2\.jpg"):
        from_vprbench(root)


def test_vprbench_last_ref_image_missing_names_it_in_the_range_error(tmp_path, image_writer):
    root = _vprbench(tmp_path / "vb", image_writer, n_q=6, n_db=7)  # query 5's positive is ref 6
    (root / "ref" / "0000006.jpg").unlink()
    with pytest.raises(GroundTruthError, match=r"ref index 6 is outside \[0, 6\).*'ref/0000006\.jpg' missing"):
        from_vprbench(root)


def test_vprbench_positives_point_at_the_numbered_files(tmp_path, image_writer):
    root = _vprbench(tmp_path / "vb", image_writer)
    ep = from_vprbench(root)
    for i in range(len(ep.query)):
        (j,) = ep.ground_truth.positives(i).tolist()
        assert Path(ep.database.paths[j]).name == f"{i + 1:07d}.jpg"
        assert Path(ep.query.paths[i]).name == f"{i:07d}.jpg"


@pytest.mark.parametrize(("names", "message"), [
    (["0.jpg", "1.jpg", "01.jpg"], "both carry index 1"),
    (["0.jpg", "1.jpg", "img.jpg"], "has no number"),
    (["0.jpg", "1.jpg", "a2b3.jpg"], "has several numbers"),
])
def test_vprbench_ambiguous_numbering_is_refused(tmp_path, image_writer, names, message):
    root = _vprbench(tmp_path / "vb", image_writer, n_q=2, n_db=0, width=1, rows=[[0, []], [1, []]])
    for k, n in enumerate(names):
        image_writer(root / "ref" / n, k)
    with pytest.raises(MetadataError, match=message):
        from_vprbench(root)


def test_vpr_tutorial_shape_error_names_the_missing_image(tmp_path, image_writer):
    root = tmp_path / "t"
    for j in range(6):
        image_writer(root / "db" / f"Image{j:03d}.jpg", j)
        image_writer(root / "q" / f"Image{j:03d}.jpg", j)
    np.savez(root / "GT.npz", GThard=np.eye(6, dtype=bool))
    (root / "db" / "Image003.jpg").unlink()
    with pytest.raises(GroundTruthError, match=r"db/Image003\.jpg' missing"):
        from_vpr_tutorial(root, "db", "q")


# --- 13.7: bad ground truth is a typed error naming the file, the entry and what was expected ---------------
def _tutorial_tree(root: Path, writer, n: int = 4) -> Path:
    for j in range(n):
        writer(root / "db" / f"Image{j:03d}.jpg", j)
        writer(root / "q" / f"Image{j:03d}.jpg", j)
    return root


@pytest.mark.parametrize(("key", "value", "entry"), [
    ("GThard", np.nan, r"GThard\[1, 2\].*nan.*expected 0 or 1"),
    ("GThard", 2.0, r"GThard\[1, 2\].*2\.0.*expected 0 or 1"),
    ("GThard", -1, r"GThard\[1, 2\].*-1.*expected 0 or 1"),
    ("GTsoft", 0.5, r"GTsoft\[1, 2\].*0\.5.*expected 0 or 1"),
])
def test_vpr_tutorial_matrix_must_be_zero_or_one(tmp_path, image_writer, key, value, entry):
    root = _tutorial_tree(tmp_path / "t", image_writer)
    arrays = {"GThard": np.eye(4), "GTsoft": np.eye(4)}
    arrays[key][1, 2] = value
    np.savez(root / "GT.npz", **arrays)
    with pytest.raises(GroundTruthError, match=entry) as info:
        from_vpr_tutorial(root, "db", "q")
    assert "GT.npz" in str(info.value)


def test_vpr_tutorial_zero_one_integers_are_accepted(tmp_path, image_writer):
    root = _tutorial_tree(tmp_path / "t", image_writer)
    np.savez(root / "GT.npz", GThard=np.eye(4, dtype=np.uint8), GTsoft=np.ones((4, 4)))
    gt = from_vpr_tutorial(root, "db", "q").ground_truth
    assert gt.positives(2).tolist() == [2] and gt.positives(2, soft=True).tolist() == [0, 1, 2, 3]


@pytest.mark.parametrize("content", [b"", b"PK\x03\x04 garbage that is not a zip", b"\x93NUMPY trunc",
                                     b"plain text"])
def test_vpr_tutorial_damaged_npz_names_the_file(tmp_path, image_writer, content):
    root = _tutorial_tree(tmp_path / "t", image_writer)
    (root / "GT.npz").write_bytes(content)
    with pytest.raises(GroundTruthError, match=r"GT\.npz"):
        from_vpr_tutorial(root, "db", "q")


@pytest.mark.parametrize("content", [b"", b"\x80\x04garbage", b"\x93NUMPY\x01\x00v\x00{'descr': '|O'",
                                     b"not numpy at all"])
def test_vprbench_damaged_npy_names_the_file(tmp_path, image_writer, content):
    root = _vprbench(tmp_path / "vb", image_writer)
    (root / "ground_truth_new.npy").write_bytes(content)
    with pytest.raises(GroundTruthError, match=r"ground_truth_new\.npy"):
        from_vprbench(root)


@pytest.mark.parametrize(("row", "message"), [
    ([0, "x"], r"row 0 \(query 0\): ref index.*'x'"),
    ([0, True], r"row 0 \(query 0\): ref index.*True"),
    ([0, [1, True]], r"row 0 \(query 0\): ref index.*True"),
    ([0, [1.5]], r"ref index 1.5 is outside"),
    ([0, [[1, 2], [3]]], r"row 0 \(query 0\): ref index"),
    (["x", [1]], r"row 0: query index must be an integer.*'x'"),
    ([True, [1]], r"row 0: query index must be an integer.*True"),
    ([0, None], r"row 0 \(query 0\): ref index must be"),
])
def test_vprbench_bad_row_values(tmp_path, image_writer, row, message):
    rows = [row] + [[i, [i + 1]] for i in range(1, 6)]
    root = _vprbench(tmp_path / "vb", image_writer)
    arr = np.empty(len(rows), dtype=object)
    for r, value in enumerate(rows):
        arr[r] = value
    np.save(root / "ground_truth_new.npy", arr, allow_pickle=True)
    with pytest.raises(GroundTruthError, match=message) as info:
        from_vprbench(root)
    assert "ground_truth_new.npy" in str(info.value)


def test_vprbench_extra_column_is_refused_not_dropped(tmp_path, image_writer):
    root = _vprbench(tmp_path / "vb", image_writer)
    np.save(root / "ground_truth_new.npy", np.array([[i, i + 1, 7] for i in range(6)]))
    with pytest.raises(GroundTruthError, match=r"row 0: expected 2 entries \[query_index, positives\], got 3"):
        from_vprbench(root)
    # a plain [n_q, 2] integer array (one positive per query) is a valid file
    np.save(root / "ground_truth_new.npy", np.array([[i, i + 1] for i in range(6)]))
    assert from_vprbench(root).ground_truth.positives(3).tolist() == [4]


@pytest.mark.parametrize(("radius", "message"), [
    (np.nan, "radius must be > 0 and finite"), (np.inf, "radius must be > 0 and finite"),
    ("25", "radius must be a number of metres.*str '25'"), (True, "radius must be a number.*bool"),
    (0.0, "radius must be > 0"), (None, "radius must be a number"),
])
def test_radius_must_be_a_positive_finite_number(radius, message):
    q, db = np.zeros((2, 2)), np.ones((3, 2))
    with pytest.raises(GroundTruthError, match=message):
        GroundTruth.from_radius(q, db, radius)
    if radius is not None:  # soft_radius=None means "no soft set"
        with pytest.raises(GroundTruthError, match=message.replace("radius", "soft_radius", 1)):
            GroundTruth.from_radius(q, db, 5.0, soft_radius=radius)


def test_utm_folder_bad_radius_and_overflowing_position(tmp_path, image_writer):
    image_writer(tmp_path / "db" / "@584000.00@4476000.00@17@T@.jpg", 0)
    image_writer(tmp_path / "q" / "@584001.00@4476000.00@17@T@.jpg", 1)
    with pytest.raises(GroundTruthError, match=r"radius must be a number.*'25'"):
        from_utm_folder(tmp_path / "db", tmp_path / "q", radius="25")
    with pytest.raises(GroundTruthError, match=r"radius must be > 0 and finite.*nan"):
        from_utm_folder(tmp_path / "db", tmp_path / "q", radius=float("nan"))
    image_writer(tmp_path / "q2" / "@1e308@4476000.00@17@T@.jpg", 1)
    with pytest.raises(MetadataError, match=r"@1e308@4476000\.00@17@T@\.jpg.*within"):
        from_utm_folder(tmp_path / "db", tmp_path / "q2")


def test_positions_that_would_overflow_are_refused():
    with pytest.raises(GroundTruthError, match=r"query positions: row 0.*beyond"):
        GroundTruth.from_radius(np.array([[1e308, 0.0]]), np.zeros((2, 2)), 25.0)
    with pytest.raises(GroundTruthError, match=r"database positions.*numbers"):
        GroundTruth.from_radius(np.zeros((1, 2)), np.array([["a", "b"]]), 25.0)


def test_netvlad_mat_overflowing_utm_and_bad_threshold(tmp_path, image_writer):
    image_writer(tmp_path / "0.jpg", 0)
    image_writer(tmp_path / "queries_real" / "q.jpg", 1)
    mat = tmp_path / "s.mat"
    write_dbstruct(mat, which_set="test", db_images=["0.jpg"], utm_db=np.array([[1e308, 0.0]]),
                   q_images=["q.jpg"], utm_q=np.zeros((1, 2)))
    with pytest.raises(MetadataError, match=r"s\.mat: dbStruct\.utmDb .*row 0 is \[1e\+308, 0\.0\], beyond"):
        from_netvlad_mat(mat, tmp_path)
    write_dbstruct(mat, which_set="test", db_images=["0.jpg"], utm_db=np.zeros((1, 2)), q_images=["q.jpg"],
                   utm_q=np.zeros((1, 2)), pos_dist_thr=float("nan"))
    with pytest.raises(GroundTruthError, match=r"s\.mat': dbStruct\.posDistThr must be > 0"):
        from_netvlad_mat(mat, tmp_path)


@pytest.mark.parametrize("hard", [[[True]], [[1, True]], [["a", "b"]], [[[0, 1], [1]]], [[1.5]], [[np.nan]]])
def test_lists_of_non_indices_are_typed_errors(hard):
    with pytest.raises(GroundTruthError):
        GroundTruth.from_lists(hard, 3)


def test_tolerance_and_mapping_types():
    with pytest.raises(GroundTruthError, match=r"tolerance must be an integer.*str"):
        GroundTruth.from_tolerance(3, 3, "2")  # type: ignore[arg-type]
    with pytest.raises(GroundTruthError, match="mapping must hold integer"):
        GroundTruth.from_tolerance(2, 3, 1, mapping=[True, False])


# --- 13.6 audit: the loaders that name their files refuse a missing one instead of shifting -----------------
def test_west_lake_missing_database_image_is_named(west_lake_tree):
    import placebench.datasets as ds

    (west_lake_tree / "red" / "database" / "db010.jpg").unlink()
    with pytest.raises(DatasetNotFoundError, match=r"red/database/db010\.jpg"):
        ds.load("west_lake", root=west_lake_tree, route="red")


def test_netvlad_mat_missing_image_is_named(tmp_path, image_writer):
    db = [f"000/{j:06d}.jpg" for j in range(4)]
    for j, n in enumerate(db):
        image_writer(tmp_path / n, j)
    image_writer(tmp_path / "queries_real" / "q.jpg", 9)
    write_dbstruct(tmp_path / "s.mat", which_set="test", db_images=db, utm_db=np.arange(8.0).reshape(4, 2),
                   q_images=["q.jpg"], utm_q=np.zeros((1, 2)))
    (tmp_path / db[1]).unlink()
    with pytest.raises(DatasetNotFoundError, match=r"000/000001\.jpg"):
        from_netvlad_mat(tmp_path / "s.mat", tmp_path)
