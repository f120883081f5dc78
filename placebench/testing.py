"""Tools for localizer authors' tests (see ``docs/authors.md``).

- :func:`check_localizer`: a contract checker in the spirit of Gymnasium's ``check_env``. It drives the
  localizer through real episodes and raises :class:`~placebench.errors.LocalizerError` at the first broken
  rule, naming the rule, the frame and the value::

      check_localizer(MyLocalizer())          # on a small synthetic route
      check_localizer(MyLocalizer(), env)     # or on any PlaceRecognitionEnv / env id / EpisodeData

- :func:`assert_valid_localizer`: the same check as a test assertion (an ``AssertionError`` whose message
  is the finding).
- :func:`assert_scores`: run the localizer and require metric thresholds; a failure shows the metrics
  table, the thresholds and the worst frames (query, answer, positives).
- :func:`assert_not_worse`: fail only when a paired bootstrap says the localizer is worse than a baseline
  with 95% confidence, so a test on a small route is not flaky.
- :func:`route_fingerprint`: the machine-independent fingerprint of a synthetic route, to pin.

The pytest plugin (:mod:`placebench.pytest_plugin`, loaded whenever placebench is installed) adds the
fixtures ``placebench_route`` (:func:`~placebench.route_cache.cached_route`) and ``placebench_env``. With no
``route``, every helper runs on the plugin's default route (``placebench_route()``).
"""

from __future__ import annotations

import hashlib
import json
import math
from collections.abc import Mapping
from typing import TYPE_CHECKING, Any

import numpy as np

from placebench.episode_data import EpisodeData
from placebench.errors import LocalizerError, PlacebenchError, ThresholdError
from placebench.localizer import Answer
from placebench.route_cache import cached_route, route_fingerprint
from placebench.scene_names import SceneNameError, canonical_scene_name

if TYPE_CHECKING:
    from placebench.compare import PairedComparison
    from placebench.report import Report

__all__ = ["DEFAULT_CHECK_ENV", "assert_not_worse", "assert_scores", "assert_valid_localizer", "check_answer",
           "check_localizer", "route_fingerprint"]

#: What :func:`check_localizer` runs on when no environment is given: a short synthetic route.
DEFAULT_CHECK_ENV: tuple[str, dict[str, Any]] = (
    "placebench/Synthetic-v0", {"num_frames": 40, "image_size": (48, 64)})


def _database_digest(database: Any, sample: int = 8) -> str:
    """Digest of the database's metadata and of a sample of its images (first, last, evenly spaced)."""
    h = hashlib.sha256()
    h.update(str(len(database)).encode())
    meta = getattr(database, "metadata", None)
    if meta is not None:
        h.update(meta.to_csv(index=False).encode())
    fp = getattr(database, "fingerprint", None)
    if callable(fp):
        h.update(fp().encode())
    n = len(database)
    for i in sorted({round(x) for x in np.linspace(0, n - 1, min(sample, n))}):
        img = np.ascontiguousarray(database[i])
        h.update(f"{i}:{img.shape}:{img.dtype}".encode())
        h.update(img.tobytes())
    return h.hexdigest()


