"""`evaluate`: run a localizer through place-recognition episodes and collect a :class:`~placebench.report.Report`.

The runner is the only party that sees both sides: it hands the localizer the database and then one
observation at a time, turns each :class:`~placebench.localizer.Answer` into an action, and records the
environment's verdict. The localizer never gets the environment, the step ``info`` or the ground truth,
and frame ``i + 1`` only exists once the answer for frame ``i`` has been given to ``env.step``.

Timings are taken here, outside the environment (its ``info`` stays deterministic): ``build_s`` for
``localizer.build(database)``, and per step the wall time of ``localizer.localize(observation)`` alone.

A run that stops early never loses the frames already scored: an exception from the localizer's
``build``/``reset``/``localize`` (``SystemExit`` included), a refused answer, or an environment error
raises :class:`~placebench.errors.EvaluationInterrupted`, and a Ctrl-C raises
:class:`~placebench.errors.EvaluationCancelled` (a ``KeyboardInterrupt``); both name the 0-based episode
and frame and carry ``partial_report``, the frames scored so far as a :class:`Report` whose metadata says
``"complete": false`` and why (``metadata["incomplete"]``).

A localizer may also report how that time splits into parts (``last_timings()``, see
:class:`placebench.Localizer`) and the thread sizes it used (``thread_settings()``); the report stores
each part's percentiles under ``timings.steps_ms`` and the loaded thread pools under ``threads``.
"""

from __future__ import annotations

import copy
import json
import math
import time
import warnings
from collections.abc import Callable, Mapping, Sequence
from typing import Any

import gymnasium
import numpy as np

from placebench.env.core import PROTOCOLS, PlaceRecognitionEnv, parse_action
from placebench.env.registration import DEFAULT_ENV_ID, env_ids
from placebench.episode_fence import EpisodeFence
from placebench.errors import (
    EnvConfigError,
    EnvStateError,
    EvaluationCancelled,
    EvaluationInterrupted,
    InvalidActionError,
    LocalizerError,
    PlacebenchError,
    UnknownNameError,
)
from placebench.localizer import Answer, EnvironmentBinding, RunEnvironment, ThreadSettings, TimedParts
from placebench.progress import show_progress
from placebench.report import Report, latency_summary
from placebench.scene_names import SceneNameError, canonical_scene_name

__all__ = ["answer_to_action", "evaluate", "resolve_env_id"]


def resolve_env_id(env_id: str) -> str:
    """``env_id`` if Gymnasium knows it, else :class:`UnknownNameError` listing the placebench ids."""
    if env_id in gymnasium.registry:
        return env_id
    others = sorted(k for k in gymnasium.registry if k.startswith("placebench/"))
    raise UnknownNameError("environment id", env_id, sorted(set(env_ids()) | set(others)))


def _canonical_guess(name: str) -> str:
    try:
        return canonical_scene_name(name)
    except SceneNameError as exc:
        raise LocalizerError(f"Answer.scenes guess {name!r}: {exc}") from None


