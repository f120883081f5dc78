"""Issue 14 item 12 (ground truth and manifests): every input either succeeds or raises a PlacebenchError.

Hypothesis feeds GThard/GTsoft matrices, VPR-Bench rows and files, radii, UTM positions and names, and
manifests (random JSON, valid manifests with one field replaced, random text) to the public entry points; no
other exception type may escape. Inputs are small and ``max_examples`` modest, so the file runs in seconds.
"""

from __future__ import annotations

import json
import tempfile
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from placebench.datasets import from_vpr_tutorial, from_vprbench
from placebench.datasets.importers import parse_utm_name
from placebench.datasets.manifest import get_manifest, manifest_path, parse_manifest
from placebench.errors import PlacebenchError
from placebench.ground_truth import GroundTruth
from tests import json_documents as documents

SETTINGS = settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])

#: anything a file or a caller might hold where a number or an index is expected
scalars = st.one_of(st.integers(-3, 12), st.integers(), st.floats(), st.booleans(), st.none(),
                    st.text(max_size=4), st.binary(max_size=3), st.just(np.nan), st.just(1e308))
values = st.recursive(scalars, lambda inner: st.one_of(st.lists(inner, max_size=4), st.tuples(inner, inner),
                                                        st.dictionaries(st.text(max_size=3), inner, max_size=2)),
                      max_leaves=8)


def _ok_or_typed(fn, *args, **kwargs):
    try:
        return fn(*args, **kwargs)
    except PlacebenchError:
        return None


# --- ground-truth arrays ------------------------------------------------------------------------------------
matrix_dtypes = st.sampled_from([np.bool_, np.int8, np.uint8, np.int64, np.float32, np.float64])


@SETTINGS
@given(hard=hnp.arrays(matrix_dtypes, hnp.array_shapes(min_dims=0, max_dims=3, max_side=4)),
       soft=st.one_of(st.none(), hnp.arrays(matrix_dtypes, hnp.array_shapes(min_dims=2, max_dims=2, max_side=4))))
def test_matrices(hard, soft):
    gt = _ok_or_typed(GroundTruth.from_matrix, hard, soft)
    if gt is not None:  # accepted only when every entry is 0/1, and read exactly
        assert set(np.unique(hard).tolist()) <= {0, 1}
        np.testing.assert_array_equal(gt.to_matrix(), hard.astype(bool))


@SETTINGS
@given(hard=st.lists(values, max_size=4), n_db=st.integers(-1, 6))
def test_index_lists(hard, n_db):
    gt = _ok_or_typed(GroundTruth.from_lists, hard, n_db)
    if gt is not None:
        assert gt.n_queries == len(hard) and all(((0 <= gt.positives(i)) & (gt.positives(i) < n_db)).all()
                                                 for i in range(len(hard)))


positions = hnp.arrays(np.float64, hnp.array_shapes(min_dims=1, max_dims=3, max_side=4),
                       elements=st.floats(allow_nan=True, allow_infinity=True, width=64))


@SETTINGS
@given(q=st.one_of(positions, values), db=st.one_of(positions, values), radius=st.one_of(scalars, values),
       soft=st.one_of(st.none(), scalars))
def test_radius_and_positions(q, db, radius, soft):
    gt = _ok_or_typed(GroundTruth.from_radius, q, db, radius, soft_radius=soft)
    if gt is not None:
        assert np.isfinite(float(radius)) and float(radius) > 0


@SETTINGS
@given(east=st.one_of(st.floats(), st.text(max_size=6)), north=st.one_of(st.floats(), st.text(max_size=6)),
       junk=st.text(max_size=8))
def test_utm_names(east, north, junk):
    name = f"@{east}@{north}@{junk}@.jpg"
    pos = _ok_or_typed(parse_utm_name, name)
    if pos is not None:
        assert all(np.isfinite(pos)) and max(map(abs, pos)) <= 1e9


@pytest.fixture(scope="module")
def vprbench_root(tmp_path_factory) -> Path:
    from PIL import Image

    root = tmp_path_factory.mktemp("vb_prop")
    for folder, n in (("query", 3), ("ref", 4)):
        (root / folder).mkdir()
        for i in range(n):
            Image.fromarray(np.full((4, 4, 3), i, np.uint8)).save(root / folder / f"{i}.jpg")
    return root


rows = st.one_of(st.lists(values, max_size=4), st.tuples(values, values), values)


@SETTINGS
@given(table=st.lists(rows, min_size=0, max_size=4), as_2d=st.booleans())
def test_vprbench_rows(vprbench_root, table, as_2d):
    if as_2d and table and all(isinstance(r, (list, tuple)) and len(r) == len(table[0]) for r in table):
        arr = np.empty((len(table), len(table[0])), dtype=object)
        for r, row in enumerate(table):
            for c, v in enumerate(row):
                arr[r, c] = v
    else:
        arr = np.empty(len(table), dtype=object)
        for r, row in enumerate(table):
            arr[r] = row
    np.save(vprbench_root / "ground_truth_new.npy", arr, allow_pickle=True)
    ep = _ok_or_typed(from_vprbench, vprbench_root)
    if ep is not None:
        assert ep.ground_truth.n_queries == 3 and ep.ground_truth.n_db == 4


@SETTINGS
@given(content=st.binary(max_size=200), header=st.sampled_from([b"", b"PK\x03\x04", b"\x93NUMPY\x01\x00"]))
def test_damaged_npz(vprbench_root, content, header):
    """Random bytes as a VPR_Tutorial ``GT.npz`` (read without pickle, so any bytes are safe to feed it)."""
    (vprbench_root / "GT.npz").write_bytes(header + content)
    assert _ok_or_typed(from_vpr_tutorial, vprbench_root, "ref", "query") is None


# --- manifests ----------------------------------------------------------------------------------------------
json_values = documents.json_values(text_size=8, max_leaves=10)


BASE = {name: json.loads(manifest_path(name).read_text()) for name in ("gardens_point", "west_lake", "pittsburgh30k")}
PATHS = {name: [p for p in documents.paths(m) if p] for name, m in BASE.items()}


@SETTINGS
@given(value=json_values)
def test_manifest_random_json(value):
    _ok_or_typed(parse_manifest, json.dumps(value), "<hypothesis>")


@SETTINGS
@given(text=st.text(max_size=80))
def test_manifest_random_text(text):
    _ok_or_typed(parse_manifest, text, "<hypothesis>")


@SETTINGS
@given(name=st.sampled_from(sorted(BASE)), data=st.data(),
       value=st.one_of(json_values, st.text(max_size=12).map(lambda t: "{index" + t + "}")))
def test_manifest_one_field_replaced(name, data, value):
    doc = documents.replaced(BASE[name], data.draw(st.sampled_from(PATHS[name])), value)
    m = _ok_or_typed(parse_manifest, json.dumps(doc), "<hypothesis>")
    if m is not None:
        _ok_or_typed(m.resolve_options, {})


@SETTINGS
@given(options=st.dictionaries(st.sampled_from(["query", "database", "tolerance", "route", "split", "radius",
                                                "nope"]), json_values, max_size=3),
       name=st.sampled_from(sorted(BASE)))
def test_manifest_options(options, name):
    _ok_or_typed(get_manifest(name).resolve_options, options)


@settings(max_examples=20, deadline=None)
@given(content=st.binary(max_size=120))
def test_manifest_file_bytes(content):
    from placebench.datasets.manifest import read_manifest

    with tempfile.TemporaryDirectory() as d:
        path = Path(d) / "x.json"
        path.write_bytes(content)
        _ok_or_typed(read_manifest, path)
