"""Scene files: box high-rises, a start pose and a GPS goal, in local ENU metres.

Format (YAML via yaml.safe_load for .yaml/.yml, so JSON syntax loads too; .json via json):

    name: str                       required
    description: str                optional; say where the free path is
    origin: {lat, lon, alt}         optional; geodetic position of ENU (0, 0, 0), alt AMSL
    start: {position: [x, y, z], yaw_deg: 0}
    goal: {position: [x, y, z], radius: 3.0}
    time_limit_s: 150               optional
    buildings:                      optional list
      - {center: [x, y], size: [sx, sy, height], yaw_deg: 0, color: [r, g, b], texture: office}

x east, y north, z up; yaw in degrees counter-clockwise from +x. A building stands on the
ground (z = 0 .. height), sx along its own x axis (before yaw). Vectors are stored as
tuples of floats so that the dataclasses stay frozen and hashable: use np.asarray.
"""
from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from common.geometry import box_signed_distance

# Procedural facade styles the world knows how to draw (see world.py).
TEXTURES = ("office", "glass", "brick", "concrete")
# Start must be this far from every building and above the ground (vehicle radius + margin).
START_CLEARANCE_M = 0.5


class SceneError(ValueError):
    """A scene file is missing, unparsable or invalid; the message names the file or field."""


@dataclass(frozen=True)
class Origin:
    lat: float = 47.3769
    lon: float = 8.5417
    alt: float = 408.0


@dataclass(frozen=True)
class Start:
    position: tuple[float, float, float]
    yaw_deg: float = 0.0

    @property
    def yaw_rad(self) -> float:
        return math.radians(self.yaw_deg)


@dataclass(frozen=True)
class Goal:
    position: tuple[float, float, float]
    radius: float = 3.0


@dataclass(frozen=True)
class Building:
    center: tuple[float, float]
    size: tuple[float, float, float]
    yaw_deg: float = 0.0
    color: tuple[float, float, float] | None = None
    texture: str | None = None

    def to_local(self, p: np.ndarray) -> np.ndarray:
        """World point(s) (..., 3) -> box frame (origin at footprint centre on the ground)."""
        p = np.asarray(p, dtype=np.float64)
        c, s = math.cos(math.radians(self.yaw_deg)), math.sin(math.radians(self.yaw_deg))
        dx, dy = p[..., 0] - self.center[0], p[..., 1] - self.center[1]
        return np.stack([c * dx + s * dy, -s * dx + c * dy, p[..., 2]], axis=-1)

    def distance(self, p: np.ndarray) -> np.ndarray:
        """Exact signed distance from point(s) (..., 3) to the box surface (negative inside)."""
        return box_signed_distance(p, self.center, self.size, math.radians(self.yaw_deg))

    def contains_xy(self, x: float, y: float, margin: float = 0.0) -> bool:
        """True if (x, y) lies inside the footprint grown by margin (a box, not rounded)."""
        q = self.to_local(np.array([x, y, 0.0]))
        return abs(q[0]) <= self.size[0] / 2.0 + margin and abs(q[1]) <= self.size[1] / 2.0 + margin

    def corners_xy(self) -> np.ndarray:
        """(4, 2) footprint corners in world x, y, counter-clockwise."""
        c, s = math.cos(math.radians(self.yaw_deg)), math.sin(math.radians(self.yaw_deg))
        hx, hy = self.size[0] / 2.0, self.size[1] / 2.0
        local = np.array([[hx, hy], [-hx, hy], [-hx, -hy], [hx, -hy]])
        R = np.array([[c, -s], [s, c]])
        return local @ R.T + np.asarray(self.center)


@dataclass(frozen=True)
class Scene:
    name: str
    start: Start
    goal: Goal
    description: str = ""
    origin: Origin = field(default_factory=Origin)
    time_limit_s: float = 150.0
    buildings: tuple[Building, ...] = ()

    def clearance(self, p: np.ndarray) -> float:
        """Min distance from p to any building surface (inf without buildings)."""
        if not self.buildings:
            return math.inf
        return float(min(b.distance(p) for b in self.buildings))