def answer_to_action(answer: Any, *, n_db: int, ranking_k: int, scene_classes: Sequence[str]) -> dict[str, Any]:
    """The environment action for a localizer's :class:`Answer`.

    ``match=None`` becomes ``-1`` (abstain); ``candidate`` (an abstention's best guess, see
    :class:`Answer`) becomes the action's ``candidate`` (``-1`` = none; a candidate beside a match raises
    :class:`LocalizerError`); the ranking is cut to ``ranking_k`` and padded with ``-1``;
    scene guesses given by name are mapped to class indices and cut to 5. The ranking's and the scenes'
    entries are range-checked in the type they were given, before the cast to ``int64`` (a ``uint64``
    ``2**64 - 1`` must not become ``-1`` padding), raising :class:`InvalidActionError`; the match's and the
    candidate's ranges are left to ``env.step`` (its error message); type errors that cannot be converted
    raise :class:`LocalizerError`.
    """
    if not isinstance(answer, Answer):
        if not all(hasattr(answer, a) for a in ("match", "confidence")):
            raise LocalizerError(f"localize() returned {type(answer).__name__} {answer!r}; expected a "
                                 "placebench.Answer(match, confidence, ranking=None, scenes=None)")
    match = -1 if answer.match is None else answer.match
    action: dict[str, Any] = {"match": match, "confidence": answer.confidence}
    candidate = getattr(answer, "candidate", None)
    if candidate is not None:
        if answer.match is not None:
            raise LocalizerError(f"localize() returned match={answer.match!r} with candidate={candidate!r}; a "
                                 "candidate is the guess of an abstention (give it only with match=None)")
        action["candidate"] = candidate
    ranking = getattr(answer, "ranking", None)
    if ranking is not None:
        arr = np.asarray(ranking)
        if arr.ndim != 1 or (arr.size and (arr.dtype == bool or not np.issubdtype(arr.dtype, np.integer))):
            raise LocalizerError(f"Answer.ranking must be a 1-D sequence of database indices, got shape "
                                 f"{arr.shape} dtype {arr.dtype}")
        arr = arr[:ranking_k]
        _check_range(arr, "Answer.ranking", n_db, "database indices")
        out = np.full(ranking_k, -1, dtype=np.int64)
        out[:arr.size] = arr.astype(np.int64)
        action["ranking"] = out
    scenes = getattr(answer, "scenes", None)
    if scenes is not None:
        index = {canonical_scene_name(name): k for k, name in enumerate(scene_classes)}
        guesses = []
        for s in list(scenes)[:5]:
            if isinstance(s, str):
                key = _canonical_guess(s)  # any spelling of a class is that class (placebench.scene_names)
                if key not in index:
                    raise LocalizerError(f"Answer.scenes guess {s!r} is not a scene class of this environment; "
                                         f"known: {', '.join(scene_classes) or '(none)'}")
                guesses.append(index[key])
            elif isinstance(s, (int, np.integer)) and not isinstance(s, (bool, np.bool_)):
                guesses.append(int(s))
            else:
                raise LocalizerError(f"Answer.scenes entries must be class indices or names, got {s!r}")
        _check_range(guesses, "Answer.scenes", len(scene_classes), "scene class indices")
        out = np.full(5, -1, dtype=np.int64)
        out[:len(guesses)] = guesses
        action["scenes"] = out
    return action


def _check_range(values: Any, what: str, n: int, kind: str) -> None:
    """:class:`InvalidActionError` naming the first entry of ``values`` outside ``[-1, n)``, compared in the
    values' own type (Python ints or the array's dtype), so nothing wraps before the check."""
    arr = values if isinstance(values, np.ndarray) else np.array(values, dtype=object)
    bad = np.flatnonzero((arr < -1) | (arr >= n)) if arr.size else arr
    if bad.size:
        raise InvalidActionError(f"{what}[{int(bad[0])}] = {int(arr[bad[0]])} is out of range: expected {kind} "
                                 f"in [0, {n}) with -1 as padding")


def _timed_localize(localizer: Any, obs: Mapping[str, np.ndarray],
                    parts: list[Mapping[str, float]] | None = None) -> tuple[Any, float]:
    t0 = time.perf_counter()
    answer = localizer.localize(obs)
    latency = time.perf_counter() - t0
    if parts is not None:
        parts.append(_last_timings(localizer))
    return answer, latency


def _last_timings(localizer: Any) -> Mapping[str, float]:
    """The localizer's ``last_timings()`` (seconds per part of the step just taken), checked; ``{}`` without it."""
    if isinstance(localizer, _Guarded):  # the capability is the localizer's own, not its guard's
        localizer = localizer.inner
    if not isinstance(localizer, TimedParts):
        return {}
    timings = localizer.last_timings()
    if not isinstance(timings, Mapping) or not all(
            isinstance(k, str) and isinstance(v, (int, float, np.floating)) and not isinstance(v, bool)
            for k, v in timings.items()):
        raise LocalizerError(f"{type(localizer).__name__}.last_timings() must return a mapping of part name -> "
                             f"seconds (float), got {timings!r}")
    return timings


def _step_timings(parts: Sequence[Mapping[str, float]]) -> dict[str, dict[str, float]]:
    """Per part: :func:`~placebench.report.latency_summary` (ms) over the steps that reported it."""
    names = list(dict.fromkeys(name for step in parts for name in step))
    return {name: latency_summary([step[name] for step in parts if name in step]) for name in names}


