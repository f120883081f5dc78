"""Procedural textures of the synthetic route, one painter per scene class.

A segment's look is three (or four) texture maps, all indexed along the route by ``S_RES`` texels per
metre:

- ``left`` / ``right`` walls: ``[WALL_ROWS, n_s, 4]`` float32 RGB + alpha, row 0 at the ground and the last
  row at the segment's wall height (alpha 0 = nothing there: the sky shows through);
- ``ground``: ``[GROUND_ROWS, n_s, 3]`` over lateral positions ``[-GROUND_HALF_WIDTH, GROUND_HALF_WIDTH]``
  metres (negative = left); beyond, the edge texel repeats;
- ``ceiling`` (roofed classes only): same layout as ``ground``.

Determinism: a painter draws *all* its random numbers from the generator it is given, in an order that
does not depend on the season, so the same texture seed gives the same layout (buildings, trees, windows)
in every season; only colours, crown fullness and snow change. Two segments with the same seed look alike
(perceptual aliasing).
"""

from __future__ import annotations

import itertools
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

WALL_ROWS = 96
S_RES = 12.0
GROUND_HALF_WIDTH = 16.0
GROUND_RES = 6.0
GROUND_ROWS = int(2 * GROUND_HALF_WIDTH * GROUND_RES)

F32 = np.float32


@dataclass(frozen=True)
class Palette:
    """Season-dependent colours: vegetation, grass, bark and how much snow lies on the ground."""

    name: str
    foliage: tuple[float, float, float]
    foliage_density: float
    grass: tuple[float, float, float]
    bark: tuple[float, float, float]
    snow: float


SEASONS: dict[str, Palette] = {
    "summer": Palette("summer", (0.16, 0.38, 0.12), 0.95, (0.28, 0.50, 0.16), (0.30, 0.22, 0.15), 0.0),
    "spring": Palette("spring", (0.36, 0.62, 0.22), 0.80, (0.40, 0.62, 0.24), (0.32, 0.24, 0.17), 0.0),
    "autumn": Palette("autumn", (0.62, 0.42, 0.14), 0.75, (0.50, 0.48, 0.22), (0.28, 0.20, 0.14), 0.0),
    "winter": Palette("winter", (0.42, 0.38, 0.34), 0.35, (0.86, 0.88, 0.92), (0.24, 0.20, 0.18), 0.85),
    # a snowless winter (Hangzhou's West Lake: lying snow is rare): winter's bare crowns, dormant straw grass
    "mild_winter": Palette("mild_winter", (0.42, 0.38, 0.34), 0.35, (0.55, 0.50, 0.34), (0.24, 0.20, 0.18), 0.0),
}


@dataclass
class SegmentTextures:
    """The texture maps of one segment (see the module docstring for layouts)."""

    left: np.ndarray
    right: np.ndarray
    ground: np.ndarray
    ceiling: np.ndarray | None
    #: box-filtered copies for distant texels (filled in by the renderer)
    left_far: np.ndarray | None = None
    right_far: np.ndarray | None = None
    ground_far: np.ndarray | None = None

    @property
    def n_s(self) -> int:
        return int(self.ground.shape[1])


@dataclass(frozen=True)
class Geometry:
    """What a painter needs to know about its segment's shape (metres)."""

    length: float
    width_left: float
    width_right: float
    height: float
    roof: bool


# ---------------------------------------------------------------------------------------------------------
# primitives
# ---------------------------------------------------------------------------------------------------------
def smooth_noise(rng: np.random.Generator, rows: int, cols: int, cell_r: float, cell_c: float) -> np.ndarray:
    """Value noise in ``[0, 1]``: a random lattice every ``cell_r`` x ``cell_c`` texels, smoothstep-blended."""
    cell_r, cell_c = max(cell_r, 1e-3), max(cell_c, 1e-3)
    gr, gc = int(rows / cell_r) + 2, int(cols / cell_c) + 2
    g = rng.random((gr, gc), dtype=F32)
    y = np.arange(rows, dtype=F32) / F32(cell_r)
    x = np.arange(cols, dtype=F32) / F32(cell_c)
    y0, x0 = y.astype(np.int64), x.astype(np.int64)
    fy, fx = y - y0, x - x0
    fy, fx = (fy * fy * (3 - 2 * fy))[:, None], (fx * fx * (3 - 2 * fx))[None, :]
    # separable: blend along the columns on the (few) lattice rows first, then between lattice rows. The
    # same float32 operations per texel as blending the four corners directly, so the same bits
    along = g[:, x0] * (1 - fx) + g[:, x0 + 1] * fx                                  # [gr, cols]
    return along[y0] * (1 - fy) + along[y0 + 1] * fy


