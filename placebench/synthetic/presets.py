"""Presets of the synthetic route, as data, and the override/validation logic.

A parameter set is a flat dict of route parameters plus two nested dicts, ``database`` and ``query``,
of per-traverse conditions. :func:`resolve` starts from a preset and applies overrides:

- a top-level name (``num_frames=200``, ``alias_prob=0.5``);
- a whole or partial traverse dict (``query={"season": "winter"}``), merged key by key;
- a double-underscore path into a traverse (``query__season="winter"``).

Unknown names raise :class:`~placebench.errors.UnknownNameError` listing the valid ones; values of the
wrong type or out of range raise :class:`~placebench.errors.SyntheticConfigError`.
"""

from __future__ import annotations

import copy
from collections.abc import Mapping
from typing import Any

from placebench.errors import SyntheticConfigError, UnknownNameError
from placebench.synthetic.speed import RATIO_LIMITS
from placebench.synthetic.textures import SEASONS
from placebench.synthetic.world import SCENE_CLASSES

TRAVERSES = ("database", "query")

#: per-traverse conditions (defaults; presets change some of them)
TRAVERSE_DEFAULTS: dict[str, Any] = {
    "time_of_day": 12.0,          # hours; sun elevation and light colour follow
    "sun_azimuth_deg": 60.0,      # sun direction relative to walking direction (90 = from the right)
    "cloudiness": 0.2,            # 0 clear .. 1 overcast
    "haze_distance": 150.0,       # metres (fog)
    "season": "summer",           # one of textures.SEASONS: vegetation colour, snow
    "exposure": 1.0,              # camera gain
    "gamma": 1.0,                 # extra display gamma (textures are already display-referred)
    "tint": (1.0, 1.0, 1.0),      # white-balance cast per channel
    "camera_height": 1.6,         # metres
    "lateral_offset": 0.0,        # metres right of the corridor centre line (clipped to the free width)
    "lateral_sway": 0.05,         # metres, std of the slow side-to-side drift
    "yaw_deg": 0.0,               # constant heading bias (viewpoint change)
    "yaw_jitter_deg": 0.5,        # std of the head/body yaw drift
    "jitter_frames": 6,           # frames over which the yaw drift is smoothed (1 = independent per frame)
    "pitch_deg": 0.0,             # constant camera tilt
    "bob_deg": 0.3,               # gait bobbing amplitude (pitch)
    "speed_min": 1.0,             # speed ratio range relative to the database spacing
    "speed_max": 1.0,
    "hold_frames": (15, 40),      # frames a speed is held
    "ramp_frames": (3, 10),       # frames an acceleration lasts
    "stop_rate": 0.0,             # stops per 100 frames
    "stop_frames": (3, 8),        # frames a stop lasts
    "motion_blur": 0.0,           # blur px (of a 224-px-wide frame, scaled) per (speed ratio + yaw deg/frame)
    "noise_sigma": 1.0,           # Gaussian sensor noise, 0..255 units
    "jpeg_quality": None,         # 1..95, or None for no JPEG
    "pedestrians_per_100m": 0.0,  # moving occluders
    "start_offset": 0.0,          # metres along the route where the traverse starts
}

#: route parameters (defaults; presets change some of them)
ROUTE_DEFAULTS: dict[str, Any] = {
    "num_frames": 500,                    # database frames; the query's count follows from its speed profile
    "image_size": (224, 224),             # (H, W)
    "spacing": 1.5,                       # metres between database frames
    "walk_speed": 1.3,                    # m/s of the database walker (timestamps)
    "radius": 3.0,                        # metres: hard ground truth
    "soft_radius": 6.0,                   # metres: soft ground truth
    "segment_length": (20.0, 50.0),       # metres
    "scene_classes": tuple(SCENE_CLASSES),
    "class_persistence": 0.3,             # chance a segment keeps the previous class
    "alias_prob": 0.0,                    # chance a segment repeats an earlier one's look
    "max_turn_deg": 40.0,
    "max_heading_deg": 70.0,
    "detours": 0,                         # query side trips the database never saw
    "detour_length": (30.0, 60.0),        # metres each
    "detour_min_gap": 40.0,               # metres of route between detours and from the ends
    "fov_deg": 80.0,                      # horizontal field of view
    "draw_distance": 70.0,                # metres rendered ahead
    "blend_distance": 8.0,                # metres ahead whose scene classes join an image's labels
    "cache_segments": 16,                 # segments' textures kept per traverse
    "database": {},
    "query": {},
}

