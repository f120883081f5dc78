"""``placebench data preview synthetic --preset hard --out grid.png``: a contact sheet of aligned frames.

Each cell pair shows a query frame next to the database frame its ground truth points to (the positive
nearest in position), with indices, speed ratio, positive range and scene labels; query frames on a detour
are shown next to the nearest database frame, marked "no positive". Previewers are data
(:data:`PREVIEWERS`: dataset name -> episode builder), so another generated dataset adds one entry.
"""

from __future__ import annotations

import argparse
import json
import os
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from placebench.atomic import atomic_path
from placebench.episode_data import EpisodeData
from placebench.errors import SyntheticConfigError


def _synthetic(args: argparse.Namespace, overrides: dict[str, Any]) -> EpisodeData:
    from placebench.datasets import synthetic

    return synthetic(args.preset, seed=args.seed, num_frames=args.num_frames, image_size=tuple(args.image_size),
                     **overrides)


#: dataset name -> builder(args, overrides) of the episode to preview
PREVIEWERS: dict[str, Callable[[argparse.Namespace, dict[str, Any]], EpisodeData]] = {"synthetic": _synthetic}


def add_parser(subparsers: argparse._SubParsersAction) -> argparse.ArgumentParser:
    p = subparsers.add_parser("preview", help="contact sheet of aligned query/database frames (synthetic route)",
                              description="Render a contact sheet of query frames next to their ground-truth "
                                          "database frames.")
    p.add_argument("dataset", choices=sorted(PREVIEWERS), help="the generated dataset to preview")
    p.add_argument("--preset", default="hard", help="synthetic preset: easy, hard or assistive (default hard)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--num-frames", type=int, default=300, help="database frames (default 300)")
    p.add_argument("--image-size", type=int, nargs=2, default=(168, 224), metavar=("H", "W"))
    p.add_argument("--pairs", type=int, default=8, help="query/database pairs on the sheet (default 8)")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="override a parameter, VALUE as JSON if it parses (e.g. --set query__season='\"winter\"' "
                        "or --set alias_prob=0.5); repeatable")
    p.add_argument("--out", required=True, type=Path, help="PNG file to write")
    p.set_defaults(func=run)
    return p


def parse_overrides(items: list[str]) -> dict[str, Any]:
    """``["a=1", "query__season=winter"]`` -> ``{"a": 1, "query__season": "winter"}`` (JSON where it parses)."""
    out: dict[str, Any] = {}
    for item in items:
        key, sep, raw = item.partition("=")
        if not sep or not key:
            raise SyntheticConfigError(f"--set expects KEY=VALUE, got {item!r}")
        try:
            value = json.loads(raw)
        except json.JSONDecodeError:
            value = raw
        out[key] = tuple(value) if isinstance(value, list) else value
    return out


def choose_pairs(ep: EpisodeData, n: int) -> list[tuple[int, int, bool]]:
    """``n`` (query, database, has_positive) triples spread along the query, one detour frame if any."""
    n_q = len(ep.query)
    gt = ep.ground_truth
    has = gt.has_positive()
    qs = list(np.linspace(0, n_q - 1, max(1, n)).round().astype(int))
    missing = np.flatnonzero(~has)
    if missing.size and not any(not has[q] for q in qs):
        qs[len(qs) // 2] = int(missing[missing.size // 2])
    qpos, dpos = ep.query.positions, ep.database.positions
    out = []
    for q in sorted(set(qs)):
        pos = gt.positives(q)
        cands = pos if pos.size else np.arange(len(ep.database))
        if qpos is not None and dpos is not None:
            d = int(cands[np.argmin(np.linalg.norm(dpos[cands] - qpos[q], axis=1))])
        else:
            d = int(cands[cands.size // 2])
        out.append((int(q), d, bool(pos.size)))
    return out


def contact_sheet(ep: EpisodeData, out: str | os.PathLike[str], *, pairs: int = 8, title: str | None = None) -> Path:
    """Write the contact sheet PNG of ``ep`` to ``out`` (atomically) and return its path; every label is
    drawn as plain text (:data:`placebench.display.PLAIN_TEXT`: a ``$`` in a name is not mathtext)."""
    import matplotlib

    from placebench.display import PLAIN_TEXT

    matplotlib.use("Agg")
    with matplotlib.rc_context(PLAIN_TEXT):
        return _contact_sheet(ep, out, pairs=pairs, title=title)


def _contact_sheet(ep: EpisodeData, out: str | os.PathLike[str], *, pairs: int, title: str | None) -> Path:
    import matplotlib.pyplot as plt

    chosen = choose_pairs(ep, pairs)
    per_row = 2
    rows = int(np.ceil(len(chosen) / per_row))
    h, w = ep.query[0].shape[:2]
    cell_w = 3.2
    fig, axes = plt.subplots(rows, 2 * per_row, figsize=(2 * per_row * cell_w, rows * cell_w * h / w + rows * 0.9),
                             squeeze=False)
    q_scenes, d_scenes = ep.query.scene_labels, ep.database.scene_labels
    ratio = ep.query.metadata["speed_ratio"].to_numpy() if "speed_ratio" in ep.query.metadata else None
    for ax in axes.ravel():
        ax.axis("off")
    for k, (q, d, has) in enumerate(chosen):
        ax_q, ax_d = axes[k // per_row, 2 * (k % per_row)], axes[k // per_row, 2 * (k % per_row) + 1]
        ax_q.imshow(ep.query[q])
        ax_d.imshow(ep.database[d])
        pos = ep.ground_truth.positives(q)
        speed = f"  v={ratio[q]:.2f}x" if ratio is not None else ""
        ax_q.set_title(f"query {q}{speed}\n{', '.join(sorted(q_scenes[q])) if q_scenes else ''}", fontsize=8)
        gt_text = f"positives {pos[0]}..{pos[-1]}" if has else "NO positive (detour)"
        ax_d.set_title(f"database {d}  [{gt_text}]\n{', '.join(sorted(d_scenes[d])) if d_scenes else ''}",
                       fontsize=8, color="black" if has else "firebrick")
    fig.suptitle(title or f"{ep.name}: query (left) vs ground-truth database frame (right)", fontsize=10)
    fig.tight_layout()
    out = Path(out)
    try:
        with atomic_path(out, suffix=".png") as tmp:
            fig.savefig(tmp, dpi=110, format="png")
    finally:
        plt.close(fig)
    return out


def run(args: argparse.Namespace) -> int:
    if args.pairs < 1:
        raise SyntheticConfigError(f"--pairs must be >= 1, got {args.pairs}")
    ep = PREVIEWERS[args.dataset](args, parse_overrides(args.set))
    path = contact_sheet(ep, args.out, pairs=args.pairs,
                         title=f"{ep.name} (seed {args.seed}): query (left) vs ground-truth database frame (right)")
    print(f"wrote {path}")
    return 0