def fractal_noise(rng: np.random.Generator, rows: int, cols: int, cell_r: float, cell_c: float,
                  octaves: int = 3) -> np.ndarray:
    """Sum of ``octaves`` value-noise layers, each half the cell size and half the weight, in ``[0, 1]``."""
    out = np.zeros((rows, cols), dtype=F32)
    total = 0.0
    for o in range(octaves):
        w = 0.5 ** o
        out += F32(w) * smooth_noise(rng, rows, cols, cell_r / 2 ** o, cell_c / 2 ** o)
        total += w
    return out / F32(total)


def spans(rng: np.random.Generator, n: int, lo: float, hi: float) -> np.ndarray:
    """Boundaries ``[0, b1, ..., n]`` cutting ``n`` texels into pieces of ``lo..hi`` texels."""
    cuts = [0]
    while cuts[-1] < n:
        cuts.append(cuts[-1] + max(1, int(rng.uniform(lo, hi))))
    cuts[-1] = n
    return np.asarray(cuts, dtype=np.int64)


def _rgb(c: tuple[float, float, float] | np.ndarray) -> np.ndarray:
    return np.asarray(c, dtype=F32).reshape(1, 1, 3)


def _wall_heights(geom: Geometry) -> np.ndarray:
    """Height in metres of each wall row (row 0 at the ground)."""
    return ((np.arange(WALL_ROWS, dtype=F32) + 0.5) * F32(geom.height / WALL_ROWS))[:, None]


def _along(n_s: int) -> np.ndarray:
    """Position in metres of each texel column along the segment."""
    return ((np.arange(n_s, dtype=F32) + 0.5) / F32(S_RES))[None, :]


def _lateral() -> np.ndarray:
    """Lateral position in metres of each ground row (negative = left)."""
    return ((np.arange(GROUND_ROWS, dtype=F32) + 0.5) / F32(GROUND_RES) - F32(GROUND_HALF_WIDTH))[:, None]


def _snow(rng: np.random.Generator, img: np.ndarray, amount: float, coverage: np.ndarray | float = 1.0
          ) -> np.ndarray:
    """Cover ``img`` with patchy snow (``amount`` 0..1); ``coverage`` scales it per texel (0 = none).

    Only ground maps are snowed on (rows = lateral at ``GROUND_RES``, columns = along at ``S_RES``); the
    patches are isotropic in metres (about 1.5 m, with finer octaves), so they do not stretch into streaks
    along the walking direction. Called last by every ground painter, on the ground's own stream.
    """
    if amount <= 0:
        return img
    patches = fractal_noise(rng, img.shape[0], img.shape[1], GROUND_RES * 1.5, S_RES * 1.5, octaves=3)
    m = np.clip((patches - (1 - amount)) * 4 + amount, 0, 1) * coverage
    return img * (1 - m[..., None]) + _rgb((0.90, 0.92, 0.96)) * m[..., None]


# ---------------------------------------------------------------------------------------------------------
# wall painters: (rng, n_s, geom, palette) -> [WALL_ROWS, n_s, 4]
# ---------------------------------------------------------------------------------------------------------
FACADE_COLOURS = np.asarray([(0.78, 0.70, 0.56), (0.62, 0.60, 0.58), (0.62, 0.32, 0.24), (0.85, 0.84, 0.80),
                             (0.45, 0.48, 0.55), (0.80, 0.62, 0.40), (0.55, 0.62, 0.55), (0.70, 0.50, 0.50)],
                            dtype=F32)
SIGN_COLOURS = np.asarray([(0.85, 0.15, 0.12), (0.10, 0.35, 0.75), (0.95, 0.75, 0.10), (0.15, 0.55, 0.30),
                           (0.90, 0.90, 0.90), (0.55, 0.20, 0.55)], dtype=F32)
CAR_COLOURS = np.asarray([(0.75, 0.10, 0.10), (0.12, 0.20, 0.55), (0.85, 0.85, 0.85), (0.10, 0.10, 0.10),
                          (0.55, 0.57, 0.60), (0.20, 0.45, 0.25), (0.90, 0.75, 0.20)], dtype=F32)


