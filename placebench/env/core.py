"""`PlaceRecognitionEnv`: a query traverse against a database traverse as a step-wise Gymnasium episode.

One episode walks (a sub-sequence of) the query traverse. Each step emits one query frame; the action is
the localizer's answer for that frame ("which database image is this?", or abstain); the environment
scores it and only then reveals the ground truth of that frame in the step's ``info``. A localizer never
sees a future frame nor any ground truth before it has answered.

Spaces (``n_db`` database images, ``K = ranking_k``, ``C`` scene classes):

- observation ``Dict(image=Box(0, 255, (H, W, 3), uint8))``; nothing else (the frame index would give the
  answer away on frame-aligned datasets);
- action ``Dict(match=Discrete(n_db + 1, start=-1), confidence=Box(-inf, inf, (), float64),
  ranking=Box(-1, n_db - 1, (K,), int64), scenes=Box(-1, C - 1, (5,), int64),
  candidate=Discrete(n_db + 1, start=-1))``; ``match = -1`` abstains, ``-1`` entries of ``ranking`` and
  ``scenes`` are padding and ignored; ``candidate`` (default ``-1``, none) is the database index an
  abstention would have answered (:attr:`placebench.Answer.candidate`): it never changes the step's outcome
  or reward, only lets the episode's PR curve sweep past the localizer's own threshold; with ``match >= 0``
  it is ignored (recorded as -1: every point of the action space is a valid action, so a sampled action is
  too; :class:`placebench.Answer` refuses a candidate beside a match before it becomes an action). A plain
  int, or a dict with ``match`` and any subset of the other keys, is accepted; everything else raises
  :class:`~placebench.errors.InvalidActionError`. A vector env's batched action dict has every key.

Protocols (``protocol=`` keyword, or ``reset(options={"start": s, "length": n})`` for one episode):

- ``full``: an episode starts at query frame 0 and runs ``episode_length`` frames (default: all of them),
  the paper's setting. On frame-aligned datasets (query frame i shows database frame i, e.g. Gardens
  Point) a localizer that only counts its steps is perfect here;
- ``random-starts``: every reset draws a hidden start from ``self.np_random`` and runs ``episode_length``
  frames (default ``max(1, min(50, n_q // 4))``), so step counting scores at chance.

Reward per step: ``+1`` for a correct answer (TP), ``-false_positive_penalty`` for a wrong one (FP), ``0``
for an abstention. ``terminated`` is true after the episode's last frame, whose ``info["episode"]`` holds
the episode's summary metrics (:func:`placebench.metrics.localization_summary`, Recall@K and scene
precision). ``info`` never holds timings, so it is deterministic.

Step ``info`` (revealed only after the answer): ``query_index``, ``step``, ``answer``, ``candidate`` (-1:
none), ``confidence``,
``outcome`` (TP/FP/FN/TN, the paper's Table 10), ``correct``, ``positives`` (tuple of database indices),
``centre`` (the ground-truth centre for tolerance-based ground truth, else -1), ``error_frames`` (distance
in frames from the answer to the centre, or to the nearest positive; -1 when abstaining or undefined),
``error_m`` (metres between the query's and the answer's positions; -1.0 when abstaining or without
positions), ``scene_labels`` (tuple of the frame's scene class indices). Every value has one type whatever
the outcome, so Gymnasium's vector envs can merge them.
"""

from __future__ import annotations

import copy
from collections.abc import Mapping
from typing import Any, ClassVar

import gymnasium
import numpy as np
from gymnasium import spaces

from placebench import metrics
from placebench.episode_data import EpisodeData
from placebench.errors import EnvConfigError, EnvStateError, InvalidActionError
from placebench.traverse import Traverse

PROTOCOLS: tuple[str, ...] = ("full", "random-starts")
ACTION_KEYS: tuple[str, ...] = ("match", "confidence", "ranking", "scenes", "candidate")
N_SCENE_GUESSES = 5
DEFAULT_RANKING_K = 20


