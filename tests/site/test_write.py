"""The site folder: self-contained (relative links only, nothing from another host), rebuilt in place, never
mixed with files it did not write; its figures; the sweep's ``[output] html = true``."""

from __future__ import annotations

import json
import re
from pathlib import Path

import pytest

from placebench import leaderboard_table as LB
from placebench.cli.main import main
from placebench.site import SiteFolderError, check_site_folder, write_site
from placebench.site.write import MANIFEST

PNG = b"\x89PNG\r\n\x1a\n"


def build(runs_dir: Path, site: Path, **kwargs) -> Path:
    runs = LB.load_runs([runs_dir])
    return write_site(runs, LB.build_table(runs), site, **kwargs)


def test_the_site_is_self_contained(runs_dir: Path, tmp_path: Path, parse_page) -> None:
    site = tmp_path / "site"
    index = build(runs_dir, site, sources=[str(runs_dir)])
    files = sorted(p.relative_to(site).as_posix() for p in site.rglob("*") if p.is_file())
    assert files == ["assets/favicon.svg", "assets/leaderboard-noscript.css", "assets/leaderboard.css",
                     "assets/leaderboard.js",
                     "figures/group-1-latency.png", "figures/group-1-pr.png", "figures/group-2-latency.png",
                     "figures/group-2-pr.png", "index.html", MANIFEST]
    links = parse_page(index).links
    assert links and all(not re.match(r"^[a-z][a-z0-9+.-]*:|^//|^/", link) for link in links), links
    local = [link for link in links if not link.startswith("#")]
    assert all((site / link).is_file() for link in local), local
    for asset in ("assets/leaderboard.css", "assets/leaderboard-noscript.css", "assets/leaderboard.js"):
        text = (site / asset).read_text(encoding="utf-8")
        assert not re.search(r"https?:|url\(|@import|fetch\(|XMLHttpRequest", text), asset
    icon = (site / "assets" / "favicon.svg").read_text(encoding="utf-8")  # its namespace URI names, fetches nothing
    assert "<script" not in icon and not re.search(r"href|url\(", icon)
    for png in site.glob("figures/*.png"):
        assert png.read_bytes()[:8] == PNG
    html = index.read_text(encoding="utf-8")
    assert "Content-Security-Policy" in html and "default-src 'none'" in html
    assert str(runs_dir) in html  # the header names the runs it was built from


def test_a_rebuild_replaces_its_own_files_and_removes_stale_ones(runs_dir: Path, tmp_path: Path,
                                                                 make_run) -> None:
    site = tmp_path / "site"
    build(runs_dir, site)
    (site / "CNAME").write_text("example.org\n")  # GitHub Pages' file and hidden entries are left alone
    (site / ".git").mkdir()
    (site / ".git" / "HEAD").write_text("ref\n")
    one_group = tmp_path / "one"
    make_run(one_group, "solo", error_rate=0.1, seed=9)
    build(one_group, site)
    files = sorted(p.relative_to(site).as_posix() for p in site.rglob("*") if p.is_file())
    assert "figures/group-2-pr.png" not in files and "figures/group-1-pr.png" in files
    assert {"CNAME", ".git/HEAD"} <= set(files)
    assert "solo" in (site / "index.html").read_text() and "alert" not in (site / "index.html").read_text()
    manifest = json.loads((site / MANIFEST).read_text())
    assert "figures/group-2-pr.png" not in manifest["files"] and "index.html" in manifest["files"]


def test_a_folder_with_other_files_is_refused_before_any_work(runs_dir: Path, tmp_path: Path,
                                                              capsys: pytest.CaptureFixture[str]) -> None:
    site = tmp_path / "mine"
    site.mkdir()
    (site / "notes.md").write_text("mine\n")
    (site / "sub").mkdir()
    (site / "sub" / "index.html").write_text("mine\n")
    with pytest.raises(SiteFolderError, match=r"notes\.md, sub/index\.html"):
        check_site_folder(site)
    out = tmp_path / "board.md"
    assert main(["leaderboard", str(runs_dir), "--html", str(site), "-o", str(out)]) == 2
    assert "notes.md" in capsys.readouterr().err and not out.exists()  # nothing done
    assert sorted(p.name for p in site.rglob("*")) == ["index.html", "notes.md", "sub"]
    (tmp_path / "afile").write_text("x")
    assert main(["leaderboard", str(runs_dir), "--html", str(tmp_path / "afile")]) == 2


def test_a_manifest_never_deletes_outside_the_site(runs_dir: Path, tmp_path: Path) -> None:
    site = tmp_path / "site"
    build(runs_dir, site)
    victim = tmp_path / "precious.png"
    victim.write_bytes(b"keep")
    manifest = json.loads((site / MANIFEST).read_text())
    manifest["files"] += ["../precious.png", "figures/../../precious.png", str(victim)]
    (site / MANIFEST).write_text(json.dumps(manifest))
    build(runs_dir, site)
    assert victim.read_bytes() == b"keep"
    (site / MANIFEST).write_text("[1, 2")
    with pytest.raises(SiteFolderError, match="not a readable site manifest"):
        check_site_folder(site)


