"""Traverse conditions of the synthetic route: illumination, sky, pedestrians and camera artefacts.

- :class:`Lighting`: from the time of day (hours), the sun's azimuth relative to the walking direction,
  cloudiness and haze: per-surface light colours (the sunlit wall, the shaded wall, sunlit and shadowed
  ground, roofed areas), shadow lengths, the sky gradient with clouds, and the fog colour/distance.
- :class:`Pedestrians`: people walking along the corridor (moving occluders), drawn as billboards with a
  depth test against the scene.
- :func:`finish`: tone mapping (exposure, gamma, colour cast), motion blur, sensor noise and JPEG
  compression, turning the renderer's linear float image into the ``uint8`` frame.
"""

from __future__ import annotations

import io
from dataclasses import dataclass

import numpy as np
from PIL import Image
from scipy.ndimage import uniform_filter1d

F32 = np.float32


def _c(v: tuple[float, float, float] | np.ndarray) -> np.ndarray:
    return np.asarray(v, dtype=F32)


def _mix(a: np.ndarray, b: np.ndarray, t: float) -> np.ndarray:
    return a * F32(1 - t) + b * F32(t)


class Lighting:
    """Illumination and sky of one traverse.

    Args:
        time_of_day: hours (6 = sunrise, 12 = noon, 18 = sunset); the sun's elevation follows
            ``65° * sin(pi * (t - 6) / 12)``, floored at 3°; low sun is warmer and casts long shadows.
        sun_azimuth_deg: the sun's direction relative to the walking direction (0 = ahead, 90 = right):
            a sun on the right lights the left wall and the right wall shades the ground next to it.
        cloudiness: 0 (clear) .. 1 (overcast: no direct light, grey sky).
        haze_distance: metres at which fog reaches ``1 - 1/e``.
        rng: draws the cloud pattern.
    """

    def __init__(self, *, time_of_day: float, sun_azimuth_deg: float, cloudiness: float, haze_distance: float,
                 rng: np.random.Generator) -> None:
        t = float(np.clip(time_of_day, 5.0, 20.0))
        elev = max(np.deg2rad(3.0), np.deg2rad(65.0) * np.sin(np.pi * (t - 6.0) / 12.0))
        low = float(np.exp(-np.rad2deg(elev) / 12.0))  # 1 at the horizon, ~0 at noon
        cloud = float(np.clip(cloudiness, 0.0, 1.0))
        dusk = float(np.clip((t - 18.0) / 2.0, 0, 1) + np.clip((6.0 - t), 0, 1))
        sun = _mix(_c((1.0, 0.97, 0.92)), _c((1.0, 0.62, 0.36)), low)
        direct = sun * F32(0.95 * (1 - 0.85 * cloud) * (1 - 0.8 * dusk))
        zenith = _mix(_c((0.28, 0.48, 0.85)), _c((0.22, 0.26, 0.50)), low)
        horizon = _mix(_c((0.72, 0.82, 0.94)), _c((0.98, 0.64, 0.42)), low)
        grey = _c((0.70, 0.71, 0.74))
        zenith, horizon = _mix(zenith, grey * 0.9, cloud), _mix(horizon, grey, cloud)
        dark = F32(1 - 0.75 * dusk)
        self.zenith, self.horizon = zenith * dark, horizon * dark
        ambient = (_mix(_c((0.42, 0.46, 0.55)), _c((0.55, 0.48, 0.45)), low) * F32(1 + 0.35 * cloud)) * dark
        az = np.deg2rad(sun_azimuth_deg)
        lateral = float(np.sin(az))
        cos_e, sin_e = float(np.cos(elev)), float(np.sin(elev))
        # a fixed camera exposure: a sunlit noon ground maps to ~1 (darker at dusk, brighter never)
        norm = F32(1.0 / 1.35)
        self.left_wall = (ambient + direct * F32(cos_e * max(0.0, lateral))) * norm
        self.right_wall = (ambient + direct * F32(cos_e * max(0.0, -lateral))) * norm
        self.ground_lit = (ambient + direct * F32(sin_e + 0.25)) * norm
        self.ground_shadow = ambient * norm
        self.ceiling_light = _c((0.95, 0.88, 0.78)) * F32(1 - 0.3 * dusk)
        # lateral shadow length per metre of wall height (sun side only, none under cloud)
        k = (1 - cloud) * cos_e / max(sin_e, 0.05)
        self.shadow_right = F32(min(k * max(0.0, lateral), 30.0))
        self.shadow_left = F32(min(k * max(0.0, -lateral), 30.0))
        self.fog_colour = _mix(self.horizon, ambient, 0.3)
        self.fog_distance = F32(max(float(haze_distance), 1.0))
        n_el, n_az = 128, 1024
        g = rng.random((8, 26), dtype=F32)  # cloud lattice: ~12 degrees of elevation, ~14 of azimuth
        yy = np.linspace(0, g.shape[0] - 1.001, n_el)
        xx = np.linspace(0, g.shape[1] - 1.001, n_az)
        y0, x0 = yy.astype(int), xx.astype(int)
        fy, fx = (yy - y0)[:, None], (xx - x0)[None, :]
        lat = (g[y0][:, x0] * (1 - fx) + g[y0][:, x0 + 1] * fx) * (1 - fy) + \
              (g[y0 + 1][:, x0] * (1 - fx) + g[y0 + 1][:, x0 + 1] * fx) * fy
        self.clouds = np.clip((lat - (0.75 - 0.5 * cloud)) * 3.0, 0, 1).astype(F32)
        self.cloud_colour = _mix(_c((0.97, 0.96, 0.95)), _c((0.95, 0.75, 0.60)), low) * dark

    def sky(self, dx: np.ndarray, dy: np.ndarray, dz: np.ndarray) -> np.ndarray:
        """Sky colour ``[len(dy), len(dx), 3]`` for columns ``(dx, dz)`` and rows ``dy`` (clouds at infinity)."""
        inv_horiz = (1.0 / np.sqrt(dx * dx + dz * dz)).astype(F32)
        tan_el = np.maximum(dy, 0).astype(F32)[:, None] * inv_horiz[None, :]            # [R, W]
        az = np.arctan2(dx, dz)
        t = np.minimum(tan_el * F32(1 / 0.7), 1)[..., None]
        base = self.horizon * (1 - t) + self.zenith * t
        n_el = self.clouds.shape[0]
        ei = np.minimum((tan_el * F32(n_el / 2.0)).astype(np.int64), n_el - 1)
        ai = ((az + np.pi) / (2 * np.pi) * (self.clouds.shape[1] - 1)).astype(np.int64)
        cl = self.clouds[ei, ai[None, :]][..., None]
        return base * (1 - cl) + self.cloud_colour * cl


