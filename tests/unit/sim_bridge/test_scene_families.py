"""The harder scene families: deterministic, solvable, and each the layout its name promises."""
import numpy as np
import pytest

from sim_bridge import families, scenegen
from sim_bridge.solvable import check_scene


def line_frame(scene):
    """Start, unit vector to the goal, its left normal, the distance."""
    s, g = np.asarray(scene.start.position[:2]), np.asarray(scene.goal.position[:2])
    d = float(np.linalg.norm(g - s))
    u = (g - s) / d
    return s, u, np.array([-u[1], u[0]]), d


@pytest.mark.parametrize("family", list(families.FAMILIES))
def test_each_family_is_deterministic_solvable_and_clear_of_start_and_goal(family):
    a = scenegen.generate(3, seed=families.TUNING_SEED, kind=family)
    assert a == scenegen.generate(3, seed=families.TUNING_SEED, kind=family)
    assert [s.name for s in a] == [f"{family}_{families.TUNING_SEED}_{k}" for k in range(3)]
    for s in a:
        assert check_scene(s, 10.0).ok, s.name
        assert min(float(b.distance(np.asarray(s.start.position))) for b in s.buildings) >= scenegen.START_FACE_M
        assert min(float(b.distance(np.asarray(s.goal.position))) for b in s.buildings) >= scenegen.CLEAR_M
        assert s.description.startswith(f"Generated ({family}). {family}:")


def test_the_families_are_what_they_say():
    gen = {f: scenegen.generate(4, seed=families.REPORTING_SEED, kind=f) for f in families.FAMILIES}
    for s in gen["wall"]:
        assert len(s.buildings) == 1 and max(s.buildings[0].size[:2]) >= 80.0
    for s in gen["slot"]:
        a, b = s.buildings
        gap = float(np.linalg.norm(np.subtract(a.center, b.center))) - (a.size[1] + b.size[1]) / 2
        assert 11.0 - 0.2 <= gap <= 14.0 + 0.2
    for s in gen["slalom"]:
        st, u, n, d = line_frame(s)
        sides = [np.sign(np.dot(np.subtract(b.center, st), n)) for b in sorted(
            s.buildings, key=lambda b: np.dot(np.subtract(b.center, st), u))]
        assert len(sides) >= 3 and all(x != y for x, y in zip(sides, sides[1:], strict=False))
    for s in gen["behind_goal"]:
        st, u, _, d = line_frame(s)
        assert max(float(np.dot(np.subtract(b.center, st), u)) for b in s.buildings) > d
    for s in gen["thin_towers"]:
        assert all(max(b.size[:2]) <= 7.0 + 0.1 and b.size[2] >= 60.0 for b in s.buildings)
    for s in gen["side_by_side"]:
        a, b = s.buildings
        assert float(np.linalg.norm(np.subtract(a.center, b.center))) == pytest.approx(
            (a.size[1] + b.size[1]) / 2, abs=0.2)  # touching: one facade
        assert a.size[2] != b.size[2]
    for s in gen["grid"]:
        assert len(s.buildings) >= 9
