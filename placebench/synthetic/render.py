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


C128 = np.complex128  # a 16-byte item: one RGBA float32 texel, so texel gathers are 1-D ``np.take`` calls


def _rgba(a: np.ndarray) -> np.ndarray:
    """``[..., 3]`` float32 -> ``[..., 4]`` with a zero fourth channel (padding; never displayed)."""
    out = np.zeros((*a.shape[:-1], 4), dtype=F32)
    out[..., :3] = a
    return out


V12 = np.dtype((np.void, 12))  # an RGB float32 pixel as one item: copying RGBA -> RGB is a 1-item-per-pixel loop


def _store_rgb(img: np.ndarray, rows: slice, rgba: np.ndarray) -> None:
    """``img[rows] = rgba[..., :3]`` (``img`` ``[H, W, 3]`` and ``rgba`` ``[R, W, 4]`` float32), copied per pixel."""
    img.view(V12)[rows, :, 0] = rgba[..., :3].view(V12)[..., 0]


def _texels(table: np.ndarray, idx: np.ndarray) -> np.ndarray:
    """Gather RGBA texels ``table[idx]`` (table: 1-D complex128 view of RGBA float32) -> ``[*idx.shape, 4]``."""
    return np.take(table, idx).view(F32).reshape(*idx.shape, 4)


@dataclass
class _Segment:
    """A segment's texels as the strip stores them: RGBA float32, sharp and blurred (far) levels."""

    n_s: int
    walls: np.ndarray             # [2 level, WALL_ROWS, 2 side (left, right), n_s, 4]
    ground: np.ndarray            # [2 level, GROUND_ROWS, n_s, 4]
    ceiling: np.ndarray | None    # [GROUND_ROWS, n_s, 4]


