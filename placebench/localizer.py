"""The localizer protocol: what a method must do to be benchmarked.

A localizer is built once per database, reset at the start of every episode, and asked one frame at a
time. It may keep state between frames of an episode (sequence matching does), but it only ever sees the
frames of the past and the present::

    localizer.build(database)          # a Traverse: images + metadata, never the query ground truth
    localizer.reset()                  # a new episode starts (hidden random offset under random-starts)
    answer = localizer.localize(obs)   # obs = {"image": uint8 H x W x 3}; returns an Answer
    localizer.last_timings()           # optional: {"preprocess": s, "network": s, "search": s, "matching": s}

Register a localizer under the entry-point group ``placebench.localizers`` (see the README).

Optional capabilities are small protocols (:class:`typing.Protocol`, checked with ``isinstance``): a localizer
has one when it defines its methods, whether or not it subclasses :class:`Localizer`.

* :class:`TimedParts` and :class:`ThreadSettings`: ``last_timings()`` (seconds per part of the last step) and
  ``thread_settings()``; ``evaluate`` records them in ``metadata.timings.steps_ms`` and ``metadata.threads``.
* :class:`ShardedExtraction`: ``extract(database, indices)`` and ``store_descriptors(database, descriptors)``;
  ``placebench.sweep.extraction`` computes one database's descriptors as parallel shards with them.
* :class:`EnvironmentBinding`: for test localizers that must know the environment a run uses (the sanity
  ``oracle`` reads its ground truth; a real method never needs this): ``bind_environment(environment:
  RunEnvironment) -> None`` is called once by ``placebench.evaluate``, before ``build``, with the run's
  environment id and keyword arguments (only when the run's environment has a registered id). Reports record
  that it was called (``metadata["localizer"]["bound_environment"]``).
"""

from __future__ import annotations

import abc
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any, ClassVar, Protocol, runtime_checkable

import numpy as np

from placebench.errors import LocalizerError
from placebench.traverse import Traverse


@dataclass(frozen=True)
class RunEnvironment:
    """How the environment of a run is made: ``gymnasium.make(id, **kwargs)`` gives the same environment.

    Handed to a localizer's optional ``bind_environment`` hook (see the module docstring).

    Attributes:
        id: the registered environment id.
        kwargs: its keyword arguments, ``protocol`` included (a JSON-safe copy).
    """

    id: str
    kwargs: Mapping[str, Any]


@runtime_checkable
class TimedParts(Protocol):
    """A localizer that times the parts of its steps (see :meth:`Localizer.last_timings`)."""

    def last_timings(self) -> Mapping[str, float]:
        """Wall seconds of each part of the last ``localize()`` (any part names)."""
        ...


@runtime_checkable
class ThreadSettings(Protocol):
    """A localizer that reports the thread sizes its steps ran with (see :meth:`Localizer.thread_settings`)."""

    def thread_settings(self) -> Mapping[str, Any]:
        """JSON-serialisable thread sizes."""
        ...


@runtime_checkable
class ShardedExtraction(Protocol):
    """A localizer whose database descriptors can be computed in shards and stored where ``build`` reads them.

    ``extract(database, [])`` does only the database-level preparation (e.g. a cached fit) and returns a
    ``(0, D)`` array. A localizer with a ``batch_size`` attribute gets shard boundaries at multiples of it, so
    every shard runs the very batches an unsharded build runs.
    """

    def extract(self, database: Traverse, indices: Sequence[int]) -> np.ndarray:
        """float32 ``[len(indices), D]``: exactly the rows ``build(database)`` computes for these images."""
        ...

    def store_descriptors(self, database: Traverse, descriptors: np.ndarray) -> Any:
        """Put the full ``[len(database), D]`` matrix where ``build`` reads it; returns its path."""
        ...


@runtime_checkable
class EnvironmentBinding(Protocol):
    """A (test) localizer told the run's environment before ``build`` (module docstring)."""

    def bind_environment(self, environment: RunEnvironment) -> None:
        ...


