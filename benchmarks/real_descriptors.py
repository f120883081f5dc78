"""Real-shaped descriptors for the retrieval study: PCA-whitened NetVLAD vectors of synthetic-route images.

No trained unified network exists on this machine, so the network is issue 6's ``UnifiedLocalizer`` with
``weights="random"`` (a seeded random MobileNetV2 whose BatchNorm statistics and NetVLAD clusters are fitted
on the database images, by that localizer's own recipe) at a small input size; its raw 64 x 320 = 20,480-d
NetVLAD vectors are then PCA-whitened to 2,560 dimensions with the paper's exponent (component k scaled by
s_k^(-1/2), ``baselines.unified.pca.whitening_matrix(variant="code")``) and L2-normalised. The PCA is fitted on
``fit_rows`` database descriptors (docs/algorithms.md section 4 uses 10,000 Pitts30k images; fewer here, to fit the
2-core machine: the fit is an eigendecomposition of the ``fit_rows x fit_rows`` Gram matrix).

Database = the synthetic route's database traverse (``preset="hard"``); queries = evenly spaced frames of its
query traverse (other condition, other speed, detours included). Results are cached as .npy files.

Command (writes ``<out>/netvlad_route_db.npy`` and ``..._q.npy``)::

    python -m benchmarks.real_descriptors --out /tmp/placebench-bench --frames 10000 --queries 500
"""

from __future__ import annotations

import argparse
import json
import os
import time
from pathlib import Path

import numpy as np

from .descriptors import DescriptorSet


def _pca_whitening(x: np.ndarray, out_dim: int, fit_rows: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """(W [out_dim, D], bias [out_dim]) of the paper's whitening, fitted on ``fit_rows`` rows of ``x``."""
    from baselines.unified.pca import whitening_matrix

    rng = np.random.default_rng(seed)
    rows = np.sort(rng.choice(len(x), size=min(fit_rows, len(x)), replace=False))
    sample = np.asarray(x[rows], dtype=np.float64)
    mean = sample.mean(axis=0)
    centred = sample - mean
    gram = centred @ centred.T
    eigval, eigvec = np.linalg.eigh(gram)
    order = np.argsort(eigval)[::-1][:out_dim]
    s = np.sqrt(np.maximum(eigval[order], 0.0))  # singular values of the centred sample
    keep = s > s[0] * 1e-10
    components = (centred.T @ eigvec[:, order[keep]]) / s[keep]  # [D, d] unit columns
    return whitening_matrix(mean, components.T, s[keep], variant="code")


def netvlad_route_descriptors(
    out: str | Path,
    *,
    frames: int = 10_000,
    queries: int = 500,
    out_dim: int = 2560,
    input_size: int = 96,
    image_size: tuple[int, int] = (96, 128),
    fit_rows: int = 3000,
    seed: int = 0,
) -> DescriptorSet:
    """Compute (or load from ``out``) PCA-whitened NetVLAD descriptors of a synthetic route."""
    out = Path(out)
    db_path, q_path, meta_path = out / "netvlad_route_db.npy", out / "netvlad_route_q.npy", out / "netvlad_route.json"
    config = {
        "frames": frames,
        "queries": queries,
        "out_dim": out_dim,
        "input_size": input_size,
        "image_size": list(image_size),
        "fit_rows": fit_rows,
        "seed": seed,
        "version": 1,
    }
    if db_path.is_file() and q_path.is_file() and meta_path.is_file():
        if json.loads(meta_path.read_text()).get("config") == config:
            return DescriptorSet(np.load(db_path), np.load(q_path), "netvlad-route")

    import torch

    from baselines.retrieval import save_descriptors
    from baselines.unified.localizer import UnifiedLocalizer
    from placebench.datasets import synthetic

    if (os.cpu_count() or 1) <= 2:
        # measured on the shared 2-core machine: a 64-image forward took 0.38 s CPU with one torch thread and
        # 2.6 s with two (threads spinning at barriers under contention); frames are rendered meanwhile by the
        # localizer's prefetch thread
        torch.set_num_threads(1)
    t0 = time.perf_counter()
    episode = synthetic(preset="hard", seed=seed, num_frames=frames, image_size=image_size)
    localizer = UnifiedLocalizer(
        weights="random", input_size=input_size, sequence=False, cache=False, progress=True, seed=seed, batch_size=32
    )
    localizer.build(episode.database)
    raw_db = np.asarray(localizer._index.descriptors)  # the database descriptors it indexed (raw NetVLAD)
    picks = np.linspace(0, len(episode.query) - 1, num=min(queries, len(episode.query))).astype(int)
    raw_q = localizer._database_descriptors(episode.query.subset(picks), None)
    t_extract = time.perf_counter() - t0
    w, b = _pca_whitening(raw_db, out_dim, fit_rows, seed=123)
    w32, b32 = w.astype(np.float32), b.astype(np.float32)

    def project(x: np.ndarray) -> np.ndarray:
        y = np.asarray(x, dtype=np.float32) @ w32.T + b32
        y /= np.linalg.norm(y, axis=1, keepdims=True)
        return np.ascontiguousarray(y, dtype=np.float32)

    db, q = project(raw_db), project(raw_q)
    out.mkdir(parents=True, exist_ok=True)
    save_descriptors(db_path, db)
    save_descriptors(q_path, q)
    meta = {
        "config": config,
        "raw_dim": int(raw_db.shape[1]),
        "pca_dim": int(db.shape[1]),
        "extract_s": t_extract,
        "total_s": time.perf_counter() - t0,
        "network": localizer.config(),
    }
    meta_path.write_text(json.dumps(meta, indent=1, default=str))
    return DescriptorSet(db, q, "netvlad-route")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--out", default="/tmp/placebench-bench")
    parser.add_argument("--frames", type=int, default=10_000)
    parser.add_argument("--queries", type=int, default=500)
    parser.add_argument("--input-size", type=int, default=96)
    parser.add_argument("--fit-rows", type=int, default=3000)
    args = parser.parse_args(argv)
    ds = netvlad_route_descriptors(
        args.out, frames=args.frames, queries=args.queries, input_size=args.input_size, fit_rows=args.fit_rows
    )
    print(f"database {ds.database.shape}, queries {ds.queries.shape} -> {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