def test_figure_text_from_reports_is_drawn_literally(tmp_path: Path, make_run) -> None:
    """A ``$`` in a name never starts mathtext: the figures' texts are plain; a row of two runs draws both
    curves under one legend entry giving the row's means."""
    from placebench.site.figures import accuracy_latency_figure, pr_figure

    root = tmp_path / "runs"
    make_run(root, "cash$money$", error_rate=0.1, seed=1)
    runs = LB.load_runs([root])
    table = LB.build_table(runs, bootstrap=50)
    fig = pr_figure([("#1 cash$money$", [runs[0][1]])], title="t$x$", colors={})
    fig.savefig(tmp_path / "pr.png")
    ax = fig.axes[0]
    texts = [ax.title, *ax.get_legend().get_texts()]
    assert texts[1].get_text().startswith("#1 cash$money$") and not any(t.get_parse_math() for t in texts)
    fig = accuracy_latency_figure(table, ["#1 cash$money$"], metric="max_f1", title="a$b$: ", colors={})
    fig.savefig(tmp_path / "lat.png")
    legend = fig.axes[0].get_legend().get_texts()
    assert legend[0].get_text() == "#1 cash$money$" and not legend[0].get_parse_math()
    fig = pr_figure([("#1 cash$money$", [runs[0][1], runs[0][1]])], title="t", colors={},
                    stats={"#1 cash$money$": (0.5, 0.25)})  # a row of 2 runs
    fig.savefig(tmp_path / "pr2.png")
    legend = fig.axes[0].get_legend().get_texts()
    assert [t.get_text() for t in legend] == ["#1 cash$money$ (max F1 0.50, AUPRC 0.25)"]
    assert len(fig.axes[0].lines) == 2


def test_a_figure_without_data_is_absent_and_the_page_says_why(tmp_path: Path, make_run) -> None:
    root = tmp_path / "runs"
    make_run(root, "a", error_rate=0.1, seed=1, latency_ms=None)
    make_run(root, "b", error_rate=0.3, seed=2, latency_ms=None)
    site = tmp_path / "site"
    html = build(root, site).read_text(encoding="utf-8")
    assert not (site / "figures" / "group-1-latency.png").exists() and (site / "figures" / "group-1-pr.png").exists()
    assert "not drawn: no run of this group has both max_f1 and a recorded step latency" in html


def test_a_run_without_latency_is_named_under_the_plot(runs_dir: Path, tmp_path: Path) -> None:
    html = build(runs_dir, tmp_path / "site").read_text(encoding="utf-8")
    assert "Not plotted: #2 &lt;script&gt;alert(1)&lt;/script&gt; (no step latency recorded)" in html


def test_sweep_spec_output_html(tmp_path: Path) -> None:
    from placebench.sweep.spec import SweepSpecError, parse_spec

    base = {"fixed": {"localizer": "random"}}
    assert parse_spec(base).html is False
    assert parse_spec({**base, "output": {"html": True}}).html is True
    with pytest.raises(SweepSpecError, match=r"output.site: unknown key; known: html"):
        parse_spec({**base, "output": {"site": True}})
    with pytest.raises(SweepSpecError, match=r"output.html = 'yes' \(str\): expected true or false"):
        parse_spec({**base, "output": {"html": "yes"}})


def test_sweep_leaderboard_writes_the_site(tmp_path: Path) -> None:
    from placebench.sweep.cells import run_cell
    from placebench.sweep.runner import write_leaderboard
    from placebench.sweep.spec import parse_spec

    spec = parse_spec({"fixed": {"env_args": {"num_frames": 12, "image_size": [16, 16]}},
                       "axes": {"localizer": ["random", "pixel-nn"]}, "output": {"html": True}})
    out = tmp_path / "sweep"
    for cell in spec.cells:
        run_cell(cell, out / cell.id)
    md, png, site = write_leaderboard(out, list(spec.cells), list(spec.axes), html=spec.html)
    assert site == out / "site" / "index.html" and md.is_file() and png.is_file()
    html = site.read_text(encoding="utf-8")
    assert "pixel-nn" in html and "random" in html
    assert write_leaderboard(out, list(spec.cells), list(spec.axes))[2] is None


def test_a_row_of_several_runs_lists_them_and_draws_each(runs_dir: Path, tmp_path: Path) -> None:
    """A leaderboard row averaging runs (the table's ``attrs["members"]``): its details list them all, the
    PR figure draws each run's curve under the row's one legend entry."""
    from placebench.site.page import build_groups

    runs = LB.load_runs([runs_dir])
    table = LB.build_table(runs)
    first = str(table.loc[0, "run"])
    others = [str(d) for d, _ in runs if str(d) != first and str(d) in set(table.loc[1:, "run"].astype(str))][:1]
    table.attrs["members"] = {first: [first, *others]}
    group = build_groups(table, runs, sort="max_f1")[0]
    details = {d.label: d.text for d in group.rows[0].details}
    assert details["runs in this row"].split("\n") == [first, *others] and "run" not in details
    site = tmp_path / "site"
    write_site(runs, table, site, progress=False)
    assert (site / "figures" / "group-1-pr.png").read_bytes()[:8] == PNG


def test_a_sweep_refuses_a_site_folder_of_other_files_before_any_cell_runs(tmp_path: Path) -> None:
    from placebench.sweep.engine import EngineConfig
    from placebench.sweep.runner import run_sweep
    from placebench.sweep.spec import parse_spec

    spec = parse_spec({"fixed": {"localizer": "random", "env_args": {"num_frames": 12, "image_size": [16, 16]}},
                       "output": {"html": True}})
    out = tmp_path / "sweep"
    (out / "site").mkdir(parents=True)
    (out / "site" / "notes.txt").write_text("mine\n")
    with pytest.raises(SiteFolderError, match=r"notes\.txt"):
        run_sweep(spec, out, EngineConfig(), progress=False)
    assert sorted(p.name for p in out.iterdir()) == ["site"]  # no cell ran, no sweep.json