def _threads_meta(localizer: Any, *, partial: bool = False) -> dict[str, Any]:
    """The thread pools loaded now (:func:`placebench.threads.thread_info`) and the localizer's own report.

    ``partial``: for the report of a run that stopped early, whose localizer may be the thing that is broken:
    an exception of its ``thread_settings()`` leaves that entry out instead of losing the frames scored."""
    from placebench.threads import thread_info

    out: dict[str, Any] = thread_info()
    try:
        settings = localizer.thread_settings() if isinstance(localizer, ThreadSettings) else None
    except Exception:
        if not partial:
            raise
        settings = None
    if settings:
        out["localizer"] = _json_safe(dict(settings))
    return out


def _record(episode: int, info: Mapping[str, Any], latency: float, scored_ranking: bool,
            scored_scenes: bool, action: Mapping[str, Any]) -> dict[str, Any]:
    rec: dict[str, Any] = {
        "episode": episode, "step": int(info["step"]), "query": int(info["query_index"]),
        "answer": int(info["answer"]), "candidate": int(info["candidate"]), "confidence": float(info["confidence"]),
        "positives": [int(p) for p in info["positives"]], "centre": int(info["centre"]), "latency_s": latency,
    }
    if scored_ranking and "ranking" in action:
        rec["ranking"] = [int(r) for r in action["ranking"] if r >= 0]
    if scored_scenes:
        rec["scenes"] = [int(s) for s in action.get("scenes", ()) if s >= 0]
        rec["scene_labels"] = [int(s) for s in info["scene_labels"]]
    return rec


def _json_safe(value: Any) -> Any:
    return json.loads(json.dumps(value, default=lambda o: o.tolist() if hasattr(o, "tolist") else str(o)))


def _localizer_meta(localizer: Any, name: str | None, bound_environment: bool = False) -> dict[str, Any]:
    config = localizer.config() if callable(getattr(localizer, "config", None)) else {}
    meta = {"name": name or getattr(localizer, "name", None) or type(localizer).__name__,
            "class": f"{type(localizer).__module__}.{type(localizer).__qualname__}",
            "version": str(getattr(localizer, "version", "")), "config": _json_safe(config)}
    if bound_environment:  # it was told the run's environment (the oracle): see placebench.localizer
        meta["bound_environment"] = True
    return meta


def _check_int(name: str, value: Any, minimum: int) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < minimum:
        raise EnvConfigError(f"{name} must be an integer >= {minimum}, got {value!r}")
    return int(value)


def _check_episodes(episodes: int) -> int:
    return _check_int("episodes", episodes, 1)


def _make(env_id: str, num_envs: int, vectorization_mode: str, kwargs: Mapping[str, Any]) -> Any:
    """``gymnasium.make`` (or ``make_vec``) of a registered id; a constructor's own non-placebench error
    becomes one :class:`EnvConfigError` naming the id and kwargs (a placebench error passes unchanged)."""
    try:
        if num_envs > 1:
            return gymnasium.make_vec(env_id, num_envs=num_envs, vectorization_mode=vectorization_mode, **kwargs)
        return gymnasium.make(env_id, **kwargs)
    except PlacebenchError:
        raise
    except Exception as exc:
        # gymnasium re-raises a creator's TypeError with the kwargs appended: show the original message
        original = exc.__cause__ if type(exc.__cause__) is type(exc) else exc
        hint = ""
        if "seed" in kwargs and "seed" in str(original):
            hint = (" (seed= is an environment argument: the synthetic route's seed; the seed of the first reset "
                    "is evaluate(reset_seed=...) / placebench run --reset-seed)")
        elif not env_id.startswith("placebench"):
            hint = f" (is it a placebench environment? placebench's: {', '.join(sorted(env_ids()))})"
        raise EnvConfigError(f"environment {env_id!r} could not be made with kwargs {dict(kwargs)}: "
                             f"{type(original).__name__}: {original}{hint}") from exc


def _run_environment(env: Any, env_id: str | None, kwargs: Mapping[str, Any] | None) -> RunEnvironment | None:
    """How the run's environment is made, for a localizer's ``bind_environment`` hook (None: no id)."""
    if env_id is None:
        return None
    if kwargs is None:  # a made environment: what its spec recorded
        spec = getattr(env, "spec", None)
        if spec is None or getattr(spec, "id", None) != env_id:
            return None
        vector_only = ("num_envs", "vectorization_mode", "vector_kwargs", "wrappers")
        kwargs = {k: v for k, v in (spec.kwargs or {}).items() if k not in vector_only}
    return RunEnvironment(id=env_id, kwargs=_json_safe(dict(kwargs)))


