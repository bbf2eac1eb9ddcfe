"""Is a scene solvable? A grid planner over the building footprints at flight altitude.

`check_scene(scene, min_width_m=10)` lays an occupancy grid (cell_m cells) over the scene's
bounding box (start, goal, every footprint corner, plus MARGIN_M on each side). A cell is
blocked when its centre, taken at the lowest flight altitude (min of start z and goal z),
is closer than min_width_m / 2 to a building: the exact distance to the rotated box, so a
building lower than the flight altitude only blocks if its roof is within min_width_m / 2
below. The free cells are therefore exactly the centres of discs of diameter min_width_m
that touch no building, and a chain of free cells from start to goal is a corridor at
least min_width_m wide (up to one cell of discretisation; diagonal steps never cut between
two blocked cells). The search is an 8-connected wavefront (numpy, vectorised), so it gives
the shortest grid path too. Reaching any free cell within the goal radius counts.

The ground does not count as an obstacle (flight altitude ~10 m, min_width 10 m).
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from sim_bridge.scene import Scene, SceneError, load_scene

MARGIN_M = 60.0  # free space around the scene's bounding box the planner may use
# The wavefront keeps ~130 bytes per cell (distances, and per line family cell indices, offsets and
# segment ids): 4e6 cells (2 km x 2 km at 1 m) is ~0.5 GB. A larger scene needs a coarser --cell.
MAX_GRID_CELLS = 4_000_000
_SQRT2 = math.sqrt(2.0)


@dataclass
class CheckResult:
    ok: bool
    reason: str
    path_length_m: float | None = None
    path_xy: np.ndarray | None = None  # (N, 2) world x, y from start to goal when ok


def _footprint_distance(b, xs: np.ndarray, ys: np.ndarray, z: float) -> np.ndarray:
    """Exact distance from points (xs, ys broadcast, at altitude z) to building b (<= 0 inside)."""
    c, s = math.cos(math.radians(b.yaw_deg)), math.sin(math.radians(b.yaw_deg))
    dx, dy = xs - b.center[0], ys - b.center[1]
    qx = np.abs(c * dx + s * dy) - b.size[0] / 2.0
    qy = np.abs(-s * dx + c * dy) - b.size[1] / 2.0
    qz = z - b.size[2]  # above the roof: > 0 (buildings stand on the ground, z >= 0 here)
    out = np.sqrt(np.maximum(qx, 0.0) ** 2 + np.maximum(qy, 0.0) ** 2 + max(qz, 0.0) ** 2)
    inside = np.minimum(np.maximum(qx, qy), 0.0) if qz <= 0 else 0.0
    return out + inside


def _grid(scene: Scene, cell_m: float) -> tuple[np.ndarray, int, int]:
    """(lower corner x, y; nx; ny) of the planner's grid over the scene."""
    pts = [scene.start.position[:2], scene.goal.position[:2]]
    for b in scene.buildings:
        pts.extend(b.corners_xy())
    pts = np.asarray(pts, dtype=np.float64)
    lo = pts.min(axis=0) - MARGIN_M
    hi = pts.max(axis=0) + MARGIN_M
    return lo, int(math.ceil((hi[0] - lo[0]) / cell_m)) + 1, int(math.ceil((hi[1] - lo[1]) / cell_m)) + 1


def occupancy(scene: Scene, min_width_m: float = 10.0, cell_m: float = 1.0):
    """(blocked bool (ny, nx), x0, y0, z_flight): cell (i, j) centre is (x0 + j*cell, y0 + i*cell)."""
    lo, nx, ny = _grid(scene, cell_m)
    xs = lo[0] + cell_m * np.arange(nx)
    ys = lo[1] + cell_m * np.arange(ny)
    z = min(scene.start.position[2], scene.goal.position[2])
    blocked = np.zeros((ny, nx), dtype=bool)
    r = min_width_m / 2.0
    for b in scene.buildings:
        # only the window the building (grown by r) can touch
        cxy = b.corners_xy()
        j0 = max(int(math.floor((cxy[:, 0].min() - r - lo[0]) / cell_m)), 0)
        j1 = min(int(math.ceil((cxy[:, 0].max() + r - lo[0]) / cell_m)) + 1, nx)
        i0 = max(int(math.floor((cxy[:, 1].min() - r - lo[1]) / cell_m)), 0)
        i1 = min(int(math.ceil((cxy[:, 1].max() + r - lo[1]) / cell_m)) + 1, ny)
        if j0 >= j1 or i0 >= i1:
            continue
        d = _footprint_distance(b, xs[None, j0:j1], ys[i0:i1, None], z)
        blocked[i0:i1, j0:j1] |= d < r
    return blocked, float(lo[0]), float(lo[1]), float(z)


