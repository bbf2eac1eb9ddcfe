"""Clamps and the watchdog of vehicle_io (pure logic; the Zenoh side is in tests/integration/test_stack_flights.py)."""
from common.messages import VelocityCommand
from services.vehicle_io.limits import Limits, Watchdog

LIM = Limits(max_vx=3.0, max_vy=2.0, max_vz=1.0, max_yaw_rate=1.0)


def test_clamp_each_axis_and_report():
    out, cut = LIM.clamp(VelocityCommand(vx=5.0, vy=-4.0, vz=0.5, yaw_rate=-2.0, mode="avoid", answers_seq=4))
    assert (out.vx, out.vy, out.vz, out.yaw_rate) == (3.0, -2.0, 0.5, -1.0) and cut
    assert out.answers_seq == 4 and out.mode == "avoid"
    out, cut = LIM.clamp(VelocityCommand(vx=1.0, mode="goal"))
    assert not cut and out.vx == 1.0


def test_watchdog_trips_after_timeout_and_resumes():
    w = Watchdog(0.3)
    assert w.tripped(0)  # never fed: not safe to fly
    w.feed(1_000_000_000)
    assert not w.tripped(1_299_000_000)
    assert w.tripped(1_301_000_000)
    w.feed(1_400_000_000)
    assert not w.tripped(1_500_000_000)