def default_episode_length(n_queries: int, protocol: str) -> int:
    """Frames per episode when ``episode_length`` is not given: all of them under ``full``, else
    ``max(1, min(50, n_queries // 4))`` so that a random start has room to hide."""
    return n_queries if protocol == "full" else max(1, min(50, n_queries // 4))


def step_outcome(match: int, positives: np.ndarray) -> str:
    """The outcome of one answer, the paper's Table 10 exactly as :func:`placebench.metrics.outcomes`
    defines it (a test checks the two agree): ``TP`` answered a positive, ``FP`` answered anything else,
    ``FN`` abstained (``match == -1``) although a positive exists, ``TN`` abstained with none. A scalar
    version, because ``metrics.outcomes`` validates whole arrays and would dominate the cost of a step."""
    if match >= 0:
        return "TP" if positives.size and bool(np.any(positives == match)) else "FP"
    return "FN" if positives.size else "TN"


def _sized_view(traverse: Traverse, size: tuple[int, int], name: str) -> Traverse:
    """A shallow copy of ``traverse`` that yields frames resized to ``size`` (its metadata is copied, so
    a localizer that mutates the view cannot change the episode data)."""
    view = copy.copy(traverse)
    view.metadata = traverse.metadata.copy()
    view.image_size = (int(size[0]), int(size[1]))
    view.name = name
    return view


class PlaceRecognitionEnv(gymnasium.Env):
    """A place-recognition episode: query frames in, answers scored against the ground truth.

    Args:
        episode_data: the query and database traverses and their ground truth.
        image_size: ``(H, W)`` of the observed frames (and of the database images handed over); default:
            the query traverse's ``image_size``, else the size of query frame 0. Frames of another size
            are resized (bilinear) to it.
        ranking_k: length ``K`` of the ranking in the action (capped at ``n_db``).
        false_positive_penalty: the reward of a wrong answer is minus this (``>= 0``).
        protocol: ``"full"`` or ``"random-starts"`` (see the module docstring).
        episode_length: frames per episode; default :func:`default_episode_length`.
        render_mode: ``None`` or ``"rgb_array"``.

    Attributes:
        database: the database traverse handed to localizers (also ``info["database"]`` at reset): a
            :meth:`~placebench.traverse.Traverse.public_view` of the episode's database, holding its
            frames, public metadata and fingerprint and nothing that regenerates the query route.
        episode_data: the full episode data, ground truth included: for scoring tools and the oracle;
            a localizer is never given the environment.
        query: the query traverse at the observation size.
    """

    metadata: ClassVar[dict[str, Any]] = {"render_modes": ["rgb_array"], "render_fps": 4}

    def __init__(self, episode_data: EpisodeData, *, image_size: tuple[int, int] | None = None,
                 ranking_k: int = DEFAULT_RANKING_K, false_positive_penalty: float = 1.0,
                 protocol: str = "full", episode_length: int | None = None,
                 render_mode: str | None = None) -> None:
        if not isinstance(episode_data, EpisodeData):
            raise EnvConfigError(f"PlaceRecognitionEnv needs an EpisodeData, got {type(episode_data).__name__}")
        if protocol not in PROTOCOLS:
            raise EnvConfigError(f"unknown protocol {protocol!r}; known: {', '.join(PROTOCOLS)}")
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise EnvConfigError(f"render_mode {render_mode!r} is not supported; use None or 'rgb_array'")
        if (isinstance(false_positive_penalty, (bool, np.bool_))
                or not isinstance(false_positive_penalty, (int, float, np.integer, np.floating))):
            raise EnvConfigError(f"false_positive_penalty must be a finite number >= 0, got "
                                 f"{type(false_positive_penalty).__name__} {false_positive_penalty!r}")
        penalty = float(false_positive_penalty)
        if not np.isfinite(penalty) or penalty < 0:
            raise EnvConfigError(f"false_positive_penalty must be a finite number >= 0, got {false_positive_penalty}")
        if isinstance(ranking_k, bool) or not isinstance(ranking_k, (int, np.integer)) or ranking_k < 1:
            raise EnvConfigError(f"ranking_k must be an integer >= 1, got {ranking_k!r}")
        self.episode_data = episode_data
        self.protocol = protocol
        self.false_positive_penalty = penalty
        self.render_mode = render_mode
        self.n_queries = len(episode_data.query)
        self.n_db = len(episode_data.database)
        self.scene_classes: tuple[str, ...] = tuple(episode_data.scene_classes)
        self.ranking_k = int(min(int(ranking_k), self.n_db))

        size = self._resolve_image_size(image_size)
        self.image_size: tuple[int, int] = size
        self.query = _sized_view(episode_data.query, size, episode_data.query.name)
        # the localizer's database: frames, public metadata and fingerprint, nothing that rebuilds the route
        self.database = episode_data.database.public_view(image_size=size, name=episode_data.database.name)

        if episode_length is None:
            self.episode_length = default_episode_length(self.n_queries, protocol)
        else:
            if isinstance(episode_length, bool) or not isinstance(episode_length, (int, np.integer)):
                raise EnvConfigError(f"episode_length must be an integer, got {episode_length!r}")
            if not 1 <= int(episode_length) <= self.n_queries:
                raise EnvConfigError(f"episode_length must lie in [1, {self.n_queries}] (the query traverse "
                                     f"has {self.n_queries} frames), got {episode_length}")
            self.episode_length = int(episode_length)

        h, w = size
        n_classes = len(self.scene_classes)
        self.observation_space = spaces.Dict(
            {"image": spaces.Box(0, 255, shape=(h, w, 3), dtype=np.uint8)})
        self.action_space = spaces.Dict({
            "match": spaces.Discrete(self.n_db + 1, start=-1),
            "confidence": spaces.Box(-np.inf, np.inf, shape=(), dtype=np.float64),
            "ranking": spaces.Box(-1, self.n_db - 1, shape=(self.ranking_k,), dtype=np.int64),
            "scenes": spaces.Box(-1, n_classes - 1, shape=(N_SCENE_GUESSES,), dtype=np.int64),
            "candidate": spaces.Discrete(self.n_db + 1, start=-1),
        })
        self._query_positions = self.query.positions
        self._db_positions = self.database.positions
        self._centres = getattr(episode_data.ground_truth, "centres", None)
        labels = self.query.scene_labels
        index = {name: k for k, name in enumerate(self.scene_classes)}
        self._query_scenes: list[tuple[int, ...]] | None = (
            [tuple(sorted(index[s] for s in labs)) for labs in labels] if labels is not None and index else None)
        self._start = 0
        self._length = 0
        self._t = -1  # -1: not reset yet
        self._frame: np.ndarray | None = None
        self._last: dict[str, Any] | None = None
        self._history: dict[str, list[Any]] = {}
        self._dataset_info: dict[str, Any] | None = None

    # --- construction helpers -----------------------------------------------------------------------
    def _resolve_image_size(self, image_size: tuple[int, int] | None) -> tuple[int, int]:
        if image_size is None:
            image_size = self.episode_data.query.image_size
        if image_size is None:
            first = np.asarray(self.episode_data.query[0])
            if first.ndim != 3 or first.shape[2] != 3:
                raise EnvConfigError(f"query frame 0 of {self.episode_data.name!r} has shape {first.shape}; "
                                     "expected H x W x 3 RGB")
            return int(first.shape[0]), int(first.shape[1])
        return parse_image_size(image_size)

    # --- gymnasium API ------------------------------------------------------------------------------
    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None,
              ) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
        """Start an episode; ``options``: ``start`` (first query frame) and/or ``length`` (frames).

        With only ``length`` the start is drawn from ``self.np_random``; with neither, the protocol
        decides (``full``: start 0; ``random-starts``: a random start). The start is never revealed before
        the episode ends. ``info`` holds the database and the episode's public facts.
        """
        if seed is not None and (isinstance(seed, (bool, np.bool_)) or not isinstance(seed, (int, np.integer))
                                 or seed < 0):
            raise EnvConfigError(f"reset seed must be None or an integer >= 0, got {type(seed).__name__} {seed!r}")
        if options is not None and not isinstance(options, Mapping):
            raise EnvConfigError(f"reset options must be a dict with the keys 'start' and/or 'length', got "
                                 f"{type(options).__name__} {options!r}")
        super().reset(seed=None if seed is None else int(seed))
        options = dict(options or {})
        unknown = sorted(repr(k) for k in options if k not in ("start", "length"))
        if unknown:
            raise EnvConfigError(f"unknown reset option(s) {', '.join(unknown)}; known: 'start', 'length'")
        length = self._option_int(options, "length", self.episode_length, 1, self.n_queries)
        if "start" in options:
            start = self._option_int(options, "start", 0, 0, self.n_queries - 1)
            if "length" not in options:
                length = min(length, self.n_queries - start)
            if start + length > self.n_queries:
                raise EnvConfigError(f"reset options start={start}, length={length} run past the end of the "
                                     f"query traverse ({self.n_queries} frames)")
        elif self.protocol == "random-starts" or "length" in options:
            start = int(self.np_random.integers(0, self.n_queries - length + 1))
        else:
            start = 0
        self._start, self._length, self._t = start, length, 0
        self._history = {"answers": [], "candidates": [], "confidences": [], "positives": [], "rankings": [],
                         "scenes": [], "labels": []}
        self._last = None
        self._frame = self._observe(start)
        info = {"database": self.database, "n_db": self.n_db, "episode_length": length,
                "protocol": self.protocol, "scene_classes": self.scene_classes,
                "sequential": bool(self.episode_data.sequential),
                "frame_aligned": bool(self.episode_data.frame_aligned)}
        return {"image": self._frame.copy()}, info

    def step(self, action: Any) -> tuple[dict[str, np.ndarray], float, bool, bool, dict[str, Any]]:
        """Score the answer for the current frame, reveal its ground truth, and emit the next frame."""
        if self._t < 0:
            raise EnvStateError("step() called before reset(); call env.reset() to start an episode")
        if self._t >= self._length:
            raise EnvStateError("step() called after the episode terminated; call env.reset() to start a new one")
        match, confidence, ranking, scenes, candidate = self.parse_action(action)
        qi = self._start + self._t
        positives = np.array(self.episode_data.ground_truth.positives(qi), dtype=np.int64)
        outcome = step_outcome(match, positives)
        reward = 1.0 if outcome == "TP" else (-self.false_positive_penalty if outcome == "FP" else 0.0)
        labels = self._query_scenes[qi] if self._query_scenes is not None else ()

        h = self._history
        h["answers"].append(match)
        h["candidates"].append(candidate)
        h["confidences"].append(confidence)
        h["positives"].append(positives)
        h["rankings"].append(ranking[ranking >= 0])
        h["scenes"].append(scenes[scenes >= 0])
        h["labels"].append(labels)

        info: dict[str, Any] = {
            "query_index": qi,
            "step": self._t,
            "answer": match,
            "candidate": candidate,
            "confidence": confidence,
            "outcome": outcome,
            "correct": outcome == "TP",
            "positives": tuple(int(p) for p in positives),
            "centre": int(self._centres[qi]) if self._centres is not None else -1,
            "error_frames": self._error_frames(qi, match, positives),
            "error_m": self._error_m(qi, match),
            "scene_labels": tuple(labels),
        }
        self._last = {"query": self._frame, "match": match, "positives": positives, "outcome": outcome}
        self._t += 1
        terminated = self._t >= self._length
        if terminated:
            info["episode"] = self._summary()
        else:
            self._frame = self._observe(qi + 1)
        return {"image": self._frame.copy()}, float(reward), terminated, False, info

    def render(self) -> np.ndarray | None:
        """``rgb_array``: the query, the answered database image and a true match side by side."""
        if self.render_mode is None:
            return None
        from placebench.env.render import render_answer

        if self._t < 0:
            raise EnvStateError("render() called before reset()")
        last = self._last
        if last is None:  # nothing answered yet: show the current frame alone
            return render_answer(self._frame, None, None, None)
        match, positives = last["match"], last["positives"]
        answered = self.database[match] if match >= 0 else None
        true = None
        if positives.size:
            best = positives[np.argmin(np.abs(positives - match))] if match >= 0 else positives[positives.size // 2]
            true = self.database[int(best)]
        return render_answer(last["query"], answered, true, last["outcome"])

    @property
    def dataset_info(self) -> dict[str, Any]:
        """Public facts about the episode data, for reports: name, fingerprint, sizes, ground-truth rule,
        tolerance (only when the positives are tolerance windows around recorded centres)."""
        data = self.episode_data
        if self._dataset_info is None:
            gt = data.ground_truth
            tol = data.tolerance if self._centres is not None and gt.rule == f"tolerance={data.tolerance}" else None
            self._dataset_info = {
                "name": data.name, "fingerprint": data.fingerprint(), "n_queries": self.n_queries,
                "n_db": self.n_db, "frame_aligned": bool(data.frame_aligned), "sequential": bool(data.sequential),
                "ground_truth_rule": gt.rule, "tolerance": tol, "scene_classes": list(self.scene_classes),
                "image_size": list(self.image_size), "info": dict(data.info)}
        return copy.deepcopy(self._dataset_info)

    # --- actions ------------------------------------------------------------------------------------
    def parse_action(self, action: Any) -> tuple[int, float, np.ndarray, np.ndarray, int]:
        """Validate an action for this environment (see :func:`parse_action`)."""
        return parse_action(action, n_db=self.n_db, ranking_k=self.ranking_k, n_classes=len(self.scene_classes))

    # --- internals ----------------------------------------------------------------------------------
    @staticmethod
    def _option_int(options: dict[str, Any], key: str, default: int, lo: int, hi: int) -> int:
        value = options.get(key, default)
        if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, np.integer)):
            raise EnvConfigError(f"reset option {key!r} must be an integer, got {value!r}")
        if not lo <= int(value) <= hi:
            raise EnvConfigError(f"reset option {key!r} = {value} is out of range [{lo}, {hi}]")
        return int(value)

    def _observe(self, qi: int) -> np.ndarray:
        frame = np.asarray(self.query[qi])
        if frame.shape != (*self.image_size, 3) or frame.dtype != np.uint8:
            raise EnvConfigError(f"query frame {qi} of {self.episode_data.name!r} has shape {frame.shape} dtype "
                                 f"{frame.dtype}; expected {(*self.image_size, 3)} uint8")
        return np.ascontiguousarray(frame)

    def _error_frames(self, qi: int, match: int, positives: np.ndarray) -> int:
        if match < 0:
            return -1
        if self._centres is not None and int(self._centres[qi]) >= 0:
            return abs(match - int(self._centres[qi]))
        if positives.size:
            return int(np.min(np.abs(positives - match)))
        return -1

    def _error_m(self, qi: int, match: int) -> float:
        if match < 0 or self._query_positions is None or self._db_positions is None:
            return -1.0
        return float(np.linalg.norm(self._query_positions[qi] - self._db_positions[match]))

    def _summary(self) -> dict[str, Any]:
        h = self._history
        out: dict[str, Any] = {"start": self._start, "length": self._length, "protocol": self.protocol}
        out.update(metrics.localization_summary(answers=np.asarray(h["answers"], dtype=np.int64),
                                                confidences=np.asarray(h["confidences"], dtype=np.float64),
                                                positives=h["positives"], n_db=self.n_db,
                                                candidates=np.asarray(h["candidates"], dtype=np.int64)))
        ks = tuple(k for k in metrics.DEFAULT_RECALL_KS if k <= self.ranking_k)
        if any(r.size for r in h["rankings"]):
            out.update(metrics.recall_at_k(rankings=h["rankings"], positives=h["positives"], ks=ks, n_db=self.n_db))
        if self._query_scenes is not None and any(s.size for s in h["scenes"]):
            out.update(metrics.scene_precision_at_k(guesses=[s.tolist() for s in h["scenes"]],
                                                    labels=h["labels"]))
        out["return"] = float(out["tp"] - self.false_positive_penalty * out["fp"])
        return out