# ---------------------------------------------------------------- validation helpers

def _number(v: Any, where: str) -> float:
    # bool is an int subclass: "yaw_deg: true" is a typo, not 1.
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        raise SceneError(f"{where}: expected a number, got {v!r}")
    if not math.isfinite(v):
        raise SceneError(f"{where}: expected a finite number, got {v!r}")
    return float(v)


def _vector(v: Any, n: int, where: str, positive: bool = False) -> tuple[float, ...]:
    what = f"{n} positive numbers" if positive else f"{n} finite numbers"
    ok = isinstance(v, (list, tuple)) and len(v) == n
    ok = ok and all(not isinstance(x, bool) and isinstance(x, (int, float)) and math.isfinite(x) for x in v)
    if ok and positive:
        ok = all(x > 0 for x in v)
    if not ok:
        raise SceneError(f"{where}: expected {what}, got {v!r}")
    return tuple(float(x) for x in v)


def _mapping(v: Any, where: str, allowed: set[str], required: set[str] = frozenset()) -> dict:
    if not isinstance(v, dict):
        raise SceneError(f"{where}: expected a mapping, got {v!r}")
    for k in v:
        if k not in allowed:
            raise SceneError(f"{where}.{k}: unknown key (allowed: {', '.join(sorted(allowed))})")
    for k in sorted(required):
        if k not in v:
            raise SceneError(f"{where}.{k}: required")
    return v


def _string(v: Any, where: str) -> str:
    if not isinstance(v, str):
        raise SceneError(f"{where}: expected a string, got {v!r}")
    return v


def _building(d: Any, where: str) -> Building:
    d = _mapping(d, where, {"center", "size", "yaw_deg", "color", "texture"}, {"center", "size"})
    color = d.get("color")
    if color is not None:
        color = _vector(color, 3, f"{where}.color")
        if not all(0.0 <= x <= 1.0 for x in color):
            raise SceneError(f"{where}.color: expected 3 numbers in 0..1, got {d['color']!r}")
    texture = d.get("texture")
    if texture is not None:
        texture = _string(texture, f"{where}.texture")
        if texture not in TEXTURES:
            raise SceneError(f"{where}.texture: unknown texture {texture!r} (known: {', '.join(TEXTURES)})")
    return Building(
        center=_vector(d["center"], 2, f"{where}.center"),
        size=_vector(d["size"], 3, f"{where}.size", positive=True),
        yaw_deg=_number(d.get("yaw_deg", 0.0), f"{where}.yaw_deg"),
        color=color,
        texture=texture,
    )


_TOP = {"name", "description", "origin", "start", "goal", "time_limit_s", "buildings"}


def scene_from_dict(d: Any, source: str = "<dict>") -> Scene:
    """Validate a parsed scene; SceneError messages start with the source and name the field."""
    try:
        return _scene_from_dict(d)
    except SceneError as e:
        raise SceneError(f"{source}: {e}") from None


