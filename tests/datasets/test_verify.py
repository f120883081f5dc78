"""`verify` / `placebench data verify`: a correct generated copy passes; missing, extra, corrupt files are named."""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
import pytest

from placebench.cli import data as data_cli
from placebench.datasets.layout import verify
from placebench.datasets.manifest import get_manifest
from placebench.datasets.netvlad_mat import write_dbstruct


@pytest.fixture(autouse=True)
def _no_installed_patchnetvlad(monkeypatch):
    """Keep an installed patchnetvlad package out of these tests (verify would cross-check against it)."""
    from placebench.datasets import pittsburgh

    monkeypatch.setattr(pittsburgh, "patchnetvlad_dir", lambda explicit=None: None if explicit is None else
                        Path(explicit))


def _cli(argv: list[str]) -> int:
    parser = argparse.ArgumentParser(prog="placebench")
    data_cli.add_parser(parser.add_subparsers(dest="command"))
    args = parser.parse_args(argv)
    return int(args.func(args))


def _break(missing: Path, extra: Path, corrupt: Path) -> None:
    missing.unlink()
    extra.write_bytes(corrupt.read_bytes())
    data = corrupt.read_bytes()
    corrupt.write_bytes(data[: len(data) // 3])  # truncated image


def _kinds(report) -> dict[str, set[str]]:
    out: dict[str, set[str]] = {}
    for p in report.problems:
        out.setdefault(p.kind, set()).add(p.path)
    return out


def test_gardens_point_good_copy_verifies(gardens_point_tree, capsys):
    report = verify("gardens_point", gardens_point_tree, progress=False)
    assert report.ok, report.problems
    assert report.counts == {"day_left": (200, 200), "day_right": (200, 200), "night_right": (200, 200)}
    assert _cli(["data", "verify", "gardens_point", "--root", str(gardens_point_tree)]) == 0
    assert "is usable" in capsys.readouterr().out


def test_gardens_point_bad_copy_names_each_problem(gardens_point_tree, capsys):
    missing = gardens_point_tree / "day_left" / "Image017.jpg"
    extra = gardens_point_tree / "night_right" / "Image200.jpg"
    corrupt = gardens_point_tree / "day_right" / "Image199.jpg"
    _break(missing, extra, corrupt)
    report = verify("gardens_point", gardens_point_tree, progress=False)
    assert _kinds(report) == {"missing": {str(missing)}, "extra": {str(extra)}, "undecodable": {str(corrupt)}}
    assert report.counts["day_left"] == (199, 200)
    assert _cli(["data", "verify", "gardens_point", "--root", str(gardens_point_tree)]) == 1
    out = capsys.readouterr().out
    for path in (missing, extra, corrupt):
        assert str(path) in out
    assert "NOT usable" in out and "1 missing" in out


def test_missing_traverse_folder_and_root(gardens_point_tree, tmp_path, capsys):
    import shutil

    shutil.rmtree(gardens_point_tree / "night_right")
    report = verify("gardens_point", gardens_point_tree, progress=False)
    assert [(p.kind, p.path) for p in report.problems] == [("missing", str(gardens_point_tree / "night_right"))]
    assert "200 file(s)" in report.problems[0].detail
    # --part restricts the check
    assert verify("gardens_point", gardens_point_tree, part="day_left", progress=False).ok
    nowhere = tmp_path / "nowhere"
    assert verify("gardens_point", nowhere).problems[0].kind == "root"
    assert _cli(["data", "verify", "gardens_point", "--root", str(nowhere)]) == 1
    assert str(nowhere) in capsys.readouterr().out


def test_west_lake_good_copy_verifies(west_lake_tree):
    report = verify("west_lake", west_lake_tree, progress=False)
    assert report.ok, report.problems
    assert report.counts["blue_query"] == (85, 85) and report.counts["yellow_database"] == (58, 58)


def test_west_lake_bad_copy_names_each_problem(west_lake_tree):
    missing = west_lake_tree / "red" / "query" / "q010.jpg"
    extra = west_lake_tree / "yellow" / "database" / "stray.jpg"
    corrupt = west_lake_tree / "blue" / "database" / "db000.jpg"
    _break(missing, extra, corrupt)
    report = verify("west_lake", west_lake_tree, progress=False)
    assert _kinds(report) == {"missing": {str(missing)}, "extra": {str(extra)}, "undecodable": {str(corrupt)}}


def test_west_lake_missing_or_bad_labels(west_lake_tree):
    labels = west_lake_tree / "red" / "labels.csv"
    labels.unlink()
    report = verify("west_lake", west_lake_tree, progress=False)
    assert [(p.kind, p.path) for p in report.problems] == [("missing", str(labels))]
    assert "label file expected here" in report.problems[0].detail
    # without labels the image counts are still checked
    (west_lake_tree / "red" / "database" / "db000.jpg").unlink()
    report = verify("west_lake", west_lake_tree, part="red", progress=False)
    assert {p.kind for p in report.problems} == {"missing", "count"}
    count = next(p for p in report.problems if p.kind == "count")
    assert "43 image(s), expected 44" in count.detail
    # a label file with the wrong number of rows is a labels problem naming the file
    yellow = west_lake_tree / "yellow" / "labels.csv"
    yellow.write_text("\n".join(yellow.read_text().splitlines()[:-1]) + "\n")
    report = verify("west_lake", west_lake_tree, part="yellow", progress=False)
    assert [(p.kind, p.path) for p in report.problems] == [("labels", str(yellow))]
    assert "49 query images, expected 50" in report.problems[0].detail


def _pitts_tree(root: Path, manifest, image_writer, *, splits=None) -> None:
    """Images plus one dbStruct per split; database and query names are disjoint across splits."""
    rng = np.random.default_rng(0)
    for k, spec in enumerate(manifest.splits if splits is None else splits):
        db = [f"{k:03d}/{j:06d}_pitch1_yaw1.jpg" for j in range(spec.n_db)]
        q = [f"{k:03d}/{j:06d}_pitch2_yaw1.jpg" for j in range(spec.n_queries)]
        for j, n in enumerate(db):
            image_writer(root / n, j)
        for j, n in enumerate(q):
            image_writer(root / spec.query_folder / n, j)
        utm_db = rng.uniform(0, 100, (spec.n_db, 2)) + np.array([584000.0, 4476000.0])
        utm_q = rng.uniform(0, 100, (spec.n_queries, 2)) + np.array([584000.0, 4476000.0])
        (root / spec.mat).parent.mkdir(parents=True, exist_ok=True)
        write_dbstruct(root / spec.mat, which_set=spec.name, db_images=db, utm_db=utm_db, q_images=q, utm_q=utm_q)


def _small(name: str, n_db: int = 12, n_q: int = 7):
    m = get_manifest(name)
    return m.model_copy(update={"splits": [s.model_copy(update={"n_db": n_db, "n_queries": n_q}) for s in m.splits]})


@pytest.mark.parametrize("name", ["pittsburgh30k", "pittsburgh250k"])
def test_pittsburgh_copy_good_and_bad(name, tmp_path, image_writer):
    m = _small(name)
    root = tmp_path / name
    _pitts_tree(root, m, image_writer)
    report = verify(m, root, progress=False)
    assert report.ok, report.problems
    assert report.counts["test/database"] == (12, 12) and report.counts["test/query"] == (7, 7)
    missing = root / "000" / "000003_pitch1_yaw1.jpg"
    extra = root / "000" / "999999_pitch1_yaw1.jpg"
    corrupt = root / "queries_real" / "000" / "000002_pitch2_yaw1.jpg"
    _break(missing, extra, corrupt)
    report = verify(m, root, progress=False)
    # the image tree is shared by all Pittsburgh splits, so an extra image is a note, not a problem
    assert _kinds(report) == {"missing": {str(missing)}, "undecodable": {str(corrupt)}}
    assert [(n.kind, n.path) for n in report.notes] == [("extra", str(extra))]


def test_pittsburgh_missing_mat_and_wrong_counts(tmp_path, image_writer):
    m = _small("pittsburgh30k")
    root = tmp_path / "p"
    _pitts_tree(root, m, image_writer)
    (root / "datasets" / "pitts30k_val.mat").unlink()
    report = verify(m, root, progress=False)
    assert [(p.kind, p.part) for p in report.problems] == [("missing", "val/mat")]
    assert "pitts30k_val.mat" in report.problems[0].path
    assert verify(m, root, part="test", progress=False).ok
    # the real manifest expects 10,000 / 6,816 for test: a copy with other counts is refused, saying so
    report = verify("pittsburgh30k", root, part="test", progress=False)
    assert len(report.problems) == 1 and "expected 10000 and 6816" in report.problems[0].detail


@pytest.mark.slow
@pytest.mark.parametrize("name", ["pittsburgh30k", "pittsburgh250k"])
def test_pittsburgh_full_size_test_split(name, tmp_path, image_writer):
    m = get_manifest(name)
    test = m.split("test")
    root = tmp_path / name
    _pitts_tree(root, m, image_writer, splits=[test])
    report = verify(name, root, part="test", progress=False)
    assert report.ok, report.problems[:5]
    assert report.counts["test/database"] == (test.n_db, test.n_db)


def test_verify_reports_the_mode_of_a_16_bit_image(gardens_point_tree, capsys):
    """Issue 21, item 4: ``data verify`` says which images are 16-bit (and that they are scaled to 8 bits),
    and refuses images whose pixels have no fixed range."""
    from PIL import Image

    sixteen = gardens_point_tree / "day_left" / "Image005.jpg"
    sixteen.unlink()
    Image.fromarray(np.full((6, 8), 40000, np.uint16)).save(sixteen, format="PNG")
    floats = gardens_point_tree / "day_left" / "Image006.jpg"
    floats.unlink()
    Image.fromarray(np.full((6, 8), 0.5, np.float32)).save(floats, format="TIFF")
    report = verify("gardens_point", gardens_point_tree, part="day_left", progress=False)
    assert _kinds(report) == {"undecodable": {str(floats)}}
    assert "mode F" in report.problems[0].detail
    assert [(n.kind, n.path) for n in report.notes] == [("mode", str(sixteen))]
    assert "I;16 (16-bit grayscale): scaled to 8 bits" in report.notes[0].detail
    assert _cli(["data", "verify", "gardens_point", "--root", str(gardens_point_tree), "--part", "day_left"]) == 1
    out = capsys.readouterr().out
    assert "16-bit grayscale" in out and str(sixteen) in out


def test_tqdm_disable_silences_the_decode_bar(gardens_point_tree, capsys, monkeypatch):
    """Issue 21, item 12: ``TQDM_DISABLE=1`` silences verify's decoding bar even with progress on."""
    monkeypatch.setenv("TQDM_DISABLE", "1")
    assert verify("gardens_point", gardens_point_tree, part="day_left", progress=True).ok
    assert "decoding" not in capsys.readouterr().err
    monkeypatch.setenv("TQDM_DISABLE", "0")
    verify("gardens_point", gardens_point_tree, part="day_left", progress=True)
    assert "decoding" in capsys.readouterr().err  # the bar the variable silenced


def test_a_newline_in_a_file_name_is_shown_escaped(gardens_point_tree, capsys):
    """Issue 21, item 12: a file name holding a newline (or an escape) is one escaped table cell."""
    odd = gardens_point_tree / "day_left" / "Image017\n\x1b[2J.jpg"
    (gardens_point_tree / "day_left" / "Image017.jpg").rename(odd)
    assert _cli(["data", "verify", "gardens_point", "--root", str(gardens_point_tree), "--part", "day_left"]) == 1
    out = capsys.readouterr().out
    assert "\x1b" not in out and "Image017\\n\\x1b[2J.jpg" in out
    assert all(not line.startswith("\x1b") and "[2J.jpg" not in line.split("\\x1b")[0] for line in out.splitlines())
