""":func:`write_site`: the leaderboard as a static, self-contained web site in a folder.

::

    DIR/index.html                  the page (templates/leaderboard.html.j2, rendered by Jinja2, autoescaped)
    DIR/assets/leaderboard.css      its style (system fonts: no web font)
    DIR/assets/leaderboard.js       sorting and row details (the page reads the same without it)
    DIR/assets/leaderboard-noscript.css   without JavaScript: every row's details shown
    DIR/assets/favicon.svg          the tab's icon (so a server is not asked for /favicon.ico)
    DIR/figures/group-<k>-pr.png    per comparable group: PR curves and accuracy against latency
    DIR/figures/group-<k>-latency.png
    DIR/placebench-site.json        the files above, so a rebuild replaces exactly them

Every link is relative and nothing refers to another host (no CDN, no web font, no external script; the
page's Content-Security-Policy allows its own files only), so the folder works from ``file://``, from any
static server and on GitHub Pages as it is.

Rebuilding into the same folder replaces the files an earlier build wrote (listed in
``placebench-site.json``) and removes those it no longer needs (figures of a group that went away); files
anything else put there are never overwritten: a folder holding other files (besides hidden ones such as
``.git`` and GitHub Pages' ``CNAME``) is refused with :class:`SiteFolderError` before any work, naming them.
Each file is written atomically, ``index.html`` after everything it links to; the manifest is written first
listing old and new files, so an interrupted build can always be rebuilt in place.
"""

from __future__ import annotations

import json
import os
import re
from collections.abc import Sequence
from datetime import datetime, timezone
from pathlib import Path

import pandas as pd

from placebench.atomic import atomic_write, check_writable_target, folder_lock
from placebench.errors import PlacebenchError
from placebench.report import Report
from placebench.site.page import build_groups

__all__ = ["ASSETS", "MANIFEST", "SiteFolderError", "check_site_folder", "render_page", "write_site"]

MANIFEST = "placebench-site.json"
INDEX = "index.html"
ASSETS_DIR, FIGURES_DIR = "assets", "figures"
#: the static files copied from the package's templates folder into ``DIR/assets``
ASSETS: tuple[str, ...] = ("leaderboard.css", "leaderboard-noscript.css", "leaderboard.js", "favicon.svg")
TEMPLATE = "leaderboard.html.j2"
#: files in DIR that are not the site's and are left alone (besides hidden ones)
KEPT = ("CNAME",)
#: the names a site's manifest may list (anything else in a manifest is ignored, never deleted)
_OWN = re.compile(rf"^(?:{re.escape(INDEX)}|{ASSETS_DIR}/[A-Za-z0-9_.-]+|{FIGURES_DIR}/[A-Za-z0-9_.-]+\.png)$")
_FORMAT = "placebench-site"


class SiteFolderError(PlacebenchError, FileExistsError):
    """The ``--html`` folder holds files an earlier ``placebench leaderboard --html`` did not write; the
    message names them (nothing is written)."""


def _manifest_files(folder: Path) -> set[str]:
    path = folder / MANIFEST
    if not path.is_file():
        return set()
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise SiteFolderError(f"{path}: not a readable site manifest ({exc}); remove it or choose another "
                              "folder") from None
    files = data.get("files") if isinstance(data, dict) and data.get("format") == _FORMAT else None
    if not isinstance(files, list) or not all(isinstance(f, str) for f in files):
        raise SiteFolderError(f"{path}: not a placebench site manifest (expected format {_FORMAT!r} and a list "
                              "of files); remove it or choose another folder")
    return {f for f in files if _OWN.match(f)}


def check_site_folder(folder: str | os.PathLike[str]) -> set[str]:
    """Check that the site can be written into ``folder`` (absent, empty, or an earlier build's) before any
    work; returns the files the earlier build wrote. Raises
    :class:`~placebench.errors.UnwritablePathError` (not writable, a file) or :class:`SiteFolderError`
    (other files there, named)."""
    target = check_writable_target(folder, directory=True, what="--html folder")
    if not target.is_dir():
        return set()
    own = _manifest_files(target)
    foreign = []
    for root, dirs, files in os.walk(target):
        dirs[:] = sorted(d for d in dirs if not d.startswith("."))
        for name in sorted(files):
            rel = (Path(root) / name).relative_to(target).as_posix()
            if name.startswith(".") or rel in own or rel == MANIFEST or rel in KEPT:
                continue
            foreign.append(rel)
    if foreign:
        shown = ", ".join(foreign[:5]) + (f" and {len(foreign) - 5} more" if len(foreign) > 5 else "")
        raise SiteFolderError(f"--html folder {str(target)!r} holds files a placebench site build did not write "
                              f"({shown}); they would be mixed with the site: choose an empty or new folder")
    return own


