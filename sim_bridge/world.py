"""pybullet world built from a Scene: textured box buildings on a textured ground.

- Own DIRECT client per World; every pybullet call passes physicsClientId, so several
  worlds (tests, parallel episodes) can live in one process.
- Buildings are meshes with per-face UVs in metres / tile size: TinyRenderer wraps UVs,
  so a 24 m facade tile repeats at true scale instead of being stretched over each face
  (a plain GEOM_BOX maps the whole texture onto every face whatever its size). They also
  get a box collision shape so rayTestBatch / getClosestPoints work on them.
- Textures are drawn with numpy (window grids, floor slabs, per-window variation, noise:
  things optical flow can track), written as PNG to a temp dir, loaded, and the dir is
  removed at once (loadTexture copies the pixels).
- Sky: TinyRenderer leaves pixels with no body at segmentation -1 and depth 1; the
  camera paints them with an elevation gradient (sky_rgb). For a level camera a row
  gradient is what a sky at infinity looks like, so it adds no false flow.
- clearance() is the exact analytic oriented-box distance (Building.distance), not
  getClosestPoints: no contact margin, and negative inside a building.
"""
from __future__ import annotations

import math
import shutil
import tempfile
from pathlib import Path

import cv2
import numpy as np

from sim_bridge.pybullet_quiet import p

from .scene import TEXTURES, Scene

FACADE_PX = 512       # texture side in pixels
FACADE_TILE_M = 24.0  # metres one facade texture covers (8 floors of 3 m): ~21 px/m
GROUND_PX = 256
GROUND_TILE_M = 20.0  # grid lines every 10 m
GROUND_CELL_M = 100.0  # ground is a grid of quads (keeps triangles small for the rasteriser)
GROUND_MARGIN_M = 400.0  # ground extends this far beyond the scene (the camera far plane)
# TinyRenderer drops a triangle with a vertex exactly in the camera's plane (w = 0), and
# scenes start at round coordinates: shift the ground grid off round numbers.
GROUND_GRID_OFFSET_M = 0.3183

# Seeded palette for buildings without a colour: concrete, sandstone, brick, blue-grey glass.
PALETTE = np.array([[0.62, 0.60, 0.56], [0.72, 0.64, 0.50], [0.60, 0.38, 0.30],
                    [0.50, 0.58, 0.66], [0.45, 0.47, 0.50], [0.70, 0.70, 0.66]])
SKY_HORIZON = np.array([205, 222, 240], dtype=np.float32)
SKY_ZENITH = np.array([95, 150, 220], dtype=np.float32)


