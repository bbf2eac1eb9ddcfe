"""sim_bridge shell: the simulated vehicle and its sensors over Zenoh.

Lockstep (default): publish frame k, wait for the setpoint answering k (from vehicle_io),
then advance physics by one frame period. No answer in time: hover for that step and count a
miss; an old command is never replayed. Real time: physics follows the wall clock, whatever the
load: the world does not slow down when the CPU is busy. A setpoint is flown from the moment it
arrives (physics is brought up to that instant first, as an autopilot applies it at once), the
newest wins, and one older than `SETPOINT_LOSS_S` hovers (an autopilot's offboard-loss
failsafe). A frame that cannot be rendered on time is skipped, not queued (counted
`camera_late`). A frame is stamped when it is delivered, after its render, as a camera driver
stamps a finished frame: on a vehicle the exposure and read-out happen off the companion's CPU,
here the render stands in for them (reported as `render`). A setpoint that arrives while a
frame renders is flown from its arrival time, not from the end of the render: physics is
integrated piecewise from the arrival stamps, as an autopilot would have applied it.
MAVLink (`sim.mavlink` = a URL): the vehicle behaves like a PX4 autopilot on that link
(sim_bridge.autopilot) and flies the setpoints it takes there, in real time whatever
`timing.mode` says; hold = hover. GPS and attitude then go out as MAVLink telemetry only (on Zenoh
vehicle_io publishes them from it: one owner per topic); camera, stereo depth and truth stay here.
A setpoint stamped longer ago than `sim.max_setpoint_age_s` or more than `timing.max_lead_s` ahead
(on sim time in lockstep, wall time in real time) is refused, counted `rejected.old_setpoint` /
`rejected.early_setpoint`: vehicle_io checks its commands so, and a setpoint that skipped it must
not fly either.
A reset carries the scene itself and at most a run name: the sim opens no file and writes into no
folder a message names, only into a run folder under the --out it was started with.
"""
from __future__ import annotations

import math
import time
import zlib
from pathlib import Path

import numpy as np

from common.camera import Intrinsics
from common.clock import stamp_problem
from common.messages import (
    CameraInfo,
    DepthImage,
    Header,
    Image,
    LabelImage,
    Odometry,
    SimEvent,
    VelocityCommand,
    encode,
)
from common.service import Service, StartupError
from sim_bridge.airframe import AirframeParams, RigidVehicle
from sim_bridge.camera import Camera, stereo_depth
from sim_bridge.episode import Episode, run_folder
from sim_bridge.render_process import RenderProcess
from sim_bridge.scene import Scene, SceneError, load_scene, scene_from_dict, scene_info
from sim_bridge.sensors import Sensors
from sim_bridge.vehicle import Vehicle
from sim_bridge.wind import Wind
from sim_bridge.world import World

PHYSICS_DT_S = 0.05  # longest physics step (two per 10 Hz frame): a 0.3 m sphere cannot skip a wall at 5 m/s
SETPOINT_LOSS_S = 0.5
AUTOPILOT_STATE_S = 0.01  # over MAVLink, the PX4 emulation learns the vehicle's state this often
HOVER = (0.0, 0.0, 0.0, 0.0)
RESET_KEYS = {"scene", "run", "targets", "episode", "policy"}


TRUTH_TOPICS = ("odometry", "depth", "labels")  # and the "scene" queryable


def make_vehicle(cfg: dict, position, yaw_enu: float):
    """The simulated airframe sim.vehicle_model names, at rest at position, heading yaw_enu."""
    sc = cfg["sim"]
    if sc["vehicle_model"] == "rigid":
        return RigidVehicle(np.array(position, float), yaw_enu, params=AirframeParams.from_settings(
            cfg["airframe"], sc["max_accel"]), max_hspeed=sc["max_hspeed"], max_vspeed=sc["max_vspeed"])
    return Vehicle(np.array(position, float), yaw_enu, tau=sc["tau_s"], max_hspeed=sc["max_hspeed"],
                   max_vspeed=sc["max_vspeed"], max_accel=sc["max_accel"])