def _environment():  # -> jinja2.Environment
    import jinja2

    return jinja2.Environment(loader=jinja2.PackageLoader("placebench.site", "templates"), autoescape=True,
                              undefined=jinja2.StrictUndefined, trim_blocks=True, lstrip_blocks=True,
                              keep_trailing_newline=True)


def render_page(groups: Sequence, figures: dict, *, runs: Sequence[str], sources: Sequence[str], built: datetime,
                title: str = "placebench leaderboard") -> str:
    """The page's HTML (:data:`TEMPLATE`); ``figures`` maps a group id to its
    :class:`~placebench.site.figures.FigureFile` list."""
    from placebench import __version__

    built = built.astimezone(timezone.utc)
    return _environment().get_template(TEMPLATE).render(
        title=title, version=__version__, groups=list(groups), figures=figures, runs=list(runs),
        n_runs=len(runs), sources=list(sources), assets=ASSETS_DIR,
        built_iso=built.isoformat(timespec="seconds"), built_text=built.strftime("%Y-%m-%d %H:%M UTC"))


def _write_manifest(folder: Path, files: set[str]) -> None:
    atomic_write(folder / MANIFEST, json.dumps({"format": _FORMAT, "version": 1, "files": sorted(files)},
                                               indent=1) + "\n")


def write_site(runs: Sequence[tuple[Path | str, Report]], table: pd.DataFrame, folder: str | os.PathLike[str], *,
               sort: str = "max_f1", ascending: bool | None = None, sources: Sequence[str] | None = None,
               recall: str = "standard", title: str = "placebench leaderboard",
               built: datetime | None = None, progress: bool = True) -> Path:
    """Write the site of a leaderboard ``table`` (:func:`placebench.leaderboard.build_table` of ``runs``,
    built with ``sort``/``ascending``) into ``folder`` (see the module docstring); returns
    ``folder/index.html``.

    ``sources`` are the paths the runs were found under (shown in the header; default the run folders),
    ``recall`` the PR curves' x axis (``"standard"`` or ``"paper"``), ``built`` the time the header states
    (default now). ``progress``: a tqdm bar on stderr counts the groups whose figures are drawn (the long
    part; ``TQDM_DISABLE`` turns it off).
    """
    import sys
    from importlib.resources import files as package_files

    from tqdm.auto import tqdm

    from placebench.progress import show_progress
    from placebench.site.figures import group_figures

    out = Path(folder)
    old = check_site_folder(out)
    built = built or datetime.now(timezone.utc)
    groups = build_groups(table, runs, sort=sort, ascending=ascending)
    planned = {INDEX, *(f"{ASSETS_DIR}/{a}" for a in ASSETS),
               *(f"{FIGURES_DIR}/{g.id}-{kind}.png" for g in groups for kind in ("pr", "latency"))}
    with folder_lock(out):
        _write_manifest(out, old | planned)  # an interrupted build still owns everything it may have written
        written = {INDEX}
        templates = package_files("placebench.site") / "templates"
        for name in ASSETS:
            atomic_write(out / ASSETS_DIR / name, (templates / name).read_bytes())
            written.add(f"{ASSETS_DIR}/{name}")
        figures = {}
        for g in tqdm(groups, desc="leaderboard site figures", unit="group", disable=not show_progress(progress),
                      file=sys.stderr):
            figures[g.id] = group_figures(table, runs, out / FIGURES_DIR, group=g.name, stem=g.id, sort=sort,
                                          recall=recall)
            written |= {f.file for f in figures[g.id] if f.file}
        html = render_page(groups, figures, runs=[str(d) for d, _ in runs],
                           sources=list(sources) if sources is not None else [str(d) for d, _ in runs],
                           built=built, title=title)
        index = atomic_write(out / INDEX, html)
        _write_manifest(out, written)
        for stale in sorted((old | planned) - written):
            (out / stale).unlink(missing_ok=True)
    return index