def facade_wall(rng: np.random.Generator, n_s: int, geom: Geometry, pal: Palette) -> np.ndarray:
    """Buildings of 5-14 m frontage: coloured facades, window grids, shopfronts with signs, varied heights."""
    y = _wall_heights(geom)
    out = np.zeros((WALL_ROWS, n_s, 4), dtype=F32)
    grime = fractal_noise(rng, WALL_ROWS, n_s, WALL_ROWS / 4, S_RES * 3)
    bounds = spans(rng, n_s, 5 * S_RES, 14 * S_RES)
    for a, b in itertools.pairwise(bounds):
        colour = FACADE_COLOURS[rng.integers(len(FACADE_COLOURS))] * F32(rng.uniform(0.85, 1.1))
        sign = SIGN_COLOURS[rng.integers(len(SIGN_COLOURS))]
        top = geom.height * rng.uniform(0.55, 1.0)
        floor_h = rng.uniform(2.8, 3.6)
        pitch = rng.uniform(1.8, 3.2)
        win_w = pitch * rng.uniform(0.35, 0.65)
        win_h = floor_h * rng.uniform(0.35, 0.6)
        shop = rng.random() < 0.7
        xm = _along(b - a) + F32(rng.uniform(0, pitch))
        img = np.broadcast_to(_rgb(colour), (WALL_ROWS, b - a, 3)).copy()
        win = (((xm % pitch) < win_w) & ((y % floor_h) > floor_h * 0.3) & ((y % floor_h) < floor_h * 0.3 + win_h)
               & (y > floor_h) & (y < top - 0.6))
        img[win] = (0.16, 0.20, 0.26)
        if shop:
            glass = (y > 0.3) & (y < floor_h - 0.9) & ((xm % (pitch * 2)) > 0.3)
            img[np.broadcast_to(glass, win.shape)] = (0.10, 0.12, 0.14)
            band = (y > floor_h - 0.8) & (y < floor_h - 0.2)
            img[np.broadcast_to(band, win.shape)] = sign
        cornice = (y > top - 0.35) & (y < top)
        img[np.broadcast_to(cornice, win.shape)] *= 0.7
        img *= (0.85 + 0.3 * grime[:, a:b])[..., None]
        out[:, a:b, :3] = img
        out[:, a:b, 3] = np.broadcast_to(y < top, (WALL_ROWS, b - a))
    return out


def tree_wall(rng: np.random.Generator, n_s: int, geom: Geometry, pal: Palette, *, dense: bool = True
              ) -> np.ndarray:
    """Woodland: individual trees (trunk + crown of their own tone) every 1.5-5 m, sky above the ragged
    canopy; with ``dense`` a dark understorey fills the gaps between trunks, otherwise the gaps are open.

    The season sets the crown colour and how full it is (``foliage_density``): a winter crown is mostly
    bare branches with sky between them.
    """
    y = _wall_heights(geom)
    xm = _along(n_s)[0]
    rows_per_m = WALL_ROWS / geom.height
    # --- all random draws first, in a fixed order (season-independent layout) ---
    fine = smooth_noise(rng, WALL_ROWS, n_s, rows_per_m * 0.35, S_RES * 0.35)
    coarse = smooth_noise(rng, WALL_ROWS, n_s, rows_per_m * 1.5, S_RES * 1.5)
    twigs = smooth_noise(rng, WALL_ROWS, n_s, rows_per_m * 0.15, S_RES * 0.6)
    under_n = smooth_noise(rng, WALL_ROWS, n_s, rows_per_m * 0.5, S_RES * 0.5)
    n_trees = int(geom.length / 1.5) + 3
    at = np.cumsum(rng.uniform(1.5, 5.0, size=n_trees)) - 1.0
    trunk_w = rng.uniform(0.2, 0.55, size=n_trees)
    crown_r = rng.uniform(1.2, 2.8, size=n_trees)
    crown_top = geom.height * rng.uniform(0.6, 1.0, size=n_trees)
    crown_low = rng.uniform(2.0, 4.0, size=n_trees)
    tone = rng.uniform(0.75, 1.25, size=(n_trees, 3)).astype(F32)
    hue = rng.uniform(-1, 1, size=n_trees).astype(F32)
    bark_tone = rng.uniform(0.7, 1.3, size=n_trees).astype(F32)
    # --- nearest tree per column ---
    idx = np.clip(np.searchsorted(at, xm), 1, n_trees - 1)
    left_closer = np.abs(xm - at[idx - 1]) < np.abs(xm - at[idx])
    tree = np.where(left_closer, idx - 1, idx)
    off = np.abs(xm - at[tree])[None, :]
    top = crown_top[tree][None, :] * (1 - 0.25 * (off / crown_r[tree][None, :]) ** 2)
    low = crown_low[tree][None, :]
    in_crown = (y > low) & (y < top) & (coarse * 0.5 + fine * 0.5 > 0.25)
    leafy = in_crown & (fine > 1.0 - pal.foliage_density)
    branches = in_crown & ~leafy & (twigs > 0.55)
    trunk = (off < trunk_w[tree][None, :] / 2) & (y < top * 0.85)
    # --- colours, one channel at a time (2-D arrays: far cheaper than [rows, n_s, 1] x [3] broadcasts;
    # the same operations, in the same dtypes, per texel as painting all three channels at once) ---
    fol, brk = np.asarray(pal.foliage, dtype=F32), np.asarray(pal.bark, dtype=F32)
    hue_w = np.asarray((1.0, 0.5, -0.5), dtype=F32)
    tone_t, hue_t, bark_t = tone[tree], hue[tree] * F32(0.08), bark_tone[tree]
    shade = 0.45 + 0.55 * fine + 0.35 * (y - low) / np.maximum(top - low, 0.5)
    alpha = np.zeros((WALL_ROWS, n_s), dtype=bool)
    if dense:
        interior = (y < np.maximum(low + 1.0, 3.0)) | (coarse > 0.45) & (y < top)
        under_dark = 0.6 + 0.8 * under_n
        alpha |= interior
    bush = (y < 0.5 + 1.0 * under_n) & (under_n > (0.35 if dense else 0.6))
    under_lit = 0.4 + 0.5 * under_n
    alpha |= bush
    twig_tone, bark_grain = 0.8 + 0.5 * twigs, 0.7 + 0.6 * twigs
    alpha |= leafy | branches
    lit_side = 0.75 + 0.5 * (xm[None, :] > at[tree][None, :])                       # lit side of the trunk
    alpha |= trunk
    out = np.zeros((WALL_ROWS, n_s, 4), dtype=F32)
    for k in range(3):
        ch = np.zeros((WALL_ROWS, n_s), dtype=F32)
        if dense:
            ch = np.where(interior, fol[k] * F32(0.25) * under_dark + F32(0.03), ch)
        ch = np.where(bush, fol[k] * under_lit, ch)
        ch = np.where(branches, brk[k] * twig_tone, ch)
        foliage = fol[k] * tone_t[:, k] + hue_t * hue_w[k]
        ch = np.where(leafy, foliage[None, :] * shade, ch)
        bark = (brk[k] * bark_t)[None, :] * bark_grain
        ch = np.where(trunk, bark * lit_side, ch)
        out[..., k] = ch
    out[..., 3] = alpha
    return out