# 8-connected moves (di, dj, length in cells)
_MOVES = [(0, 1, 1.0), (0, -1, 1.0), (1, 0, 1.0), (-1, 0, 1.0),
          (1, 1, _SQRT2), (1, -1, _SQRT2), (-1, 1, _SQRT2), (-1, -1, _SQRT2)]


def _sl(d: int, n: int, src: bool) -> slice:
    """Slices so that dst[k] = src[k - d] along one axis (move of +d)."""
    if d > 0:
        return slice(0, n - d) if src else slice(d, n)
    if d < 0:
        return slice(-d, n) if src else slice(0, n + d)
    return slice(0, n)


def _move_penalties(blocked: np.ndarray) -> list[np.ndarray]:
    """Per move, on the destination slice: 0 where the move is allowed, inf where not."""
    ny, nx = blocked.shape
    out = []
    for di, dj, _ in _MOVES:
        dst = blocked[_sl(di, ny, False), _sl(dj, nx, False)]
        bad = dst.copy()
        if di and dj:  # no corner cutting: both orthogonal neighbours must be free
            bad |= blocked[_sl(di, ny, True), _sl(dj, nx, False)]   # (i - di, j)
            bad |= blocked[_sl(di, ny, False), _sl(dj, nx, True)]   # (i, j - dj)
        out.append(np.where(bad, np.inf, 0.0))
    return out


def _wavefront_jacobi(blocked: np.ndarray, seeds: np.ndarray, cell_m: float) -> np.ndarray:
    """Reference: plain 8-neighbour relaxation, one cell per round (slow; used by the tests)."""
    ny, nx = blocked.shape
    D = np.full((ny, nx), np.inf)
    D[seeds & ~blocked] = 0.0
    pen = _move_penalties(blocked)
    steps = [(_sl(di, ny, False), _sl(dj, nx, False), _sl(di, ny, True), _sl(dj, nx, True), w * cell_m + p)
             for (di, dj, w), p in zip(_MOVES, pen, strict=False)]
    for _ in range(ny * nx):
        before = D.copy()
        for a, b, c, d, wp in steps:
            np.minimum(D[a, b], D[c, d] + wp, out=D[a, b])
        if np.array_equal(before, D):
            break
    return D


_UNK = 1.0e5  # "not reached yet" (m): finite, above any real path length in a scene grid
_BIG = 2.5e5  # per-run offset (> _UNK) that keeps a segmented cumulative minimum inside its run


def _line_families(blocked: np.ndarray, cell_m: float) -> list[tuple]:
    """Every row, column, diagonal and anti-diagonal of the grid, concatenated per family.

    Per family: (cells, pos, seg_fwd, seg_bwd). cells are flat indices with the sentinel
    ny*nx (a blocked cell) between lines; runs are broken wherever the step from one cell to
    the next is not allowed (either cell blocked, or for a diagonal a blocked corner cell).
    """
    ny, nx = blocked.shape
    n = ny * nx
    idx = np.arange(n).reshape(ny, nx)
    bl = np.append(blocked.ravel(), True)

    def joined(lines) -> np.ndarray:
        parts = []
        for ln in lines:
            parts.append(ln)
            parts.append(np.array([n]))
        return np.concatenate(parts)

    fams = [(joined(idx), cell_m), (joined(idx.T), cell_m),
            (joined(np.diagonal(idx, d) for d in range(-(ny - 1), nx)), _SQRT2 * cell_m),
            (joined(np.diagonal(idx[:, ::-1], d) for d in range(-(ny - 1), nx)), _SQRT2 * cell_m)]
    out = []
    for cells, w in fams:
        a, b = cells[:-1], cells[1:]
        bad = bl[a] | bl[b]
        ok = ~bad
        ai, aj = np.divmod(a[ok], nx)
        bi, bj = np.divmod(b[ok], nx)
        bad[ok] = blocked[bi, aj] | blocked[ai, bj]  # corners (== a, b themselves for straight steps)
        seg_f = np.concatenate([[0], np.cumsum(bad)]) * _BIG
        seg_b = np.concatenate([[0], np.cumsum(bad[::-1])]) * _BIG
        pos = w * np.arange(len(cells))
        out.append((cells, pos, seg_f, seg_b))
    return out


