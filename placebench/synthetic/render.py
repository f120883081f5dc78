"""A vectorised perspective renderer for the synthetic route's corridors.

The camera stands at corridor coordinate ``c`` (metres along the corridor), lateral offset ``x0`` (metres,
positive = right), height ``h`` above the ground, with yaw (positive = right) and pitch (positive = up). A
pinhole ray through column ``u`` and row ``v`` has direction ``(dx_u, dy_v, dz_u)`` (right, up, forward),
so the geometry is separable:

- the ground (height 0) is hit at ray parameter ``t = h / -dy_v`` (rows below the horizon);
- a side wall at lateral distance ``W`` is hit at ``t = (W -/+ x0) / |dx_u|`` (one value per column: the
  first wall of the visible segments, or the step face where a narrower segment begins);
- a roof (arcades) at height ``H`` is hit at ``t = (H - h) / dy_v``.

Per frame the work is a handful of ``[H, W]`` array operations and texture gathers; no per-pixel Python.
Textures come from :mod:`~placebench.synthetic.textures` and are cached per segment (an LRU of
``cache_segments``), so memory does not grow with the route length. Distant texels are read from a
box-filtered copy of the textures (a two-level mip map) so the far field does not shimmer.
"""

from __future__ import annotations

from collections import OrderedDict
from dataclasses import dataclass

import numpy as np
from scipy.ndimage import uniform_filter1d

from placebench.synthetic import textures as tx
from placebench.synthetic.conditions import Lighting
from placebench.synthetic.world import Corridor, World

F32 = np.float32
FAR_M = 12.0  # beyond this ray distance, texels come from the blurred mip level


@dataclass
class Pose:
    """The camera pose of one frame (see the module docstring for conventions)."""

    c: float
    x0: float
    h: float
    yaw: float
    pitch: float


class _Strip:
    """Textures of a window of consecutive corridor pieces, concatenated along the route axis."""

    def __init__(self, pieces: np.ndarray, textures: list[tx.SegmentTextures]) -> None:
        self.pieces = pieces
        self.n_s = np.asarray([t.n_s for t in textures], dtype=np.int64)
        self.offset = np.concatenate([[0], np.cumsum(self.n_s)[:-1]]).astype(np.int64)
        n = int(self.n_s.sum())
        self.n = n
        walls = np.concatenate([np.concatenate([t.left for t in textures], axis=1),
                                np.concatenate([t.right for t in textures], axis=1)], axis=1)
        ground = np.concatenate([t.ground for t in textures], axis=1)
        ceil = np.concatenate([t.ceiling if t.ceiling is not None else np.zeros_like(t.ground)
                               for t in textures], axis=1)
        self.walls = walls.reshape(-1, 4)
        self.walls_far = uniform_filter1d(walls, 9, axis=1, mode="nearest").reshape(-1, 4)
        self.ground = ground.reshape(-1, 3)
        self.ground_far = uniform_filter1d(uniform_filter1d(ground, 13, axis=1, mode="nearest"), 3, axis=0,
                                           mode="nearest").reshape(-1, 3)
        self.ceiling = ceil.reshape(-1, 3)


