"""Control shell: mask + flow + GPS + attitude in -> body-frame velocity command out.

Every camera frame gets an answer (lockstep needs one). When anything the policy needs is
older than timing.stale_s (the position: timing.position_stale_s, as a 5 Hz fix 0.2 s late is
up to 0.4 s old), the answer is a hover marked failsafe: a missing mask is never read as "no
obstacle". A frame is answered with the GPS, attitude, camera info and stereo at or before its
own stamp (common/samples.py), never newer ones; nothing assumes a sample per frame.
"""
from __future__ import annotations

import collections
import time
from typing import Any

import numpy as np

from common import config
from common.camera import Intrinsics
from common.clock import exposure_problem
from common.messages import (
    Attitude,
    CameraInfo,
    DecodeError,
    DepthImage,
    FlowField,
    Goal,
    GpsFix,
    Header,
    Mask,
    VelocityCommand,
    decode,
    goal_problem,
)
from common.samples import History, attitude_at, gps_at, keeps_pace
from common.service import Service
from services.control.envelope import SafetyEnvelope
from services.control.governor import SpeedGovernor
from services.control.inputs import POLICY_DT_S, flow_factor, flow_per_period, goal_beyond, home_of, observation
from services.control.policy import Policy

REALTIME_FAILSAFE_PERIOD_S = 0.1
GOAL_ASK_PERIOD_S = 1.0  # while without a goal: ask its holder this often
GOAL_ASK_TIMEOUT_S = 0.3  # a holder answers at once; no holder: the router says so at once
PENDING_KEEP = 16
ODOMETRY_MAX_STEP_S = 1.0  # a longer gap between answered frames is integrated as this much (the vehicle hovered)