class _Strip:
    """Texels of a run of consecutive corridor pieces, laid side by side along the route axis.

    Buffers with room for ``cap`` texel columns, of which pieces ``first..last`` occupy columns
    ``start[0] ..``; as the camera walks on, pieces behind it are dropped and pieces ahead appended
    (each piece is copied in once, not once per strip), and the buffer is compacted only when full.
    Flat texel indices (complex128 views, one RGBA float32 texel per item):
    ``walls``: ``((level * WALL_ROWS + row) * 2 + side) * cap + col``; ``ground``:
    ``(level * GROUND_ROWS + row) * cap + col``; ``ceiling``: ``row * cap + col``. ``walls_far`` and
    ``ground_far`` are the offsets of the blurred level. Frames depend only on the texels of the visible
    pieces, never on where in the buffer they sit (all index arithmetic is integer).
    """

    def __init__(self, cap: int) -> None:
        self.reset()
        self._alloc(max(int(cap), 1))

    def _alloc(self, cap: int) -> None:
        self.cap = cap
        self._walls = np.zeros((2, tx.WALL_ROWS, 2, cap, 4), dtype=F32)
        self._ground = np.zeros((2, tx.GROUND_ROWS, cap, 4), dtype=F32)
        self._ceiling: np.ndarray | None = None
        self.thr_r = np.zeros(cap, dtype=F32)
        self.thr_l = np.zeros(cap, dtype=F32)
        self.roof_c = np.zeros(cap, dtype=np.int64)
        self.walls_far = tx.WALL_ROWS * 2 * cap
        self.ground_far = tx.GROUND_ROWS * cap
        self.walls = self._walls.reshape(-1, 4).view(C128).reshape(-1)
        self.ground = self._ground.reshape(-1, 4).view(C128).reshape(-1)
        self.ceiling: np.ndarray | None = None

    def _ensure_ceiling(self) -> None:
        if self._ceiling is None:
            self._ceiling = np.zeros((tx.GROUND_ROWS, self.cap, 4), dtype=F32)
            self.ceiling = self._ceiling.reshape(-1, 4).view(C128).reshape(-1)

    def has(self, p0: int, p1: int) -> bool:
        return self.first <= p0 and p1 <= self.last

    def columns(self, p0: int, p1: int) -> tuple[np.ndarray, np.ndarray]:
        """Buffer column of the first texel column, and the texel columns, of pieces ``p0..p1``."""
        k0, k1 = p0 - self.first, p1 - self.first + 1
        return (np.asarray(self.start[k0:k1], dtype=np.int64), np.asarray(self.sizes[k0:k1], dtype=np.int64))

    def reset(self) -> None:
        """Hold no pieces (corridor pieces ``first..last``; each one's buffer column and texel columns)."""
        self.first, self.last = -1, -2
        self.start: list[int] = []
        self.sizes: list[int] = []
        self.end = 0                         # first free buffer column

    def drop_before(self, p0: int) -> None:
        """Forget the pieces before ``p0`` (their columns are reused when the buffer is compacted)."""
        k = min(max(p0 - self.first, 0), len(self.start))
        if k:
            self.start, self.sizes = self.start[k:], self.sizes[k:]
            self.first += k
        if not self.start:
            self.reset()

    def _compact(self, need: int) -> None:
        """Move the held pieces to column 0 (or into a larger buffer) so that ``need`` more columns fit."""
        base = self.start[0] if self.start else self.end
        used = self.end - base
        old = (self._walls, self._ground, self._ceiling, self.thr_r, self.thr_l, self.roof_c)
        if used + need > self.cap:
            had_ceiling = self._ceiling is not None
            self._alloc(max(2 * self.cap, used + need))
            if had_ceiling:
                self._ensure_ceiling()
        new = (self._walls, self._ground, self._ceiling, self.thr_r, self.thr_l, self.roof_c)
        if used and (base or new[0] is not old[0]):
            for src, dst in zip(old, new):
                if src is None or dst is None:
                    continue
                if src.ndim == 1:
                    dst[:used] = src[base:base + used].copy()
                else:                                   # the column axis is the one before the channels
                    dst[..., :used, :] = src[..., base:base + used, :].copy()
        self.start = [s - base for s in self.start]
        self.end = used

    def append(self, piece: int, seg: _Segment, thr_r: float, thr_l: float, roof_c: int) -> None:
        """Append corridor piece ``piece`` (must be ``last + 1``, or the first piece of an empty strip)."""
        if self.start and piece != self.last + 1:
            raise ValueError(f"strip holds pieces {self.first}..{self.last}, cannot append {piece}")
        n = seg.n_s
        if self.end + n > self.cap:
            self._compact(n)
        a, b = self.end, self.end + n
        self._walls[:, :, :, a:b] = seg.walls
        self._ground[:, :, a:b] = seg.ground
        if seg.ceiling is not None:
            self._ensure_ceiling()
        if self._ceiling is not None:
            self._ceiling[:, a:b] = 0 if seg.ceiling is None else seg.ceiling
        self.thr_r[a:b], self.thr_l[a:b], self.roof_c[a:b] = thr_r, thr_l, roof_c
        if not self.start:
            self.first = piece
        self.last = piece
        self.start.append(a)
        self.sizes.append(n)
        self.end = b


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
        self._cache: OrderedDict[int, _Segment] = OrderedDict()
        self._cache_size = max(4, int(cache_segments))
        self._strip: _Strip | None = None
        seg = world.segments
        ids = corridor.ids
        self.p_wl, self.p_wr = seg.width_left[ids], seg.width_right[ids]
        self.p_h, self.p_roof = seg.height[ids], seg.roof[ids]
        lt = lighting
        # ground light by code: 0 = sun, 1 = shadow, 2/3 = under a roof
        self._ground_light = np.stack([lt.ground_lit, lt.ground_shadow, lt.ceiling_light, lt.ceiling_light])
        # per corridor piece: the lateral shadow thresholds (right, left) and 2 * roofed (ground light code)
        self._thr_r = (self.p_wr - SHADOW_HEIGHT * self.p_h * float(lt.shadow_right)).astype(F32)
        self._thr_l = (-self.p_wl + SHADOW_HEIGHT * self.p_h * float(lt.shadow_left)).astype(F32)
        self._roof_c = 2 * self.p_roof.astype(np.int64)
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
        self._sky = _rgba(np.ascontiguousarray(sky * (1 - haze) + lighting.fog_colour * haze, dtype=F32)
                          ).view(C128)[..., 0]                                      # RGBA texels [rows, cols]

    # --- textures ----------------------------------------------------------------------------------
    def segment_textures(self, seg_id: int) -> _Segment:
        """The (cached) texels of segment ``seg_id`` under this renderer's season."""
        if seg_id in self._cache:
            self._cache.move_to_end(seg_id)
            return self._cache[seg_id]
        seg = self.world.segments
        sc = seg.scene(seg_id)
        t = tx.paint_segment(int(seg.tex_seed[seg_id]), seg.geometry(seg_id), (sc.left, sc.right), sc.ground,
                             sc.ceiling, self.palette)
        left_far = uniform_filter1d(t.left, 9, axis=1, mode="nearest")
        right_far = uniform_filter1d(t.right, 9, axis=1, mode="nearest")
        ground_far = uniform_filter1d(uniform_filter1d(t.ground, 13, axis=1, mode="nearest"), 3, axis=0,
                                      mode="nearest")
        n_s = t.n_s
        walls = np.empty((2, tx.WALL_ROWS, 2, n_s, 4), dtype=F32)
        walls[0, :, 0], walls[0, :, 1], walls[1, :, 0], walls[1, :, 1] = t.left, t.right, left_far, right_far
        ground = np.zeros((2, tx.GROUND_ROWS, n_s, 4), dtype=F32)
        ground[0, ..., :3], ground[1, ..., :3] = t.ground, ground_far
        out = _Segment(n_s, walls, ground, None if t.ceiling is None else _rgba(t.ceiling))
        self._cache[seg_id] = out
        while len(self._cache) > self._cache_size:
            self._cache.popitem(last=False)
        return out

    def _strip_for(self, p0: int, p1: int) -> _Strip:
        """The strip, holding at least pieces ``p0..p1``: pieces behind ``p0`` are dropped, pieces up to two
        beyond ``p1`` appended (so it serves the next frames too); a jump elsewhere starts it afresh.

        Frames never depend on what else the strip holds: only the visible pieces ``p0..p1`` are used.
        """
        s = self._strip
        if s is None:
            reach = self.draw_distance + 3 * float(self.world.segments.length.max(initial=1.0))
            s = self._strip = _Strip(int(np.ceil(2 * reach * tx.S_RES)))
        if s.has(p0, p1):
            return s
        if s.first <= p0 <= s.last + 1:
            s.drop_before(p0)
        else:
            s.reset()
        nxt = s.last + 1 if s.start else p0
        for p in range(nxt, min(p1 + 2, self.corridor.ids.size - 1) + 1):
            s.append(p, self.segment_textures(int(self.corridor.ids[p])), self._thr_r[p], self._thr_l[p],
                     int(self._roof_c[p]))
        return s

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
        offset, n_s = strip.columns(p0, p1)                               # buffer columns of the pieces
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
        tcol_idx += np.where(right, strip.cap, 0) + np.where(t_col > FAR_M, strip.walls_far, 0)
        t_col = np.where(hit_col, t_col, BIG).astype(F32)
        inv_h = (1.0 / hh[piece_col]).astype(F32)
        side_light = np.where(right[:, None], lt.right_wall[None, :], lt.left_wall[None, :]).astype(F32)
        # fog is exp(-t / haze): per column on walls (one hit per column), per row on the ground
        fog_col = np.exp(t_col * F32(-1.0 / lt.fog_distance))[:, None]
        # [W, 4] (RGBA, the fourth channel is padding): colour = texel * gain + add
        wall_gain = _rgba(side_light * fog_col)
        wall_add = _rgba(lt.fog_colour[None, :] * (1 - fog_col))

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
        hn *= F32(tx.WALL_ROWS)
        row = np.clip(hn, 0, tx.WALL_ROWS - 1, out=hn).astype(np.int64)
        row *= 2 * strip.cap
        row += tcol_idx[None, :]
        texel = _texels(strip.walls, row)
        inside &= texel[..., 3] > 0.5
        return texel, inside

    def _sky_block(self, dy: np.ndarray, dx: np.ndarray, dz: np.ndarray) -> np.ndarray:
        """Sky colours (RGBA texels ``[R, W]``, complex128) for the top ``len(dy)`` rows, sliced from the
        canvas (exact formula past its margins)."""
        yaw = float(np.arctan2(dx[self.W // 2], dz[self.W // 2])) if self.W % 2 else \
            float(np.arctan2((dx[self.W // 2 - 1] + dx[self.W // 2]) / 2, (dz[self.W // 2 - 1] + dz[self.W // 2]) / 2))
        tan_p = float(dy[0] - self.v[0])
        c0 = self._sky_mw + round(self.f * np.tan(yaw))
        r0 = self._sky_mh - round(self.f * tan_p)
        if 0 <= c0 <= 2 * self._sky_mw and 0 <= r0 <= 2 * self._sky_mh:
            return self._sky[r0:r0 + dy.size, c0:c0 + self.W]
        return _rgba(self.lighting.sky(dx, dy, dz)).view(C128)[..., 0]

    def _upper(self, img, depth, rows, dy, dx, dz, x0, h, t_col, tcol_idx, inv_h, side_light, strip, offset, n_s,
               ra, rb, wl, wr, hh, roof):
        lt = self.lighting
        texel, wall = self._wall_texels(dy, h, t_col, tcol_idx, inv_h, strip)
        d = np.where(wall, t_col[None, :], BIG)
        gain, add = side_light
        texel *= gain[None]
        texel += add[None]
        # RGBA texels as one 16-byte item each: a per-pixel choice is a 2-D np.where, not a 3-D one
        out = np.where(wall, texel.view(C128)[..., 0], self._sky_block(dy, dx, dz))
        out4 = out.view(F32).reshape(*out.shape, 4)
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
                tex = _texels(strip.ceiling, row * strip.cap + col)[..., :3]
                fog = np.exp(t_safe * F32(-1.0 / lt.fog_distance))[..., None]
                np.copyto(out4[..., :3], tex * lt.ceiling_light * fog + lt.fog_colour * (1 - fog),
                          where=ceil[..., None])
                d = np.where(ceil, t_roof, d)
        _store_rgb(img, rows, out4)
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
        col = np.clip(col, 0, offset[-1] + n_s[-1] - 1 - offset[0], out=col).astype(np.int64)
        col += int(offset[0])
        xg = F32(x0) + tg * dx[None, :]
        row = (xg + F32(tx.GROUND_HALF_WIDTH)) * F32(tx.GROUND_RES)
        flat = np.clip(row, 0, tx.GROUND_ROWS - 1, out=row).astype(np.int64)
        flat *= strip.cap
        flat += col
        flat += np.where(tg1 > FAR_M, strip.ground_far, 0)[:, None]
        gtex = _texels(strip.ground, flat)
        # light: 0 sun, 1 shadow of the wall on the sun's side, 2/3 under a roof; per row, the four lights
        # times the fog (RGBA texels [R * 4]), gathered by 4 * row + code
        shade = None
        if lt.shadow_right > 0:
            shade = xg > strip.thr_r[col]
        if lt.shadow_left > 0:
            shade = (xg < strip.thr_l[col]) if shade is None else (shade | (xg < strip.thr_l[col]))
        code = np.arange(0, 4 * tg1.size, 4, dtype=np.int64)[:, None] + (
            np.zeros(col.shape, dtype=np.int64) if shade is None else shade)
        if roof.any():
            code += strip.roof_c[col]
        fog_row = np.exp(tg1 * F32(-1.0 / lt.fog_distance))
        table = _rgba(self._ground_light[None, :, :] * fog_row[:, None, None]).view(C128).reshape(-1)
        ground_col = _texels(table, code)
        ground_col *= gtex
        add_row = _rgba(lt.fog_colour[None, :] * (1 - fog_row)[:, None]).view(C128).reshape(-1)   # [R]
        ground_col += np.repeat(add_row, self.W).view(F32).reshape(ground_col.shape)
        gain, add = side_light
        texel *= gain[None]
        texel += add[None]
        out = np.where(wall, texel.view(C128)[..., 0], ground_col.view(C128)[..., 0])
        _store_rgb(img, rows, out.view(F32).reshape(*out.shape, 4))
        depth[rows] = np.where(wall, t_col[None, :], tg)