class CorridorRenderer:
    """Renders frames of one traverse's corridor under one set of conditions.

    Args:
        world: the world (segments and their scene classes).
        corridor: the corridor the traverse walks.
        image_size: ``(H, W)`` pixels.
        fov_deg: horizontal field of view.
        palette: the season's colours (decides the textures).
        lighting: illumination and sky (see :class:`~placebench.synthetic.conditions.Lighting`).
        draw_distance: metres ahead that are rendered (fog hides the cut).
        cache_segments: how many segments' textures to keep.
    """

    def __init__(self, world: World, corridor: Corridor, *, image_size: tuple[int, int], fov_deg: float,
                 palette: tx.Palette, lighting: Lighting, draw_distance: float, cache_segments: int = 16) -> None:
        self.world, self.corridor = world, corridor
        self.H, self.W = int(image_size[0]), int(image_size[1])
        self.f = (self.W / 2) / np.tan(np.deg2rad(fov_deg) / 2)
        self.u = (np.arange(self.W) - (self.W - 1) / 2) / self.f
        self.v = ((self.H - 1) / 2 - np.arange(self.H)) / self.f
        self.palette, self.lighting = palette, lighting
        self.draw_distance = float(draw_distance)
        self._cache: OrderedDict[int, tx.SegmentTextures] = OrderedDict()
        self._cache_size = max(4, int(cache_segments))
        self._strip: _Strip | None = None
        seg = world.segments
        ids = corridor.ids
        self.p_wl, self.p_wr = seg.width_left[ids], seg.width_right[ids]
        self.p_h, self.p_roof = seg.height[ids], seg.roof[ids]

    # --- textures ----------------------------------------------------------------------------------
    def segment_textures(self, seg_id: int) -> tx.SegmentTextures:
        """The (cached) textures of segment ``seg_id`` under this renderer's season."""
        if seg_id in self._cache:
            self._cache.move_to_end(seg_id)
            return self._cache[seg_id]
        seg = self.world.segments
        sc = seg.scene(seg_id)
        t = tx.paint_segment(int(seg.tex_seed[seg_id]), seg.geometry(seg_id), (sc.left, sc.right), sc.ground,
                             sc.ceiling, self.palette)
        self._cache[seg_id] = t
        while len(self._cache) > self._cache_size:
            self._cache.popitem(last=False)
        return t

    def _strip_for(self, p0: int, p1: int) -> _Strip:
        s = self._strip
        if s is not None and s.pieces[0] == p0 and s.pieces[-1] == p1:
            return s
        pieces = np.arange(p0, p1 + 1)
        self._strip = _Strip(pieces, [self.segment_textures(int(self.corridor.ids[p])) for p in pieces])
        return self._strip

    # --- rendering ---------------------------------------------------------------------------------
    def render(self, pose: Pose) -> tuple[np.ndarray, np.ndarray]:
        """RGB float32 ``[H, W, 3]`` in linear 0..1 (before post-processing) and ray depth ``[H, W]``."""
        cor, lt = self.corridor, self.lighting
        c, x0, h = float(pose.c), float(pose.x0), float(pose.h)
        cy, sy = np.cos(pose.yaw), np.sin(pose.yaw)
        dx = self.u * cy + sy
        dz = np.maximum(cy - self.u * sy, 1e-3)
        dy = self.v + np.tan(pose.pitch)
        p0 = int(cor.piece_at(np.asarray([c]))[0])
        p1 = int(cor.piece_at(np.asarray([c + self.draw_distance]))[0])
        strip = self._strip_for(p0, p1)
        a, b = cor.starts[p0:p1 + 1], cor.ends[p0:p1 + 1]
        wl, wr = self.p_wl[p0:p1 + 1], self.p_wr[p0:p1 + 1]
        hh, roof = self.p_h[p0:p1 + 1], self.p_roof[p0:p1 + 1]
        n_p = a.size
        right = dx > 0
        adx = np.maximum(np.abs(dx), 1e-9)

        # --- walls: one hit per column -----------------------------------------------------------
        dist = np.where(right[None, :], wr[:, None] - x0, wl[:, None] + x0)            # [n_p, W]
        t_w = dist / adx[None, :]
        cz = c + t_w * dz[None, :]
        ok = (cz >= a[:, None]) & (cz < b[:, None]) & (dist > 0)
        cand = [np.where(ok, t_w, np.inf)]
        if n_p > 1:                                                                  # step faces
            zb = b[:-1] - c
            t_b = zb[:, None] / dz[None, :]
            lat = x0 + t_b * dx[None, :]
            side = np.where(right[None, :], lat, -lat)
            w_next = np.where(right[None, :], wr[1:, None], wl[1:, None])
            w_cur = np.where(right[None, :], wr[:-1, None], wl[:-1, None])
            face = (zb[:, None] > 0) & (side >= w_next) & (side <= w_cur)
            cand.append(np.where(face, t_b, np.inf))
        cand_t = np.concatenate(cand, axis=0)
        best = np.argmin(cand_t, axis=0)
        t_col = cand_t[best, np.arange(self.W)]
        is_face = best >= n_p
        piece_col = np.where(is_face, best - n_p + 1, best)
        s_loc = np.where(is_face, 0.0, c + t_col * dz - a[piece_col])
        s_loc = np.where(np.isfinite(s_loc), s_loc, 0.0)
        tcol_idx = strip.offset[piece_col] + np.clip((s_loc * tx.S_RES).astype(np.int64), 0,
                                                      strip.n_s[piece_col] - 1)
        tcol_idx = tcol_idx + np.where(right, strip.n, 0)

        # --- per-pixel classification -----------------------------------------------------------
        img = np.empty((self.H, self.W, 3), dtype=F32)
        depth = np.full((self.H, self.W), np.inf, dtype=F32)
        below = dy < 0
        r_split = int(np.argmax(below)) if below.any() else self.H  # first row below the horizon
        # upper part: ceiling, wall, sky
        if r_split > 0:
            self._upper(img, depth, slice(0, r_split), dy[:r_split], dx, dz, c, x0, h, t_col, piece_col, tcol_idx,
                        strip, a, b, hh, roof)
        if r_split < self.H:
            self._lower(img, depth, slice(r_split, self.H), dy[r_split:], dx, dz, c, x0, h, t_col, piece_col,
                        tcol_idx, strip, a, b, wl, wr, hh, roof)
        # fog
        fog = np.exp(-np.minimum(depth, 1e4) / F32(lt.fog_distance))[..., None]
        img = img * fog + lt.fog_colour.reshape(1, 1, 3) * (1 - fog)
        return img, depth

    def _wall_pixels(self, rows_dy: np.ndarray, h: float, t_col: np.ndarray, piece_col: np.ndarray,
                     tcol_idx: np.ndarray, strip: _Strip, hh: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Wall colour, alpha and hit mask for a block of rows."""
        with np.errstate(invalid="ignore"):
            y = h + t_col[None, :] * rows_dy[:, None]
        hn = y / hh[piece_col][None, :]
        hit = np.isfinite(t_col)[None, :] & (hn >= 0) & (hn < 1)
        row = np.clip(np.nan_to_num(hn * tx.WALL_ROWS, nan=0.0), 0, tx.WALL_ROWS - 1).astype(np.int64)
        flat = row * (2 * strip.n) + tcol_idx[None, :]
        far = (t_col > FAR_M)[None, :]
        texel = np.where(far[..., None], strip.walls_far[flat], strip.walls[flat])
        hit &= texel[..., 3] > 0.5
        return texel[..., :3], texel[..., 3], hit

    def _upper(self, img, depth, rows, dy, dx, dz, c, x0, h, t_col, piece_col, tcol_idx, strip, a, b, hh, roof):
        lt = self.lighting
        colour, _, wall = self._wall_pixels(dy, h, t_col, piece_col, tcol_idx, strip, hh)
        side_light = np.where((dx > 0)[:, None], lt.right_wall[None, :], lt.left_wall[None, :])  # [W, 3]
        out = colour * side_light[None, :, :]
        d = np.where(wall, t_col[None, :], np.inf)
        # roofs of the visible roofed pieces
        t_roof = np.full(wall.shape, np.inf)
        roof_piece = np.zeros(wall.shape, dtype=np.int64)
        dy_pos = np.maximum(dy, 1e-9)[:, None]
        for j in np.flatnonzero(roof):
            t = (hh[j] - h) / dy_pos * np.ones((1, self.W))
            cz = c + t * dz[None, :]
            ok = (cz >= a[j]) & (cz < b[j]) & (t < t_roof)
            t_roof = np.where(ok, t, t_roof)
            roof_piece = np.where(ok, j, roof_piece)
        ceil = np.isfinite(t_roof) & (t_roof < d)
        if ceil.any():
            t_safe = np.where(ceil, t_roof, 0.0)
            cz = c + t_safe * dz[None, :]
            xc = x0 + t_safe * dx[None, :]
            col = strip.offset[roof_piece] + np.clip(((cz - a[roof_piece]) * tx.S_RES).astype(np.int64), 0,
                                                     strip.n_s[roof_piece] - 1)
            row = np.clip(((xc + tx.GROUND_HALF_WIDTH) * tx.GROUND_RES).astype(np.int64), 0, tx.GROUND_ROWS - 1)
            tex = strip.ceiling[np.where(ceil, row * strip.n + col, 0)]
            out = np.where(ceil[..., None], tex * lt.ceiling_light, out)
            d = np.where(ceil, t_roof, d)
        sky = ~(wall | ceil)
        if sky.any():
            out = np.where(sky[..., None], lt.sky(dx, dy, dz), out)
        img[rows] = out
        depth[rows] = d

    def _lower(self, img, depth, rows, dy, dx, dz, c, x0, h, t_col, piece_col, tcol_idx, strip, a, b, wl, wr, hh,
               roof):
        lt = self.lighting
        tg = (h / -dy)[:, None] * np.ones((1, self.W))                                 # [R, W]
        ground = tg < t_col[None, :]
        colour, _, wall = self._wall_pixels(dy, h, t_col, piece_col, tcol_idx, strip, hh)
        wall &= ~ground
        ground = ~wall  # through a gap in a wall below the horizon: the ground beyond
        side_light = np.where((dx > 0)[:, None], lt.right_wall[None, :], lt.left_wall[None, :])
        out = colour * side_light[None, :, :]
        cz = c + tg * dz[None, :]
        xg = x0 + tg * dx[None, :]
        pg = np.clip(np.searchsorted(b, cz, side="right"), 0, a.size - 1)
        col = strip.offset[pg] + np.clip(((cz - a[pg]) * tx.S_RES).astype(np.int64), 0, strip.n_s[pg] - 1)
        row = np.clip(((xg + tx.GROUND_HALF_WIDTH) * tx.GROUND_RES).astype(np.int64), 0, tx.GROUND_ROWS - 1)
        flat = row * strip.n + col
        far = tg > FAR_M
        gtex = np.where(far[..., None], strip.ground_far[flat], strip.ground[flat])
        # lighting: direct sun unless in a wall's shadow or under a roof
        shadow_r = xg > (wr[pg] - hh[pg] * lt.shadow_right)
        shadow_l = xg < (-wl[pg] + hh[pg] * lt.shadow_left)
        lit = ~(shadow_r | shadow_l | roof[pg])
        light = np.where(lit[..., None], lt.ground_lit, lt.ground_shadow)
        light = np.where(roof[pg][..., None], lt.ceiling_light, light)
        out = np.where(ground[..., None], gtex * light, out)
        d = np.where(ground, tg, t_col[None, :])
        img[rows] = out
        depth[rows] = d