def parse_action(action: Any, *, n_db: int, ranking_k: int, n_classes: int,
                 ) -> tuple[int, float, np.ndarray, np.ndarray, int]:
    """Validate an action; returns ``(match, confidence, ranking[K], scenes[5], candidate)`` (``-1`` padded;
    ``candidate`` -1 when none).

    ``K = ranking_k``; ``n_db`` database images; ``n_classes`` scene classes. Used by
    :meth:`PlaceRecognitionEnv.step` and by the runner (to check vector-env actions before batching).

    Raises :class:`InvalidActionError` naming the key, the value and what was expected.
    """
    ranking = np.full(ranking_k, -1, dtype=np.int64)
    scenes = np.full(N_SCENE_GUESSES, -1, dtype=np.int64)
    confidence = 0.0
    candidate = -1
    if isinstance(action, Mapping):
        unknown = [k for k in action if k not in ACTION_KEYS]
        if unknown:
            raise InvalidActionError(f"unknown action key(s) {sorted(map(str, unknown))}; "
                                     f"expected a subset of {list(ACTION_KEYS)} including 'match'")
        if "match" not in action:
            raise InvalidActionError("the action dict has no 'match' key (the answered database index, "
                                     "or -1 to abstain)")
        match = _action_int(action["match"], "action['match']")
        if "confidence" in action:
            confidence = _action_confidence(action["confidence"])
        if "ranking" in action:
            ranking = _action_indices(action["ranking"], "ranking", ranking_k, n_db)
        if "scenes" in action:
            scenes = _action_indices(action["scenes"], "scenes", N_SCENE_GUESSES, n_classes)
        if "candidate" in action:
            candidate = _action_int(action["candidate"], "action['candidate']")
    else:
        match = _action_int(action, "action")
    if not -1 <= match < n_db:
        raise InvalidActionError(f"match {match} is out of range: expected a database index in "
                                 f"[0, {n_db}) or -1 to abstain")
    if not -1 <= candidate < n_db:
        raise InvalidActionError(f"candidate {candidate} is out of range: expected a database index in "
                                 f"[0, {n_db}) or -1 (no candidate)")
    if match >= 0:  # an answer is its match: a candidate means something only for an abstention
        candidate = -1
    return match, confidence, ranking, scenes, candidate