def evaluate(localizer: Any, env_or_id: str | gymnasium.Env | gymnasium.vector.VectorEnv = DEFAULT_ENV_ID, *,
             protocol: str = "full", episodes: int = 1, reset_seed: int | None = None, progress: bool = True,
             num_envs: int = 1, vectorization_mode: str = "sync", localizer_name: str | None = None,
             **env_kwargs: Any) -> Report:
    """Run ``localizer`` for ``episodes`` episodes and return the scored :class:`Report`.

    Args:
        localizer: any object with ``build(database)``, ``localize(observation) -> Answer`` and optionally
            ``reset()`` and ``config()`` (see :class:`placebench.Localizer`).
        env_or_id: a registered id (made with ``protocol`` and ``env_kwargs``), a made environment whose
            unwrapped core is a :class:`PlaceRecognitionEnv`, or a Gymnasium vector environment of them.
        protocol: ``"full"`` (each episode is the whole query traverse, the paper's setting) or
            ``"random-starts"`` (sub-sequences of ``episode_length`` frames at hidden random offsets; pass
            ``episode_length=`` among the env kwargs to choose it). A made environment must already use it.
        episodes: how many episodes to score (each frame of an episode is scored once).
        reset_seed: seeds the first ``env.reset`` (default 0): the hidden starts of ``random-starts``
            episodes (later resets continue the environment's generator, so a run is reproducible; a vector
            env seeds sub-env ``k`` with ``reset_seed + k``). Under ``full`` every episode starts at frame 0,
            so it changes nothing there. It never chooses the route: that is the env kwarg ``seed``.
        progress: show a tqdm bar over the scored frames.
        num_envs, vectorization_mode: with an id and ``num_envs > 1``, run ``gymnasium.make_vec(id,
            num_envs, vectorization_mode)`` ("sync" or "async"). Each sub-env gets a deep copy of the built
            localizer (per-episode state never mixes); the autoreset step, whose action Gymnasium ignores,
            is never scored.
        localizer_name: the name recorded in the report (default: ``localizer.name``).
        env_kwargs: keyword arguments for the environment (``image_size``, ``episode_length``, dataset
            options...). ``seed=N`` is one of them: on ``placebench/Synthetic-v0`` it chooses the
            synthetic route (``placebench.datasets.synthetic(seed=N)``), so two seeds are two samples of
            the benchmark. (Deprecated: with a made environment, which has its route already, ``seed=``
            still seeds the first reset, as it did before ``reset_seed`` existed, with a
            ``FutureWarning``.)
    """
    if protocol not in PROTOCOLS:
        raise EnvConfigError(f"unknown protocol {protocol!r}; known: {', '.join(PROTOCOLS)}")
    episodes = _check_episodes(episodes)
    if not isinstance(env_or_id, str) and "seed" in env_kwargs:  # the old spelling of the reset seed
        if reset_seed is not None:
            raise EnvConfigError("evaluate() got seed= and reset_seed= with a made environment; seed= is the "
                                 "deprecated spelling of reset_seed= there: give reset_seed= alone")
        warnings.warn("evaluate(env, seed=...) with a made environment seeds its first reset: use reset_seed= "
                      "(seed= chooses the synthetic route when the environment is made from an id)",
                      FutureWarning, stacklevel=2)
        reset_seed = env_kwargs.pop("seed")
    seed = _check_int("reset_seed", 0 if reset_seed is None else reset_seed, 0)
    num_envs = _check_int("num_envs", num_envs, 1)
    progress = show_progress(progress)
    for method in ("build", "localize"):
        if not callable(getattr(localizer, method, None)):
            raise LocalizerError(f"{type(localizer).__name__} has no {method}() method; a localizer needs "
                                 "build(database) and localize(observation) (see placebench.Localizer)")
    env_id: str | None = None
    owned = False
    if isinstance(env_or_id, str):
        env_id = resolve_env_id(env_or_id)
        kwargs: dict[str, Any] | None = {**env_kwargs, "protocol": protocol}
        env: Any = _make(env_id, num_envs, vectorization_mode, kwargs)  # type: ignore[arg-type]
        owned = True
    else:
        if env_kwargs:
            raise EnvConfigError(f"env kwargs {sorted(env_kwargs)} can only be given with an env id, not with a "
                                 "made environment")
        env = env_or_id
        env_id = getattr(getattr(env, "spec", None), "id", None)
        kwargs = None
    recipe = _run_environment(env, env_id, kwargs)
    try:
        if isinstance(env, gymnasium.vector.VectorEnv):
            return _evaluate_vector(localizer, env, env_id, env_kwargs, protocol, episodes, seed, progress,
                                    localizer_name, recipe)
        return _evaluate_single(localizer, env, env_id, env_kwargs, protocol, episodes, seed, progress,
                                localizer_name, recipe)
    finally:
        if owned:
            env.close()


