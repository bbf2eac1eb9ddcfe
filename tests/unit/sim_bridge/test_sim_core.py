"""Pure simulator core: scene files, pybullet world + camera, vehicle dynamics, episode records."""
from __future__ import annotations

import copy
import csv
import json
import math
from pathlib import Path

import numpy as np
import pytest
import yaml

from common.camera import Intrinsics
from common.geometry import body_frd_to_enu, camera_rotation_world, world_to_camera
from sim_bridge.camera import Camera
from sim_bridge.episode import Episode
from sim_bridge.pybullet_quiet import p
from sim_bridge.scene import Building, SceneError, load_scene, scene_from_dict, scene_to_dict
from sim_bridge.vehicle import Vehicle
from sim_bridge.world import World

SCENES = Path(__file__).resolve().parents[3] / "scenes"

BASE = {
    "name": "t",
    "start": {"position": [0.0, 0.0, 10.0], "yaw_deg": 0.0},
    "goal": {"position": [60.0, 0.0, 10.0], "radius": 3.0},
    "time_limit_s": 20,
    "buildings": [
        {"center": [30.0, 10.0], "size": [4.0, 8.0, 20.0]},    # 0: left (north) of the line
        {"center": [30.0, -10.0], "size": [4.0, 8.0, 20.0], "color": [0.3, 0.5, 0.7], "texture": "glass"},
    ],
}


@pytest.fixture(scope="module")
def two_world():
    w = World(scene_from_dict(BASE))
    yield w
    w.close()


# ---------------------------------------------------------------- scenes

@pytest.mark.parametrize("name", ["default", "empty", "head_on"])
def test_shipped_scenes_load_and_round_trip(name):
    s = load_scene(SCENES / f"{name}.yaml")
    assert s.name == name and "free path" in s.description.lower()
    assert scene_from_dict(scene_to_dict(s)) == s
    start, goal = np.array(s.start.position), np.array(s.goal.position)
    # Sample the straight line: blocked in default / head_on, free in empty.
    line = start + np.linspace(0, 1, 200)[:, None] * (goal - start)
    blocked = any(b.distance(q) < 0 for b in s.buildings for q in line)
    assert blocked == (name != "empty")
    assert s.clearance(start) > 5.0


def test_default_scene_geometry():
    s = load_scene(SCENES / "default.yaml")
    assert len(s.buildings) == 1
    b = s.buildings[0]
    assert b.size[1] >= 30 and b.size[2] > 2 * s.start.position[2]  # wide, too tall to climb
    assert 80 <= np.linalg.norm(np.subtract(s.goal.position, s.start.position)) <= 120


def _mutate(path, value):
    d = copy.deepcopy(BASE)
    node = d
    for k in path[:-1]:
        node = node[k]
    if value is KeyError:
        del node[path[-1]]
    else:
        node[path[-1]] = value
    return d


