"""Generated dataset trees (tiny images in tmp_path) for the data-layer tests."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from placebench.datasets.manifest import get_manifest


def write_image(path: Path, value: int = 0, size: tuple[int, int] = (6, 8)) -> Path:
    """A tiny RGB image whose pixels encode ``value`` (so decoded frames can be told apart)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    arr = np.zeros((*size, 3), dtype=np.uint8)
    arr[..., 0] = value % 256
    arr[..., 1] = (value // 256) % 256
    Image.fromarray(arr).save(path)
    return path


@pytest.fixture
def image_writer() -> Callable[..., Path]:
    return write_image


@pytest.fixture(scope="session")
def _gardens_point_master(tmp_path_factory: pytest.TempPathFactory) -> Path:
    m = get_manifest("gardens_point")
    root = tmp_path_factory.mktemp("gp_master") / "gp"
    for t in m.traverses:
        for i, name in enumerate(t.file_names()):
            write_image(root / t.folder / name, i)
    return root


@pytest.fixture
def gardens_point_tree(tmp_path: Path, _gardens_point_master: Path) -> Path:
    """A complete Gardens Point copy (a fresh copy per test, so tests may break it): day_left/, day_right/,
    night_right/ with Image000.jpg ... Image199.jpg; the red channel of frame i is i."""
    import shutil

    return Path(shutil.copytree(_gardens_point_master, tmp_path / "gp"))


def west_lake_labels(n_db: int, n_q: int, *, unmatched: tuple[int, ...] = ()) -> str:
    """Label CSV text: query q matches database round(q * n_db / n_q) unless listed in ``unmatched``."""
    lines = ["traverse,file,match,scenes"]
    for j in range(n_db):
        lines.append(f"database,db{j:03d}.jpg,,lake/natural;{'park' if j % 2 else 'boardwalk'}")
    for q in range(n_q):
        match = "" if q in unmatched else f"db{min(n_db - 1, round(q * n_db / n_q)):03d}.jpg"
        lines.append(f"query,q{q:03d}.jpg,{match},street")
    return "\n".join(lines) + "\n"


@pytest.fixture
def west_lake_tree(tmp_path: Path) -> Path:
    """A complete West Lake copy with the manifest's counts; query 0 of every route has no match."""
    m = get_manifest("west_lake")
    root = tmp_path / "wl"
    for r in m.routes:
        n_db, n_q = m.traverse(r.database).count, m.traverse(r.query).count
        for j in range(n_db):
            write_image(root / r.name / "database" / f"db{j:03d}.jpg", j)
        for q in range(n_q):
            write_image(root / r.name / "query" / f"q{q:03d}.jpg", q)
        (root / r.labels).write_text(west_lake_labels(n_db, n_q, unmatched=(0,)))
    return root
