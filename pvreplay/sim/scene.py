"""The PV field as flat textured strips over a textured ground plane.

An array is a chain of straight ``Strip`` segments (one, or several for a curve), each a
plane rectangle carrying a texture of the whole segment (cells, grid, frames, glare) and a
hole mask (the small gaps between panels, and missing panels). Baking everything into
per-strip textures keeps the renderer to one texture gather per frame, whatever options
are on. All randomness comes from the config seed, so a scene is a pure function of its
config.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from pvreplay.settings.simulate import SceneConfig

GROUND_TILE = 1024
"""Ground texture side in texels (a power of two, so wrapping is a bit mask)."""

WHITE_FRAME_BGR = (251, 253, 255)
"""Aluminium frame on the array's long sides: V 255, S 4, so both DESIGN HSV presets pass it."""
SHORT_FRAME_BGR = (150, 150, 146)
"""Frames between panels: grey (V < 200), so the white mask keeps only the long edges."""
CELL_BGR = (112, 48, 22)
"""Dark blue cell colour (BGR)."""
GRID_BGR = (128, 100, 84)
"""Grey grid between cells."""


@dataclass(frozen=True)
class Strip:
    """One straight, flat, possibly tilted segment of an array.

    The centre line starts at ``origin`` (world x, y at height ``height``) and runs
    ``length`` metres along ``heading``. ``tilt`` rotates the surface about the centre
    line (positive raises the left side). The texture rows run across the strip from
    ``l = -width/2`` (right side) to ``+width/2``, columns along it.
    """

    origin: tuple[float, float]
    heading: float
    length: float
    width: float
    height: float
    tilt: float
    texel: float
    texture: np.ndarray  # (n_across, n_along, 3) uint8
    hole: np.ndarray  # (n_across, n_along) bool: True where the ground shows through
    array_index: int

    @property
    def e_s(self) -> np.ndarray:
        return np.array([math.cos(self.heading), math.sin(self.heading), 0.0])

    @property
    def e_l(self) -> np.ndarray:
        """In-plane unit vector across the strip, to the left of the heading (tilted)."""
        c, s = math.cos(self.tilt), math.sin(self.tilt)
        return np.array([-math.sin(self.heading) * c, math.cos(self.heading) * c, s])

    @property
    def normal(self) -> np.ndarray:
        c, s = math.cos(self.tilt), math.sin(self.tilt)
        return np.array([math.sin(self.heading) * s, -math.cos(self.heading) * s, c])

    @property
    def p0(self) -> np.ndarray:
        return np.array([self.origin[0], self.origin[1], self.height])

    def point(self, along: float, across: float) -> np.ndarray:
        """World point ``along`` the centre line and ``across`` it (in-plane) from the origin."""
        return self.p0 + along * self.e_s + across * self.e_l

    def corners_xy(self) -> np.ndarray:
        half = self.width / 2
        return np.array([self.point(a, c)[:2] for a in (0.0, self.length) for c in (-half, half)])


@dataclass(frozen=True)
class Scene:
    """Strips (all arrays), the ground tile and the scene-wide lighting options."""

    strips: tuple[Strip, ...]
    ground: np.ndarray  # (GROUND_TILE, GROUND_TILE, 3) uint8
    ground_texel: float
    ground_z: float
    config: SceneConfig

    def primary(self) -> tuple[Strip, ...]:
        """Strips of the array the pilot follows (the first one)."""
        return tuple(s for s in self.strips if s.array_index == 0)

    def brightness(self, t_s: float) -> float:
        """Global illumination gain at time ``t_s`` (clouds): 1 when brightness changes are off."""
        c = self.config
        if not c.brightness_changes:
            return 1.0
        phase = 2.0 * math.pi * t_s / c.brightness_period_s
        return 1.0 - c.brightness_amplitude * (0.5 - 0.5 * math.cos(phase))

    def nearest_primary(self, xy: np.ndarray) -> tuple[Strip, float, float]:
        """Strip of the primary array nearest to a world point, with the point's (s, l) on it."""
        best: tuple[float, Strip, float, float] | None = None
        for strip in self.primary():
            d = np.asarray(xy, dtype=np.float64)[:2] - np.asarray(strip.origin)
            along = float(d @ strip.e_s[:2])
            across = float(d @ np.array([-math.sin(strip.heading), math.cos(strip.heading)]))
            dist = math.hypot(max(0.0, -along, along - strip.length), across)
            if best is None or dist < best[0]:
                best = (dist, strip, along, across)
        assert best is not None
        return best[1], best[2], best[3]