def _core(env: gymnasium.Env) -> PlaceRecognitionEnv:
    core = env.unwrapped
    if not isinstance(core, PlaceRecognitionEnv):
        raise EnvConfigError(f"evaluate() needs a PlaceRecognitionEnv, got {type(core).__name__}")
    return core


def _metadata(*, env_id: str | None, env_kwargs: Mapping[str, Any], dataset: Mapping[str, Any], protocol: str,
              episodes: int, episode_length: int, seed: int, num_envs: int, localizer: Mapping[str, Any],
              build_s: float, latencies: Sequence[float], wall_s: float,
              incomplete: Mapping[str, Any] | None = None, parts: Sequence[Mapping[str, float]] = (),
              threads: Mapping[str, Any] | None = None) -> dict[str, Any]:
    total = float(np.sum(latencies)) if latencies else 0.0
    steps = _step_timings(parts)
    completeness: dict[str, Any] = {"complete": incomplete is None}
    if incomplete is not None:
        completeness["incomplete"] = dict(incomplete)
    return {
        **completeness,
        "env": {"id": env_id, "kwargs": _json_safe({**env_kwargs, "protocol": protocol})},
        "dataset": _json_safe(dict(dataset)),
        "localizer": dict(localizer),
        "protocol": {"name": protocol, "episodes": episodes, "episode_length": episode_length, "reset_seed": seed,
                     "num_envs": num_envs, "frame_aligned": bool(dataset.get("frame_aligned"))},
        "timings": {"build_s": build_s, "localize_total_s": total, "wall_s": wall_s,
                    "images_per_s": (len(latencies) / total) if total > 0 else None,
                    **({"steps_ms": steps} if steps else {})},
        **({"threads": dict(threads)} if threads is not None else {}),
        "scene_classes": list(dataset.get("scene_classes") or []),
        "ground_truth": {"rule": dataset.get("ground_truth_rule"), "tolerance": dataset.get("tolerance")},
    }


def _build(localizer: Any, database: Any) -> float:
    t0 = time.perf_counter()
    localizer.build(database)
    return time.perf_counter() - t0


def _reset(localizer: Any) -> None:
    reset = getattr(localizer, "reset", None)
    if callable(reset):
        reset()


class _Fault(Exception):
    """Internal: a localizer method raised; which method (``phase``), on which vector stream, and what."""

    def __init__(self, phase: str, stream: int | None, error: BaseException) -> None:
        super().__init__(phase)
        self.phase, self.stream, self.error = phase, stream, error


class _Guarded:
    """Delegates ``bind_environment``/``build``/``reset``/``localize`` to a localizer and tags whatever they
    raise (``SystemExit`` included: a plugin calling ``sys.exit`` is a localizer error, not an exit) with the
    method, so a stopped run can say where it stopped. ``KeyboardInterrupt`` passes through untouched.

    With a ``fence`` (:class:`~placebench.episode_fence.EpisodeFence`), the run's environment refuses
    ``reset``/``step`` while the method runs, and an attempt stops the run even if the localizer caught the
    refusal: the runner owns the episode."""

    __slots__ = ("fence", "inner", "stream")

    def __init__(self, inner: Any, stream: int | None = None, fence: EpisodeFence | None = None) -> None:
        self.inner, self.stream, self.fence = inner, stream, fence

    def __getattr__(self, name: str) -> Any:  # anything else (name, config, ...) is the localizer's own
        if name in _Guarded.__slots__:
            raise AttributeError(name)
        return getattr(self.inner, name)

    def _call(self, phase: str, method: Callable[..., Any], *args: Any) -> Any:
        if self.fence is None:
            try:
                return method(*args)
            except (Exception, SystemExit) as exc:
                raise _Fault(phase, self.stream, exc) from exc
        try:
            with self.fence.guard(phase):
                result = method(*args)
        except (Exception, SystemExit) as exc:
            raise _Fault(phase, self.stream, exc) from exc
        if self.fence.violation is not None:  # refused, and the localizer swallowed the refusal
            raise _Fault(phase, self.stream, EnvStateError(self.fence.violation))
        return result

    def bind_environment(self, recipe: RunEnvironment | None) -> bool:
        if recipe is None or not isinstance(self.inner, EnvironmentBinding):
            return False
        self._call("bind_environment", self.inner.bind_environment, recipe)
        return True

    def build(self, database: Any) -> None:
        self._call("build", self.inner.build, database)

    def reset(self) -> None:
        reset = getattr(self.inner, "reset", None)
        if callable(reset):
            self._call("reset", reset)

    def localize(self, observation: Mapping[str, np.ndarray]) -> Any:
        return self._call("localize", self.inner.localize, observation)


