"""``placebench reproduce``: run the paper's configurations on your local datasets, paper numbers beside ours.

::

    placebench reproduce gardens-point --root DIR --checkpoint UNIFIED.pt [--alexnet-weights FILE]
    placebench reproduce pittsburgh30k --root DIR --checkpoint A.pt [--checkpoint B.pt ...]
                                       [--imagenet-checkpoint MBV2STAR.pt]
    placebench reproduce west-lake     --root DIR --checkpoint UNIFIED.pt
        [--out DIR] [--device cpu|cuda] [--skip-missing] [--no-progress]

What each target runs (the numbers it prints beside ours are docs/algorithms.md section 10, i.e. Cheng et al.,
IEEE Access 2020):

- ``gardens-point`` (Table 11): query ``day_left`` vs database ``day_right``, scored at tolerance 5 and
  re-scored at 3 from the same answers. "Ours" = ``unified`` with the checkpoint (cone sequence matching,
  each frame's top-1 hit counted: ``cone_hits=1``, the authors' counting, docs/algorithms.md section 6)
  run with ``mu = 0``, so it answers every frame with its best match and the uniqueness ratio as confidence:
  precision, paper recall ``TP/(TP+FN)`` and paper F1 at the paper's operating point ``mu = 1.2`` (read
  off those answers by keeping ``ratio > 1.2``: exactly a ``mu = 1.2`` run), plus the best F1 of the sweep
  over *every* ratio. "Sünderhauf (fc6)" = ``alexnet-fc6`` (needs ``alexnet-owt-7be5be79.pth``): the best F1 over
  the cosine-similarity sweep (docs/algorithms.md section 9). "Multi-level" is printed from the paper only (not
  implemented).
- ``pittsburgh30k`` (Tables 6 and 7): every checkpoint, without sequence matching, on the val and test
  splits: Recall@1/5/10 over queries with a positive within 25 m (NetVLAD's "Recall@N", the paper's "P@K"),
  each frame fed whole at the resolution the checkpoint was trained and whitened at (``preprocess="full"``,
  docs/algorithms.md sections 1.3 / 11.5; the checkpoint's ``meta["resolution"]``), never the 224 centre crop. The
  paper row is chosen from what the checkpoint records it is (:class:`baselines.unified.checkpoint.Provenance`):
  backbone, branch volume, init (scene-trained = MbV2, ImageNet = MbV2*, also ``--imagenet-checkpoint``),
  whether its PCA is fitted (Table 7) or not (Table 6, 20,480-d) and its output dimension. Rankings are 10
  rows deep (``ranking_k``; a recall the rankings cannot decide is printed as undefined).
- ``west-lake`` (Table 9 and Fig. 9): per route (red, yellow, blue), scene P@1/3/5 of the checkpoint's
  scene branch on the *database* images (ranked over all of the network's classes), and the localization
  PR curve over every uniqueness ratio (a ``mu = 0`` run, tolerance 5; also P/R/F1 at the operating point
  mu = 1.2 at tolerances 5 and 3, marked on the curve), drawn as ``fig9_pr_curves.png``; the figure's
  claims (P > 60 % at R = 60 % on every route; Yellow at P = 1 over the curve) are checked.

Saved reports of the sequence runs carry the operating point in ``metadata["operating_point"]``
(``{"mu": 1.2, "rule": ..., "metrics": {...}}``, from :meth:`placebench.report.Report.operating_point`).

Everything is checked before anything runs: the dataset folders (through ``placebench.datasets.load``, one
``stat`` per image), the checkpoint files (format and config) and the AlexNet weights. Missing inputs fail
with one message listing all of them; with ``--skip-missing`` the rows that need them are skipped instead
(and say so). Reports go to ``--out/<target>/<run>/`` (re-score them with ``placebench leaderboard``), the
comparison table to ``--out/<target>/comparison.csv`` and ``.md``.

The targets are data (:data:`TARGETS`); this module registers itself as the ``reproduce`` command through
the ``placebench.commands`` entry-point group and imports torch only when a target runs.
"""

from __future__ import annotations

import argparse
import math
import os
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from placebench.atomic import atomic_path
from placebench.errors import PlacebenchError, WeightsNotFoundError

