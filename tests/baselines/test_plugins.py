"""A third-party localizer joins through the entry-point group ``placebench.localizers`` alone.

The test writes a tiny installed package into ``tmp_path`` (the module plus a ``*.dist-info`` with
``entry_points.txt``, exactly what ``pip install`` leaves behind), puts it on ``sys.path``, and shows the
localizer in ``placebench localizers list`` and running with ``placebench run``. The plugin's code is read
from the README, so the README's example is what is tested.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from placebench.cli.main import main
from placebench.registry import available_localizers, create_localizer
from placebench.report import Report
from placebench.testing import check_localizer

README = Path(__file__).resolve().parents[2] / "README.md"


def _readme_plugin() -> str:
    """The plugin module exactly as the README shows it (the python block starting ``# my_plugin/__init__.py``)."""
    text = README.read_text(encoding="utf-8")
    start = text.index("```python\n# my_plugin/__init__.py\n") + len("```python\n")
    return text[start:text.index("```", start)]


def _install_plugin(site: Path) -> None:
    """What ``pip install`` of a package declaring the entry point leaves in site-packages."""
    (site / "tiny_thumbs_plugin").mkdir(parents=True)
    (site / "tiny_thumbs_plugin" / "__init__.py").write_text(_readme_plugin())
    info = site / "tiny_thumbs_plugin-0.1.dist-info"
    info.mkdir()
    (info / "METADATA").write_text("Metadata-Version: 2.1\nName: tiny-thumbs-plugin\nVersion: 0.1\n")
    (info / "entry_points.txt").write_text("[placebench.localizers]\ntiny-thumbs = tiny_thumbs_plugin:TinyThumbs\n")
    (info / "RECORD").write_text("")


def _vprbench_tree(root: Path, n: int = 12) -> Path:
    """A VPR-Bench folder: ref/ and query/ (the same places, re-lit and noisy) and ground_truth_new.npy."""
    rng = np.random.default_rng(0)
    for name in ("ref", "query"):
        (root / name).mkdir(parents=True)
    for i in range(n):
        place = rng.integers(0, 256, size=(32, 48, 3)).astype(np.float64)
        Image.fromarray(place.astype(np.uint8)).save(root / "ref" / f"{i}.png")
        query = np.clip(0.9 * place + 15 + rng.normal(0, 8, place.shape), 0, 255).astype(np.uint8)
        Image.fromarray(query).save(root / "query" / f"{i}.png")
    gt = np.empty((n, 2), dtype=object)
    for i in range(n):
        gt[i, 0], gt[i, 1] = i, [i]
    np.save(root / "ground_truth_new.npy", gt, allow_pickle=True)
    return root


@pytest.fixture
def plugin_site(tmp_path, monkeypatch) -> Path:
    site = tmp_path / "site-packages"
    _install_plugin(site)
    monkeypatch.syspath_prepend(str(site))
    return site


def test_plugin_is_listed_with_its_distribution(plugin_site, capsys) -> None:
    assert "tiny-thumbs" in available_localizers()
    assert main(["localizers", "list", "--describe"]) == 0
    out = capsys.readouterr().out
    row = next(line for line in out.splitlines() if line.startswith("tiny-thumbs"))
    assert "tiny_thumbs_plugin:TinyThumbs" in row and "tiny-thumbs-plugin" in row
    assert len(_readme_plugin().strip().splitlines()) <= 12  # "the ten lines it takes" (+ a path comment)


def test_plugin_runs_with_placebench_run_and_writes_a_report(plugin_site, tmp_path, capsys) -> None:
    tree = _vprbench_tree(tmp_path / "data")
    out = tmp_path / "run"
    rc = main(["run", "tiny-thumbs", "--env", "placebench/VPRBench-v0", "--env-arg", f"root={json.dumps(str(tree))}",
               "--out", str(out), "--no-progress"])
    assert rc == 0
    assert "tiny-thumbs on placebench/VPRBench-v0" in capsys.readouterr().out
    report = Report.load(out)
    assert report.localizer == "tiny-thumbs" and len(report) == 12
    assert report.summary["precision"] == 1.0  # the plugin really ran: every re-lit place is found


def test_plugin_passes_check_localizer(plugin_site, tmp_path) -> None:
    from placebench.datasets import from_vprbench

    facts = check_localizer(create_localizer("tiny-thumbs"), from_vprbench(_vprbench_tree(tmp_path / "d")))
    assert facts["precision"] == 1.0


def test_without_the_plugin_the_name_is_unknown_and_listed() -> None:
    from placebench.errors import UnknownNameError

    with pytest.raises(UnknownNameError, match=r"known: .*pixel-nn"):
        create_localizer("tiny-thumbs")