def _describe_error(error: BaseException) -> str:
    if isinstance(error, SystemExit):
        return f"sys.exit({error.code!r})"
    return str(error) or "(no message)"


def _stopped(exc: BaseException, *, name: str, episode: int | None, frame: int | None, n_scored: int,
             finish: Callable[[Mapping[str, Any]], Report]) -> BaseException:
    """The typed error for a run that ``exc`` stopped at (``episode``, ``frame``), carrying the partial report
    of the ``n_scored`` frames scored before (built by ``finish``; ``None`` when there are none)."""
    if isinstance(exc, KeyboardInterrupt):
        phase, error = "interrupted", exc
    elif isinstance(exc, _Fault):
        phase, error = exc.phase, exc.error
    else:
        phase = "answer" if isinstance(exc, (InvalidActionError, LocalizerError)) else "env"
        error = exc
    kind, text = type(error).__name__, _describe_error(error)
    if episode is not None:
        at = f"at episode {episode}, frame {frame}"
    else:
        at = "before the first frame" if not n_scored else f"after {n_scored} scored frames"
    message = {
        "interrupted": f"interrupted (Ctrl-C) {at}",
        "bind_environment": f"{name} raised {kind} in bind_environment(): {text}",
        "build": f"{name} raised {kind} in build(): {text}",
        "reset": f"{name} raised {kind} in reset() at the start of episode {episode}: {text}",
        "localize": f"{name} raised {kind} {at}: {text}",
        "answer": f"{name}'s answer {at} was refused ({kind}): {text}",
        "env": f"the environment raised {kind} {at}: {text}",
    }[phase]
    partial = None
    if n_scored:
        incomplete = {"reason": "interrupted" if phase == "interrupted" else "error", "phase": phase,
                      "error": f"{kind}: {text}" if phase != "interrupted" else kind, "episode": episode,
                      "frame": frame, "frames_scored": n_scored}
        try:
            partial = finish(incomplete)
        except Exception:  # never mask the error that stopped the run
            partial = None
    cls = EvaluationCancelled if phase == "interrupted" else EvaluationInterrupted
    return cls(message, partial_report=partial, localizer=name, phase=phase, episode=episode, frame=frame,
               cause=error)