def _panel_texture(cfg: SceneConfig, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """Texture of one panel pitch (panel + gap), rows across, columns along, and its hole mask."""
    tx = cfg.texel_m
    n_al = max(1, round((cfg.panel_length_m + cfg.gap_m) / tx))
    n_ac = max(1, round(cfg.panel_width_m / tx))
    S, L = np.meshgrid((np.arange(n_al) + 0.5) * tx, (np.arange(n_ac) + 0.5) * tx)  # along, across
    tex = np.empty((n_ac, n_al, 3), dtype=np.uint8)
    tex[:] = CELL_BGR
    fw = cfg.frame_width_m
    inner_len = cfg.panel_length_m - 2 * fw
    inner_wid = cfg.panel_width_m - 2 * fw
    cs = (S - fw) / (inner_len / cfg.cells_along)
    cl = (L - fw) / (inner_wid / cfg.cells_across)
    half_line = max(tx * 0.6, 0.003)  # grid lines ~6 mm, never thinner than a texel
    grid = (np.abs(cs - np.rint(cs)) * (inner_len / cfg.cells_along) < half_line) | (
        np.abs(cl - np.rint(cl)) * (inner_wid / cfg.cells_across) < half_line
    )
    shade = rng.normal(0.0, 6.0, size=(cfg.cells_across + 2, cfg.cells_along + 2))
    ci = np.clip(np.floor(cl).astype(int) + 1, 0, cfg.cells_across + 1)
    cj = np.clip(np.floor(cs).astype(int) + 1, 0, cfg.cells_along + 1)
    base = np.array(CELL_BGR, dtype=np.float64) + shade[ci, cj][..., None] * np.array([1.0, 0.5, 0.3])
    tex[:] = np.clip(base, 0, 255).astype(np.uint8)
    tex[grid] = GRID_BGR
    short = (fw > S) | ((cfg.panel_length_m - fw < S) & (cfg.panel_length_m >= S))
    tex[short] = SHORT_FRAME_BGR
    long_edge = (fw > L) | (cfg.panel_width_m - fw < L)
    tex[long_edge] = WHITE_FRAME_BGR
    hole = np.broadcast_to(cfg.panel_length_m < S, S.shape).copy()
    return tex, hole


def _add_glare(tex: np.ndarray, strip_len: float, cfg: SceneConfig, n: int, rng: np.random.Generator) -> None:
    """Blend soft saturated-white patches into a strip texture (sun reflections)."""
    n_ac, n_al = tex.shape[:2]
    tx = cfg.texel_m
    for _ in range(n):
        s0 = rng.uniform(0.0, strip_len)
        l0 = rng.uniform(0.2, cfg.panel_width_m - 0.2)
        rad = rng.uniform(0.12, 0.35)
        j0, j1 = max(0, int((s0 - 3 * rad) / tx)), min(n_al, int((s0 + 3 * rad) / tx) + 1)
        i0, i1 = max(0, int((l0 - 3 * rad) / tx)), min(n_ac, int((l0 + 3 * rad) / tx) + 1)
        if j1 <= j0 or i1 <= i0:
            continue
        ss = (np.arange(j0, j1) + 0.5) * tx - s0
        ll = (np.arange(i0, i1) + 0.5) * tx - l0
        a = np.exp(-(ll[:, None] ** 2 + (0.6 * ss[None, :]) ** 2) / (2 * (rad / 2) ** 2))
        a = np.clip(1.6 * a, 0.0, 1.0)[..., None]
        patch = tex[i0:i1, j0:j1].astype(np.float32)
        tex[i0:i1, j0:j1] = np.clip(patch * (1 - a) + 255.0 * a, 0, 255).astype(np.uint8)


def _ground_tile(rng: np.random.Generator) -> np.ndarray:
    """Periodic mottled ground (dry grass and soil) from 1/f-filtered noise.

    Filtering white noise in the Fourier domain makes the field periodic by construction,
    so it tiles without seams; colours stay far from the white and panel thresholds.
    """
    n = GROUND_TILE
    f = np.fft.fftfreq(n)
    fr = np.sqrt(f[:, None] ** 2 + f[None, :] ** 2)
    fr[0, 0] = 1.0
    fields = []
    for beta in (2.0, 1.4):
        spec = np.fft.fft2(rng.standard_normal((n, n))) / fr**beta
        spec[0, 0] = 0.0
        g = np.real(np.fft.ifft2(spec))
        fields.append((g - g.mean()) / g.std())
    mix = np.clip(0.5 + 0.22 * fields[0], 0.0, 1.0)[..., None]
    grass = np.array([62.0, 118.0, 104.0])
    soil = np.array([78.0, 104.0, 138.0])
    col = grass * (1 - mix) + soil * mix
    col *= (1.0 + 0.05 * fields[1])[..., None]
    return np.clip(col, 0, 175).astype(np.uint8)


def _array_strips(
    cfg: SceneConfig, origin: tuple[float, float], index: int, rng: np.random.Generator
) -> list[Strip]:
    """Lay the panels of one array into straight strips, bending for the curve option."""
    pitch = cfg.panel_length_m + cfg.gap_m
    tex1, hole1 = _panel_texture(cfg, rng)
    n_al1 = tex1.shape[1]
    # Panels per strip: one strip when straight; else before the bend, the bend pieces, the rest.
    groups: list[tuple[int, float]] = []  # (panels, heading offset)
    n = cfg.n_panels
    if cfg.curve_deg and 0 < cfg.curve_at_panel < n:
        groups.append((cfg.curve_at_panel, 0.0))
        rest = n - cfg.curve_at_panel
        per = max(1, rest // (cfg.curve_segments + 1))
        step = math.radians(cfg.curve_deg) / cfg.curve_segments
        for k in range(1, cfg.curve_segments + 1):
            take = min(per, rest)
            if take <= 0:
                break
            groups.append((take, k * step))
            rest -= take
        if rest > 0:
            groups.append((rest, math.radians(cfg.curve_deg)))
    else:
        groups.append((n, 0.0))
    heading0 = math.radians(cfg.heading_deg)
    strips: list[Strip] = []
    x, y = origin
    first_panel = 0
    for panels, dh in groups:
        tex = np.tile(tex1, (1, panels, 1))
        hole = np.tile(hole1, (1, panels))
        # per-panel brightness variation (soiling, manufacturing), deterministic
        gain = rng.normal(1.0, 0.03, size=panels)
        cols = np.repeat(gain, n_al1)[None, :, None]
        cells = ~(tex == np.array(WHITE_FRAME_BGR, np.uint8)).all(axis=2, keepdims=True)
        tex = np.where(cells, np.clip(tex * cols, 0, 255), tex).astype(np.uint8)
        if cfg.gap_panels > 0 and cfg.gap_at_panel >= 0:
            lo = max(0, cfg.gap_at_panel - first_panel)
            hi = min(panels, cfg.gap_at_panel + cfg.gap_panels - first_panel)
            if hi > lo:
                hole[:, lo * n_al1 : hi * n_al1] = True
        length = panels * pitch
        if cfg.glare:
            share = max(1, round(cfg.glare_patches * panels / n))
            _add_glare(tex, length, cfg, share, rng)
        heading = heading0 + dh
        strips.append(
            Strip(
                origin=(x, y),
                heading=heading,
                length=length,
                width=cfg.panel_width_m,
                height=cfg.surface_height_m,
                tilt=math.radians(cfg.tilt_deg),
                texel=cfg.texel_m,
                texture=np.ascontiguousarray(tex),
                hole=np.ascontiguousarray(hole),
                array_index=index,
            )
        )
        x += length * math.cos(heading)
        y += length * math.sin(heading)
        first_panel += panels
    return strips


def build_scene(cfg: SceneConfig, seed: int) -> Scene:
    """Build the field of ``cfg``; the same ``(cfg, seed)`` always gives the same scene."""
    rng = np.random.default_rng([seed, 0x5CE7E])
    strips = _array_strips(cfg, (cfg.start_x_m, cfg.y_m), 0, rng)
    if cfg.second_array:
        h = math.radians(cfg.heading_deg)
        ox = cfg.start_x_m - math.sin(h) * cfg.second_array_spacing_m
        oy = cfg.y_m + math.cos(h) * cfg.second_array_spacing_m
        strips += _array_strips(cfg, (ox, oy), 1, rng)
    return Scene(
        strips=tuple(strips),
        ground=_ground_tile(rng),
        ground_texel=cfg.ground_texel_m,
        ground_z=0.0,
        config=cfg,
    )