def _action_int(value: Any, what: str) -> int:
    arr = value if isinstance(value, np.ndarray) else None
    if arr is not None and arr.size == 1 and arr.ndim <= 1:
        value = arr.reshape(()).item() if np.issubdtype(arr.dtype, np.integer) else arr
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, np.integer)):
        raise InvalidActionError(f"{what} must be an integer database index or -1 (abstain), got "
                                 f"{type(value).__name__} {value!r}; the action is an int or a dict "
                                 f"with keys {list(ACTION_KEYS)}")
    return int(value)


def _as_array(value: Any) -> np.ndarray | None:
    """``np.asarray(value)``, or ``None`` for what numpy cannot turn into an array (ragged nesting, undecodable
    bytes, ints past every dtype): each caller then raises its own :class:`InvalidActionError`."""
    try:
        return np.asarray(value)
    except (ValueError, TypeError, OverflowError):
        return None


def _action_confidence(value: Any) -> float:
    arr = _as_array(value) if not isinstance(value, (str, bytes)) else None
    if (arr is None or arr.size != 1 or arr.dtype == bool
            or not (np.issubdtype(arr.dtype, np.floating) or np.issubdtype(arr.dtype, np.integer))):
        raise InvalidActionError(f"action['confidence'] must be one real number, got "
                                 f"{type(value).__name__} {value!r}")
    c = float(arr.reshape(()))
    if np.isnan(c) or c == -np.inf:
        raise InvalidActionError(f"action['confidence'] must be finite or +inf, got {c}")
    return c


