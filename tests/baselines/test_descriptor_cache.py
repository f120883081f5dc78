"""The descriptor cache under concurrent workers (a file lock around compute-and-write) and the sharded
extraction protocol of the global-descriptor localizers (``extract`` / ``store_descriptors``)."""

from __future__ import annotations

import threading
from pathlib import Path

import numpy as np
import pytest
import torch

import baselines.descriptor_cache as dc
from baselines.global_descriptor import GlobalDescriptorLocalizer
from baselines.unified.localizer import UnifiedLocalizer
from placebench.errors import LocalizerError
from placebench.traverse import Traverse


class _SpyFcntl:
    """``fcntl`` with ``flock`` recording which lock file each call takes (then taking it for real)."""

    def __init__(self, real, on_lock=None) -> None:
        self._real, self.on_lock, self.locked = real, on_lock, []
        self.LOCK_EX = real.LOCK_EX

    def flock(self, fd: int, op: int) -> None:
        import os

        name = Path(os.readlink(f"/proc/self/fd/{fd}")).name
        self.locked.append(name)
        if self.on_lock is not None:
            self.on_lock(name)
        self._real.flock(fd, op)


needs_flock = pytest.mark.skipif(dc.fcntl is None or not Path("/proc/self/fd").is_dir(),
                                 reason="needs fcntl.flock and /proc (Linux)")


@needs_flock
def test_second_caller_waits_for_the_first_and_reads_its_entry(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    entry = tmp_path / "entry.npy"
    computed: list[str] = []
    first_computing, second_at_lock, go = threading.Event(), threading.Event(), threading.Event()
    spy = _SpyFcntl(dc.fcntl, on_lock=lambda name: second_at_lock.set()
                    if threading.current_thread().name == "second" else None)
    monkeypatch.setattr(dc, "fcntl", spy)

    def load():
        return np.load(entry) if entry.is_file() else None

    def compute(who: str):
        computed.append(who)
        first_computing.set()
        assert go.wait(30)
        np.save(entry, np.arange(3.0))
        return np.arange(3.0)

    results: dict[str, np.ndarray] = {}
    a = threading.Thread(target=lambda: results.__setitem__("first", dc.load_or_compute(entry, load,
                                                                                           lambda: compute("first"))),
                         name="first")
    b = threading.Thread(target=lambda: results.__setitem__("second", dc.load_or_compute(entry, load,
                                                                                            lambda: compute("second"))),
                         name="second")
    a.start()
    assert first_computing.wait(30)
    b.start()
    assert second_at_lock.wait(30)  # the second caller is at the lock while the first computes
    go.set()
    a.join(30)
    b.join(30)
    assert computed == ["first"]
    assert np.array_equal(results["second"], np.arange(3.0)) and spy.locked == [".entry.npy.lock"] * 2


SMALL = dict(weights="random", num_clusters=8, input_size=32, cluster_iterations=10, progress=False)


def random_traverse(n: int, seed: int, source: str) -> Traverse:
    imgs = np.random.default_rng(seed).integers(0, 256, size=(n, 24, 40, 3), dtype=np.uint8)
    return Traverse.from_function(n, lambda i: imgs[i], fingerprint_source=source, name=source)


@needs_flock
def test_unified_fits_and_extracts_under_the_cache_lock(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    spy = _SpyFcntl(dc.fcntl)
    monkeypatch.setattr(dc, "fcntl", spy)
    UnifiedLocalizer(cache_dir=tmp_path, **SMALL).build(random_traverse(12, 0, "db-lock"))
    kinds = sorted(name.split("-")[0] for name in spy.locked)
    assert kinds == [".clusters", ".unified"]


def test_unified_extract_in_shards_equals_build(tmp_path: Path) -> None:
    db = random_traverse(10, 1, "db-shards")
    loc = UnifiedLocalizer(cache_dir=tmp_path / "a", batch_size=4, **SMALL)
    assert loc.extract(db, []).shape == (0, loc.net.descriptor_dim)
    parts = np.concatenate([loc.extract(db, range(0, 4)), loc.extract(db, range(4, 10))])
    path = loc.store_descriptors(db, parts)
    again = UnifiedLocalizer(cache_dir=tmp_path / "a", batch_size=4, **SMALL)
    again.build(db)
    assert again.extracted == 0 and "descriptors" in again.cache_hits
    plain = UnifiedLocalizer(cache=False, batch_size=4, **SMALL)
    plain.build(db)
    assert np.array_equal(np.load(path), plain._database_descriptors(db, None))
    with pytest.raises(LocalizerError, match="float32 descriptors of shape"):
        loc.store_descriptors(db, parts[:3])
    with pytest.raises(LocalizerError, match="needs the descriptor cache"):
        plain.store_descriptors(db, parts)


class TinyGlobal(GlobalDescriptorLocalizer):
    """A seeded 3 -> 8 convolution + average pooling: a global-descriptor localizer small enough for tests."""

    name = "tiny-global"

    def __init__(self, **kwargs) -> None:
        super().__init__(resize=None, crop=None, batch_size=3, **kwargs)
        torch.manual_seed(0)
        self.net = torch.nn.Conv2d(3, 8, 3).eval()

    def describe(self, batch: torch.Tensor) -> torch.Tensor:
        return self.net(batch).mean(dim=(2, 3))


def test_global_descriptor_cache_and_protocol(tmp_path: Path) -> None:
    db = random_traverse(8, 2, "db-global")
    plain = TinyGlobal()
    plain.build(db)
    assert plain.extracted == 8 and not list(tmp_path.iterdir())
    shards = np.concatenate([plain.extract(db, range(0, 3)), plain.extract(db, range(3, 8))])
    assert np.array_equal(shards, plain._db)
    with pytest.raises(LocalizerError, match="needs cache=True"):
        plain.store_descriptors(db, shards)
    cached = TinyGlobal(cache=True, cache_dir=tmp_path)
    path = cached.store_descriptors(db, shards)
    assert path.parent == tmp_path and path.name.startswith("tiny-global-")
    reader = TinyGlobal(cache=True, cache_dir=tmp_path)
    reader.build(db)
    assert reader.extracted == 0 and np.array_equal(reader._db, plain._db)
    other = random_traverse(8, 3, "db-global-2")  # another database: another entry, extracted
    reader.build(other)
    assert reader.extracted == 8 and len(list(tmp_path.glob("tiny-global-*.npy"))) == 2
    with pytest.raises(LocalizerError, match="with 8 rows"):
        cached.store_descriptors(db, shards[:2])
    path.write_bytes(b"torn")  # a damaged entry is recomputed, never trusted
    fresh = TinyGlobal(cache=True, cache_dir=tmp_path)
    fresh.build(db)
    assert fresh.extracted == 8 and np.array_equal(fresh._db, plain._db)


def test_concurrent_global_builds_extract_once(tmp_path: Path) -> None:
    db = random_traverse(9, 4, "db-concurrent")
    locs = [TinyGlobal(cache=True, cache_dir=tmp_path) for _ in range(2)]
    threads = [threading.Thread(target=loc.build, args=(db,)) for loc in locs]
    for t in threads:
        t.start()
    for t in threads:
        t.join(60)
    assert sorted(loc.extracted for loc in locs) == [0, 9]
    assert np.array_equal(locs[0]._db, locs[1]._db)
