"""Dataset manifests: a versioned, validated, declarative description of each dataset.

A manifest is one JSON file, ``<name>.json``, in ``data_manifests/`` (source tree, editable install) or in
``placebench/_manifests/`` (where the wheel puts the same files). Users add their own datasets by pointing
the environment variable ``PLACEBENCH_MANIFESTS`` at one or more extra folders (``os.pathsep``-separated).

A manifest says where the data comes from (citation, licence, URL, how to download), what a local copy
looks like (traverses: folder, file-name pattern and count; label files; splits with their ``.mat`` file),
how ground truth is defined (frame tolerance or metric radius), whether frames are sequential, and which
``load()`` options exist (name, type, default, choices). Registration is data: ``loader`` names the
function that builds an :class:`~placebench.episode_data.EpisodeData` as a ``"module:function"`` string,
``layout`` names the function that lists the files a copy must have (used by ``placebench data verify``).

Schema version 1 (``"schema_version": 1``). Every model forbids unknown fields and uses strict types
(``"5"`` is not an int), so a typo in a manifest fails loudly with :class:`~placebench.errors.ManifestError`.

Minimal example (a dataset of two aligned folders)::

    {
      "schema_version": 1,
      "name": "my_route",
      "title": "My route, day vs night",
      "description": "Two frame-aligned traverses of one route.",
      "citation": "Me, 2024.",
      "license": "CC BY 4.0",
      "url": "https://example.org/my_route",
      "download": "Unpack my_route.zip into ROOT.",
      "loader": "placebench.datasets.gardens_point:load_aligned",
      "layout": "placebench.datasets.layout:traverse_layout",
      "sequential": true,
      "frame_aligned": true,
      "traverses": [
        {"name": "day", "folder": "day", "pattern": "{index:04d}.png", "count": 100},
        {"name": "night", "folder": "night", "pattern": "{index:04d}.png", "count": 100}
      ],
      "ground_truth": {"rule": "tolerance", "tolerance": 2, "reference": "frame_index"},
      "options": {
        "query": {"type": "str", "default": "night", "choices": ["day", "night"], "description": "query"},
        "database": {"type": "str", "default": "day", "choices": ["day", "night"], "description": "db"},
        "tolerance": {"type": "int", "default": 2, "description": "frame tolerance"}
      }
    }
"""

from __future__ import annotations

import importlib
import json
import numbers
import os
import re
from collections.abc import Callable
from functools import lru_cache
from pathlib import Path
from typing import Annotated, Any, Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator, model_validator

from placebench.errors import ManifestError, UnknownNameError

#: the schema version this code reads and writes
SCHEMA_VERSION = 1
#: environment variable with extra manifest folders (``os.pathsep``-separated)
MANIFEST_PATH_ENV = "PLACEBENCH_MANIFESTS"

_NAME = r"^[a-z][a-z0-9_]*$"
_CALLABLE = r"^[A-Za-z_][\w.]*:[A-Za-z_]\w*$"


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", strict=True, frozen=True)


def _relative_posix(value: str) -> str:
    if not value or value.startswith("/") or "\\" in value or ".." in value.split("/"):
        raise ValueError(f"must be a relative POSIX path inside the dataset root without '..', got {value!r}")
    return value


class TraverseSpec(_Strict):
    """One traverse (an ordered image sequence) of a dataset, and where its files live under the root.

    ``pattern`` is a :meth:`str.format` template with ``{index}`` (0-based), e.g. ``"Image{index:03d}.jpg"``;
    when it is omitted the file names come from a list (a label file or a ``.mat``) and only ``count`` is
    checked. ``folder`` is ``null`` for generated traverses (the synthetic route), which have no files.
    """

    name: Annotated[str, Field(pattern=_NAME)]
    folder: str | None = None
    count: Annotated[int, Field(gt=0)]
    pattern: str | None = None
    description: str = ""

    @field_validator("folder")
    @classmethod
    def _folder(cls, v: str | None) -> str | None:
        return None if v is None else _relative_posix(v)

    @field_validator("pattern")
    @classmethod
    def _pattern(cls, v: str | None) -> str | None:
        if v is None:
            return v
        try:
            a, b = v.format(index=0), v.format(index=1)
        except (KeyError, IndexError, ValueError, AttributeError, TypeError) as exc:  # "{index.x}", "{index[0]}"
            raise ValueError(f"pattern {v!r} must be a str.format template using only {{index}}") from exc
        if a == b or "/" in a:
            raise ValueError(f"pattern {v!r} must contain {{index}} and name a file (no '/')")
        return v

    def file_names(self) -> list[str] | None:
        """The expected file names in order (``None`` when the names come from a list file)."""
        if self.pattern is None:
            return None
        return [self.pattern.format(index=i) for i in range(self.count)]


