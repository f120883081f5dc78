"""What a local copy of a dataset must contain, and checking a copy against it (``placebench data verify``).

A manifest's ``layout`` function (``"module:function"``) maps ``(manifest, root)`` to a :class:`Layout`: the
groups of files a usable copy holds (one group per traverse, split or label file) plus any problems found
while working that out (a missing ``.mat`` or label file, a label file that does not parse). :func:`verify`
then checks every group: folders present, no missing file, no extra file where the folder is exclusive to
the group, the expected count, and every image decodable.
"""

from __future__ import annotations

import os
from collections.abc import Iterable
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path

from PIL import Image
from tqdm import tqdm

from placebench.datasets.manifest import Manifest, get_manifest, resolve_callable
from placebench.errors import ManifestError, UnknownNameError
from placebench.progress import show_progress
from placebench.traverse import IMAGE_SUFFIXES, mode_note, to_rgb8

#: problem kinds, in the order the CLI prints them
PROBLEM_KINDS = ("manifest", "root", "missing", "extra", "count", "undecodable", "labels", "mismatch")


@dataclass(frozen=True)
class Problem:
    """One thing wrong with a local copy: ``kind`` (one of :data:`PROBLEM_KINDS`), where, and what."""

    kind: str
    path: str
    detail: str
    part: str = ""


@dataclass(frozen=True)
class FileGroup:
    """Files one part of a dataset (a traverse, a split's images, a label file) must have.

    ``names`` are paths relative to ``folder`` in order; ``None`` when the names are unknown (then only
    ``count`` images are expected). ``exclusive``: any other file in ``folder`` is an *extra* file.
    ``images``: the files are images and must decode.
    """

    part: str
    folder: Path
    names: tuple[str, ...] | None
    count: int | None = None
    exclusive: bool = True
    images: bool = True

    @property
    def expected(self) -> int:
        return len(self.names) if self.names is not None else int(self.count or 0)


@dataclass
class Layout:
    """The expected file groups of a copy, the problems found while building them, and notes: findings
    that are worth saying but do not make a copy unusable (extra images in a tree shared with other
    datasets)."""

    groups: list[FileGroup] = field(default_factory=list)
    problems: list[Problem] = field(default_factory=list)
    notes: list[Problem] = field(default_factory=list)


@dataclass
class VerifyReport:
    """The outcome of :func:`verify`: ``ok`` only when there is no problem at all."""

    dataset: str
    root: Path
    problems: list[Problem]
    counts: dict[str, tuple[int, int]]  # part -> (found, expected)
    notes: list[Problem] = field(default_factory=list)

    @property
    def ok(self) -> bool:
        return not self.problems

    def by_kind(self) -> dict[str, list[Problem]]:
        out: dict[str, list[Problem]] = {}
        for p in self.problems:
            out.setdefault(p.kind, []).append(p)
        return out


def traverse_layout(manifest: Manifest, root: Path) -> Layout:
    """Layout of a dataset whose traverses are folders with a file-name ``pattern`` (Gardens Point)."""
    layout = Layout()
    for t in manifest.traverses:
        if t.folder is None:
            continue
        names = t.file_names()
        layout.groups.append(FileGroup(t.name, root / t.folder, None if names is None else tuple(names), t.count))
    for f in manifest.label_files:
        p = root / f.path
        layout.groups.append(FileGroup(f.path, p.parent, (p.name,), 1, exclusive=False, images=False))
    return layout


def decode_problem(path: Path) -> str | None:
    """``None`` if ``path`` decodes as an image, else the decoder's complaint (see :func:`decode_check`)."""
    return decode_check(path)[0]


def decode_check(path: Path) -> tuple[str | None, str | None]:
    """``(problem, note)`` for the image ``path``: the decoder's complaint (``None``: it decodes as placebench
    decodes it) and what decoding does to a pixel format that is not plain 8-bit (``None``: nothing), e.g.
    16-bit grayscale scaled to 8 bits (:func:`placebench.traverse.mode_note`).

    JPEGs are decoded at reduced scale (Pillow's ``draft``), which still reads every byte of the stream, so
    truncated or corrupt files are found at a fraction of the cost of a full decode.
    """
    try:
        with Image.open(path) as img:
            img.draft("RGB", (64, 64))
            img.load()
            note = mode_note(img)
            to_rgb8(img, path)
    except Exception as exc:
        return f"{type(exc).__name__}: {exc}", None
    return None, note


def _listing(folder: Path, recursive: bool) -> set[str]:
    if recursive:
        return {os.path.relpath(os.path.join(d, f), folder) for d, _, files in os.walk(folder) for f in files
                if not f.startswith(".")}
    return {p.name for p in folder.iterdir() if p.is_file() and not p.name.startswith(".")}