@pytest.mark.parametrize("path,value,field", [
    (("buildings", 0, "size"), [10, -1], "buildings[0].size"),
    (("buildings", 1, "size"), [10, 5, 0], "buildings[1].size"),
    (("buildings", 0, "center"), [1, 2, 3], "buildings[0].center"),
    (("buildings", 0, "yaw_deg"), "ten", "buildings[0].yaw_deg"),
    (("buildings", 0, "color"), [2.0, 0, 0], "buildings[0].color"),
    (("buildings", 0, "texture"), "marble", "buildings[0].texture"),
    (("buildings", 1, "colour"), [1, 1, 1], "buildings[1].colour"),
    (("buildings",), "none", "buildings"),
    (("buildings", 0), [1, 2], "buildings[0]"),
    (("name",), KeyError, "name"),
    (("name",), 42, "name"),
    (("bogus",), 1, "bogus"),
    (("start",), KeyError, "start"),
    (("start", "position"), [0, 0, float("nan")], "start.position"),
    (("start", "position"), [0, 0], "start.position"),
    (("start", "position"), [30.0, 10.0, 5.0], "start.position"),  # inside building 0
    (("start", "position"), [0.0, 0.0, 0.1], "start.position"),    # on the ground
    (("start", "yaw_deg"), True, "start.yaw_deg"),
    (("goal", "radius"), float("inf"), "goal.radius"),
    (("goal", "radius"), -1, "goal.radius"),
    (("goal", "position"), [30.0, -10.0, 5.0], "goal.position"),   # inside building 1
    (("goal", "height"), 3, "goal.height"),
    (("time_limit_s",), 0, "time_limit_s"),
    (("time_limit_s",), "long", "time_limit_s"),
    (("origin",), {"lat": 95.0}, "origin.lat"),
    (("origin",), [1, 2, 3], "origin"),
])
def test_scene_errors_name_their_field(path, value, field):
    with pytest.raises(SceneError) as e:
        scene_from_dict(_mutate(path, value), source="x.yaml")
    msg = str(e.value)
    prefix = f"x.yaml: {field}"
    assert msg.startswith(prefix) and msg[len(prefix)] in ":.", msg


def test_error_message_shape():
    with pytest.raises(SceneError, match=r"buildings\[0\]\.size: expected 3 positive numbers, got \[10, -1\]"):
        scene_from_dict(_mutate(("buildings", 0, "size"), [10, -1]))
    with pytest.raises(SceneError, match="top level"):
        scene_from_dict([1, 2])


def test_files_json_yaml_and_bad(tmp_path):
    ref = scene_from_dict(BASE)
    (tmp_path / "a.json").write_text(json.dumps(BASE))
    (tmp_path / "b.yaml").write_text(json.dumps(BASE, indent=1))  # JSON syntax in a .yaml file
    (tmp_path / "c.yml").write_text(yaml.safe_dump(BASE))
    for f in ("a.json", "b.yaml", "c.yml"):
        assert load_scene(tmp_path / f) == ref
    bad = {"missing.yaml": None, "broken.yaml": "name: [unclosed", "broken.json": "{name: 1",
           "nan.yaml": yaml.safe_dump(BASE).replace("radius: 3.0", "radius: .nan"), "scene.txt": "name: x"}
    for f, text in bad.items():
        if text is not None:
            (tmp_path / f).write_text(text)
        with pytest.raises(SceneError) as e:
            load_scene(tmp_path / f)
        assert str(tmp_path / f) in str(e.value)
    with pytest.raises(SceneError, match="goal.radius"):
        load_scene(tmp_path / "nan.yaml")


def test_rotated_box_distance_is_exact():
    b = Building(center=(10.0, 5.0), size=(4.0, 2.0, 6.0), yaw_deg=30.0)
    c, s = math.cos(math.radians(30)), math.sin(math.radians(30))

    def world(lx, ly, z):
        return np.array([10 + c * lx - s * ly, 5 + s * lx + c * ly, z])

    assert b.distance(world(3.5, 0, 3)) == pytest.approx(1.5)    # 1.5 m off the +x face
    assert b.distance(world(5.0, 5.0, 3)) == pytest.approx(5.0)  # 3-4-5 off the corner edge
    assert b.distance(world(0, 0, 8)) == pytest.approx(2.0)      # above the roof
    assert b.distance(world(1.5, 0, 3)) == pytest.approx(-0.5)   # inside, nearest face +x
    assert b.contains_xy(*world(1.9, 0.9, 0)[:2]) and not b.contains_xy(*world(2.1, 0, 0)[:2])
    assert b.contains_xy(*world(2.1, 0, 0)[:2], margin=0.2)
    # The world's collision box sits where the analytic box is (same centre, size, yaw).
    sc = scene_from_dict({**BASE, "buildings": [{"center": [10, 5], "size": [4, 2, 6], "yaw_deg": 30}]})
    with World(sc) as w:
        q = world(3.0, 2.5, 4.0)
        probe = p.createMultiBody(0, p.createCollisionShape(p.GEOM_SPHERE, radius=1e-3, physicsClientId=w.client),
                                  basePosition=q.tolist(), physicsClientId=w.client)
        cps = p.getClosestPoints(w.building_ids[0], probe, 10.0, physicsClientId=w.client)
        assert min(cp[8] for cp in cps) + 1e-3 == pytest.approx(w.clearance(q), abs=2e-3)
        assert w.clearance(q) == pytest.approx(math.hypot(1.0, 1.5))


