"""Packaging: the wheel carries the dataset manifests (placebench/_manifests), the leaderboard page's template
and assets, and the console script."""

from __future__ import annotations

import importlib.util
import json
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
BUILTIN = ("gardens_point", "pittsburgh30k", "pittsburgh250k", "west_lake")


def test_manifests_found_from_source_tree():
    from placebench.datasets.manifest import builtin_manifest_dir

    d = builtin_manifest_dir()
    assert d is not None and all((d / f"{n}.json").is_file() for n in BUILTIN)


@pytest.mark.skipif(importlib.util.find_spec("hatchling") is None, reason="hatchling (the build backend, in the "
                    "[dev] extra) is not installed, and tests never download it")
def test_wheel_contains_manifests(tmp_path):
    from packaging.requirements import Requirement

    out = tmp_path / "wheel"
    subprocess.run([sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation", "--no-index", "-q",
                    "-w", str(out), str(ROOT)], check=True, capture_output=True, timeout=300)
    wheels = list(out.glob("placebench-*.whl"))
    assert len(wheels) == 1
    with zipfile.ZipFile(wheels[0]) as zf:
        names = set(zf.namelist())
        for n in BUILTIN:
            member = f"placebench/_manifests/{n}.json"
            assert member in names, f"{member} missing from {wheels[0].name}"
            assert json.loads(zf.read(member))["name"] == n
        assert "placebench/datasets/manifest.py" in names
        # package data: `placebench new-localizer`'s templates, the leaderboard page's template and assets
        from placebench.scaffold import FILES
        from placebench.site.write import ASSETS, TEMPLATE

        assert {f"placebench/templates/localizer/{t}" for t in FILES.values()} <= names
        for name in (TEMPLATE, *ASSETS):
            assert f"placebench/site/templates/{name}" in names, f"{name} missing from {wheels[0].name}"
        entry_points = next(n for n in names if n.endswith(".dist-info/entry_points.txt"))
        eps = zf.read(entry_points).decode()
        assert "placebench = placebench.cli.main:main" in eps
        # the torch plugins declare the extra they need (read by `placebench localizers list`), the numpy ones none
        assert "unified = baselines.unified.localizer:UnifiedLocalizer [torch]" in eps
        assert "train = baselines.training.cli [torch]" in eps
        assert "pixel-nn = baselines.sanity:PixelNNLocalizer\n" in eps
        assert "[pytest11]\nplacebench = placebench.pytest_plugin" in eps  # the authors' fixtures, on install
        metadata = zf.read(next(n for n in names if n.endswith(".dist-info/METADATA"))).decode()
        requires = [Requirement(line.split(":", 1)[1]) for line in metadata.splitlines()
                    if line.startswith("Requires-Dist:")]
        assert not {r.name for r in requires if r.marker is None} & set(HEAVY)
        assert any(r.name == "torch" and r.marker.evaluate({"extra": "torch"}) for r in requires if r.marker)


# --- the lean core (issue 14, item 11) ----------------------------------------------------------------------
HEAVY = ("torch", "torchvision", "faiss-cpu", "timm")
NUMPY_LOCALIZERS = ("baselines/sanity.py", "baselines/seqslam.py")  # pixel-nn, random, oracle; seqslam


def _pyproject() -> dict:
    tomllib = pytest.importorskip("tomllib")  # Python 3.11+
    return tomllib.loads((ROOT / "pyproject.toml").read_text(encoding="utf-8"))


def _req_name(req: str) -> str:
    from packaging.requirements import Requirement
    from packaging.utils import canonicalize_name

    return canonicalize_name(Requirement(req).name)


def test_core_dependencies_leave_torch_to_the_torch_extra() -> None:
    from packaging.requirements import Requirement

    project = _pyproject()["project"]
    core = {_req_name(r) for r in project["dependencies"]}
    assert not core & set(HEAVY), f"the core pulls {sorted(core & set(HEAVY))}"
    torch_extra = {Requirement(r).name: Requirement(r).specifier for r in project["optional-dependencies"]["torch"]}
    assert set(torch_extra) == {"torch", "torchvision", "faiss-cpu", "numba", "llvmlite"}  # numba: the exact index
    assert torch_extra["torch"].contains("2.14.1") and not torch_extra["torch"].contains("2.14.2")
    assert torch_extra["torchvision"].contains("0.29.1") and not torch_extra["torchvision"].contains("0.29.2")
    for extra in ("dev", "lite0"):  # the test suite and the quick start get torch through dev
        assert any(r.startswith("placebench[") and "torch" in r[11:-1].split(",")
                   for r in project["optional-dependencies"][extra]), extra


