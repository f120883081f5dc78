"""The placebench error hierarchy.

Every error placebench raises on bad input derives from :class:`PlacebenchError`, so a leaderboard script
can catch one type; each subclass also derives from the built-in exception a Python user would expect
(``FileNotFoundError``, ``ValueError``, ``KeyError``...), so ``except ValueError`` keeps working. Messages
name the offending path, field or value and say what was expected.
"""

from __future__ import annotations


class PlacebenchError(Exception):
    """Base class of every error placebench raises on bad input or bad state."""


class DatasetNotFoundError(PlacebenchError, FileNotFoundError):
    """A dataset root, traverse folder, image or label file does not exist."""


class EmptyDatasetError(PlacebenchError, ValueError):
    """A folder or traverse holds no images."""


class ImageDecodeError(PlacebenchError, OSError):
    """An image file exists but cannot be decoded."""


class MetadataError(PlacebenchError, ValueError):
    """Per-image metadata is malformed: NaN/inf positions, wrong lengths, unknown scene labels."""


class GroundTruthError(PlacebenchError, ValueError):
    """Ground truth is inconsistent with the traverses (index out of range, wrong number of queries)."""


class ManifestError(PlacebenchError, ValueError):
    """A dataset manifest fails validation (unknown field, wrong type, inconsistent counts)."""


class UnknownNameError(PlacebenchError, KeyError):
    """A dataset, environment, localizer, metric or preset name is not registered.

    The message lists the known names.
    """

    def __init__(self, kind: str, name: str, known: list[str] | tuple[str, ...]) -> None:
        self.kind, self.name, self.known = kind, name, sorted(known)
        super().__init__(f"unknown {kind} {name!r}; known: {', '.join(self.known) or '(none)'}")

    def __str__(self) -> str:  # KeyError would otherwise repr() the message
        return str(self.args[0])


class InvalidActionError(PlacebenchError, ValueError):
    """An action passed to ``PlaceRecognitionEnv.step`` is malformed or out of range."""


class EnvStateError(PlacebenchError, RuntimeError):
    """The environment was used out of order (step before reset, step after termination)."""


class MetricInputError(PlacebenchError, ValueError):
    """Inputs to a metric are inconsistent (lengths, NaN confidences, positives out of range)."""


class ReportError(PlacebenchError, ValueError):
    """A saved report is missing, truncated or inconsistent."""


class LocalizerError(PlacebenchError, RuntimeError):
    """A localizer broke the localizer protocol (found by ``placebench.testing.check_localizer``)."""


class MissingDependencyError(PlacebenchError, ModuleNotFoundError):
    """A plugin (a localizer or a command) needs a package that is not installed, e.g. torch for the torch
    localizers of a lean install; the message says what to ``pip install``."""


class WeightsNotFoundError(PlacebenchError, FileNotFoundError):
    """Pretrained weights or a checkpoint are not on this machine; the message says how to get them."""


class CheckpointError(PlacebenchError, ValueError):
    """A checkpoint exists but does not match the model (keys, shapes, backbone)."""


class TrainingDataError(PlacebenchError, ValueError):
    """Training input cannot be used for the requested recipe (one class, no positions or ground truth,
    no query with a positive, malformed class list); raised before any training starts."""


class MatcherInputError(PlacebenchError, ValueError):
    """Parameters or similarity input handed to a matcher (sequence matching, retrieval) are malformed:
    wrong shape, NaN/negative similarities, database indices out of range, non-positive speeds."""


class RetrievalInputError(PlacebenchError, ValueError):
    """Descriptors, queries or search parameters are unusable (wrong shape or dimension, NaN/inf values,
    k < 1, an unknown storage name); raised before any search runs."""


class DatasetOptionError(PlacebenchError, ValueError):
    """An option passed to ``placebench.datasets.load`` is unknown to the dataset's manifest or has a bad value."""


class EnvConfigError(PlacebenchError, ValueError):
    """An environment keyword argument or reset option is malformed or out of range (issue 4)."""


class ModelStateError(PlacebenchError, RuntimeError):
    """A model part is used before it holds real parameters (e.g. an unfitted PCA-whitening layer)."""


class SyntheticConfigError(PlacebenchError, ValueError):
    """A synthetic-route parameter has a bad value (wrong type, out of range, inconsistent with another)."""