#: the presets: only what differs from the defaults
PRESETS: dict[str, dict[str, Any]] = {
    "easy": {
        # colonnades alias even under identical conditions (periodic columns): left out of the easy route
        "scene_classes": ("forest_path", "street", "plaza", "lake/natural", "parking_lot", "park", "alley"),
        "radius": 6.0, "soft_radius": 12.0,
        "database": {"time_of_day": 11.5, "sun_azimuth_deg": 55.0},
        "query": {"time_of_day": 12.5, "sun_azimuth_deg": 55.0, "lateral_offset": 0.1, "speed_min": 0.8,
                  "speed_max": 1.25, "exposure": 0.97, "noise_sigma": 2.0},
    },
    "hard": {
        "alias_prob": 0.15, "detours": 2, "class_persistence": 0.0,
        "database": {"time_of_day": 12.5, "sun_azimuth_deg": 70.0, "season": "summer", "cloudiness": 0.1},
        "query": {"time_of_day": 14.0, "sun_azimuth_deg": 60.0, "season": "summer", "cloudiness": 0.35,
                  "haze_distance": 130.0, "tint": (1.03, 1.0, 0.95), "exposure": 0.95, "lateral_offset": 0.3,
                  "lateral_sway": 0.15, "yaw_jitter_deg": 5.5, "jitter_frames": 1, "bob_deg": 1.5,
                  "speed_min": 0.5, "speed_max": 2.0, "stop_rate": 0.3, "motion_blur": 1.5, "noise_sigma": 5.0,
                  "jpeg_quality": 40, "pedestrians_per_100m": 6.0},
    },
    "assistive": {
        # West Lake: a winter database (bare trees, dormant grass, overcast, no lying snow as in Hangzhou; the
        # snowy "winter" palette is an override away) vs a sunny summer query, frames 3 s apart, and a wearable
        # camera worn differently on the two walks: 2 m apart across the path, 18 deg of heading, 30 cm of
        # height and 8 deg of pitch between them
        "spacing": 3.6, "radius": 5.0, "soft_radius": 10.0, "walk_speed": 1.2, "alias_prob": 0.25, "detours": 2,
        "fov_deg": 90.0, "class_persistence": 0.5,
        "database": {"time_of_day": 14.0, "season": "mild_winter", "cloudiness": 0.6, "sun_azimuth_deg": -40.0,
                     "camera_height": 1.55, "lateral_offset": -0.5, "yaw_deg": 6.0, "pitch_deg": -3.0,
                     "yaw_jitter_deg": 2.0, "bob_deg": 1.0, "pedestrians_per_100m": 4.0, "noise_sigma": 3.0,
                     "jpeg_quality": 60},
        "query": {"time_of_day": 10.0, "season": "summer", "cloudiness": 0.1, "sun_azimuth_deg": 70.0,
                  "camera_height": 1.25, "lateral_offset": 1.5, "yaw_deg": -12.0, "pitch_deg": 5.0,
                  "yaw_jitter_deg": 3.0, "bob_deg": 1.5, "speed_min": 0.5, "speed_max": 2.0, "stop_rate": 0.3,
                  "motion_blur": 2.0, "noise_sigma": 5.0, "jpeg_quality": 50, "pedestrians_per_100m": 12.0},
    },
}


def _number(name: str, value: Any, *, lo: float | None = None, hi: float | None = None,
            integer: bool = False) -> float | int:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or (integer and value != int(value)):
        raise SyntheticConfigError(f"synthetic parameter {name!r} must be {'an integer' if integer else 'a number'}, "
                                   f"got {value!r}")
    if (lo is not None and value < lo) or (hi is not None and value > hi):
        raise SyntheticConfigError(f"synthetic parameter {name!r} must lie in [{lo}, {hi}], got {value!r}")
    return int(value) if integer else float(value)