def _imports(path: Path) -> set[str]:
    """Top-level names of every absolute import in ``path``, lazy ones inside functions included."""
    import ast

    out: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.Import):
            out |= {a.name for a in node.names}
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            out.add(node.module)
    return out


def _third_party(modules: set[str]) -> set[str]:
    return {m.split(".")[0] for m in modules} - set(sys.stdlib_module_names) - {"placebench", "baselines"}


def _declared_core_modules(*extras: str) -> dict[str, str]:
    """Top-level module -> the core dependency (distribution) that provides it, from installed metadata;
    with ``extras``, the distributions of those optional-dependency groups count as declared too."""
    from importlib.metadata import packages_distributions

    from packaging.utils import canonicalize_name

    project = _pyproject()["project"]
    core = {_req_name(r) for r in project["dependencies"]}
    core |= {_req_name(r) for extra in extras for r in project["optional-dependencies"][extra]}
    found = {mod: canonicalize_name(d) for mod, dists in packages_distributions().items() for d in dists
             if canonicalize_name(d) in core}
    # a requirement not installed on this Python (tomli: only on 3.10) provides the module of its own name
    return {**{name.replace("-", "_"): name for name in core}, **found}


def _third_party_imports_from(paths: tuple[str, ...]) -> dict[str, str]:
    """Third-party module -> the file importing it, over ``paths`` and every ``baselines`` module they import,
    transitively (lazy imports inside functions included)."""
    todo, seen, used = [ROOT / p for p in paths], set(), {}
    while todo:
        f = todo.pop()
        if f in seen:
            continue
        seen.add(f)
        mods = _imports(f)
        used.update({m: str(f.relative_to(ROOT)) for m in _third_party(mods)})
        for m in mods:
            if m.startswith("baselines."):
                target = ROOT / (m.replace(".", "/") + ".py")
                todo.append(target if target.is_file() else ROOT / m.replace(".", "/") / "__init__.py")
    return used


#: core subpackages that may import the modules of an extra (lazily: only when that feature is used)
EXTRA_SUBPACKAGES = {"placebench/sweep": "ray"}
#: core modules that only ever run inside a host program, which brings the module they import: pytest loads
#: the plugin (the pytest11 entry point), so pytest is there whenever placebench/pytest_plugin.py is imported
HOSTED_MODULES = {"placebench/pytest_plugin.py": {"pytest"}}


def test_every_core_import_is_a_core_dependency() -> None:
    declared = _declared_core_modules()
    undeclared = {}
    for f in sorted((ROOT / "placebench").rglob("*.py")):
        rel = str(f.relative_to(ROOT))
        extras = [e for sub, e in EXTRA_SUBPACKAGES.items() if rel.startswith(sub + "/")]
        allowed = _declared_core_modules(*extras) if extras else declared
        hosted = HOSTED_MODULES.get(rel, set())
        undeclared.update({m: rel for m in _third_party(_imports(f)) if m not in allowed and m not in hosted})
    assert not undeclared, f"placebench/ imports modules no core dependency provides: {undeclared}"


def test_numpy_localizers_import_only_the_core() -> None:
    """pixel-nn and seqslam (and every baselines module they import) run on a lean install: the lean-core CI
    check (.ci/lean_core_check.sh) runs them from the built wheel; this is the quick static half."""
    declared = _declared_core_modules()
    used = _third_party_imports_from(NUMPY_LOCALIZERS)
    assert not {m: f for m, f in used.items() if m not in declared}


CLASSICS = ("baselines/classics/hog.py", "baselines/classics/cohog.py")


def test_classic_localizers_import_only_the_core_and_the_classics_extra() -> None:
    """hog and cohog (and the baselines modules they import) need no torch: only the core and opencv /
    scikit-image, the ``classics`` extra their entry points declare."""
    declared = _declared_core_modules("classics")
    used = _third_party_imports_from(CLASSICS)
    assert {"cv2", "skimage"} <= set(used)
    assert not {m: f for m, f in used.items() if m not in declared}
    eps = _pyproject()["project"]["entry-points"]["placebench.localizers"]
    assert eps["hog"].endswith("[classics]") and eps["cohog"].endswith("[classics]")
    assert any(r.startswith("placebench[") and "classics" in r[11:-1].split(",")
               for r in _pyproject()["project"]["optional-dependencies"]["dev"])
