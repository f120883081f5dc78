"""Issue 13 item 9: a localizer given the database cannot regenerate the hidden query route; sealed runs.

Before: ``database.frame_source`` (the synthetic renderer, with the route seed and the whole world) rode along
with the database handed to ``build()``, and a localizer that regenerated the query route from it scored
precision = recall = 1.0 under ``random-starts``.
"""

from __future__ import annotations

import gc
import hashlib
import sys
import types

import gymnasium
import numpy as np
import pytest

import placebench
from placebench.cli.main import main
from placebench.datasets import synthetic
from placebench.episode_data import EpisodeData
from placebench.errors import EnvConfigError
from placebench.evaluation import evaluate
from placebench.ground_truth import GroundTruth
from placebench.report import Report
from placebench.synthetic.route import TraversePlan
from placebench.synthetic.streams import frame_rng
from placebench.synthetic.world import World
from placebench.traverse import Traverse

ENV_ID = "placebench/Synthetic-v0"
ROUTE = {"preset": "easy", "num_frames": 40, "image_size": (16, 24)}
SEED = 918273645  # distinctive, so the walk below can tell it from any other number


def _key(image: np.ndarray) -> str:
    return hashlib.sha256(np.ascontiguousarray(image).tobytes()).hexdigest()


class RouteRegenerator:
    """A cheat: find the route seed from what ``build()`` gets, re-render the query route, and answer each
    frame with its ground truth. ``guesses`` seeds are tried against the database's positions when no seed
    is lying around (the attack on small seeds that ``sealed=True`` defeats)."""

    name = "route-regenerator"

    def __init__(self, guesses: range = range(0)) -> None:
        self.guesses = guesses
        self.found: int | None = None
        self.answers: dict[str, int] = {}

    def _seed_from(self, database) -> int | None:
        for holder in (getattr(database, "frame_source", None), getattr(database, "_frame_function", None)):
            seed = getattr(holder, "seed", None)
            if seed is not None:
                return int(seed)
        positions = database.positions
        for s in self.guesses:
            if np.array_equal(synthetic(seed=s, **ROUTE).database.positions, positions):
                return s
        return None

    def build(self, database) -> None:
        self.found = self._seed_from(database)
        if self.found is None:
            return
        ep = synthetic(seed=self.found, **ROUTE)
        for i in range(len(ep.query)):
            pos = ep.ground_truth.positives(i)
            if pos.size:
                self.answers[_key(ep.query[i])] = int(pos[0])

    def localize(self, observation) -> placebench.Answer:
        match = self.answers.get(_key(observation["image"]))
        return placebench.Answer(match=match, confidence=1.0 if match is not None else 0.0)


def _run(localizer, **env_kwargs) -> Report:
    env = gymnasium.make(ENV_ID, protocol="random-starts", **ROUTE, **env_kwargs)
    try:
        return evaluate(localizer, env, protocol="random-starts", episodes=3, reset_seed=1, progress=False)
    finally:
        env.close()


def test_a_localizer_cannot_regenerate_the_route_from_the_database():
    cheat = RouteRegenerator()
    report = _run(cheat, seed=SEED)
    assert cheat.found is None  # before: the seed, read from database.frame_source
    assert report.summary["tp"] == 0 and report.summary["recall"] == 0.0  # before: precision = recall = 1.0


def _reachable(root: object) -> list[object]:
    """Every object reachable from ``root`` through attributes, containers, closures and bound methods
    (modules, classes and module globals are not followed: they are code, not data handed over)."""
    module_dicts = {id(vars(m)) for m in list(sys.modules.values()) if isinstance(m, types.ModuleType)}
    seen: set[int] = set()
    stack, out = [root], []
    while stack:
        obj = stack.pop()
        if id(obj) in seen or isinstance(obj, (types.ModuleType, type)) or id(obj) in module_dicts:
            continue
        seen.add(id(obj))
        out.append(obj)
        stack.extend(gc.get_referents(obj))
    return out


def _leaks(obj: object, database: Traverse) -> str | None:
    if isinstance(obj, (EpisodeData, GroundTruth, gymnasium.Env, np.random.Generator, np.random.BitGenerator,
                        np.random.SeedSequence)):
        return type(obj).__name__
    if isinstance(obj, Traverse) and obj is not database:
        return f"another traverse {obj.name!r}"
    if isinstance(obj, World) and obj.detour_ids:
        return "a world with the query's detours"
    if isinstance(obj, TraversePlan) and obj.name != "database":
        return f"the {obj.name} plan"
    if isinstance(obj, (int, np.integer)) and not isinstance(obj, bool) and int(obj) == SEED:
        return "the route seed"
    if isinstance(obj, str) and str(SEED) in obj:
        return f"a string with the route seed: {obj[:80]!r}"
    if isinstance(obj, np.ndarray) and obj.dtype.kind in "iu" and obj.size < 10 ** 6 and np.any(obj == SEED):
        return "an array holding the route seed"
    return None


def test_nothing_reachable_from_the_database_rebuilds_the_route():
    env = gymnasium.make(ENV_ID, seed=SEED, detours=2, detour_min_gap=10.0, **ROUTE)
    _, info = env.reset(seed=0)
    database = info["database"]
    assert database is env.unwrapped.database and len(database) == ROUTE["num_frames"]
    leaks = {why for obj in _reachable(database) if (why := _leaks(obj, database)) is not None}
    assert not leaks  # before: the seed, both plans, the world with its detours, numpy generators
    # what it does expose: frames, public metadata, the fingerprint
    assert database[3].shape == (16, 24, 3) and database.positions.shape == (40, 2)
    assert database.fingerprint() == env.unwrapped.episode_data.database.fingerprint()
    assert not hasattr(database, "frame_source")
    env.close()