class Control:
    def __init__(self, svc: Service):
        self.svc = svc
        bus = svc.bus
        self.stale_s = float(svc.cfg["timing"]["stale_s"])
        self.position_stale_s = float(svc.cfg["timing"]["position_stale_s"])
        self.dt = POLICY_DT_S
        self.blind_distance_m = float(svc.cfg["control"]["blind_distance_m"])
        self.sensor_wait_s = float(svc.cfg["sim"]["lockstep_timeout_s"])
        self.envelope_cfg = config.section("control.envelope", svc.cfg["control"]["envelope"], "config")
        # how long one command may be flown before the next: a frame in lockstep; in real time the
        # watchdog's timeout, after which vehicle_io hovers
        self.hold_s = float(svc.cfg["timing"]["frame_period_s"] if svc.clock.lockstep
                            else svc.cfg["vehicle_io"]["watchdog_s"])
        self.airframe = svc.cfg["airframe"]
        self.policy_cfg = config.section("control.policy", svc.cfg["control"]["policy"], "config")
        m = svc.cfg["mission"]
        self.max_goal_distance_m, self.min_altitude_m = float(m["max_goal_distance_m"]), float(m["min_altitude_m"])
        self.masks = bus.queue("mask", Mask, 16)
        self.flows = bus.queue("flow", FlowField, 16)
        # queues, not latest-value inboxes: a frame answered late needs the samples of its own stamp
        self.gps_sub = bus.queue("gps", GpsFix, 64)
        self.att_sub = bus.queue("attitude", Attitude, 64)
        self.info_sub = bus.queue("camera_info", CameraInfo, 16)
        self.goal_sub = bus.latest("goal", Goal)
        self.clock_sub = bus.latest("clock", Header)
        self.stereo_sub = bus.queue("stereo_depth", DepthImage, 8)
        self.pub = bus.command("command")
        self._new_episode()

    def _ask_goal(self) -> None:
        """The goal is latched by whoever set it (a queryable on the goal key): a control that
        starts after it was published, or restarts mid-flight, asks instead of waiting forever."""
        self._next_goal_ask = time.monotonic() + GOAL_ASK_PERIOD_S
        for reply in self.svc.bus.ask("goal", GOAL_ASK_TIMEOUT_S):
            if reply.ok is None:
                continue
            try:
                self._take_goal(decode(reply.ok.payload.to_bytes(), Goal))
            except DecodeError as e:
                self.svc.counters.reject("goal", str(e))

    def _new_episode(self) -> None:
        # enough to reach back stale_s at an autopilot's 50 Hz, and the derotation's yaw rates
        self.gps, self.att = History(64), History(64)
        self.info, self.stereo = History(16), History(8)
        self.goal: Goal | None = None
        self._next_goal_ask = 0.0
        self.origin: tuple[float, float] | None = None  # local ENU frame anchored at the first fix, z = metres AMSL
        self.home: tuple[float, float, float] | None = None  # the ground below the first fix: the goal's bounds
        self.policy: Policy | None = None
        self.envelope: SafetyEnvelope | None = None
        self._envelope_mode = ""
        self.intr: Intrinsics | None = None
        self.pending: dict[str, dict[int, Any]] = {"mask": {}, "flow": {}}  # Mask / FlowField by frame seq
        self.last_mask_ns: int | None = None
        self.last_flow_ns: int | None = None
        self.first_tick_ns: int | None = None
        self.frame_seq = -1
        self.answered = -1
        self.last_frame_ns: int | None = None  # the stamp of the last frame taken
        self._odom: np.ndarray | None = None  # the envelope's odometry frame (_odometry)
        self._odom_t, self._odom_v = 0.0, np.zeros(3)
        self._frame_stamps: collections.deque = collections.deque(maxlen=2)  # of the last two frames taken
        self.last_cmd: np.ndarray | None = None
        self._last_failsafe = 0.0
        self.governor = SpeedGovernor(self.blind_distance_m)

    def reset(self, payload: dict) -> None:
        """New episode; payload["policy"] overrides policy settings (the bench switches methods so)."""
        cfg = {**self.svc.cfg["control"]["policy"], **payload.get("policy", {})}
        try:
            self.policy_cfg = config.section("control.policy", cfg, "reset")
        except config.ConfigError as e:  # counted by the service as a rejected reset
            raise ValueError("; ".join(e.lines)) from None
        for sub in (self.masks, self.flows, self.gps_sub, self.att_sub, self.info_sub, self.goal_sub, self.clock_sub,
                    self.stereo_sub):
            sub.drain()
        self._new_episode()

    def _take_goal(self, gl: Goal) -> None:
        """Counted either way: `skyservo goto` and the launcher read goal.accepted to know control has it.
        Before the first fix home is unknown (the launcher sends the goal before the sim's first frame):
        the goal is taken, and checked against home when the fix comes."""
        bad = goal_problem(gl) or self._out_of_bounds(gl)
        if bad:
            self.svc.counters.reject("goal", bad)
            return
        if self.goal is None or (gl.lat_deg, gl.lon_deg, gl.alt_amsl) != (self.goal.lat_deg, self.goal.lon_deg,
                                                                        self.goal.alt_amsl):
            self.svc.log.info("goal %.7f %.7f %.1f m AMSL r=%.1f", gl.lat_deg, gl.lon_deg, gl.alt_amsl, gl.radius_m)
        self.goal = gl
        self.svc.counters.inc("goal.accepted")

    def _out_of_bounds(self, gl: Goal) -> str | None:
        return None if self.home is None else goal_beyond(gl, self.home, self.max_goal_distance_m,
                                                          self.min_altitude_m)

    def _found_home(self, fix: GpsFix) -> None:
        self.home = home_of(fix)
        bad = self.goal is not None and self._out_of_bounds(self.goal)
        if bad:  # taken before home was known: dropped now, and control idles (hovers) without a goal
            self.svc.counters.reject("goal", f"{bad} (checked at the first fix)")
            self.goal = None

    def _poll_inputs(self) -> None:
        clock = self.svc.clock
        t = self.clock_sub.poll()
        if t is not None and not clock.observe(t.stamp_ns):
            self.svc.counters.reject("clock_jump", f"stamp {t.stamp_ns} ns")
        elif t is not None:
            self.frame_seq = t.seq  # not a running max: one bogus seq must not silence the failsafe
            if self.first_tick_ns is None:
                self.first_tick_ns = t.stamp_ns
        for g in self.gps_sub.drain():
            self.gps.add(g)
            if self.origin is None:
                self.origin = (g.lat_deg, g.lon_deg)
                self._found_home(g)
        for hist, sub in ((self.att, self.att_sub), (self.stereo, self.stereo_sub), (self.info, self.info_sub)):
            for m in sub.drain():
                hist.add(m)
        if (gl := self.goal_sub.poll()) is not None:
            self._take_goal(gl)
        elif self.goal is None and time.monotonic() >= self._next_goal_ask:
            self._ask_goal()
        for name, sub in (("mask", self.masks), ("flow", self.flows)):
            store = self.pending[name]
            for m in sub.drain():
                store[m.header.seq] = m
            for k in sorted(store)[:-PENDING_KEEP]:  # a mask whose flow never comes is forgotten
                del store[k]
                self.svc.counters.inc(f"unpaired.{name}")

    def _stale(self, now_ns: int, gps: GpsFix | None, att: Attitude | None) -> str | None:
        # inputs never seen count from the first frame, not from 0: frame 0's clock tick can beat its
        # GPS to us, and calling that stale would hover frame 0 on a busy machine only
        grace = self.first_tick_ns
        for name, stamp, limit in (("mask", self.last_mask_ns, self.stale_s),
                                   ("flow", self.last_flow_ns, self.stale_s),
                                   ("gps", gps.header.stamp_ns if gps is not None else None, self.position_stale_s),
                                   ("attitude", att.header.stamp_ns if att is not None else None, self.stale_s)):
            ref = stamp if stamp is not None else grace
            if ref is None or (now_ns - ref) * 1e-9 > limit:
                return name
        return None

    def _send(self, cmd: np.ndarray, mode: str, failsafe: bool, seq: int, stamp_ns: int) -> None:
        self.pub.send(VelocityCommand(header=Header(self.svc.bus.vehicle, seq, stamp_ns, "base_link"),
                                      vx=float(cmd[0]), vy=float(cmd[1]), vz=float(cmd[2]), yaw_rate=float(cmd[3]),
                                      mode=mode, failsafe=failsafe, answers_seq=seq))
        self.answered = max(self.answered, seq)
        self.svc.counters.inc(f"mode.{mode}")
        if failsafe:
            self.last_cmd = None  # nothing commanded is being flown: derotation must not assume it

    def step(self) -> bool:
        self._poll_inputs()
        ready = sorted(set(self.pending["mask"]) & set(self.pending["flow"]))
        if ready:
            seq = ready[-1]
            mask, flow = self.pending["mask"][seq], self.pending["flow"][seq]
            if self.svc.clock.lockstep:
                self._await_sensors(mask.header.stamp_ns)
            if len(ready) > 1:  # newest wins: a frame whose answer would already be late is dropped
                self.svc.counters.inc("dropped.frames", len(ready) - 1)
            for store in self.pending.values():
                for k in [k for k in store if k <= seq]:
                    del store[k]
            self.last_mask_ns, self.last_flow_ns = mask.header.stamp_ns, flow.header.stamp_ns
            self.svc.clock.observe(mask.header.stamp_ns)
            self._answer(mask, flow)
            self.last_frame_ns = mask.header.stamp_ns
            self._frame_stamps.append(mask.header.stamp_ns)
            return True
        return self._failsafe_if_stale()

    def _await_sensors(self, stamp_ns: int) -> None:
        """Lockstep: a source that samples at every frame (the sim's exact GPS and attitude, camera info,
        stereo) stamps them with the frame's stamp and sends them on other topics than its mask, in no
        guaranteed order: answering without them would make a replay depend on the machine's timing.
        Wait (the sim waits for us anyway), but only for a sample known to be coming: from a source that
        kept pace with the last two frames (or, before the first frame, any source), never for a newer
        one. A source on its own clock (an estimate at 50 Hz, a 5 Hz fix) sent what belongs to this frame
        before its image: nothing of it is waited for."""
        def coming(h: History) -> bool:
            m = h.newest()
            if m is None:
                return self.last_frame_ns is None
            return m.header.stamp_ns < stamp_ns and keeps_pace(h, self._frame_stamps)
        deadline = time.monotonic() + self.sensor_wait_s
        while any(coming(h) for h in (self.gps, self.att, self.info, self.stereo)):
            if time.monotonic() > deadline or not self.svc.running:
                self.svc.counters.inc("sensors_late")
                return
            self.svc.bus.wait_until(deadline)
            self._poll_inputs()

    def _camera_at(self, stamp_ns: int) -> None:
        """The policy for the camera model in force at the frame (a new model: a new policy)."""
        ci = self.info.at(stamp_ns)
        if ci is not None:
            intr = Intrinsics(ci.width, ci.height, ci.fx, ci.fy, ci.cx, ci.cy)
            if intr != self.intr:
                self.intr, self.policy = intr, Policy(intr, self.dt, self.policy_cfg)
                self.envelope = SafetyEnvelope(self.envelope_cfg, intr,
                                               decel=float(self.airframe["brake_decel_mps2"]),
                                               response_s=float(self.airframe["response_s"]), hold_s=self.hold_s)

    def _answer(self, mask: Mask, flow: FlowField) -> None:
        seq, stamp = mask.header.seq, mask.header.stamp_ns
        self._camera_at(stamp)
        gps, att = self.gps.at(stamp), self.att.at(stamp)
        stale = self._stale(self.svc.clock.now_ns(), gps, att)
        if stale or self.policy is None or self.intr is None or self.origin is None or gps is None \
                or att is None:
            self.svc.counters.reject("stale_input", f"frame {seq}: {stale or 'camera_info/gps/attitude'} missing "
                                     "or stale")
            self._send(np.zeros(4), "failsafe", True, seq, stamp)
            return
        if flow_factor(flow.data.shape[:2], mask.data.shape) is None or mask.data.shape != (self.intr.h, self.intr.w):
            self.svc.counters.reject("shape", f"mask {mask.data.shape} flow {flow.data.shape} camera "
                                     f"{(self.intr.h, self.intr.w)}")
            self._send(np.zeros(4), "failsafe", True, seq, stamp)
            return
        why = exposure_problem(flow.header.stamp_ns, flow.shown_ns)
        if why:
            self.svc.counters.reject("exposure", f"flow {seq}: {why}")
            self._send(np.zeros(4), "failsafe", True, seq, stamp)
            return
        flow_px, flow_yaw = flow_per_period(flow, self.att, self.dt, (self.intr.h, self.intr.w), self.stale_s)
        # the pose the view was seen from: at its instant, not when it was sent (a render later)
        view = flow.shown_ns
        gps, att = self.gps.at(view) or gps, self.att.at(view) or att
        gps, att = gps_at(gps, view, self.position_stale_s), attitude_at(att, view, self.stale_s)  # within the limits
        obs = observation(mask, flow_px, flow_yaw, gps, att, self.goal, self.origin, self.last_cmd,
                          self._stereo_for(stamp), flow.dt_s)
        t0 = time.perf_counter()
        d = self.policy.step(obs)
        self.svc.counters.time_ms(f"policy.{d.mode}", (time.perf_counter() - t0) * 1e3)
        if d.mode == "avoid":
            self.svc.counters.time_ms("cem", float(d.diagnostics["cem_ms"]))
        cmd = np.asarray(d.command, float)
        cmd[0] = self._governed(cmd[0], stamp)
        cmd, mode = self._enveloped(obs, d.diagnostics, cmd, d.mode, stamp)
        self.last_cmd = cmd
        self._send(cmd, mode, False, seq, stamp)
        self.svc.counters.trace("command", seq)

    def _governed(self, vx: float, stamp_ns: int) -> float:
        """Forward speed within control.blind_distance_m / latency (latency on the time base: 0 in
        lockstep, where the world waits for us)."""
        latency = self.svc.clock.age_s(stamp_ns)
        self.governor.observe(latency, time.monotonic())
        limited = self.governor.limit(float(vx))
        self.svc.counters.time_ms("latency_at_command", latency * 1e3)
        if limited < vx:
            self.svc.counters.inc("speed_governed")
        return limited

    def _enveloped(self, obs, diag: dict, cmd: np.ndarray, mode: str, stamp_ns: int) -> tuple[np.ndarray, str]:
        """The command bounded by the walls seen, the view and the loop's latency (envelope.py)."""
        env = self.envelope
        if env is None or not self.envelope_cfg.enabled or mode in ("idle", "arrived"):
            return cmd, mode
        t = stamp_ns * 1e-9
        pos = self._odometry(t, obs)
        env.see(t, pos, obs.yaw_enu, obs.mask, diag.get("boc"), obs.boc_distance_m is None, diag.get("inv_depth"),
                diag.get("inv_sigma"))
        out = env.bound(t, pos, obs.yaw_enu, obs.velocity_enu, cmd, self.svc.clock.age_s(stamp_ns))
        for cut in out.cuts:
            self.svc.counters.inc(f"envelope.{cut}")
        if out.mode in ("retreat", "turn") and out.mode != self._envelope_mode:
            near = env.nearest_point(pos)
            where = "none" if near is None else (f"{np.hypot(*(near - pos[:2])):.1f} m away at "
                                                 f"{np.round(near, 1).tolist()} (odometry frame)")
            self.svc.log.info("envelope: %s: nearest wall point %s; speed %.2f m/s", out.mode, where,
                              float(np.hypot(*obs.velocity_enu[:2])) if obs.velocity_enu is not None else -1.0)
        self._envelope_mode = out.mode or mode
        self.svc.counters.set("overload_ms", round(env.overload_s * 1e3))
        return out.command, out.mode or mode

    def _odometry(self, t: float, obs) -> np.ndarray:
        """The envelope's frame: the velocity estimate integrated from the first fix on. Its walls and
        breadcrumb must stay where they were seen, and a GPS position carries a bias that wanders by
        metres in a minute (world.gps_bias_*), moving every remembered wall with it; the velocity's
        error is white, so its integral drifts centimetres. Anchored to the GPS at the first frame."""
        v = np.asarray(obs.velocity_enu if obs.velocity_enu is not None else np.zeros(3), float)
        if self._odom is None:
            self._odom = np.asarray(obs.position_enu, float).copy()
        else:
            dt = min(max(t - self._odom_t, 0.0), ODOMETRY_MAX_STEP_S)
            self._odom = self._odom + 0.5 * (v + self._odom_v) * dt
        self._odom_t, self._odom_v = t, v
        return self._odom

    def _stereo_for(self, stamp_ns: int) -> np.ndarray | None:
        """The stereo frame at or before this camera frame, if fresh (only depth_reactive reads it)."""
        sd = self.stereo.at(stamp_ns)
        if sd is None or self.svc.clock.age_s(sd.header.stamp_ns) > self.stale_s:
            return None
        return sd.data.astype(np.float32)

    def _failsafe_if_stale(self) -> bool:
        clock = self.svc.clock
        if self.first_tick_ns is None:
            return False
        stale = self._stale(clock.now_ns(), self.gps.newest(), self.att.newest())
        if stale is None:
            return False
        if clock.lockstep:
            if self.frame_seq <= self.answered:
                return False
        elif time.monotonic() - self._last_failsafe < REALTIME_FAILSAFE_PERIOD_S:
            return False
        self._last_failsafe = time.monotonic()
        limit = self.position_stale_s if stale == "gps" else self.stale_s
        self.svc.counters.reject("stale_input", f"{stale} older than {limit} s -> hover")
        self._send(np.zeros(4), "failsafe", True, self.frame_seq, clock.now_ns())
        return True