@dataclass(frozen=True)
class Answer:
    """A localizer's answer for one frame.

    Attributes:
        match: the database index it believes the frame shows, or ``None`` to abstain ("I don't know").
        confidence: higher = surer; the PR curve thresholds it. Must be finite or ``+inf``.
        ranking: optional ranked database indices, best first (for Recall@K).
        scenes: optional ranked scene guesses, best first, as class indices or class names.
        candidate: only with ``match=None``: the database index the localizer would have answered had it not
            abstained (its best guess, e.g. the cone matcher's best match below its threshold ``mu``), with
            ``confidence`` its confidence; ``None`` when there is no guess at all. The metrics sweep the
            threshold over every answer that names a database index (the match, or this candidate), so a
            localizer that abstains with its candidate gets the whole PR curve, while its own decisions
            (``match``) give the operating point (docs/answers.md). A candidate together with a match is
            refused (:class:`~placebench.errors.LocalizerError`): an answer is either a decision or an
            abstention with a guess, never both.
    """

    match: int | None
    confidence: float = 0.0
    ranking: Sequence[int] | np.ndarray | None = None
    scenes: Sequence[int | str] | None = None
    candidate: int | None = None

    def __post_init__(self) -> None:
        if self.candidate is not None and self.match is not None:
            raise LocalizerError(f"Answer(match={self.match!r}, candidate={self.candidate!r}): a candidate is the "
                                 "guess of an abstention; give candidate= only with match=None")

    @classmethod
    def abstain(cls, confidence: float = 0.0, candidate: int | None = None, **kwargs: Any) -> Answer:
        """An abstention, optionally naming the ``candidate`` it would have answered (see :class:`Answer`)."""
        return cls(None, confidence, candidate=candidate, **kwargs)


class Localizer(abc.ABC):
    """Base class for localizers (subclassing is optional: duck typing with these methods works too).

    Subclasses set ``name`` and implement :meth:`build` and :meth:`localize`; :meth:`reset` clears
    per-episode state (the default does nothing). :meth:`config` returns the parameters that define the
    method, recorded in every report.
    """

    name: ClassVar[str] = "localizer"
    version: ClassVar[str] = "0"
    #: Scene-class vocabulary the localizer's scene guesses refer to by index (if it makes any).
    scene_classes: tuple[str, ...] = ()

    @abc.abstractmethod
    def build(self, database: Traverse) -> None:
        """Index the database traverse (extract descriptors, fit anything that needs the map)."""

    def reset(self) -> None:  # noqa: B027 - an intentionally empty default
        """Forget per-episode state; called before the first frame of every episode."""

    @abc.abstractmethod
    def localize(self, observation: Mapping[str, np.ndarray]) -> Answer:
        """Answer "where am I?" (and optionally "what is around me?") for the current frame."""

    def config(self) -> dict[str, Any]:
        """JSON-serialisable parameters of this localizer (recorded in reports)."""
        return {}

    def last_timings(self) -> Mapping[str, float]:
        """Optional: wall seconds of the parts of the last :meth:`localize` call, e.g. ``{"preprocess": ...,
        "network": ..., "search": ..., "matching": ...}`` (any part names). ``evaluate`` reads it after every
        step and records each part's p50/p90/... in ``metadata.timings.steps_ms``; the default reports none."""
        return {}

    def thread_settings(self) -> Mapping[str, Any]:
        """Optional: JSON-serialisable thread sizes the steps ran with (recorded in ``metadata.threads``)."""
        return {}


#: The attribute :func:`declare_factory` sets; ``module:attribute`` localizer names accept only what has it
#: (or a :class:`Localizer` subclass).
FACTORY_MARK = "__placebench_localizer_factory__"


def declare_factory(factory: Any) -> Any:
    """Declare ``factory`` (a function returning a localizer, or a duck-typed localizer class) usable as a
    ``module:attribute`` localizer in a sweep spec; returns it unchanged. Use as a decorator.

    A sweep spec may come from someone else: a ``module:attribute`` name is resolved and called with the
    spec's ``args``, so only a :class:`Localizer` subclass or a factory declared here is admitted, never an
    arbitrary callable such as ``os:system``.
    """
    setattr(factory, FACTORY_MARK, True)
    return factory


def is_localizer_factory(obj: Any) -> bool:
    """Whether ``obj`` is a :class:`Localizer` subclass or was declared with :func:`declare_factory`."""
    if isinstance(obj, type) and issubclass(obj, Localizer):
        return True
    try:
        return getattr(obj, FACTORY_MARK, None) is True
    except Exception:  # an object whose __getattr__ raises something odd is not a declared factory
        return False
