"""The synthetic route's world: scene classes, segments, route geometry, detours and corridors.

The route is a chain of *segments* (straight stretches of 20-60 m), each of one scene class that decides
its geometry (corridor widths, wall height, roof) and its painters. The camera walks a *corridor*: the
unrolled sequence of segments one traverse passes through, with corridor coordinate ``c`` in metres. The
database corridor is the main route; a query corridor is the main route with detour segments inserted
(side trips the database never saw).

In the plane the main route is a polyline (east/north metres) that turns at segment boundaries, always
heading within ``max_heading_deg`` of east so it never crosses itself; a detour is an out-and-back side
trip perpendicular to the route at a segment boundary. The renderer ignores turns (a corridor is
straight); positions and ground truth do not.

Perceptual aliasing: with probability ``alias_prob`` a new segment copies an earlier one (class,
geometry, texture seed), so two stretches of the route look alike but are different places.
"""

from __future__ import annotations

import copy
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from placebench.synthetic import textures as tx


@dataclass(frozen=True)
class SceneClass:
    """A scene class (a Places365 category name) and how its segments are built and painted."""

    name: str
    width_left: tuple[float, float]
    width_right: tuple[float, float]
    height: tuple[float, float]
    left: tx.WallPainter
    right: tx.WallPainter
    ground: tx.GroundPainter
    ceiling: tx.GroundPainter | None = None


#: The scene vocabulary (Places365 spelling). Registration is data: add a class by adding an entry.
SCENE_CLASSES: dict[str, SceneClass] = {c.name: c for c in (
    SceneClass("forest_path", (2.5, 4.0), (2.5, 4.0), (9.0, 14.0), tx.tree_wall, tx.tree_wall, tx.path_ground),
    SceneClass("street", (5.0, 8.0), (5.0, 8.0), (10.0, 18.0), tx.facade_wall, tx.facade_wall,
               tx.street_ground),
    SceneClass("plaza", (11.0, 15.0), (11.0, 15.0), (8.0, 16.0), tx.facade_wall, tx.facade_wall,
               tx.tile_ground),
    SceneClass("arcade", (2.5, 3.2), (4.0, 5.0), (4.2, 4.8), tx.arcade_wall, tx.arcade_wall, tx.tile_ground,
               tx.arcade_ceiling),
    SceneClass("lake/natural", (18.0, 30.0), (2.5, 4.0), (8.0, 14.0), tx.shore_wall, tx.tree_wall,
               tx.lake_ground),
    SceneClass("parking_lot", (9.0, 13.0), (9.0, 13.0), (5.0, 8.0), tx.car_wall, tx.car_wall, tx.asphalt_ground),
    SceneClass("park", (3.0, 5.0), (3.0, 5.0), (7.0, 11.0), tx.hedge_wall, tx.hedge_wall, tx.path_ground),
    SceneClass("alley", (1.6, 2.2), (1.6, 2.2), (9.0, 14.0), tx.brick_wall, tx.brick_wall, tx.cobble_ground),
)}


@dataclass
class Segments:
    """Per-segment arrays (one entry per segment, main route first, then detour segments)."""

    length: np.ndarray
    cls: np.ndarray
    tex_seed: np.ndarray
    width_left: np.ndarray
    width_right: np.ndarray
    height: np.ndarray
    roof: np.ndarray
    alias_of: np.ndarray
    class_names: tuple[str, ...]

    def __len__(self) -> int:
        return int(self.length.size)

    def geometry(self, k: int) -> tx.Geometry:
        return tx.Geometry(float(self.length[k]), float(self.width_left[k]), float(self.width_right[k]),
                           float(self.height[k]), bool(self.roof[k]))

    def scene(self, k: int) -> SceneClass:
        return SCENE_CLASSES[self.class_names[int(self.cls[k])]]


@dataclass
class Corridor:
    """The segments one traverse walks through, in order, laid end to end on the corridor axis ``c``."""

    ids: np.ndarray
    starts: np.ndarray
    ends: np.ndarray
    #: per corridor piece: the main-route coordinate at its start, or NaN for a detour piece
    route_start: np.ndarray
    #: per corridor piece: the detour it belongs to (-1 = main route)
    detour: np.ndarray
    extra: dict[str, Any] = field(default_factory=dict)

    @property
    def length(self) -> float:
        return float(self.ends[-1])

    def piece_at(self, c: np.ndarray) -> np.ndarray:
        """Index of the corridor piece containing each corridor coordinate (clipped to the ends)."""
        return np.clip(np.searchsorted(self.starts, c, side="right") - 1, 0, self.ids.size - 1)


