"""Scene suite: every public scene loads and is solvable; the checker, the generator and `scenes` CLI."""
from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np
import pytest

from deploy.cli.scenes import add_parser, run
from sim_bridge import scenegen
from sim_bridge.scene import Building, Goal, Scene, Start, load_scene, scene_to_dict
from sim_bridge.solvable import _wavefront, _wavefront_jacobi, check_path, check_scene, occupancy

SCENES = Path(__file__).resolve().parents[3] / "scenes"
PUBLIC = sorted(p for p in SCENES.iterdir() if p.suffix in (".yaml", ".yml", ".json"))


def scene(buildings, start=(0.0, 0.0, 10.0), goal=(100.0, 0.0, 10.0), radius=3.0, yaw=0.0):
    return Scene(name="t", start=Start(start, yaw), goal=Goal(goal, radius), buildings=tuple(buildings))


def wall(cx, cy, sx, sy, h=50.0, yaw=0.0):
    return Building((cx, cy), (sx, sy, h), yaw)


# ---------------------------------------------------------------- the public suite

def test_public_suite_has_16_benchmark_scenes():
    names = [p.stem for p in PUBLIC]
    assert sum(n.startswith("campus_") for n in names) == 10
    assert sum(n.startswith("urban_") for n in names) == 6
    for keep in ("default", "head_on", "empty"):
        assert keep in names


@pytest.mark.parametrize("path", PUBLIC, ids=[p.stem for p in PUBLIC])
def test_every_public_scene_loads_and_is_solvable(path):
    s = load_scene(path)
    assert s.name == path.stem
    t0 = time.perf_counter()
    r = check_scene(s, min_width_m=10.0)
    assert time.perf_counter() - t0 < 1.0
    assert r.ok, f"{path.name}: {r.reason}"
    assert r.path_length_m >= np.linalg.norm(np.subtract(s.goal.position, s.start.position)[:2]) - s.goal.radius - 1
    # the path is a 10 m corridor: every point at least ~5 m (less half a cell) from every building
    z = min(s.start.position[2], s.goal.position[2])
    pts = np.c_[r.path_xy[1:-1], np.full(len(r.path_xy) - 2, z)]
    for b in s.buildings:
        assert float(np.min(b.distance(pts))) >= 5.0 - 1e-6
    if path.stem.startswith(("campus_", "urban_")):
        start = np.asarray(s.start.position)
        dist = np.linalg.norm(np.subtract(s.goal.position, start))
        assert 80.0 <= dist <= 150.0 + 1e-6
        assert 150.0 <= s.time_limit_s <= 200.0
        assert "free path" in s.description.lower() and " m " in s.description
        assert min(float(b.distance(start)) for b in s.buildings) >= 25.0  # camera sees the first face coming
        assert all(b.size[2] > start[2] + 10.0 for b in s.buildings)    # climbing over is no option
        assert all(b.texture in ("office", "glass", "brick", "concrete") and b.color for b in s.buildings)


def test_public_suite_varies_approach_and_rotation():
    scenes = [load_scene(p) for p in PUBLIC if p.stem.startswith(("campus_", "urban_"))]
    off = 0
    for s in scenes:
        d = np.subtract(s.goal.position, s.start.position)
        bearing = np.degrees(np.arctan2(d[1], d[0]))
        off += abs((s.start.yaw_deg - bearing + 180.0) % 360.0 - 180.0) > 10.0
    assert off >= 4
    assert sum(any(b.yaw_deg % 90 for b in s.buildings) for s in scenes) >= 5
    assert len({b.texture for s in scenes for b in s.buildings}) == 4


# ---------------------------------------------------------------- the checker