#: Table 11 of the paper (Gardens Point day_left vs day_right): method -> tolerance -> metric -> value.
PAPER_TABLE11: dict[str, dict[int, dict[str, float]]] = {
    "Sünderhauf (fc6)": {5: {"max F1": 0.96}},
    "Multi-level": {3: {"P": 0.815, "R": 1.00, "F1": 0.90}, 5: {"P": 0.895, "R": 1.00, "F1": 0.94}},
    "Ours": {3: {"P": 0.775, "R": 0.990, "F1": 0.87}, 5: {"P": 0.935, "R": 0.990, "F1": 0.96}},
}

#: Table 6 (val/test Recall@1/5/10, %) keyed by (network, branch volume); the 20,480-d NetVLAD output.
PAPER_TABLE6: dict[tuple[str, int], tuple[float, ...]] = {
    ("MbV2", 5): (74.86, 90.89, 94.57, 74.22, 88.22, 91.97),
    ("MbV2", 7): (76.14, 91.73, 95.04, 75.19, 88.56, 91.90),
    ("MbV2", 11): (78.84, 92.84, 95.69, 76.51, 89.57, 92.93),
    ("MbV2", 14): (80.86, 93.55, 95.99, 78.23, 90.20, 93.34),
    ("MbV2*", 7): (71.44, 87.79, 92.11, 69.20, 85.34, 89.88),
    ("MbV2*", 11): (76.29, 90.34, 93.60, 73.15, 87.22, 91.53),
    ("MbV2*", 14): (73.50, 88.01, 91.93, 71.90, 87.57, 91.67),
    ("ShV2", 5): (60.08, 80.13, 85.65, 57.35, 77.11, 84.51),
    ("ShV2", 7): (63.51, 82.02, 87.00, 61.66, 79.75, 88.58),
    ("ShV2", 11): (53.08, 73.80, 80.02, 55.91, 76.82, 83.86),
}

#: Table 7 (MbV2, volume 11): output dimension -> val/test Recall@1/5/10 (%).
PAPER_TABLE7: dict[int, tuple[float, ...]] = {
    20480: (78.84, 92.84, 95.69, 76.51, 89.57, 92.93),
    5120: (77.20, 92.07, 95.10, 74.57, 88.37, 92.50),
    2560: (75.76, 91.13, 94.62, 73.42, 88.00, 92.28),
    1280: (71.12, 88.54, 92.67, 69.84, 86.25, 91.12),
    640: (58.18, 80.40, 87.70, 59.86, 80.85, 87.41),
    320: (30.49, 57.32, 68.95, 32.61, 59.51, 71.60),
}

#: Table 9 (West Lake database images): route -> (images, hits at P@1, P@3, P@5).
PAPER_TABLE9: dict[str, tuple[int, int, int, int]] = {
    "red": (44, 31, 38, 39), "yellow": (58, 44, 48, 52), "blue": (54, 35, 42, 44)}

WEST_LAKE_ROUTES = ("red", "yellow", "blue")
#: the paper's operating point (docs/algorithms.md section 7): answer j* when the uniqueness ratio exceeds it
PAPER_MU = 1.2
#: sequence runs answer every frame (mu = 0) so the PR sweep covers every ratio; PAPER_MU is read off them
SWEEP_MU = 0.0
#: Tables 6/7 report Recall@N for these N; the rankings must be at least max(N) rows deep
PITTSBURGH_KS = (1, 5, 10)
#: what the networks of the paper's Tables 6/7 are (Cheng et al. 2020): K NetVLAD clusters, Table 7's whitening
PAPER_NUM_CLUSTERS = 64
PAPER_WHITENING = "code"
_BACKBONE_LABEL = {"mobilenet_v2": "MbV2", "shufflenet_v2_x1_0": "ShV2"}


class ReproduceInputError(PlacebenchError, FileNotFoundError):
    """Inputs a reproduction needs (dataset folders, checkpoints, weights) are missing or unusable."""


@dataclass
class Row:
    """One line of the comparison: ``ours`` is ``None`` when it was not run (``note`` says why)."""

    table: str
    setting: str
    method: str
    metric: str
    paper: float | None
    ours: float | None
    note: str = ""


@dataclass
class Plan:
    """What a target will run, after every input was checked (``skipped`` = rows that cannot run)."""

    jobs: list[dict[str, Any]] = field(default_factory=list)
    skipped: list[Row] = field(default_factory=list)