def _evaluate_single(localizer: Any, env: gymnasium.Env, env_id: str | None, env_kwargs: Mapping[str, Any],
                     protocol: str, episodes: int, seed: int, progress: bool, name: str | None,
                     recipe: RunEnvironment | None = None) -> Report:
    from tqdm.auto import tqdm

    core = _core(env)
    if core.protocol != protocol:
        raise EnvConfigError(f"the environment uses protocol {core.protocol!r} but evaluate() was asked for "
                             f"{protocol!r}; make the env with protocol={protocol!r}")
    wall0 = time.perf_counter()
    obs, info = env.reset(seed=int(seed))
    label = name or getattr(localizer, "name", None) or type(localizer).__name__
    raw, localizer = localizer, _Guarded(localizer, fence=EpisodeFence(env, label))
    build_s = math.nan
    bound = False
    classes = core.scene_classes
    records: list[dict[str, Any]] = []
    latencies: list[float] = []

    parts: list[Mapping[str, float]] = []

    def finish(incomplete: Mapping[str, Any] | None = None) -> Report:
        dataset = core.dataset_info
        md = _metadata(env_id=env_id, env_kwargs=env_kwargs, dataset=dataset, protocol=protocol, episodes=episodes,
                       episode_length=core.episode_length, seed=int(seed), num_envs=1,
                       localizer=_localizer_meta(raw, name, bound), build_s=build_s, latencies=latencies,
                       wall_s=time.perf_counter() - wall0, incomplete=incomplete, parts=parts,
                       threads=_threads_meta(raw, partial=incomplete is not None))
        return Report.from_records(records, n_db=core.n_db, metadata=md, tolerance=dataset["tolerance"])

    episode: int | None = None
    bar = tqdm(total=episodes * core.episode_length, desc=label, unit="frame", disable=not progress, leave=False)
    try:
        bound = localizer.bind_environment(recipe)
        build_s = _build(localizer, info["database"])
        for episode in range(episodes):
            if episode:
                obs, info = env.reset()
            _reset(localizer)
            while True:
                answer, latency = _timed_localize(localizer, obs, parts)
                action = answer_to_action(answer, n_db=core.n_db, ranking_k=core.ranking_k, scene_classes=classes)
                obs, _, terminated, truncated, step_info = env.step(action)
                latencies.append(latency)
                records.append(_record(episode, step_info, latency, True, bool(classes), action))
                bar.update(1)
                if terminated or truncated:
                    break
    except (Exception, SystemExit, KeyboardInterrupt) as exc:
        frame = None if episode is None else sum(1 for r in records if r["episode"] == episode)
        stopped = _stopped(exc, name=label, episode=episode, frame=frame, n_scored=len(records), finish=finish)
        raise stopped from stopped.cause  # type: ignore[attr-defined]
    finally:
        bar.close()
    return finish()


def _sub_info(infos: Mapping[str, Any], k: int) -> dict[str, Any]:
    """Sub-env ``k``'s entries of a vector env's merged ``info`` dict."""
    return {key: value[k] for key, value in infos.items()
            if not key.startswith("_") and not isinstance(value, Mapping) and infos.get(f"_{key}", [True] * (k + 1))[k]}


