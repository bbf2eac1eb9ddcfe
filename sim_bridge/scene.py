"""Scene files: box high-rises, a start pose and a GPS goal, in local ENU metres.

Format (YAML 1.2 for .yaml/.yml, so JSON syntax loads too and `1e1` is a number; .json via json):

    name: str                       required
    description: str                optional; say where the free path is
    origin: {lat, lon, alt}         optional; geodetic position of ENU (0, 0, 0), alt AMSL
    start: {position: [x, y, z], yaw_deg: 0}
    goal: {position: [x, y, z], radius: 3.0}
    time_limit_s: 150               optional
    wind: {speed_mps, direction_deg, gust_sigma_mps}   optional; the scene's own wind, over world.*
          (direction_deg: where it blows from, CCW from +x; absent: the world's, seeded)
    buildings:                      optional list
      - {center: [x, y], size: [sx, sy, height], yaw_deg: 0, color: [r, g, b], texture: office}

x east, y north, z up; yaw in degrees counter-clockwise from +x. A building stands on the
ground (z = 0 .. height), sx along its own x axis (before yaw). Vectors are stored as
tuples of floats so that the dataclasses stay frozen and hashable: use np.asarray.

Magnitudes are bounded (MAX_COORD_M, MAX_GOAL_DISTANCE_M, MAX_TIME_LIMIT_S, MAX_BUILDINGS): the
loader refuses an absurd scene with the field named instead of letting the sim or the
solvability check try to allocate for it.
"""
from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from common.config import yaml_load, yaml_problem
from common.geometry import box_signed_distance
from common.messages import DEFAULT_GOAL_RADIUS_M, Header, SceneInfo, goal_problem
from common.messages import Goal as GoalMessage

# Procedural facade styles the world knows how to draw (see world.py).
TEXTURES = ("office", "glass", "brick", "concrete")
# Start must be this far from every building and above the ground (vehicle radius + margin).
START_CLEARANCE_M = 0.5
# Magnitude limits. A scene is a few city blocks flown in minutes; far beyond that a value is a typo
# (1e12 for 1e2), and the solvability grid and the world would be sized for it (a goal 1e12 m away
# once asked for a 7 TiB grid). Generous: the public scenes span ~200 m and fly in ~3 min.
MAX_COORD_M = 10_000.0          # |x|, |y|, |z| of every position and building centre, every building size
MAX_GOAL_DISTANCE_M = 10_000.0  # start -> goal, straight line
MAX_TIME_LIMIT_S = 86_400.0     # one day of simulated flight
MAX_BUILDINGS = 10_000          # the world builds one body per building
MAX_YAW_DEG = 3600.0            # ten turns either way: any heading, and still an exact angle in float
# The local ENU frame is a flat tangent plane (common.geometry): a metre east is 1/cos(lat) as many
# degrees, so near a pole a goal a few metres away lands degrees of longitude off.
MAX_ABS_LAT_DEG = 85.0


class SceneError(ValueError):
    """A scene file is missing, unparsable or invalid. str(e) is 'SOURCE: DETAIL' (the file, then the
    field and what was expected); e.source and e.detail hold the two parts (source may be None)."""

    def __init__(self, detail: str, source: str | None = None):
        self.detail, self.source = detail, source
        super().__init__(f"{source}: {detail}" if source else detail)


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
    radius: float = DEFAULT_GOAL_RADIUS_M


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
class SceneWind:
    """A scene's own wind; each field None leaves the world's setting."""
    speed_mps: float | None = None
    direction_deg: float | None = None
    gust_sigma_mps: float | None = None


@dataclass(frozen=True)
class Scene:
    name: str
    start: Start
    goal: Goal
    description: str = ""
    origin: Origin = field(default_factory=Origin)
    time_limit_s: float = 150.0
    buildings: tuple[Building, ...] = ()
    wind: SceneWind | None = None

    def clearance(self, p: np.ndarray) -> float:
        """Min distance from p to any building surface (inf without buildings)."""
        if not self.buildings:
            return math.inf
        return float(min(b.distance(p) for b in self.buildings))