def room(gap=None, h=50.0, yaw=0.0, t=4.0):
    """Walls round x -30..50, y -40..40 (turned by yaw about the start): the east wall has a gap m wide
    centred on the start-goal line, or none. The planner's grid extends 60 m beyond any footprint, so only a
    closed room closes every way round."""
    pieces = [(-30.0, 0.0, t, 80.0 + t), (10.0, 40.0, 80.0 + t, t), (10.0, -40.0, 80.0 + t, t)]
    if gap is None:
        pieces.append((50.0, 0.0, t, 80.0 + t))
    else:
        ln = 40.0 + t / 2 - gap / 2
        pieces += [(50.0, gap / 2 + ln / 2, t, ln), (50.0, -gap / 2 - ln / 2, t, ln)]
    c, s = np.cos(np.radians(yaw)), np.sin(np.radians(yaw))
    return [wall(c * x - s * y, s * x + c * y, sx, sy, h, yaw) for x, y, sx, sy in pieces]


def goal_at(yaw, d=100.0):
    return (d * np.cos(np.radians(yaw)), d * np.sin(np.radians(yaw)), 10.0)


def test_long_wall_is_flown_round_and_closed_room_is_unsolvable():
    r = check_scene(scene([wall(50.0, 0.0, 6.0, 400.0)]))
    assert r.ok and r.path_length_m > 400.0        # round an end: the grid reaches 60 m past every footprint
    r = check_scene(scene(room(None)))             # a wall across every path
    assert not r.ok and "no corridor" in r.reason and r.path_xy is None


def test_passage_6m_rejected_14m_accepted():
    assert not check_scene(scene(room(6.0))).ok
    r = check_scene(scene(room(14.0)))
    assert r.ok
    assert r.path_length_m == pytest.approx(100.0, abs=2.0)  # straight through
    assert np.all(np.abs(r.path_xy[:, 1]) <= 2.0 + 1e-9)
    # the width the check asks for: 9 m fails, 11 m passes; a 6 m gap passes a 5 m check
    assert not check_scene(scene(room(9.0))).ok and check_scene(scene(room(11.0))).ok
    assert check_scene(scene(room(6.0)), min_width_m=5.0).ok


def test_rotated_blocks_use_the_exact_footprint():
    for yaw in (30.0, -45.0, 117.0):
        r = check_scene(scene(room(14.0, yaw=yaw), goal=goal_at(yaw)))
        assert r.ok and 99.0 <= r.path_length_m <= 109.0, yaw  # 8-connected: up to 8 % over the straight line
        assert not check_scene(scene(room(6.0, yaw=yaw), goal=goal_at(yaw))).ok
    # a block turned 45 deg: its corner reaches 14.1 m from its centre along the diagonal, 10 m along the axes
    b = wall(50.0, 0.0, 20.0, 20.0, 60.0, 45.0)
    blocked, x0, y0, _ = occupancy(scene([b]), 10.0, 1.0)
    i, j = int(round(0 - y0)), int(round(50 - 14.142 - 5.5 - x0))
    assert not blocked[i, j] and blocked[i, j + 1]
    # (12, 12) m off the centre, on the diagonal: 7 m from the turned face, 2.8 m from an unturned corner
    assert not blocked[int(round(12 - y0)), int(round(62 - x0))]
    blocked0, x0, y0, _ = occupancy(scene([wall(50.0, 0.0, 20.0, 20.0, 60.0, 0.0)]), 10.0, 1.0)
    assert blocked0[int(round(12 - y0)), int(round(62 - x0))]


def test_low_building_below_flight_altitude_does_not_block():
    assert check_scene(scene(room(None, h=3.0))).ok        # roofs 7 m below the flight altitude
    assert not check_scene(scene(room(None, h=8.0))).ok    # 2 m below: within half the width, blocks


def test_start_in_blocked_zone_fails_with_a_reason():
    r = check_scene(scene([wall(20.0, 0.0, 10.0, 10.0)], start=(12.0, 0.0, 10.0)))  # 3 m from the face
    assert not r.ok and "start" in r.reason and "buildings[0]" in r.reason


def test_goal_radius_counts_and_blocked_goal_fails():
    b = [wall(104.0, 0.0, 4.0, 10.0)]            # face at x = 102: goal point 2 m from it
    assert not check_scene(scene(b, radius=1.0)).ok
    r = check_scene(scene(b, radius=5.0))        # but 5 m back along the line is clear
    assert r.ok
    fail = check_scene(scene(b, radius=1.0))
    assert "goal" in fail.reason