def hedge_wall(rng: np.random.Generator, n_s: int, geom: Geometry, pal: Palette) -> np.ndarray:
    """Park edge: hedges of varying height with gaps, flower beds, benches, statues on plinths, lamp posts
    at irregular spacing and clumps of trees behind."""
    trees = tree_wall(rng, n_s, geom, pal, dense=False)
    y = _wall_heights(geom)
    xm = _along(n_s)
    leaves = fractal_noise(rng, WALL_ROWS, n_s, WALL_ROWS / geom.height * 0.4, S_RES * 0.4)
    clumps = smooth_noise(rng, 1, n_s, 1, S_RES * 5) > 0.4
    bounds = spans(rng, n_s, 3 * S_RES, 9 * S_RES)
    out = trees.copy()
    out[..., 3] *= np.broadcast_to(clumps, (WALL_ROWS, n_s))
    green = _rgb(pal.foliage) * (0.6 + 0.6 * leaves)[..., None] * 0.9
    flowers = np.asarray([(0.85, 0.15, 0.20), (0.95, 0.80, 0.15), (0.75, 0.35, 0.75), (0.95, 0.95, 0.95)],
                         dtype=F32)
    for a, b in itertools.pairwise(bounds):
        kind = rng.integers(4)                       # 0/1 hedge, 2 flower bed, 3 gap with bench or statue
        h = rng.uniform(0.6, 1.6)
        bloom = flowers[rng.integers(len(flowers))] * F32(1.0 - pal.snow)
        feature = rng.uniform(0.3, 0.7)
        seg_y = y
        if kind in (0, 1):
            m = np.broadcast_to(seg_y < h, (WALL_ROWS, b - a))
            out[:, a:b, :3][m] = green[:, a:b][m]
            out[:, a:b, 3][m] = 1
        elif kind == 2:
            m = np.broadcast_to(seg_y < 0.5, (WALL_ROWS, b - a))
            petals = leaves[:, a:b] > 0.55
            colour = np.where(petals[..., None], bloom + green[:, a:b] * 0.3 * F32(pal.snow), green[:, a:b])
            out[:, a:b, :3][m] = colour[m]
            out[:, a:b, 3][m] = 1
        else:
            u = xm[:, a:b] - xm[0, a]
            mid = (b - a) / S_RES * feature
            if rng.random() < 0.5:   # a bench
                m = (np.abs(u - mid) < 0.9) & (((seg_y > 0.4) & (seg_y < 0.5)) | ((seg_y > 0.6) & (seg_y < 0.9)))
                m |= (np.abs(np.abs(u - mid) - 0.8) < 0.06) & (seg_y < 0.5)
                colour = np.asarray((0.42, 0.28, 0.16), dtype=F32)
            else:                    # a statue on a plinth
                m = ((np.abs(u - mid) < 0.5) & (seg_y < 1.0)) | ((np.abs(u - mid) < 0.22) & (seg_y < 2.4))
                m |= ((u - mid) ** 2 + (seg_y - 2.6) ** 2) < 0.05
                colour = np.asarray((0.62, 0.62, 0.60), dtype=F32)
            out[:, a:b, :3][m] = colour
            out[:, a:b, 3][m] = 1
    for p in np.cumsum(rng.uniform(7, 18, size=int(geom.length / 7) + 2)):
        lamp = (np.abs(xm - p) < 0.08) & (y < 4.0) | (np.abs(xm - p) < 0.35) & (y > 3.7) & (y < 4.0)
        out[..., :3][lamp] = (0.12, 0.12, 0.13)
        out[..., 3][lamp] = 1
    return out


