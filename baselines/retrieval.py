"""Nearest-neighbour search over descriptor databases (re-exports; the code lives in :mod:`baselines.index`
and :mod:`baselines.descriptor_files`).

``from baselines.retrieval import ExactIndex, make_index, write_descriptors, ...`` keeps working: this module
names the public API of the search package in one place. The conventions every search follows (plain L2
distances, ties by lowest index, exact float32 search) are in :mod:`baselines.index`.
"""

from __future__ import annotations

from baselines.descriptor_files import load_descriptors, save_descriptors, write_descriptors
from baselines.index.choice import check_index_spec, make_index, top_k_agreement
from baselines.index.exact import STORAGES, ExactIndex, Storage
from baselines.index.faiss_index import ApproximateIndex, build_threads, faiss_threads

__all__ = [
    "STORAGES",
    "ApproximateIndex",
    "ExactIndex",
    "Storage",
    "build_threads",
    "check_index_spec",
    "faiss_threads",
    "load_descriptors",
    "make_index",
    "save_descriptors",
    "top_k_agreement",
    "write_descriptors",
]