# --- input checks ---------------------------------------------------------------------------------------
def _check_dataset(name: str, root: str | None, problems: list[str], **options: Any) -> None:
    from placebench.datasets import load

    if root is None:
        problems.append(f"--root is required: the folder of your local {name} copy")
        return
    try:
        load(name, root=root, **options)
    except PlacebenchError as exc:
        problems.append(f"dataset {name} {options or ''}: {exc}")


def _checkpoint_info(path: str, problems: list[str]) -> Any:
    """The checkpoint's :class:`~baselines.unified.checkpoint.CheckpointInfo` (config, meta, provenance; read
    without building the network), or ``None`` + a problem."""
    from baselines.unified.checkpoint import describe_checkpoint

    if not os.path.isfile(path):
        problems.append(f"checkpoint {path!r} does not exist")
        return None
    try:
        return describe_checkpoint(path)
    except PlacebenchError as exc:
        problems.append(f"checkpoint {path!r}: {exc}")
        return None


def _alexnet_weights(args: argparse.Namespace) -> str | None:
    """A readable AlexNet weights path, or ``None`` (the reason is in the WeightsNotFoundError text)."""
    from baselines.alexnet import ALEXNET_WEIGHTS_FILE, HOW_TO_GET
    from baselines.global_descriptor import find_checkpoint

    if args.alexnet_weights:
        return args.alexnet_weights if os.path.isfile(args.alexnet_weights) else None
    try:
        return str(find_checkpoint(ALEXNET_WEIGHTS_FILE, what="alexnet-fc6", how_to_get=HOW_TO_GET))
    except WeightsNotFoundError:
        return None


def _one_checkpoint(args: argparse.Namespace, problems: list[str]) -> None:
    """gardens-point and west-lake run one network: a second ``--checkpoint`` would be ignored, so it is refused."""
    if args.checkpoint and len(args.checkpoint) > 1:
        problems.append(f"{args.target} runs one network, but --checkpoint was given {len(args.checkpoint)} times "
                        f"({', '.join(args.checkpoint)}); all but the first would be ignored: give one (only "
                        "pittsburgh30k compares several)")


def _fail_or_skip(args: argparse.Namespace, problems: list[str], plan: Plan) -> Plan:
    if problems:
        raise ReproduceInputError("placebench reproduce " + args.target + " cannot run:\n  - "
                                  + "\n  - ".join(problems))
    return plan


# --- gardens point (Table 11) ---------------------------------------------------------------------------
def plan_gardens_point(args: argparse.Namespace) -> Plan:
    problems: list[str] = []
    plan = Plan()
    _check_dataset("gardens_point", args.root, problems, tolerance=5)
    _one_checkpoint(args, problems)
    # cone_hits=1 (the default, written out because Table 11 is its reason: the authors' code counts one top-1
    # hit per query; the earlier sum of all five hits fell below single-image retrieval on a real sequence)
    unified_kw = {"sequence": True, "mu": SWEEP_MU, "cone_hits": 1, "device": args.device,
                  "progress": args.progress}
    if not args.checkpoint:
        msg = "--checkpoint (the trained unified network) is required for the 'Ours' rows"
        if args.skip_missing:
            plan.skipped += [Row("Table 11", f"tol={t}", "Ours", m, v, None, "skipped: no --checkpoint")
                             for t, d in PAPER_TABLE11["Ours"].items() for m, v in d.items()]
        else:
            problems.append(msg)
    else:
        if _checkpoint_info(args.checkpoint[0], problems) is not None:
            plan.jobs.append({"label": "Ours", "localizer": "unified", "operating_point": PAPER_MU,
                              "kwargs": {"checkpoint": args.checkpoint[0], **unified_kw}})
    weights = _alexnet_weights(args)
    if weights is None:
        msg = ("AlexNet weights for 'Sünderhauf (fc6)' not found: pass --alexnet-weights FILE or put "
               "alexnet-owt-7be5be79.pth into $TORCH_HOME/hub/checkpoints")
        if args.skip_missing:
            plan.skipped.append(Row("Table 11", "tol=5", "Sünderhauf (fc6)", "max F1", 0.96, None,
                                    "skipped: no AlexNet weights"))
        else:
            problems.append(msg)
    else:
        plan.jobs.append({"label": "Sünderhauf (fc6)", "localizer": "alexnet-fc6",
                          "kwargs": {"weights": weights, "device": args.device}})
    for tol, values in PAPER_TABLE11["Multi-level"].items():
        plan.skipped += [Row("Table 11", f"tol={tol}", "Multi-level", m, v, None, "paper only (not implemented)")
                         for m, v in values.items()]
    for job in plan.jobs:
        job.update(env="placebench/GardensPoint-v0", env_kwargs={"root": args.root, "tolerance": 5})
    return _fail_or_skip(args, problems, plan)