def _wavefront(blocked: np.ndarray, seeds: np.ndarray, cell_m: float) -> np.ndarray:
    """Shortest 8-connected path length (m) from the seed cells to every cell (inf if unreachable).

    Relaxation to the same fixed point as 8-neighbour Dijkstra, but each round sweeps every
    straight line of the grid (rows, columns, both diagonals) both ways at once with a
    segmented cumulative minimum, so a round carries distances along a whole straight run;
    rounds repeat until nothing improves (about one per turn of the shortest paths).
    """
    ny, nx = blocked.shape
    n = ny * nx
    D = np.full(n + 1, _UNK)
    D[:n][seeds.ravel()] = 0.0
    bl = blocked.ravel()
    D[:n][bl] = _UNK
    fams = _line_families(blocked, cell_m)
    for _ in range(4 * (ny + nx) + 10):
        before = D.copy()
        for cells, pos, seg_f, seg_b in fams:
            x = D[cells]
            np.minimum(x, np.minimum.accumulate(x - pos - seg_f) + seg_f + pos, out=x)
            xr = x[::-1]
            np.minimum(xr, np.minimum.accumulate(xr - pos - seg_b) + seg_b + pos, out=xr)
            D[cells] = x
            D[n] = _UNK
            D[:n][bl] = _UNK
        if not (before - D > 1e-3).any():
            break
    D = np.maximum(D[:n].reshape(ny, nx), 0.0)  # rounding in the offsets: ~1e-6 m
    D[seeds.reshape(ny, nx) & ~blocked] = 0.0
    D[D >= _UNK / 2] = np.inf
    return D


def _trace(D: np.ndarray, end: tuple[int, int], blocked: np.ndarray, cell_m: float) -> list[tuple[int, int]]:
    """Walk from end down the distance field to a seed (D == 0)."""
    ny, nx = D.shape
    path = [end]
    i, j = end
    for _ in range(ny * nx):
        if D[i, j] <= 1e-9:
            break
        best, bi, bj = math.inf, i, j
        for di, dj, w in _MOVES:
            pi, pj = i - di, j - dj  # predecessor that moved (di, dj) into (i, j)
            if not (0 <= pi < ny and 0 <= pj < nx) or blocked[pi, pj]:
                continue
            if di and dj and (blocked[pi, j] or blocked[i, pj]):
                continue
            v = D[pi, pj] + w * cell_m
            if v < best:
                best, bi, bj = v, pi, pj
        if (bi, bj) == (i, j) or best >= D[i, j] + 1e-3:  # no predecessor explains D: stop
            break
        i, j = bi, bj
        path.append((i, j))
    return path[::-1]


def _nearest_building(scene: Scene, p) -> tuple[int, float]:
    d = [float(b.distance(np.asarray(p, dtype=np.float64))) for b in scene.buildings]
    k = int(np.argmin(d))
    return k, d[k]


