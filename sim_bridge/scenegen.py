"""Random scenes for larger suites, deterministic for a seed, each checked solvable.

`generate(n, seed, kind)` draws n scenes named gen_<seed>_<k>:
- campus: 1-4 tall buildings, one in the line of attack (offset and turned at random),
  the others behind it or beside the line;
- urban: 6-15 blocks of varied heights (20-80 m) and rotations scattered over the
  start-goal corridor;
- the harder families of sim_bridge/families.py (wall, slot, slalom, grid, behind_goal,
  thin_towers, rotated_slab, side_by_side), named <family>_<seed>_<k>.
Start at z 8-12 m (goal at the same altitude), goal 80-140 m away in a random direction,
start yaw within 60 degrees of the goal bearing. A draw is rejected and redrawn when the
start or goal is within 3 m of a building (the start also within START_FACE_M of one), or
when check_scene (10 m corridor) fails. Scene k only depends on (seed, k).
"""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import yaml

from sim_bridge.families import FAMILIES
from sim_bridge.scene import TEXTURES, Building, Goal, Scene, Start, scene_from_dict, scene_to_dict
from sim_bridge.solvable import check_scene

KINDS = ("mixed", "campus", "urban") + tuple(FAMILIES)
MIN_WIDTH_M = 10.0
CLEAR_M = 3.0          # start and goal at least this far from every building
START_FACE_M = 20.0    # and the start this far from the nearest face, so the camera sees it coming
MAX_TRIES = 200

_PALETTE = [(0.62, 0.58, 0.52), (0.55, 0.62, 0.70), (0.70, 0.45, 0.35), (0.60, 0.60, 0.58),
            (0.45, 0.55, 0.65), (0.75, 0.70, 0.55), (0.50, 0.50, 0.55), (0.68, 0.52, 0.42),
            (0.40, 0.48, 0.52), (0.80, 0.78, 0.72)]


def _style(rng: np.random.Generator) -> tuple[tuple[float, float, float], str]:
    base = np.asarray(_PALETTE[int(rng.integers(len(_PALETTE)))])
    col = np.clip(base + rng.uniform(-0.06, 0.06, 3), 0.05, 0.95)
    return tuple(round(float(c), 2) for c in col), TEXTURES[int(rng.integers(len(TEXTURES)))]


def _r(v: float, q: float = 0.1) -> float:
    return round(round(v / q) * q, 3)


def _to_world(u: float, v: float, theta: float) -> tuple[float, float]:
    c, s = math.cos(theta), math.sin(theta)
    return _r(u * c - v * s), _r(u * s + v * c)


def _campus(rng: np.random.Generator, dist: float, theta: float) -> tuple[list[tuple], str]:
    """Buildings in the line frame (u along start->goal, v to the left): (u, v, sx, sy, h, yaw_rel)."""
    out = []
    # the one in the line of attack: across the line, offset a little, turned
    w_across = rng.uniform(14.0, 40.0)
    depth = rng.uniform(10.0, 24.0)
    u0 = rng.uniform(0.4, 0.6) * dist
    v0 = rng.uniform(-6.0, 6.0)
    out.append((u0, v0, depth, w_across, rng.uniform(35.0, 80.0), rng.uniform(-35.0, 35.0)))
    n_more = int(rng.integers(0, 4))
    for _ in range(n_more):
        if rng.random() < 0.5:  # behind, off to one side: competes for the view
            u = u0 + rng.uniform(15.0, 35.0)
            v = rng.choice([-1.0, 1.0]) * rng.uniform(18.0, 40.0)
        else:  # beside the line, narrowing one way around
            u = rng.uniform(0.3, 0.75) * dist
            v = rng.choice([-1.0, 1.0]) * rng.uniform(30.0, 55.0)
        out.append((u, v, rng.uniform(10.0, 25.0), rng.uniform(10.0, 30.0), rng.uniform(30.0, 80.0),
                    rng.uniform(-45.0, 45.0)))
    desc = (f"campus: {1 + n_more} high-rise(s); one {w_across:.0f} m wide across the flight line at "
            f"{u0:.0f} m of {dist:.0f} m")
    return out, desc