def rows_gardens_point(results: list[tuple[dict[str, Any], Any]]) -> list[Row]:
    rows = []
    for job, report in results:
        for tol in (3, 5):
            s = report.metrics(tolerance=tol)
            paper = PAPER_TABLE11[job["label"]].get(tol, {})
            if "operating_point" not in job:  # single-image NN: only the sweep of its confidence
                rows.append(Row("Table 11", f"tol={tol}", job["label"], "max F1", paper.get("max F1"),
                                s["max_f1_paper"], "best F1 of the confidence sweep"))
                rows.append(_standard_max_f1("Table 11", f"tol={tol}", job["label"], s))
                continue
            op = report.operating_point(job["operating_point"], tolerance=tol)
            at = f"at mu = {job['operating_point']:g} (answers with ratio > {job['operating_point']:g})"
            rows += [Row("Table 11", f"tol={tol}", job["label"], m, paper.get(m), v, at)
                     for m, v in (("P", op["precision"]), ("R", op["recall_paper"]), ("F1", op["f1_paper"]))]
            rows.append(Row("Table 11", f"tol={tol}", job["label"], "max F1", paper.get("max F1"), s["max_f1_paper"],
                            "best F1 over every uniqueness ratio"))
            rows.append(_standard_max_f1("Table 11", f"tol={tol}", job["label"], s))
    return rows


def _standard_max_f1(table: str, setting: str, method: str, summary: dict[str, Any]) -> Row:
    """The row printed under a "max F1" row: the same sweep's best F1 with the standard recall ``TP / Q+``
    (a wrong answer is a miss too), where the paper's "max F1" uses its recall ``TP / (TP + FN)``."""
    return Row(table, setting, method, "max F1 (standard recall)", None, summary["max_f1"],
               "best F1 of the same sweep with recall = TP / queries with a positive (the paper's row above uses "
               "TP / (TP + FN))")


# --- pittsburgh 30k (Tables 6, 7) ---------------------------------------------------------------------------
@dataclass(frozen=True)
class PaperRow:
    """The paper row a checkpoint is compared with: ``table`` (``Table 6``: the NetVLAD output, ``Table 7``: a
    PCA-whitened one) and ``values`` (val/test Recall@1/5/10 in %, empty when the paper has no such network);
    ``note`` says why a row is missing or how the checkpoint was read."""

    label: str
    table: str
    values: tuple[float, ...]
    note: str = ""