def test_fast_wavefront_matches_reference_relaxation():
    s = load_scene(SCENES / "urban_03.yaml")
    blocked, *_ = occupancy(s, 10.0, 2.0)
    seeds = np.zeros_like(blocked)
    seeds[np.argwhere(~blocked)[0][0], np.argwhere(~blocked)[0][1]] = True
    A, B = _wavefront(blocked, seeds, 2.0), _wavefront_jacobi(blocked, seeds, 2.0)
    assert np.array_equal(np.isfinite(A), np.isfinite(B))
    assert np.allclose(A[np.isfinite(A)], B[np.isfinite(B)], atol=1e-3)


def test_check_path_reports_load_errors(tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text("name: x\nstart: {position: [0, 0]}\ngoal: {position: [1, 0, 1]}\n")
    r = check_path(bad)
    assert not r.ok and "start.position" in r.reason
    assert not check_path(tmp_path / "missing.yaml").ok


# ---------------------------------------------------------------- the generator

def test_generate_is_deterministic_and_solvable(tmp_path):
    a = scenegen.generate(6, seed=7)
    b = scenegen.generate(6, seed=7)
    assert a == b
    assert [s.name for s in a] == [f"gen_7_{k}" for k in range(6)]
    assert a != scenegen.generate(6, seed=8)
    assert scenegen.generate(3, seed=7) == a[:3]
    for s in a:
        assert check_scene(s, 10.0).ok
        start = np.asarray(s.start.position)
        assert 8.0 <= start[2] <= 12.0
        assert 80.0 - 0.5 <= np.linalg.norm(np.subtract(s.goal.position, start)) <= 140.0 + 0.5
        assert min(float(b.distance(start)) for b in s.buildings) >= 3.0
        assert min(float(b.distance(np.asarray(s.goal.position))) for b in s.buildings) >= 3.0
        assert s.description
    kinds = {k: scenegen.generate(2, seed=3, kind=k) for k in ("campus", "urban")}
    assert all(1 <= len(s.buildings) <= 4 for s in kinds["campus"])
    assert all(6 <= len(s.buildings) <= 15 for s in kinds["urban"])
    paths = scenegen.write(a, tmp_path)
    assert [load_scene(p) for p in paths] == a  # the files round-trip


# ---------------------------------------------------------------- the CLI

def parse(argv):
    ap = argparse.ArgumentParser(prog="skyservo")
    add_parser(ap.add_subparsers(dest="cmd", required=True))
    return ap.parse_args(argv)


def test_cli_check_suite_ok_and_bad_file_fails(tmp_path, capsys):
    assert run(parse(["scenes", "check", str(SCENES)])) == 0
    out = capsys.readouterr().out
    assert out.count("OK ") == len(PUBLIC) and "FAIL" not in out

    unsolvable = scene_to_dict(scene(room(6.0)))
    (tmp_path / "wall.json").write_text(json.dumps(unsolvable))
    (tmp_path / "broken.yaml").write_text("name: [\n")
    assert run(parse(["scenes", "check", str(SCENES / "default.yaml"), str(tmp_path)])) == 1
    out = capsys.readouterr().out
    assert out.count("FAIL") == 2 and "no corridor" in out and "cannot parse" in out
    assert run(argparse.Namespace(cmd="scenes", scenes_cmd="check", paths=[str(tmp_path / "wall.json")],
                                  min_width=10.0, cell=1.0)) == 1


def test_cli_generate_writes_checkable_files(tmp_path, capsys):
    out = tmp_path / "gen"
    assert run(parse(["scenes", "generate", "--n", "3", "--seed", "5", "--out", str(out), "--kind", "urban"])) == 0
    files = sorted(out.glob("*.yaml"))
    assert [f.stem for f in files] == ["gen_5_0", "gen_5_1", "gen_5_2"]
    assert [load_scene(f) for f in files] == scenegen.generate(3, seed=5, kind="urban")
    assert run(parse(["scenes", "check", str(out)])) == 0