def check_answer(answer: Any, *, n_db: int, ranking_k: int | None = None, scene_classes: tuple[str, ...] = (),
                 where: str = "answer") -> None:
    """Check one answer against the protocol; raise :class:`LocalizerError` naming what is wrong.

    Rules: an :class:`Answer`; ``match`` is ``None`` or an ``int`` (not bool/float) in ``[0, n_db)``;
    ``candidate`` is ``None`` or, only when ``match`` is ``None``, an ``int`` in ``[0, n_db)``;
    ``confidence`` is a real number, not NaN and not ``-inf``; ``ranking`` (optional) a 1-D sequence of
    distinct ints in ``[0, n_db)``, at most ``ranking_k`` long when given; ``scenes`` (optional) distinct
    class indices in ``[0, len(scene_classes))`` or names from ``scene_classes``.
    """
    if not isinstance(answer, Answer):
        raise LocalizerError(f"{where}: localize() must return a placebench.Answer, got {type(answer).__name__} "
                             f"{answer!r}")
    m = answer.match
    if m is not None:
        if isinstance(m, (bool, np.bool_)) or not isinstance(m, (int, np.integer)):
            raise LocalizerError(f"{where}: Answer.match must be an int database index or None (abstain), got "
                                 f"{type(m).__name__} {m!r}")
        if not 0 <= int(m) < n_db:
            raise LocalizerError(f"{where}: Answer.match = {int(m)} is out of range: the database has {n_db} "
                                 f"images (valid: 0..{n_db - 1}, or None to abstain)")
    cand = getattr(answer, "candidate", None)
    if cand is not None:
        if m is not None:
            raise LocalizerError(f"{where}: Answer.candidate = {cand!r} beside match = {m!r}; a candidate is the "
                                 "best guess of an abstention (give it only with match=None)")
        if isinstance(cand, (bool, np.bool_)) or not isinstance(cand, (int, np.integer)):
            raise LocalizerError(f"{where}: Answer.candidate must be an int database index or None, got "
                                 f"{type(cand).__name__} {cand!r}")
        if not 0 <= int(cand) < n_db:
            raise LocalizerError(f"{where}: Answer.candidate = {int(cand)} is out of range: the database has {n_db} "
                                 f"images (valid: 0..{n_db - 1}, or None for no guess)")
    c = answer.confidence
    if isinstance(c, (bool, np.bool_)) or not isinstance(c, (int, float, np.integer, np.floating)):
        raise LocalizerError(f"{where}: Answer.confidence must be a real number, got {type(c).__name__} {c!r}")
    if math.isnan(float(c)) or float(c) == -math.inf:
        raise LocalizerError(f"{where}: Answer.confidence is {float(c)}; it must be finite or +inf "
                             "(higher = surer; the PR curve thresholds it)")
    if answer.ranking is not None:
        r = np.asarray(answer.ranking)
        if r.ndim != 1 or (r.size and (r.dtype == bool or not np.issubdtype(r.dtype, np.integer))):
            raise LocalizerError(f"{where}: Answer.ranking must be a 1-D sequence of int database indices, got "
                                 f"shape {r.shape} dtype {r.dtype}")
        if r.size and (r.min() < 0 or r.max() >= n_db):
            bad = int(r[(r < 0) | (r >= n_db)][0])
            raise LocalizerError(f"{where}: Answer.ranking holds {bad}, outside the database range [0, {n_db})")
        if np.unique(r).size != r.size:
            raise LocalizerError(f"{where}: Answer.ranking lists a database index twice; it must rank distinct "
                                 "candidates, best first")
        if ranking_k is not None and r.size > ranking_k:
            raise LocalizerError(f"{where}: Answer.ranking has {r.size} entries; the environment scores at most "
                                 f"{ranking_k} (extra entries are wasted work)")
    if answer.scenes is not None:
        guesses = list(answer.scenes)
        for s in guesses:
            if isinstance(s, str):
                try:
                    known = canonical_scene_name(s) in {canonical_scene_name(c) for c in scene_classes}
                except SceneNameError as exc:
                    raise LocalizerError(f"{where}: scene guess {s!r}: {exc}") from None
                if not known:
                    raise LocalizerError(f"{where}: scene guess {s!r} is not a scene class; known: "
                                         f"{', '.join(scene_classes) or '(none)'}")
            elif isinstance(s, (int, np.integer)) and not isinstance(s, (bool, np.bool_)):
                if not 0 <= int(s) < len(scene_classes):
                    raise LocalizerError(f"{where}: scene guess {int(s)} is outside the scene classes "
                                         f"[0, {len(scene_classes)})")
            else:
                raise LocalizerError(f"{where}: scene guesses must be class indices or names, got {s!r}")
        if len(set(guesses)) != len(guesses):
            raise LocalizerError(f"{where}: Answer.scenes repeats a class; guesses are ranked distinct classes")


def _make_env(env: Any, env_kwargs: Mapping[str, Any]) -> tuple[Any, bool]:
    import gymnasium

    if env is None:
        env_id, defaults = DEFAULT_CHECK_ENV
        return gymnasium.make(env_id, **{**defaults, **env_kwargs}), True
    if isinstance(env, str):
        from placebench.evaluation import resolve_env_id

        return gymnasium.make(resolve_env_id(env), **env_kwargs), True
    if isinstance(env, EpisodeData):
        from placebench.env.core import make_env

        return make_env(env, **env_kwargs), True
    if env_kwargs:
        raise LocalizerError("check_localizer: env_kwargs only apply to an env id or EpisodeData")
    return env, False