def test_database_frames_are_unchanged_by_the_sealing_of_their_source():
    """The frame source keeps hashed per-frame states, not the seed: frames stay byte-identical to
    ``default_rng([seed, traverse, frame])`` rendering (checked against the noise directly)."""
    ep = synthetic(seed=SEED, **ROUTE)
    src = ep.database.frame_source
    for i in (0, 17, 39):
        a = np.random.default_rng([SEED, 1, i]).integers(0, 2 ** 62, 4)
        b = frame_rng(src._states[i]).integers(0, 2 ** 62, 4)
        assert np.array_equal(a, b)


def test_small_seeds_are_found_by_trying_them_but_a_sealed_seed_is_not():
    cheat = RouteRegenerator(guesses=range(4))
    report = _run(cheat, seed=2)  # an unsealed run with a small seed: trying seeds finds it
    assert cheat.found == 2 and report.summary["precision"] == 1.0 and report.summary["recall"] == 1.0
    cheat = RouteRegenerator(guesses=range(4))
    report = _run(cheat, sealed=True)
    assert cheat.found is None and report.summary["tp"] == 0
    info = report.metadata["dataset"]["info"]
    assert info["sealed"] is True and isinstance(info["seed"], int) and 0 <= info["seed"] < 2 ** 63


_M = 2 ** 32


def _xs(v: int) -> int:  # x ^ (x >> 16) on 32 bits is its own inverse
    return v ^ (v >> 16)


def _unseed(state: np.ndarray) -> list[int]:
    """Invert numpy's ``SeedSequence`` (pool of 4, no more than 4 entropy words): the entropy words behind
    one PCG64 seeding row. The attack a determined localizer could run on a frame source's states."""
    hc, calls = 0x43B0D7E5, []
    for _ in range(16):  # the hashmix multipliers, before and after each call
        nxt = (hc * 0x931E8875) % _M
        calls.append((hc, nxt))
        hc = nxt
    out32 = [(int(w) >> (32 * h)) & (_M - 1) for w in state for h in (0, 1)]
    hb = [0x8B51F9DD]
    for _ in range(4):
        hb.append((hb[-1] * 0x58F38DED) % _M)
    pool = [((_xs(out32[k]) * pow(hb[k + 1], -1, _M)) % _M) ^ hb[k] for k in range(4)]

    def hashmix(v: int, call: int) -> int:
        before, after = calls[call]
        return _xs(((v ^ before) * after) % _M)

    steps = [(src, dst) for src in range(4) for dst in range(4) if src != dst]
    for n, (src, dst) in reversed(list(enumerate(steps))):
        y = hashmix(pool[src], 4 + n)
        pool[dst] = ((_xs(pool[dst]) + 0x4973F715 * y) * pow(0xCA01F9DD, -1, _M)) % _M
    return [(_xs(pool[k]) * pow(calls[k][1], -1, _M) % _M) ^ calls[k][0] for k in range(4)]


def test_unsealed_states_give_the_seed_back_but_sealed_ones_lead_nowhere():
    """Why leaderboard runs must be sealed: numpy's seeding is invertible, so an unsealed database's frame
    states reveal the seed to a determined reader; a sealed one's reveal at most the database's own key."""
    env = gymnasium.make(ENV_ID, seed=SEED, **ROUTE)
    states = env.unwrapped.database._frame_function._states
    assert _unseed(states[5]) == [SEED, 1, 5, 0]  # [seed, traverse, frame] + padding: the documented limit
    sealed = gymnasium.make(ENV_ID, sealed=True, **ROUTE)
    core = sealed.unwrapped
    words = _unseed(core.database._frame_function._states[5])
    seed = core.episode_data.info["seed"]
    assert words[2:] != [1, 5] and words[:2] != [seed % _M, seed // _M]  # not a [seed, 1, 5] layout
    guess = words[0] + _M * words[1]
    for candidate in (guess, words[0]):
        for flag in (False, True):
            again = synthetic(seed=candidate, sealed=flag, **ROUTE)
            assert not np.array_equal(again.database.positions, core.database.positions)
    # and the route is reproducible from the seed recorded after the run
    np.testing.assert_array_equal(synthetic(seed=seed, sealed=True, **ROUTE).query.positions,
                                  core.episode_data.query.positions)
    env.close()
    sealed.close()


def test_two_sealed_runs_differ_and_record_their_seed_after_the_run(tmp_path):
    seeds, prints = [], []
    for k in range(2):
        out = tmp_path / f"sealed{k}"
        assert main(["run", "pixel-nn", "--env", ENV_ID, "--env-arg", "num_frames=12", "--env-arg",
                     "image_size=[24, 32]", "--arg", "size=[12, 16]", "--sealed", "--out", str(out),
                     "--no-progress"]) == 0
        md = Report.load(out).metadata
        assert md["env"]["kwargs"]["sealed"] is True and md["dataset"]["info"]["sealed"] is True
        seeds.append(md["dataset"]["info"]["seed"])
        prints.append(md["dataset"]["fingerprint"])
    assert seeds[0] != seeds[1] and prints[0] != prints[1]


def test_sealed_is_refused_where_it_cannot_hold():
    with pytest.raises(EnvConfigError, match="do not pass seed= with it"):
        gymnasium.make(ENV_ID, sealed=True, seed=3, **ROUTE)
    with pytest.raises(EnvConfigError, match="sealed must be true or false"):
        gymnasium.make(ENV_ID, sealed="yes", **ROUTE)
    with pytest.raises(EnvConfigError, match="applies to generated routes"):
        gymnasium.make("placebench/GardensPoint-v0", sealed=True)
    unsealed = gymnasium.make(ENV_ID, seed=3, **ROUTE)
    assert unsealed.unwrapped.episode_data.info["sealed"] is False
