"""Scene-train on Places365-style names, score on West-Lake-format labels: the names meet (issue 13 item 3).

The old code stored ``/a/airfield`` in the checkpoint while West Lake's loader read ``airfield``, so Table 9's
scene P@K was 0 whatever the network guessed (measured 0.000 where 1.000 was right).
"""

from __future__ import annotations

import argparse
import json

import numpy as np
import pytest
import torch
from PIL import Image

from placebench.cli.main import main

pytest.importorskip("baselines.unified.localizer")

#: Places365 spellings (categories_places365.txt) and each class's colour
CLASSES = {"/a/airfield": (200, 40, 40), "/b/bakery/shop": (40, 200, 40), "/l/lake/natural": (40, 40, 200),
           "/s/street": (200, 200, 40), "/p/park": (40, 200, 200), "/c/corridor": (200, 40, 200)}


def _image(path, colour, rng, size=32):
    path.parent.mkdir(parents=True, exist_ok=True)
    arr = np.clip(np.asarray(colour)[None, None] + rng.normal(0, 12, (size, size, 3)), 0, 255).astype(np.uint8)
    Image.fromarray(arr).save(path)


def _places_tree(root, rng):
    """data/<bucket>/<name>/<n>.jpg, the train and val lists and categories_places365.txt."""
    lines = {"train": [], "val": []}
    for idx, (name, colour) in enumerate(CLASSES.items()):
        for split, n in (("train", 6), ("val", 2)):
            for k in range(n):
                rel = f"{name}/{split}{k:03d}.jpg"
                _image(root / "data" / rel.lstrip("/"), colour, rng)
                lines[split].append(f"{rel} {idx}")
    (root / "categories_places365.txt").write_text("".join(f"{n} {i}\n" for i, n in enumerate(CLASSES)))
    for split, rows in lines.items():
        (root / f"{split}.txt").write_text("\n".join(rows) + "\n")


def _west_lake_red(root, rng):
    """The red route in the West Lake format (44 database, 44 query images), labelled with plain names."""
    from placebench.datasets.manifest import get_manifest

    m = get_manifest("west_lake")
    spec = m.route("red")
    n_db, n_q = m.traverse(spec.database).count, m.traverse(spec.query).count
    plain = ["airfield", "bakery/shop", "lake/natural", "street"]  # the West Lake spelling: no /x/ bucket
    colours = [CLASSES["/a/airfield"], CLASSES["/b/bakery/shop"], CLASSES["/l/lake/natural"], CLASSES["/s/street"]]
    rows = ["traverse,file,match,scenes"]
    for kind, n in (("database", n_db), ("query", n_q)):
        for i in range(n):
            c = (i * len(plain)) // n
            _image(root / "red" / kind / f"{i:04d}.jpg", colours[c], rng)
            rows.append(f"{kind},{i:04d}.jpg,{'' if kind == 'database' else f'{i:04d}.jpg'},{plain[c]}")
    (root / spec.labels).write_text("\n".join(rows) + "\n")
    return root


def test_scene_trained_on_places_names_scores_on_west_lake_labels(tmp_path, capsys, monkeypatch):
    from baselines.reproduce import west_lake_scene_precision
    from baselines.unified.localizer import UnifiedLocalizer
    from placebench.datasets import load
    from placebench.env.core import PlaceRecognitionEnv
    from placebench.evaluation import evaluate

    monkeypatch.setenv("PLACEBENCH_CACHE", str(tmp_path / "cache"))
    rng = np.random.default_rng(0)
    places = tmp_path / "places"
    _places_tree(places, rng)
    out = tmp_path / "scene"
    assert main(["train", "scene", "--places365-list", str(places / "train.txt"), "--root", str(places / "data"),
                 "--val-list", str(places / "val.txt"), "--categories", str(places / "categories_places365.txt"),
                 "--init", "random", "--input-size", "32", "--epochs", "1", "--batch-size", "12",
                 "--no-progress", "--no-plot", "--out", str(out)]) == 0
    assert json.loads(capsys.readouterr().out)["best_epoch"] >= 1
    ckpt = out / "scene.pt"
    net = UnifiedLocalizer(ckpt, cache=False, progress=False).net.eval()
    assert net.class_names == ("airfield", "bakery/shop", "lake/natural", "street", "park", "corridor")

    wl = _west_lake_red(tmp_path / "wl", rng)
    ep = load("west_lake", root=wl, route="red")
    labels = ep.database.scene_labels
    assert labels[0] == frozenset({"airfield"})
    # what the scene branch guesses, computed here without any name handling: the top-k class names
    from baselines.unified.localizer import preprocess

    def logits_of(trav):
        with torch.no_grad():
            return torch.cat([net(preprocess(trav[i], 32)[None], scenes=True).logits for i in range(len(trav))])

    def p_at(k, logits, labels, allowed=None):
        scores = logits.clone()
        if allowed is not None:
            scores[:, [c not in allowed for c in net.class_names]] = -float("inf")
        top = scores.topk(k, dim=1).indices.tolist()
        return float(np.mean([bool({net.class_names[j] for j in row} & lab) for row, lab in zip(top, labels)]))

    # Table 9's own code path: the scene branch ranked over all of the network's classes
    args = argparse.Namespace(root=str(wl))
    job = {"route": "red", "kwargs": {"checkpoint": str(ckpt), "device": "cpu", "progress": False, "cache": False}}
    p = west_lake_scene_precision(job, args)
    db_logits = logits_of(ep.database)
    assert [p[f"scene_precision_at_{k}"] for k in (1, 3, 5)] == [p_at(k, db_logits, labels) for k in (1, 3, 5)]
    assert p["scene_precision_at_5"] > 0  # old code: 0.000 at every K, the names never met
    # and the benchmark's: guesses ranked over the database's vocabulary, scored by the environment on queries
    report = evaluate(UnifiedLocalizer(ckpt, cache=False, progress=False), PlaceRecognitionEnv(ep), progress=False)
    assert len(report) == len(ep.query)
    want = p_at(1, logits_of(ep.query), ep.query.scene_labels, set().union(*labels))
    assert report.summary["scene_precision_at_1"] == pytest.approx(want)
    assert report.summary["scene_precision_at_5"] > 0