# ---------------------------------------------------------------- validation helpers

def _number(v: Any, where: str, limit: float | None = None) -> float:
    # bool is an int subclass: "yaw_deg: true" is a typo, not 1.
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        raise SceneError(f"{where}: expected a number, got {v!r}")
    if not math.isfinite(v):
        raise SceneError(f"{where}: expected a finite number, got {v!r}")
    if limit is not None and abs(v) > limit:
        raise SceneError(f"{where}: expected a number within +-{limit:g}, got {v!r}")
    return float(v)


def _vector(v: Any, n: int, where: str, positive: bool = False, limit: float = MAX_COORD_M) -> tuple[float, ...]:
    what = f"{n} positive numbers" if positive else f"{n} finite numbers"
    ok = isinstance(v, (list, tuple)) and len(v) == n
    ok = ok and all(not isinstance(x, bool) and isinstance(x, (int, float)) and math.isfinite(x) for x in v)
    if ok and positive:
        ok = all(x > 0 for x in v)
    if not ok:
        raise SceneError(f"{where}: expected {what}, got {v!r}")
    if any(abs(x) > limit for x in v):
        raise SceneError(f"{where}: expected every value within +-{limit:g} m, got {v!r}")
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
        yaw_deg=_number(d.get("yaw_deg", 0.0), f"{where}.yaw_deg", MAX_YAW_DEG),
        color=color,
        texture=texture,
    )


_TOP = {"name", "description", "origin", "start", "goal", "time_limit_s", "buildings", "wind"}
MAX_WIND_MPS = 40.0  # a storm; a multirotor's top speed is half that


def scene_from_dict(d: Any, source: str = "<dict>") -> Scene:
    """Validate a parsed scene; SceneError messages start with the source and name the field."""
    try:
        return _scene_from_dict(d)
    except SceneError as e:
        raise SceneError(e.detail, source) from None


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
    if not -MAX_ABS_LAT_DEG <= origin.lat <= MAX_ABS_LAT_DEG:
        raise SceneError(f"origin.lat: expected -{MAX_ABS_LAT_DEG:g}..{MAX_ABS_LAT_DEG:g}, got {origin.lat}")
    if not -180.0 <= origin.lon <= 180.0:
        raise SceneError(f"origin.lon: expected -180..180, got {origin.lon}")

    s = _mapping(d["start"], "start", {"position", "yaw_deg"}, {"position"})
    start = Start(_vector(s["position"], 3, "start.position"), _number(s.get("yaw_deg", 0.0), "start.yaw_deg",
                                                                        MAX_YAW_DEG))
    g = _mapping(d["goal"], "goal", {"position", "radius"}, {"position"})
    goal = Goal(_vector(g["position"], 3, "goal.position"),
                _number(g.get("radius", DEFAULT_GOAL_RADIUS_M), "goal.radius"))
    if goal.radius <= 0:
        raise SceneError(f"goal.radius: expected a positive number, got {goal.radius}")
    if goal.position[2] < 0:
        raise SceneError(f"goal.position: z must be >= 0 (above the ground), got {goal.position[2]}")
    dist = math.dist(start.position, goal.position)
    if dist > MAX_GOAL_DISTANCE_M:
        raise SceneError(f"goal.position: {dist:.0f} m from start.position; at most {MAX_GOAL_DISTANCE_M:g} m")
    # what control will be sent: its own check, so a scene never carries a goal control refuses
    bad = goal_problem(GoalMessage(lat_deg=origin.lat, lon_deg=origin.lon, alt_amsl=origin.alt + goal.position[2],
                                   radius_m=goal.radius))
    if bad:
        raise SceneError(f"goal: control would refuse it: {bad} (origin.alt + goal.position z, goal.radius)")

    time_limit = _number(d.get("time_limit_s", 150.0), "time_limit_s")
    if not 0 < time_limit <= MAX_TIME_LIMIT_S:
        raise SceneError(f"time_limit_s: expected a positive number up to {MAX_TIME_LIMIT_S:g} s (a day), "
                         f"got {time_limit:g}")

    raw = d.get("buildings", [])
    if raw is None:
        raw = []
    if not isinstance(raw, list):
        raise SceneError(f"buildings: expected a list, got {raw!r}")
    if len(raw) > MAX_BUILDINGS:
        raise SceneError(f"buildings: at most {MAX_BUILDINGS}, got {len(raw)}")
    buildings = tuple(_building(b, f"buildings[{i}]") for i, b in enumerate(raw))

    if start.position[2] < START_CLEARANCE_M:
        raise SceneError(f"start.position: z must be >= {START_CLEARANCE_M} m above the ground, "
                         f"got {start.position[2]}")
    for i, b in enumerate(buildings):
        if b.distance(start.position) < START_CLEARANCE_M:
            raise SceneError(f"start.position: inside or within {START_CLEARANCE_M} m of buildings[{i}]")
        if b.distance(goal.position) < 0:
            raise SceneError(f"goal.position: inside buildings[{i}]")
    return Scene(name=name, description=description, origin=origin, start=start, goal=goal,
                 time_limit_s=time_limit, buildings=buildings, wind=_wind(d.get("wind")))