def _urban(rng: np.random.Generator, dist: float, theta: float) -> tuple[list[tuple], str]:
    n = int(rng.integers(6, 16))
    out = []
    for _ in range(n):
        u = rng.uniform(0.22, 0.9) * dist
        v = rng.uniform(-45.0, 45.0)
        out.append((u, v, rng.uniform(8.0, 24.0), rng.uniform(8.0, 24.0), rng.uniform(20.0, 80.0),
                    rng.uniform(0.0, 90.0)))
    return out, f"dense urban: {n} blocks of 20-80 m over the start-goal corridor"


def _draw(rng: np.random.Generator, kind: str, name: str) -> Scene | None:
    z = _r(rng.uniform(8.0, 12.0))
    dist = rng.uniform(80.0, 140.0)
    theta = rng.uniform(-math.pi, math.pi)
    sx, sy = _r(rng.uniform(-20.0, 20.0)), _r(rng.uniform(-20.0, 20.0))
    gx, gy = _r(sx + dist * math.cos(theta)), _r(sy + dist * math.sin(theta))
    yaw = math.degrees(theta) + rng.uniform(-60.0, 60.0)
    yaw = _r((yaw + 180.0) % 360.0 - 180.0, 1.0)
    if kind in FAMILIES:
        boxes, desc = FAMILIES[kind](rng, dist)
    else:
        boxes, desc = (_campus if kind == "campus" else _urban)(rng, dist, theta)
    buildings = []
    for u, v, a, b, h, yrel in boxes:
        cx, cy = _to_world(u, v, theta)
        col, tex = _style(rng)
        by = _r((math.degrees(theta) + yrel + 180.0) % 360.0 - 180.0, 1.0)
        buildings.append(Building((_r(sx + cx), _r(sy + cy)), (_r(a), _r(b), _r(h, 1.0)), by, col, tex))
    scene = Scene(name=name, start=Start((sx, sy, z), yaw), goal=Goal((gx, gy, z), 3.0),
                  time_limit_s=_r(max(150.0, 1.4 * dist + 20.0), 5.0), buildings=tuple(buildings))
    for b in buildings:
        if b.distance(np.asarray(scene.start.position)) < max(CLEAR_M, START_FACE_M):
            return None
        if b.distance(np.asarray(scene.goal.position)) < CLEAR_M:
            return None
    res = check_scene(scene, MIN_WIDTH_M)
    if not res.ok:
        return None
    description = (f"Generated ({kind}). {desc}; start at {z:.1f} m, goal {dist:.0f} m away, start yaw "
                   f"{yaw:.0f} deg. Free path: a corridor at least {MIN_WIDTH_M:.0f} m wide exists "
                   f"(grid planner path {res.path_length_m:.0f} m).")
    d = scene_to_dict(scene)
    d["description"] = description
    return scene_from_dict(d, source=name)  # through the validator, as a file would be


def generate_one(seed: int, k: int, kind: str = "mixed") -> list[Scene]:
    """Scene k of generate(n, seed, kind), as a one-element list (depends on seed and k only)."""
    if kind not in KINDS:
        raise ValueError(f"kind: expected one of {', '.join(KINDS)}, got {kind!r}")
    rng = np.random.default_rng([int(seed) & 0xFFFFFFFF, int(k)])
    kk = kind if kind != "mixed" else ("campus" if k % 2 == 0 else "urban")
    name = f"{kind}_{seed}_{k}" if kind in FAMILIES else f"gen_{seed}_{k}"
    for _ in range(MAX_TRIES):
        s = _draw(rng, kk, name)
        if s is not None:
            return [s]
    raise RuntimeError(f"{name}: no solvable {kk} scene in {MAX_TRIES} draws")


def generate(n: int, seed: int, kind: str = "mixed") -> list[Scene]:
    """n random solvable scenes; the same (n, seed, kind) always gives the same scenes."""
    if kind not in KINDS:
        raise ValueError(f"kind: expected one of {', '.join(KINDS)}, got {kind!r}")
    if n < 0:
        raise ValueError("n must be >= 0")
    return [s for k in range(n) for s in generate_one(seed, k, kind)]


def write(scenes: list[Scene], out_dir: str | Path) -> list[Path]:
    """One <name>.yaml per scene in out_dir (created); returns the paths."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    paths = []
    for s in scenes:
        p = out / f"{s.name}.yaml"
        p.write_text(yaml.safe_dump(scene_to_dict(s), sort_keys=False, default_flow_style=None, width=100),
                     encoding="utf-8")
        paths.append(p)
    return paths