def _pair(name: str, value: Any, *, lo: float = 0.0, integer: bool = False) -> tuple:
    if not isinstance(value, (tuple, list)) or len(value) != 2:
        raise SyntheticConfigError(f"synthetic parameter {name!r} must be a (lo, hi) pair, got {value!r}")
    a, b = (_number(name, v, lo=lo, integer=integer) for v in value)
    if a > b:
        raise SyntheticConfigError(f"synthetic parameter {name!r} must have lo <= hi, got {value!r}")
    return (a, b)


def _check_traverse(which: str, p: dict[str, Any]) -> None:
    n = lambda key, **kw: _number(f"{which}.{key}", p[key], **kw)  # noqa: E731
    p["time_of_day"] = n("time_of_day", lo=5.0, hi=20.0)
    p["sun_azimuth_deg"] = n("sun_azimuth_deg", lo=-180.0, hi=180.0)
    p["cloudiness"] = n("cloudiness", lo=0.0, hi=1.0)
    p["haze_distance"] = n("haze_distance", lo=1.0)
    if p["season"] not in SEASONS:
        raise UnknownNameError("season", str(p["season"]), list(SEASONS))
    p["exposure"] = n("exposure", lo=0.05, hi=10.0)
    p["gamma"] = n("gamma", lo=0.5, hi=4.0)
    tint = p["tint"]
    if not isinstance(tint, (tuple, list)) or len(tint) != 3:
        raise SyntheticConfigError(f"synthetic parameter '{which}.tint' must be an (r, g, b) triple, got {tint!r}")
    p["tint"] = tuple(_number(f"{which}.tint", v, lo=0.0, hi=4.0) for v in tint)
    p["camera_height"] = n("camera_height", lo=0.3, hi=3.5)
    p["lateral_offset"] = n("lateral_offset", lo=-3.0, hi=3.0)
    p["lateral_sway"] = n("lateral_sway", lo=0.0, hi=1.0)
    p["yaw_deg"] = n("yaw_deg", lo=-20.0, hi=20.0)
    p["yaw_jitter_deg"] = n("yaw_jitter_deg", lo=0.0, hi=10.0)
    p["jitter_frames"] = n("jitter_frames", lo=1, hi=1000, integer=True)
    p["pitch_deg"] = n("pitch_deg", lo=-20.0, hi=20.0)
    p["bob_deg"] = n("bob_deg", lo=0.0, hi=5.0)
    p["speed_min"] = n("speed_min", lo=RATIO_LIMITS[0], hi=RATIO_LIMITS[1])
    p["speed_max"] = n("speed_max", lo=RATIO_LIMITS[0], hi=RATIO_LIMITS[1])
    if p["speed_min"] > p["speed_max"]:
        raise SyntheticConfigError(f"synthetic parameter '{which}.speed_min' ({p['speed_min']}) exceeds "
                                   f"'{which}.speed_max' ({p['speed_max']})")
    p["hold_frames"] = _pair(f"{which}.hold_frames", p["hold_frames"], lo=1, integer=True)
    p["ramp_frames"] = _pair(f"{which}.ramp_frames", p["ramp_frames"], integer=True)
    p["stop_rate"] = n("stop_rate", lo=0.0, hi=20.0)
    p["stop_frames"] = _pair(f"{which}.stop_frames", p["stop_frames"], integer=True)
    p["motion_blur"] = n("motion_blur", lo=0.0, hi=20.0)
    p["noise_sigma"] = n("noise_sigma", lo=0.0, hi=100.0)
    if p["jpeg_quality"] is not None:
        p["jpeg_quality"] = n("jpeg_quality", lo=1, hi=95, integer=True)
    p["pedestrians_per_100m"] = n("pedestrians_per_100m", lo=0.0, hi=100.0)
    p["start_offset"] = n("start_offset", lo=0.0)