def _action_indices(value: Any, key: str, length: int, n: int) -> np.ndarray:
    if isinstance(value, (str, bytes, Mapping)):
        raise InvalidActionError(f"action[{key!r}] must be a sequence of integer indices, got "
                                 f"{type(value).__name__}")
    arr = _as_array(value)
    if arr is None:
        raise InvalidActionError(f"action[{key!r}] must be a 1-D sequence of integers, got "
                                 f"{type(value).__name__} {value!r}")
    if arr.ndim != 1 or arr.dtype == bool or not (arr.size == 0 or np.issubdtype(arr.dtype, np.integer)):
        raise InvalidActionError(f"action[{key!r}] must be a 1-D sequence of integers, got shape {arr.shape} "
                                 f"dtype {arr.dtype}")
    if arr.size > length:
        raise InvalidActionError(f"action[{key!r}] has {arr.size} entries; at most {length} are allowed")
    bad = np.flatnonzero((arr < -1) | (arr >= n))  # in the given dtype: uint64 2**64-1 must not wrap to -1
    if bad.size:
        raise InvalidActionError(f"action[{key!r}][{int(bad[0])}] = {int(arr[bad[0]])} is out of range: "
                                 f"expected indices in [0, {n}) with -1 as padding")
    arr = arr.astype(np.int64)
    out = np.full(length, -1, dtype=np.int64)
    out[:arr.size] = arr
    return out


def parse_image_size(value: Any) -> tuple[int, int]:
    """``image_size`` as ``(H, W)``: two integers >= 1 (a list, tuple or array); anything else, floats and
    strings included (``16.7`` is not silently truncated), raises :class:`EnvConfigError`."""
    items = list(value) if isinstance(value, (list, tuple, np.ndarray)) else None
    if (items is None or len(items) != 2
            or any(isinstance(v, (bool, np.bool_)) or not isinstance(v, (int, np.integer)) for v in items)):
        raise EnvConfigError(f"image_size must be (H, W), two integers, got {type(value).__name__} {value!r}")
    h, w = (int(v) for v in items)
    if h <= 0 or w <= 0:
        raise EnvConfigError(f"image_size must be positive (H, W), got {value!r}")
    return h, w


def make_env(episode_data: EpisodeData, **kwargs: Any) -> PlaceRecognitionEnv:
    """A :class:`PlaceRecognitionEnv` for ``episode_data`` (keyword arguments as the constructor's)."""
    return PlaceRecognitionEnv(episode_data, **kwargs)