def check_localizer(localizer: Any, env: Any = None, *, episodes: int = 2, max_frames: int = 60,
                    check_determinism: bool = False, **env_kwargs: Any) -> dict[str, Any]:
    """Drive ``localizer`` through ``episodes`` episodes and check the localizer protocol.

    Args:
        localizer: the localizer under test (``build``, ``localize``, optionally ``reset`` and ``config``).
        env: ``None`` (a 40-frame synthetic route, :data:`DEFAULT_CHECK_ENV`), an env id, an
            :class:`EpisodeData`, or a made environment whose core is a ``PlaceRecognitionEnv``.
        episodes: episodes to run; the second and later start from ``reset()`` without a new ``build``.
        max_frames: at most this many frames per episode are checked.
        check_determinism: also require that after ``reset()`` the same frames get the same answers
            (leave off for deliberately random localizers).
        env_kwargs: keyword arguments for the environment when ``env`` is an id or EpisodeData.

    Checks: the protocol methods exist; ``name`` is a string and ``config()`` is JSON-serialisable;
    ``build`` accepts the database and neither it nor any ``localize`` call mutates the database (its
    metadata, fingerprint and a sample of its images are digested before and after); every answer passes
    :func:`check_answer` (type, match range, NaN/-inf confidence, ranking, scenes); ``localize`` does not
    modify the observation it is given; the answers are accepted by the environment's ``step``.

    Returns a few facts about the run: frames checked, answered fraction, precision of the answers.
    """
    for method in ("build", "localize"):
        if not callable(getattr(localizer, method, None)):
            raise LocalizerError(f"the localizer {type(localizer).__name__} has no {method}() method")
    name = getattr(localizer, "name", type(localizer).__name__)
    if not isinstance(name, str) or not name:
        raise LocalizerError(f"localizer.name must be a non-empty string, got {name!r}")
    if callable(getattr(localizer, "config", None)):
        try:
            json.dumps(localizer.config())
        except (TypeError, ValueError) as exc:
            raise LocalizerError(f"{name}: config() must return JSON-serialisable parameters: {exc}") from exc

    made, owned = _make_env(env, env_kwargs)
    try:
        core = made.unwrapped
        obs, info = made.reset(seed=0)
        database = info["database"]
        n_db, ranking_k, classes = core.n_db, core.ranking_k, tuple(core.scene_classes)
        before = _database_digest(database)
        localizer.build(database)
        if _database_digest(database) != before:
            raise LocalizerError(f"{name}: build() mutated the database it was given (its metadata or images "
                                 "changed); a localizer must treat the database as read-only")
        from placebench.evaluation import answer_to_action

        frames = answered = correct = 0
        first_answers: list[tuple[Any, float]] = []
        for episode in range(episodes):
            if episode:
                obs, _ = made.reset(options={"start": 0} if check_determinism else None)
            elif check_determinism:
                obs, _ = made.reset(seed=0, options={"start": 0})
            reset = getattr(localizer, "reset", None)
            if callable(reset):
                reset()
            for t in range(min(max_frames, core.episode_length)):
                where = f"{name}: episode {episode}, frame {t}"
                pristine = obs["image"].copy()
                try:
                    answer = localizer.localize(obs)
                except Exception as exc:
                    raise LocalizerError(f"{where}: localize() raised {type(exc).__name__}: {exc}") from exc
                if not np.array_equal(obs["image"], pristine):
                    raise LocalizerError(f"{where}: localize() modified the observation image in place")
                check_answer(answer, n_db=n_db, ranking_k=ranking_k, scene_classes=classes, where=where)
                if check_determinism:
                    key = (answer.match, float(answer.confidence))
                    if episode == 0:
                        first_answers.append(key)
                    elif t < len(first_answers) and first_answers[t] != key:
                        raise LocalizerError(f"{where}: after reset() the same frame got {key}, the first episode "
                                             f"got {first_answers[t]}; reset() must clear per-episode state")
                action = answer_to_action(answer, n_db=n_db, ranking_k=ranking_k, scene_classes=classes)
                obs, _, terminated, truncated, step_info = made.step(action)
                frames += 1
                answered += int(answer.match is not None)
                correct += int(bool(step_info["correct"]))
                if terminated or truncated:
                    break
        if _database_digest(database) != before:
            raise LocalizerError(f"{name}: the database changed while localize() ran; a localizer must treat "
                                 "the database as read-only")
    finally:
        if owned:
            made.close()
    return {"localizer": name, "frames": frames, "answered_fraction": answered / frames if frames else 0.0,
            "precision": correct / answered if answered else 0.0}