def paper_pittsburgh_row(info: Any, *, imagenet: bool = False) -> PaperRow:
    """The paper row of a checkpoint (:class:`~baselines.unified.checkpoint.CheckpointInfo`), from what it
    *is*: its recorded (or, for old checkpoints, inferred) init and stages, and the dimension it outputs.

    MbV2 = scene-trained init (``places``), MbV2* = ``imagenet`` (or ``imagenet=True``: the
    ``--imagenet-checkpoint``, which must not contradict the record); the dimension is the fitted PCA's, else
    K x D. A network that never went through triplet training (no ``netvlad`` stage), or whose init is random
    or unknown, is labelled so and compared with no paper row. A network printed beside a paper row it differs
    from (K other than 64 NetVLAD clusters, a Table 7 row with a whitening other than the paper's ``code``
    one, or an init not recorded and taken from ``--imagenet-checkpoint``) says so in its label
    (``[differs from the paper row: ...]``) and note.
    """
    config, prov = info.config, info.provenance
    net = _BACKBONE_LABEL.get(str(config.get("backbone")), str(config.get("backbone")))
    init = prov.init
    assumed_init = imagenet and init is None
    if imagenet:
        if init not in (None, "imagenet"):
            raise ReproduceInputError(f"{info.path}: given as --imagenet-checkpoint (MbV2*), but it records init "
                                      f"{init!r} ({prov.describe()}), not ImageNet weights")
        init = "imagenet"
    if net == "MbV2" and init == "imagenet":
        net = "MbV2*"
    volume = int(config.get("volume", 0))
    dim = info.descriptor_dim
    table = "Table 7" if prov.whitened else "Table 6"
    label = f"{net} n={volume} dim={dim}"
    if "netvlad" not in prov.stages:
        return PaperRow(label + " (untrained NetVLAD)", table, (),
                        f"no paper row: the checkpoint went through no netvlad stage ({prov.describe()})")
    if init not in ("places", "imagenet"):
        why = "random" if init == "random" else "unknown"
        return PaperRow(f"{label} (init {why})", table, (),
                        f"no paper row: init {why} ({prov.describe()}); the paper's rows start from Places365 "
                        "(MbV2) or ImageNet (MbV2*)")
    note = "init and stages inferred: the checkpoint predates the record" if prov.inferred else ""
    if not prov.whitened and (net, volume) in PAPER_TABLE6:
        values = PAPER_TABLE6[(net, volume)]
    elif prov.whitened and net == "MbV2" and volume == 11 and dim in PAPER_TABLE7:
        values = PAPER_TABLE7[dim]
    else:
        return PaperRow(label, table, (), note or "no paper row for this network")
    differs = []
    clusters = config.get("num_clusters")
    if clusters != PAPER_NUM_CLUSTERS:
        differs.append(f"K={clusters} NetVLAD clusters (paper K={PAPER_NUM_CLUSTERS})")
    whitening = config.get("whitening", PAPER_WHITENING)
    if prov.whitened and whitening != PAPER_WHITENING:
        differs.append(f"whitening {whitening!r} (paper {PAPER_WHITENING!r}, sigma^-1/2)")
    if assumed_init:
        differs.append("init not recorded (taken as ImageNet because it was given as --imagenet-checkpoint)")
    if differs:
        label = f"{label} [differs from the paper row: {'; '.join(differs)}]"
        note = "; ".join(filter(None, (note, "the paper's numbers are for another network: " + "; ".join(differs))))
    return PaperRow(label, table, values, note)


def pittsburgh_resolution(info: Any) -> tuple[list[int] | None, str]:
    """``(resize, note)``: the frame size the checkpoint's description branch was trained and whitened at
    (docs/algorithms.md sections 1.3 and 11.5: Pittsburgh runs at full resolution, no crop), read from the place stages'
    ``meta["resolution"]`` (the ``pca`` stage's for a whitened network, else the ``netvlad`` stage's);
    ``None`` = the frames as decoded (640 x 480), also the reading for checkpoints without the record."""
    res = info.meta.get("resolution")
    stage = "pca" if info.provenance.whitened else "netvlad"
    if not isinstance(res, dict) or stage not in res:
        return None, "full resolution (frames as decoded; no resolution recorded in the checkpoint)"
    value = res[stage]
    if value in (None, "native"):
        return None, f"full resolution (frames as decoded, as the {stage} stage saw them)"
    if not (isinstance(value, (list, tuple)) and len(value) == 2 and all(isinstance(v, int) for v in value)):
        raise ReproduceInputError(f"{info.path}: meta['resolution'][{stage!r}] must be 'native' or [H, W], "
                                  f"got {value!r}")
    return [int(value[0]), int(value[1])], f"frames resized to {value[0]}x{value[1]}, as the {stage} stage saw them"


