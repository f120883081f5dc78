"""The descriptor store checks every entry it reads (issue 21, item 3): an entry holding NaN, another dataset's
descriptors copied over it, or a sidecar that does not vouch for it is recomputed, says so once naming the
file, is never used, and never blocks the runs after it."""

from __future__ import annotations

import json
import shutil
import warnings
from pathlib import Path

import numpy as np
import pytest
import torch

from baselines.descriptor_store import StaleEntryWarning
from baselines.global_descriptor import GlobalDescriptorLocalizer
from baselines.unified.localizer import UnifiedLocalizer
from placebench.errors import LocalizerError
from placebench.traverse import Traverse

SMALL = dict(weights="random", num_clusters=8, input_size=32, cluster_iterations=10, progress=False)


def traverse(n: int, seed: int, source: str) -> Traverse:
    imgs = np.random.default_rng(seed).integers(0, 256, size=(n, 24, 40, 3), dtype=np.uint8)
    return Traverse.from_function(n, lambda i: imgs[i], fingerprint_source=source, name=source)


class TinyGlobal(GlobalDescriptorLocalizer):
    name = "tiny-store"

    def __init__(self, **kwargs) -> None:
        super().__init__(resize=None, crop=None, batch_size=4, **kwargs)
        torch.manual_seed(0)
        self.net = torch.nn.Conv2d(3, 8, 3).eval()

    def describe(self, batch: torch.Tensor) -> torch.Tensor:
        return self.net(batch).mean(dim=(2, 3))


def _entry(folder: Path, name: str) -> Path:
    (path,) = sorted(folder.glob(f"{name}-*.npy"))
    return path


def _descriptors(loc) -> np.ndarray:
    """The database descriptors the localizer searches."""
    return np.array(loc._index.descriptors if loc._index is not None else loc._db)


def _build_warned(loc, db) -> list[warnings.WarningMessage]:
    with warnings.catch_warnings(record=True) as seen:
        warnings.simplefilter("always")
        loc.build(db)
    return [w for w in seen if issubclass(w.category, StaleEntryWarning)]


@pytest.mark.parametrize("make", [lambda d: UnifiedLocalizer(cache_dir=d, **SMALL),
                                  lambda d: TinyGlobal(cache=True, cache_dir=d)], ids=["unified", "global"])
def test_a_nan_entry_is_recomputed_once_and_named(tmp_path: Path, make) -> None:
    db = traverse(12, 0, "store-nan")
    first = make(tmp_path)
    first.build(db)
    good = _descriptors(first)
    path = _entry(tmp_path, first.name)
    spoiled = good.copy()
    spoiled[0] = np.nan
    np.save(path, spoiled)  # same shape and dtype: only the contents are wrong
    again = make(tmp_path)
    stale = _build_warned(again, db)
    assert len(stale) == 1 and str(path) in str(stale[0].message)
    assert again.extracted >= 12 and "descriptors" not in again.cache_hits
    np.testing.assert_array_equal(_descriptors(again), good)
    later = make(tmp_path)  # the rewritten entry serves the next run, silently
    assert _build_warned(later, db) == [] and "descriptors" in later.cache_hits


@pytest.mark.parametrize("with_sidecar", [False, True], ids=["npy-only", "npy-and-sidecar"])
def test_another_datasets_descriptors_copied_over_an_entry_are_not_used(tmp_path: Path, with_sidecar: bool) -> None:
    db_a, db_b = traverse(12, 1, "store-a"), traverse(12, 2, "store-b")
    loc = UnifiedLocalizer(cache_dir=tmp_path, **SMALL)
    loc.build(db_a)
    truth_a = _descriptors(loc)
    (entry_a,) = set(tmp_path.glob("unified-*.npy"))
    loc.build(db_b)
    (entry_b,) = set(tmp_path.glob("unified-*.npy")) - {entry_a}
    shutil.copyfile(entry_b, entry_a)
    if with_sidecar:
        shutil.copyfile(entry_b.with_suffix(".json"), entry_a.with_suffix(".json"))
    again = UnifiedLocalizer(cache_dir=tmp_path, **SMALL)
    stale = _build_warned(again, db_a)
    assert len(stale) == 1 and str(entry_a) in str(stale[0].message)
    assert ("database" if with_sidecar else "checksum") in str(stale[0].message)
    np.testing.assert_array_equal(_descriptors(again), truth_a)


def test_a_sidecar_of_another_configuration_is_refused(tmp_path: Path) -> None:
    db = traverse(9, 3, "store-config")
    loc = TinyGlobal(cache=True, cache_dir=tmp_path)
    loc.build(db)
    sidecar = _entry(tmp_path, loc.name).with_suffix(".json")
    meta = json.loads(sidecar.read_text())
    meta["config"]["resize"] = 999
    sidecar.write_text(json.dumps(meta))
    again = TinyGlobal(cache=True, cache_dir=tmp_path)
    (stale,) = _build_warned(again, db)
    assert "config" in str(stale.message) and again.extracted == 9
    sidecar.unlink()  # an entry without its sidecar is never trusted either
    third = TinyGlobal(cache=True, cache_dir=tmp_path)
    (stale,) = _build_warned(third, db)
    assert "sidecar" in str(stale.message) and third.extracted == 9


def test_non_finite_descriptors_are_never_stored(tmp_path: Path) -> None:
    db = traverse(6, 4, "store-nonfinite")
    loc = TinyGlobal(cache=True, cache_dir=tmp_path)
    with torch.no_grad():
        loc.net.bias.fill_(float("nan"))
    with pytest.raises(LocalizerError, match="database image 0 holds NaN"):
        loc.build(db)
    assert not list(tmp_path.glob("*.json"))
    with pytest.raises(LocalizerError, match="needs finite float32 descriptors"):
        loc.store_descriptors(db, np.full((6, 8), np.nan, dtype=np.float32))