def _wind(d: Any) -> SceneWind | None:
    if d is None:
        return None
    w = _mapping(d, "wind", {"speed_mps", "direction_deg", "gust_sigma_mps"})

    def speed(k: str) -> float | None:
        if k not in w:
            return None
        v = _number(w[k], f"wind.{k}")
        if not 0 <= v <= MAX_WIND_MPS:
            raise SceneError(f"wind.{k}: expected 0..{MAX_WIND_MPS:g} m/s, got {v:g}")
        return v
    direction = _number(w["direction_deg"], "wind.direction_deg", MAX_YAW_DEG) if "direction_deg" in w else None
    return SceneWind(speed("speed_mps"), direction, speed("gust_sigma_mps"))


def load_scene(path: str | Path) -> Scene:
    """Read and validate a .yaml/.yml/.json scene file."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as e:
        raise SceneError(f"cannot read scene file ({e.strerror or e})", str(path)) from None
    except UnicodeDecodeError:
        raise SceneError("not a UTF-8 text file", str(path)) from None
    try:
        if path.suffix.lower() == ".json":
            d = json.loads(text)
        elif path.suffix.lower() in (".yaml", ".yml"):
            d = yaml_load(text)
        else:
            raise SceneError(f"unknown scene file type {path.suffix!r} (use .yaml, .yml or .json)", str(path))
    except json.JSONDecodeError as e:
        raise SceneError(f"cannot parse scene file: {e}", str(path)) from None
    except yaml.YAMLError as e:
        raise SceneError(f"cannot parse scene file: {yaml_problem(e)}", str(path)) from None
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
        **({"wind": {k: v for k, v in vars(scene.wind).items() if v is not None}} if scene.wind else {}),
    }


def scene_info(scene: Scene, vehicle: str) -> SceneInfo:
    """The buildings as the wire's SceneInfo: one row [cx, cy, sx, sy, height, yaw_enu_rad] each."""
    rows = [[*b.center, *b.size, math.radians(b.yaw_deg)] for b in scene.buildings]
    return SceneInfo(header=Header(vehicle, 0, 0, "enu"), name=scene.name,
                     buildings=np.asarray(rows, np.float64).reshape(-1, 6))


SCENE_SUFFIXES = (".yaml", ".yml", ".json")


def scene_files(paths) -> list[Path]:
    """Files as given, plus every .yaml/.yml/.json directly in each folder (sorted); a missing path stays in
    the list so that the check reports it."""
    out: list[Path] = []
    for p in map(Path, paths):
        if p.is_dir():
            out.extend(sorted(f for f in p.iterdir() if f.is_file() and f.suffix.lower() in SCENE_SUFFIXES))
        else:
            out.append(p)
    return out