def _check_route(p: dict[str, Any]) -> None:
    p["num_frames"] = _number("num_frames", p["num_frames"], lo=1, integer=True)
    size = p["image_size"]
    if not isinstance(size, (tuple, list)) or len(size) != 2:
        raise SyntheticConfigError(f"synthetic parameter 'image_size' must be (H, W), got {size!r}")
    p["image_size"] = tuple(_number("image_size", v, lo=8, hi=4096, integer=True) for v in size)
    for key, lo in (("spacing", 0.05), ("walk_speed", 0.05), ("radius", 0.01), ("soft_radius", 0.01),
                    ("detour_min_gap", 0.0), ("draw_distance", 5.0), ("blend_distance", 0.0)):
        p[key] = _number(key, p[key], lo=lo)
    if p["soft_radius"] < p["radius"]:
        raise SyntheticConfigError(f"synthetic parameter 'soft_radius' ({p['soft_radius']}) must be >= 'radius' "
                                   f"({p['radius']})")
    p["segment_length"] = _pair("segment_length", p["segment_length"], lo=2.0)
    p["detour_length"] = _pair("detour_length", p["detour_length"], lo=2.0)
    classes = p["scene_classes"]
    if isinstance(classes, str) or not classes:
        raise SyntheticConfigError(f"synthetic parameter 'scene_classes' must be a non-empty list of names, "
                                   f"got {classes!r}")
    for c in classes:
        if c not in SCENE_CLASSES:
            raise UnknownNameError("scene class", str(c), list(SCENE_CLASSES))
    p["scene_classes"] = tuple(classes)
    for key in ("class_persistence", "alias_prob"):
        p[key] = _number(key, p[key], lo=0.0, hi=1.0)
    p["max_turn_deg"] = _number("max_turn_deg", p["max_turn_deg"], lo=0.0, hi=90.0)
    p["max_heading_deg"] = _number("max_heading_deg", p["max_heading_deg"], lo=0.0, hi=80.0)
    p["detours"] = _number("detours", p["detours"], lo=0, integer=True)
    p["fov_deg"] = _number("fov_deg", p["fov_deg"], lo=20.0, hi=120.0)
    p["cache_segments"] = _number("cache_segments", p["cache_segments"], lo=4, integer=True)
    for which in TRAVERSES:
        _check_traverse(which, p[which])
        if abs(p[which]["yaw_deg"]) + 3 * p[which]["yaw_jitter_deg"] + p["fov_deg"] / 2 >= 85:
            raise SyntheticConfigError(f"'{which}.yaw_deg' + 3 x yaw_jitter_deg + fov_deg / 2 must stay below 85 "
                                       f"degrees (the camera must look along the route)")


def _merge_traverse(which: str, base: dict[str, Any], update: Any) -> None:
    if not isinstance(update, Mapping):
        raise SyntheticConfigError(f"synthetic parameter {which!r} must be a dict of traverse conditions, "
                                   f"got {type(update).__name__}")
    for key, value in update.items():
        if key not in TRAVERSE_DEFAULTS:
            raise UnknownNameError(f"{which} condition", str(key), list(TRAVERSE_DEFAULTS))
        base[key] = value


def resolve(preset: str = "hard", **overrides: Any) -> dict[str, Any]:
    """The full, validated parameter set of ``preset`` with ``overrides`` applied (a fresh dict)."""
    if preset not in PRESETS:
        raise UnknownNameError("synthetic preset", str(preset), list(PRESETS))
    params = copy.deepcopy(ROUTE_DEFAULTS)
    for which in TRAVERSES:
        params[which] = dict(TRAVERSE_DEFAULTS)
    for layer in (PRESETS[preset], overrides):
        for key, value in layer.items():
            if "__" in key:
                which, sub = key.split("__", 1)
                if which not in TRAVERSES:
                    raise UnknownNameError("synthetic parameter", key, valid_names())
                _merge_traverse(which, params[which], {sub: value})
            elif key in TRAVERSES:
                _merge_traverse(key, params[key], value)
            elif key in ROUTE_DEFAULTS:
                params[key] = copy.deepcopy(value)
            else:
                raise UnknownNameError("synthetic parameter", key, valid_names())
    _check_route(params)
    return params


def valid_names() -> list[str]:
    """Every name :func:`resolve` accepts as an override."""
    names = [k for k in ROUTE_DEFAULTS if k not in TRAVERSES]
    names += [f"{w}__{k}" for w in TRAVERSES for k in TRAVERSE_DEFAULTS]
    return [*names, *TRAVERSES]