def _scene_from_dict(d: Any) -> Scene:
    if not isinstance(d, dict):
        raise SceneError(f"top level: expected a mapping, got {type(d).__name__}")
    for k in d:
        if k not in _TOP:
            raise SceneError(f"{k}: unknown top-level key (allowed: {', '.join(sorted(_TOP))})")
    for k in ("name", "start", "goal"):
        if k not in d:
            raise SceneError(f"{k}: required")
    name = _string(d["name"], "name")
    if not name.strip():
        raise SceneError("name: must not be empty")
    description = _string(d.get("description", ""), "description")

    o = _mapping(d.get("origin", {}), "origin", {"lat", "lon", "alt"})
    dflt = Origin()
    origin = Origin(
        lat=_number(o.get("lat", dflt.lat), "origin.lat"),
        lon=_number(o.get("lon", dflt.lon), "origin.lon"),
        alt=_number(o.get("alt", dflt.alt), "origin.alt"),
    )
    if not -90.0 <= origin.lat <= 90.0:
        raise SceneError(f"origin.lat: expected -90..90, got {origin.lat}")
    if not -180.0 <= origin.lon <= 180.0:
        raise SceneError(f"origin.lon: expected -180..180, got {origin.lon}")

    s = _mapping(d["start"], "start", {"position", "yaw_deg"}, {"position"})
    start = Start(_vector(s["position"], 3, "start.position"), _number(s.get("yaw_deg", 0.0), "start.yaw_deg"))
    g = _mapping(d["goal"], "goal", {"position", "radius"}, {"position"})
    goal = Goal(_vector(g["position"], 3, "goal.position"), _number(g.get("radius", 3.0), "goal.radius"))
    if goal.radius <= 0:
        raise SceneError(f"goal.radius: expected a positive number, got {goal.radius}")
    if goal.position[2] < 0:
        raise SceneError(f"goal.position: z must be >= 0 (above the ground), got {goal.position[2]}")

    time_limit = _number(d.get("time_limit_s", 150.0), "time_limit_s")
    if time_limit <= 0:
        raise SceneError(f"time_limit_s: expected a positive number, got {time_limit}")

    raw = d.get("buildings", [])
    if raw is None:
        raw = []
    if not isinstance(raw, list):
        raise SceneError(f"buildings: expected a list, got {raw!r}")
    buildings = tuple(_building(b, f"buildings[{i}]") for i, b in enumerate(raw))

    if start.position[2] < START_CLEARANCE_M:
        raise SceneError(f"start.position: z must be >= {START_CLEARANCE_M} m above the ground, got {start.position[2]}")
    for i, b in enumerate(buildings):
        if b.distance(start.position) < START_CLEARANCE_M:
            raise SceneError(f"start.position: inside or within {START_CLEARANCE_M} m of buildings[{i}]")
        if b.distance(goal.position) < 0:
            raise SceneError(f"goal.position: inside buildings[{i}]")
    return Scene(name=name, description=description, origin=origin, start=start, goal=goal,
                 time_limit_s=time_limit, buildings=buildings)


def load_scene(path: str | Path) -> Scene:
    """Read and validate a .yaml/.yml/.json scene file."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as e:
        raise SceneError(f"{path}: cannot read scene file ({e.strerror or e})") from None
    except UnicodeDecodeError:
        raise SceneError(f"{path}: not a UTF-8 text file") from None
    try:
        if path.suffix.lower() == ".json":
            d = json.loads(text)
        elif path.suffix.lower() in (".yaml", ".yml"):
            d = yaml.safe_load(text)
        else:
            raise SceneError(f"{path}: unknown scene file type {path.suffix!r} (use .yaml, .yml or .json)")
    except (json.JSONDecodeError, yaml.YAMLError) as e:
        raise SceneError(f"{path}: cannot parse scene file: {e}") from None
    return scene_from_dict(d, source=str(path))


def scene_to_dict(scene: Scene) -> dict:
    """Plain dict (lists, floats, str) that scene_from_dict reads back to an equal Scene."""
    def building(b: Building) -> dict:
        d: dict = {"center": list(b.center), "size": list(b.size), "yaw_deg": b.yaw_deg}
        if b.color is not None:
            d["color"] = list(b.color)
        if b.texture is not None:
            d["texture"] = b.texture
        return d

    return {
        "name": scene.name,
        "description": scene.description,
        "origin": {"lat": scene.origin.lat, "lon": scene.origin.lon, "alt": scene.origin.alt},
        "start": {"position": list(scene.start.position), "yaw_deg": scene.start.yaw_deg},
        "goal": {"position": list(scene.goal.position), "radius": scene.goal.radius},
        "time_limit_s": scene.time_limit_s,
        "buildings": [building(b) for b in scene.buildings],
    }