def make_wind(cfg: dict, scene: Scene) -> tuple[Wind, dict]:
    """The flight's wind (the scene's own where it has one, else world.*; an unset direction drawn from
    sim.seed) and what result.json records of the world: the preset, every value, the seed, and the
    wind's direction relative to the route (0: a headwind all the way, 180: a tailwind)."""
    w, seed = cfg["world"], int(cfg["sim"]["seed"])
    sw = scene.wind
    speed = sw.speed_mps if sw and sw.speed_mps is not None else float(w["wind_speed_mps"])
    sigma = sw.gust_sigma_mps if sw and sw.gust_sigma_mps is not None else float(w["gust_sigma_mps"])
    direction = sw.direction_deg if sw and sw.direction_deg is not None else w["wind_direction_deg"]
    if cfg["sim"]["vehicle_model"] != "rigid":  # no drag to act through (settings refuse world.* wind here)
        speed = sigma = 0.0
    drawn = direction is None
    # Drawn per scene as well as per seed: a suite whose routes all run east would otherwise meet the
    # same wind in every scene; a stream of its own, so the GPS noise's draws stay what they were
    per_scene = zlib.crc32(scene.name.encode())
    if drawn:
        direction = math.degrees(np.random.default_rng([seed, 0x57494E44, per_scene]).uniform(0.0, 2.0 * math.pi))
    route = np.subtract(scene.goal.position[:2], scene.start.position[:2])
    rel = (direction - math.degrees(math.atan2(route[1], route[0])) + 180.0) % 360.0 - 180.0
    report = {"preset": w["preset"], "vehicle_model": cfg["sim"]["vehicle_model"],
              "camera_mount": cfg["camera"]["mount"], "wind_speed_mps": speed, "gust_sigma_mps": sigma,
              "wind_from_deg": round(float(direction), 2), "wind_direction_drawn": drawn,
              "wind_from_relative_to_route_deg": round(float(rel), 1),
              "headwind_mps": round(speed * math.cos(math.radians(rel)), 2),
              "crosswind_mps": round(speed * math.sin(math.radians(rel)), 2), "seed": seed,
              "wind_source": "scene" if sw else "world", "settings": dict(w)}
    gusts = int(np.random.SeedSequence([seed, per_scene]).generate_state(1)[0])
    return Wind(speed, math.radians(direction), sigma, seed=gusts), report


def publishes_truth(cfg: dict) -> bool:
    """sim.truth: true, false, or auto (only when perception runs the oracle, the one reader)."""
    t = cfg["sim"]["truth"]
    if t == "auto":
        return cfg["perception"]["mask_backend"] == "oracle"
    if isinstance(t, bool):
        return t
    raise StartupError(f"sim.truth must be true, false or auto, not {t!r}")


