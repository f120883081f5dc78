"""Issue 14 item 8: `placebench data verify` never calls a broken copy usable, and fails in plain words."""

from __future__ import annotations

import json

import numpy as np
import pytest
from PIL import Image

from placebench.cli.main import main
from placebench.datasets import load
from placebench.datasets.layout import verify
from placebench.datasets.manifest import MANIFEST_PATH_ENV, manifest_path
from placebench.errors import ImageDecodeError, MetadataError, UnknownNameError
from placebench.traverse import decode_image


def test_unknown_part_is_an_error_listing_the_valid_ones(gardens_point_tree, capsys):
    (gardens_point_tree / "day_left" / "Image017.jpg").unlink()  # a broken copy
    with pytest.raises(UnknownNameError, match=r"unknown part of dataset 'gardens_point' 'day_lfet'; known: "
                                               r"day_left, day_right, night_right"):
        verify("gardens_point", gardens_point_tree, part="day_lfet", progress=False)
    # before: "usable", exit 0
    assert main(["data", "verify", "gardens_point", "--root", str(gardens_point_tree), "--part", "day_lfet"]) == 2
    out = capsys.readouterr()
    assert "usable" not in out.out and "known: day_left, day_right, night_right" in out.err
    # a valid part still checks only itself
    assert main(["data", "verify", "gardens_point", "--root", str(gardens_point_tree), "--part", "day_right",
                 "--no-decode"]) == 0


def test_route_and_label_file_parts_are_valid(west_lake_tree):
    assert verify("west_lake", west_lake_tree, part="red", decode=False, progress=False).ok
    assert verify("west_lake", west_lake_tree, part="red/labels.csv", decode=False, progress=False).ok
    with pytest.raises(UnknownNameError, match=r"known: .*blue.*red.*red/labels.csv"):
        verify("west_lake", west_lake_tree, part="green", progress=False)


def test_west_lake_labels_not_utf8_is_a_problem_not_a_crash(west_lake_tree, capsys):
    labels = west_lake_tree / "red" / "labels.csv"
    labels.write_bytes(labels.read_bytes().replace(b"street", "stra\u00dfe".encode("latin-1"), 1))
    report = verify("west_lake", west_lake_tree, decode=False, progress=False)
    assert [(p.kind, p.path) for p in report.problems] == [("labels", str(labels))]
    assert "is not UTF-8 (byte 0xdf" in report.problems[0].detail
    assert main(["data", "verify", "west_lake", "--root", str(west_lake_tree), "--no-decode"]) == 1
    assert "NOT usable" in capsys.readouterr().out
    with pytest.raises(MetadataError, match=r"labels\.csv:\d+: label file is not UTF-8"):
        load("west_lake", root=west_lake_tree, route="red")


def test_manifest_whose_loader_module_is_missing_is_not_usable(gardens_point_tree, tmp_path, monkeypatch, capsys):
    data = json.loads(manifest_path("gardens_point").read_text())
    data.update(name="gp_broken", loader="placebench.datasets.no_such_module:load_aligned")
    folder = tmp_path / "manifests"
    folder.mkdir()
    (folder / "gp_broken.json").write_text(json.dumps(data))
    monkeypatch.setenv(MANIFEST_PATH_ENV, str(folder))
    report = verify("gp_broken", gardens_point_tree, decode=False, progress=False)
    assert not report.ok
    assert [(p.kind, p.path) for p in report.problems] == [("manifest", "gp_broken.loader")]
    assert "no_such_module" in report.problems[0].detail
    assert main(["data", "verify", "gp_broken", "--root", str(gardens_point_tree), "--no-decode"]) == 1
    assert "NOT usable" in capsys.readouterr().out


def test_decompression_bomb_names_its_file_on_load(tmp_path, monkeypatch):
    path = tmp_path / "query" / "bomb.png"
    path.parent.mkdir()
    Image.fromarray(np.zeros((40, 40, 3), np.uint8)).save(path)
    monkeypatch.setattr(Image, "MAX_IMAGE_PIXELS", 100)  # 1600 pixels > 2 x the limit: Pillow refuses
    with pytest.raises(ImageDecodeError, match=r"bomb\.png.*MAX_IMAGE_PIXELS"):
        decode_image(path)
