"""Datasets: manifests, loaders, importers for community formats, and the built-in synthetic route.

Names are imported lazily from the module that defines them (see ``_EXPORTS``).
"""

from __future__ import annotations

import importlib
from typing import Any

#: public name -> module that defines it
_EXPORTS: dict[str, str] = {
    "synthetic": "placebench.synthetic.route",
    "load": "placebench.datasets.loading",
    "list_datasets": "placebench.datasets.loading",
    "describe": "placebench.datasets.loading",
    "get_manifest": "placebench.datasets.manifest",
    "list_manifests": "placebench.datasets.manifest",
    "Manifest": "placebench.datasets.manifest",
    "verify": "placebench.datasets.layout",
    "from_vprbench": "placebench.datasets.importers",
    "from_vpr_tutorial": "placebench.datasets.importers",
    "from_utm_folder": "placebench.datasets.importers",
    "from_netvlad_mat": "placebench.datasets.importers",
}

__all__ = sorted(_EXPORTS)


def __getattr__(name: str) -> Any:
    if name in _EXPORTS:
        return getattr(importlib.import_module(_EXPORTS[name]), name)
    raise AttributeError(f"module 'placebench.datasets' has no attribute {name!r}")


def __dir__() -> list[str]:
    return __all__