def plan_pittsburgh(args: argparse.Namespace) -> Plan:
    problems: list[str] = []
    plan = Plan()
    for split in ("val", "test"):
        _check_dataset("pittsburgh30k", args.root, problems, split=split)
    sources = [(p, "unified", False) for p in (args.checkpoint or [])]
    sources += [(args.imagenet_checkpoint, "unified-imagenet", True)] if args.imagenet_checkpoint else []
    if not sources:
        problems.append("give at least one --checkpoint (or --imagenet-checkpoint) for Tables 6/7")
    for path, localizer, imagenet in sources:
        info = _checkpoint_info(path, problems)
        if info is None:
            continue
        try:
            row = paper_pittsburgh_row(info, imagenet=imagenet)
            resize, resolution = pittsburgh_resolution(info)
        except ReproduceInputError as exc:
            problems.append(str(exc))
            continue
        for split in ("val", "test"):
            plan.jobs.append({"label": f"{row.label} [{Path(path).name}]", "split": split, "paper": row.values,
                              "table": row.table, "note": "; ".join(n for n in (row.note, resolution) if n),
                              "localizer": localizer, "env": "placebench/Pittsburgh30k-v0",
                              "env_kwargs": {"root": args.root, "split": split},
                              # the resolution it was trained and whitened at, not the 224 crop (docs/algorithms.md 1.3)
                              "kwargs": {"checkpoint": path, "sequence": False, "preprocess": "full",
                                         "resize": resize, "device": args.device,
                                         "ranking_k": max(PITTSBURGH_KS), "progress": args.progress}})
    return _fail_or_skip(args, problems, plan)


def rows_pittsburgh(results: list[tuple[dict[str, Any], Any]]) -> list[Row]:
    rows = []
    for job, report in results:
        s = report.metrics()
        offset = 0 if job["split"] == "val" else 3
        for j, k in enumerate(PITTSBURGH_KS):
            paper = job["paper"][offset + j] / 100 if job["paper"] else None
            name = f"recall_at_{k}_with_positive"
            note = job["note"]
            if name in report.undefined:
                note = "; ".join(filter(None, (note, f"undefined: {report.undefined[name]}")))
            rows.append(Row(job["table"], job["split"], job["label"], f"Recall@{k}", paper, s[name], note))
    return rows


# --- west lake (Table 9, Fig. 9) ------------------------------------------------------------------------
def plan_west_lake(args: argparse.Namespace) -> Plan:
    problems: list[str] = []
    plan = Plan()
    for route in WEST_LAKE_ROUTES:
        _check_dataset("west_lake", args.root, problems, route=route)
    _one_checkpoint(args, problems)
    if not args.checkpoint:
        problems.append("--checkpoint (the trained unified network, with its scene branch) is required")
    elif _checkpoint_info(args.checkpoint[0], problems) is not None:
        for route in WEST_LAKE_ROUTES:
            plan.jobs.append({"label": f"Ours ({route})", "route": route, "localizer": "unified",
                              "env": "placebench/WestLake-v0", "operating_point": PAPER_MU,
                              "env_kwargs": {"root": args.root, "route": route, "tolerance": 5},
                              "kwargs": {"checkpoint": args.checkpoint[0], "sequence": True, "mu": SWEEP_MU,
                                         "device": args.device, "progress": args.progress}})
    return _fail_or_skip(args, problems, plan)


def west_lake_scene_precision(job: dict[str, Any], args: argparse.Namespace) -> dict[str, float]:
    """Scene P@1/3/5 of the checkpoint's scene branch on the route's database images (all classes ranked)."""
    from placebench.datasets import load
    from placebench.metrics import scene_precision_at_k
    from placebench.registry import create_localizer

    ep = load("west_lake", root=args.root, route=job["route"])
    loc = create_localizer("unified", **{**job["kwargs"], "scene_vocabulary": "model", "report_scenes": True})
    loc.build(ep.database)
    loc.reset()
    guesses = [loc.localize({"image": ep.database[i]}).scenes for i in range(len(ep.database))]
    labels = ep.database.scene_labels or [frozenset()] * len(guesses)
    return scene_precision_at_k(guesses=guesses, labels=labels, ks=(1, 3, 5))


def precision_at_recall(report: Any, recall: float) -> tuple[float, str]:
    """``(P, why)``: the best precision among PR points whose paper recall is at least ``recall``, and ``""``;
    or ``(nan, reason)`` when no point of the curve reaches that recall (the value is undefined, not 0).

    Over the whole curve when the run's curve is whole (:attr:`placebench.report.Report.curve_complete`:
    it answered every frame, or its abstentions name their candidates)."""
    curve = report.pr_curve()
    ok = [p for p, r in zip(curve.precision[1:], curve.recall_paper[1:]) if r >= recall]
    if ok:
        return float(max(ok)), ""
    top = float(curve.recall_paper.max())
    return math.nan, (f"undefined: no point of the PR curve reaches paper recall {recall:g} (the highest is "
                      f"{top:.3f}), so there is no precision at it")