def check_scene(scene: Scene, min_width_m: float = 10.0, cell_m: float = 1.0) -> CheckResult:
    """ok iff a corridor at least min_width_m wide joins start and goal (within its radius) at flight altitude."""
    if min_width_m <= 0 or cell_m <= 0:
        raise ValueError("min_width_m and cell_m must be positive")
    _, nx, ny = _grid(scene, cell_m)
    if nx * ny > MAX_GRID_CELLS:
        return CheckResult(False, f"the planner's grid would be {nx} x {ny} cells of {cell_m:g} m, more than "
                                  f"{MAX_GRID_CELLS:.0e}; check with a larger --cell (at least "
                                  f"{math.ceil(10 * cell_m * math.sqrt(nx * ny / MAX_GRID_CELLS)) / 10:g} m)")
    r = min_width_m / 2.0
    sx, sy, sz = scene.start.position
    gx, gy, gz = scene.goal.position
    if scene.buildings:
        k, d = _nearest_building(scene, (sx, sy, min(sz, gz)))
        if d < r:
            return CheckResult(False, f"start is {d:.1f} m from buildings[{k}] at flight altitude; "
                                      f"needs {r:.1f} m (half of {min_width_m:g} m)")
    blocked, x0, y0, z = occupancy(scene, min_width_m, cell_m)
    ny, nx = blocked.shape
    xs = x0 + cell_m * np.arange(nx)
    ys = y0 + cell_m * np.arange(ny)
    free = ~blocked
    # start: the free cells within one cell of the start point
    ds = np.hypot(xs[None, :] - sx, ys[:, None] - sy)
    seeds = free & (ds <= cell_m * _SQRT2 / 2.0 + 1e-9)
    if not seeds.any():
        seeds = free & (ds <= cell_m * _SQRT2 + 1e-9)
    if not seeds.any():
        return CheckResult(False, f"start cell is blocked (no free cell within {cell_m:g} m of the start)")
    dg = np.hypot(xs[None, :] - gx, ys[:, None] - gy)
    reach = max(scene.goal.radius, cell_m * _SQRT2 / 2.0)
    target = free & (dg <= reach + 1e-9)
    if not target.any():
        k, d = _nearest_building(scene, (gx, gy, z)) if scene.buildings else (-1, math.inf)
        return CheckResult(False, f"goal is blocked: no point within its {scene.goal.radius:g} m radius is "
                                  f"{r:.1f} m clear of the buildings (buildings[{k}] is {d:.1f} m from the goal)")
    D = _wavefront(blocked, seeds, cell_m)
    Dt = np.where(target, D, np.inf)
    flat = int(np.argmin(Dt))
    best = float(Dt.flat[flat])
    if not math.isfinite(best):
        return CheckResult(False, f"no corridor {min_width_m:g} m wide joins start and goal at flight "
                                  f"altitude {z:.1f} m")
    end = divmod(flat, nx)
    cells = _trace(D, end, blocked, cell_m)
    path = np.array([[xs[j], ys[i]] for i, j in cells], dtype=np.float64)
    path = np.vstack([[sx, sy], path, [gx, gy]])
    length = float(np.sum(np.linalg.norm(np.diff(path, axis=0), axis=1)))
    return CheckResult(True, f"corridor >= {min_width_m:g} m wide, grid path {length:.1f} m", length, path)


def check_path(path: str | Path, min_width_m: float = 10.0, cell_m: float = 1.0) -> CheckResult:
    """Load a scene file and check it; a file that does not load is not ok, with the loader's message
    (without the file name, which the caller has)."""
    try:
        scene = load_scene(path)
    except SceneError as e:
        return CheckResult(False, e.detail)  # the field and what was expected; the caller names the file
    return check_scene(scene, min_width_m, cell_m)


def widest_corridor(scene: Scene, lo: float = 0.5, hi: float = 80.0, tol: float = 0.5, cell_m: float = 1.0) -> float:
    """The largest corridor width (m, within tol) for which check_scene passes; 0.0 if not even lo."""
    if not check_scene(scene, lo, cell_m).ok:
        return 0.0
    if check_scene(scene, hi, cell_m).ok:
        return hi
    while hi - lo > tol:
        mid = (lo + hi) / 2.0
        if check_scene(scene, mid, cell_m).ok:
            lo = mid
        else:
            hi = mid
    return lo