# --- assertions for test suites --------------------------------------------------------------------------
def _route(route: Any) -> Any:
    """``route`` (an EpisodeData or a made environment), or the plugin's default route when ``None``."""
    return cached_route() if route is None else route


def _describe(route: Any) -> str:
    """``synthetic-easy (route 417c58a9e407, 44 queries, 40 database images)`` for a message."""
    data = route if isinstance(route, EpisodeData) else getattr(getattr(route, "unwrapped", None), "episode_data",
                                                                None)
    if not isinstance(data, EpisodeData):
        return repr(route)
    try:
        fp = f"route {route_fingerprint(data)[:12]}"
    except PlacebenchError:
        fp = f"fingerprint {data.fingerprint()}"
    return f"{data.name} ({fp}, {len(data.query)} queries, {len(data.database)} database images)"


def _run(localizer: Any, route: Any) -> Report:
    """Score ``localizer`` on one full episode of ``route`` (a fresh environment for an EpisodeData)."""
    from placebench.env.core import make_env
    from placebench.evaluation import evaluate

    if isinstance(route, EpisodeData):
        env = make_env(route)
        try:
            return evaluate(localizer, env, progress=False)
        finally:
            env.close()
    return evaluate(localizer, route, progress=False)


def _thresholds(values: Mapping[str, Any] | None, what: str) -> dict[str, float]:
    from placebench.metrics import check_metric_names

    if values is None:
        return {}
    if not isinstance(values, Mapping):
        raise ThresholdError(f"{what} must map metric names to numbers, e.g. {{'max_f1': 0.8}}; got {values!r}")
    check_metric_names(values)
    out = {}
    for name, bound in values.items():
        if isinstance(bound, (bool, np.bool_)) or not isinstance(bound, (int, float, np.integer, np.floating)) \
                or not math.isfinite(float(bound)):
            raise ThresholdError(f"{what}[{name!r}] must be a finite number, got {bound!r}")
        out[name] = float(bound)
    return out


def assert_scores(localizer: Any, route: Any = None, *, at_least: Mapping[str, float] | None = None,
                  at_most: Mapping[str, float] | None = None, worst: int = 5) -> Report:
    """Run ``localizer`` on ``route`` and assert metric thresholds; returns the :class:`Report`.

    Args:
        localizer: the localizer under test (built afresh on the route's database).
        route: an :class:`EpisodeData` (``placebench_route(...)``), a made placebench environment, or
            ``None`` for the default route (``placebench_route()``).
        at_least: metric name -> lowest acceptable value (``{"max_f1": 0.8, "recall_at_1_with_positive":
            0.9}``; names as in :data:`placebench.metrics.METRICS`).
        at_most: metric name -> highest acceptable value (``{"fp": 3}``).
        worst: how many of the worst frames the failure message lists.

    A metric the run cannot measure (Recall@K without rankings) or leaves undefined (``NaN``, with the
    reason from :meth:`Report.undefined_metrics`) fails too: a threshold nothing was checked against is
    not a pass. The ``AssertionError`` shows each broken threshold, the metrics table and the worst frames:
    wrong answers by descending confidence, then frames left unanswered although the database shows them.
    Unknown metric names raise :class:`~placebench.errors.UnknownNameError`; a missing or non-numeric
    threshold :class:`~placebench.errors.ThresholdError`.
    """
    __tracebackhide__ = True
    from placebench.metrics import get_metric

    lows, highs = _thresholds(at_least, "at_least"), _thresholds(at_most, "at_most")
    if not lows and not highs:
        raise ThresholdError("assert_scores needs at least one threshold: at_least={'max_f1': 0.8} or "
                             "at_most={'fp': 3}")
    route = _route(route)
    report = _run(localizer, route)
    problems: list[str] = []
    failed: list[str] = []
    for name, bound, sign in [*((n, b, ">=") for n, b in lows.items()), *((n, b, "<=") for n, b in highs.items())]:
        value = report.summary.get(name)
        if value is None:
            needs = {"rankings": "Answer.ranking", "scenes": "Answer.scenes and scene labels"}.get(
                get_metric(name).needs, get_metric(name).needs)
            problems.append(f"{name}: not measured (it needs {needs}, which this run lacks), needs {sign} {bound:g}")
        elif isinstance(value, float) and math.isnan(value):
            problems.append(f"{name}: undefined ({report.undefined.get(name, 'the data cannot decide it')}), "
                            f"needs {sign} {bound:g}")
        elif (value < bound) if sign == ">=" else (value > bound):
            problems.append(f"{name} = {value:.4g}, needs {sign} {bound:g}")
        else:
            continue
        failed.append(name)
    if problems:
        from placebench.score_table import metrics_table, worst_frames_table

        raise AssertionError(
            f"assert_scores: {report.localizer} on {_describe(route)} missed {len(problems)} threshold"
            f"{'s' if len(problems) > 1 else ''}:\n" + "".join(f"  {p}\n" for p in problems)
            + "metrics:\n" + metrics_table(report, lows, highs, failed)
            + "\nworst frames (wrong answers by confidence, then misses):\n" + worst_frames_table(report, worst))
    return report