def check_groups(groups: Iterable[FileGroup], *, decode: bool = True, progress: bool = True,
                 workers: int = 4) -> tuple[list[Problem], dict[str, tuple[int, int]], list[Problem]]:
    """Check each group on disk; returns the problems, ``part -> (found, expected)`` counts and notes (an
    image's pixel format that decoding converts, kind ``"mode"``)."""
    problems: list[Problem] = []
    notes: list[Problem] = []
    counts: dict[str, tuple[int, int]] = {}
    to_decode: list[tuple[str, Path]] = []
    for g in groups:
        found_before = counts.get(g.part, (0, 0))
        if not g.folder.is_dir():
            problems.append(Problem("missing", str(g.folder), f"folder expected here ({g.expected} file(s))", g.part))
            counts[g.part] = (found_before[0], found_before[1] + g.expected)
            continue
        if g.names is not None:
            present = []
            for name in g.names:
                p = g.folder / name
                if p.is_file():
                    present.append(p)
                else:
                    problems.append(Problem("missing", str(p), "expected file is absent", g.part))
            if g.exclusive:
                nested = any("/" in n for n in g.names)
                expected = set(g.names)
                for extra in sorted(_listing(g.folder, nested) - expected):
                    problems.append(Problem("extra", str(g.folder / extra), "file not in the dataset", g.part))
        else:
            present = sorted(p for p in g.folder.iterdir() if p.is_file() and p.suffix.lower() in IMAGE_SUFFIXES)
            if g.count is not None and len(present) != g.count:
                problems.append(Problem("count", str(g.folder), f"{len(present)} image(s), expected {g.count}",
                                        g.part))
        counts[g.part] = (found_before[0] + len(present), found_before[1] + g.expected)
        if g.images and decode:
            to_decode.extend((g.part, p) for p in present)
    if to_decode:
        with ThreadPoolExecutor(max_workers=max(1, workers)) as pool:
            results = pool.map(lambda item: decode_check(item[1]), to_decode, chunksize=64)
            for (part, path), (err, note) in tqdm(zip(to_decode, results), total=len(to_decode), desc="decoding",
                                                  unit="img", disable=not show_progress(progress), leave=False):
                if err is not None:
                    problems.append(Problem("undecodable", str(path), err, part))
                if note is not None:
                    notes.append(Problem("mode", str(path), note, part))
    return problems, counts, notes


def part_names(manifest: Manifest) -> list[str]:
    """The names ``verify(..., part=...)`` accepts: traverses, routes, splits and label files of the manifest."""
    names = [t.name for t in manifest.traverses if t.folder is not None] + [r.name for r in manifest.routes]
    names += [s.name for s in manifest.splits] + [f.path for f in manifest.label_files]
    return sorted(dict.fromkeys(names))


def _selects(part: str | None, name: str) -> bool:
    return part is None or name == part or name.startswith((part + "/", part + "_"))


def verify(dataset: str | Manifest, root: str | os.PathLike[str], *, part: str | None = None,
           decode: bool = True, progress: bool = True) -> VerifyReport:
    """Check a local copy of ``dataset`` under ``root`` against its manifest.

    ``part`` restricts the check to one traverse / split / route / label file (a group whose part name equals
    it or starts with ``part + "/"`` or ``part + "_"``); a name that selects nothing raises
    :class:`~placebench.errors.UnknownNameError` listing the valid ones (before anything is read), so a typo
    never reports a broken copy as usable. ``decode=False`` skips decoding images.

    The manifest's ``loader`` and ``layout`` functions must import: a copy that ``placebench.datasets.load``
    cannot read is not usable, so a missing loader module is a ``manifest`` problem.
    """
    manifest = get_manifest(dataset) if isinstance(dataset, str) else dataset
    root = Path(root).expanduser()
    valid = part_names(manifest)
    if part is not None and part not in valid and not any(_selects(part, n) for n in valid):
        raise UnknownNameError(f"part of dataset {manifest.name!r}", part, valid)
    problems: list[Problem] = []
    for fieldname, spec in (("loader", manifest.loader), ("layout", manifest.layout)):
        if spec is None:
            continue
        try:
            resolve_callable(spec, what=f"manifest {manifest.name!r} field {fieldname!r}")
        except ManifestError as exc:
            problems.append(Problem("manifest", f"{manifest.name}.{fieldname}", str(exc)))
    if not root.is_dir():
        problems.append(Problem("root", str(root), "dataset root does not exist or is not a directory"))
        return VerifyReport(manifest.name, root, problems, {})
    try:
        layout_fn = resolve_callable(manifest.layout or "placebench.datasets.layout:traverse_layout",
                                     what=f"manifest {manifest.name!r} field 'layout'")
    except ManifestError:
        return VerifyReport(manifest.name, root, problems, {})  # named above; no file list to check against
    layout: Layout = layout_fn(manifest, root)
    groups = [g for g in layout.groups if _selects(part, g.part)]
    pre = [p for p in layout.problems if _selects(part, p.part) or not p.part]
    found, counts, mode_notes = check_groups(groups, decode=decode, progress=progress)
    notes = [n for n in layout.notes if _selects(part, n.part) or not n.part] + mode_notes
    return VerifyReport(manifest.name, root, problems + pre + found, counts, notes)