@dataclass
class Pedestrians:
    """People walking the corridor (moving occluders), as arrays: one entry per person.

    A person is at corridor coordinate ``c0 + v * (t - t0)`` and lateral ``x`` at time ``t`` (seconds).
    """

    c0: np.ndarray
    t0: np.ndarray
    v: np.ndarray
    x: np.ndarray
    height: np.ndarray
    shirt: np.ndarray
    trousers: np.ndarray
    skin: np.ndarray

    @classmethod
    def generate(cls, rng: np.random.Generator, *, per_100m: float, corridor_length: float,
                 time_at: callable, half_width_at: callable) -> Pedestrians:
        """``per_100m`` people per 100 m of corridor, each met by the camera near its start point.

        ``time_at(c)`` is the camera's time at corridor coordinate ``c``; ``half_width_at(c)`` the free
        half-width of the corridor there (people keep 0.4 m from the walls).
        """
        n = int(rng.poisson(max(per_100m, 0.0) * corridor_length / 100.0))
        c0 = rng.uniform(0, corridor_length, size=n)
        v = rng.choice([-1.0, 1.0], size=n) * rng.uniform(0.6, 1.5, size=n)
        side = rng.uniform(-1, 1, size=n)
        height = rng.uniform(1.55, 1.9, size=n)
        shirt = rng.uniform(0.05, 0.95, size=(n, 3)).astype(F32)
        trousers = (rng.uniform(0.05, 0.35, size=(n, 1)) * rng.uniform(0.7, 1.0, size=(n, 3))).astype(F32)
        skin = (np.array([[0.85, 0.65, 0.50]]) * rng.uniform(0.45, 1.05, size=(n, 1))).astype(F32)
        x = side * np.maximum(np.asarray(half_width_at(c0)) - 0.4, 0.3)
        t0 = np.asarray(time_at(c0), dtype=np.float64) if n else np.zeros(0)
        return cls(c0, t0, v, x, height, shirt, trousers, skin)

    def __len__(self) -> int:
        return int(self.c0.size)

    def draw(self, img: np.ndarray, depth: np.ndarray, *, t: float, c: float, x0: float, h: float, yaw: float,
             pitch: float, f: float, light: np.ndarray, fog_colour: np.ndarray, fog_distance: float,
             max_distance: float = 35.0) -> None:
        """Draw the people visible at time ``t`` from the pose into ``img`` (in place), with a depth test."""
        if not len(self):
            return
        cp = self.c0 + self.v * (t - self.t0)
        near = np.flatnonzero((cp - c > 0.3) & (cp - c < max_distance))
        if near.size == 0:
            return
        H, W = depth.shape
        X, Z = self.x[near] - x0, cp[near] - c
        cy_, sy_ = np.cos(yaw), np.sin(yaw)
        xc, zc = cy_ * X - sy_ * Z, sy_ * X + cy_ * Z
        tp = np.tan(pitch)
        for k in np.argsort(-zc):                                   # far to near
            z = zc[k]
            if z < 0.3:
                continue
            i = near[k]
            px = (W - 1) / 2 + f * xc[k] / z
            half = f * 0.3 / z
            top_row = (H - 1) / 2 - f * ((self.height[i] - h) / z - tp)
            foot_row = (H - 1) / 2 - f * ((0.0 - h) / z - tp)
            c0, c1 = int(max(0, np.floor(px - half))), int(min(W, np.ceil(px + half) + 1))
            r0, r1 = int(max(0, np.floor(top_row))), int(min(H, np.ceil(foot_row) + 1))
            if c0 >= c1 or r1 - r0 < 3:  # off screen, or too far to be more than a speck
                continue
            rows = np.arange(r0, r1)
            cols = np.arange(c0, c1)
            yh = h + z * (((H - 1) / 2 - rows) / f + tp)[:, None]      # height of each row at the person
            xo = ((cols - px) * z / f)[None, :]                         # lateral offset of each column
            hgt = self.height[i]
            s = hgt / 1.75
            legs = (yh < 0.85 * s) & (yh >= 0) & (np.abs(xo) < 0.17) & ~((np.abs(xo) < 0.035) & (yh < 0.75 * s))
            torso = (yh >= 0.85 * s) & (yh < 1.45 * s) & (np.abs(xo) < 0.23 - 0.05 * (yh < 1.0 * s))
            head = xo ** 2 + (yh - (hgt - 0.12 * s)) ** 2 < (0.11 * s) ** 2
            body = legs | torso | head
            body &= z < depth[r0:r1, c0:c1]
            if not body.any():
                continue
            col = np.zeros((r1 - r0, c1 - c0, 3), dtype=F32)
            col[legs] = self.trousers[i]
            col[torso] = self.shirt[i]
            col[head] = self.skin[i]
            fog = F32(np.exp(-z / fog_distance))
            col = (col * light) * fog + fog_colour * (1 - fog)
            block = img[r0:r1, c0:c1]
            block[body] = col[body]
            depth[r0:r1, c0:c1][body] = z


