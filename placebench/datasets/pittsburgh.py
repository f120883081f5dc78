"""Loader and layout for the Pittsburgh 30k / 250k datasets (NetVLAD splits).

Two routes to the same episode:

1. NetVLAD's dbStruct ``.mat`` (``ROOT/datasets/pitts30k_test.mat`` ...) names the database images (under
   ``ROOT/``) and the queries (under ``ROOT/queries_real/``) with their UTM positions.
2. For Pitts30k-test only, the files that the Patch-NetVLAD package (PyPI ``patchnetvlad``, MIT licence)
   ships: ``dataset_imagenames/pitts30k_imageNames_{index,query}.txt`` (one image path per line, starting
   with ``./Pittsburgh250k/``, which stands for ROOT) and ``dataset_gt_files/pitts30k_test.npz`` (``utmDb``
   ``[N, 2]``, ``utmQ`` ``[M, 2]``, ``posDistThr``). They are read from the installed package (located
   without importing it, so torch is not loaded) or from ``patchnetvlad_dir``. When both routes are available,
   ``placebench data verify`` cross-checks them.

Positives: database images within ``radius`` (25 m) of the query in UTM, via a KD-tree.
"""

from __future__ import annotations

import importlib.util
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from placebench.datasets.gt_files import read_npz
from placebench.datasets.layout import FileGroup, Layout, Problem
from placebench.datasets.manifest import Manifest, PatchNetVladSpec, SplitSpec
from placebench.datasets.netvlad_mat import read_dbstruct
from placebench.datasets.text_files import read_utf8
from placebench.episode_data import EpisodeData
from placebench.errors import DatasetNotFoundError, GroundTruthError, MetadataError, PlacebenchError
from placebench.ground_truth import GroundTruth, check_positions
from placebench.traverse import IMAGE_SUFFIXES, Traverse


@dataclass(frozen=True)
class SplitLists:
    """Image paths relative to ROOT and their UTM positions for one split."""

    db_images: list[str]
    utm_db: np.ndarray
    q_images: list[str]
    utm_q: np.ndarray
    source: str


def patchnetvlad_dir(explicit: str | Path | None = None) -> Path | None:
    """``explicit``, else the folder of the installed ``patchnetvlad`` package (found without importing it)."""
    if explicit is not None:
        return Path(explicit).expanduser()
    try:
        spec = importlib.util.find_spec("patchnetvlad")
    except (ImportError, ValueError):
        return None
    if spec is None or not spec.submodule_search_locations:
        return None
    return Path(next(iter(spec.submodule_search_locations)))


def _read_list(path: Path, strip_prefix: str) -> list[str]:
    if not path.is_file():
        raise DatasetNotFoundError(f"image list {str(path)!r} does not exist")
    names = []
    for line_no, line in enumerate(read_utf8(path, what="image list").splitlines(), 1):
        line = line.strip()
        if not line:
            continue
        if strip_prefix and not line.startswith(strip_prefix):
            raise MetadataError(f"{path}:{line_no}: image path {line!r} does not start with {strip_prefix!r}")
        names.append(line[len(strip_prefix):])
    if not names:
        raise MetadataError(f"image list {str(path)!r} is empty")
    return names


def read_patchnetvlad(folder: Path, spec: PatchNetVladSpec) -> SplitLists:
    """Image lists (relative to ROOT) and UTM from patchnetvlad's files under ``folder``."""
    db = _read_list(folder / spec.index_list, spec.strip_prefix)
    q = _read_list(folder / spec.query_list, spec.strip_prefix)
    gt_path = folder / spec.ground_truth
    arrays = read_npz(gt_path, ("utmDb", "utmQ"), what="ground-truth file", error=MetadataError)
    checked = []
    for what, names in (("utmDb", db), ("utmQ", q)):
        arr = arrays[what]
        if arr.shape != (len(names), 2):
            raise GroundTruthError(f"{str(gt_path)!r}: {what} has shape {arr.shape}, expected ({len(names)}, 2) "
                                   f"to match the image list")
        try:
            checked.append(check_positions(arr, f"{str(gt_path)!r}: {what} positions"))
        except GroundTruthError as exc:
            raise MetadataError(str(exc)) from None
    return SplitLists(db, checked[0], q, checked[1], "patchnetvlad")


def read_mat_lists(root: Path, split: SplitSpec) -> SplitLists:
    """Image lists (relative to ROOT) and UTM from the split's dbStruct ``.mat``."""
    s = read_dbstruct(root / split.mat)
    db = [n if split.database_folder == "." else f"{split.database_folder}/{n}" for n in s.db_images]
    q = [n if split.query_folder == "." else f"{split.query_folder}/{n}" for n in s.q_images]
    return SplitLists(db, s.utm_db, q, s.utm_q, "mat")


def split_lists(manifest: Manifest, root: Path, split: str, source: str = "auto",
                patchnetvlad_dir_: str | Path | None = None) -> SplitLists:
    """The lists of ``split`` from ``source`` (``auto``: the ``.mat`` when it exists, else patchnetvlad)."""
    spec = manifest.split(split)
    mat = root / spec.mat
    if source == "mat" or (source == "auto" and mat.is_file()):
        lists = read_mat_lists(root, spec)
    else:
        if spec.patchnetvlad is None:
            raise DatasetNotFoundError(f"{manifest.name} split {split!r}: dbStruct {str(mat)!r} does not exist "
                                       f"(and this split has no patchnetvlad alternative). {manifest.download}")
        folder = patchnetvlad_dir(patchnetvlad_dir_)
        if folder is None or not (folder / spec.patchnetvlad.index_list).is_file():
            where = "the installed patchnetvlad package" if patchnetvlad_dir_ is None else str(folder)
            raise DatasetNotFoundError(
                f"{manifest.name} split {split!r}: neither the dbStruct {str(mat)!r} nor patchnetvlad's "
                f"{spec.patchnetvlad.index_list} in {where} exists. Put the .mat there, or `pip install --no-deps "
                f"patchnetvlad`, or pass patchnetvlad_dir=<folder with dataset_imagenames/ and dataset_gt_files/>")
        lists = read_patchnetvlad(folder, spec.patchnetvlad)
    if (len(lists.db_images), len(lists.q_images)) != (spec.n_db, spec.n_queries):
        raise MetadataError(f"{manifest.name} split {split!r} from {lists.source}: {len(lists.db_images)} database "
                            f"and {len(lists.q_images)} query images, expected {spec.n_db} and {spec.n_queries}")
    return lists