def arcade_wall(rng: np.random.Generator, n_s: int, geom: Geometry, pal: Palette) -> np.ndarray:
    """Arcade: stone columns with arches; each bay a different shop (interior colour, sign, shelves, door)."""
    y = _wall_heights(geom)
    xm = _along(n_s)[0]
    stone = np.asarray((0.80, 0.74, 0.64), dtype=F32) * F32(rng.uniform(0.8, 1.1))
    col_w = rng.uniform(0.5, 0.9)
    grain = fractal_noise(rng, WALL_ROWS, n_s, WALL_ROWS / 6, S_RES * 2)
    n_bays = int(geom.length / 2.6) + 2
    edges = np.concatenate([[0.0], np.cumsum(rng.uniform(2.6, 5.0, size=n_bays))])
    interior = SIGN_COLOURS[rng.integers(len(SIGN_COLOURS), size=n_bays)] * rng.uniform(0.3, 0.7, size=(n_bays, 1))
    interior = (interior + rng.uniform(0.05, 0.3, size=(n_bays, 1))).astype(F32)
    sign = SIGN_COLOURS[rng.integers(len(SIGN_COLOURS), size=n_bays)]
    shelf_pitch = rng.uniform(0.25, 0.8, size=n_bays)
    door_at = rng.uniform(0.2, 0.8, size=n_bays)
    lit = rng.uniform(0.6, 1.3, size=n_bays).astype(F32)
    bay = np.clip(np.searchsorted(edges, xm, side="right") - 1, 0, n_bays - 1)
    width = (edges[bay + 1] - edges[bay])[None, :]
    u = (xm - edges[bay])[None, :]
    arch_c = (width + col_w) / 2
    arch_r = (width - col_w) / 2
    spring = np.maximum(geom.height - arch_r - 0.3, 1.8)
    inside_arch = (u > col_w) & ((y < spring) | ((u - arch_c) ** 2 + (y - spring) ** 2 < arch_r ** 2))
    img = np.broadcast_to(_rgb(stone), (WALL_ROWS, n_s, 3)) * (0.85 + 0.3 * grain)[..., None]
    shop = np.broadcast_to(interior[bay][None, :, :] * lit[bay][None, :, None], (WALL_ROWS, n_s, 3)).copy()
    shelves = ((y % shelf_pitch[bay][None, :]) < 0.06) & (y < 2.2)
    shop[shelves] *= 0.45
    frac = (u - col_w) / (width - col_w)
    door = (np.abs(frac - door_at[bay][None, :]) < 0.12) & (y < 2.2)
    shop[door] = (0.08, 0.07, 0.06)
    sign_band = (y > 2.4) & (y < 2.9)
    shop = np.where(sign_band[..., None], sign[bay][None, :, :], shop)
    img = np.where(inside_arch[..., None], shop, img)
    out = np.ones((WALL_ROWS, n_s, 4), dtype=F32)
    out[..., :3] = img
    return out


