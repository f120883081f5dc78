"""Manifest schema: the built-in manifests validate; bad manifests fail with ManifestError naming the field."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from placebench.datasets import manifest as mf
from placebench.errors import DatasetOptionError, ManifestError, PlacebenchError, UnknownNameError

BUILTIN = ["gardens_point", "pittsburgh30k", "pittsburgh250k", "west_lake"]


def _builtin_dir() -> Path:
    d = mf.builtin_manifest_dir()
    assert d is not None
    return d


_MANIFEST_FILES = sorted(p.stem for p in (mf.builtin_manifest_dir() or Path("/nonexistent")).glob("*.json"))


def test_the_four_datasets_have_manifests():
    assert set(BUILTIN) <= set(_MANIFEST_FILES)


@pytest.mark.parametrize("name", _MANIFEST_FILES)  # every shipped manifest, the synthetic route's too
def test_builtin_manifest_validates(name):
    path = _builtin_dir() / f"{name}.json"
    m = mf.read_manifest(path)
    assert m.name == name and m.schema_version == mf.SCHEMA_VERSION
    # the loader and layout named by the manifest resolve to functions
    assert callable(mf.resolve_callable(m.loader, what="loader"))
    assert callable(mf.resolve_callable(m.layout, what="layout"))
    # every option default passes its own check; the defaults resolve
    assert set(m.resolve_options({})) == set(m.options)


def test_builtin_facts():
    gp = mf.get_manifest("gardens_point")
    assert [t.name for t in gp.traverses] == ["day_left", "day_right", "night_right"]
    assert all(t.count == 200 and t.file_names()[0] == "Image000.jpg" and t.file_names()[-1] == "Image199.jpg"
               for t in gp.traverses)
    assert gp.resolve_options({}) == {"query": "day_left", "database": "day_right", "tolerance": 5}
    assert gp.ground_truth.tolerance == 5 and gp.ground_truth.also_report == [3] and gp.frame_aligned
    p30 = mf.get_manifest("pittsburgh30k")
    test = p30.split("test")
    assert (test.n_db, test.n_queries) == (10000, 6816) and test.patchnetvlad is not None
    assert p30.ground_truth.radius_m == 25 and p30.ground_truth.training_radius_m == 10
    assert [s.name for s in p30.splits] == ["train", "val", "test"]
    assert [s.name for s in mf.get_manifest("pittsburgh250k").splits] == ["test"]
    wl = mf.get_manifest("west_lake")
    counts = {r.name: (wl.traverse(r.database).count, wl.traverse(r.query).count) for r in wl.routes}
    assert counts == {"red": (44, 44), "yellow": (58, 50), "blue": (54, 85)}
    assert wl.resolve_options({"route": "blue"}) == {"route": "blue", "tolerance": 5}


def test_list_manifests_has_the_builtins():
    names = [m.name for m in mf.list_manifests()]
    assert set(BUILTIN) <= set(names) and names == sorted(names)


def _minimal() -> dict:
    return json.loads(json.dumps({
        "schema_version": 1, "name": "tiny", "title": "t", "description": "d", "citation": "c", "license": "l",
        "url": "u", "download": "dl", "loader": "placebench.datasets.gardens_point:load_aligned",
        "sequential": True, "frame_aligned": True,
        "traverses": [{"name": "a", "folder": "a", "pattern": "{index}.png", "count": 3},
                      {"name": "b", "folder": "b", "pattern": "{index}.png", "count": 3}],
        "ground_truth": {"rule": "tolerance", "tolerance": 1, "reference": "frame_index"},
        "options": {"query": {"type": "str", "default": "a", "choices": ["a", "b"], "description": "q"},
                    "database": {"type": "str", "default": "b", "choices": ["a", "b"], "description": "d"},
                    "tolerance": {"type": "int", "default": 1, "description": "t"}},
    }))


def test_minimal_manifest_parses():
    m = mf.parse_manifest(json.dumps(_minimal()))
    assert m.traverse("a").file_names() == ["0.png", "1.png", "2.png"]


@pytest.mark.parametrize(("edit", "field"), [
    (lambda d: d.update(colour="red"), "colour"),                                     # unknown top-level field
    (lambda d: d["traverses"][0].update(frames=3), "traverses.0.frames"),            # unknown nested field
    (lambda d: d["traverses"][0].update(count="3"), "traverses.0.count"),            # string for int (strict)
    (lambda d: d["traverses"][0].update(count=3.0), "traverses.0.count"),            # float for int (strict)
    (lambda d: d.update(sequential="yes"), "sequential"),                            # string for bool
    (lambda d: d["traverses"][0].update(count=0), "traverses.0.count"),              # not positive
    (lambda d: d["traverses"][0].update(pattern="img.png"), "traverses.0.pattern"),  # no {index}
    (lambda d: d["traverses"][0].update(folder="../x"), "traverses.0.folder"),       # escapes the root
    (lambda d: d.update(loader="not a callable"), "loader"),
    (lambda d: d.update(name="Bad-Name"), "name"),
    (lambda d: d["ground_truth"].update(rule="magic"), "ground_truth"),
    (lambda d: d["ground_truth"].update(tolerance=-1), "ground_truth.tolerance.tolerance"),
    (lambda d: d["options"]["tolerance"].update(default="5"), "options.tolerance"),  # default of wrong type
    (lambda d: d["options"]["query"].update(choices=["a", "zzz"]), "zzz"),            # choice is no traverse
    (lambda d: d["traverses"].append(dict(d["traverses"][0])), "unique"),             # duplicate traverse
    (lambda d: d.pop("title"), "title"),                                              # missing field
])
def test_bad_manifest_names_the_field(edit, field):
    data = _minimal()
    edit(data)
    with pytest.raises(ManifestError) as info:
        mf.parse_manifest(json.dumps(data), "tiny.json")
    assert field in str(info.value) and "tiny.json" in str(info.value)
    assert isinstance(info.value, PlacebenchError) and isinstance(info.value, ValueError)


def test_unsupported_schema_version_and_bad_json():
    data = _minimal()
    data["schema_version"] = 2
    with pytest.raises(ManifestError, match="schema_version 2 is not supported"):
        mf.parse_manifest(json.dumps(data))
    with pytest.raises(ManifestError, match="not valid JSON"):
        mf.parse_manifest("{nope")


def test_file_name_must_match_name(tmp_path):
    p = tmp_path / "other.json"
    p.write_text(json.dumps(_minimal()))
    with pytest.raises(ManifestError, match=r"tiny\.json"):
        mf.read_manifest(p)


def test_extra_manifest_dir_from_environment(tmp_path, monkeypatch):
    (tmp_path / "tiny.json").write_text(json.dumps(_minimal()))
    monkeypatch.setenv(mf.MANIFEST_PATH_ENV, str(tmp_path))
    assert mf.get_manifest("tiny").title == "t"
    assert "tiny" in [m.name for m in mf.list_manifests()]
    # a second definition of a built-in name is refused, naming both files
    dup = json.loads((_builtin_dir() / "gardens_point.json").read_text())
    (tmp_path / "gardens_point.json").write_text(json.dumps(dup))
    with pytest.raises(ManifestError, match="defined twice"):
        mf.list_manifests()


def test_invalid_manifest_in_search_path_fails_loudly(tmp_path, monkeypatch):
    data = _minimal()
    data["extra_field"] = 1
    (tmp_path / "tiny.json").write_text(json.dumps(data))
    monkeypatch.setenv(mf.MANIFEST_PATH_ENV, str(tmp_path))
    with pytest.raises(ManifestError, match="extra_field"):
        mf.get_manifest("gardens_point")


def test_unknown_dataset_lists_known_names():
    with pytest.raises(UnknownNameError) as info:
        mf.get_manifest("gardens_pont")
    assert "gardens_point" in str(info.value) and isinstance(info.value, KeyError)


def test_resolve_options_errors():
    m = mf.get_manifest("gardens_point")
    with pytest.raises(DatasetOptionError, match=r"no option 'traverse'.*database, query, tolerance"):
        m.resolve_options({"traverse": "x"})
    with pytest.raises(DatasetOptionError, match="one of"):
        m.resolve_options({"query": "day_middle"})
    with pytest.raises(DatasetOptionError, match="must be a int"):
        m.resolve_options({"tolerance": "5"})
    with pytest.raises(DatasetOptionError, match="must be a int"):
        m.resolve_options({"tolerance": True})
    p = mf.get_manifest("pittsburgh30k")
    assert p.resolve_options({"radius": 10})["radius"] == 10.0  # int accepted for float
    assert p.resolve_options({})["patchnetvlad_dir"] is None
    import numpy as np

    resolved = m.resolve_options({"tolerance": np.int64(3)})  # numpy scalars from configs are accepted
    assert resolved["tolerance"] == 3 and type(resolved["tolerance"]) is int
    with pytest.raises(DatasetOptionError, match="must be a int"):
        m.resolve_options({"tolerance": 2.5})


def test_resolve_callable_errors():
    with pytest.raises(ManifestError, match="cannot be imported"):
        mf.resolve_callable("placebench.no_such_module:f", what="loader")
    with pytest.raises(ManifestError, match="has no function 'nope'"):
        mf.resolve_callable("placebench.datasets.manifest:nope", what="loader")


def test_docstring_example_manifest_parses():
    doc = mf.__doc__
    start = doc.index("Minimal example")
    m = mf.parse_manifest(doc[doc.index("{", start):].strip())  # the example closes the docstring
    assert m.name == "my_route" and m.traverse("night").file_names()[99] == "0099.png"
