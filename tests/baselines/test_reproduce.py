"""``placebench reproduce``: fails fast on missing inputs; runs Table 11 on a generated Gardens-Point-like tree."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch
from PIL import Image

from baselines.reproduce import (
    PAPER_TABLE6,
    PAPER_TABLE7,
    TARGETS,
    ReproduceInputError,
    paper_pittsburgh_row,
)
from placebench.cli.main import build_parser, main


def _gardens_point(root: Path, n: int = 200) -> Path:
    """day_left/ and day_right/ with Image000.jpg ... Image199.jpg: frame i shows place i in both."""
    rng = np.random.default_rng(0)
    strip = rng.integers(0, 256, size=(24, 32 + 2 * n, 3)).astype(np.float64)
    for name, gain in (("day_left", 1.0), ("day_right", 0.85)):
        (root / name).mkdir(parents=True)
        for i in range(n):
            frame = np.clip(gain * strip[:, 2 * i:2 * i + 32] + rng.normal(0, 6, (24, 32, 3)), 0, 255)
            Image.fromarray(frame.astype(np.uint8)).save(root / name / f"Image{i:03d}.jpg", quality=95)
    return root


def _checkpoint(path: Path) -> Path:
    from baselines.unified import UnifiedNet, save_checkpoint

    torch.manual_seed(0)
    net = UnifiedNet("mobilenet_v2", volume=11, num_clusters=4, pca_dim=None, num_classes=3,
                     class_names=("a", "b", "c"), weights=None, input_size=32)
    return save_checkpoint(net, path, meta={"init": "random"})


def test_reproduce_is_a_registered_command() -> None:
    args = build_parser().parse_args(["reproduce", "gardens-point", "--root", "x", "--checkpoint", "c.pt"])
    assert args.target == "gardens-point" and args.checkpoint == ["c.pt"]
    assert set(TARGETS) == {"gardens-point", "pittsburgh30k", "west-lake"}


def test_missing_data_and_checkpoint_fail_fast_with_one_message(tmp_path, capsys, monkeypatch) -> None:
    monkeypatch.setenv("TORCH_HOME", str(tmp_path / "torch"))
    rc = main(["reproduce", "gardens-point", "--root", str(tmp_path / "nowhere"), "--checkpoint",
               str(tmp_path / "missing.pt"), "--out", str(tmp_path / "out")])
    err = capsys.readouterr().err
    assert rc == 2
    assert "nowhere" in err and "missing.pt" in err and "alexnet-owt-7be5be79.pth" in err
    assert not (tmp_path / "out").exists()  # nothing ran
    rc = main(["reproduce", "west-lake", "--root", str(tmp_path)])
    assert rc == 2 and "--checkpoint" in capsys.readouterr().err


def test_a_foreign_checkpoint_is_rejected_before_running(tmp_path, monkeypatch) -> None:
    from baselines.reproduce import run_target

    monkeypatch.setenv("TORCH_HOME", str(tmp_path / "torch"))
    root = _gardens_point(tmp_path / "gp", n=200)
    bad = tmp_path / "bad.pt"
    torch.save({"hello": 1}, bad)
    args = build_parser().parse_args(["reproduce", "gardens-point", "--root", str(root), "--checkpoint", str(bad),
                                      "--skip-missing"])
    with pytest.raises(ReproduceInputError, match=r"not a placebench\.unified checkpoint"):
        run_target(args)


def test_gardens_point_table11_runs_and_prints_paper_beside_ours(tmp_path, capsys, monkeypatch) -> None:
    monkeypatch.setenv("TORCH_HOME", str(tmp_path / "torch"))  # no AlexNet weights: that row is skipped
    monkeypatch.setenv("PLACEBENCH_CACHE", str(tmp_path / "cache"))
    root = _gardens_point(tmp_path / "gp")
    ckpt = _checkpoint(tmp_path / "unified.pt")
    out = tmp_path / "out"
    rc = main(["reproduce", "gardens-point", "--root", str(root), "--checkpoint", str(ckpt), "--out", str(out),
               "--skip-missing", "--no-progress"])
    assert rc == 0
    text = capsys.readouterr().out
    lines = [line for line in text.splitlines() if line.startswith("| Table 11")]
    ours = [line for line in lines if "| Ours |" in line]
    assert len(ours) == 10  # P, R, F1, max F1 (paper recall) and max F1 (standard recall) at tol 3 and 5
    assert any("| tol=3 | Ours | F1 | 0.870 |" in line for line in ours)
    assert any("| tol=5 | Ours | P | 0.935 |" in line for line in ours)
    assert any("Sünderhauf (fc6) | max F1 | 0.960 | — | skipped: no AlexNet weights" in line for line in lines)
    assert any("Multi-level | F1 | 0.940 | — | paper only" in line for line in lines)
    from placebench.report import Report

    report = Report.load(out / "gardens-point" / "Ours")
    assert len(report) == 200 and report.tolerance == 5
    # the run answers every frame (mu = 0): the sweep covers ratios <= 1.2 too, not only those above it
    q = report.queries
    assert ((q["answer"] >= 0) & (q["confidence"] <= 1.2)).any()
    assert report.metadata["localizer"]["config"]["mu"] == 0.0
    # the paper's operating point is read off the same answers (ratio > 1.2), beside the full-sweep max F1
    op = report.operating_point(1.2, tolerance=3)
    assert f"| tol=3 | Ours | F1 | 0.870 | {op['f1_paper']:.3f} | at mu = 1.2" in text
    assert f"| tol=3 | Ours | P | 0.775 | {op['precision']:.3f} |" in text
    full = report.metrics(tolerance=3)["max_f1_paper"]
    assert f"| tol=3 | Ours | max F1 | — | {full:.3f} | best F1 over every uniqueness ratio |" in text
    standard = report.metrics(tolerance=3)["max_f1"]  # printed beside it: the same sweep, standard recall
    assert f"| tol=3 | Ours | max F1 (standard recall) | — | {standard:.3f} | best F1 of the same sweep" in text
    assert report.metadata["operating_point"]["mu"] == 1.2
    assert report.metadata["operating_point"]["metrics"] == report.operating_point(1.2)
    assert (out / "gardens-point" / "comparison.csv").read_text().count("\n") == len(lines) + 1


def test_pittsburgh_jobs_rank_as_deep_as_the_tables_need_and_undefined_recall_is_said(tmp_path,
                                                                                          monkeypatch) -> None:
    from baselines import reproduce as R
    from baselines.reproduce import Row, plan_pittsburgh, rows_pittsburgh
    from placebench.report import Report

    monkeypatch.setattr(R, "_check_dataset", lambda *a, **k: None)
    from baselines.unified.checkpoint import CheckpointInfo, Provenance

    config = {"backbone": "mobilenet_v2", "volume": 11, "num_clusters": 64, "pca_dim": None}
    provenance = Provenance("imagenet", ("scene", "clusters", "netvlad"))
    monkeypatch.setattr(R, "_checkpoint_info",
                        lambda path, problems: CheckpointInfo(path, config, {}, provenance, False))
    args = build_parser().parse_args(["reproduce", "pittsburgh30k", "--root", str(tmp_path),
                                      "--checkpoint", str(tmp_path / "c.pt")])
    plan = plan_pittsburgh(args)
    assert [job["kwargs"]["ranking_k"] for job in plan.jobs] == [10, 10]  # R@10 needs 10 rows, not 5
    # a report whose rankings hold 5 rows: Recall@10 is undefined and printed so, with the reason
    recs = [{"episode": 0, "query": i, "answer": i, "confidence": 1.0, "positives": [(i + 7) % 30],
             "ranking": [(i + j) % 30 for j in range(5)]} for i in range(30)]
    report = Report.from_records(recs, n_db=30)
    job = {"label": "MbV2 n=11 dim=20480 [c.pt]", "split": "val", "paper": PAPER_TABLE6[("MbV2", 11)],
           "table": "Table 6", "note": ""}
    rows = rows_pittsburgh([(job, report)])
    r10 = next(r for r in rows if r.metric == "Recall@10")
    assert isinstance(r10, Row) and np.isnan(r10.ours) and "undefined: 30 of 30 queries" in r10.note
    assert "| Recall@10 | 0.957 | undefined |" in R.format_rows(rows)
    r5 = next(r for r in rows if r.metric == "Recall@5")
    assert r5.ours == 0.0 and r5.note == ""


def test_paper_rows_are_chosen_from_the_checkpoint_config() -> None:
    from baselines.unified.checkpoint import CheckpointInfo, Provenance

    def row(config, prov, fitted=False, **kw):
        return paper_pittsburgh_row(CheckpointInfo("x.pt", config, {}, prov, fitted), **kw)

    places = Provenance("imagenet", ("scene", "clusters", "netvlad"))
    star = Provenance("imagenet", ("clusters", "netvlad"))
    mbv2 = {"backbone": "mobilenet_v2", "volume": 11, "num_clusters": 64, "pca_dim": None}
    assert (row(mbv2, places).label, row(mbv2, places).values) == ("MbV2 n=11 dim=20480", PAPER_TABLE6[("MbV2", 11)])
    assert row({**mbv2, "pca_dim": 2560}, places.then("pca"), True).values == PAPER_TABLE7[2560]
    assert row(mbv2, star).values == PAPER_TABLE6[("MbV2*", 11)]
    assert row({**mbv2, "volume": 7}, Provenance(None, ("clusters", "netvlad")), imagenet=True).values == \
        PAPER_TABLE6[("MbV2*", 7)]
    shuffle = {"backbone": "shufflenet_v2_x1_0", "volume": 5, "num_clusters": 64, "pca_dim": None}
    assert (row(shuffle, places).label, row(shuffle, places).values) == ("ShV2 n=5 dim=29696",
                                                                          PAPER_TABLE6[("ShV2", 5)])
    assert row({**mbv2, "volume": 3}, places).values == ()
    with pytest.raises(ReproduceInputError, match="records init 'places'"):
        row(mbv2, places, imagenet=True)
    with pytest.raises(ReproduceInputError, match="records init 'random'"):
        row(mbv2, Provenance("random", ("clusters", "netvlad")), imagenet=True)


def _west_lake(root: Path) -> Path:
    """Three routes with the manifest's counts; every 4th query has no labelled match."""
    rng = np.random.default_rng(1)
    counts = {"red": (44, 44), "yellow": (58, 50), "blue": (54, 85)}
    classes = ("a", "b", "c")
    for route, (n_db, n_q) in counts.items():
        lines = ["traverse,file,match,scenes"]
        strip = rng.integers(0, 256, size=(24, 32 + 2 * n_db, 3)).astype(np.float64)
        for kind, n in (("database", n_db), ("query", n_q)):
            (root / route / kind).mkdir(parents=True)
            for i in range(n):
                m = min(n_db - 1, i * n_db // n)
                frame = np.clip(strip[:, 2 * m:2 * m + 32] + rng.normal(0, 6, (24, 32, 3)), 0, 255)
                Image.fromarray(frame.astype(np.uint8)).save(root / route / kind / f"{i:04d}.jpg", quality=95)
                match = "" if kind == "database" or i % 4 == 3 else f"{m:04d}.jpg"
                lines.append(f"{kind},{i:04d}.jpg,{match},{classes[m % 3]}")
        (root / route / "labels.csv").write_text("\n".join(lines) + "\n")
    return root


@pytest.mark.slow  # 335 images through the unified network twice (~10 s of CPU)
def test_west_lake_table9_and_fig9_run_on_a_generated_tree(tmp_path, capsys, monkeypatch) -> None:
    monkeypatch.setenv("PLACEBENCH_CACHE", str(tmp_path / "cache"))
    (tmp_path / "cache" / "unified").mkdir(parents=True)
    root = _west_lake(tmp_path / "wl")
    ckpt = _checkpoint(tmp_path / "unified.pt")
    out = tmp_path / "out"
    assert main(["reproduce", "west-lake", "--root", str(root), "--checkpoint", str(ckpt), "--out", str(out),
                 "--no-progress"]) == 0
    text = capsys.readouterr().out
    assert "| Table 9 | red | Ours | scene P@1 | 0.705 |" in text  # 31/44
    assert "| Table 9 | blue | Ours | scene P@3 |" in text and "paper 42/54 database images" in text
    assert "| Fig. 9 | yellow tol=5 | Ours | min P over curve | 1.000 |" in text
    assert "| Fig. 9 | blue tol=3 | Ours | F1 |" in text and "| Fig. 9 | red tol=5 | Ours | max F1 |" in text
    from placebench.report import Report

    red = Report.load(out / "west-lake" / "Ours__red")
    assert red.metadata["localizer"]["config"]["mu"] == 0.0  # every frame answered: the sweep is whole
    op = red.operating_point(1.2, tolerance=3)
    assert f"| Fig. 9 | red tol=3 | Ours | P | — | {op['precision']:.3f} | at mu = 1.2" in text
    # 3 classes ranked over the model's 3 classes: every database image is a hit at P@3
    assert "| Table 9 | yellow | Ours | scene P@3 | 0.828 | 1.000 |" in text
    assert (out / "west-lake" / "fig9_pr_curves.png").stat().st_size > 0
    assert {p.name for p in (out / "west-lake").iterdir()} >= {"Ours__red", "Ours__yellow", "Ours__blue"}


def test_a_repeated_checkpoint_that_would_be_ignored_is_refused(tmp_path, capsys) -> None:
    for target in ("gardens-point", "west-lake"):
        rc = main(["reproduce", target, "--root", str(tmp_path), "--checkpoint", str(tmp_path / "a.pt"),
                   "--checkpoint", str(tmp_path / "b.pt"), "--out", str(tmp_path / "out"), "--skip-missing"])
        err = capsys.readouterr().err
        assert rc == 2 and "--checkpoint was given 2 times" in err and "all but the first would be ignored" in err
    assert not (tmp_path / "out").exists()


def test_precision_at_a_recall_no_point_reaches_is_undefined_with_the_reason() -> None:
    from baselines.reproduce import precision_at_recall
    from placebench.report import Report

    # 10 queries: 4 answered right, 6 abstaining without a candidate, so paper recall tops at 4 / 10 = 0.4
    recs = [{"episode": 0, "query": i, "answer": i if i < 4 else -1, "confidence": 10.0 - i,
             "positives": [i]} for i in range(10)]
    report = Report.from_records(recs, n_db=10)
    p, why = precision_at_recall(report, 0.6)
    assert np.isnan(p) and "no point of the PR curve reaches paper recall 0.6 (the highest is 0.400)" in why
    assert precision_at_recall(report, 0.4) == (1.0, "")


def test_a_checkpoint_that_differs_from_its_paper_row_is_labelled() -> None:
    from baselines.unified.checkpoint import CheckpointInfo, Provenance

    def row(config, prov, fitted=False, **kw):
        return paper_pittsburgh_row(CheckpointInfo("x.pt", config, {}, prov, fitted), **kw)

    places = Provenance("imagenet", ("scene", "clusters", "netvlad"))
    mbv2 = {"backbone": "mobilenet_v2", "volume": 11, "num_clusters": 64, "pca_dim": None}
    assert "differs" not in row(mbv2, places).label
    k32 = row({**mbv2, "num_clusters": 32}, places)
    assert k32.label == "MbV2 n=11 dim=10240 [differs from the paper row: K=32 NetVLAD clusters (paper K=64)]"
    assert k32.values == PAPER_TABLE6[("MbV2", 11)] and "another network" in k32.note
    standard = row({**mbv2, "pca_dim": 2560, "whitening": "standard"}, places.then("pca"), True)
    assert "whitening 'standard' (paper 'code'" in standard.label and standard.values == PAPER_TABLE7[2560]
    assert "differs" not in row({**mbv2, "pca_dim": 2560, "whitening": "code"}, places.then("pca"), True).label
    assumed = row(mbv2, Provenance(None, ("clusters", "netvlad")), imagenet=True)
    assert "init not recorded (taken as ImageNet" in assumed.label