def brick_wall(rng: np.random.Generator, n_s: int, geom: Geometry, pal: Palette) -> np.ndarray:
    """Alley: tall walls of several buildings (brick or render, each its own colour) with irregular windows,
    drainpipes, doors, bins and posters."""
    y = _wall_heights(geom)
    xm = _along(n_s)
    tone = smooth_noise(rng, WALL_ROWS, n_s, 2.0, S_RES * 0.8)
    bounds = spans(rng, n_s, 4 * S_RES, 12 * S_RES)
    img = np.zeros((WALL_ROWS, n_s, 3), dtype=F32)
    bricks = np.asarray([(0.55, 0.28, 0.20), (0.45, 0.30, 0.25), (0.62, 0.45, 0.32), (0.70, 0.66, 0.58),
                         (0.40, 0.40, 0.42), (0.75, 0.60, 0.45)], dtype=F32)
    for a, b in itertools.pairwise(bounds):
        base = bricks[rng.integers(len(bricks))] * F32(rng.uniform(0.8, 1.15))
        brick = rng.random() < 0.6
        pitch = rng.uniform(1.8, 3.5)
        win_w, win_h = rng.uniform(0.6, 1.3), rng.uniform(1.0, 1.6)
        floor_h = rng.uniform(2.8, 3.4)
        phase = rng.uniform(0, pitch)
        x = xm[:, a:b] - xm[0, a] + phase
        block = np.broadcast_to(_rgb(base), (WALL_ROWS, b - a, 3)) * (0.8 + 0.4 * tone[:, a:b])[..., None]
        if brick:
            offset = (np.floor(y / 0.3) % 2) * 0.45
            mortar = ((y % 0.3) < 0.05) | (((x + offset) % 0.9) < 0.06)
            block = np.where(mortar[..., None], block * 0.8 + F32(0.08), block)
        win = ((x % pitch) < win_w) & ((y % floor_h) > 0.9) & ((y % floor_h) < 0.9 + win_h) & (y > floor_h)
        block = np.where(win[..., None], _rgb((0.12, 0.14, 0.17)), block)
        img[:, a:b] = block
    for p in np.cumsum(rng.uniform(3, 9, size=int(geom.length / 3) + 2)):
        if p < geom.length:
            m = np.broadcast_to(np.abs(xm - p) < 0.08, (WALL_ROWS, n_s))
            img[m] = (0.25, 0.27, 0.28)
    for d in np.cumsum(rng.uniform(4, 12, size=int(geom.length / 4) + 2)):
        w, kind = rng.uniform(0.4, 0.9), rng.integers(3)
        colour = SIGN_COLOURS[rng.integers(len(SIGN_COLOURS))] * F32(rng.uniform(0.4, 0.9))
        if d >= geom.length - 1:
            continue
        top = (2.1, 1.1, 1.6)[kind]  # door, bin, poster (poster starts at 1 m)
        bottom = 1.0 if kind == 2 else 0.0
        m = (np.abs(xm - d) < w) & (y < top) & (y >= bottom)
        img[m] = colour
    out = np.ones((WALL_ROWS, n_s, 4), dtype=F32)
    out[..., :3] = img
    return out


def car_wall(rng: np.random.Generator, n_s: int, geom: Geometry, pal: Palette) -> np.ndarray:
    """Parking lot: a row of parked cars in front of a low treeline."""
    out = tree_wall(rng, n_s, geom, pal, dense=True)
    y = _wall_heights(geom)
    xm = _along(n_s)[0]
    slots = np.cumsum(rng.uniform(2.3, 3.2, size=int(geom.length / 2.3) + 2))
    filled = rng.random(slots.size) < 0.8
    colour = CAR_COLOURS[rng.integers(len(CAR_COLOURS), size=slots.size)]
    body_h = rng.uniform(1.2, 1.6, size=slots.size)
    idx = np.clip(np.searchsorted(slots, xm), 0, slots.size - 1)
    start = np.where(idx > 0, slots[np.maximum(idx - 1, 0)], 0.0)
    u = xm - start  # metres into the slot
    width = 1.9
    car = (u > 0.3) & (u < 0.3 + width) & filled[idx]
    h = body_h[idx]
    body = car[None, :] & (y > 0.25) & (y < h[None, :])
    wheel = car[None, :] & (y <= 0.35) & (((u - 0.3) % width) > 0.2)[None, :]
    glass = body & (y > h[None, :] * 0.65) & (y < h[None, :] * 0.95)
    rgb = out[..., :3]
    rgb[body] = np.broadcast_to(colour[idx][None, :, :], rgb.shape)[body]
    rgb[glass] = (0.12, 0.15, 0.18)
    rgb[wheel] = (0.05, 0.05, 0.05)
    out[..., 3][body | wheel] = 1
    return out


def shore_wall(rng: np.random.Generator, n_s: int, geom: Geometry, pal: Palette) -> np.ndarray:
    """The far shore of a lake: stretches of trees and of waterfront buildings, a little hazy."""
    trees = tree_wall(rng, n_s, geom, pal, dense=True)
    houses = facade_wall(rng, n_s, geom, pal)
    pick = smooth_noise(rng, 1, n_s, 1, S_RES * 12)[0] > 0.55
    out = np.where(pick[None, :, None], houses, trees)
    out[..., :3] = out[..., :3] * 0.8 + F32(0.12)
    return out


# ---------------------------------------------------------------------------------------------------------
# ground painters: (rng, n_s, geom, palette) -> [GROUND_ROWS, n_s, 3]
# ---------------------------------------------------------------------------------------------------------
def _ground_noise(rng: np.random.Generator, n_s: int, cell_m: float = 0.6) -> np.ndarray:
    return fractal_noise(rng, GROUND_ROWS, n_s, GROUND_RES * cell_m, S_RES * cell_m)