class Sim:
    def __init__(self, svc: Service, scene_path: str, out_dir: str | None, autostart: bool = False):
        self.svc = svc
        cfg = svc.cfg
        sc = cfg["sim"]
        self.frame_dt = float(cfg["timing"]["frame_period_s"])
        self.lockstep_timeout_s = float(sc["lockstep_timeout_s"])
        cam = cfg["camera"]
        self.intr = Intrinsics.from_hfov(cam["width"], cam["height"], cam["hfov_deg"])
        self.camera = self._in_process_camera = Camera(self.intr)
        self.world = self.autopilot = None
        self._mavlink = bool(sc["mavlink"])
        self.max_setpoint_age_s = float(sc["max_setpoint_age_s"])
        self.max_lead_s = float(cfg["timing"]["max_lead_s"])
        # the one folder this process writes into, fixed at start: resets only name runs under it
        self.out_root = Path(out_dir).resolve() if out_dir else None
        self._load(load_scene(scene_path), self.out_root)
        bus = svc.bus
        self.truth = publishes_truth(cfg)
        if sc["mavlink"]:
            self._start_autopilot(str(sc["mavlink"]), int(sc["mavlink_system_id"]))
        sensors = ("gps", "attitude") if self.autopilot is None else ()  # else MAVLink telemetry carries them
        sensors += ("gps_raw",) if cfg["world"]["estimate"] else ()
        self.pubs = {t: bus.stream(t) for t in ("image", "camera_info", "clock", "stereo_depth") + sensors
                     + (TRUTH_TOPICS if self.truth else ())}
        self.event_pub = bus.command("sim_event")
        # MAVLink mode: setpoints come from the autopilot link only
        self.setpoints = bus.queue("setpoint", VelocityCommand, 64) if self.autopilot is None else None
        self._queryable = None
        if self.truth:
            self._queryable = bus.serve("scene", lambda q: q.reply(q.key_expr, self._scene_info))
        svc.log.info("ground truth on sim_bridge/truth/*: %s", "published" if self.truth else "off")
        self.autostart = autostart

    def _start_autopilot(self, url: str, system_id: int) -> None:
        from common.mavlink import connect, mavlink, read_signing_key  # pymavlink only in this mode
        from sim_bridge.autopilot import Px4Autopilot
        o, v = self.scene.origin, self.vehicle
        key_file = self.svc.cfg["sim"].get("mavlink_signing_key_file")
        try:
            # as a PX4 that holds a signing key: unsigned or wrongly signed messages are dropped
            key = read_signing_key(key_file) if key_file else None
            conn = connect(url, system_id, mavlink.MAV_COMP_ID_AUTOPILOT1, signing_key=key)
        except (OSError, ValueError) as e:
            raise StartupError(f"sim.mavlink {url!r}: {e}") from None
        self.autopilot = Px4Autopilot(conn, (o.lat, o.lon, o.alt), v.position, v.yaw_enu, system_id=system_id,
                                      log=self.svc.log, counters=self.svc.counters).start()
        self.svc.log.info("PX4 autopilot emulated on %s (system %d, component 1): setpoints come from MAVLink, "
                          "physics runs in real time%s", url, system_id,
                          " (timing.mode lockstep is ignored by the sim)" if self.svc.clock.lockstep else "")

    def _load(self, scene: Scene, out_dir: Path | None) -> None:
        """Everything an episode owns, from scratch: a reset replays exactly like a fresh process."""
        sc = self.svc.cfg["sim"]
        self.scene = scene
        self.out_dir = out_dir
        self.rng = np.random.default_rng(sc["seed"])
        if self.world is not None:
            self.world.close()
        self.world = World(self.scene, seed=sc["seed"])
        self._camera_for(self.scene, sc["seed"])
        self.vehicle = make_vehicle(self.svc.cfg, self.scene.start.position, self.scene.start.yaw_rad)
        self.wind, self.world_report = make_wind(self.svc.cfg, self.scene)
        self.sensors = Sensors(self.svc.cfg, self.scene.origin, self.svc.bus.vehicle, self._send_sensor,
                               self._sample_stamp_ns, self.rng)
        self.episode = Episode(self.scene, self.world)
        self._scene_info = encode(scene_info(self.scene, self.svc.bus.vehicle))
        self.started = self.finished = False
        self.seq, self.t, self.misses, self.status = 0, 0.0, 0, "running"
        self._latest: VelocityCommand | None = None
        self._latest_wall = self._wall_start = self._frame_due = 0.0
        self._wall_start_ns = time.time_ns()
        if self.autopilot is not None:  # a new scene: the autopilot boots afresh at its origin and spawn point
            o = self.scene.origin
            self.autopilot.reboot((o.lat, o.lon, o.alt), self.vehicle.position, self.vehicle.yaw_enu)

    def _camera_for(self, scene, seed: int) -> None:
        """Real time renders in a process of its own (sim_bridge/render_process.py); lockstep keeps the
        camera here, where nothing waits on it and replays stay bit-exact."""
        if self.camera is not self._in_process_camera:
            self.camera.close()
        self.camera = self._in_process_camera
        if not self.svc.clock.lockstep or self._mavlink:
            self.camera = RenderProcess(scene, seed, self.intr)

    def close(self) -> None:
        if self.camera is not self._in_process_camera:
            self.camera.close()

    def reset(self, payload: dict) -> None:
        """Launcher reset: the scene the message carries, validated as a scene file is, and its outputs
        in the run folder it may name under our start-time out folder. Everything is checked before
        anything changes: a refused reset (raised, counted by the service) leaves the episode as it was."""
        extra = set(payload) - RESET_KEYS
        if extra:  # "out" among them: a sender that still expects us to write where it says
            raise ValueError(f"unknown reset fields {sorted(extra)} (outputs go under the sim's own --out; "
                             "a reset may name a run)")
        d = payload.get("scene")
        if not isinstance(d, dict):
            hint = " (a file name? the sim opens no path it is sent)" if isinstance(d, str) else ""
            raise SceneError(f"expected the scene itself, a mapping, got {type(d).__name__}{hint}", "reset")
        scene = scene_from_dict(d, source="reset")
        out = run_folder(self.out_root, payload.get("run"))
        self._load(scene, out)
        self.svc.log.info("reset: scene %r, outputs %s", scene.name, out or "not written (no --out)")
        if self.setpoints is not None:
            self.setpoints.drain()  # answers to the last episode's frames

    def _send_sensor(self, topic: str, msg) -> None:
        pub = getattr(self, "pubs", {}).get(topic)
        if pub is not None:  # MAVLink mode: the autopilot's telemetry carries them
            pub.send(msg)

    def _sample_stamp_ns(self, t: float) -> int:
        """The stamp of sim instant t: sim time in lockstep, the wall clock it fell on in real time."""
        lockstep = self.svc.clock.lockstep and self.autopilot is None
        return int(round(t * 1e9)) if lockstep else self._wall_start_ns + int(round(t * 1e9))

    def _stamp_ns(self) -> int:
        lockstep = self.svc.clock.lockstep and self.autopilot is None
        return int(round(self.t * 1e9)) if lockstep else time.time_ns()

    def publish_frame(self) -> None:
        v, vid, k = self.vehicle, self.svc.bus.vehicle, self.seq
        t0 = time.perf_counter()
        rgb, depth, labels = self.camera.render(self.world, v.position, v.yaw_enu, *self._camera_attitude())
        self.svc.counters.time_ms("render", (time.perf_counter() - t0) * 1e3)
        stamp = self._stamp_ns()
        self.svc.counters.trace("camera", k, stamp if not self.svc.clock.lockstep else None)
        hdr = Header(vid, k, stamp, "camera")
        p = self.pubs
        roll, pitch = self._flown_tilt()
        # the frame's own samples ahead of it (two small messages): perception rectifies it by its attitude
        self.sensors.at(self.t, v, roll, pitch)  # the estimate's samples due now (instant 0 at the start)
        # the stamp says when the frame was sent, which ages it (timing.stale_s counts the render as a
        # camera's transfer); its exposure, the instant rendered, is what the state it shows is matched at,
        # the frame's own samples (stamped at it: they are its state) as an autopilot's.
        exposure = self._sample_stamp_ns(self.t)
        if self.autopilot is None:
            self.sensors.frame(Header(vid, k, exposure, "base_link"), v, roll, pitch)
        # The image goes last: perception's work starts the frame's latency
        p["image"].send(Image(header=hdr, data=rgb, exposure_ns=exposure))
        if self.truth:
            p["odometry"].send(Odometry(header=Header(vid, k, stamp, "enu"), position_enu=v.position.copy(),
                                        velocity_enu=v.velocity.copy(), yaw_enu_rad=v.yaw_enu, yaw_rate_frd=v.yaw_rate,
                                        roll_rad=roll, pitch_rad=pitch))
            p["labels"].send(LabelImage(header=hdr, data=labels))
            p["depth"].send(DepthImage(header=hdr, data=depth))
        p["stereo_depth"].send(DepthImage(header=hdr, data=self._stereo(depth)))
        i = self.intr
        p["camera_info"].send(CameraInfo(header=hdr, width=i.w, height=i.h, fx=i.fx, fy=i.fy, cx=i.cx, cy=i.cy))
        p["clock"].send(Header(vid, k, stamp, "sim"))
        self._frame_wall = time.perf_counter()

    def _camera_attitude(self) -> tuple[float, float, float]:
        """(roll, pitch, up_tilt) the camera renders at: the body's with a body mount, level on a gimbal."""
        cam = self.svc.cfg["camera"]
        tilt = math.radians(float(cam["tilt_deg"]))
        if cam["mount"] == "gimbal":
            return 0.0, 0.0, tilt
        return (*self._flown_tilt(), tilt)

    def _flown_tilt(self) -> tuple[float, float]:
        """(roll, pitch) of the body: flown by the rigid model, none for the kinematic point (level)."""
        if isinstance(self.vehicle, RigidVehicle):
            roll, pitch, _ = self.vehicle.attitude()
            return roll, pitch
        return 0.0, 0.0

    def _stereo(self, depth: np.ndarray) -> np.ndarray:
        sc = self.svc.cfg["sim"]
        return stereo_depth(depth, self.rng, int(sc["stereo_decimate"]), float(sc["stereo_noise"]),
                            float(sc["stereo_range_m"]))

    def _stamp_ok(self, cmd: VelocityCommand, now_ns: int) -> bool:
        bad = stamp_problem(cmd.header.stamp_ns, now_ns, self.max_setpoint_age_s, self.max_lead_s)
        if bad:
            self.svc.counters.reject(f"{bad[0]}_setpoint", f"answering frame {cmd.answers_seq}: {bad[1]}")
        return bad is None

    def _await_setpoint(self) -> VelocityCommand | None:
        """Lockstep: the setpoint answering this frame, or None after the timeout."""
        deadline = time.monotonic() + self.lockstep_timeout_s
        while self.svc.running and time.monotonic() < deadline:
            for cmd in self.setpoints.drain():
                if cmd.answers_seq != self.seq:
                    self.svc.counters.inc("setpoint_other_frame")
                elif self._stamp_ok(cmd, self._stamp_ns()):
                    self.svc.counters.time_ms("pipeline", (time.perf_counter() - self._frame_wall) * 1e3)
                    if not cmd.failsafe:
                        self.svc.counters.trace("applied", cmd.answers_seq)
                    return cmd
            self.svc.bus.wait_until(deadline)
        return None

    def _realtime_until(self, due: float) -> None:
        """Real time, between frames: fly each setpoint from the moment it arrives until the next
        frame is due (time.monotonic()), physics following the wall clock throughout."""
        while self.svc.running and self.status == "running":
            for cmd, (mono, wall_ns) in self.setpoints.drain_timed():
                if not self._stamp_ok(cmd, wall_ns):
                    continue
                self._advance_to(mono)  # the old setpoint flew until this one arrived
                self._latest, self._latest_wall = cmd, mono
                if not cmd.failsafe:
                    self.svc.counters.trace("applied", cmd.answers_seq, wall_ns)
            now = time.monotonic()
            if now >= due:
                break
            sample = self._wall_start + self.sensors.next_due()  # an estimate streams on its own clock
            if sample <= now:
                self._advance_to(now)  # its samples go out on time, not in a burst at the next frame
                continue
            self.svc.bus.wait(min(due - now, SETPOINT_LOSS_S / 5, sample - now))
        self._advance_to(time.monotonic())

    def _realtime_command(self, now: float):
        if self._latest is None or now - self._latest_wall > SETPOINT_LOSS_S:
            if self._latest is not None:
                self.svc.counters.inc("setpoint_loss_steps")
            return HOVER
        c = self._latest
        return c.vx, c.vy, c.vz, c.yaw_rate

    def _advance_to(self, wall: float) -> None:
        """Physics up to wall-clock time `wall` in steps of at most PHYSICS_DT_S."""
        while self.status == "running":
            left = wall - self._wall_start - self.t
            if left <= 1e-4:
                return
            h = min(PHYSICS_DT_S, left)
            self._physics_step(self._realtime_command(self._wall_start + self.t + h), h)

    def advance(self, cmd: VelocityCommand | None) -> None:
        if cmd is None:
            self.misses += 1
            self.svc.counters.inc("missed_setpoints")
            self.fly(HOVER)
        else:
            self.fly((cmd.vx, cmd.vy, cmd.vz, cmd.yaw_rate))

    def fly(self, u) -> None:
        """One frame period of physics holding the FRD command u = (vx, vy, vz, yaw_rate)."""
        n = max(1, math.ceil(self.frame_dt / PHYSICS_DT_S - 1e-9))  # 30 Hz is not a multiple of 0.05 s
        for _ in range(n):
            self._physics_step(u, self.frame_dt / n)
            if self.status != "running":
                return

    def _physics_step(self, u, h: float) -> None:
        """h seconds of physics, split at the estimate's sample instants so each sample is its instant's."""
        while h > 1e-12 and self.status == "running":
            dt = min(h, max(self.sensors.next_instant() - self.t, 0.0)) or h
            v = self.vehicle
            if not self.wind.calm:
                v.wind = self.wind.step(dt, v.position, v.velocity)
            v.step(u, dt)
            self.sensors.step(dt)
            self.t += dt
            h -= dt
            tilt = self._flown_tilt()
            self.episode.record(self.t, v.position, v.yaw_enu, *tilt, v.airspeed)
            self.sensors.at(self.t, v, *tilt)
            self.status = self.episode.check(v.position, self.sensors.believed)

    def step(self) -> bool:
        if self.finished:
            return False
        if not self.started:
            self.started = self.autostart or self.svc.took("start")
            if not self.started:
                return False
            self._wall_start, self._wall_start_ns = time.monotonic(), time.time_ns()
            self.svc.log.info("episode start: scene %r", self.scene.name)
        self.publish_frame()
        if self.autopilot is not None:
            self._autopilot_until(self._wall_start + self.t + self.frame_dt)
        elif self.svc.clock.lockstep:
            self.advance(self._await_setpoint())
        else:
            self._realtime_until(self._next_frame_due())
        self.seq += 1
        if self.status != "running":
            self.finish()
        return True

    def _next_frame_due(self) -> float:
        """The next camera instant on the frame grid; grid points already past are skipped."""
        now = time.monotonic()
        due = self._wall_start + (math.floor((now - self._wall_start) / self.frame_dt) + 1) * self.frame_dt
        late = int((now - self._frame_due) / self.frame_dt) if self._frame_due else 0
        if late > 0:
            self.svc.counters.inc("camera_late", late)
        self._frame_due = due
        return due

    def _autopilot_until(self, due: float) -> None:
        """Over MAVLink, until the next frame is due (time.monotonic()): physics follows the wall clock
        in steps of AUTOPILOT_STATE_S, each flying the autopilot's setpoint of its moment (None: hold,
        disarmed), and the emulation learns every step's state, as a PX4 knows its attitude at every
        instant. Flown once a frame in one burst, its ATTITUDE between two frames was the frame
        before's state carried forward, and the sample at or before a frame's instant, the one
        perception rectifies it by, up to a frame old: 2 deg of pitch at take-off."""
        while self.svc.running and self.status == "running":
            now = time.monotonic()
            if now < due:
                time.sleep(min(AUTOPILOT_STATE_S, due - now))
            wall = min(time.monotonic(), due)
            while self.status == "running" and (left := wall - self._wall_start - self.t) > 1e-4:
                self._physics_step(self.autopilot.setpoint_for(self._wall_start + self.t) or HOVER,
                                   min(PHYSICS_DT_S, left))
            self._report_state()
            if wall >= due:
                return

    def _report_state(self, at_rest: bool = False) -> None:
        """The vehicle's state to the autopilot emulation, whose telemetry reports it."""
        v = self.vehicle
        pos, att = self.sensors.latest.get("gps"), self.sensors.latest.get("attitude")
        if pos is not None and att is not None:  # world.estimate: a PX4 reports its estimate, not the truth
            vel = np.zeros(3) if at_rest else pos.velocity
            self.autopilot.update_state(pos.position, vel, att.yaw, 0.0 if at_rest else att.yaw_rate, att.roll,
                                        att.pitch, *((0.0, 0.0) if at_rest else (att.roll_rate, att.pitch_rate)))
        elif at_rest:
            self.autopilot.update_state(v.position, np.zeros(3), v.yaw_enu, 0.0)
        else:
            self.autopilot.update_state(v.position, v.velocity, v.yaw_enu, v.yaw_rate, *self._flown_tilt(),
                                        *v.tilt_rates)

    def finish(self) -> None:
        wall = time.monotonic() - self._wall_start
        extra = {"missed_setpoints": self.misses, "timing": self.svc.counters.timing_summary(),
                 "world": {**self.world_report, **self.sensors.report()}}
        if self.out_dir is not None:
            result = self.episode.write(self.out_dir, wall, extra)
        else:
            result = {**self.episode.result(wall), **extra}
        self.svc.log.info("episode %s after %.1f s sim, %.1f s wall", self.status, self.t, wall)
        self.event_pub.send(SimEvent(header=Header(self.svc.bus.vehicle, self.seq, self._stamp_ns(), "sim"),
                                     event="done", result=result))
        self.finished = True  # stay up (stats, logs) until the launcher or Ctrl-C stops us
        if self.autopilot is not None:  # the vehicle stays where the episode ended; the link stays up
            self._report_state(at_rest=True)
            self.svc.log.info("episode over: the vehicle stays at its last position, MAVLink keeps answering")
