"""--speed raises the default limits a fast cruise needs and refuses to pass one the user set;
a result records the ground speed actually flown."""
import pytest

from common import config
from deploy.cli.skyservo import main
from deploy.stack.speed import SpeedError, with_speed
from sim_bridge.episode import Episode
from sim_bridge.scene import load_scene
from tests.helpers import policy


def test_a_fast_cruise_lifts_the_default_limits_it_needs_and_nothing_else():
    base = config.load(env={})
    two = with_speed(base, 2.0)
    assert two["control"]["policy"]["cruise_speed"] == 2.0 and two["vehicle_io"] == base["vehicle_io"]
    assert two["sim"] == base["sim"] and two["control"]["policy"]["max_speed"] == base["control"]["policy"]["max_speed"]
    four = with_speed(base, 4.0)
    assert four["control"]["policy"]["max_speed"][0] == 4.0 and four["vehicle_io"]["max_vx"] == 4.0
    assert four["sim"]["max_hspeed"] == 5.0  # 4 m/s plus a sidestep's headroom fits the default
    six = with_speed(base, 6.0)
    assert six["sim"]["max_hspeed"] == 7.5 and six["vehicle_io"]["max_vy"] == base["vehicle_io"]["max_vy"]
    assert base["vehicle_io"]["max_vx"] == 3.0  # the input is not changed


def test_a_limit_the_user_set_is_never_lifted_in_silence():
    cfg = config.load(env={}, overrides=["vehicle_io.max_vx=3.5"])
    with pytest.raises(SpeedError, match=r"vehicle_io.max_vx >= 4, which is set to 3.5"):
        with_speed(cfg, 4.0)
    assert with_speed(cfg, 3.5)["vehicle_io"]["max_vx"] == 3.5
    with pytest.raises(config.ConfigError) as e:  # a cruise above a limit is refused as the config loads
        config.load(env={}, overrides=["control.policy.cruise_speed=4", "control.policy.max_speed=[5, 2, 1, 0.5]"])
    assert e.value.lines == ("--set control.policy.cruise_speed=4: control.policy.cruise_speed 4 m/s is above "
                             "vehicle_io.max_vx 3 m/s: it would be clamped in silence (skyservo demo|bench --speed "
                             "raises both)",)


def test_no_speed_goes_beyond_the_airframes_top_speed():
    with pytest.raises(SpeedError, match=r"speed 100 m/s is above airframe.top_speed 18 m/s"):
        with_speed(config.load(env={}), 100.0)
    top = with_speed(config.load(env={}), 18.0)
    assert top["sim"]["max_hspeed"] == 18.0  # the sidestep headroom stops at the airframe's limit
    with pytest.raises(config.ConfigError, match=r"vehicle_io.max_vx 30 m/s is above airframe.top_speed 18"):
        config.load(env={}, overrides=["vehicle_io.max_vx=30"])


def test_bench_refuses_the_speed_before_flying(capsys):
    code = main(["bench", "--scenes", "scenes/empty.yaml", "--speed", "4", "--set", "vehicle_io.max_vx=3.5",
                 "--out", "/nonexistent/never-written"])
    assert code == 2 and "vehicle_io.max_vx >= 4, which is set to 3.5" in capsys.readouterr().err


class Open:
    def clearance(self, pos):
        return 100.0

    def collides(self, pos, radius):
        return False


def test_the_result_records_the_ground_speed_flown():
    ep = Episode(load_scene("scenes/empty.yaml"), Open())
    for k in range(21):  # 1 m/s for 0.5 s, then 3 m/s for 0.5 s, steps of 0.05 s
        t = 0.05 * k
        x = t * 1.0 if t <= 0.5 else 0.5 + (t - 0.5) * 3.0
        ep.record(t, (x, 0.0, 10.0), 0.0)
    r = ep.result(1.0)
    assert r["ground_speed_max_mps"] == pytest.approx(3.0) and r["ground_speed_median_mps"] == pytest.approx(2.0)


def test_control_refuses_a_cruise_above_its_own_forward_limit():
    with pytest.raises(ValueError, match="cruise_speed 4 m/s is above max_speed"):
        policy(cruise_speed=4.0)
    assert policy(cruise_speed=4.0, max_speed=(4.0, 2.0, 1.0, 0.5)).cruise_speed == 4.0
