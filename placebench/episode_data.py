"""`EpisodeData`: what one benchmark episode is made of: a query and a database traverse and ground truth."""

from __future__ import annotations

import hashlib
from dataclasses import dataclass, field
from typing import Any

from placebench.errors import GroundTruthError, MetadataError
from placebench.ground_truth import GroundTruth
from placebench.scene_names import canonical_scene_names
from placebench.traverse import Traverse


@dataclass
class EpisodeData:
    """A query traverse against a database traverse, with ground truth.

    Attributes:
        query, database: the two traverses.
        ground_truth: positives per query (``ground_truth.n_queries == len(query)``,
            ``ground_truth.n_db == len(database)``).
        sequential: frames are consecutive along a route (sequence matching applies).
        scene_classes: the scene-label vocabulary (class names; index = class id in actions).
        name: a short identifier used in reports.
        frame_aligned: query frame i corresponds to database frame i (Gardens Point): under the ``full``
            protocol the step count alone is the answer; see docs/environment.md, "Protocols and benchmark
            integrity".
        tolerance: the frame tolerance the ground truth was built with, if any.
        info: free-form provenance (manifest name, options, citation).
    """

    query: Traverse
    database: Traverse
    ground_truth: GroundTruth
    sequential: bool = True
    scene_classes: tuple[str, ...] = ()
    name: str = "episode"
    frame_aligned: bool = False
    tolerance: int | None = None
    info: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        self.scene_classes = canonical_scene_names(self.scene_classes,
                                                   where=f"episode {self.name!r} scene vocabulary")
        if self.ground_truth.n_queries != len(self.query):
            raise GroundTruthError(f"episode {self.name!r}: ground truth covers {self.ground_truth.n_queries} "
                                   f"queries but the query traverse has {len(self.query)} images")
        if self.ground_truth.n_db != len(self.database):
            raise GroundTruthError(f"episode {self.name!r}: ground truth indexes a database of "
                                   f"{self.ground_truth.n_db} images but the database traverse has "
                                   f"{len(self.database)}")
        if self.scene_classes:
            known = set(self.scene_classes)
            for trav in (self.query, self.database):
                labels = trav.scene_labels
                if labels is None:
                    continue
                for i, labs in enumerate(labels):
                    unknown = labs - known
                    if unknown:
                        raise MetadataError(f"episode {self.name!r}: image {i} of traverse {trav.name!r} has "
                                            f"scene label(s) {sorted(unknown)} not in the scene vocabulary")

    def fingerprint(self) -> str:
        """A stable digest of the query, the database and the ground truth."""
        h = hashlib.sha256()
        h.update(self.query.fingerprint().encode())
        h.update(self.database.fingerprint().encode())
        h.update(f"{self.ground_truth.n_queries}x{self.ground_truth.n_db}".encode())
        for i in range(self.ground_truth.n_queries):
            h.update(self.ground_truth.positives(i).tobytes())
            h.update(b"|")
        return h.hexdigest()[:16]

    def __repr__(self) -> str:
        return (f"EpisodeData(name={self.name!r}, queries={len(self.query)}, database={len(self.database)}, "
                f"sequential={self.sequential}, frame_aligned={self.frame_aligned}, "
                f"ground_truth={self.ground_truth.rule!r})")