def _evaluate_vector(localizer: Any, venv: gymnasium.vector.VectorEnv, env_id: str | None,
                     env_kwargs: Mapping[str, Any], protocol: str, episodes: int, seed: int, progress: bool,
                     name: str | None, recipe: RunEnvironment | None = None) -> Report:
    from gymnasium.vector import AutoresetMode
    from tqdm.auto import tqdm

    mode = venv.metadata.get("autoreset_mode", AutoresetMode.NEXT_STEP)
    if mode != AutoresetMode.NEXT_STEP:
        raise EnvConfigError(f"evaluate() runs vector envs in autoreset mode NEXT_STEP (Gymnasium's default), "
                             f"got {mode}")
    n = venv.num_envs
    facts = venv.get_attr("dataset_info")
    protocols = venv.get_attr("protocol")
    if any(p != protocol for p in protocols):
        raise EnvConfigError(f"the vector env's sub-envs use protocol(s) {sorted(set(protocols))} but evaluate() "
                             f"was asked for {protocol!r}")
    if len({f["fingerprint"] for f in facts}) != 1:
        raise EnvConfigError("the sub-envs of the vector env hold different episode data; evaluate() builds the "
                             "localizer once, so they must share one database")
    dataset = facts[0]
    n_db, ranking_k = venv.get_attr("n_db")[0], venv.get_attr("ranking_k")[0]
    length = venv.get_attr("episode_length")[0]
    classes = tuple(dataset["scene_classes"])

    wall0 = time.perf_counter()
    obs, infos = venv.reset(seed=int(seed))
    raw = localizer
    build_s = math.nan
    bound = False
    records: list[dict[str, Any]] = []
    latencies: list[float] = []

    parts: list[Mapping[str, float]] = []

    def finish(incomplete: Mapping[str, Any] | None = None) -> Report:
        md = _metadata(env_id=env_id, env_kwargs=env_kwargs, dataset=dataset, protocol=protocol, episodes=episodes,
                       episode_length=length, seed=int(seed), num_envs=n, localizer=_localizer_meta(raw, name, bound),
                       build_s=build_s, latencies=latencies, wall_s=time.perf_counter() - wall0,
                       incomplete=incomplete, parts=parts, threads=_threads_meta(raw, partial=incomplete is not None))
        return Report.from_records(records, n_db=n_db, metadata=md, tolerance=dataset["tolerance"])

    label = name or getattr(raw, "name", None) or type(raw).__name__
    fence = EpisodeFence(venv, label)
    episode_of: list[int | None] = []
    actions: list[Any] = []
    bar = tqdm(total=episodes * length, desc=f"{label} x{n}", unit="frame", disable=not progress, leave=False)
    try:
        bound = _Guarded(raw, fence=fence).bind_environment(recipe)
        build_s = _build(_Guarded(raw, fence=fence), infos["database"][0])
        locs = [_Guarded(loc, k, fence) for k, loc in enumerate([raw] + [copy.deepcopy(raw) for _ in range(n - 1)])]
        next_episode = 0
        for k in range(n):
            episode_of.append(next_episode if next_episode < episodes else None)
            next_episode += 1
            if episode_of[k] is not None:
                _reset(locs[k])
        autoreset = [False] * n
        abstain = {"match": -1}
        while any(e is not None for e in episode_of) or any(autoreset):
            actions, lat = [], [math.nan] * n
            for k in range(n):
                if autoreset[k] or episode_of[k] is None:
                    actions.append(abstain)  # ignored by the autoreset step / an unscored spare stream
                    continue
                sub_obs = {key: value[k] for key, value in obs.items()}
                answer, lat[k] = _timed_localize(locs[k], sub_obs, parts)
                actions.append(answer_to_action(answer, n_db=n_db, ranking_k=ranking_k, scene_classes=classes))
            parsed = [parse_action(a, n_db=n_db, ranking_k=ranking_k, n_classes=len(classes)) for a in actions]
            batched = {"match": np.array([p[0] for p in parsed], dtype=np.int64),
                       "confidence": np.array([p[1] for p in parsed], dtype=np.float64),
                       "ranking": np.stack([p[2] for p in parsed]), "scenes": np.stack([p[3] for p in parsed]),
                       "candidate": np.array([p[4] for p in parsed], dtype=np.int64)}
            obs, _, terms, truncs, infos = venv.step(batched)
            for k in range(n):
                if autoreset[k]:  # this step reset sub-env k: its observation starts a new episode
                    autoreset[k] = False
                    episode_of[k] = next_episode if next_episode < episodes else None
                    next_episode += 1
                    if episode_of[k] is not None:
                        _reset(locs[k])
                    continue
                if episode_of[k] is None:
                    if terms[k] or truncs[k]:
                        autoreset[k] = True
                    continue
                records.append(_record(int(episode_of[k]), _sub_info(infos, k), lat[k], True, bool(classes),
                                       actions[k]))
                latencies.append(lat[k])
                bar.update(1)
                if terms[k] or truncs[k]:
                    autoreset[k] = True
                    episode_of[k] = None
            if all(e is None for e in episode_of) and next_episode >= episodes:
                break
    except (Exception, SystemExit, KeyboardInterrupt) as exc:
        stream = _stream_at_fault(exc, actions, n, n_db=n_db, ranking_k=ranking_k, n_classes=len(classes))
        if stream is None or stream >= len(episode_of):  # not one stream's fault: the first active stream
            stream = next((k for k, e in enumerate(episode_of) if e is not None), None)
        episode = episode_of[stream] if stream is not None else None
        frame = None if episode is None else sum(1 for r in records if r["episode"] == episode)
        stopped = _stopped(exc, name=label, episode=episode, frame=frame, n_scored=len(records), finish=finish)
        raise stopped from stopped.cause  # type: ignore[attr-defined]
    finally:
        bar.close()
    return finish()


def _stream_at_fault(exc: BaseException, actions: Sequence[Any], n: int, *, n_db: int, ranking_k: int,
                     n_classes: int) -> int | None:
    """The vector sub-env whose turn it was when ``exc`` stopped the run (``None``: not one sub-env's).

    A localizer method tags its stream; otherwise the step's ``actions`` are gathered stream by stream, so
    a short list means stream ``len(actions)`` was being answered; a full list means the batched step
    failed, and the first action the environment would refuse names the culprit."""
    if isinstance(exc, _Fault):
        return exc.stream
    if len(actions) < n:
        return len(actions)
    if isinstance(exc, KeyboardInterrupt):
        return None
    for k, action in enumerate(actions):
        try:
            parse_action(action, n_db=n_db, ranking_k=ranking_k, n_classes=n_classes)
        except PlacebenchError:
            return k
    return None