def _smooth_noise(rng: np.random.Generator, h: int, w: int, cell: int) -> np.ndarray:
    """Low-frequency noise in about -1..1 (bilinear upsampled coarse grid), wraps cleanly enough."""
    g = rng.standard_normal((h // cell + 1, w // cell + 1)).astype(np.float32)
    return cv2.resize(g, (w, h), interpolation=cv2.INTER_CUBIC)


# Per style: (bay width m, window width fraction of bay, window height fraction of floor)
_STYLE = {"office": (3.0, 0.6, 0.55), "glass": (1.5, 0.88, 0.8), "brick": (4.0, 0.35, 0.45),
          "concrete": (6.0, 0.9, 0.35)}


def facade_texture(style: str, base_rgb, rng: np.random.Generator) -> np.ndarray:
    """(FACADE_PX, FACADE_PX, 3) uint8 RGB facade tile; row 0 is the top (high z)."""
    n = FACADE_PX
    ppm = n / FACADE_TILE_M
    base = np.asarray(base_rgb, dtype=np.float32) * 255.0
    img = np.ones((n, n, 3), np.float32) * base
    img *= (1.0 + 0.07 * _smooth_noise(rng, n, n, 32))[..., None]  # weathering blotches
    bay_m, ww, wh = _STYLE[style]
    floor_px = 3.0 * ppm
    bay_px = bay_m * ppm
    glass = np.array([60, 75, 95], np.float32)
    for f in range(int(round(n / floor_px))):
        top = f * floor_px
        for b in range(int(round(n / bay_px))):
            left = b * bay_px
            x0, x1 = int(left + bay_px * (1 - ww) / 2), int(left + bay_px * (1 + ww) / 2)
            y0, y1 = int(top + floor_px * 0.15), int(top + floor_px * (0.15 + wh))
            r = rng.random()
            if r < 0.12:
                col = np.array([235, 210, 140], np.float32) * rng.uniform(0.8, 1.0)  # lit room
            else:
                col = glass * rng.uniform(0.6, 1.6) + rng.uniform(-10, 10, 3)
            img[y0:y1, x0:x1] = col
            if rng.random() < 0.3:  # half-drawn blind: a light band on top of the window
                img[y0:y0 + int((y1 - y0) * rng.uniform(0.2, 0.6)), x0:x1] = base * 1.15
        slab = int(top + floor_px - 0.25 * ppm)
        img[slab:int(top + floor_px)] *= 0.7  # floor slab line: a strong horizontal edge
    if style == "brick":
        img *= (1.0 + 0.10 * rng.standard_normal((n, 1, 1))).astype(np.float32)  # brick courses
    img += rng.normal(0.0, 7.0, img.shape).astype(np.float32)  # fine grain
    return np.clip(img, 0, 255).astype(np.uint8)


def ground_texture(rng: np.random.Generator) -> np.ndarray:
    """(GROUND_PX, GROUND_PX, 3) uint8 RGB: asphalt/grass patches with a 10 m grid of lines."""
    n = GROUND_PX
    asphalt = np.array([92, 92, 96], np.float32)
    grass = np.array([88, 118, 62], np.float32)
    mix = np.clip(0.5 + 0.8 * _smooth_noise(rng, n, n, 32), 0, 1)[..., None]
    img = asphalt * (1 - mix) + grass * mix
    img *= (1.0 + 0.10 * _smooth_noise(rng, n, n, 8))[..., None]
    img += rng.normal(0.0, 5.0, img.shape).astype(np.float32)
    step = n // 2  # 10 m
    for k in range(0, n, step):
        img[k:k + 3, :] = (200, 200, 190)
        img[:, k:k + 3] = (200, 200, 190)
    return np.clip(img, 0, 255).astype(np.uint8)


def _box_mesh(sx: float, sy: float, h: float, rng: np.random.Generator):
    """Vertices (box frame, centre at mid-height), indices, uvs, normals of the 4 walls + roof."""
    hx, hy, hz = sx / 2, sy / 2, h / 2
    # Each wall by its corners left-bottom, right-bottom as seen from outside, and normal.
    walls = [((hx, -hy), (hx, hy), (1, 0)), ((hx, hy), (-hx, hy), (0, 1)),
             ((-hx, hy), (-hx, -hy), (-1, 0)), ((-hx, -hy), (hx, -hy), (0, -1))]
    V, IDX, U, N = [], [], [], []
    for (a, b, nrm) in walls:
        k = len(V)
        width = math.hypot(b[0] - a[0], b[1] - a[1])
        u0 = rng.uniform(0, 1)  # random offset: faces don't all start on the same window
        V += [[a[0], a[1], -hz], [b[0], b[1], -hz], [b[0], b[1], hz], [a[0], a[1], hz]]
        U += [[u0, 0], [u0 + width / FACADE_TILE_M, 0], [u0 + width / FACADE_TILE_M, h / FACADE_TILE_M],
              [u0, h / FACADE_TILE_M]]
        N += [[nrm[0], nrm[1], 0]] * 4
        IDX += [k, k + 1, k + 2, k, k + 2, k + 3]  # counter-clockwise seen from outside
    k = len(V)
    V += [[hx, -hy, hz], [hx, hy, hz], [-hx, hy, hz], [-hx, -hy, hz]]
    U += [[hx / FACADE_TILE_M, -hy / FACADE_TILE_M], [hx / FACADE_TILE_M, hy / FACADE_TILE_M],
          [-hx / FACADE_TILE_M, hy / FACADE_TILE_M], [-hx / FACADE_TILE_M, -hy / FACADE_TILE_M]]
    N += [[0, 0, 1]] * 4
    IDX += [k, k + 1, k + 2, k, k + 2, k + 3]
    return V, IDX, U, N


def _write_png(dirpath: Path, name: str, rgb: np.ndarray) -> str:
    path = str(dirpath / f"{name}.png")
    if not cv2.imwrite(path, cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR)):
        raise RuntimeError(f"cannot write texture {path}")
    return path


class World:
    """Scene in its own pybullet DIRECT client. building_ids[i] is the body of scene.buildings[i]."""

    def __init__(self, scene: Scene, seed: int = 0):
        self.scene = scene
        self.client = p.connect(p.DIRECT)
        if self.client < 0:
            raise RuntimeError("pybullet: cannot connect in DIRECT mode")
        self.building_ids: list[int] = []
        rng = np.random.default_rng(seed)
        tmp = Path(tempfile.mkdtemp(prefix="skyservo_tex_"))
        try:
            self.ground_id = self._add_ground(tmp, rng)
            for i, b in enumerate(scene.buildings):
                self.building_ids.append(self._add_building(i, b, tmp, rng))
        except Exception:
            self.close()
            raise
        finally:
            shutil.rmtree(tmp, ignore_errors=True)
        # uid -> label lookup (0 = not a building); uids are small consecutive integers.
        self._lut = np.zeros(max([self.ground_id] + self.building_ids) + 1, np.uint16)
        for i, uid in enumerate(self.building_ids):
            self._lut[uid] = i + 1

    def _add_ground(self, tmp: Path, rng: np.random.Generator) -> int:
        c = self.client
        tex = p.loadTexture(_write_png(tmp, "ground", ground_texture(rng)), physicsClientId=c)
        pts = [np.asarray(self.scene.start.position[:2]), np.asarray(self.scene.goal.position[:2])]
        pts += [b.corners_xy() for b in self.scene.buildings]
        xy = np.vstack(pts)
        lo = np.floor((xy.min(axis=0) - GROUND_MARGIN_M) / GROUND_CELL_M) * GROUND_CELL_M + GROUND_GRID_OFFSET_M
        hi = np.ceil((xy.max(axis=0) + GROUND_MARGIN_M) / GROUND_CELL_M) * GROUND_CELL_M + GROUND_GRID_OFFSET_M
        V, IDX, U = [], [], []
        for x in np.arange(lo[0], hi[0], GROUND_CELL_M):
            for y in np.arange(lo[1], hi[1], GROUND_CELL_M):
                k = len(V)
                quad = [(x, y), (x + GROUND_CELL_M, y), (x + GROUND_CELL_M, y + GROUND_CELL_M), (x, y + GROUND_CELL_M)]
                V += [[qx, qy, 0.0] for qx, qy in quad]
                # World-anchored UVs: grid lines stay on multiples of 10 m whatever the offset.
                U += [[qx / GROUND_TILE_M, qy / GROUND_TILE_M] for qx, qy in quad]
                IDX += [k, k + 1, k + 2, k, k + 2, k + 3]
        vis = p.createVisualShape(p.GEOM_MESH, vertices=V, indices=IDX, uvs=U, normals=[[0, 0, 1]] * len(V),
                                  physicsClientId=c)
        col = p.createCollisionShape(p.GEOM_PLANE, physicsClientId=c)
        uid = p.createMultiBody(0, col, vis, physicsClientId=c)
        p.changeVisualShape(uid, -1, textureUniqueId=tex, rgbaColor=[1, 1, 1, 1], physicsClientId=c)
        return uid

    def _add_building(self, i: int, b, tmp: Path, rng: np.random.Generator) -> int:
        c = self.client
        if b.color is not None:
            color = np.asarray(b.color)
        else:
            color = np.clip(PALETTE[rng.integers(len(PALETTE))] * rng.uniform(0.85, 1.15), 0, 1)
        style = b.texture or TEXTURES[i % len(TEXTURES)]
        tex = p.loadTexture(_write_png(tmp, f"building{i}", facade_texture(style, color, rng)), physicsClientId=c)
        sx, sy, h = b.size
        V, IDX, U, N = _box_mesh(sx, sy, h, rng)
        vis = p.createVisualShape(p.GEOM_MESH, vertices=V, indices=IDX, uvs=U, normals=N, physicsClientId=c)
        col = p.createCollisionShape(p.GEOM_BOX, halfExtents=[sx / 2, sy / 2, h / 2], physicsClientId=c)
        orn = p.getQuaternionFromEuler([0, 0, math.radians(b.yaw_deg)])
        uid = p.createMultiBody(0, col, vis, basePosition=[b.center[0], b.center[1], h / 2],
                                baseOrientation=orn, physicsClientId=c)
        p.changeVisualShape(uid, -1, textureUniqueId=tex, rgbaColor=[1, 1, 1, 1], physicsClientId=c)
        return uid

    def building_label_image(self, seg: np.ndarray) -> np.ndarray:
        """Segmentation buffer (body uids, -1 = nothing) -> uint16 labels: 0 = not a building, i + 1 = building i."""
        seg = np.asarray(seg)
        out = np.zeros(seg.shape, np.uint16)
        hit = seg >= 0
        uid = seg[hit].astype(np.int64) & 0xFFFFFF  # drop link bits if a caller asked for them
        uid[uid >= len(self._lut)] = 0  # unknown bodies (markers added later) are not buildings
        out[hit] = self._lut[uid]
        return out

    def clearance(self, pos) -> float:
        """Exact min distance from pos to any building surface (negative inside one, inf without buildings)."""
        return self.scene.clearance(pos)

    def collides(self, pos, radius: float = 0.3) -> bool:
        """A sphere of radius at pos touches a building or the ground."""
        return float(pos[2]) < radius or self.clearance(pos) < radius

    @staticmethod
    def sky_rgb(elevation_rad: np.ndarray) -> np.ndarray:
        """Sky colour (..., 3) uint8 for viewing elevation angles: pale at the horizon, blue above."""
        t = np.clip(np.sin(np.asarray(elevation_rad, np.float32)), 0.0, 1.0)[..., None] ** 0.6
        return (SKY_HORIZON * (1 - t) + SKY_ZENITH * t).astype(np.uint8)

    def close(self) -> None:
        if self.client is not None and self.client >= 0:
            try:
                p.disconnect(physicsClientId=self.client)
            except p.error:
                pass
        self.client = None

    def __enter__(self) -> World:
        return self

    def __exit__(self, *exc) -> None:
        self.close()
