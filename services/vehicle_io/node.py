"""vehicle_io shell: control's commands in -> clamped, fenced setpoints to the backend; watchdog
hover; engage/release requests to the backend; its status out.

A command's stamp is judged both ways on the time base (sim time in lockstep, wall time in real
time): older than vehicle_io.max_command_age_s is `rejected.old_command`, more than
timing.max_lead_s ahead `rejected.early_command`. A failsafe command skips them only because it
must be a hover: one that moves is `rejected.moving_failsafe`.
"""
from __future__ import annotations

import time

from common.clock import stamp_problem
from common.messages import Header, VehicleRequest, VehicleStatus, VelocityCommand
from common.service import Service, StartupError
from services.vehicle_io.backends import make_backend
from services.vehicle_io.limits import Fence, Limits, Watchdog, hover

STATUS_PERIOD_S = 0.2
FUTURE_SEQ_SLACK = 10  # a command may overtake the clock tick of its frame, not ten of them
REALTIME_HOVER_PERIOD_S = 0.05  # keep a hover stream going, as an autopilot's offboard mode wants


class VehicleIO:
    def __init__(self, svc: Service):
        self.svc = svc
        c = svc.cfg["vehicle_io"]
        self.limits = Limits.from_config(c)
        self.max_age_s = float(c["max_command_age_s"])
        t = svc.cfg["timing"]
        # lockstep: a command may overtake its own frame's clock tick, one frame period ahead of our clock
        self.max_lead_s = float(t["max_lead_s"]) + (float(t["frame_period_s"]) if svc.clock.lockstep else 0.0)
        self.fence = Fence.from_config(c)
        self.commands = svc.bus.queue("command", VelocityCommand, 64)
        self.requests = svc.bus.queue("vehicle_request", VehicleRequest, 8)
        self.clock_sub = svc.bus.latest("clock", Header)
        self.status_pub = svc.bus.stream("vehicle_status")
        if c["backend"] == "mavlink" and svc.clock.lockstep:
            raise StartupError("vehicle_io.backend mavlink needs --timing realtime: an autopilot flies on wall "
                               "time, and lockstep time stops whenever the camera does")
        try:
            self.backend = make_backend(c["backend"], svc.bus, c, svc.counters, svc.log)
        except (ValueError, OSError) as e:  # a bad backend name, autopilot kind or serial device
            raise StartupError(f"vehicle backend {c['backend']!r}: {e}") from None
        self._new_episode()

    def close(self) -> None:
        self.backend.close()

    def reset(self, payload: dict) -> None:
        self.commands.drain()
        self.clock_sub.drain()
        self._new_episode()

    def _new_episode(self) -> None:
        self.watchdog = Watchdog(self.svc.cfg["vehicle_io"]["watchdog_s"])
        self.failsafe = True  # nothing commanded yet: hold position
        self.mode = "hover"
        self.last_seq = -1
        self.frame_seq = -1
        self._last_status = 0.0
        self._last_hover = 0.0
        self._hovered_frame = -1

    def _accept(self, cmd: VelocityCommand) -> bool:
        """A hover is always safe to fly. A real command must answer a frame no older than the last
        real command flown (a failsafe hover does not count: it must never make the next valid
        command invalid) and be younger than max_command_age_s on the time base."""
        if self.frame_seq >= 0 and cmd.answers_seq > self.frame_seq + FUTURE_SEQ_SLACK:
            self.svc.counters.reject("future_command", f"answers frame {cmd.answers_seq}, camera is at "
                                     f"{self.frame_seq}")
            return False
        if cmd.failsafe:
            if (cmd.vx, cmd.vy, cmd.vz, cmd.yaw_rate) != (0.0, 0.0, 0.0, 0.0):
                self.svc.counters.reject("moving_failsafe", f"frame {cmd.answers_seq}: failsafe with velocity "
                                         f"{(cmd.vx, cmd.vy, cmd.vz, cmd.yaw_rate)}")
                return False
            return True
        if cmd.answers_seq >= 0 and cmd.answers_seq < self.last_seq:
            self.svc.counters.reject("stale_command", f"answers frame {cmd.answers_seq} after {self.last_seq}")
            return False
        clock = self.svc.clock
        bad = stamp_problem(cmd.header.stamp_ns, clock.now_ns(), self.max_age_s, self.max_lead_s)
        if bad and bad[0] == "early" and clock.lockstep and self.frame_seq < 0:
            bad = None  # no clock tick yet (a restart mid-flight): sim time is unknown, not behind
        if bad:
            limit = "vehicle_io.max_command_age_s" if bad[0] == "old" else "timing.max_lead_s"
            self.svc.counters.reject(f"{bad[0]}_command", f"frame {cmd.answers_seq} {bad[1]}; {limit}")
            return False
        return True

    def _limited(self, cmd: VelocityCommand) -> VelocityCommand:
        """Speed and yaw-rate limits, then the altitude floor and geofence where the position is known."""
        out, cut = self.limits.clamp(cmd)
        if cut:
            self.svc.counters.inc("clamped")
        pos = self.backend.position_from_home_enu()
        if pos is not None:
            out, cuts = self.fence.apply(out, pos, self.backend.yaw_enu())
            for c in cuts:
                self.svc.counters.inc(f"fenced.{c}")
            out = self.limits.clamp(out)[0]
        return out

    def step(self) -> bool:
        clock = self.svc.clock
        did = False
        tick = self.clock_sub.poll()
        if tick is not None and not clock.observe(tick.stamp_ns):
            self.svc.counters.reject("clock_jump", f"stamp {tick.stamp_ns} ns")
        elif tick is not None:
            self.frame_seq = tick.seq
            if clock.lockstep and self.watchdog.last_ns is None:
                self.watchdog.feed(tick.stamp_ns)  # grace from the first sim frame: control has not answered yet
        for req in self.requests.drain():
            self.svc.log.info("request: %s", req.action)
            self.backend.request(req.action)
        valid = [cmd for cmd in self.commands.drain() if self._accept(cmd)]
        if valid:
            did = True
            self.svc.counters.inc("superseded", len(valid) - 1)  # newest wins: a backlog is never flown
            cmd = valid[-1]
            self.backend.send(self._limited(cmd))
            self.svc.counters.inc("forwarded")
            if not cmd.failsafe:
                self.last_seq = max(self.last_seq, cmd.answers_seq)
                self.svc.counters.trace("setpoint", cmd.answers_seq)
            self.mode = cmd.mode
            if cmd.failsafe:
                self.svc.counters.inc("upstream_failsafe")
            else:
                self.watchdog.feed(clock.now_ns())
            if self.failsafe and not cmd.failsafe:
                self.svc.log.info("commands back: leaving failsafe")
            self.failsafe = cmd.failsafe
        now = clock.now_ns()
        if self.watchdog.tripped(now) and not (clock.lockstep and self.watchdog.last_ns is None):
            self._hover(now)
        t = time.monotonic()
        if t - self._last_status > STATUS_PERIOD_S:
            self._last_status = t
            counters = self.svc.counters.as_dict()  # first: a request counted done has its outcome in st
            st = self.backend.status()
            self.status_pub.send(VehicleStatus(header=Header(self.svc.bus.vehicle, 0, now, "base_link"),
                                               mode=self.mode, failsafe=self.failsafe or st["link"] == "lost",
                                               counters=counters, **st))
        return did

    def _hover(self, now_ns: int) -> None:
        """Failsafe: zero velocity. Lockstep: once per sim frame; real time: a steady stream."""
        if not self.failsafe:
            self.svc.log.warning("watchdog: no valid command for %.2f s -> hover", self.watchdog.timeout_s)
            self.svc.counters.inc("watchdog_trips")
        self.failsafe, self.mode = True, "failsafe"
        if self.svc.clock.lockstep:
            if self._hovered_frame == self.frame_seq:
                return
            self._hovered_frame = self.frame_seq
        elif time.monotonic() - self._last_hover < REALTIME_HOVER_PERIOD_S:
            return
        self._last_hover = time.monotonic()
        self.backend.send(hover(Header(self.svc.bus.vehicle, 0, now_ns, "base_link"), self.frame_seq))
        self.svc.counters.inc("hover_sent")
