"""`synthetic()`: the built-in synthetic route as an :class:`~placebench.episode_data.EpisodeData`.

Everything is decided by ``(parameters, seed)`` through numpy ``Generator`` streams: the world (stream
``[seed, 0]``), the database traverse's plan (``[seed, 1]``) and the query's (``[seed, 2]``); each frame's
sensor noise comes from its own stream ``[seed, traverse, frame]``, so frames can be rendered lazily, in any
order, and come out byte-identical. A **sealed** route (``sealed=True``) seeds each of its three parts
(world, database, query) with its own SHA-256 of the seed instead (:func:`stream_seed`), so nothing the
database's frames are made from, not even by inverting numpy's seeding, leads to the query's stream.
Only per-frame scalars (poses, positions, labels) are computed up front;
images are rendered when a traverse is indexed, with the textures of at most ``cache_segments`` segments
cached per traverse, so a 100,000-frame route costs a few MB until its frames are read.

Ground truth by construction: query frame ``i`` on the main route has as positives the database frames
whose rendered positions lie within ``radius`` metres (soft: ``soft_radius``); frames on a detour (a side
trip the database never walked) have none, even at the junction, since the camera looks down the side street.
``EpisodeData.tolerance`` is the equivalent frame tolerance ``round(radius / spacing)``.
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass
from typing import Any

import numpy as np
import pandas as pd
from scipy.ndimage import uniform_filter1d

from placebench.episode_data import EpisodeData
from placebench.ground_truth import GroundTruth
from placebench.synthetic.conditions import Lighting, Pedestrians, finish
from placebench.synthetic.presets import resolve
from placebench.synthetic.render import CorridorRenderer, Pose
from placebench.synthetic.speed import speed_ratios
from placebench.synthetic.streams import frame_rng, frame_states
from placebench.synthetic.textures import SEASONS
from placebench.synthetic.world import Corridor, World
from placebench.traverse import Traverse

__all__ = ["GENERATOR_VERSION", "TraversePlan", "recipe_fingerprint", "stream_seed", "synthetic", "synthetic_world"]

#: bump when the same (parameters, seed) would render different frames
GENERATOR_VERSION = "placebench.synthetic/3"  # bump whenever the rendered pixels or the ground truth change
TRAVERSE_IDS = {"database": 1, "query": 2}
STRIDE_M = 1.4  # metres per gait cycle (bobbing)
BLUR_REFERENCE_WIDTH = 224  # motion_blur is given in pixels of a frame this wide


@dataclass
class TraversePlan:
    """Per-frame scalars of one traverse (poses, time, speed, position, labels); images come later."""

    name: str
    corridor: Corridor
    c: np.ndarray
    x0: np.ndarray
    h: np.ndarray
    yaw: np.ndarray
    pitch: np.ndarray
    blur_h: np.ndarray
    blur_v: np.ndarray
    timestamp: np.ndarray
    ratio: np.ndarray
    position: np.ndarray
    route_s: np.ndarray
    detour: np.ndarray
    scenes: list[frozenset[str]]

    def __len__(self) -> int:
        return int(self.c.size)


def _smooth(rng: np.random.Generator, n: int, window: int) -> np.ndarray:
    """Slowly varying unit-variance noise (a moving average of ``window`` white samples)."""
    w = max(1, int(window))
    x = rng.standard_normal(n + 2 * w)
    return uniform_filter1d(x, w, mode="nearest")[w:w + n] * np.sqrt(w)


def _route_to_corridor(corridor: Corridor, s: float) -> float:
    """The corridor coordinate of main-route coordinate ``s``."""
    main = np.flatnonzero(corridor.detour < 0)
    k = main[np.clip(np.searchsorted(corridor.route_start[main], s, side="right") - 1, 0, main.size - 1)]
    return float(corridor.starts[k] + (s - corridor.route_start[k]))


def plan_traverse(world: World, corridor: Corridor, p: dict[str, Any], cond: dict[str, Any],
                  rng: np.random.Generator, *, name: str, end_s: float) -> TraversePlan:
    """Plan one traverse from ``cond['start_offset']`` to main-route coordinate ``end_s``."""
    step = p["spacing"]
    c_start = _route_to_corridor(corridor, cond["start_offset"])
    c_end = _route_to_corridor(corridor, end_s)
    r = speed_ratios(rng, max(c_end - c_start, 0.0), step, speed_min=cond["speed_min"], speed_max=cond["speed_max"],
                     hold_frames=cond["hold_frames"], ramp_frames=cond["ramp_frames"], stop_rate=cond["stop_rate"],
                     stop_frames=cond["stop_frames"])
    n = r.size
    c = np.minimum(c_start + step * np.cumsum(r), c_end)
    pieces = corridor.piece_at(c)
    seg = world.segments
    wl, wr = seg.width_left[corridor.ids[pieces]], seg.width_right[corridor.ids[pieces]]
    x0 = cond["lateral_offset"] + cond["lateral_sway"] * _smooth(rng, n, 25)
    x0 = np.clip(x0, -(wl - 0.6), wr - 0.6)
    yaw_deg = cond["yaw_deg"] + cond["yaw_jitter_deg"] * _smooth(rng, n, cond["jitter_frames"])
    gait = np.sin(2 * np.pi * (c - c_start) / STRIDE_M + rng.uniform(0, 2 * np.pi))
    pitch_deg = cond["pitch_deg"] + cond["bob_deg"] * gait * np.minimum(r / max(r.mean(), 1e-6), 1.0)
    h = cond["camera_height"] + 0.03 * gait
    d_yaw = np.abs(np.diff(yaw_deg, prepend=yaw_deg[0]))
    d_pitch = np.abs(np.diff(pitch_deg, prepend=pitch_deg[0]))
    # motion_blur is in pixels of a 224-pixel-wide frame: the same scene blurs alike at every image size
    px = cond["motion_blur"] * p["image_size"][1] / BLUR_REFERENCE_WIDTH
    blur_h = 1 + np.round(px * (r + d_yaw)).astype(np.int64)
    blur_v = 1 + np.round(px * d_pitch).astype(np.int64)
    dt = step / p["walk_speed"]
    timestamp = np.arange(n) * dt
    pos, route_s, det = world.corridor_position(corridor, c)
    scenes = world.scene_names_between(corridor, c, c + p["blend_distance"])
    return TraversePlan(name=name, corridor=corridor, c=c, x0=x0, h=h, yaw=np.deg2rad(yaw_deg),
                        pitch=np.deg2rad(pitch_deg), blur_h=blur_h, blur_v=blur_v, timestamp=timestamp, ratio=r,
                        position=pos, route_s=route_s, detour=det, scenes=scenes)


class FrameSource:
    """Renders the frames of one planned traverse on demand (``source(i) -> uint8 [H, W, 3]``).

    It holds what rendering this traverse needs and nothing that rebuilds another one: its own plan and
    conditions, a world of the segments its corridor walks (the database never sees the detours' segments),
    and each frame's noise-generator state (:func:`~placebench.synthetic.streams.frame_states`), never the
    seed it was given. Those states come from numpy's invertible seeding, so for an unsealed route a
    determined reader could work the seed back out of them (as trying small seeds finds it anyway); for a
    sealed route the seed given here is the database's own key (:func:`stream_seed`), which leads to nothing
    of the query (issue 13 item 9).
    """

    def __init__(self, world: World, plan: TraversePlan, p: dict[str, Any], cond: dict[str, Any], seed: int,
                 traverse_id: int) -> None:
        self.plan, self.cond, self.traverse_id = plan, cond, int(traverse_id)
        if not (plan.corridor.detour >= 0).any():
            world = world.without_detours()
        self._states = frame_states(int(seed), self.traverse_id, len(plan))
        rng = np.random.default_rng([int(seed), traverse_id, 2 ** 31])  # condition stream (clouds, people)
        self.lighting = Lighting(time_of_day=cond["time_of_day"], sun_azimuth_deg=cond["sun_azimuth_deg"],
                                 cloudiness=cond["cloudiness"], haze_distance=cond["haze_distance"], rng=rng)
        self.renderer = CorridorRenderer(world, plan.corridor, image_size=p["image_size"], fov_deg=p["fov_deg"],
                                         palette=SEASONS[cond["season"]], lighting=self.lighting,
                                         draw_distance=p["draw_distance"], cache_segments=p["cache_segments"])
        seg = world.segments
        cor = plan.corridor
        half = np.minimum(seg.width_left[cor.ids], seg.width_right[cor.ids])
        c_strict = plan.c + 1e-9 * np.arange(len(plan))
        self.pedestrians = Pedestrians.generate(
            rng, per_100m=cond["pedestrians_per_100m"], corridor_length=cor.length,
            time_at=lambda cc: np.interp(np.asarray(cc) - 8.0, c_strict, plan.timestamp),
            half_width_at=lambda cc: half[cor.piece_at(np.asarray(cc))])
        self._person_light = (self.lighting.ground_lit + self.lighting.ground_shadow) / 2

    def __call__(self, i: int) -> np.ndarray:
        pl, cond = self.plan, self.cond
        pose = Pose(float(pl.c[i]), float(pl.x0[i]), float(pl.h[i]), float(pl.yaw[i]), float(pl.pitch[i]))
        img, depth = self.renderer.render(pose)
        self.pedestrians.draw(img, depth, t=float(pl.timestamp[i]), c=pose.c, x0=pose.x0, h=pose.h, yaw=pose.yaw,
                              pitch=pose.pitch, f=self.renderer.f, light=self._person_light,
                              fog_colour=self.lighting.fog_colour, fog_distance=float(self.lighting.fog_distance))
        rng = frame_rng(self._states[int(i)])  # == np.random.default_rng([seed, traverse_id, i])
        return finish(img, rng, exposure=cond["exposure"], gamma=cond["gamma"], tint=cond["tint"],
                      blur_h=int(pl.blur_h[i]), blur_v=int(pl.blur_v[i]), noise_sigma=cond["noise_sigma"],
                      jpeg_quality=cond["jpeg_quality"])


def stream_seed(seed: int, part: str, *, sealed: bool = False) -> int:
    """The seed of one part of the route (``"world"``, ``"database"`` or ``"query"``).

    Unsealed: ``seed`` itself (the streams ``[seed, 0]``, ``[seed, 1]``, ``[seed, 2]``). numpy's seeding
    (``SeedSequence``) is a mixing function, not a one-way one, so anything drawn from a stream tells a
    determined reader its seed; sealed routes therefore give each part the 256-bit
    ``SHA-256("placebench.synthetic.sealed|<seed>|<part>")``: recovering the database's key reveals neither the
    seed nor the query's key.
    """
    if not sealed:
        return int(seed)
    digest = hashlib.sha256(f"placebench.synthetic.sealed|{int(seed)}|{part}".encode()).digest()
    return int.from_bytes(digest, "little")


def recipe_fingerprint(params: dict[str, Any], seed: int, *, sealed: bool = False,
                       generator: str = GENERATOR_VERSION) -> str:
    """The SHA-256 (hex) of what a synthetic route is made from: generator version, seed and parameters.

    ``params`` is the resolved parameter set (:func:`~placebench.synthetic.presets.resolve`, or a route's
    ``info["params"]``). Only the generator version string, the integer seed and the parameters' JSON
    (sorted keys; floats written by ``repr``, which is exact) enter it, so it is the same on every machine
    and numpy build. It heads the fingerprint source of both traverses. :meth:`EpisodeData.fingerprint`
    digests more (the positions, which come out of trigonometry, and the ground truth), which may differ in
    the last bit between CPUs: pin this one (``placebench.testing.route_fingerprint``) in tests.
    """
    params_json = json.dumps(_json_ready(params), sort_keys=True)
    mode = "|sealed" if sealed else ""  # unsealed fingerprints are unchanged
    return hashlib.sha256(f"{generator}|seed={int(seed)}{mode}|{params_json}".encode()).hexdigest()


def synthetic_world(params: dict[str, Any], seed: int) -> World:
    """The world of a resolved parameter set (deterministic from ``seed``)."""
    p = params
    db_end = p["database"]["start_offset"] + (p["num_frames"] - 1) * p["spacing"]
    length = db_end + p["draw_distance"] + p["segment_length"][1] + 1.0
    lo = max(p["database"]["start_offset"], p["query"]["start_offset"])
    return World(np.random.default_rng([int(seed), 0]), route_length=length, scene_classes=p["scene_classes"],
                 segment_length=p["segment_length"], alias_prob=p["alias_prob"],
                 class_persistence=p["class_persistence"], max_turn_deg=p["max_turn_deg"],
                 max_heading_deg=p["max_heading_deg"], detours=p["detours"], detour_length=p["detour_length"],
                 detour_min_gap=p["detour_min_gap"], covered=(lo, db_end))


def _traverse(world: World, plan: TraversePlan, p: dict[str, Any], which: str, seed: int, fp: str,
              name: str) -> Traverse:
    source = FrameSource(world, plan, p, p[which], seed, TRAVERSE_IDS[which])
    meta = {"east": plan.position[:, 0], "north": plan.position[:, 1], "timestamp": plan.timestamp,
            "scenes": plan.scenes, "route_s": plan.route_s, "detour": plan.detour, "speed_ratio": plan.ratio}
    trav = Traverse.from_function(len(plan), source, fingerprint_source=f"{fp}|{which}", name=f"{name}/{which}",
                                  image_size=p["image_size"], **meta)
    trav.frame_source = source  # type: ignore[attr-defined]  # the renderer, for tools (previews, benchmarks)
    return trav


def _json_ready(value: Any) -> Any:
    if isinstance(value, dict):
        return {k: _json_ready(v) for k, v in value.items()}
    if isinstance(value, (tuple, list)):
        return [_json_ready(v) for v in value]
    return value


def synthetic(preset: str = "hard", seed: int = 0, num_frames: int | None = None,
              image_size: tuple[int, int] | None = None, *, sealed: bool = False, **overrides: Any) -> EpisodeData:
    """The synthetic route: a database and a query traverse of a procedural world, with ground truth.

    Args:
        preset: ``"easy"``, ``"hard"`` or ``"assistive"`` (see :data:`placebench.synthetic.presets.PRESETS`).
        seed: decides the world and both traverses (same seed -> byte-identical frames and ground truth).
        num_frames: database frames (the query's count follows from its speed profile and detours).
        image_size: ``(H, W)`` of the rendered frames.
        sealed: seed the world, the database and the query from separate SHA-256 keys of ``seed``
            (:func:`stream_seed`): a different route than the unsealed one of the same seed, whose database
            leads to nothing of the query. The environment's ``sealed=True`` draws ``seed`` from OS entropy.
        **overrides: any parameter of :func:`placebench.synthetic.presets.resolve` (``alias_prob=0.5``,
            ``query={"season": "winter"}``, ``query__noise_sigma=0``). Unknown names raise
            :class:`~placebench.errors.UnknownNameError` listing the valid ones.

    Returns:
        EpisodeData named ``synthetic-<preset>``: ``sequential=True``, ``frame_aligned=False``, metric ground
        truth (``radius``, soft ``soft_radius``; detour frames have none), ``tolerance`` in frames, the scene
        vocabulary, and ``info`` with the full parameter set. Traverse metadata: ``east``, ``north``,
        ``timestamp``, ``scenes`` (classes within ``blend_distance`` ahead), ``route_s`` (main-route metres,
        NaN on detours), ``detour`` (-1 or the detour id) and ``speed_ratio``.
    """
    from placebench.errors import SyntheticConfigError

    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise SyntheticConfigError(f"synthetic: seed must be a non-negative integer, got {seed!r}")
    if not isinstance(sealed, (bool, np.bool_)):
        raise SyntheticConfigError(f"synthetic: sealed must be true or false, got {sealed!r}")
    sealed = bool(sealed)
    keys = {part: stream_seed(int(seed), part, sealed=sealed) for part in ("world", "database", "query")}
    if num_frames is not None:
        overrides["num_frames"] = num_frames
    if image_size is not None:
        overrides["image_size"] = image_size
    p = resolve(preset, **overrides)
    world = synthetic_world(p, keys["world"])
    db_end = p["database"]["start_offset"] + (p["num_frames"] - 1) * p["spacing"]
    db_plan = plan_traverse(world, world.corridor(with_detours=False), p, p["database"],
                            np.random.default_rng([keys["database"], TRAVERSE_IDS["database"]]), name="database",
                            end_s=db_end)
    # the database walks at constant speed: exactly num_frames frames
    if len(db_plan) != p["num_frames"]:
        raise AssertionError(f"database plan has {len(db_plan)} frames, expected {p['num_frames']}")
    q_plan = plan_traverse(world, world.corridor(with_detours=True), p, p["query"],
                           np.random.default_rng([keys["query"], TRAVERSE_IDS["query"]]), name="query", end_s=db_end)
    fp = recipe_fingerprint(p, int(seed), sealed=sealed)
    name = f"synthetic-{preset}"
    database = _traverse(world, db_plan, p, "database", keys["database"], fp, name)
    query = _traverse(world, q_plan, p, "query", keys["query"], fp, name)
    ground_truth = _ground_truth(q_plan, db_plan, p)
    info = {
        "generator": GENERATOR_VERSION, "preset": preset, "seed": int(seed), "sealed": sealed,
        "params": _json_ready(p),
        "radius_m": p["radius"], "soft_radius_m": p["soft_radius"],
        "tolerance_frames": round(p["radius"] / p["spacing"]),
        "detour_frames": int(np.sum(q_plan.detour >= 0)),
        "aliased_segments": int(np.sum(world.segments.alias_of >= 0)),
        "segments": pd.DataFrame({"class": [world.class_names[k] for k in world.segments.cls],
                                  "length_m": world.segments.length,
                                  "alias_of": world.segments.alias_of}).to_dict(orient="list"),
    }
    return EpisodeData(query=query, database=database, ground_truth=ground_truth, sequential=True,
                       scene_classes=p["scene_classes"], name=name, frame_aligned=False,
                       tolerance=round(p["radius"] / p["spacing"]), info=info)


def _ground_truth(q: TraversePlan, db: TraversePlan, p: dict[str, Any]) -> GroundTruth:
    """Positives within ``radius`` (soft: ``soft_radius``) of the rendered positions; none on detours."""
    full = GroundTruth.from_radius(q.position, db.position, p["radius"], soft_radius=p["soft_radius"])
    empty = np.zeros(0, dtype=np.int64)
    on_detour = q.detour >= 0
    hard = [empty if on_detour[i] else full.positives(i) for i in range(len(q))]
    soft = [empty if on_detour[i] else full.positives(i, soft=True) for i in range(len(q))]
    return GroundTruth(hard, len(db), soft, rule=f"radius={p['radius']:g}m, soft={p['soft_radius']:g}m, "
                                                 f"detours empty")


def load_manifest(manifest: Any, root: Any = None, *, image_size: tuple[int, int] | None = None,
                  preset: str = "hard", seed: int = 0, num_frames: int = 500) -> EpisodeData:
    """The ``data_manifests/synthetic.json`` loader: ``placebench.datasets.load("synthetic", preset=...)``.

    ``root`` is ignored (nothing is read from disk); ``image_size`` defaults to the preset's.
    """
    return synthetic(preset, seed=seed, num_frames=num_frames, image_size=image_size)


def layout(manifest: Any, root: Any) -> Any:
    """The manifest's ``layout``: a generated dataset has no files, so a copy holds no file groups."""
    from placebench.datasets.layout import Layout

    return Layout()
