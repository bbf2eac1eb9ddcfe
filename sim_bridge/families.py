"""The harder scene families of `skyservo scenes generate --family F`, each the layout the learned
loop once failed on or a decision that needs a distance. Buildings are drawn in the line frame
(u along start -> goal, v to the left) as (u, v, depth along u, width along v, height, yaw vs the
line), as in scenegen; every draw still goes through scenegen's clearance and solvability checks.

- wall: one long wall across the path (80-140 m), offset so that one end is nearer.
- slot: two wide towers with a gap of 11-14 m between them, just above the 10 m corridor.
- slalom: 3-5 towers alternating left and right of the line.
- grid: a dense, regular grid of blocks (3-4 x 3-5, streets 12-16 m), turned at random.
- behind_goal: a tall building 6-20 m behind the goal, and one in the line on the way.
- thin_towers: 2-5 thin (4-7 m) and tall (60-120 m) towers near the line.
- rotated_slab: a long thin slab (40-80 x 8-12 m) across the line at 30-60 degrees.
- side_by_side: two buildings touching, of different heights: one facade to the camera.

Seeds: tune only on TUNING_SEED; report on REPORTING_SEED (docs/benchmarks.md, "Scene families").
"""
from __future__ import annotations

import numpy as np

TUNING_SEED = 1000
REPORTING_SEED = 2000


def wall(rng: np.random.Generator, dist: float) -> tuple[list[tuple], str]:
    width = rng.uniform(80.0, 140.0)
    v0 = rng.choice([-1.0, 1.0]) * rng.uniform(5.0, 30.0)
    u0 = rng.uniform(0.4, 0.6) * dist
    box = (u0, v0, rng.uniform(8.0, 14.0), width, rng.uniform(40.0, 80.0), rng.uniform(-10.0, 10.0))
    return [box], f"wall: {width:.0f} m long across the line at {u0:.0f} m, its middle {v0:+.0f} m off the line"


def slot(rng: np.random.Generator, dist: float) -> tuple[list[tuple], str]:
    gap = rng.uniform(11.0, 14.0)
    u0, c = rng.uniform(0.4, 0.6) * dist, rng.uniform(-4.0, 4.0)  # the gap's centre, near the line
    depth, h = rng.uniform(15.0, 25.0), rng.uniform(50.0, 90.0)
    out = []
    for side in (-1.0, 1.0):
        w = rng.uniform(25.0, 45.0)
        out.append((u0, c + side * (gap / 2 + w / 2), depth, w, h + rng.uniform(-10.0, 10.0), 0.0))
    return out, f"slot: a {gap:.1f} m gap between two towers at {u0:.0f} m, {c:+.1f} m off the line"


def slalom(rng: np.random.Generator, dist: float) -> tuple[list[tuple], str]:
    n = int(rng.integers(3, 6))
    first = rng.choice([-1.0, 1.0])
    out = []
    for i, u in enumerate(np.linspace(0.28, 0.8, n) * dist):
        side = first * (1.0 if i % 2 == 0 else -1.0)
        w = rng.uniform(12.0, 22.0)
        out.append((u, side * rng.uniform(2.0, 9.0), rng.uniform(10.0, 16.0), w, rng.uniform(30.0, 80.0),
                    rng.uniform(-20.0, 20.0)))
    return out, f"slalom: {n} towers alternating sides of the line"


def grid(rng: np.random.Generator, dist: float) -> tuple[list[tuple], str]:
    rows, cols = int(rng.integers(3, 5)), int(rng.integers(3, 6))
    block, street = rng.uniform(12.0, 18.0), rng.uniform(12.0, 16.0)
    pitch = block + street
    turn = rng.uniform(-35.0, 35.0)
    c, s = np.cos(np.radians(turn)), np.sin(np.radians(turn))
    u_mid, v_mid = rng.uniform(0.45, 0.55) * dist, rng.uniform(-8.0, 8.0)
    out = []
    for i in range(rows):
        for j in range(cols):
            a, b = (i - (rows - 1) / 2) * pitch, (j - (cols - 1) / 2) * pitch
            out.append((u_mid + a * c - b * s, v_mid + a * s + b * c, block, block, rng.uniform(25.0, 80.0), turn))
    return out, f"grid: {rows} x {cols} blocks of {block:.0f} m, streets {street:.0f} m, turned {turn:.0f} deg"


def behind_goal(rng: np.random.Generator, dist: float) -> tuple[list[tuple], str]:
    back = rng.uniform(6.0, 20.0)
    depth = rng.uniform(12.0, 22.0)
    w = rng.uniform(30.0, 60.0)
    out = [(dist + back + depth / 2, rng.uniform(-8.0, 8.0), depth, w, rng.uniform(60.0, 110.0),
            rng.uniform(-15.0, 15.0))]
    if rng.random() < 0.7:  # and one to avoid on the way
        out.append((rng.uniform(0.35, 0.55) * dist, rng.uniform(-5.0, 5.0), rng.uniform(10.0, 20.0),
                    rng.uniform(14.0, 30.0), rng.uniform(35.0, 80.0), rng.uniform(-30.0, 30.0)))
    return out, f"behind_goal: a {w:.0f} m wide tower {back:.0f} m behind the goal"


def thin_towers(rng: np.random.Generator, dist: float) -> tuple[list[tuple], str]:
    n = int(rng.integers(2, 6))
    out = []
    for u in np.sort(rng.uniform(0.3, 0.8, n)) * dist:
        size = rng.uniform(4.0, 7.0)
        out.append((u, rng.uniform(-10.0, 10.0), size, size, rng.uniform(60.0, 120.0), rng.uniform(0.0, 90.0)))
    return out, f"thin_towers: {n} towers of 4-7 m, 60-120 m tall"


def rotated_slab(rng: np.random.Generator, dist: float) -> tuple[list[tuple], str]:
    length, thick = rng.uniform(40.0, 80.0), rng.uniform(8.0, 12.0)
    turn = rng.choice([-1.0, 1.0]) * rng.uniform(30.0, 60.0)
    u0 = rng.uniform(0.4, 0.6) * dist
    # the slab's long side along its box y: turned by `turn` from across the line
    return [(u0, rng.uniform(-6.0, 6.0), thick, length, rng.uniform(40.0, 90.0), turn)], \
        f"rotated_slab: {length:.0f} x {thick:.0f} m at {turn:.0f} deg across the line"


def side_by_side(rng: np.random.Generator, dist: float) -> tuple[list[tuple], str]:
    w1, w2 = rng.uniform(20.0, 40.0), rng.uniform(20.0, 40.0)
    depth = rng.uniform(12.0, 22.0)
    u0 = rng.uniform(0.4, 0.6) * dist
    left = rng.uniform(-(w1 + w2) / 2 + 5.0, (w1 + w2) / 2 - 5.0)  # where they meet, off the line
    h1 = rng.uniform(35.0, 70.0)
    h2 = h1 + rng.choice([-1.0, 1.0]) * rng.uniform(10.0, 30.0)
    # touching: one's left face is the other's right face, the same front face to the camera
    return [(u0, left - w1 / 2, depth, w1, h1, 0.0), (u0, left + w2 / 2, depth, w2, max(h2, 20.0), 0.0)], \
        f"side_by_side: {w1:.0f} m and {w2:.0f} m wide buildings touching, {w1 + w2:.0f} m of facade"


FAMILIES = {f.__name__: f for f in (wall, slot, slalom, grid, behind_goal, thin_towers, rotated_slab, side_by_side)}