def rows_west_lake(results: list[tuple[dict[str, Any], Any]], args: argparse.Namespace) -> list[Row]:
    rows = []
    for job, report in results:
        route = job["route"]
        n, *hits = PAPER_TABLE9[route]
        scenes = west_lake_scene_precision(job, args)
        for k, h in zip((1, 3, 5), hits):
            rows.append(Row("Table 9", route, "Ours", f"scene P@{k}", h / n, scenes[f"scene_precision_at_{k}"],
                            f"paper {h}/{n} database images"))
        mu = job["operating_point"]
        for tol in (5, 3):
            op = report.operating_point(mu, tolerance=tol)
            rows += [Row("Fig. 9", f"{route} tol={tol}", "Ours", m, None, v,
                         f"at mu = {mu:g} (answers with ratio > {mu:g})")
                     for m, v in (("P", op["precision"]), ("R", op["recall_paper"]), ("F1", op["f1_paper"]))]
        p60, why = precision_at_recall(report, 0.6)
        rows.append(Row("Fig. 9", f"{route} tol=5", "Ours", "P at R>=0.6", None, p60,
                        "; ".join(filter(None, ("over every ratio; paper claims > 0.6 on every route", why)))))
        summary = report.metrics()
        rows.append(Row("Fig. 9", f"{route} tol=5", "Ours", "max F1", None, summary["max_f1_paper"],
                        "best F1 over every uniqueness ratio"))
        rows.append(_standard_max_f1("Fig. 9", f"{route} tol=5", "Ours", summary))
        if route == "yellow":
            curve = report.pr_curve()
            rows.append(Row("Fig. 9", "yellow tol=5", "Ours", "min P over curve", 1.0,
                            float(min(curve.precision[1:])) if len(curve) > 1 else math.nan,
                            "over every ratio; paper: Yellow is perfect"))
    return rows


