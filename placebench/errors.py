"""The placebench error hierarchy.

Every error placebench raises on bad input derives from :class:`PlacebenchError`, so a leaderboard script
can catch one type; each subclass also derives from the built-in exception a Python user would expect
(``FileNotFoundError``, ``ValueError``, ``KeyError``...), so ``except ValueError`` keeps working. Messages
name the offending path, field or value and say what was expected.
"""

from __future__ import annotations

from typing import Any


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


class UnsafeFileError(PlacebenchError, ValueError):
    """A file handed in asks to run code or build objects placebench does not admit (a pickle naming a class
    outside the allowed numpy arrays, dtypes and scalars); nothing from it was called. The message names the
    file and the refused class."""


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


class MetricSelectionError(PlacebenchError, ValueError):
    """A list of metric names to show (the leaderboard's ``metrics``, ``--metrics``) names a metric twice."""


class PredictionsError(PlacebenchError, ValueError):
    """A predictions file for ``placebench score`` is malformed (names the file, the row and the field)."""


class ReportError(PlacebenchError, ValueError):
    """A saved report is missing, truncated or inconsistent."""


class ComparisonError(PlacebenchError, ValueError):
    """Two runs cannot be compared query by query (``placebench compare``): they scored different queries,
    against different ground truth or databases, or the metric is undefined for one of them; the message
    names what differs."""


class LocalizerError(PlacebenchError, RuntimeError):
    """A localizer broke the localizer protocol (found by ``placebench.testing.check_localizer``)."""


class LocalizerInputError(LocalizerError, ValueError):
    """A localizer was handed an image it cannot use (a query observation or a database image of the wrong
    shape, channel count or dtype, empty, or with NaN/inf pixels); the message names the localizer, which
    image, what it is and what is expected."""


class LocalizerArgumentError(LocalizerError, ValueError):
    """A localizer's constructor was given an argument of the wrong type or out of range; raised at
    construction, before anything is built (or at ``build`` for what only building reveals, such as an
    environment id the ``oracle`` cannot read), naming the localizer, the argument and what it expects."""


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


class TrainingDivergedError(PlacebenchError, FloatingPointError):
    """Training diverged: the loss or the network's descriptors became NaN or infinite (a learning rate too
    high for the data, most often); the message says where, and that the state on disk is the last good one."""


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


class ThresholdError(PlacebenchError, ValueError):
    """``placebench.testing.assert_scores`` got no threshold, or one that is not a finite number."""


class ScaffoldError(PlacebenchError, ValueError):
    """``placebench new-localizer`` got a name that cannot be a Python package or an entry-point name."""


class ScaffoldExistsError(PlacebenchError, FileExistsError):
    """``placebench new-localizer`` would write into a folder that already holds something (nothing is touched)."""


class FolderLockedError(PlacebenchError, BlockingIOError):
    """Another process is writing the same result folder (a report directory) right now; nothing was written."""


class ReportSaveError(PlacebenchError, OSError):
    """A finished report could not be saved into its folder (disk full, folder unwritable or locked by another
    writer). Raised by :func:`placebench.report_rescue.save_report` after it saved the report into a fallback
    folder instead: ``rescued`` is that folder (``None`` when no fallback accepted it either), ``target`` the
    folder that refused it, ``summary_json`` the headline figures as one line of JSON."""

    def __init__(self, message: str, *, target: object = None, rescued: object = None,
                 summary_json: str = "") -> None:
        super().__init__(message)
        self.target, self.rescued, self.summary_json = target, rescued, summary_json

    def __str__(self) -> str:  # OSError would format a 1-tuple of args oddly otherwise
        return str(self.args[0]) if self.args else ""

    def __reduce__(self) -> tuple[object, ...]:
        """Picklable (Ray workers) although ``__init__`` takes keywords."""
        return (_rebuild_save_error, (str(self), self.target, self.rescued, self.summary_json))


def _rebuild_save_error(message: str, target: object, rescued: object, summary_json: str) -> ReportSaveError:
    return ReportSaveError(message, target=target, rescued=rescued, summary_json=summary_json)


class UnwritablePathError(PlacebenchError, OSError):
    """An output path cannot be written (its folder is a file, read-only, or not creatable); checked up front."""


class InvalidRunError(ReportError):
    """A run given to the leaderboard does not load; ``run`` is its directory, the message says why."""

    def __init__(self, run: object, message: str) -> None:
        self.run = run
        super().__init__(message)
class ReportExistsError(PlacebenchError, FileExistsError):
    """The output folder already holds a report and replacing it was not asked for (``--overwrite``)."""


class _StoppedRun:
    """What an evaluation that stopped early leaves: where it stopped and the frames scored before.

    Attributes:
        partial_report: a :class:`placebench.Report` of the frames scored before the stop, its metadata
            marked ``"complete": false`` (see :attr:`placebench.Report.complete`), or ``None`` when no frame
            was scored (``build()`` failed, or the first frame did).
        localizer: the localizer's name.
        phase: where it stopped: ``"build"``, ``"reset"``, ``"localize"``, ``"answer"`` (the answer was
            refused), ``"env"`` (the environment raised) or ``"interrupted"`` (Ctrl-C).
        episode, frame: the 0-based episode and frame within it being processed (``None`` for ``build``).
        cause: the exception that stopped the run (also ``__cause__``).
    """

    partial_report: object | None
    localizer: str
    phase: str
    episode: int | None
    frame: int | None
    cause: BaseException

    def _set(self, *, partial_report: object | None, localizer: str, phase: str, episode: int | None,
             frame: int | None, cause: BaseException) -> None:
        self.partial_report, self.localizer, self.phase = partial_report, localizer, phase
        self.episode, self.frame, self.cause = episode, frame, cause

    def __reduce__(self) -> tuple[Any, ...]:
        """Picklable (multiprocessing, Ray) although ``__init__`` takes keywords: rebuilt from the same fields."""
        where = {"partial_report": self.partial_report, "localizer": self.localizer, "phase": self.phase,
                 "episode": self.episode, "frame": self.frame, "cause": self.cause}
        return (_rebuild_stopped_run, (type(self), str(self.args[0]) if self.args else "", where))


def _rebuild_stopped_run(cls: type, message: str, where: dict[str, Any]) -> BaseException:
    return cls(message, **where)


class EvaluationInterrupted(LocalizerError, _StoppedRun):
    """``placebench.evaluate`` stopped because the localizer (or the environment) raised mid-run.

    The message reads ``<localizer> raised <Type> at episode E, frame F: <message>``; the original
    exception is ``__cause__`` and :attr:`cause`, and :attr:`partial_report` keeps the frames scored before
    it. A localizer calling ``sys.exit`` is reported the same way (its ``SystemExit`` is the cause).
    """

    def __init__(self, message: str, **where: object) -> None:
        super().__init__(message)
        self._set(**where)  # type: ignore[arg-type]

    __reduce__ = _StoppedRun.__reduce__  # BaseException's own would come first in the MRO


class EvaluationCancelled(KeyboardInterrupt, _StoppedRun):
    """``placebench.evaluate`` was interrupted (Ctrl-C): a ``KeyboardInterrupt`` carrying the partial report.

    It stays a ``KeyboardInterrupt`` (not a :class:`PlacebenchError`), so ``except Exception`` never
    swallows a Ctrl-C; catch it to keep :attr:`partial_report`.
    """

    def __init__(self, message: str, **where: object) -> None:
        super().__init__(message)
        self._set(**where)  # type: ignore[arg-type]

    __reduce__ = _StoppedRun.__reduce__  # BaseException's own would come first in the MRO