def assert_not_worse(localizer: Any, baseline: Any = "pixel-nn", metric: str = "max_f1", route: Any = None, *,
                     resamples: int = 1000, seed: int = 0) -> PairedComparison:
    """Fail only when ``localizer`` is worse than ``baseline`` on ``metric`` with 95% confidence.

    Both run on the same route (default: ``placebench_route()``); the paired bootstrap of
    :func:`placebench.compare.paired_comparison` (``resamples`` resamplings of the queries, both runs
    resampled alike, seeded by ``seed``) gives the difference localizer minus baseline and its 95%
    interval. The assertion fails when the whole interval lies on the worse side of zero (below it for a
    metric where higher is better, above it for counts like ``fp``), so a small route's noise alone does
    not fail a test; the message gives both values, the difference and the interval. Returns the
    :class:`~placebench.compare.PairedComparison` (``a`` = baseline, ``b`` = localizer).

    ``baseline``: a registered localizer name (``placebench localizers list``) or a localizer object.
    """
    __tracebackhide__ = True
    from placebench.compare import paired_comparison
    from placebench.metrics import get_metric
    from placebench.registry import create_localizer

    higher_is_better = get_metric(metric).higher_is_better
    route = _route(route)
    base = create_localizer(baseline) if isinstance(baseline, str) else baseline
    base_report = _run(base, route)
    report = _run(localizer, route)
    cmp = paired_comparison(base_report, report, metric=metric, resamples=resamples, seed=seed)
    low, high = cmp.ci95
    worse = high < 0 if higher_is_better else low > 0
    if worse:
        name, other = report.localizer, base_report.localizer
        raise AssertionError(
            f"assert_not_worse: {name} is worse than {other} on {metric} with 95% confidence on {_describe(route)}:\n"
            f"  {metric}: {name} {cmp.b:.4g}, {other} {cmp.a:.4g}\n"
            f"  difference ({name} - {other}): {cmp.difference:+.4g}, 95% interval [{low:+.4g}, {high:+.4g}] "
            f"(paired bootstrap over {cmp.queries} queries, {resamples} resamples, seed {seed}; "
            f"{'higher' if higher_is_better else 'lower'} is better)\n"
            f"  P({name} better) = {cmp.p_b_better:.3f}")
    return cmp


def assert_valid_localizer(localizer: Any, route: Any = None, **check_options: Any) -> dict[str, Any]:
    """:func:`check_localizer` as a test assertion: its finding becomes one readable ``AssertionError``.

    ``route``: as for :func:`assert_scores` (default ``placebench_route()``); ``check_options``: the keyword
    arguments of :func:`check_localizer` (``episodes``, ``max_frames``, ``check_determinism``). Returns its
    facts (frames checked, answered fraction, precision).
    """
    __tracebackhide__ = True
    route = _route(route)
    try:
        return check_localizer(localizer, route, **check_options)
    except LocalizerError as exc:
        name = getattr(localizer, "name", type(localizer).__name__)
        raise AssertionError(f"assert_valid_localizer: {name} breaks the localizer protocol (check_localizer on "
                             f"{_describe(route)}):\n  {exc}\n"
                             f"  (the rules: placebench.testing.check_localizer's docstring; see docs/authors.md)"
                             ) from None  # the finding is the message; the checker's traceback would bury it