def street_ground(rng: np.random.Generator, n_s: int, geom: Geometry, pal: Palette) -> np.ndarray:
    """Asphalt with a dashed centre line, paved pavements with a kerb along both walls."""
    x, s = _lateral(), _along(n_s)
    n = _ground_noise(rng, n_s)
    walk = rng.uniform(2.0, 3.0)
    dash = rng.uniform(2.0, 4.0)
    img = _rgb((0.30, 0.30, 0.31)) * (0.8 + 0.4 * n)[..., None]
    pave = (x < -geom.width_left + walk) | (x > geom.width_right - walk)
    slabs = ((s % 1.0) < 0.05) | ((x % 1.0) < 0.05)
    pav = _rgb((0.62, 0.60, 0.56)) * (0.85 + 0.3 * n)[..., None]
    pav = np.where(slabs[..., None], pav * 0.75, pav)
    img = np.where(pave[..., None], pav, img)
    kerb = (np.abs(x + geom.width_left - walk) < 0.12) | (np.abs(x - geom.width_right + walk) < 0.12)
    img = np.where(np.broadcast_to(kerb, n.shape)[..., None], _rgb((0.75, 0.75, 0.72)), img)
    centre = (np.abs(x - (geom.width_right - geom.width_left) / 2) < 0.08) & ((s % (2 * dash)) < dash)
    img = np.where(centre[..., None], _rgb((0.90, 0.90, 0.85)), img)
    return _snow(rng, img, pal.snow * 0.6)


def path_ground(rng: np.random.Generator, n_s: int, geom: Geometry, pal: Palette) -> np.ndarray:
    """A dirt or gravel path (1-1.6 m half-width, meandering) through grass and leaf litter."""
    x = _lateral()
    n = _ground_noise(rng, n_s, 0.4)
    wander = (smooth_noise(rng, 1, n_s, 1, S_RES * 8) - 0.5) * 1.2
    half = rng.uniform(1.0, 1.6)
    dirt = _rgb((0.45, 0.36, 0.25)) * (0.75 + 0.5 * n)[..., None]
    grass = _rgb(pal.grass) * (0.7 + 0.6 * n)[..., None]
    edge = np.clip((np.abs(x - wander) - half) * 2.0, 0, 1)[..., None]
    img = dirt * (1 - edge) + grass * edge
    return _snow(rng, img, pal.snow)


def tile_ground(rng: np.random.Generator, n_s: int, geom: Geometry, pal: Palette) -> np.ndarray:
    """Paving: square stone tiles in two tones with a decorative border pattern."""
    x, s = _lateral(), _along(n_s)
    n = _ground_noise(rng, n_s, 0.5)
    tile = rng.uniform(0.8, 2.0)
    tones = np.asarray([(0.70, 0.66, 0.60), (0.52, 0.46, 0.40), (0.78, 0.76, 0.72)], dtype=F32)
    t1, t2 = tones[rng.permutation(3)[:2]]
    checker = ((np.floor(s / tile) + np.floor(x / tile)) % 2).astype(bool)
    img = np.where(checker[..., None], _rgb(t1), _rgb(t2)) * (0.85 + 0.3 * n)[..., None]
    band = rng.uniform(3, 6)
    ring = (np.abs(x) % band < 0.25) | (s % (band * 2) < 0.3)
    img = np.where(ring[..., None], img * 0.6, img)
    return _snow(rng, img, pal.snow * 0.7)


def lake_ground(rng: np.random.Generator, n_s: int, geom: Geometry, pal: Palette) -> np.ndarray:
    """A shore path: water on the left (ice in winter), stones at the shore, the path, grass on the right."""
    x = _lateral()
    n = _ground_noise(rng, n_s, 0.5)
    ripple = smooth_noise(rng, GROUND_ROWS, n_s, GROUND_RES * 0.3, S_RES * 4)
    shore = -rng.uniform(1.8, 2.6)
    path = _rgb((0.62, 0.58, 0.50)) * (0.8 + 0.4 * n)[..., None]
    grass = _rgb(pal.grass) * (0.7 + 0.6 * n)[..., None]
    img = np.where((x > 1.4)[..., None], grass, path)
    stones = (x < shore + 0.5) & (x >= shore)
    img = np.where(stones[..., None], _rgb((0.45, 0.44, 0.42)) * (0.6 + 0.8 * n)[..., None], img)
    water_c = (0.78, 0.82, 0.86) if pal.snow > 0.5 else (0.16, 0.30, 0.42)
    water = _rgb(water_c) * (0.8 + 0.4 * ripple)[..., None]
    img = np.where((x < shore)[..., None], water, img)
    land = (x >= shore).astype(F32)
    return _snow(rng, img, pal.snow, land)