_LUT_SIZE = 2048
_LUTS: dict[float, np.ndarray] = {}


def _gamma_lut(gamma: float) -> np.ndarray:
    """``round(255 * (i / (n - 1)) ** (1 / gamma))`` for ``i`` in ``0..n-1`` (uint8), cached per gamma."""
    lut = _LUTS.get(gamma)
    if lut is None:
        lut = np.round(255.0 * (np.arange(_LUT_SIZE) / (_LUT_SIZE - 1)) ** (1.0 / gamma)).astype(np.uint8)
        _LUTS[gamma] = lut
    return lut


_NOISE: dict[tuple[int, float], np.ndarray] = {}


def _noise_table(n: int, sigma: float) -> np.ndarray:
    """``2n`` Gaussian samples (std ``sigma``, rounded to int16) from a fixed seed; a frame's noise is a
    window of it at a random offset.

    Drawing 3 x H x W normals per frame costs more than rendering the frame; a window at a per-frame
    random offset is as unpredictable for a localizer and far cheaper.
    """
    key = (n, sigma)
    table = _NOISE.get(key)
    if table is None:
        z = np.random.default_rng(0x5EED).standard_normal(2 * n, dtype=F32) * F32(sigma)
        table = np.clip(np.round(z), -255, 255).astype(np.int16)
        if len(_NOISE) > 4:
            _NOISE.clear()
        _NOISE[key] = table
    return table


def finish(img: np.ndarray, rng: np.random.Generator, *, exposure: float, gamma: float,
           tint: tuple[float, float, float], blur_h: int, blur_v: int, noise_sigma: float,
           jpeg_quality: int | None) -> np.ndarray:
    """Linear float image -> ``uint8`` frame: exposure and colour cast, gamma, motion blur, noise, JPEG.

    ``blur_h`` / ``blur_v`` are box-blur lengths in pixels (1 = none); ``noise_sigma`` is the Gaussian
    sensor noise in 0..255 units; ``jpeg_quality`` 1..95 re-encodes the frame (``None`` = no JPEG).
    """
    gain = (F32(exposure) * np.asarray(tint, dtype=F32) * F32(_LUT_SIZE - 1)).reshape(1, 1, 3)
    x = np.multiply(img, gain, out=img)
    np.clip(x, 0, _LUT_SIZE - 1, out=x)
    out = _gamma_lut(float(gamma))[x.astype(np.int32)]
    if blur_h > 1:
        out = uniform_filter1d(out, int(blur_h), axis=1, mode="nearest")
    if blur_v > 1:
        out = uniform_filter1d(out, int(blur_v), axis=0, mode="nearest")
    if noise_sigma > 0:
        table = _noise_table(out.size, float(noise_sigma))
        start = int(rng.integers(0, out.size))
        noisy = out.astype(np.int16)
        noisy += table[start:start + out.size].reshape(out.shape)
        out = np.clip(noisy, 0, 255, out=noisy).astype(np.uint8)
    if jpeg_quality is not None:
        buf = io.BytesIO()
        Image.fromarray(out).save(buf, format="JPEG", quality=int(jpeg_quality))
        buf.seek(0)
        with Image.open(buf) as im:
            out = np.asarray(im.convert("RGB"), dtype=np.uint8)
    return out