# ---------------------------------------------------------------- world + camera

def _markers(w, pts, r):
    ids = []
    for q in pts:
        vs = p.createVisualShape(p.GEOM_SPHERE, radius=r, rgbaColor=[1, 0, 0, 1], physicsClientId=w.client)
        ids.append(p.createMultiBody(0, -1, vs, basePosition=list(map(float, q)), physicsClientId=w.client))
    return ids


@pytest.mark.parametrize("intr", [
    Intrinsics.from_hfov(320, 240, 90.0),
    Intrinsics.from_hfov(160, 120, 60.0),
    Intrinsics(w=200, h=150, fx=120.0, fy=100.0, cx=100.0, cy=75.0),  # non-square pixels
], ids=["320x240@90", "160x120@60", "fx!=fy"])
@pytest.mark.parametrize("att", [(0.0, 0.0, 0.0), (0.2, -0.35, 0.0), (-0.3, 0.15, 0.2)],
                         ids=["level", "rolled-pitched", "tilted-mount"])
def test_projection_matches_intrinsics(intr, att):
    """Markers left/right/up/down/diagonal land where Intrinsics.project says (< 0.3 px), at any
    attitude of the body (roll, pitch) and up-tilt of the camera on it."""
    w = World(scene_from_dict({**BASE, "buildings": []}))
    try:
        cam = Camera(intr)
        pos, yaw = np.array([3.0, -2.0, 30.0]), 0.7  # high enough that no marker dips into the ground
        R = camera_rotation_world(yaw, *att)
        pts = []
        # Offsets as fractions of the half image: right, left, down, up, two diagonals.
        for a, b in [(0, 0), (0.7, 0), (-0.7, 0), (0, 0.6), (0, -0.6), (0.5, 0.45), (-0.65, -0.5)]:
            xn, yn = a * intr.cx / intr.fx, b * intr.cy / intr.fy
            pts.append(pos + R @ (25.0 * np.array([xn, yn, 1.0])))
        ids = _markers(w, pts, 0.5)
        _, _, _, _, seg = p.getCameraImage(intr.w, intr.h, cam.view_matrix(pos, yaw, *att), cam.proj,
                                           renderer=p.ER_TINY_RENDERER, physicsClientId=w.client)
        seg = np.reshape(seg, (intr.h, intr.w))
        for q, i in zip(pts, ids, strict=False):
            rows, cols = np.nonzero(seg == i)
            assert len(rows) >= 4
            measured = np.array([cols.mean() + 0.5, rows.mean() + 0.5])  # pixel centres
            predicted = intr.project(world_to_camera(q, pos, yaw, *att))
            assert np.abs(measured - predicted).max() < 0.3, (q, measured, predicted)
    finally:
        w.close()


