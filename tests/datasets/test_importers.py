"""Importers for VPR-Bench, VPR_Tutorial, UTM-in-filename folders and NetVLAD .mat, on generated trees."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from placebench.datasets import from_netvlad_mat, from_utm_folder, from_vpr_tutorial, from_vprbench
from placebench.datasets.netvlad_mat import read_dbstruct, write_dbstruct
from placebench.errors import (
    DatasetNotFoundError,
    EmptyDatasetError,
    GroundTruthError,
    ImageDecodeError,
    MetadataError,
    PlacebenchError,
)
from placebench.ground_truth import GroundTruth


# --- VPR-Bench -----------------------------------------------------------------------------------------
def _vprbench(root: Path, writer, n_q: int = 12, n_db: int = 15, rows=None) -> Path:
    for i in range(n_q):
        writer(root / "query" / f"{i}.jpg", i)
    for j in range(n_db):
        writer(root / "ref" / f"{j}.jpg", 100 + j)
    if rows is None:
        rows = [[i, [i, i + 1] if i % 4 else []] for i in range(n_q)]
        rows[1][1] = 3  # a scalar positive, as some VPR-Bench files have
    arr = np.empty((len(rows), 2), dtype=object)
    for r, (qi, pos) in enumerate(rows):
        arr[r, 0], arr[r, 1] = qi, pos
    np.save(root / "ground_truth_new.npy", arr, allow_pickle=True)
    return root


def test_vprbench(tmp_path, image_writer):
    root = _vprbench(tmp_path / "vb", image_writer)
    ep = from_vprbench(root)
    assert (len(ep.query), len(ep.database)) == (12, 15)
    # natural order: 2.jpg before 10.jpg, so index = the number in the name
    assert Path(ep.query.paths[10]).name == "10.jpg" and abs(int(ep.database[11][0, 0, 0]) - 111) <= 3
    gt = ep.ground_truth
    assert gt.positives(0).size == 0 and gt.positives(4).size == 0  # queries with no positive
    assert gt.positives(1).tolist() == [3] and gt.positives(5).tolist() == [5, 6]


def test_vprbench_rows_in_any_order(tmp_path, image_writer):
    rows = [[i, [i]] for i in range(5)][::-1]
    ep = from_vprbench(_vprbench(tmp_path / "vb", image_writer, 5, 5, rows))
    assert [ep.ground_truth.positives(i).tolist() for i in range(5)] == [[0], [1], [2], [3], [4]]


@pytest.mark.parametrize(("rows", "error", "message"), [
    ([[0, [1]], [1, [15]]] + [[i, []] for i in range(2, 12)], GroundTruthError,
     r"ref index 15 is outside \[0, 15\).*is 'ref/15.jpg' missing"),
    ([[0, [-1]]] + [[i, []] for i in range(1, 12)], GroundTruthError, "ref index -1 is outside"),
    ([[i, [i]] for i in range(11)], GroundTruthError, "has 11 rows but query/ holds 12 images"),
    ([[0, [0]], [0, [1]]] + [[i, []] for i in range(2, 12)], GroundTruthError, "query 0 appears twice"),
    ([[12, [0]]] + [[i, []] for i in range(1, 12)], GroundTruthError, r"query index 12 is outside \[0, 12\)"),
])
def test_vprbench_bad_ground_truth(tmp_path, image_writer, rows, error, message):
    root = _vprbench(tmp_path / "vb", image_writer, rows=rows)
    with pytest.raises(error, match=message) as info:
        from_vprbench(root)
    assert "ground_truth_new.npy" in str(info.value)


def test_vprbench_missing_and_empty(tmp_path, image_writer):
    with pytest.raises(DatasetNotFoundError, match="does not exist"):
        from_vprbench(tmp_path / "nowhere")
    root = _vprbench(tmp_path / "vb", image_writer)
    (root / "ground_truth_new.npy").unlink()
    with pytest.raises(DatasetNotFoundError, match=r"ground_truth_new\.npy"):
        from_vprbench(root)
    empty = tmp_path / "empty"
    (empty / "query").mkdir(parents=True)
    (empty / "ref").mkdir()
    with pytest.raises(EmptyDatasetError, match="holds no images") as info:
        from_vprbench(empty)
    assert str(empty / "query") in str(info.value)


def test_unreadable_image_is_a_typed_error_naming_the_file(tmp_path, image_writer):
    root = _vprbench(tmp_path / "vb", image_writer)
    (root / "query" / "3.jpg").write_bytes(b"not an image at all")
    ep = from_vprbench(root)
    with pytest.raises(ImageDecodeError, match=r"query/3\.jpg") as info:
        ep.query[3]
    assert isinstance(info.value, PlacebenchError) and isinstance(info.value, OSError)


def test_shared_gardens_point_sample_when_present():
    """The 10-frame real sample under ../shared (VPR-Bench-like query/ and ref/ folders)."""
    sample = Path(__file__).resolve().parents[3] / "shared" / "data" / "gardens_point_sample10"
    if not sample.is_dir():
        pytest.skip("shared Gardens Point sample absent")
    from placebench.traverse import Traverse

    q, r = Traverse.from_folder(sample / "query"), Traverse.from_folder(sample / "ref", image_size=(90, 160))
    assert len(q) == len(r) == 10
    assert q[0].shape == (540, 960, 3) and q[0].dtype == np.uint8 and r[9].shape == (90, 160, 3)


# --- VPR_Tutorial ------------------------------------------------------------------------------------------
def _tutorial(root: Path, writer, n_db=11, n_q=11):
    for j in range(n_db):
        writer(root / "day_right" / f"Image{j:03d}.jpg", j)
    for i in range(n_q):
        writer(root / "night_right" / f"Image{i:03d}.jpg", i)
    hard = np.zeros((n_db, n_q), bool)
    soft = np.zeros((n_db, n_q), bool)
    for i in range(n_q):
        if i == 4:
            continue  # a query with no positive
        hard[i % n_db, i] = True
        soft[max(0, i - 2):min(n_db, i + 3), i] = True
    return hard, soft


def test_vpr_tutorial_soft_and_hard(tmp_path, image_writer):
    root = tmp_path / "GardensPoint"
    hard, soft = _tutorial(root, image_writer)
    np.savez(root / "GT.npz", GThard=hard, GTsoft=soft)
    ep = from_vpr_tutorial(root, "day_right", "night_right")
    gt = ep.ground_truth
    assert gt.has_soft and ep.sequential
    np.testing.assert_array_equal(gt.to_matrix(), hard)
    np.testing.assert_array_equal(gt.to_matrix(soft=True), soft | hard)
    assert gt.positives(0).tolist() == [0] and gt.positives(0, soft=True).tolist() == [0, 1, 2]
    assert gt.positives(10, soft=True).tolist() == [8, 9, 10]
    assert gt.positives(4).size == 0
    # hard only
    np.savez(root / "GT2.npz", GThard=hard)
    assert not from_vpr_tutorial(root, "day_right", "night_right", gt="GT2.npz").ground_truth.has_soft


def test_vpr_tutorial_uses_plain_name_order(tmp_path, image_writer):
    root = tmp_path / "t"
    for n in ("10.jpg", "9.jpg", "1.jpg"):
        image_writer(root / "db" / n, int(n.split(".")[0]))
        image_writer(root / "q" / n, int(n.split(".")[0]))
    np.savez(root / "GT.npz", GThard=np.eye(3, dtype=bool))
    ep = from_vpr_tutorial(root, "db", "q")
    assert [Path(p).name for p in ep.database.paths] == ["1.jpg", "10.jpg", "9.jpg"]  # sorted(glob) order


def test_vpr_tutorial_errors(tmp_path, image_writer):
    root = tmp_path / "t"
    hard, _ = _tutorial(root, image_writer, n_db=11, n_q=7)
    np.savez(root / "GT.npz", GThard=hard.T)
    with pytest.raises(GroundTruthError, match=r"expected \[n_db, n_queries\] = \[11, 7\].*transposed"):
        from_vpr_tutorial(root, "day_right", "night_right")
    np.savez(root / "GT.npz", hard=hard)
    with pytest.raises(GroundTruthError, match="no array 'GThard'"):
        from_vpr_tutorial(root, "day_right", "night_right")
    with pytest.raises(DatasetNotFoundError, match=r"missing\.npz"):
        from_vpr_tutorial(root, "day_right", "night_right", gt="missing.npz")
    with pytest.raises(DatasetNotFoundError, match="no_such_folder"):
        from_vpr_tutorial(root, "no_such_folder", "night_right")


# --- UTM in file names ---------------------------------------------------------------------------------------
def _utm_name(east: float, north: float, k: int) -> str:
    return f"@{east:.2f}@{north:.2f}@17@T@40.44@-80.00@pano{k}@@@@@@@@.jpg"


def _utm_tree(root: Path, writer, db_pos, q_pos) -> tuple[Path, Path]:
    for k, (e, n) in enumerate(db_pos):
        writer(root / "database" / _utm_name(e, n, k), k)
    for k, (e, n) in enumerate(q_pos):
        writer(root / "queries" / f"sub{k % 2}" / _utm_name(e, n, k), k)  # nested folders are searched
    return root / "database", root / "queries"


def _brute(q, db, r):
    q = np.asarray(q)[:, None, :]
    return [np.flatnonzero(row) for row in np.sqrt(((q - np.asarray(db)[None]) ** 2).sum(-1)) <= r]


def test_utm_folder_radius_against_brute_force(tmp_path, image_writer):
    rng = np.random.default_rng(3)
    db_pos = np.round(rng.uniform(0, 200, (40, 2)), 2) + np.array([584000.0, 4476000.0])
    q_pos = np.round(rng.uniform(0, 200, (15, 2)), 2) + np.array([584000.0, 4476000.0])
    q_pos[0] = [0.0, 0.0]  # far from everything: no positive
    dbd, qd = _utm_tree(tmp_path / "u", image_writer, db_pos, q_pos)
    ep = from_utm_folder(dbd, qd, radius=25.0, soft_radius=40.0)
    order_q = np.array([ep.query.positions[i] for i in range(len(ep.query))])
    order_db = ep.database.positions
    assert sorted(map(tuple, order_q.tolist())) == sorted(map(tuple, q_pos.tolist()))
    for i, (hard, soft) in enumerate(zip(_brute(order_q, order_db, 25.0), _brute(order_q, order_db, 40.0))):
        assert ep.ground_truth.positives(i).tolist() == hard.tolist()
        assert ep.ground_truth.positives(i, soft=True).tolist() == soft.tolist()
    assert not ep.ground_truth.has_positive().all()


@settings(max_examples=25, deadline=None)
@given(st.integers(1, 30), st.integers(1, 30), st.floats(0.5, 60.0), st.integers(0, 10_000))
def test_from_radius_equals_brute_force(n_q, n_db, radius, seed):
    rng = np.random.default_rng(seed)
    q = rng.uniform(0, 100, (n_q, 2))
    db = rng.uniform(0, 100, (n_db, 2))
    gt = GroundTruth.from_radius(q, db, radius)
    assert [p.tolist() for p in gt.all_positives()] == [b.tolist() for b in _brute(q, db, radius)]


@pytest.mark.parametrize(("name", "message"), [
    ("photo.jpg", "does not follow '@utm_east@utm_north@"),
    ("@abc@4476000@17@T@.jpg", "must be numbers"),
    ("@nan@4476000@17@T@.jpg", "must be finite"),
    ("@584000@inf@17@T@.jpg", "must be finite"),
])
def test_utm_folder_bad_names(tmp_path, image_writer, name, message):
    image_writer(tmp_path / "db" / _utm_name(1, 2, 0), 0)
    image_writer(tmp_path / "q" / name, 0)
    with pytest.raises(MetadataError, match=message) as info:
        from_utm_folder(tmp_path / "db", tmp_path / "q")
    assert name in str(info.value)


def test_utm_folder_missing_empty_and_bad_radius(tmp_path, image_writer):
    image_writer(tmp_path / "db" / _utm_name(1, 2, 0), 0)
    (tmp_path / "q").mkdir()
    with pytest.raises(EmptyDatasetError, match="holds no images"):
        from_utm_folder(tmp_path / "db", tmp_path / "q")
    with pytest.raises(DatasetNotFoundError, match="nope"):
        from_utm_folder(tmp_path / "db", tmp_path / "nope")
    image_writer(tmp_path / "q" / _utm_name(1, 2, 0), 0)
    with pytest.raises(GroundTruthError, match="radius must be > 0"):
        from_utm_folder(tmp_path / "db", tmp_path / "q", radius=0)


# --- NetVLAD .mat ----------------------------------------------------------------------------------------------
def _mat_tree(root: Path, writer, n_db=20, n_q=6, seed=5):
    rng = np.random.default_rng(seed)
    db = [f"00{j // 10}/{j:06d}_pitch1_yaw{j % 3 + 1}.jpg" for j in range(n_db)]
    q = [f"000/{i:06d}_pitch1_yaw1.jpg" for i in range(n_q)]
    for j, n in enumerate(db):
        writer(root / n, j)
    for i, n in enumerate(q):
        writer(root / "queries_real" / n, i)
    utm_db, utm_q = rng.uniform(0, 80, (n_db, 2)), rng.uniform(0, 80, (n_q, 2))
    (root / "datasets").mkdir(parents=True, exist_ok=True)
    mat = root / "datasets" / "pitts30k_test.mat"
    write_dbstruct(mat, which_set="test", db_images=db, utm_db=utm_db, q_images=q, utm_q=utm_q)
    return mat, utm_db, utm_q


def test_netvlad_mat(tmp_path, image_writer):
    root = tmp_path / "Pittsburgh250k"
    mat, utm_db, utm_q = _mat_tree(root, image_writer)
    ep = from_netvlad_mat(mat, root)
    assert (len(ep.database), len(ep.query)) == (20, 6) and ep.info["radius_m"] == 25.0
    assert ep.info["which_set"] == "test" and ep.info["non_triv_pos_dist_sq_thr"] == 100.0
    np.testing.assert_allclose(ep.database.positions, utm_db)
    for got, want in zip(ep.ground_truth.all_positives(), _brute(utm_q, utm_db, 25.0)):
        assert got.tolist() == want.tolist()
    ep10 = from_netvlad_mat(mat, root, radius=10.0, soft_radius=25.0)
    assert ep10.ground_truth == GroundTruth.from_radius(utm_q, utm_db, 10.0, soft_radius=25.0)
    assert abs(int(ep.query[2][0, 0, 0]) - 2) <= 3


def test_netvlad_mat_reads_hand_made_struct(tmp_path):
    """A dbStruct written directly with scipy.io.savemat, as MATLAB would store it (row cell arrays, extra fields,
    Tokyo-style timestamps)."""
    import scipy.io

    cells = np.empty((1, 3), dtype=object)
    cells[0, :] = ["a.jpg", "b.jpg", "c.jpg"]
    qcells = np.empty((1, 2), dtype=object)
    qcells[0, :] = ["q1.jpg", "q2.jpg"]
    s = {"whichSet": "test", "dataset": "tokyo247", "dbImageFns": cells, "utmDb": np.arange(6.0).reshape(2, 3),
         "qImageFns": qcells, "utmQ": np.zeros((2, 2)), "numImages": 3, "numQueries": 2, "posDistThr": 25,
         "posDistSqThr": 625, "nonTrivPosDistSqThr": 100, "dbTimeStamp": np.array([1.0, 2.0, 3.0]),
         "qTimeStamp": np.array([5.0, 6.0])}
    scipy.io.savemat(tmp_path / "t.mat", {"dbStruct": s})
    d = read_dbstruct(tmp_path / "t.mat")
    assert d.db_images == ["a.jpg", "b.jpg", "c.jpg"] and d.q_images == ["q1.jpg", "q2.jpg"]
    np.testing.assert_array_equal(d.utm_db, [[0, 3], [1, 4], [2, 5]])
    assert d.q_timestamps.tolist() == [5.0, 6.0] and d.pos_dist_thr == 25


def _savemat(path, **fields):
    import scipy.io

    base = {"whichSet": "test", "dbImageFns": np.array([["a.jpg"], ["b.jpg"]], dtype=object),
            "utmDb": np.zeros((2, 2)), "qImageFns": np.array([["q.jpg"]], dtype=object), "utmQ": np.zeros((2, 1))}
    base.update(fields)
    base = {k: v for k, v in base.items() if v is not None}
    scipy.io.savemat(path, {"dbStruct": base})
    return path


@pytest.mark.parametrize(("fields", "error", "message"), [
    ({"utmQ": None}, MetadataError, "no field 'utmQ'"),
    ({"numImages": 3}, GroundTruthError, "numImages = 3 but the file list has 2 names"),
    ({"numQueries": 2}, GroundTruthError, "numQueries = 2 but the file list has 1 names"),
    ({"utmDb": np.zeros((2, 3))}, GroundTruthError, "utmDb has shape"),
    ({"utmQ": np.array([[np.nan], [1.0]])}, MetadataError, r"utmQ \(one row per image\) contain NaN or inf"),
])
def test_netvlad_mat_bad_struct(tmp_path, fields, error, message):
    path = _savemat(tmp_path / "bad.mat", **fields)
    with pytest.raises(error, match=message) as info:
        read_dbstruct(path)
    assert str(path) in str(info.value)


def test_netvlad_mat_not_a_mat_and_missing(tmp_path, image_writer):
    junk = tmp_path / "junk.mat"
    junk.write_bytes(b"\x00garbage" * 20)
    with pytest.raises(MetadataError, match="cannot read"):
        read_dbstruct(junk)
    import scipy.io

    scipy.io.savemat(tmp_path / "other.mat", {"something": np.zeros(3)})
    with pytest.raises(MetadataError, match=r"no struct variable 'dbStruct' \(variables: \['something'\]\)"):
        read_dbstruct(tmp_path / "other.mat")
    with pytest.raises(DatasetNotFoundError, match=r"absent\.mat"):
        from_netvlad_mat(tmp_path / "absent.mat", tmp_path)
    root = tmp_path / "P"
    mat, _, _ = _mat_tree(root, image_writer)
    (root / "queries_real" / "000" / "000002_pitch1_yaw1.jpg").unlink()
    with pytest.raises(DatasetNotFoundError, match=r"000002_pitch1_yaw1\.jpg"):
        from_netvlad_mat(mat, root)
