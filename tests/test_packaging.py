"""Packaging: the wheel carries the dataset manifests (placebench/_manifests) and the console script."""

from __future__ import annotations

import importlib.util
import json
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
BUILTIN = ("gardens_point", "pittsburgh30k", "pittsburgh250k", "west_lake")


def test_manifests_found_from_source_tree():
    from placebench.datasets.manifest import builtin_manifest_dir

    d = builtin_manifest_dir()
    assert d is not None and all((d / f"{n}.json").is_file() for n in BUILTIN)


@pytest.mark.skipif(importlib.util.find_spec("hatchling") is None, reason="hatchling (the build backend, in the "
                    "[dev] extra) is not installed, and tests never download it")
def test_wheel_contains_manifests(tmp_path):
    out = tmp_path / "wheel"
    subprocess.run([sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation", "--no-index", "-q",
                    "-w", str(out), str(ROOT)], check=True, capture_output=True, timeout=300)
    wheels = list(out.glob("placebench-*.whl"))
    assert len(wheels) == 1
    with zipfile.ZipFile(wheels[0]) as zf:
        names = set(zf.namelist())
        for n in BUILTIN:
            member = f"placebench/_manifests/{n}.json"
            assert member in names, f"{member} missing from {wheels[0].name}"
            assert json.loads(zf.read(member))["name"] == n
        assert "placebench/datasets/manifest.py" in names
        entry_points = next(n for n in names if n.endswith(".dist-info/entry_points.txt"))
        assert "placebench = placebench.cli.main:main" in zf.read(entry_points).decode()