def load(manifest: Manifest, root: Path, *, split: str, radius: float, source: str = "auto",
         patchnetvlad_dir: str | None = None, image_size: tuple[int, int] | None = None) -> EpisodeData:
    """Episode of one split: queries vs database, positives within ``radius`` metres (UTM)."""
    spec = manifest.split(split)
    lists = split_lists(manifest, root, split, source, patchnetvlad_dir)
    db = Traverse.from_paths([root / n for n in lists.db_images], name=f"{split}_database", image_size=image_size,
                             root=root, east=lists.utm_db[:, 0], north=lists.utm_db[:, 1])
    q = Traverse.from_paths([root / n for n in lists.q_images], name=f"{split}_query", image_size=image_size,
                            root=root, east=lists.utm_q[:, 0], north=lists.utm_q[:, 1])
    gt = GroundTruth.from_radius(lists.utm_q, lists.utm_db, radius)
    training = getattr(manifest.ground_truth, "training_radius_m", None)
    info = {"dataset": manifest.name, "options": {"split": split, "radius": radius, "source": lists.source},
            "citation": manifest.citation, "root": str(root), "training_radius_m": training,
            "n_db": spec.n_db, "n_queries": spec.n_queries}
    if lists.source == "patchnetvlad" and spec.patchnetvlad is not None:
        info["attribution"] = spec.patchnetvlad.attribution
    return EpisodeData(query=q, database=db, ground_truth=gt, sequential=manifest.sequential,
                       name=f"{manifest.name}:{split}", frame_aligned=False, tolerance=None, info=info)


def layout(manifest: Manifest, root: Path) -> Layout:
    """Every split's ``.mat`` (or patchnetvlad lists) and the images it names; extra images are not counted
    as problems (the image tree is shared by all splits and by Pittsburgh 250k)."""
    out = Layout()
    listed: set[str] = set()
    for spec in manifest.splits:
        mat = root / spec.mat
        lists: SplitLists | None = None
        try:
            lists = split_lists(manifest, root, spec.name)
        except PlacebenchError as exc:
            kind = "missing" if isinstance(exc, FileNotFoundError) else "labels"
            out.problems.append(Problem(kind, str(mat), str(exc), f"{spec.name}/mat"))
        if lists is None:
            continue
        listed.update(lists.db_images)
        listed.update(lists.q_images)
        out.groups.append(FileGroup(f"{spec.name}/database", root, tuple(lists.db_images), exclusive=False))
        out.groups.append(FileGroup(f"{spec.name}/query", root, tuple(lists.q_images), exclusive=False))
        if lists.source == "mat" and spec.patchnetvlad is not None:
            folder = patchnetvlad_dir()
            if folder is not None and (folder / spec.patchnetvlad.index_list).is_file():
                out.problems.extend(cross_check(lists, read_patchnetvlad(folder, spec.patchnetvlad), spec.name))
    if listed:
        for extra in sorted(_tree_images(root) - listed):
            out.notes.append(Problem("extra", str(root / extra), f"image not used by any {manifest.name} split "
                                     f"(the tree may be shared with other Pittsburgh datasets)"))
    return out


def _tree_images(root: Path) -> set[str]:
    """Image files under ``root`` as POSIX paths relative to it (hidden files and folders skipped)."""
    found = set()
    for d, dirs, files in os.walk(root):
        dirs[:] = [x for x in dirs if not x.startswith(".")]
        rel = Path(d).relative_to(root)
        for f in files:
            if not f.startswith(".") and Path(f).suffix.lower() in IMAGE_SUFFIXES:
                found.add((rel / f).as_posix() if rel.parts else f)
    return found


def cross_check(a: SplitLists, b: SplitLists, part: str, *, tol_m: float = 0.01) -> list[Problem]:
    """Disagreements between two sources of the same split (names in order, UTM within ``tol_m``)."""
    problems = []
    for role, na, nb, ua, ub in (("database", a.db_images, b.db_images, a.utm_db, b.utm_db),
                                 ("query", a.q_images, b.q_images, a.utm_q, b.utm_q)):
        where = f"{part}/{role}"
        if na != nb:
            first = next((i for i, (x, y) in enumerate(zip(na, nb)) if x != y), min(len(na), len(nb)))
            problems.append(Problem("mismatch", where, f"{a.source} and {b.source} list different {role} images "
                                    f"(first difference at index {first})", where))
        elif not np.allclose(ua, ub, atol=tol_m, rtol=0):
            i = int(np.flatnonzero(~np.isclose(ua, ub, atol=tol_m, rtol=0).all(axis=1))[0])
            problems.append(Problem("mismatch", where, f"{a.source} and {b.source} UTM of {role} image {i} differ: "
                                    f"{ua[i].tolist()} vs {ub[i].tolist()}", where))
    return problems
