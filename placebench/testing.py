"""Tools for localizer authors: :func:`check_localizer`, a contract checker in the spirit of Gymnasium's
``check_env``.

Run it in your tests::

    from placebench.testing import check_localizer
    check_localizer(MyLocalizer())          # on a small synthetic route
    check_localizer(MyLocalizer(), env)     # or on any PlaceRecognitionEnv / env id / EpisodeData

It drives the localizer through real episodes and raises :class:`~placebench.errors.LocalizerError` at the
first broken rule, naming the rule, the frame and the value.
"""

from __future__ import annotations

import hashlib
import json
import math
from collections.abc import Mapping
from typing import Any

import numpy as np

from placebench.episode_data import EpisodeData
from placebench.errors import LocalizerError
from placebench.localizer import Answer
from placebench.scene_names import SceneNameError, canonical_scene_name

__all__ = ["DEFAULT_CHECK_ENV", "check_answer", "check_localizer"]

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
