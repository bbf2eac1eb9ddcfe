"""Helpers shared by the tests (imported as `from tests.helpers import ...`; fixtures live in conftest.py)."""
import time
import uuid

import numpy as np
import zenoh

from common import config, keys
from common.messages import DecodeError, decode
from services.control.observation import Observation


def stack_config(timing: str, mask: str = "oracle", world: str | None = None, vehicle_model: str | None = None) -> dict:
    """Stack tests fly the oracle mask unless they are about the network: the oracle is the
    deterministic, torch-free yardstick (the service's default is `learned`). world: a --world preset;
    vehicle_model: `kinematic` for a test about something else than the airframe, saying why."""
    cfg = config.resolve(env={}, world=world).cfg
    if vehicle_model is not None:
        cfg["sim"]["vehicle_model"] = vehicle_model
    cfg["timing"]["mode"] = timing
    cfg["perception"]["mask_backend"] = mask
    cfg["vehicle"] = "t" + uuid.uuid4().hex[:8]  # plus a free port each: runs never cross-talk
    return cfg


class Tap:
    """A test's own subscription to one topic of a running stack, decoded, all samples kept."""

    def __init__(self, session: zenoh.Session, vehicle: str, topic: str, cls):
        self.cls = cls
        self._sub = session.declare_subscriber(keys.key(vehicle, topic), zenoh.handlers.FifoChannel(4096))
        self.items: list[tuple[float, object]] = []

    def poll(self) -> list:
        while (s := self._sub.handler.try_recv()) is not None:
            try:
                self.items.append((time.monotonic(), decode(s.payload.to_bytes(), self.cls)))
            except DecodeError:
                pass
        return self.items

    def wait(self, pred, timeout_s: float):
        """First (t, msg) received after now that satisfies pred, or None."""
        start = len(self.poll())
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            for t, m in self.poll()[start:]:
                if pred(m):
                    return t, m
            start = len(self.items)
            time.sleep(0.005)
        return None


def speed(odo) -> float:
    return float(np.linalg.norm(odo.velocity_enu))


def obs(mask=None, **kw):
    """The one Observation builder of the policy tests."""
    d = dict(mask=mask, flow=None, boc_distance_m=None, track_id=1, position_enu=np.array([0.0, 0.0, 30.0]),
             yaw_enu=0.0, velocity_enu=np.array([2.0, 0.0, 0.0]), goal_enu=np.array([100.0, 0.0, 30.0]),
             goal_radius=2.0, last_command=np.array([2.0, 0.0, 0.0, 0.0]))
    d.update(kw)
    return Observation(**d)


def policy(**keys):
    """control.policy settings checked as a config's are (a settings Struct's constructor checks nothing)."""
    return config.section("control.policy", keys, "test")