class LabelFileSpec(_Strict):
    """A label / ground-truth file a copy must contain (``format`` names its documented format)."""

    path: str
    format: str
    description: str = ""

    @field_validator("path")
    @classmethod
    def _path(cls, v: str) -> str:
        return _relative_posix(v)


class PatchNetVladSpec(_Strict):
    """File names (inside the ``patchnetvlad`` package or a copy of its folders) for one split.

    Image paths in the name lists start with ``strip_prefix`` (``./Pittsburgh250k/``), which stands for the
    dataset root.
    """

    index_list: str
    query_list: str
    ground_truth: str
    strip_prefix: str = ""
    attribution: str


class SplitSpec(_Strict):
    """One split of a NetVLAD-style dataset: its dbStruct ``.mat`` file and its expected sizes.

    Database image names in the ``.mat`` are relative to ``database_folder``, query names to ``query_folder``
    (both relative to the dataset root).
    """

    name: Annotated[str, Field(pattern=_NAME)]
    mat: str
    database_folder: str = "."
    query_folder: str = "queries_real"
    n_db: Annotated[int, Field(gt=0)]
    n_queries: Annotated[int, Field(gt=0)]
    patchnetvlad: PatchNetVladSpec | None = None
    description: str = ""

    @field_validator("mat", "database_folder", "query_folder")
    @classmethod
    def _mat(cls, v: str) -> str:
        return _relative_posix(v)


class RouteSpec(_Strict):
    """One route of a route-structured dataset (West Lake): its database and query traverses."""

    name: Annotated[str, Field(pattern=_NAME)]
    database: str
    query: str
    labels: str
    description: str = ""


class ToleranceRule(_Strict):
    """Positives of query i: database frames within ``tolerance`` of its reference frame m_i.

    ``reference`` says where m_i comes from: ``frame_index`` (m_i = i, frame-aligned traverses) or
    ``label_file`` (the match column of the label file; queries without a match have no positive).
    """

    rule: Literal["tolerance"]
    tolerance: Annotated[int, Field(ge=0)]
    reference: Literal["frame_index", "label_file"]
    also_report: list[Annotated[int, Field(ge=0)]] = []
    description: str = ""


class RadiusRule(_Strict):
    """Positives of a query: database images within ``radius_m`` metres (UTM, Euclidean, ``<=``)."""

    rule: Literal["radius"]
    radius_m: Annotated[float, Field(gt=0)]
    training_radius_m: Annotated[float, Field(gt=0)] | None = None
    description: str = ""


class GeneratedRule(_Strict):
    """Ground truth computed by the loader itself (the synthetic route knows its own answers)."""

    rule: Literal["generated"]
    description: str


GroundTruthRule = Annotated[ToleranceRule | RadiusRule | GeneratedRule, Field(discriminator="rule")]

#: accepted Python types per option type (numpy scalars included: numbers.Integral / numbers.Real)
_OPTION_TYPES: dict[str, tuple[type, ...]] = {"str": (str,), "int": (numbers.Integral,), "float": (numbers.Real,),
                                              "bool": (bool, np.bool_)}
_CONVERT: dict[str, Callable[[Any], Any]] = {"str": str, "int": int, "float": float, "bool": bool}


class OptionSpec(_Strict):
    """One keyword option of ``placebench.datasets.load(name, **options)``."""

    type: Literal["str", "int", "float", "bool"]
    default: str | int | float | bool | None
    choices: list[str | int] | None = None
    nullable: bool = False
    description: str

    @model_validator(mode="after")
    def _default_fits(self) -> OptionSpec:
        self.check(self.default, "default")
        return self

    def check(self, value: Any, what: str) -> Any:
        """Return ``value`` if it fits this option, else raise ``ValueError`` saying what was expected."""
        if value is None:
            if self.nullable:
                return None
            raise ValueError(f"{what} must be a {self.type}, got None")
        is_bool = isinstance(value, (bool, np.bool_))
        ok = isinstance(value, _OPTION_TYPES[self.type]) and (self.type == "bool") == is_bool
        if not ok:
            raise ValueError(f"{what} must be a {self.type}, got {type(value).__name__} {value!r}")
        value = _CONVERT[self.type](value)
        if self.choices is not None and value not in self.choices:
            raise ValueError(f"{what} must be one of {self.choices}, got {value!r}")
        return value