def _draw_segment(rng: np.random.Generator, cls: int, names: tuple[str, ...], lengths: tuple[float, float]
                  ) -> tuple[float, int, int, float, float, float, bool]:
    sc = SCENE_CLASSES[names[cls]]
    length = float(np.round(rng.uniform(*lengths) * tx.S_RES) / tx.S_RES)
    seed = int(rng.integers(0, 2 ** 62))
    wl, wr, h = rng.uniform(*sc.width_left), rng.uniform(*sc.width_right), rng.uniform(*sc.height)
    return length, cls, seed, float(wl), float(wr), float(h), sc.ceiling is not None


class World:
    """Segments, the main route's plane geometry, and detours; built once per (parameters, seed).

    Args:
        rng: the world generator (drawn from in a fixed order).
        route_length: metres of main route to build (at least; the last segment may overshoot).
        scene_classes: class names to draw from (each must be in :data:`SCENE_CLASSES`).
        segment_length: ``(lo, hi)`` metres.
        alias_prob: probability that a segment repeats an earlier one's look.
        class_persistence: probability that a segment keeps its predecessor's class (neighbourhoods).
        max_turn_deg, max_heading_deg: turn at each boundary, and the heading limit around east.
        detours: number of detours in the query corridor; detour_length: ``(lo, hi)`` metres each.
        detour_min_gap: metres of main route kept clear before the first, after the last and between detours.
        covered: ``(lo, hi)`` main-route coordinates both traverses walk; detours start inside it.
    """

    def __init__(self, rng: np.random.Generator, *, route_length: float, scene_classes: tuple[str, ...],
                 segment_length: tuple[float, float], alias_prob: float, class_persistence: float,
                 max_turn_deg: float, max_heading_deg: float, detours: int, detour_length: tuple[float, float],
                 detour_min_gap: float, covered: tuple[float, float]) -> None:
        self.class_names = tuple(scene_classes)
        rows: list[tuple[float, int, int, float, float, float, bool]] = []
        alias: list[int] = []
        total = 0.0
        prev_cls = int(rng.integers(len(self.class_names)))
        while total < route_length:
            u_alias, u_keep, cls_draw = rng.random(), rng.random(), int(rng.integers(len(self.class_names)))
            if rows and u_alias < alias_prob and len(rows) >= 3:
                # repeat an earlier segment that is not the immediate predecessor
                src = int(rng.integers(0, len(rows) - 2))
                rows.append(rows[src])
                alias.append(src)
            else:
                cls = prev_cls if (rows and u_keep < class_persistence) else cls_draw
                rows.append(_draw_segment(rng, cls, self.class_names, segment_length))
                alias.append(-1)
            prev_cls = rows[-1][1]
            total += rows[-1][0]
        self.n_main = len(rows)
        # plane geometry of the main route: heading per segment
        turns = np.deg2rad(rng.uniform(-max_turn_deg, max_turn_deg, size=self.n_main))
        heading = np.zeros(self.n_main)
        lim = np.deg2rad(max_heading_deg)
        for k in range(1, self.n_main):
            h = heading[k - 1] + turns[k]
            heading[k] = h if abs(h) <= lim else heading[k - 1] - turns[k]
        self.heading = heading
        lengths = np.asarray([r[0] for r in rows])
        self.main_starts = np.concatenate([[0.0], np.cumsum(lengths)[:-1]])
        steps = np.stack([np.cos(heading), np.sin(heading)], axis=1) * lengths[:, None]
        self.vertices = np.concatenate([np.zeros((1, 2)), np.cumsum(steps, axis=0)])
        # detours: junctions at main boundaries, clear of the ends and of each other
        self.detour_junction: list[int] = []   # main segment index the detour starts before
        self.detour_side: list[float] = []
        detour_ids: list[list[int]] = []
        candidates = [k for k in range(1, self.n_main)
                      if covered[0] + detour_min_gap <= self.main_starts[k] <= covered[1] - detour_min_gap]
        order = rng.permutation(len(candidates)) if candidates else np.zeros(0, dtype=np.int64)
        chosen: list[int] = []
        for j in order:
            if len(chosen) >= detours:
                break
            k = candidates[int(j)]
            if all(abs(self.main_starts[k] - self.main_starts[c]) >= detour_min_gap for c in chosen):
                chosen.append(k)
        for k in sorted(chosen):
            want = rng.uniform(*detour_length)
            ids: list[int] = []
            got = 0.0
            while got < want:
                u_alias, cls_draw = rng.random(), int(rng.integers(len(self.class_names)))
                if u_alias < alias_prob:
                    src = int(rng.integers(0, self.n_main))
                    rows.append(rows[src])
                    alias.append(src)
                else:
                    rows.append(_draw_segment(rng, cls_draw, self.class_names, segment_length))
                    alias.append(-1)
                ids.append(len(rows) - 1)
                got += rows[-1][0]
            detour_ids.append(ids)
            self.detour_junction.append(k)
            self.detour_side.append(float(rng.choice([-1.0, 1.0])))
        self.detour_ids = detour_ids
        cols = list(zip(*rows))
        self.segments = Segments(
            length=np.asarray(cols[0], dtype=np.float64), cls=np.asarray(cols[1], dtype=np.int64),
            tex_seed=np.asarray(cols[2], dtype=np.int64), width_left=np.asarray(cols[3], dtype=np.float64),
            width_right=np.asarray(cols[4], dtype=np.float64), height=np.asarray(cols[5], dtype=np.float64),
            roof=np.asarray(cols[6], dtype=bool), alias_of=np.asarray(alias, dtype=np.int64),
            class_names=self.class_names)

    def without_detours(self) -> World:
        """A copy holding only the main route (its segments, geometry and nothing of the detours): what
        rendering the database needs, and all that a localizer handed the database can reach."""
        out = copy.copy(self)
        seg, n = self.segments, self.n_main
        out.segments = Segments(length=seg.length[:n].copy(), cls=seg.cls[:n].copy(), tex_seed=seg.tex_seed[:n].copy(),
                                width_left=seg.width_left[:n].copy(), width_right=seg.width_right[:n].copy(),
                                height=seg.height[:n].copy(), roof=seg.roof[:n].copy(),
                                alias_of=seg.alias_of[:n].copy(), class_names=seg.class_names)
        out.detour_junction, out.detour_side, out.detour_ids = [], [], []
        return out

    # --- corridors ----------------------------------------------------------------------------------
    def corridor(self, *, with_detours: bool) -> Corridor:
        """The database corridor (main route) or the query corridor (main route with detours inserted)."""
        ids: list[int] = []
        route_start: list[float] = []
        detour: list[int] = []
        junctions = dict(zip(self.detour_junction, range(len(self.detour_ids)))) if with_detours else {}
        for k in range(self.n_main):
            if k in junctions:
                d = junctions[k]
                for sid in self.detour_ids[d]:
                    ids.append(sid)
                    route_start.append(np.nan)
                    detour.append(d)
            ids.append(k)
            route_start.append(float(self.main_starts[k]))
            detour.append(-1)
        arr = np.asarray(ids, dtype=np.int64)
        lengths = self.segments.length[arr]
        ends = np.cumsum(lengths)
        return Corridor(ids=arr, starts=ends - lengths, ends=ends, route_start=np.asarray(route_start),
                        detour=np.asarray(detour, dtype=np.int64))

    # --- plane geometry -----------------------------------------------------------------------------
    def route_position(self, s: np.ndarray) -> np.ndarray:
        """``[N, 2]`` east/north metres of main-route coordinates ``s`` (clipped to the built route)."""
        s = np.asarray(s, dtype=np.float64)
        k = np.clip(np.searchsorted(self.main_starts, s, side="right") - 1, 0, self.n_main - 1)
        d = s - self.main_starts[k]
        return self.vertices[k] + d[:, None] * np.stack([np.cos(self.heading[k]), np.sin(self.heading[k])], 1)

    def corridor_position(self, corridor: Corridor, c: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Plane positions ``[N, 2]``, main-route coordinate (NaN on detours) and detour id (-1) of ``c``."""
        c = np.asarray(c, dtype=np.float64)
        p = corridor.piece_at(c)
        det = corridor.detour[p]
        s_main = corridor.route_start[p] + (c - corridor.starts[p])
        pos = np.zeros((c.size, 2))
        on_main = det < 0
        pos[on_main] = self.route_position(s_main[on_main])
        for d in np.unique(det[~on_main]):
            m = det == d
            pieces = np.flatnonzero(corridor.detour == d)
            c0, c1 = corridor.starts[pieces[0]], corridor.ends[pieces[-1]]
            u = c[m] - c0
            out = np.minimum(u, (c1 - c0) - u)  # out along the side street, then back
            k = self.detour_junction[int(d)]
            j = self.vertices[k]
            h = self.heading[k] + self.detour_side[int(d)] * np.pi / 2
            pos[m] = j + out[:, None] * np.array([np.cos(h), np.sin(h)])
        return pos, np.where(on_main, s_main, np.nan), det

    def scene_names_between(self, corridor: Corridor, c0: np.ndarray, c1: np.ndarray) -> list[frozenset[str]]:
        """The scene classes of all corridor pieces overlapping ``[c0, c1]`` per frame (blend labels)."""
        p0, p1 = corridor.piece_at(c0), corridor.piece_at(c1)
        names = self.class_names
        cls = self.segments.cls[corridor.ids]
        cache: dict[tuple[int, int], frozenset[str]] = {}
        out = []
        for a, b in zip(p0.tolist(), p1.tolist()):
            key = (a, b)
            if key not in cache:
                cache[key] = frozenset(names[int(x)] for x in cls[a:b + 1])
            out.append(cache[key])
        return out