def draw_fig9(results: list[tuple[dict[str, Any], Any]], path: Path) -> Path:
    """Fig. 9: the three routes' PR curves (paper recall, every uniqueness ratio) in one figure, each with
    its ``mu = 1.2`` operating point marked (a filled circle in the route's colour)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from placebench.plots import draw_pr_curves

    cycle = plt.rcParams["axes.prop_cycle"].by_key().get("color", ["C0", "C1", "C2"])
    colors = {job["route"]: cycle[i % len(cycle)] for i, (job, _) in enumerate(results)}
    fig, ax = plt.subplots(figsize=(6, 5))
    draw_pr_curves(ax, [(job["route"], rep) for job, rep in results], recall="paper",
                   title="West Lake, unified + cone matching (tol = 5)", colors=colors)
    for job, rep in results:
        if "operating_point" in job:
            op = rep.operating_point(job["operating_point"])
            ax.plot([op["recall_paper"]], [op["precision"]], "o", color=colors[job["route"]], markersize=7,
                    markeredgecolor="black", label=f"{job['route']} at mu = {job['operating_point']:g}")
    ax.legend(loc="lower left", fontsize="small")
    fig.tight_layout()
    try:
        with atomic_path(path, suffix=".png") as tmp:
            fig.savefig(tmp, dpi=120, format="png")
    finally:
        plt.close(fig)
    return path


@dataclass(frozen=True)
class Target:
    """One reproducible experiment: ``plan`` checks inputs, ``rows`` compares, ``figure`` draws (optional)."""

    help: str
    plan: Callable[[argparse.Namespace], Plan]
    rows: Callable[[list[tuple[dict[str, Any], Any]], argparse.Namespace], list[Row]]
    figure: Callable[[list[tuple[dict[str, Any], Any]], Path], Path] | None = None


TARGETS: dict[str, Target] = {
    "gardens-point": Target("Table 11: Gardens Point day_left vs day_right at tol 3 and 5", plan_gardens_point,
                            lambda res, args: rows_gardens_point(res)),
    "pittsburgh30k": Target("Tables 6/7: Pitts30k val/test Recall@1/5/10 per checkpoint", plan_pittsburgh,
                            lambda res, args: rows_pittsburgh(res)),
    "west-lake": Target("Table 9 + Fig. 9: West Lake scene P@K and PR curves", plan_west_lake, rows_west_lake,
                        lambda res, path: draw_fig9(res, path / "fig9_pr_curves.png")),
}


# --- running and printing -------------------------------------------------------------------------------
def _fmt(v: float | None) -> str:
    if v is None:
        return "—"
    return "undefined" if isinstance(v, float) and math.isnan(v) else f"{v:.3f}"


def format_rows(rows: Sequence[Row]) -> str:
    """A markdown table: table | setting | method | metric | paper | ours | note."""
    head = "| table | setting | method | metric | paper | ours | note |\n|---|---|---|---|---|---|---|\n"
    return head + "\n".join(f"| {r.table} | {r.setting} | {r.method} | {r.metric} | {_fmt(r.paper)} | "
                            f"{_fmt(r.ours)} | {r.note} |" for r in rows) + "\n"


def run_target(args: argparse.Namespace) -> list[Row]:
    """Check inputs, run every job of ``args.target``, save reports and the comparison; return its rows."""
    target = TARGETS[args.target]
    plan = target.plan(args)  # raises ReproduceInputError before anything heavy runs
    from placebench.evaluation import evaluate
    from placebench.registry import create_localizer
    from placebench.report import atomic_write

    out = Path(args.out) / args.target
    results = []
    for job in plan.jobs:
        localizer = create_localizer(job["localizer"], **job["kwargs"])
        report = evaluate(localizer, job["env"], progress=args.progress, localizer_name=job["localizer"],
                          **job["env_kwargs"])
        report.metadata["localizer"]["args"] = {k: v for k, v in job["kwargs"].items()}
        if "operating_point" in job:  # the paper's point, read off this mu = 0 run (beside its full curve)
            mu = job["operating_point"]
            report.metadata["operating_point"] = {"mu": mu, "rule": f"answer when confidence > {mu:g}",
                                                  "metrics": report.operating_point(mu)}
        report.save(out / _slug(job["label"] + ("-" + job["split"] if "split" in job else "")))
        results.append((job, report))
    rows = target.rows(results, args) + plan.skipped
    text = format_rows(rows)
    atomic_write(out / "comparison.md", text)
    atomic_write(out / "comparison.csv", "table,setting,method,metric,paper,ours,note\n" + "".join(
        f'"{r.table}","{r.setting}","{r.method}","{r.metric}",{_fmt(r.paper)},{_fmt(r.ours)},"{r.note}"\n'
        for r in rows))
    if target.figure is not None and results:
        target.figure(results, out)
    return rows


def _slug(text: str) -> str:
    return "".join(c if c.isalnum() or c in "-_." else "_" for c in text).strip("_")


def add_parser(subparsers: argparse._SubParsersAction) -> argparse.ArgumentParser:
    parser = subparsers.add_parser(
        "reproduce", help="run the paper's experiments on local datasets; print paper vs ours",
        description="Run the configurations of Cheng et al. (IEEE Access 2020) on your local copies of the "
                    "datasets, given trained checkpoints, and print the paper's numbers beside ours. "
                    "Targets: " + "; ".join(f"{k}: {t.help}" for k, t in TARGETS.items()))
    parser.add_argument("target", choices=sorted(TARGETS), help="which experiment")
    parser.add_argument("--root", metavar="DIR", help="the dataset's local folder (see `placebench data describe`)")
    parser.add_argument("--checkpoint", action="append", metavar="FILE",
                        help="a trained unified checkpoint (repeatable for pittsburgh30k)")
    parser.add_argument("--imagenet-checkpoint", metavar="FILE",
                        help="pittsburgh30k: the ImageNet-initialised (MbV2*) checkpoint")
    parser.add_argument("--alexnet-weights", metavar="FILE",
                        help="gardens-point: alexnet-owt-7be5be79.pth (default: the torch hub cache)")
    parser.add_argument("--out", default="reproduce-runs", metavar="DIR", help="where reports go")
    parser.add_argument("--device", default="cpu", help="torch device (cpu, cuda)")
    parser.add_argument("--skip-missing", action="store_true",
                        help="skip the rows whose checkpoint/weights are missing instead of failing")
    parser.add_argument("--no-progress", dest="progress", action="store_false", help="no progress bars")
    parser.set_defaults(func=_main)
    return parser


def _main(args: argparse.Namespace) -> int:
    rows = run_target(args)
    print(format_rows(rows), end="")
    print(f"reports and comparison written to {Path(args.out) / args.target}")
    return 0