@pytest.mark.parametrize("pitch", [-0.3, 0.0, 0.2])
def test_the_horizon_moves_with_the_pitch(pitch):
    """A wall far ahead whose top is at the camera's height: its top edge is the horizon, in the row
    cy - fy tan(pitch) (nose up: below the centre), within 1 px; the sky above it is painted."""
    intr = Intrinsics.from_hfov(320, 240, 90.0)
    sc = scene_from_dict({**BASE, "buildings": [{"center": [200.0, 0.0], "size": [2.0, 400.0, 10.0]}]})
    with World(sc) as w:
        _, depth, labels = Camera(intr).render(w, (0.0, 0.0, 10.0), 0.0, 0.0, pitch)
        col = labels[:, intr.w // 2]
        top = np.argmax(col == 1)  # first wall row from the top
        assert top == pytest.approx(intr.cy + intr.fy * math.tan(pitch) - 0.5, abs=1.0)
        assert (depth[:top - 1, intr.w // 2] == 400.0).all()


def test_depth_is_metric_along_optical_axis():
    sc = scene_from_dict({**BASE, "buildings": [{"center": [30.0, 0.0], "size": [2.0, 300.0, 100.0]}]})
    intr = Intrinsics.from_hfov(160, 120, 90.0)
    with World(sc) as w:
        for yaw in (0.0, 0.35):
            _, depth, labels = Camera(intr).render(w, (9.0, 0.0, 10.0), yaw)
            assert depth.dtype == np.float32 and labels.dtype == np.uint16
            x, y = intr.normalized_grid()
            R = camera_rotation_world(yaw)
            dx = R[0, 0] * x + R[0, 1] * y + R[0, 2]  # east component of ray (x, y, 1)
            expected = 20.0 / dx                       # wall face at x = 29, camera at x = 9
            wall = labels == 1
            wall[1:-1] &= wall[:-2] & wall[2:]  # skip edge rows (bottom, sky line)
            assert wall.mean() > 0.3
            err = np.abs(depth[wall] - expected[wall])
            assert np.median(err) < 0.02 and err.max() < 0.15, (yaw, err.max())


def test_labels_map_the_right_building(two_world):
    intr = Intrinsics.from_hfov(320, 240, 90.0)
    cam = Camera(intr)
    pos, yaw = np.array([0.0, 0.0, 10.0]), 0.0
    rgb, depth, labels = cam.render(two_world, pos, yaw)
    assert rgb.shape == (240, 320, 3) and rgb.dtype == np.uint8
    for i, b in enumerate(two_world.scene.buildings):
        face = np.array([b.center[0] - b.size[0] / 2, b.center[1], 10.0])  # west face centre
        u, v = intr.project(world_to_camera(face, pos, yaw))
        assert labels[int(v), int(u)] == i + 1
        assert depth[int(v), int(u)] == pytest.approx(face[0], abs=0.05)
        assert rgb[labels == i + 1].std() > 15  # textured: something for optical flow to track
    assert u > intr.cx  # building 1 (south) is on the right when facing east
    assert (labels[0] == 0).all() and (depth[0] == cam.far).all()  # sky on the top row
    assert (labels[-1] == 0).all() and (depth[-1] < 50).all()       # ground on the bottom row
    assert rgb[-20:].std() > 8                                     # textured ground
    assert rgb[0, 0, 2] > rgb[0, 0, 0]                             # blue-ish sky
    seg = np.array([-1, two_world.ground_id, two_world.building_ids[1], two_world.building_ids[0], 999])
    assert two_world.building_label_image(seg).tolist() == [0, 0, 2, 1, 0]


def test_clearance_and_collision(two_world):
    w = two_world
    assert w.clearance((30.0, 0.0, 10.0)) == pytest.approx(6.0)  # between the two, 6 m to either
    assert w.clearance((27.0, 10.0, 10.0)) == pytest.approx(1.0)
    assert not w.collides((30.0, 0.0, 10.0))
    assert w.collides((27.8, 10.0, 10.0)) and not w.collides((27.6, 10.0, 10.0))
    assert w.collides((0.0, 0.0, 0.2)) and not w.collides((0.0, 0.0, 0.4))
    w2 = World(scene_from_dict({**BASE, "buildings": []}))
    assert w2.client != w.client and w2.clearance((0, 0, 5)) == math.inf
    w2.close()
    assert p.isConnected(physicsClientId=w.client)  # closing one world leaves the other alive


# ---------------------------------------------------------------- vehicle

def test_step_response_63_percent_at_tau():
    v = Vehicle((0, 0, 10), 0.0, tau=0.3)
    v.step((1.0, 0, 0, 0), 0.3)
    assert v.velocity[0] == pytest.approx(1 - math.exp(-1), abs=0.005)
    v.step((1.0, 0, 0, 0), 3.0)
    assert v.velocity[0] == pytest.approx(1.0, abs=1e-3)
    r = Vehicle((0, 0, 10), 0.0, tau=0.3)
    r.step((0, 0, 0, 1.0), 0.3)
    assert r.yaw_rate == pytest.approx(1 - math.exp(-1), abs=0.005)


def test_heading_conversion():
    for cmd, east_north_up in [((1, 0, 0, 0), (0, 1, 0)),   # forward at yaw 90 deg: north
                               ((0, 1, 0, 0), (1, 0, 0)),   # right at yaw 90 deg: east
                               ((0, 0, 1, 0), (0, 0, -1))]:  # FRD down: z decreases
        v = Vehicle((0, 0, 10), math.pi / 2)
        v.step(cmd, 5.0)
        assert np.allclose(v.velocity, east_north_up, atol=1e-3)
        assert np.allclose(v.velocity, body_frd_to_enu(*cmd[:3], math.pi / 2), atol=1e-3)
        assert np.allclose(v.velocity_frd, cmd[:3], atol=1e-3)
    v = Vehicle((0, 0, 10), 0.0)
    v.step((0, 0, 0, 0.5), 3.0)  # positive yaw rate turns right = clockwise = yaw_enu decreases
    assert v.yaw_enu < -1.0 and v.yaw_rate_enu == pytest.approx(-0.5, abs=1e-3)


def test_limits():
    v = Vehicle((0, 0, 10), 0.0)
    v.step((20, 20, 10, 0), 0.1)
    assert np.linalg.norm(v.velocity) == pytest.approx(0.4, abs=1e-9)  # 4 m/s^2 acceleration cap
    v.step((20, 20, 10, 0), 10.0)
    assert math.hypot(*v.velocity[:2]) == pytest.approx(5.0, abs=1e-3)
    assert v.velocity[0] == pytest.approx(-v.velocity[1], rel=1e-3)  # direction kept (right = south)
    assert v.velocity[2] == pytest.approx(-2.0, abs=1e-3)
    v.step((3, 0, 0, -5), 5.0)
    assert v.yaw_rate == pytest.approx(-1.5, abs=1e-3)
    # Turning at 1.5 rad/s needs v * 1.5 m/s^2 of centripetal acceleration: the 4 m/s^2 cap holds it.
    assert math.hypot(*v.velocity[:2]) * 1.5 == pytest.approx(4.0, rel=0.01)
    h = Vehicle((0, 0, 10), 0.0)
    h.step((float("nan"), 0, 0, 0), 1.0)  # garbage command: hover, don't crash
    assert np.allclose(h.velocity, 0) and np.allclose(h.position, (0, 0, 10))


def test_substeps_do_not_change_the_result():
    a, b = Vehicle((0, 0, 10), 0.3), Vehicle((0, 0, 10), 0.3)
    a.step((2, 0.5, -0.3, 0.4), 1.0)
    for _ in range(50):
        b.step((2, 0.5, -0.3, 0.4), 0.02)
    assert np.allclose(a.position, b.position) and a.yaw_enu == pytest.approx(b.yaw_enu)
    c = Vehicle((0, 0, 10), 0.0)
    c.step((1, 0, 0, 0), 5.0)  # 1 m/s: below the acceleration cap, a pure first-order lag
    assert c.position[0] == pytest.approx(5.0 - 0.3, abs=0.01)


# ---------------------------------------------------------------- episode

def test_episode_goal_and_outputs(two_world, tmp_path):
    ep = Episode(two_world.scene, two_world)
    dt = 0.05
    for k in range(2000):
        t = k * dt
        pos = np.array([min(3.0 * t, 60.0), 0.0, 10.0])
        ep.record(t, pos, 0.0)
        if ep.check(pos) != "running":
            break
    assert ep.status == "goal"
    assert ep.min_dist == pytest.approx(6.0)  # closest pass: between the buildings, 6 m from both
    assert ep.traj_length == pytest.approx(pos[0], abs=1e-6)
    res = ep.write(tmp_path / "run", wall_time_s=1.5, extra={"missed_setpoints": 2})
    out = tmp_path / "run"
    lines = (out / "trajectory.csv").read_text().splitlines()
    assert lines[0] == "t,x,y,z,yaw,roll,pitch,airspeed" and len(lines) == ep.steps + 1
    rows = list(csv.DictReader(lines))
    assert float(rows[-1]["x"]) == pytest.approx(pos[0], abs=1e-3)
    r = json.loads((out / "result.json").read_text())
    assert r == res and r["missed_setpoints"] == 2
    for k in ("success", "reached_goal", "collided", "timeout", "min_dist_m", "traj_length_m", "sim_time_s",
              "wall_time_s", "steps", "scene"):
        assert k in r
    assert r["success"] and r["reached_goal"] and not r["collided"] and not r["timeout"]
    assert r["steps"] == ep.steps and r["wall_time_s"] == 1.5 and r["sim_time_s"] == pytest.approx(t)
    assert load_scene(out / "scene.yaml") == two_world.scene


def test_episode_collision_and_timeout(two_world, tmp_path):
    ep = Episode(two_world.scene, two_world)
    ep.record(0.0, (0, 0, 10), 0.0)
    assert ep.check((0, 0, 10)) == "running"
    ep.record(0.1, (27.9, 10.0, 10.0), 0.0)
    assert ep.check((27.9, 10.0, 10.0)) == "collision"
    assert ep.check((60.0, 0.0, 10.0)) == "collision"  # terminal status sticks
    r = ep.write(tmp_path / "c", 0.1)
    assert r["collided"] and not r["success"] and r["min_dist_m"] == pytest.approx(0.1)

    ground = Episode(two_world.scene, two_world)
    ground.record(0.0, (5, 0, 0.1), 0.0)
    assert ground.check((5, 0, 0.1)) == "collision"

    slow = Episode(two_world.scene, two_world)
    for k in range(int(two_world.scene.time_limit_s / 0.5) + 1):
        slow.record(k * 0.5, (0, 0, 10), 0.0)
        status = slow.check((0, 0, 10))
    assert status == "timeout"
    r = slow.write(tmp_path / "s", 0.2)
    assert r["timeout"] and not r["success"] and r["traj_length_m"] == 0.0

    empty = scene_from_dict({**BASE, "buildings": []})
    with World(empty) as w:
        e = Episode(empty, w)
        e.record(0.0, (0, 0, 10), 0.0)
        assert e.write(tmp_path / "e", 0.0)["min_dist_m"] is None  # no building: JSON null, not Infinity


def test_stereo_depth_is_a_short_range_noisy_sensor():
    from sim_bridge.camera import stereo_depth
    truth = np.full((240, 320), 50.0, np.float32)
    truth[:, :160] = 4.0
    a = stereo_depth(truth, np.random.default_rng(0))
    b = stereo_depth(truth, np.random.default_rng(0))
    assert a.shape == (60, 80) and a.dtype == np.float16 and np.array_equal(a, b)  # seeded
    assert (a[:, 40:] == 10.0).all()  # the 50 m facade is beyond range
    near = a[:, :40].astype(np.float64)
    assert abs(near.mean() - 4.0) < 0.05 and 0.05 < near.std() < 0.3  # sigma = 0.01 z^2 = 0.16 m at 4 m