class Manifest(_Strict):
    """A dataset manifest (schema version 1). See the module docstring for an example."""

    schema_version: Literal[1]
    name: Annotated[str, Field(pattern=_NAME)]
    title: str
    description: str
    citation: str
    license: str
    url: str
    download: str
    attribution: str | None = None
    loader: Annotated[str, Field(pattern=_CALLABLE)]
    layout: Annotated[str, Field(pattern=_CALLABLE)] | None = None
    sequential: bool
    frame_aligned: bool
    traverses: list[TraverseSpec] = []
    routes: list[RouteSpec] = []
    splits: list[SplitSpec] = []
    label_files: list[LabelFileSpec] = []
    scene_vocabulary: str | None = None
    ground_truth: GroundTruthRule
    options: dict[str, OptionSpec] = {}

    @model_validator(mode="after")
    def _consistent(self) -> Manifest:
        names = [t.name for t in self.traverses]
        dup = {n for n in names if names.count(n) > 1}
        if dup:
            raise ValueError(f"traverse names must be unique, repeated: {sorted(dup)}")
        for route in self.routes:
            for role in ("database", "query"):
                if getattr(route, role) not in names:
                    raise ValueError(f"route {route.name!r}: {role} traverse {getattr(route, role)!r} is not "
                                     f"one of the traverses {names}")
            if route.labels not in {f.path for f in self.label_files}:
                raise ValueError(f"route {route.name!r}: labels {route.labels!r} is not one of label_files")
        splits = [s.name for s in self.splits]
        if len(set(splits)) != len(splits):
            raise ValueError(f"split names must be unique, got {splits}")
        for key, opt in self.options.items():
            if not re.match(_NAME, key):
                raise ValueError(f"option name {key!r} must match {_NAME}")
            if key in ("query", "database") and opt.choices is not None:
                unknown = set(opt.choices) - set(names)
                if unknown:
                    raise ValueError(f"option {key!r}: choices {sorted(unknown)} are not traverses")
            if key == "route" and opt.choices is not None:
                unknown = set(opt.choices) - {r.name for r in self.routes}
                if unknown:
                    raise ValueError(f"option 'route': choices {sorted(unknown)} are not routes")
            if key == "split" and opt.choices is not None:
                unknown = set(opt.choices) - set(splits)
                if unknown:
                    raise ValueError(f"option 'split': choices {sorted(unknown)} are not splits")
        return self

    # --- helpers ------------------------------------------------------------------------------------
    def traverse(self, name: str) -> TraverseSpec:
        for t in self.traverses:
            if t.name == name:
                return t
        raise UnknownNameError(f"traverse of dataset {self.name!r}", name, [t.name for t in self.traverses])

    def route(self, name: str) -> RouteSpec:
        for r in self.routes:
            if r.name == name:
                return r
        raise UnknownNameError(f"route of dataset {self.name!r}", name, [r.name for r in self.routes])

    def split(self, name: str) -> SplitSpec:
        for s in self.splits:
            if s.name == name:
                return s
        raise UnknownNameError(f"split of dataset {self.name!r}", name, [s.name for s in self.splits])

    def resolve_options(self, options: dict[str, Any]) -> dict[str, Any]:
        """Defaults filled in and every value checked; unknown keys raise :class:`DatasetOptionError`."""
        from placebench.errors import DatasetOptionError

        unknown = sorted(set(options) - set(self.options))
        if unknown:
            raise DatasetOptionError(f"dataset {self.name!r} has no option {unknown[0]!r}; its options are: "
                                     f"{', '.join(sorted(self.options)) or '(none)'}")
        out = {}
        for key, spec in self.options.items():
            value = options.get(key, spec.default)
            try:
                out[key] = spec.check(value, f"option {key!r} of dataset {self.name!r}")
            except ValueError as exc:
                raise DatasetOptionError(str(exc)) from None
        return out

    def ground_truth_summary(self) -> str:
        """One line: how ground truth is defined (for ``placebench data list``)."""
        gt = self.ground_truth
        if isinstance(gt, ToleranceRule):
            also = f" (also {', '.join(map(str, gt.also_report))})" if gt.also_report else ""
            src = "frame index" if gt.reference == "frame_index" else "labelled match"
            return f"±{gt.tolerance} frames of the {src}{also}"
        if isinstance(gt, RadiusRule):
            train = f"; training {gt.training_radius_m:g} m" if gt.training_radius_m else ""
            return f"within {gt.radius_m:g} m (UTM){train}"
        return gt.description

    def count_summary(self) -> str:
        """Traverse / split sizes in one line (for ``placebench data list``)."""
        if self.splits:
            return "; ".join(f"{s.name}: {s.n_db} db / {s.n_queries} q" for s in self.splits)
        if self.routes:
            return "; ".join(f"{r.name}: {self.traverse(r.database).count} db / {self.traverse(r.query).count} q"
                             for r in self.routes)
        return ", ".join(f"{t.name} {t.count}" for t in self.traverses)