def asphalt_ground(rng: np.random.Generator, n_s: int, geom: Geometry, pal: Palette) -> np.ndarray:
    """Parking asphalt with white bay lines along both sides and a painted walkway in the middle."""
    x, s = _lateral(), _along(n_s)
    n = _ground_noise(rng, n_s)
    img = _rgb((0.26, 0.26, 0.27)) * (0.8 + 0.4 * n)[..., None]
    lines = np.cumsum(rng.uniform(2.3, 3.2, size=int(geom.length / 2.3) + 2))
    k = np.clip(np.searchsorted(lines, s[0]), 0, lines.size - 1)
    near_line = (np.abs(s[0] - lines[k]) < 0.07)[None, :]
    bays = ((x < -geom.width_left + 5) | (x > geom.width_right - 5)) & near_line
    img = np.where(bays[..., None], _rgb((0.85, 0.85, 0.82)), img)
    stains = smooth_noise(rng, GROUND_ROWS, n_s, GROUND_RES * 1.5, S_RES * 1.5) > 0.75
    img = np.where(stains[..., None], img * 0.7, img)
    return _snow(rng, img, pal.snow * 0.5)


def cobble_ground(rng: np.random.Generator, n_s: int, geom: Geometry, pal: Palette) -> np.ndarray:
    """Cobblestones with a central drain gutter."""
    x, s = _lateral(), _along(n_s)
    n = _ground_noise(rng, n_s, 0.3)
    c = 0.35
    joints = ((s % c) < 0.06) | (((x + (np.floor(s / c) % 2) * c / 2) % c) < 0.06)
    img = _rgb((0.42, 0.40, 0.38)) * (0.7 + 0.6 * n)[..., None]
    img = np.where(joints[..., None], img * 0.55, img)
    gutter = np.abs(x) < 0.15
    img = np.where(np.broadcast_to(gutter, n.shape)[..., None], _rgb((0.22, 0.22, 0.22)), img)
    return _snow(rng, img, pal.snow * 0.4)


def arcade_ceiling(rng: np.random.Generator, n_s: int, geom: Geometry, pal: Palette) -> np.ndarray:
    """A vaulted ceiling: beams across the walkway and a row of lamps."""
    x, s = _lateral(), _along(n_s)
    n = _ground_noise(rng, n_s)
    beams_at = np.cumsum(rng.uniform(2.6, 5.0, size=int(geom.length / 2.6) + 2))
    lamps_at = np.cumsum(rng.uniform(3.0, 8.0, size=int(geom.length / 3.0) + 2))
    lamps_x = rng.uniform(-1.0, 1.0, size=lamps_at.size)
    img = _rgb((0.55, 0.50, 0.44)) * (0.85 + 0.3 * n)[..., None]
    k = np.clip(np.searchsorted(beams_at, s[0]), 0, beams_at.size - 1)
    beams = (np.abs(s[0] - beams_at[k]) < 0.2)[None, :]
    img = np.where(np.broadcast_to(beams, n.shape)[..., None], img * 0.5, img)
    j = np.clip(np.searchsorted(lamps_at, s[0]), 0, lamps_at.size - 1)
    lamps = ((s - lamps_at[j][None, :]) ** 2 + (x - lamps_x[j][None, :]) ** 2) < 0.12
    return np.where(lamps[..., None], _rgb((1.0, 0.95, 0.8)), img)


WallPainter = Callable[[np.random.Generator, int, Geometry, Palette], np.ndarray]
GroundPainter = Callable[[np.random.Generator, int, Geometry, Palette], np.ndarray]


def paint_segment(seed: int, geom: Geometry, walls: tuple[WallPainter, WallPainter], ground: GroundPainter,
                  ceiling: GroundPainter | None, palette: Palette) -> SegmentTextures:
    """Paint one segment's textures from its texture seed (same seed -> same layout in every season)."""
    n_s = max(2, round(geom.length * S_RES))
    ss = np.random.SeedSequence(int(seed))
    r_left, r_right, r_ground, r_ceiling = (np.random.default_rng(s) for s in ss.spawn(4))
    left = walls[0](r_left, n_s, geom, palette)
    right = walls[1](r_right, n_s, geom, palette)
    g = ground(r_ground, n_s, geom, palette)
    c = ceiling(r_ceiling, n_s, geom, palette) if (ceiling is not None and geom.roof) else None
    clip = lambda a: np.ascontiguousarray(np.clip(a, 0, 1), dtype=F32)  # noqa: E731
    return SegmentTextures(clip(left), clip(right), clip(g), None if c is None else clip(c))
