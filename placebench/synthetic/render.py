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
BIG = F32(1e6)  # 'no hit' ray parameter (finite, so no inf/NaN arithmetic)
SHADOW_HEIGHT = 0.6  # fraction of a wall's height that casts shadow (crowns and roofs are ragged)


@dataclass
class Pose:
    """The camera pose of one frame (see the module docstring for conventions)."""

    c: float
    x0: float
    h: float
    yaw: float
    pitch: float


class _Strip:
    """Textures of a window of consecutive corridor pieces, concatenated along the route axis.

    Flat float32 texel tables, each holding the sharp level followed by the blurred (far) level:
    ``walls`` ``[2 * WALL_ROWS * 2n, 4]`` (left walls then right walls per row), ``ground`` and ``ceiling``
    ``[2 * GROUND_ROWS * n, 3]``; ``*_far`` is the index offset of the blurred level.
    """

    def __init__(self, pieces: np.ndarray, textures: list[tx.SegmentTextures]) -> None:
        self.pieces = pieces
        self.n_s = np.asarray([t.n_s for t in textures], dtype=np.int64)
        self.offset = np.concatenate([[0], np.cumsum(self.n_s)[:-1]]).astype(np.int64)
        n = int(self.n_s.sum())
        self.n = n
        walls = np.concatenate([np.concatenate([t.left for t in textures], axis=1),
                                np.concatenate([t.right for t in textures], axis=1)], axis=1)
        ground = np.concatenate([t.ground for t in textures], axis=1)
        far_w = np.concatenate([np.concatenate([t.left_far for t in textures], axis=1),
                                np.concatenate([t.right_far for t in textures], axis=1)], axis=1)
        far_g = np.concatenate([t.ground_far for t in textures], axis=1)
        self.walls = np.concatenate([walls.reshape(-1, 4), far_w.reshape(-1, 4)])
        self.walls_far = walls.shape[0] * walls.shape[1]
        self.ground = np.concatenate([ground.reshape(-1, 3), far_g.reshape(-1, 3)])
        self.ground_far = ground.shape[0] * ground.shape[1]
        self._light_cols: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None
        self.has_roof = any(t.ceiling is not None for t in textures)
        self.ceiling = None
        if any(t.ceiling is not None for t in textures):
            self.ceiling = np.concatenate([t.ceiling if t.ceiling is not None else np.zeros_like(t.ground)
                                           for t in textures], axis=1).reshape(-1, 3)


    def lighting_columns(self, wl: np.ndarray, wr: np.ndarray, hh: np.ndarray, roof: np.ndarray,
                         lt: Lighting) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Per strip column: lateral shadow thresholds (right, left) and ``2 * roofed`` (cached)."""
        if self._light_cols is None:
            reps = self.n_s
            thr_r = np.repeat((wr - SHADOW_HEIGHT * hh * float(lt.shadow_right)).astype(F32), reps)
            thr_l = np.repeat((-wl + SHADOW_HEIGHT * hh * float(lt.shadow_left)).astype(F32), reps)
            self._light_cols = (thr_r, thr_l, np.repeat(2 * roof.astype(np.int64), reps))
        return self._light_cols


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
        lt = lighting
        # ground light by code: 0 = sun, 1 = shadow, 2/3 = under a roof
        self._ground_light = np.stack([lt.ground_lit, lt.ground_shadow, lt.ceiling_light, lt.ceiling_light])
        self._cols = np.arange(self.W)
        # the sky is at infinity: render it once on a canvas with margins, then slice it per frame by the
        # frame's yaw and pitch (a yaw of psi shifts it by f * tan(psi) columns, a pitch by f * tan(pitch) rows)
        self._sky_mw = int(np.ceil(self.f * np.tan(np.deg2rad(30.0))))
        self._sky_mh = int(np.ceil(self.f * np.tan(np.deg2rad(15.0))))
        cu = (np.arange(self.W + 2 * self._sky_mw) - (self.W - 1) / 2 - self._sky_mw) / self.f
        cv = ((self.H - 1) / 2 + self._sky_mh - np.arange(self.H + 2 * self._sky_mh)) / self.f
        sky = lighting.sky(cu, cv, np.ones_like(cu))
        tan_el = np.maximum(cv, 0)[:, None] / np.sqrt(cu * cu + 1)[None, :]
        haze = np.exp(-tan_el / 0.12).astype(F32)[..., None]          # hazy at the horizon, clear above
        self._sky = np.ascontiguousarray(sky * (1 - haze) + lighting.fog_colour * haze, dtype=F32)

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
        t.left_far = uniform_filter1d(t.left, 9, axis=1, mode="nearest")
        t.right_far = uniform_filter1d(t.right, 9, axis=1, mode="nearest")
        t.ground_far = uniform_filter1d(uniform_filter1d(t.ground, 13, axis=1, mode="nearest"), 3, axis=0,
                                        mode="nearest")
        self._cache[seg_id] = t
        while len(self._cache) > self._cache_size:
            self._cache.popitem(last=False)
        return t

    def _strip_for(self, p0: int, p1: int) -> _Strip:
        """A strip covering pieces ``p0..p1`` (built two pieces longer, so it serves the next frames too).

        Frames never depend on how far a strip reaches: only the visible pieces ``p0..p1`` are used.
        """
        s = self._strip
        if s is not None and s.pieces[0] <= p0 and s.pieces[-1] >= p1:
            return s
        pieces = np.arange(p0, min(p1 + 2, self.corridor.ids.size - 1) + 1)
        self._strip = _Strip(pieces, [self.segment_textures(int(self.corridor.ids[p])) for p in pieces])
        return self._strip

    # --- rendering ---------------------------------------------------------------------------------
    def render(self, pose: Pose) -> tuple[np.ndarray, np.ndarray]:
        """RGB float32 ``[H, W, 3]`` in linear 0..1 (before post-processing) and ray depth ``[H, W]``.

        Depth is the ray parameter ``t`` (forward distance in camera units); the sky has depth ``BIG``.
        """
        cor, lt = self.corridor, self.lighting
        c, x0, h = float(pose.c), float(pose.x0), float(pose.h)
        cy, sy = np.cos(pose.yaw), np.sin(pose.yaw)
        dx = self.u * cy + sy
        dz = np.maximum(cy - self.u * sy, 1e-3)
        dy = self.v + np.tan(pose.pitch)
        p0 = int(cor.piece_at(np.asarray([c]))[0])
        p1 = int(cor.piece_at(np.asarray([c + self.draw_distance]))[0])
        strip = self._strip_for(p0, p1)
        k0 = p0 - int(strip.pieces[0])
        offset = strip.offset[k0:k0 + p1 - p0 + 1]
        n_s = strip.n_s[k0:k0 + p1 - p0 + 1]
        ra, rb = cor.starts[p0:p1 + 1] - c, cor.ends[p0:p1 + 1] - c      # piece bounds relative to the camera
        wl, wr = self.p_wl[p0:p1 + 1], self.p_wr[p0:p1 + 1]
        hh, roof = self.p_h[p0:p1 + 1], self.p_roof[p0:p1 + 1]
        n_p = ra.size
        right = dx > 0
        adx = np.maximum(np.abs(dx), 1e-9)

        # --- walls: one hit per column (float64, [n_p, W] only) -----------------------------------
        dist = np.where(right[None, :], wr[:, None] - x0, wl[:, None] + x0)
        t_w = dist / adx[None, :]
        zw = t_w * dz[None, :]
        ok = (zw >= ra[:, None]) & (zw < rb[:, None]) & (dist > 0)
        cand = [np.where(ok, t_w, np.inf)]
        if n_p > 1:                                                                  # step faces
            zb = rb[:-1]
            t_b = zb[:, None] / dz[None, :]
            lat = x0 + t_b * dx[None, :]
            side = np.where(right[None, :], lat, -lat)
            w_next = np.where(right[None, :], wr[1:, None], wl[1:, None])
            w_cur = np.where(right[None, :], wr[:-1, None], wl[:-1, None])
            face = (zb[:, None] > 0) & (side >= w_next) & (side <= w_cur)
            cand.append(np.where(face, t_b, np.inf))
        cand_t = np.concatenate(cand, axis=0)
        best = np.argmin(cand_t, axis=0)
        t_col = cand_t[best, self._cols]
        hit_col = np.isfinite(t_col)
        is_face = best >= n_p
        piece_col = np.where(is_face, best - n_p + 1, best)
        t_safe = np.where(hit_col, t_col, 0.0)
        # a step face is textured by its lateral extent: metres from the narrower segment's wall outwards
        face_u = np.abs(x0 + t_safe * dx) - np.where(right, wr[piece_col], wl[piece_col])
        s_loc = np.where(~hit_col, 0.0, np.where(is_face, face_u, t_safe * dz - ra[piece_col]))
        tcol_idx = offset[piece_col] + np.clip((s_loc * tx.S_RES).astype(np.int64), 0, n_s[piece_col] - 1)
        tcol_idx += np.where(right, strip.n, 0) + np.where(t_col > FAR_M, strip.walls_far, 0)
        t_col = np.where(hit_col, t_col, BIG).astype(F32)
        inv_h = (1.0 / hh[piece_col]).astype(F32)
        side_light = np.where(right[:, None], lt.right_wall[None, :], lt.left_wall[None, :]).astype(F32)
        # fog is exp(-t / haze): per column on walls (one hit per column), per row on the ground
        fog_col = np.exp(t_col * F32(-1.0 / lt.fog_distance))[:, None]
        wall_gain = side_light * fog_col                                  # [W, 3]: colour = texel * gain + add
        wall_add = lt.fog_colour[None, :] * (1 - fog_col)

        img = np.empty((self.H, self.W, 3), dtype=F32)
        depth = np.empty((self.H, self.W), dtype=F32)
        below = dy < 0
        r_split = int(np.argmax(below)) if below.any() else self.H  # first row below the horizon
        geo = (dx.astype(F32), dz.astype(F32), x0, h, t_col, tcol_idx, inv_h, (wall_gain, wall_add), strip, offset,
               n_s, ra, rb, wl, wr, hh, roof)
        if r_split > 0:
            self._upper(img, depth, slice(0, r_split), dy[:r_split].astype(F32), *geo)
        if r_split < self.H:
            self._lower(img, depth, slice(r_split, self.H), dy[r_split:].astype(F32), *geo)
        return img, depth

    @staticmethod
    def _wall_texels(dy: np.ndarray, h: float, t_col: np.ndarray, tcol_idx: np.ndarray, inv_h: np.ndarray,
                     strip: _Strip) -> tuple[np.ndarray, np.ndarray]:
        """Wall texels ``[R, W, 4]`` and the solid-wall mask for a block of rows."""
        hn = (F32(h) + t_col[None, :] * dy[:, None]) * inv_h[None, :]            # 0..1 on the wall
        inside = (hn >= 0) & (hn < 1)
        row = np.clip(hn * F32(tx.WALL_ROWS), 0, tx.WALL_ROWS - 1).astype(np.int64)
        texel = strip.walls[row * (2 * strip.n) + tcol_idx[None, :]]
        return texel, inside & (texel[..., 3] > 0.5)

    def _sky_block(self, dy: np.ndarray, dx: np.ndarray, dz: np.ndarray) -> np.ndarray:
        """Sky colours for the top ``len(dy)`` rows, sliced from the canvas (exact formula past its margins)."""
        yaw = float(np.arctan2(dx[self.W // 2], dz[self.W // 2])) if self.W % 2 else \
            float(np.arctan2((dx[self.W // 2 - 1] + dx[self.W // 2]) / 2, (dz[self.W // 2 - 1] + dz[self.W // 2]) / 2))
        tan_p = float(dy[0] - self.v[0])
        c0 = self._sky_mw + round(self.f * np.tan(yaw))
        r0 = self._sky_mh - round(self.f * tan_p)
        if 0 <= c0 <= 2 * self._sky_mw and 0 <= r0 <= 2 * self._sky_mh:
            return self._sky[r0:r0 + dy.size, c0:c0 + self.W]
        return self.lighting.sky(dx, dy, dz)

    def _upper(self, img, depth, rows, dy, dx, dz, x0, h, t_col, tcol_idx, inv_h, side_light, strip, offset, n_s,
               ra, rb, wl, wr, hh, roof):
        lt = self.lighting
        texel, wall = self._wall_texels(dy, h, t_col, tcol_idx, inv_h, strip)
        d = np.where(wall, t_col[None, :], BIG)
        gain, add = side_light
        out = np.where(wall[..., None], texel[..., :3] * gain[None] + add[None], self._sky_block(dy, dx, dz))
        if roof.any() and strip.ceiling is not None:
            t_roof = np.full(wall.shape, BIG, dtype=F32)
            roof_piece = np.zeros(wall.shape, dtype=np.int64)
            inv_dy = (1.0 / np.maximum(dy, F32(1e-6)))[:, None]
            for j in np.flatnonzero(roof):
                t = F32(hh[j] - h) * inv_dy * np.ones((1, self.W), dtype=F32)
                z = t * dz[None, :]
                ok = (z >= ra[j]) & (z < rb[j]) & (t < t_roof)
                t_roof = np.where(ok, t, t_roof)
                roof_piece = np.where(ok, j, roof_piece)
            ceil = t_roof < d
            if ceil.any():
                t_safe = np.where(ceil, t_roof, 0)
                z = t_safe * dz[None, :]
                xc = x0 + t_safe * dx[None, :]
                col = offset[roof_piece] + np.clip(((z - ra[roof_piece]) * tx.S_RES).astype(np.int64), 0,
                                                   n_s[roof_piece] - 1)
                row = np.clip(((xc + tx.GROUND_HALF_WIDTH) * tx.GROUND_RES).astype(np.int64), 0,
                              tx.GROUND_ROWS - 1)
                tex = strip.ceiling[row * strip.n + col]
                fog = np.exp(t_safe * F32(-1.0 / lt.fog_distance))[..., None]
                out = np.where(ceil[..., None], tex * lt.ceiling_light * fog + lt.fog_colour * (1 - fog), out)
                d = np.where(ceil, t_roof, d)
        img[rows] = out
        depth[rows] = d

    def _lower(self, img, depth, rows, dy, dx, dz, x0, h, t_col, tcol_idx, inv_h, side_light, strip, offset, n_s,
               ra, rb, wl, wr, hh, roof):
        lt = self.lighting
        tg1 = F32(h) / -dy                                                             # [R]
        tg = tg1[:, None]
        texel, wall = self._wall_texels(dy, h, t_col, tcol_idx, inv_h, strip)
        wall &= tg >= t_col[None, :]
        # segment lengths are whole texels, so the strip column follows from the forward distance alone
        # in texels from the first visible piece, offset added as an integer: a float32 sum with the strip
        # offset would round differently for strips that start earlier (frames would depend on render order)
        col = ((tg * dz[None, :]) - F32(ra[0])) * F32(tx.S_RES)
        col = np.clip(col, 0, offset[-1] + n_s[-1] - 1 - offset[0], out=col).astype(np.int64) + int(offset[0])
        xg = F32(x0) + tg * dx[None, :]
        row = (xg + F32(tx.GROUND_HALF_WIDTH)) * F32(tx.GROUND_RES)
        row = np.clip(row, 0, tx.GROUND_ROWS - 1, out=row).astype(np.int64)
        flat = row * strip.n + col
        flat += np.where(tg1 > FAR_M, strip.ground_far, 0)[:, None]
        gtex = strip.ground[flat]
        # light: 0 sun, 1 shadow of the wall on the sun's side, 2/3 under a roof
        q = strip.pieces
        thr_r, thr_l, roof_c = strip.lighting_columns(self.p_wl[q], self.p_wr[q], self.p_h[q], self.p_roof[q], lt)
        # only the walls on the sun's side cast shadows, and only strips with a roof need the roof test
        shade = None
        if lt.shadow_right > 0:
            shade = xg > thr_r[col]
        if lt.shadow_left > 0:
            shade = (xg < thr_l[col]) if shade is None else (shade | (xg < thr_l[col]))
        fog_row = np.exp(tg1 * F32(-1.0 / lt.fog_distance))
        add_row = (lt.fog_colour[None, :] * (1 - fog_row)[:, None])[:, None, :]        # [R, 1, 3]
        if shade is None and not strip.has_roof:
            ground_col = gtex * (self._ground_light[0][None, :] * fog_row[:, None])[:, None, :] + add_row
        else:
            code = np.zeros(col.shape, dtype=np.int64) if shade is None else shade.astype(np.int64)
            if strip.has_roof:
                code += roof_c[col]
            table = self._ground_light[None, :, :] * fog_row[:, None, None]           # [R, 4, 3]
            ground_col = table[np.arange(tg1.size)[:, None], code] * gtex + add_row
        gain, add = side_light
        out = np.where(wall[..., None], texel[..., :3] * gain[None] + add[None], ground_col)
        img[rows] = out
        depth[rows] = np.where(wall, t_col[None, :], tg)