def resolve_callable(spec: str, *, what: str) -> Callable[..., Any]:
    """Import ``"module:function"`` and return the function; errors name the manifest field."""
    module_name, _, attr = spec.partition(":")
    try:
        module = importlib.import_module(module_name)
    except ModuleNotFoundError as exc:
        raise ManifestError(f"{what} {spec!r}: module {module_name!r} cannot be imported ({exc})") from exc
    except Exception as exc:  # the module exists but fails while importing (SyntaxError, ImportError, ...)
        raise ManifestError(f"{what} {spec!r}: module {module_name!r} fails to import ({type(exc).__name__}: "
                            f"{exc})") from exc
    fn = getattr(module, attr, None)
    if not callable(fn):
        raise ManifestError(f"{what} {spec!r}: module {module_name!r} has no function {attr!r}")
    return fn


# --- discovery ----------------------------------------------------------------------------------------
def builtin_manifest_dir() -> Path | None:
    """The folder of the built-in manifests: ``placebench/_manifests`` in a wheel, else the repo's
    ``data_manifests/`` (editable install or source checkout); ``None`` if neither exists."""
    pkg = Path(__file__).resolve().parent.parent
    for candidate in (pkg / "_manifests", pkg.parent / "data_manifests"):
        if candidate.is_dir():
            return candidate
    return None


def manifest_dirs() -> list[Path]:
    """Folders searched for manifests, in order: the built-in one, then ``$PLACEBENCH_MANIFESTS``."""
    dirs = []
    builtin = builtin_manifest_dir()
    if builtin is not None:
        dirs.append(builtin)
    for part in os.environ.get(MANIFEST_PATH_ENV, "").split(os.pathsep):
        if part:
            dirs.append(Path(part).expanduser())
    return dirs


def parse_manifest(text: str, source: str = "<string>") -> Manifest:
    """Validate manifest JSON text; raises :class:`ManifestError` listing each bad field."""
    try:
        data = json.loads(text)
    except (json.JSONDecodeError, RecursionError) as exc:
        raise ManifestError(f"manifest {source}: not valid JSON ({exc})") from exc
    if isinstance(data, dict) and data.get("schema_version") not in (SCHEMA_VERSION, None):
        raise ManifestError(f"manifest {source}: schema_version {data.get('schema_version')!r} is not supported; "
                            f"this placebench reads version {SCHEMA_VERSION}")
    try:
        return Manifest.model_validate_json(text, strict=True)
    except ValidationError as exc:
        problems = "; ".join(f"field {'.'.join(map(str, e['loc'])) or '(root)'}: {e['msg']}"
                             + (f" (got {e['input']!r})" if e["type"] != "missing" and not isinstance(
                                 e["input"], dict) else "")
                             for e in exc.errors())
        raise ManifestError(f"manifest {source}: {problems}") from None


def read_manifest(path: str | os.PathLike[str]) -> Manifest:
    """Read and validate one manifest file; its name must be ``<manifest.name>.json``."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise ManifestError(f"manifest {str(path)!r} cannot be read as UTF-8 text: {exc}") from exc
    manifest = parse_manifest(text, repr(str(path)))
    if path.stem != manifest.name:
        raise ManifestError(f"manifest {str(path)!r}: file name must be {manifest.name}.json (its 'name' field)")
    return manifest


def _discover(dirs: tuple[Path, ...]) -> dict[str, tuple[Path, Manifest]]:
    found: dict[str, tuple[Path, Manifest]] = {}
    for folder in dirs:
        if not folder.is_dir():
            continue
        for path in sorted(folder.glob("*.json")):
            manifest = read_manifest(path)
            if manifest.name in found:
                raise ManifestError(f"dataset {manifest.name!r} is defined twice: {str(found[manifest.name][0])!r} "
                                    f"and {str(path)!r}")
            found[manifest.name] = (path, manifest)
    return found


def _all() -> dict[str, tuple[Path, Manifest]]:
    dirs = tuple(manifest_dirs())
    # cache on (folder, file names, mtimes) so edits and new files are seen
    return _discover_keyed(dirs, tuple((p, p.stat().st_mtime_ns) for d in dirs if d.is_dir()
                                       for p in sorted(d.glob("*.json"))))


@lru_cache(maxsize=8)
def _discover_keyed(dirs: tuple[Path, ...], _key: tuple) -> dict[str, tuple[Path, Manifest]]:
    return _discover(dirs)


def list_manifests() -> list[Manifest]:
    """Every known manifest, sorted by name."""
    return [m for _, (_, m) in sorted(_all().items())]


def manifest_path(name: str) -> Path:
    """The file a manifest was read from."""
    return _get(name)[0]


def get_manifest(name: str) -> Manifest:
    """The manifest of dataset ``name``; :class:`UnknownNameError` lists the known names."""
    return _get(name)[1]


def _get(name: str) -> tuple[Path, Manifest]:
    found = _all()
    if name not in found:
        raise UnknownNameError("dataset", name, list(found))
    return found[name]
